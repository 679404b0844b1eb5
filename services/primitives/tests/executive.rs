//! The executive and the executive node without a simulator: inputs in, outputs out.

use aip_cell::CellLayout;
use aip_core::lookup::LookupTable;
use aip_core::model::Model;
use aip_msgs::{CommandState, JointState, Prediction, Purpose, RobotCommand, RobotStatus};
use aip_primitives::executive::{ExecConfig, Executive, Mode, Output};
use aip_primitives::node::{ExecutiveNode, Input, LOST_AFTER_S};

fn model() -> Model {
    aip_cell::shipped::default_model(&CellLayout::default_cell()).unwrap()
}

fn table() -> LookupTable {
    LookupTable::shipped()
}

fn prediction(k: u32, next: &str) -> Prediction {
    Prediction {
        stamp: 0.0,
        history_len: k,
        next: Some(next.into()),
        sequence: vec![],
        row: Some(0),
        distance: Some(0),
        confidence: Some(1.0),
        ..Prediction::default()
    }
}

/// A joint state in another order than the arm's, with the hand's joints among them.
fn joints(layout: &CellLayout, stamp: f64) -> JointState {
    let mut names: Vec<String> = layout.arm_joints().into_iter().rev().collect();
    names.insert(2, "thumb_mcp".into());
    let mut q: Vec<f64> = layout.home().iter().rev().copied().collect();
    q.insert(2, 0.3);
    JointState { stamp, seq: 1, qdot: vec![0.0; names.len()], names, q }
}

fn commands(out: &[Output]) -> Vec<&RobotCommand> {
    out.iter().filter_map(|o| if let Output::Command(c) = o { Some(c) } else { None }).collect()
}

fn executive_events(out: &[Output]) -> Vec<aip_msgs::ExecutiveEvent> {
    out.iter().filter_map(|o| if let Output::Event(e) = o { Some(e.clone()) } else { None }).collect()
}

fn node() -> (ExecutiveNode, CellLayout) {
    let layout = CellLayout::default_cell();
    let exec = Executive::new(ExecConfig::default(), layout.clone(), model(), table()).unwrap();
    (ExecutiveNode::new(exec), layout)
}

#[test]
fn a_prediction_waits_until_the_robot_is_seen_and_the_pre_grasp_starts_where_it_is() {
    let (mut n, layout) = node();
    assert_eq!(n.executive().mode(), Mode::Reactive, "reactive until the sequencer is seen");
    assert_eq!(n.handle(Input::SequencerUp, 0.0), vec![Output::AskPrediction(vec![])]);
    assert!(n.handle(Input::Prediction(prediction(0, "FP")), 0.1).is_empty(), "no robot yet: nothing commanded");
    // a joint state without the arm's joints is not the robot
    let stranger = JointState { stamp: 0.2, seq: 1, names: vec!["x".into()], q: vec![0.0], qdot: vec![0.0] };
    assert!(n.handle(Input::Joints(stranger), 0.2).is_empty());
    assert!(!n.robot_seen());
    let out = n.handle(Input::Joints(joints(&layout, 0.3)), 0.3);
    let c = commands(&out);
    assert_eq!(c.len(), 1, "{out:?}");
    assert_eq!((c[0].purpose, c[0].part.as_str(), c[0].start), (Purpose::PreGrasp, "FP", 0.3));
    let first = &c[0].trajectory.points[0].q;
    assert!(first.iter().zip(layout.home()).all(|(a, b)| (a - b).abs() < 1e-12), "starts where the arm is: {first:?}");
}

#[test]
fn without_the_sequencer_the_node_is_reactive_and_it_hears_the_history_again_when_it_returns() {
    let (mut n, layout) = node();
    n.handle(Input::SequencerUp, 0.0);
    n.handle(Input::Joints(joints(&layout, 0.1)), 0.1);
    assert!(n.handle(Input::SequencerDown, 0.2).is_empty());
    assert_eq!(n.executive().mode(), Mode::Reactive);
    assert!(commands(&n.handle(Input::Prediction(prediction(0, "FP")), 0.3)).is_empty(), "reactive: no pre-trigger");
    // back: the (empty) history is sent again and the next prediction asked for
    assert_eq!(n.handle(Input::SequencerUp, 0.4), vec![Output::AskPrediction(vec![])]);
    assert_eq!(n.executive().mode(), Mode::Anticipative);
    assert_eq!(commands(&n.handle(Input::Prediction(prediction(0, "SP")), 0.5)).len(), 1);
    // a reactive node stays reactive when the sequencer comes
    let exec = Executive::new(ExecConfig { mode: Mode::Reactive, ..ExecConfig::default() }, layout.clone(), model(), table()).unwrap();
    let mut r = ExecutiveNode::new(exec);
    assert!(r.handle(Input::SequencerUp, 0.0).is_empty());
    assert_eq!(r.executive().mode(), Mode::Reactive);
}

#[test]
fn a_command_the_arm_never_heard_of_is_sent_again_after_the_lost_time() {
    let (mut n, layout) = node();
    n.handle(Input::SequencerUp, 0.0);
    let out = n.handle(Input::Joints(joints(&layout, 0.0)), 0.0);
    assert!(out.is_empty());
    let c = commands(&n.handle(Input::Prediction(prediction(0, "FP")), 0.0))[0].clone();
    // the arm keeps announcing an older command's state
    let old = RobotStatus { stamp: 1.0, id: c.id - 1, revision: 0, state: CommandState::Done };
    assert!(n.handle(Input::Status(old.clone()), 1.0).is_empty(), "not yet lost");
    let again = n.handle(Input::Status(RobotStatus { stamp: 2.0, ..old }), 1.0 + LOST_AFTER_S);
    let again = commands(&again);
    assert_eq!(again.len(), 1);
    assert_eq!((again[0].id, again[0].revision, again[0].start), (c.id, c.revision + 1, 2.0));
    // once the arm reports on it, nothing more is sent
    let ack = RobotStatus { stamp: 2.1, id: c.id, revision: 1, state: CommandState::Accepted };
    assert!(n.handle(Input::Status(ack), 5.0).is_empty());
}

