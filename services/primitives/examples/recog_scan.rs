//! Scans recognition settings over the shipped users (kinematic cell, anticipative):
//! counts handovers whose pre-trigger was right but that waited longer than reacting would.
use aip_arm_sim::cell::CellLayout;
use aip_arm_sim::world::{World, WorldConfig};
use aip_core::ipromp::TrainOptions;
use aip_core::lookup::{Init, LookupTable};
use aip_core::model::Model;
use aip_primitives::executive::{ExecConfig, Executive};
use std::path::Path;
fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let sets = aip_core::demos::read_demo_dir(&root.join("data/demos")).unwrap();
    let human: Vec<String> = ["wrist_x", "wrist_y", "wrist_z"].iter().map(|s| s.to_string()).collect();
    let robot: Vec<String> = (1..=7).map(|i| format!("lwr_a{i}")).collect();
    let model = Model::train(&sets, &human, &robot, &TrainOptions::default()).unwrap();
    let table = LookupTable::from_path(&root.join("data/sequences.txt"), None).unwrap();
    for (conf, minf, noise) in
        [(0.9, 0.15, 1e-4), (0.95, 0.2, 1e-4), (0.9, 0.25, 1e-4), (0.95, 0.3, 1e-4), (0.9, 0.2, 4e-4), (0.95, 0.25, 4e-4)]
    {
        let mut bad = 0;
        let mut n = 0;
        let mut decide_frac = vec![];
        for u in 0..table.rows() {
            let mut world = World::new(WorldConfig { seed: 1 + u as u64, ..WorldConfig::default() }, table.row(u).unwrap()).unwrap();
            let cfg = ExecConfig { confidence: conf, min_fraction: minf, observation_noise: noise, ..ExecConfig::default() };
            let mut exec = Executive::new(cfg, CellLayout::default_cell(), model.clone(), table.clone()).unwrap();
            let r = aip_primitives::harness::run(&mut world, &mut exec, Some((&table, Init::MostFrequent)), 4000.0);
            for s in &r.steps {
                n += 1;
                let reactive = if s.report.interaction == "plate" { 27.5 } else { 31.5 };
                if s.report.correct && s.wait() > reactive {
                    bad += 1;
                }
                decide_frac.push(s.report.requested_at);
            }
        }
        println!("confidence {conf} min_fraction {minf} noise {noise}: {bad} of {n} right pre-triggers waited longer than reacting");
    }
}
