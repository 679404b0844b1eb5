//! The simulated cell as a zenoh service: steps the [`World`] against the wall clock
//! (`--time-scale`), executes `robot/command`, and publishes `clock`, `human/wrist`,
//! `robot/joint_state` and `robot/status`. A real robot driver plus a mocap bridge replace it
//! by serving the same keys.

use std::future::Future;
use std::time::{Duration, Instant};

use aip_cell::CellFiles;
use aip_msgs::{Clock, CommandState, RobotCommand, RobotStatus, SimEvent, SimEventKind, topics};
use aip_node::{Node, NodeArgs, Outbox};
use anyhow::{Result, anyhow, bail};
use clap::Parser;

use crate::scenario::{HumanArgs, ScenarioArgs};
use crate::world::{Event, Fidelity, World, WorldConfig};

/// `aip-arm-sim` options.
#[derive(Parser, Debug, Clone)]
#[command(name = "aip-arm-sim", version, about = "aip simulated cell: arm + hand, toolbox, human coworker")]
pub struct Config {
    /// Arm fidelity: physics (rapier) or kinematic.
    #[arg(long, env = "AIP_FIDELITY", default_value = "physics")]
    pub fidelity: Fidelity,
    /// Cell seconds per wall second (1 = real time), or `max`: as fast as the executive keeps
    /// up (see --max-ahead).
    #[arg(long, env = "AIP_TIME_SCALE", default_value = "1", value_parser = aip_cell::args::parse_time_scale)]
    pub time_scale: f64,
    /// Never step more than this far (cell s) past the cell time the executive last announced
    /// it has caught up with (`primitives/caught_up`), so that no command is judged late
    /// because wall time ran ahead of a busy executive; `inf` = never wait. Without word from
    /// an executive for 2 wall seconds the wall clock alone paces (at `--time-scale max`: it
    /// waits).
    #[arg(long, default_value_t = 0.25)]
    pub max_ahead: f64,
    /// What the human assembles.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// How the human paces the work.
    #[command(flatten)]
    pub human: HumanArgs,
    /// The robot and the task.
    #[command(flatten)]
    pub cell: CellFiles,
    /// Seed of the human's randomness.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Rate of `robot/joint_state` and `clock` (Hz).
    #[arg(long, default_value_t = 100.0)]
    pub state_rate: f64,
    /// Rate of `sim/scene`, the parts' and the human's true poses for 3D views (Hz; 0: none).
    #[arg(long, default_value_t = 10.0)]
    pub scene_rate: f64,
    /// Re-announce the state of the newest command this often (wall seconds), so that a
    /// status lost on the way (a router restart, a cut link) is not waited for forever.
    #[arg(long, default_value_t = 0.5)]
    pub status_every: f64,
    /// Zenoh and cell options.
    #[command(flatten)]
    pub node: NodeArgs,
}

/// The state of the newest command the arm took (rejections aside), re-announced periodically
/// with a fresh stamp: `robot/status` is a state, and a late reader gets it.
#[derive(Debug)]
pub struct Latched {
    every: Duration,
    last: Instant,
    status: Option<RobotStatus>,
}

impl Latched {
    /// Re-announces every `every`.
    pub fn new(every: Duration) -> Self {
        Latched { every, last: Instant::now(), status: None }
    }

    /// A status that went out: remembered if it is about the newest command.
    pub fn see(&mut self, s: &RobotStatus) {
        if matches!(s.state, CommandState::Rejected { .. }) {
            return;
        }
        if self.status.as_ref().is_none_or(|l| s.id >= l.id) {
            self.status = Some(s.clone());
        }
    }

    /// Time to re-announce (true at most once per period).
    pub fn due(&mut self) -> bool {
        if self.last.elapsed() >= self.every {
            self.last = Instant::now();
            true
        } else {
            false
        }
    }

    /// The remembered status, stamped `now`.
    pub fn again(&self, now: f64) -> Option<RobotStatus> {
        self.status.clone().map(|s| RobotStatus { stamp: now, ..s })
    }
}

/// Commands taken off zenoh but not yet handed to the arm, at most (the simulator takes them
/// before every step; the queue only fills when a flood outruns it, and then the reader waits).
pub const COMMAND_QUEUE: usize = 64;