#[test]
fn the_newest_command_can_be_sent_again_re_stamped_three_times() {
    let mut exec = Executive::new(ExecConfig::default(), CellLayout::default_cell(), model(), table()).unwrap();
    assert_eq!(exec.newest_command(), None);
    assert!(exec.resend_newest(1.0).is_none(), "nothing sent, nothing to send again");
    let p = Prediction {
        stamp: 0.0,
        history_len: 0,
        next: Some("FP".into()),
        sequence: vec!["FP".into()],
        row: Some(0),
        distance: Some(0),
        confidence: Some(1.0),
        ..Prediction::default()
    };
    let first =
        exec.on_prediction(&p, 0.0).into_iter().find_map(|o| if let Output::Command(c) = o { Some(c) } else { None }).expect("a pre-grasp");
    assert_eq!(exec.newest_command(), Some(first.id));
    for k in 1..=3u32 {
        let again = exec.resend_newest(2.0 * k as f64).expect("sent again");
        assert_eq!(again.id, first.id);
        assert_eq!(again.revision, first.revision + k);
        assert_eq!(again.start, 2.0 * k as f64);
        assert_eq!(again.purpose, first.purpose);
        assert_eq!(again.trajectory, first.trajectory);
    }
    assert!(exec.resend_newest(10.0).is_none(), "three tries, then it gives up");
}

/// The wrist at rest for a second, then a shipped demonstration of `interaction` from `t0`.
fn reach(interaction: &str, t0: f64) -> Vec<aip_msgs::WristSample> {
    let sets = aip_cell::shipped::default_demos().unwrap();
    let d = &sets.iter().find(|s| s.name == interaction).unwrap().demos[0];
    let at = |i: usize| [d.values[(i, 0)], d.values[(i, 1)], d.values[(i, 2)]];
    let mut v: Vec<aip_msgs::WristSample> =
        (0..100).map(|k| aip_msgs::WristSample { stamp: t0 - 1.0 + k as f64 * 0.01, seq: k, position: at(0) }).collect();
    for (i, t) in d.t.iter().enumerate() {
        v.push(aip_msgs::WristSample { stamp: t0 + t, seq: 100 + i as u64, position: at(i) });
    }
    v
}

fn done(c: &RobotCommand, at: f64) -> RobotStatus {
    RobotStatus { stamp: at, id: c.id, revision: c.revision, state: CommandState::Done }
}

#[test]
fn a_wrong_pre_grasp_is_backed_off_and_the_recognised_part_fetched() {
    let layout = CellLayout::default_cell();
    let mut exec = Executive::new(ExecConfig::default(), layout.clone(), model(), table()).unwrap();
    // the sequencer predicts a plate: pre-grasp at the plate station, then wait there
    let pre = commands(&exec.on_prediction(&prediction(0, "FP"), 0.0))[0].clone();
    assert_eq!((pre.purpose, pre.part.as_str()), (Purpose::PreGrasp, "FP"));
    assert!(exec.on_status(&done(&pre, 10.0)).is_empty(), "at the pre-grasp, waiting for the request");
    // the human reaches for a screw
    let mut out = vec![];
    for w in reach("screw", 12.0) {
        out.extend(exec.on_wrist(&w));
    }
    let action = out.iter().find_map(|o| if let Output::Action(a) = o { Some(a.clone()) } else { None }).expect("a confirmed action");
    assert_eq!((action.step, action.interaction.as_str(), action.label.as_str()), (0, "screw", "SC"));
    assert_eq!(action.predicted.as_deref(), Some("FP"));
    assert!(out.iter().any(|o| matches!(o, Output::Recognition(_))));
    let back = commands(&out).into_iter().find(|c| c.purpose == Purpose::Return).expect("backing off").clone();
    let home = &back.trajectory.points.last().unwrap().q;
    assert!(home.iter().zip(layout.home()).all(|(a, b)| (a - b).abs() < 1e-9), "back off to rest");
    assert_eq!(exec.history(), ["SC"]);
    // backed off: now the screw's pre-grasp
    let next = exec.on_status(&done(&back, 19.0));
    let c = commands(&next);
    assert_eq!((c.len(), c[0].purpose, c[0].part.as_str(), c[0].start), (1, Purpose::PreGrasp, "SC", 19.0));
    let station = layout.pregrasp("screw").unwrap();
    let end = &c[0].trajectory.points.last().unwrap().q;
    assert!(end.iter().zip(&station).all(|(a, b)| (a - b).abs() < 1e-9), "to the screw station");
}

#[test]
fn a_right_pre_grasp_goes_on_to_grasp_lift_and_offer_and_the_handover_is_reported() {
    let layout = CellLayout::default_cell();
    let mut exec = Executive::new(ExecConfig::default(), layout.clone(), model(), table()).unwrap();
    let pre = commands(&exec.on_prediction(&prediction(0, "FP"), 0.0))[0].clone();
    exec.on_joints(&pre.trajectory.points.last().unwrap().q);
    exec.on_status(&done(&pre, 10.0));
    let mut out = vec![];
    for w in reach("plate", 12.0) {
        out.extend(exec.on_wrist(&w));
    }
    // every recognition names the dated onset; one candidate onset (the default): each
    // interaction's estimate is that onset, with no spread
    let recs: Vec<&aip_msgs::Recognition> =
        out.iter().filter_map(|o| if let Output::Recognition(r) = o { Some(r) } else { None }).collect();
    assert!(!recs.is_empty());
    for r in &recs {
        let onset = r.onset.expect("an onset");
        assert!((onset - 12.0).abs() < 0.3, "onset {onset}");
        assert!(r.scores.iter().all(|s| s.onset_s == Some(onset) && s.onset_std_s == Some(0.0)), "{:?}", r.scores);
    }
    let grasp = commands(&out).into_iter().find(|c| c.grasp == Some(true)).expect("grasp at once: the plate was pre-grasped").clone();
    assert_eq!((grasp.purpose, grasp.part.as_str()), (Purpose::Handover, "FP"));
    exec.on_joints(&grasp.trajectory.points.last().unwrap().q);
    let lift = commands(&exec.on_status(&done(&grasp, 20.0)))[0].clone();
    assert_eq!((lift.grasp, lift.start), (None, 20.0));
    exec.on_joints(&lift.trajectory.points.last().unwrap().q);
    let offer = commands(&exec.on_status(&done(&lift, 27.0)))[0].clone();
    assert_eq!((offer.grasp, offer.revision), (Some(false), 0));
    assert_eq!(offer.trajectory.points[0].q, lift.trajectory.points.last().unwrap().q, "the offer starts where the lift ended");
    let out = exec.on_status(&done(&offer, 33.9));
    let report = out.iter().find_map(|o| if let Output::Handover(h) = o { Some(h.clone()) } else { None }).expect("a report");
    assert_eq!((report.step, report.label.as_str(), report.interaction.as_str()), (0, "FP", "plate"));
    assert!(report.pretriggered && report.correct);
    assert!((report.requested_at - 12.0).abs() < 0.3, "onset {}", report.requested_at);
    assert!((report.wait_s - (33.9 - report.requested_at)).abs() < 1e-12);
    assert_eq!(commands(&out)[0].purpose, Purpose::Home);
}

