//! Demonstrations for the Interaction ProMPs, made the way a kinesthetic teacher would: the
//! simulated human reaches for the handover and the robot's hand, holding the part at its ready
//! posture, is guided at the same time to meet the human's hand (IK to the hand's final position, a
//! smooth joint trajectory), executed by the kinematic arm and recorded at the mocap rate.

use std::fmt::Write as _;
use std::path::Path;

use aip_msgs::{Purpose, RobotCommand};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::arm::KinematicArm;
use aip_cell::CellLayout;
use aip_cell::motions::min_jerk_trajectory;
use aip_cell::shipped::HUMAN_DOFS;

/// Options of [`generate`].
#[derive(Debug, Clone, PartialEq)]
pub struct DemoOptions {
    /// Demonstrations per interaction type.
    pub per_interaction: usize,
    /// Seed of everything random.
    pub seed: u64,
    /// Recording rate (Hz), as the mocap system's.
    pub rate: f64,
    /// Standard deviation of the marker noise (m).
    pub marker_noise: f64,
    /// Physics / control rate of the arm (Hz).
    pub control_rate: f64,
}

impl Default for DemoOptions {
    fn default() -> Self {
        DemoOptions { per_interaction: 20, seed: 1, rate: 100.0, marker_noise: 0.001, control_rate: 1000.0 }
    }
}

/// A standard normal draw (Box-Muller).
pub fn gauss(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// One recorded demonstration as CSV text (`t,wrist_x,wrist_y,wrist_z,<arm joints>`).
pub fn one_demo(layout: &CellLayout, interaction: &str, rng: &mut ChaCha8Rng, opts: &DemoOptions) -> Result<String, String> {
    let joints = layout.arm_joints();
    let q_pre = layout.ready(interaction)?;
    // redraw the (rare) reach whose end the arm cannot meet
    let mut last_err = String::new();
    for _ in 0..20 {
        let reach = layout.reach_model(interaction)?.sample(rng);
        let q_goal = match layout.handover_posture(interaction, &reach.end, &q_pre) {
            Ok(q) => q,
            Err(e) => {
                last_err = e;
                continue;
            }
        };
        let traj = min_jerk_trajectory(&joints, &q_pre, &q_goal, reach.duration, opts.rate.max(50.0));
        let dof = layout.dof();
        let mut q0 = vec![0.0; layout.model.movable_joints().len()];
        q0[..dof].copy_from_slice(&q_pre);
        let mut arm = KinematicArm::new(&layout.model, Some(&q0));
        let cmd = RobotCommand {
            id: 0,
            revision: 0,
            purpose: Purpose::Handover,
            step: 0,
            part: String::new(),
            start: 0.0,
            trajectory: traj,
            grasp: None,
        };
        if let Err(e) = arm.command(cmd) {
            last_err = e;
            continue;
        }
        let mut header = String::from("t");
        for n in HUMAN_DOFS.iter().map(|s| s.to_string()).chain(joints.iter().cloned()) {
            write!(header, ",{n}").unwrap();
        }
        let mut out = header + "\n";
        let dt = 1.0 / opts.control_rate;
        let per_sample = (opts.control_rate / opts.rate).round().max(1.0) as usize;
        let steps = (reach.duration * opts.control_rate).ceil() as usize;
        for k in 0..=steps {
            let now = k as f64 * dt;
            arm.step(now, if k == 0 { 0.0 } else { dt });
            if k % per_sample != 0 {
                continue;
            }
            let w = reach.position(now);
            write!(out, "{now:.3}").unwrap();
            for d in 0..3 {
                write!(out, ",{:.6}", w[d] + opts.marker_noise * gauss(rng)).unwrap();
            }
            for q in &arm.q[..dof] {
                write!(out, ",{q:.6}").unwrap();
            }
            out.push('\n');
        }
        return Ok(out);
    }
    Err(format!("{interaction}: no reachable handover in 20 draws: {last_err}"))
}

/// Writes `dir/<interaction>/demo_NNN.csv` for every interaction type of the toolbox, calling
/// `progress(done, total)` after each file.
pub fn generate(
    layout: &CellLayout,
    opts: &DemoOptions,
    dir: &Path,
    mut progress: impl FnMut(usize, usize, &Path),
) -> Result<usize, String> {
    let mut kinds: Vec<String> = layout.toolbox.interactions.values().cloned().collect();
    kinds.sort();
    kinds.dedup();
    let total = kinds.len() * opts.per_interaction;
    let mut done = 0;
    for (ki, kind) in kinds.iter().enumerate() {
        let sub = dir.join(kind);
        std::fs::create_dir_all(&sub).map_err(|e| format!("{}: cannot create: {e}", sub.display()))?;
        // one stream per interaction type, so that adding demonstrations of one type does not
        // change the other's
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed.wrapping_mul(1000).wrapping_add(ki as u64));
        for i in 0..opts.per_interaction {
            let csv = one_demo(layout, kind, &mut rng, opts)?;
            let path = sub.join(format!("demo_{i:03}.csv"));
            std::fs::write(&path, csv).map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
            done += 1;
            progress(done, total, &path);
        }
    }
    Ok(done)
}
