//! Checks eq. (7) on the cell: conditioned end posture vs the IK meeting posture for simulated reaches.
use aip_cell::CellLayout;
use aip_core::ipromp::{HumanObservation, InteractionPrimitive, TrainOptions};
use nalgebra::DMatrix;
use rand::SeedableRng;
use std::path::Path;
fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let sets = aip_core::demos::read_demo_dir(&root.join("data/demos")).unwrap();
    let human: Vec<String> = ["wrist_x", "wrist_y", "wrist_z"].iter().map(|s| s.to_string()).collect();
    let robot: Vec<String> = (1..=7).map(|i| format!("lwr_a{i}")).collect();
    let layout = CellLayout::default_cell();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for s in &sets {
        let p = InteractionPrimitive::train(&s.name, &human, &robot, &s.demos, &TrainOptions::default()).unwrap();
        for _ in 0..3 {
            let reach = layout.reach_model(&s.name).unwrap().sample(&mut rng);
            let n = (reach.duration * 1.4 * 100.0) as usize;
            let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
            let vals = DMatrix::from_fn(n, 3, |i, j| reach.position(t[i])[j]);
            let obs = HumanObservation { t: t.clone(), values: vals };
            {
                // the paper's coordination: condition on where the hand is now (the end of the reach)
                let obs1 = HumanObservation { t: vec![p.duration.mean], values: DMatrix::from_fn(1, 3, |_, j| reach.end[j]) };
                let (_, post) = p.condition(&obs1, None).unwrap();
                let traj = p.robot_trajectory(&post, p.duration.mean, 11);
                let qend: Vec<f64> = (0..7).map(|j| traj.mean[(10, j)]).collect();
                let pend = layout.arm.forward(&qend).translation.vector;
                let want = reach.end + layout.handover_offset(&s.name).unwrap();
                println!("{} end-only: err {:.3}", s.name, (pend - want).norm());
            }
            for dur in [None, Some(reach.duration)] {
                let (_, post) = p.condition(&obs, dur).unwrap();
                let traj = p.robot_trajectory(&post, p.duration.mean, 11);
                let qend: Vec<f64> = (0..7).map(|j| traj.mean[(10, j)]).collect();
                let pend = layout.arm.forward(&qend).translation.vector;
                let want = reach.end + layout.handover_offset(&s.name).unwrap();
                println!(
                    "{} dur {:?} (true {:.2}): end {:?} want {:?} err {:.3}",
                    s.name,
                    dur,
                    reach.duration,
                    pend.as_slice(),
                    want.as_slice(),
                    (pend - want).norm()
                );
            }
        }
    }
}