#[test]
fn a_bad_wrist_sample_mid_reach_changes_nothing() {
    let layout = CellLayout::default_cell();
    let confirmed = |bad: bool| {
        let exec = Executive::new(ExecConfig { mode: Mode::Reactive, ..ExecConfig::default() }, layout.clone(), model(), table()).unwrap();
        let mut n = ExecutiveNode::new(exec);
        n.handle(Input::Joints(joints(&layout, 11.0)), 0.0);
        let mut out = vec![];
        for (i, s) in reach("screw", 12.0).into_iter().enumerate() {
            if bad && i == 110 {
                // during the reach: NaN, infinite, far away, from the future, a 1 m glitch
                for p in [[f64::NAN; 3], [f64::INFINITY, 0.0, 0.0], [1e160, 0.0, 0.0], [0.0, 0.0, 0.0]] {
                    out.extend(n.handle(Input::Wrist(aip_msgs::WristSample { position: p, ..s.clone() }), 1.0));
                }
                out.extend(n.handle(Input::Wrist(aip_msgs::WristSample { stamp: 1e300, ..s.clone() }), 1.0));
            }
            out.extend(n.handle(Input::Wrist(s), 1.0));
        }
        let a: Vec<(String, f64)> =
            out.iter().filter_map(|o| if let Output::Action(a) = o { Some((a.interaction.clone(), a.stamp)) } else { None }).collect();
        (a, n.refused_wrist_samples())
    };
    let (clean, none) = confirmed(false);
    let (dirty, refused) = confirmed(true);
    assert_eq!(none, 0);
    assert_eq!(refused, 5);
    assert_eq!(clean.len(), 1);
    assert_eq!(clean[0].0, "screw");
    assert_eq!(dirty, clean, "the same decision at the same time");
}

#[test]
fn lateness_is_the_newest_verdict_s_delay_decaying_and_the_lead_is_twice_it_at_most_max_lead() {
    use aip_primitives::executive::{LATENESS_DECAY, Lateness, MAX_LEAD};
    let mut l = Lateness::default();
    assert_eq!(l.lead(), 0.0, "a quiet cell: motions start when planned");
    l.observe(0.5);
    assert_eq!((l.estimate(), l.lead()), (0.5, 1.0));
    l.observe(0.1);
    assert!((l.estimate() - 0.5 * LATENESS_DECAY).abs() < 1e-12, "a smaller delay is believed slowly");
    for bad in [f64::NAN, f64::INFINITY, -1.0] {
        l.observe(bad);
    }
    assert!((l.estimate() - 0.5 * LATENESS_DECAY).abs() < 1e-12, "non-finite or negative delays are not delays");
    l.observe(100.0);
    assert_eq!(l.lead(), MAX_LEAD);
}

#[test]
fn a_motion_judged_late_is_sent_again_to_start_after_twice_the_lateness_and_the_next_starts_where_the_last_ended() {
    let layout = CellLayout::default_cell();
    let mut exec = Executive::new(ExecConfig::default(), layout.clone(), model(), table()).unwrap();
    exec.on_joints(layout.home());
    let pre = commands(&exec.on_prediction(&prediction(0, "FP"), 0.0))[0].clone();
    assert_eq!(pre.start, 0.0, "nothing late yet: the motion starts when planned");
    // the arm judged it 1.5 s after it was planned, already 1.5 s into it, and held
    let rejected = RobotStatus { stamp: 1.5, id: pre.id, revision: 0, state: CommandState::Rejected { reason: "late".into() } };
    let again = commands(&exec.on_status(&rejected))[0].clone();
    assert_eq!((again.id, again.revision, again.trajectory.clone()), (pre.id, 1, pre.trajectory.clone()));
    assert_eq!(again.start, 1.5 + 2.0 * 1.5, "twice the lateness after the rejection");
    // arriving as late again, the arm finds it not started: at its first point, where the arm is
    let mut want = vec![0.0; layout.dof()];
    let idx: Vec<usize> = (0..layout.dof()).collect();
    aip_cell::trajectory::sample(&again.trajectory, &idx, (3.0 - again.start).max(0.0), &mut want);
    assert_eq!(want, again.trajectory.points[0].q);
    let accepted = RobotStatus { stamp: 3.0, id: pre.id, revision: 1, state: CommandState::Accepted };
    assert!(exec.on_status(&accepted).is_empty());
    assert_eq!(exec.lateness().estimate(), 1.5, "accepted 1.5 s after it was sent again");
    // announced again later: not a new verdict
    exec.on_status(&RobotStatus { stamp: 9.0, ..accepted });
    assert_eq!(exec.lateness().estimate(), 1.5);
    // done, while the joint states of the last seconds are still on their way: the next
    // motion starts at the pre-grasp's end, not at the stale home posture
    exec.on_status(&done(&again, 14.5));
    exec.on_joints(layout.home());
    let mut grasp = None;
    for w in reach("plate", 16.0) {
        if let Some(c) = commands(&exec.on_wrist(&w)).into_iter().find(|c| c.grasp == Some(true)) {
            grasp = Some((c.clone(), w.stamp));
            break;
        }
    }
    let (grasp, planned) = grasp.expect("the plate is grasped once the reach is recognised");
    assert_eq!(grasp.trajectory.points[0].q, pre.trajectory.points.last().unwrap().q);
    assert_eq!(grasp.start, planned, "a new motion starts when it is planned");
    assert_eq!(exec.lateness().lead(), 3.0);
}

