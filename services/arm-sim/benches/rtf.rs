//! Real-time factor of the physics arm at 1 kHz on one core, next to pybullet stepping its
//! bundled KUKA iiwa at 1 kHz with position control (measured in the same run, when pybullet is
//! installed), and our sim on that same iiwa URDF.
//!
//! `cargo bench -p aip-arm-sim --bench rtf` prints one line per simulator: the median time per
//! step over 20 blocks of 1,000 steps, and the real-time factor (1 ms / step time). pybullet
//! and ours on its URDF run in [`ROUNDS`] alternated rounds (pybullet, ours, pybullet, ...): their lines
//! give the median over the rounds, and a last line the ratio per round.

use std::process::Command;
use std::time::Instant;

use aip_arm_sim::physics::{Gains, PhysicsArm};
use aip_cell::motions::min_jerk_trajectory;
use aip_cell::shipped::DEFAULT_URDF;
use aip_cell::{CellLayout, HOME};
use aip_core::kinematics::RobotModel;
use aip_msgs::{Purpose, RobotCommand};

const BLOCKS: usize = 20;
const STEPS: usize = 1000;
/// Rounds of the pybullet comparison, the two simulators alternated.
const ROUNDS: usize = 5;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median seconds per step of `arm` following a slow sinusoid-free min-jerk move back and forth.
fn time_arm(model: &RobotModel, urdf: &str, tip: &str, q0: &[f64], q1: &[f64]) -> f64 {
    let mut arm = PhysicsArm::new(model, urdf, tip, q0, Gains::default(), 1e-3).expect("build the physics arm");
    // every step solved, as pybullet's are (the arm moves all the time here anyway)
    arm.set_skip_at_rest(false);
    let chain = model.chain(tip).unwrap();
    let names = chain.joint_names();
    let n = names.len();
    let mut blocks = Vec::new();
    let mut now = 0.0;
    let mut forward = true;
    for b in 0..=BLOCKS {
        if arm.active().is_none() {
            let cur: Vec<f64> = arm.q[..n].to_vec();
            let goal = if forward { &q1[..n] } else { &q0[..n] };
            forward = !forward;
            let traj = min_jerk_trajectory(&names, &cur, goal, 3.0, 100.0);
            let _ = arm.command(RobotCommand {
                id: b as u64,
                revision: 0,
                purpose: Purpose::PreGrasp,
                step: 0,
                part: String::new(),
                start: now,
                trajectory: traj,
                grasp: None,
            });
        }
        let t0 = Instant::now();
        for _ in 0..STEPS {
            now += 1e-3;
            arm.step(now);
        }
        if b > 0 {
            blocks.push(t0.elapsed().as_secs_f64() / STEPS as f64);
        }
    }
    median(blocks)
}

fn report(name: &str, s: f64) {
    println!("{name:<58} {:>9.1} us/step {:>7.1}x real time", s * 1e6, 1e-3 / s);
}

const PYBULLET: &str = r#"
import time, statistics, pybullet as p, pybullet_data
p.connect(p.DIRECT)
p.setAdditionalSearchPath(pybullet_data.getDataPath())
p.setGravity(0, 0, -9.81)
p.setTimeStep(1e-3)
body = p.loadURDF("kuka_iiwa/model.urdf", useFixedBase=True)
n = p.getNumJoints(body)
blocks = []
for b in range(21):
    t0 = time.perf_counter()
    for k in range(1000):
        t = (b * 1000 + k) * 1e-3
        p.setJointMotorControlArray(body, list(range(n)), p.POSITION_CONTROL, targetPositions=[0.5 * ((t / 3.0) % 1.0)] * n)
        p.stepSimulation()
    if b > 0:
        blocks.append((time.perf_counter() - t0) / 1000)
print(statistics.median(blocks))
print(pybullet_data.getDataPath())
"#;