/// Statuses and events queued for the publishing thread, at most (then the simulator waits,
/// and that wait gives way to SIGTERM).
pub const OUTBOX: usize = 256;

/// An executive that has made no progress this long (wall: its `primitives/caught_up` has not
/// advanced, for instance because the samples it waits for were lost while the router was
/// down) no longer holds the simulator back: the simulator goes on at the time scale (at
/// `max`: real time), so that new samples reach it, and is held again once it progresses.
pub const SILENT_AFTER: Duration = Duration::from_secs(2);

/// How far the simulator may step: the wall clock at the time scale, and never more than
/// `max_ahead` cell s past the cell time the executive has caught up with. The wall clock's
/// share is measured from the last time the executive held the simulator back, so that after
/// a slow stretch the cell does not rush to make up for it: the time scale is a ceiling.
#[derive(Debug, Clone)]
pub struct Pace {
    scale: f64,
    max_ahead: f64,
    created: Instant,
    /// Cell time and wall instant from which the wall clock paces.
    mark: (f64, Instant),
    /// Whether the executive held the simulator back at the last call.
    held: bool,
    /// The executive's newest announcement and when it last advanced.
    caught_up: Option<(f64, Instant)>,
}

impl Pace {
    /// Pacing at `scale` cell s per wall s (infinite: `max`), at most `max_ahead` cell s past
    /// the executive, starting at cell time 0 at `now`.
    pub fn new(scale: f64, max_ahead: f64, now: Instant) -> Self {
        Pace { scale, max_ahead, created: now, mark: (0.0, now), held: false, caught_up: None }
    }

    /// The executive has handled everything up to cell time `t` (heard at `now`). The same or
    /// an older time again is no progress.
    pub fn caught_up(&mut self, t: f64, now: Instant) {
        if t.is_finite() && self.caught_up.is_none_or(|(c, _)| t > c) {
            self.caught_up = Some((t, now));
        }
    }

    /// The executive's bound, if it holds: it progressed recently (at `max`, before anything
    /// is heard, `max_ahead` past 0 for the first [`SILENT_AFTER`]).
    fn bound(&self, now: Instant) -> Option<f64> {
        match self.caught_up {
            Some((t, at)) if now.duration_since(at) < SILENT_AFTER => Some(t + self.max_ahead),
            None if self.scale.is_infinite() && now.duration_since(self.created) < SILENT_AFTER => Some(self.max_ahead),
            _ => None,
        }
    }

    /// Whether the executive's bound is what holds the simulator at cell time `t`.
    pub fn waiting(&self, t: f64, now: Instant) -> bool {
        self.bound(now).is_some_and(|b| b <= t)
    }

    /// The cell time up to which to step now, the simulator being at cell time `t`.
    pub fn due(&mut self, t: f64, now: Instant) -> f64 {
        let bound = self.bound(now);
        if bound.is_none() && self.held {
            // the executive stopped progressing: the wall clock counts on from here
            self.mark = (t.max(self.mark.0), now);
        }
        // at `max`, with no executive progressing: real time
        let scale = match (self.scale.is_finite(), bound.is_some()) {
            (true, _) => self.scale,
            (false, true) => f64::INFINITY,
            (false, false) => 1.0,
        };
        let wall = if scale.is_finite() { self.mark.0 + now.duration_since(self.mark.1).as_secs_f64() * scale } else { f64::INFINITY };
        match bound {
            Some(b) if b < wall => {
                // held back: the wall clock counts on from the bound, reached about now
                self.mark = (b.max(t), now);
                self.held = true;
                b
            }
            _ => {
                self.held = false;
                wall
            }
        }
    }
}