#[test]
fn a_pre_grasp_pre_empted_mid_motion_is_backed_off_from_where_the_arm_will_be_on_it() {
    let layout = CellLayout::default_cell();
    let mut exec = Executive::new(ExecConfig::default(), layout.clone(), model(), table()).unwrap();
    exec.on_joints(layout.home());
    let pre = commands(&exec.on_prediction(&prediction(0, "FP"), 0.0))[0].clone();
    exec.on_status(&RobotStatus { stamp: 0.01, id: pre.id, revision: 0, state: CommandState::Accepted });
    // the human reaches for a screw while the arm is still on its way to the plates, and the
    // joint states still say home
    let mut back = None;
    for w in reach("screw", 3.0) {
        if let Some(c) = commands(&exec.on_wrist(&w)).into_iter().find(|c| c.purpose == Purpose::Return) {
            back = Some(c.clone());
            break;
        }
    }
    let back = back.expect("the wrong pre-grasp is backed off");
    let duration = pre.trajectory.points.last().unwrap().t;
    assert!(back.start - pre.start < duration, "pre-empted mid-motion ({} s into {duration} s)", back.start - pre.start);
    let mut on_pre = vec![0.0; layout.dof()];
    let idx: Vec<usize> = (0..layout.dof()).collect();
    aip_cell::trajectory::sample(&pre.trajectory, &idx, back.start - pre.start, &mut on_pre);
    let first = &back.trajectory.points[0].q;
    assert!(first.iter().zip(&on_pre).all(|(a, b)| (a - b).abs() < 1e-12), "{first:?} vs {on_pre:?}");
    assert!(first.iter().zip(layout.home()).any(|(a, b)| (a - b).abs() > 0.05), "not from the stale home posture");
}

#[test]
fn the_handover_is_revised_while_the_hand_moves_and_not_once_it_has_settled() {
    let layout = CellLayout::default_cell();
    let mut exec = Executive::new(ExecConfig::default(), layout.clone(), model(), table()).unwrap();
    let accept = |exec: &mut Executive, c: &RobotCommand, at: f64| {
        exec.on_status(&RobotStatus { stamp: at, id: c.id, revision: c.revision, state: CommandState::Accepted })
    };
    let pre = commands(&exec.on_prediction(&prediction(0, "FP"), 0.0))[0].clone();
    accept(&mut exec, &pre, 0.0);
    exec.on_status(&done(&pre, 10.0));
    let samples = reach("plate", 12.0);
    let end = samples.last().unwrap().clone();
    let mut out = vec![];
    for w in &samples {
        out.extend(exec.on_wrist(w));
    }
    let grasp = commands(&out).into_iter().find(|c| c.grasp == Some(true)).unwrap().clone();
    // the hand rests where the reach ended while the robot grasps and lifts (100 Hz, as the
    // cell streams it)
    let rest = |t: f64, k: u64| aip_msgs::WristSample { stamp: t, seq: 5_000 + k, ..end.clone() };
    for k in 1..((27.0 - end.stamp) / 0.01) as u64 {
        exec.on_wrist(&rest(end.stamp + 0.01 * k as f64, k));
    }
    accept(&mut exec, &grasp, 20.0 - grasp.trajectory.points.last().unwrap().t);
    let lift = commands(&exec.on_status(&done(&grasp, 20.0)))[0].clone();
    accept(&mut exec, &lift, 20.0);
    let offer = commands(&exec.on_status(&done(&lift, 27.0)))[0].clone();
    let wrist = |t: f64, dx: f64, k: u64| aip_msgs::WristSample {
        stamp: t,
        seq: 10_000 + k,
        position: [end.position[0] + dx, end.position[1], end.position[2]],
    };
    // not running yet: nothing to revise
    assert!(commands(&exec.on_wrist(&wrist(27.05, 0.0, 0))).is_empty(), "no revision before the arm runs the handover");
    accept(&mut exec, &offer, 27.06);
    // the hand still where it was: eq. (7) gives the same trajectory, nothing is sent
    let mut k = 1;
    let mut revisions = vec![];
    for i in 0..10 {
        revisions.extend(commands(&exec.on_wrist(&wrist(27.1 + 0.1 * i as f64, 0.0, k))).into_iter().cloned());
        k += 1;
    }
    assert!(revisions.is_empty(), "{} revisions of a trajectory that did not change", revisions.len());
    // the hand moves 10 cm: a revision, to a new end
    for i in 0..10 {
        revisions.extend(commands(&exec.on_wrist(&wrist(28.1 + 0.1 * i as f64, 0.1, k))).into_iter().cloned());
        k += 1;
    }
    assert!(!revisions.is_empty(), "the hand moved: the handover follows it");
    let last = revisions.last().unwrap();
    assert_eq!((last.id, last.purpose), (offer.id, Purpose::Handover));
    let moved = offer
        .trajectory
        .points
        .last()
        .unwrap()
        .q
        .iter()
        .zip(&last.trajectory.points.last().unwrap().q)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(moved > 1e-3, "the end moved {moved} rad");
}

/// A forecast: `P(FP) = p`, `P(SC) = 1 - p`.
fn forecast(k: u32, p: f64) -> Prediction {
    let prob = |name: &str, p: f64| aip_msgs::Probability { name: name.into(), p };
    Prediction {
        predictor: "forecast".into(),
        labels: vec![prob("FP", p), prob("SC", 1.0 - p)],
        types: vec![prob("plate", p), prob("screw", 1.0 - p)],
        confidence: Some(p),
        ..prediction(k, if p >= 0.5 { "FP" } else { "SC" })
    }
}

fn decisions(out: &[Output]) -> Vec<&aip_msgs::Decision> {
    out.iter().filter_map(|o| if let Output::Decision(d) = o { Some(d) } else { None }).collect()
}