fn main() {
    // cargo bench passes --bench; nothing to parse
    let layout = CellLayout::default_cell();
    let mut q0 = vec![0.0; 18];
    q0[..7].copy_from_slice(&HOME);
    let mut q1 = q0.clone();
    q1[..7].copy_from_slice(&layout.pregrasp("plate").unwrap());
    println!("physics at 1 kHz, one thread, median of {BLOCKS} blocks of {STEPS} steps");
    report("aip arm-sim: lwr4_hand (7-DoF multibody + 11 finger joints)", time_arm(&layout.model, DEFAULT_URDF, "link7", &q0, &q1));

    // the whole cell: arm + hand, table, 17 parts, the human, a reactive robot at work (with
    // the cell's default of skipping the physics of an arm at rest: the figure is the world's
    // cost per step as the cell runs it)
    {
        use aip_arm_sim::scripted::ReactiveDriver;
        use aip_arm_sim::world::{Fidelity, World, WorldConfig};
        use aip_cell::Timings;
        for fidelity in [Fidelity::Physics, Fidelity::Kinematic] {
            let cfg = WorldConfig { fidelity, work_time: (2.0, 3.0), ..WorldConfig::default() };
            let scenario: Vec<String> = "FP SP SC SC FP SC SC BP MP SC SC BP SP SC SC SC SC".split(' ').map(String::from).collect();
            let mut world = World::new(cfg, scenario).unwrap();
            let mut driver = ReactiveDriver::new(Timings::default());
            let mut blocks = Vec::new();
            for b in 0..=BLOCKS {
                let t0 = Instant::now();
                for _ in 0..STEPS {
                    let out = world.step();
                    driver.on_step(&mut world, &out).unwrap();
                }
                if b > 0 {
                    blocks.push(t0.elapsed().as_secs_f64() / STEPS as f64);
                }
            }
            report(&format!("aip arm-sim world, {fidelity:?}: + table, 17 parts, human, robot"), median(blocks));
        }
    }

    // pybullet and ours on its URDF, alternated round by round, so that a host whose speed
    // drifts during the run (seen: 1.6x within minutes) slows both alike
    let py = || Command::new("python3").arg("-c").arg(PYBULLET).output();
    match py() {
        Ok(o) if o.status.success() => {
            let out = String::from_utf8_lossy(&o.stdout).to_string();
            let dir = out.lines().nth(1).unwrap_or_default().trim().to_string();
            let path = std::path::Path::new(&dir).join("kuka_iiwa/model.urdf");
            // pybullet's second line names its data folder; without it (another pybullet) there
            // is nothing to compare on
            let text = match std::fs::read_to_string(&path) {
                Ok(t) => t,
                Err(e) => return println!("{}: {e}: skipped the comparison (pybullet's data folder?)", path.display()),
            };
            let model = match RobotModel::from_urdf_str(&text, &path.display().to_string(), path.parent()) {
                Ok(m) => m,
                Err(e) => return println!("{}: {e}: skipped the comparison", path.display()),
            };
            let n = model.movable_joints().len();
            let (q0, q1) = (vec![0.0; n], vec![0.5; n]);
            let pybullet_step = |o: &std::process::Output| -> f64 {
                String::from_utf8_lossy(&o.stdout).lines().next().and_then(|l| l.trim().parse().ok()).unwrap_or(f64::NAN)
            };
            let (mut theirs, mut ours) = (vec![pybullet_step(&o)], vec![]);
            for round in 0..ROUNDS {
                if round > 0 {
                    match py() {
                        Ok(o) if o.status.success() => theirs.push(pybullet_step(&o)),
                        _ => theirs.push(f64::NAN),
                    }
                }
                ours.push(time_arm(&model, &text, "lbr_iiwa_link_7", &q0, &q1));
            }
            let ratios: Vec<f64> = theirs.iter().zip(&ours).map(|(t, o)| t / o).collect();
            report("pybullet 3.2.7: kuka_iiwa/model.urdf, position control", median(theirs));
            report("aip arm-sim: the same kuka_iiwa/model.urdf", median(ours));
            let each: Vec<String> = ratios.iter().map(|r| format!("{r:.2}")).collect();
            println!(
                "(both: the median of {ROUNDS} rounds, pybullet then ours in each) ratio of the steps, pybullet / aip, per round: {}; median {:.2}",
                each.join(" "),
                median(ratios)
            );
        }
        _ => println!("pybullet is not installed (pip install pybullet==3.2.7): skipped the comparison"),
    }
}