/// Runs the cell on an open node until `shutdown` resolves.
pub async fn run(node: &Node, cfg: &Config, shutdown: impl Future<Output = ()>) -> Result<()> {
    if cfg.time_scale.is_nan() || cfg.time_scale <= 0.0 {
        bail!("--time-scale {}: must be a positive number or max", cfg.time_scale);
    }
    if cfg.max_ahead.is_nan() || cfg.max_ahead <= 0.0 {
        bail!("--max-ahead {}: must be a positive number of cell seconds (inf: never wait)", cfg.max_ahead);
    }
    let wcfg = cfg.human.apply(WorldConfig { fidelity: cfg.fidelity, seed: cfg.seed, ..WorldConfig::default() });
    let layout = cfg.cell.layout()?;
    let (_, labels) = cfg.scenario.load(&layout.toolbox)?;
    let mut world = World::with_layout(layout, wcfg, labels).map_err(|e| anyhow!(e))?;
    let commands = node.subscriber(topics::ROBOT_COMMAND).await?;
    let clock = node.publisher(topics::CLOCK).await?;
    let wrist = node.publisher(topics::HUMAN_WRIST).await?;
    let joints = node.publisher(topics::ROBOT_JOINT_STATE).await?;
    // the arm's answers and the cell's events never drop, so their puts can wait on a
    // congested link: they go out from a thread of their own, in order, and the simulator
    // and SIGTERM never wait on zenoh (see Outbox)
    let status = std::sync::Arc::new(node.publisher(topics::ROBOT_STATUS).await?);
    let events = std::sync::Arc::new(node.publisher(topics::SIM_EVENT).await?);
    let outbox = Outbox::new("arm-sim", OUTBOX)?;
    let scene = node.publisher(topics::SIM_SCENE).await?;
    if !(cfg.scene_rate >= 0.0 && cfg.scene_rate.is_finite()) {
        bail!("--scene-rate {}: must be a number of Hz >= 0", cfg.scene_rate);
    }
    let scene_every = (cfg.scene_rate > 0.0).then(|| ((1.0 / cfg.scene_rate) / world.dt()).round().max(1.0) as u64);
    let mut scene_seq = 0u64;
    let mut event_seq = 0u64;
    let mut latched = Latched::new(Duration::from_secs_f64(cfg.status_every));
    // bounded: commands are never dropped, so a flood waits here, then in zenoh's subscriber
    // queue, then at the publisher (commands are published with blocking congestion control)
    let (tx, mut rx) = tokio::sync::mpsc::channel::<RobotCommand>(COMMAND_QUEUE);
    let reader = tokio::spawn(async move {
        while let Some(c) = commands.recv().await {
            if tx.send(c).await.is_err() {
                break;
            }
        }
    });
    // only the newest caught-up time matters: a watch holds one value, never a queue
    let caught_up = node.subscriber(topics::PRIMITIVES_CAUGHT_UP).await?;
    let (ctx, mut crx) = tokio::sync::watch::channel::<Option<f64>>(None);
    let caught_up_reader = tokio::spawn(async move {
        while let Some(c) = caught_up.recv().await {
            if ctx.send(Some(c.t)).is_err() {
                break;
            }
        }
    });
    node.ready().await?;
    tracing::info!(fidelity = ?cfg.fidelity, time_scale = cfg.time_scale, "arm-sim running");
    let mut pace = Pace::new(cfg.time_scale, cfg.max_ahead, Instant::now());
    let mut waiting_since: Option<Instant> = None;
    // `clock` says 0 when not paced against the wall clock (`max`), as a replay says
    let announced_scale = if cfg.time_scale.is_finite() { cfg.time_scale } else { 0.0 };
    let state_every = ((1.0 / cfg.state_rate) / world.dt()).round().max(1.0) as u64;
    let mut ticks = 0u64;
    let mut clock_seq = 0u64;
    tokio::pin!(shutdown);
    loop {
        // step up to where the wall clock says cell time is, taking the commands that arrived
        // before every step (so that a late batch of steps does not delay them), for at most
        // ~20 ms of wall time per round
        if crx.has_changed().unwrap_or(false)
            && let Some(t) = *crx.borrow_and_update()
        {
            pace.caught_up(t, Instant::now());
        }
        let due = pace.due(world.now(), Instant::now());
        if due < world.now() + world.dt() && pace.waiting(world.now(), Instant::now()) {
            let since = *waiting_since.get_or_insert_with(Instant::now);
            if since.elapsed() > Duration::from_secs(5) {
                tracing::warn!(t = world.now(), "held back by a slow executive (primitives/caught_up) for 5 s");
                waiting_since = Some(Instant::now());
            }
        } else {
            waiting_since = None;
        }
        // the round races the shutdown: a publication that waits (a congested link, a
        // router going away) must not keep SIGTERM from stopping the simulator
        let round = async {
            let started = Instant::now();
            loop {
                while let Ok(c) = rx.try_recv() {
                    let (id, purpose) = (c.id, c.purpose);
                    let st = world.command(c);
                    match &st.state {
                        CommandState::Rejected { reason } => tracing::warn!(id, ?purpose, %reason, "command rejected"),
                        _ => tracing::debug!(id, ?purpose, "command accepted"),
                    }
                    latched.see(&st);
                    outbox.put(&status, st).await?;
                }
                if world.now() + world.dt() > due || started.elapsed() > Duration::from_millis(20) {
                    break;
                }
                let out = world.step();
                ticks += 1;
                for s in out.status {
                    latched.see(&s);
                    outbox.put(&status, s).await?;
                }
                if let Some(w) = &out.wrist {
                    wrist.put(w).await?;
                }
                for e in &out.events {
                    event_seq += 1;
                    outbox.put(&events, sim_event(e, event_seq)).await?;
                    match e {
                        Event::ReachStarted { step, label, .. } => {
                            tracing::info!(step, %label, t = world.now(), "the human reaches for the next part")
                        }
                        Event::Delivered { step, label, wanted, requested_at, at } => {
                            tracing::info!(step, %label, %wanted, wait = at - requested_at, "part delivered")
                        }
                        Event::Finished { .. } => tracing::info!("the human has every part"),
                        Event::AskedAgain { step, label, waited, .. } => {
                            tracing::warn!(step, %label, waited, "nothing brought: the human asks again")
                        }
                        other => tracing::debug!(?other, "cell event"),
                    }
                }
                if ticks.is_multiple_of(state_every) {
                    let js = world.joint_state();
                    joints.put(&js).await?;
                    clock_seq += 1;
                    clock.put(&Clock { t: world.now(), time_scale: announced_scale, seq: clock_seq }).await?;
                }
                if scene_every.is_some_and(|n| ticks.is_multiple_of(n)) {
                    scene_seq += 1;
                    scene.put(&world.scene(scene_seq)).await?;
                }
            }
            if latched.due()
                && let Some(l) = latched.again(world.now())
            {
                outbox.put(&status, l).await?;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
            anyhow::Ok(())
        };
        tokio::select! {
            biased;
            _ = &mut shutdown => break,
            r = round => r?,
        }
    }
    reader.abort();
    caught_up_reader.abort();
    if let Err(e) = outbox.close(Duration::from_secs(2)).await {
        tracing::warn!("{e:#}");
    }
    let (steps, at_rest) = world.steps();
    tracing::info!(t = world.now(), rejected = node.rejected.get(), steps, at_rest, "arm-sim stopped");
    Ok(())
}

/// The wire form of a cell event (`sim/event`).
pub fn sim_event(e: &Event, seq: u64) -> SimEvent {
    let (stamp, event) = match e.clone() {
        Event::ReachStarted { step, label, interaction, at } => (at, SimEventKind::ReachStarted { step: step as u32, label, interaction }),
        Event::Grasped { label, at } => (at, SimEventKind::Grasped { label }),
        Event::GraspMissed { label, at } => (at, SimEventKind::GraspMissed { label }),
        Event::Delivered { step, label, wanted, requested_at, at } => {
            (at, SimEventKind::Delivered { step: step as u32, label, wanted, requested_at })
        }
        Event::PutBack { label, at } => (at, SimEventKind::PutBack { label }),
        Event::Finished { at } => (at, SimEventKind::Finished),
        Event::AskedAgain { step, label, waited, at } => (at, SimEventKind::AskedAgain { step: step as u32, label, waited_s: waited }),
    };
    SimEvent { stamp, seq, event }
}

/// The binary: parse, open the node, run until SIGINT / SIGTERM, close cleanly.
pub fn main_entry() -> std::process::ExitCode {
    let cfg = Config::parse();
    aip_node::serve("arm-sim", &cfg.node, async |node| run(node, &cfg, aip_node::shutdown_signal()).await)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn st(id: u64, state: CommandState) -> RobotStatus {
        RobotStatus { stamp: id as f64, id, revision: 0, state }
    }

    #[test]
    fn the_simulator_runs_at_the_time_scale_and_never_more_than_max_ahead_past_the_executive() {
        let t0 = Instant::now();
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        let mut p = Pace::new(10.0, 0.25, t0);
        // no executive heard: the wall clock alone
        assert!((p.due(0.0, at(1.0)) - 10.0).abs() < 1e-9);
        // the executive has handled up to 2 s: at most 2.25
        p.caught_up(2.0, at(1.0));
        assert!((p.due(2.0, at(1.0)) - 2.25).abs() < 1e-9);
        assert!(p.waiting(2.25, at(1.0)));
        // it catches up to 5 s at wall 1.1: from the 2.25 reached, the time scale again, not a
        // rush to where the wall clock would have been
        p.caught_up(5.0, at(1.1));
        assert!((p.due(2.25, at(1.1)) - 3.25).abs() < 1e-6, "{}", p.due(2.25, at(1.1)));
        // an older announcement does not move the bound back
        p.caught_up(1.0, at(1.1));
        assert!((p.due(3.0, at(1.1)) - 3.25).abs() < 1e-6);
        // the same announcement again is no progress: after SILENT_AFTER without any (the
        // samples it waits for lost while the router was down) the wall clock alone again,
        // counting on from where the simulator was held, at the time scale
        assert!((p.due(3.25, at(1.5)) - 5.25).abs() < 1e-9, "held at 5.25");
        p.caught_up(5.0, at(2.0));
        let late = 1.1 + SILENT_AFTER.as_secs_f64() + 0.1;
        assert!((p.due(5.25, at(late)) - 5.25).abs() < 1e-9);
        assert!((p.due(5.25, at(late + 0.1)) - 6.25).abs() < 1e-6);
        assert!(!p.waiting(6.25, at(late + 0.1)));
        // progress again: held again
        p.caught_up(6.0, at(late + 0.2));
        assert!((p.due(6.25, at(late + 0.2)) - 6.25).abs() < 1e-9);
        assert!(p.waiting(6.25, at(late + 0.2)));
    }

    #[test]
    fn at_max_the_simulator_waits_for_the_executive_and_goes_on_in_real_time_when_it_makes_no_progress() {
        let t0 = Instant::now();
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        let mut p = Pace::new(f64::INFINITY, 0.25, t0);
        assert_eq!(p.due(0.0, at(1.0)), 0.25, "nothing heard yet: no further than max-ahead past 0");
        p.caught_up(100.0, at(1.0));
        assert_eq!(p.due(0.25, at(1.0)), 100.25);
        assert!(p.waiting(100.25, at(2.0)));
        // an executive that makes no progress: real time, so that new samples reach it
        assert_eq!(p.due(100.25, at(500.0)), 100.25);
        assert!((p.due(100.25, at(501.0)) - 101.25).abs() < 1e-6);
        // never waiting: inf
        let mut free = Pace::new(f64::INFINITY, f64::INFINITY, t0);
        free.caught_up(1.0, at(0.0));
        assert_eq!(free.due(0.0, at(0.0)), f64::INFINITY);
    }

    #[test]
    fn the_newest_command_s_state_is_announced_again_with_a_fresh_stamp() {
        let mut l = Latched::new(Duration::from_millis(0));
        assert_eq!(l.again(1.0), None);
        l.see(&st(3, CommandState::Accepted));
        l.see(&st(3, CommandState::Done));
        // an older command's news, and a rejection, do not replace it
        l.see(&st(2, CommandState::Aborted { reason: "replaced".into() }));
        l.see(&st(4, CommandState::Rejected { reason: "limit".into() }));
        assert_eq!(l.again(9.5), Some(RobotStatus { stamp: 9.5, id: 3, revision: 0, state: CommandState::Done }));
        l.see(&st(5, CommandState::Progress { fraction: 0.5 }));
        assert_eq!(l.again(10.0).unwrap().id, 5);
        assert!(l.due());
        let mut slow = Latched::new(Duration::from_secs(3600));
        assert!(!slow.due());
    }
}