#[test]
fn the_expected_wait_rule_hedges_on_an_unsure_forecast_and_pre_grasps_from_the_hedge_in_a_short_move() {
    use aip_primitives::executive::Pretrigger;
    let layout = CellLayout::default_cell();
    let cfg = ExecConfig { pretrigger: Pretrigger::Expected, ..ExecConfig::default() };
    // a sure forecast: the plate's pre-grasp, in the toolbox's 10 s
    let mut sure = Executive::new(cfg.clone(), layout.clone(), model(), table()).unwrap();
    let out = sure.on_prediction(&forecast(0, 0.995), 0.0);
    let d = decisions(&out);
    assert_eq!((d.len(), d[0].rule.as_str(), d[0].motion.as_str(), d[0].part.as_deref()), (1, "expected", "pregrasp", Some("FP")));
    let c = commands(&out);
    assert_eq!((c.len(), c[0].purpose, c[0].part.as_str()), (1, Purpose::PreGrasp, "FP"));
    assert!((c[0].trajectory.points.last().unwrap().t - 10.0).abs() < 1e-9);
    // every motion weighed, the one taken the least expected wait, and it saves against rest
    let motions: Vec<(&str, Option<&str>)> = d[0].options.iter().map(|o| (o.motion.as_str(), o.interaction.as_deref())).collect();
    assert_eq!(motions, [("rest", None), ("hedge", None), ("pregrasp", Some("plate")), ("pregrasp", Some("screw"))]);
    let least = d[0].options.iter().map(|o| o.expected_wait_s).fold(f64::INFINITY, f64::min);
    assert_eq!(d[0].options[2].expected_wait_s, least);
    assert!(d[0].expected_gain_s < -8.0, "{}", d[0].expected_gain_s);
    assert_eq!((d[0].work_samples, d[0].remaining_s), (0, None), "no work time observed yet: the paper's long-working human");

    // an unsure one: to the hedge above the stations' middle, nothing pre-triggered
    let mut exec = Executive::new(cfg, layout.clone(), model(), table()).unwrap();
    let out = exec.on_prediction(&forecast(0, 0.6), 0.0);
    let d = decisions(&out);
    assert_eq!((d[0].motion.as_str(), d[0].part.as_deref()), ("hedge", None));
    assert!(d[0].options[1].expected_wait_s < d[0].options[2].expected_wait_s.min(d[0].options[3].expected_wait_s));
    let hedge = commands(&out)[0].clone();
    assert_eq!((hedge.purpose, hedge.part.as_str(), hedge.grasp), (Purpose::Hedge, "", Some(false)));
    let to = hedge.trajectory.points.last().unwrap().q.clone();
    assert!(to.iter().zip(&layout.hedge().unwrap()).all(|(a, b)| (a - b).abs() < 1e-9));
    exec.on_joints(&to);
    assert!(exec.on_status(&done(&hedge, 12.0)).is_empty(), "at the hedge, waiting for the request");
    // the human reaches for a plate: its pre-grasp from the hedge is a short move, then the grasp
    let mut out = vec![];
    for w in reach("plate", 20.0) {
        out.extend(exec.on_wrist(&w));
    }
    let pre = commands(&out).into_iter().find(|c| c.purpose == Purpose::PreGrasp).expect("a pre-grasp from the hedge").clone();
    let took = pre.trajectory.points.last().unwrap().t;
    assert!(took > 0.1 && took < 2.0, "hedge -> plate pre-grasp in {took} s (10 s from rest)");
    assert!(pre.trajectory.points[0].q.iter().zip(&to).all(|(a, b)| (a - b).abs() < 1e-9), "it starts at the hedge");
    exec.on_joints(&pre.trajectory.points.last().unwrap().q);
    let grasp = commands(&exec.on_status(&done(&pre, pre.start + took)))[0].clone();
    assert_eq!((grasp.purpose, grasp.grasp), (Purpose::Handover, Some(true)));
}

#[test]
fn the_rule_learns_the_human_s_work_time_and_rule_always_still_reports_what_it_weighed() {
    let layout = CellLayout::default_cell();
    let mut exec = Executive::new(ExecConfig::default(), layout.clone(), model(), table()).unwrap();
    // rule always: the paper's pre-grasp even on an unsure forecast, with the weighing published
    let out = exec.on_prediction(&forecast(0, 0.6), 3.0);
    let d = decisions(&out);
    assert_eq!((d[0].rule.as_str(), d[0].motion.as_str(), d[0].part.as_deref()), ("always", "pregrasp", Some("FP")));
    assert!(d[0].expected_gain_s > d[0].options[1].expected_wait_s - d[0].options[0].expected_wait_s, "the hedge would have been better");
    let pre = commands(&out)[0].clone();
    exec.on_joints(&pre.trajectory.points.last().unwrap().q);
    exec.on_status(&done(&pre, 13.0));
    // the human asks 20 s after the first prediction: a work time of ~20 s observed
    for w in reach("plate", 23.0) {
        exec.on_wrist(&w);
    }
    assert_eq!(exec.work_times().len(), 1);
    assert!((exec.work_times()[0] - 20.0).abs() < 0.3, "{:?}", exec.work_times());
}

/// The hand held still at `at` from `t0` to `t1` (100 Hz).
fn still(at: [f64; 3], t0: f64, t1: f64, seq0: u64) -> Vec<aip_msgs::WristSample> {
    let n = ((t1 - t0) * 100.0).round() as u64;
    (0..=n).map(|k| aip_msgs::WristSample { stamp: t0 + k as f64 * 0.01, seq: seq0 + k, position: at }).collect()
}

/// Follows the executive's motions to the next offer (each motion done as it ends, the arm
/// where it ended), feeding the still hand at `hand` meanwhile; returns the offer and the
/// cell time it ends.
fn to_offer(exec: &mut Executive, out: Vec<Output>, now: f64, hand: [f64; 3]) -> (RobotCommand, f64) {
    to_offer_seeing(exec, out, now, hand, &mut vec![])
}

/// [`to_offer`], keeping the executive's events (`primitives/event`) of every output on the way.
fn to_offer_seeing(
    exec: &mut Executive,
    mut out: Vec<Output>,
    mut now: f64,
    hand: [f64; 3],
    events: &mut Vec<aip_msgs::ExecutiveEvent>,
) -> (RobotCommand, f64) {
    for _ in 0..8 {
        events.extend(executive_events(&out));
        let c = commands(&out).into_iter().last().expect("a motion").clone();
        let end = c.start + c.trajectory.points.last().unwrap().t;
        if c.purpose == Purpose::Handover && c.grasp == Some(false) {
            return (c, end);
        }
        for w in still(hand, now, end, 0) {
            assert!(commands(&exec.on_wrist(&w)).is_empty(), "nothing new while a motion runs");
        }
        exec.on_joints(&c.trajectory.points.last().unwrap().q);
        now = end;
        out = exec.on_status(&done(&c, now));
    }
    panic!("no offer after 8 motions");
}

/// A plate pre-grasped on the sequencer's prediction at 0, then the human's plate reach at 12 s
/// (the samples not yet given to the executive).
fn plate_reach_at_the_plate_pre_grasp() -> (CellLayout, ExecConfig, Executive, Vec<aip_msgs::WristSample>) {
    let layout = CellLayout::default_cell();
    let cfg = ExecConfig::default();
    let mut exec = Executive::new(cfg.clone(), layout.clone(), model(), table()).unwrap();
    let pre = commands(&exec.on_prediction(&prediction(0, "FP"), 0.0))[0].clone();
    exec.on_joints(&pre.trajectory.points.last().unwrap().q);
    exec.on_status(&done(&pre, 10.0));
    (layout, cfg, exec, reach("plate", 12.0))
}

#[test]
fn every_refused_primitive_handover_is_offered_again_at_the_hand_and_then_the_step_given_up_for_the_next_reach() {
    let (layout, cfg, mut exec, samples) = plate_reach_at_the_plate_pre_grasp();
    let hand = samples.last().unwrap().position;
    let mut out = vec![];
    for w in &samples {
        out.extend(exec.on_wrist(w));
    }
    let t_reach = samples.last().unwrap().stamp;
    // the human takes nothing: the plate on its primitive, then the screw on its primitive,
    // then each at the hand, each refused once its offer has run out
    let mut now = t_reach;
    let mut offers = vec![];
    let mut events = vec![];
    for round in 0..4 {
        let (offer, end) = to_offer_seeing(&mut exec, out, now, hand, &mut events);
        offers.push(offer.clone());
        exec.on_joints(&offer.trajectory.points.last().unwrap().q);
        let mut next = vec![];
        for w in still(hand, end.max(now), end + cfg.offer_timeout + 0.05, 0) {
            next.extend(exec.on_wrist(&w));
        }
        now = end + cfg.offer_timeout + 0.05;
        assert!(!commands(&next).is_empty(), "round {round}: refused, something happens");
        out = next;
    }
    let parts: Vec<&str> = offers.iter().map(|c| c.part.as_str()).collect();
    assert_eq!(parts, ["FP", "SC", "SC", "FP"], "primitives' offers, then the held part at the hand, then the other");
    // the placed offers put the grasp frame at the hand plus the type's handover offset
    for (c, ty) in [(&offers[2], "screw"), (&offers[3], "plate")] {
        let q = &c.trajectory.points.last().unwrap().q;
        let g = layout.arm.forward(q).translation.vector;
        let want = nalgebra::Vector3::from(hand) + layout.handover_offset(ty).unwrap();
        assert!((g - want).norm() < 2e-3, "{ty}: grasp frame {g:?} for {want:?}");
    }
    // the fourth refusal: back off with the plate, the step's action withdrawn, nothing fetched
    events.extend(executive_events(&out));
    let back = commands(&out)[0].clone();
    assert_eq!((commands(&out).len(), back.purpose, back.part.as_str()), (1, Purpose::Return, "FP"));
    assert!(exec.history().is_empty(), "the step's confirmed action is withdrawn: {:?}", exec.history());
    exec.on_joints(&back.trajectory.points.last().unwrap().q);
    let end = back.start + back.trajectory.points.last().unwrap().t;
    assert!(commands(&exec.on_status(&done(&back, end))).is_empty(), "at rest, waiting for the next reach");
    // the hand goes back to rest and reaches again: recognised afresh and served; the step's
    // wait counts from the first reach
    let again = reach("plate", end + 3.0);
    let mut out = vec![];
    for w in again.iter().filter(|w| w.stamp > end) {
        out.extend(exec.on_wrist(w));
    }
    assert!(out.iter().any(|o| matches!(o, Output::Action(a) if a.step == 0 && a.interaction == "plate")), "a new decision");
    let (offer, t_end) = to_offer(&mut exec, out, again.last().unwrap().stamp, again.last().unwrap().position);
    let out = exec.on_status(&done(&offer, t_end + 0.5));
    let report = out.iter().find_map(|o| if let Output::Handover(h) = o { Some(h.clone()) } else { None }).expect("a report");
    assert!((report.requested_at - 12.0).abs() < 0.3, "the first reach's onset, not {}", report.requested_at);
    // primitives/event said each of it as it happened: four refusals (two on the primitives,
    // two at the hand), two placed offers where the grasp frame went, then the reach given up
    use aip_msgs::{ExecutiveEventKind as K, RefusalCause};
    let said: Vec<String> = events
        .iter()
        .map(|e| match &e.event {
            K::Refused { part, placed, cause, .. } => {
                assert_eq!(*cause, RefusalCause::NotTaken);
                format!("refused {part}{}", if *placed { " at the hand" } else { "" })
            }
            K::Placed { part, interaction, target } => {
                let want = nalgebra::Vector3::from(hand) + layout.handover_offset(interaction).unwrap();
                assert!((nalgebra::Vector3::from(*target) - want).norm() < 1e-9, "{target:?} for {want:?}");
                format!("placed {part}")
            }
            K::GaveUp { part, requested_at } => {
                assert!(requested_at.is_some_and(|t| (t - 12.0).abs() < 0.3), "{requested_at:?}");
                format!("gave up {part}")
            }
        })
        .collect();
    assert_eq!(
        said,
        ["refused FP", "refused SC", "placed SC", "refused SC at the hand", "placed FP", "refused FP at the hand", "gave up FP"],
        "{events:?}"
    );
    assert!(events.iter().all(|e| e.step == 0), "{events:?}");
    assert!(events.windows(2).all(|w| w[0].stamp <= w[1].stamp), "in time order: {events:?}");
}

#[test]
fn a_hand_out_of_the_arm_s_reach_is_not_offered_at_and_the_step_is_given_up_at_once() {
    let (_, cfg, mut exec, samples) = plate_reach_at_the_plate_pre_grasp();
    let mut out = vec![];
    for w in &samples {
        out.extend(exec.on_wrist(w));
    }
    // after the reach the hand goes 3 m away (out of the arm's reach) and stays
    let far = [4.0, 0.0, 1.0];
    let mut now = samples.last().unwrap().stamp;
    for _ in 0..2 {
        let (offer, end) = to_offer(&mut exec, out, now, far);
        exec.on_joints(&offer.trajectory.points.last().unwrap().q);
        out = vec![];
        for w in still(far, end.max(now), end + cfg.offer_timeout + 0.05, 0) {
            out.extend(exec.on_wrist(&w));
        }
        now = end + cfg.offer_timeout + 0.05;
    }
    // both primitives' offers refused and no placement possible: straight back, nothing fetched
    let c = commands(&out);
    assert_eq!((c.len(), c[0].purpose), (1, Purpose::Return), "{c:?}");
    assert!(exec.history().is_empty());
    // said: the second refusal, then the reach given up with the part in the hand; nothing placed
    let e: Vec<_> = executive_events(&out).into_iter().map(|e| e.event).collect();
    assert!(
        matches!(&e[..], [aip_msgs::ExecutiveEventKind::Refused { placed: false, .. }, aip_msgs::ExecutiveEventKind::GaveUp { part, .. }] if part == &c[0].part),
        "{e:?}"
    );
}

#[test]
fn with_candidate_onsets_each_recognition_carries_the_onset_estimated_in_the_detector_s_window() {
    let (c, h, n) = aip_core::phase::DETECTOR_ONSETS;
    let cfg = ExecConfig { onset_centre: c, onset_window: h, onset_candidates: n, ..ExecConfig::default() };
    let mut exec = Executive::new(cfg, CellLayout::default_cell(), model(), table()).unwrap();
    let mut recs = vec![];
    for w in reach("plate", 12.0) {
        recs.extend(exec.on_wrist(&w).into_iter().filter_map(|o| if let Output::Recognition(r) = o { Some(r) } else { None }));
    }
    let last = recs.last().expect("recognitions");
    let onset = last.onset.unwrap();
    for s in &last.scores {
        let (o, sd) = (s.onset_s.unwrap(), s.onset_std_s.unwrap());
        assert!(o >= onset + c - h - 1e-9 && o <= onset + c + h + 1e-9, "{}: onset {o} for the dated {onset}", s.name);
        assert!((0.0..=h + 1e-9).contains(&sd), "{}: spread {sd}", s.name);
    }
    // the estimates are cell times, not offsets from the dated onset
    assert!(recs.iter().all(|r| r.scores.iter().all(|s| s.onset_s.unwrap() > 11.0)));
}

/// An offer on the primitive that ends out of the resting hand's reach (the hand settled 15 cm
/// from where the primitive went; revisions off, so the offer does not follow it) is placed at
/// the hand as soon as the hand is seen at rest after the approach, the same part, without
/// waiting out the offer timeout and without a refusal; with the hand where the primitive went,
/// or out of the arm's reach (3 m away: no inverse kinematics), nothing happens until the
/// timeout.
#[test]
fn an_offer_ending_out_of_the_resting_hand_s_reach_is_placed_at_the_hand_at_once() {
    let layout = CellLayout::default_cell();
    let cfg = ExecConfig { revision_period: f64::INFINITY, ..ExecConfig::default() };
    for case in ["moved", "still", "unreachable"] {
        let mut exec = Executive::new(cfg.clone(), layout.clone(), model(), table()).unwrap();
        let pre = commands(&exec.on_prediction(&prediction(0, "FP"), 0.0))[0].clone();
        exec.on_joints(&pre.trajectory.points.last().unwrap().q);
        exec.on_status(&done(&pre, 10.0));
        let samples = reach("plate", 12.0);
        let mut out = vec![];
        for w in &samples {
            out.extend(exec.on_wrist(w));
        }
        let hand = samples.last().unwrap().position;
        let (offer, end) = to_offer(&mut exec, out, samples.last().unwrap().stamp, hand);
        assert_eq!(offer.part, "FP");
        exec.on_status(&RobotStatus { stamp: offer.start, id: offer.id, revision: offer.revision, state: CommandState::Accepted });
        exec.on_joints(&offer.trajectory.points.last().unwrap().q);
        let rest = match case {
            "moved" => [hand[0], hand[1] - 0.15, hand[2]],
            "still" => hand,
            _ => [hand[0] + 3.0, hand[1], hand[2]],
        };
        let mut seen = vec![];
        for w in still(rest, offer.start, end + cfg.offer_timeout - 0.1, 5000) {
            let o = exec.on_wrist(&w);
            if !o.is_empty() {
                seen.push((w.stamp, o));
            }
        }
        if case != "moved" {
            assert!(seen.iter().all(|(_, o)| commands(o).is_empty()), "{case}: nothing before the timeout: {seen:?}");
            continue;
        }
        let (t, o) = seen.iter().find(|(_, o)| !commands(o).is_empty()).expect("placed before the timeout");
        assert!(*t >= end && *t <= end + 0.3, "placed once the approach ended and the hand was seen at rest: {t} (end {end})");
        let placed = commands(o)[0];
        assert_eq!((placed.purpose, placed.part.as_str(), placed.grasp), (Purpose::Handover, "FP", Some(false)), "{placed:?}");
        let g = layout.arm.forward(&placed.trajectory.points.last().unwrap().q).translation.vector;
        let want = nalgebra::Vector3::from(rest) + layout.handover_offset("plate").unwrap();
        assert!((g - want).norm() < 2e-3, "grasp frame {g:?} for {want:?}");
        let events: Vec<_> = seen.iter().flat_map(|(_, o)| executive_events(o)).map(|e| e.event).collect();
        assert!(
            matches!(&events[..], [aip_msgs::ExecutiveEventKind::Placed { part, .. }] if part == "FP"),
            "one placed offer, no refusal: {events:?}"
        );
        // the human takes it: reported, the wait from the reach's onset
        let out = exec.on_status(&done(placed, *t + 2.0));
        let report = out.iter().find_map(|o| if let Output::Handover(h) = o { Some(h.clone()) } else { None }).expect("a report");
        assert_eq!(report.label, "FP");
        assert!((report.requested_at - 12.0).abs() < 0.3, "{}", report.requested_at);
    }
}

/// The handover trajectory's end posture puts the grasp frame on the handover point the same
/// offer publishes (`primitives/handover_point`'s `grasp_target`, the posterior's wrist at
/// phase 1 plus the type's offset), in the handover orientation, and the trajectory still
/// starts where the lift ended. With `handover_ik` off it ends on eq. (7)'s own posture, an
/// affine map of the observations, which misses the point by millimetres.
#[test]
fn the_handover_ends_on_ik_of_the_handover_point_it_publishes_unless_turned_off() {
    let layout = CellLayout::default_cell();
    let offer_end = |handover_ik: bool| -> (f64, f64, f64) {
        let cfg = ExecConfig { handover_ik, ..ExecConfig::default() };
        let mut exec = Executive::new(cfg, layout.clone(), model(), table()).unwrap();
        let pre = commands(&exec.on_prediction(&prediction(0, "FP"), 0.0))[0].clone();
        exec.on_joints(&pre.trajectory.points.last().unwrap().q);
        exec.on_status(&done(&pre, 10.0));
        let mut out = vec![];
        // a demonstrated reach, 6 cm further left and 2 cm higher: a hand the demonstrations
        // did not go to
        for mut w in reach("plate", 12.0) {
            (w.position[1], w.position[2]) = (w.position[1] + 0.06, w.position[2] + 0.02);
            out.extend(exec.on_wrist(&w));
        }
        let grasp = commands(&out).into_iter().find(|c| c.grasp == Some(true)).unwrap().clone();
        exec.on_joints(&grasp.trajectory.points.last().unwrap().q);
        let lift = commands(&exec.on_status(&done(&grasp, 20.0)))[0].clone();
        exec.on_joints(&lift.trajectory.points.last().unwrap().q);
        let out = exec.on_status(&done(&lift, 27.0));
        let offer = commands(&out)[0].clone();
        assert_eq!((offer.purpose, offer.grasp), (Purpose::Handover, Some(false)));
        assert_eq!(offer.trajectory.points[0].q, lift.trajectory.points.last().unwrap().q, "the offer starts where the lift ended");
        let point = out
            .iter()
            .find_map(|o| if let Output::HandoverPoint(p) = o { Some(p.clone()) } else { None })
            .expect("the offer publishes its handover point");
        assert!(point.samples > 0, "conditioned on the reach: {point:?}");
        let pose = layout.arm.forward(&offer.trajectory.points.last().unwrap().q);
        let miss = (pose.translation.vector - nalgebra::Vector3::from(point.grasp_target)).norm();
        let turn = (aip_cell::layout::handover_rotation() * pose.rotation.inverse()).angle();
        // the largest joint step between consecutive points: no jump where the correction ends
        let qs: Vec<&Vec<f64>> = offer.trajectory.points.iter().map(|p| &p.q).collect();
        let step = qs.windows(2).map(|w| w[0].iter().zip(w[1]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)).fold(0.0, f64::max);
        (miss, turn, step)
    };
    let (on, on_turn, on_step) = offer_end(true);
    let (off, _, off_step) = offer_end(false);
    assert!(on < 1e-3 && on_turn < 6e-3, "with IK the grasp frame ends {on} m, {on_turn} rad from the handover point");
    assert!(off > 2.0 * on && off > 1e-3, "eq. (7)'s posture alone misses it by {off} m (with IK {on} m)");
    assert!(on_step < off_step * 1.5 + 1e-3, "the correction adds no jump: largest step {on_step} rad against {off_step} without");
}

/// Every recognition published while `interaction`'s reach is watched, after the forecast
/// `P(FP) = p_plate`, by an executive with `cfg`.
fn recognitions_after(cfg: ExecConfig, p_plate: f64, interaction: &str) -> (Vec<aip_msgs::Recognition>, Vec<aip_msgs::TaskAction>) {
    let mut exec = Executive::new(cfg, CellLayout::default_cell(), model(), table()).unwrap();
    let pre = commands(&exec.on_prediction(&forecast(0, p_plate), 0.0))[0].clone();
    assert!(exec.on_status(&done(&pre, 10.0)).is_empty());
    let out: Vec<Output> = reach(interaction, 12.0).iter().flat_map(|w| exec.on_wrist(w)).collect();
    let recs = out.iter().filter_map(|o| if let Output::Recognition(r) = o { Some(r.clone()) } else { None }).collect();
    let actions = out.iter().filter_map(|o| if let Output::Action(a) = o { Some(a.clone()) } else { None }).collect();
    (recs, actions)
}

#[test]
fn recognition_takes_the_forecast_s_type_probabilities_as_eq_4_s_prior_and_the_movement_still_overrules_it() {
    let uniform = ExecConfig { task_prior_floor: None, ..ExecConfig::default() };
    let floor = aip_primitives::executive::TASK_PRIOR_FLOOR;
    assert_eq!(ExecConfig::default().task_prior_floor, Some(floor), "on by default");
    // the forecast says screw with 0.9; the human reaches for a screw
    let (with, _) = recognitions_after(ExecConfig::default(), 0.1, "screw");
    let (without, _) = recognitions_after(uniform.clone(), 0.1, "screw");
    assert!(!with.is_empty() && with.len() == without.len());
    // the same samples, the same likelihoods (eq. 5); the posterior odds are the likelihood
    // odds times the prior odds: ((1 - λ) 0.9 + λ/2) / ((1 - λ) 0.1 + λ/2)
    let prior_odds = ((1.0 - floor) * 0.9 + floor / 2.0) / ((1.0 - floor) * 0.1 + floor / 2.0);
    let score = |r: &aip_msgs::Recognition, n: &str| r.scores.iter().find(|s| s.name == n).unwrap().clone();
    for (a, b) in with.iter().zip(&without).take(5) {
        let (sa, pa, sb, pb) = (score(a, "screw"), score(a, "plate"), score(b, "screw"), score(b, "plate"));
        assert_eq!((sa.log_likelihood, pa.log_likelihood), (sb.log_likelihood, pb.log_likelihood));
        let odds = (sa.posterior / pa.posterior) / (sb.posterior / pb.posterior);
        assert!((odds / prior_odds - 1.0).abs() < 1e-6, "odds ratio {odds} vs the prior's {prior_odds}");
    }
    assert!(score(&with[0], "screw").posterior > score(&without[0], "screw").posterior);
    // the same forecast, and the human reaches for a plate: recognised as a plate all the same
    let (recs, actions) = recognitions_after(ExecConfig::default(), 0.1, "plate");
    assert!(!recs.is_empty());
    assert_eq!(actions.len(), 1);
    assert_eq!(actions[0].interaction, "plate", "the movement overrules the prior");
    // a floor of 1 is the paper's uniform prior
    let (one, _) = recognitions_after(ExecConfig { task_prior_floor: Some(1.0), ..ExecConfig::default() }, 0.1, "screw");
    for (a, b) in one.iter().zip(&without) {
        assert!((score(a, "screw").posterior - score(b, "screw").posterior).abs() < 1e-12);
    }
}
