//! Prints what the executive and the simulated cell do, step by step:
//! `cargo run --release -p aip-primitives --example exec_trace -- [reactive|anticipative] [USER]`.

use aip_arm_sim::cell::CellLayout;
use aip_arm_sim::world::{World, WorldConfig};
use aip_core::ipromp::TrainOptions;
use aip_core::lookup::{Init, LookupTable};
use aip_core::model::Model;
use aip_msgs::CommandState;
use aip_primitives::executive::{ExecConfig, Executive, Mode, Output};
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mode: Mode = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(Mode::Anticipative);
    let user: usize = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(19);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let sets = aip_core::demos::read_demo_dir(&root.join("data/demos")).unwrap();
    let human: Vec<String> = ["wrist_x", "wrist_y", "wrist_z"].iter().map(|s| s.to_string()).collect();
    let robot: Vec<String> = (1..=7).map(|i| format!("lwr_a{i}")).collect();
    let model = Model::train(&sets, &human, &robot, &TrainOptions::default()).unwrap();
    let table = LookupTable::from_path(&root.join("data/sequences.txt"), None).unwrap();
    let scenario = table.row(user).unwrap();
    println!("user {user}: {}", scenario.join(" "));
    let mut world = World::new(WorldConfig::default(), scenario).unwrap();
    let limit: f64 = std::env::var("UNTIL").ok().and_then(|v| v.parse().ok()).unwrap_or(400.0);
    let early = std::env::var("EARLY").is_ok();
    let cfg = if early {
        ExecConfig { mode, confidence: 0.5, min_fraction: 0.0, min_samples: 1, ..ExecConfig::default() }
    } else {
        ExecConfig { mode, ..ExecConfig::default() }
    };
    let mut exec = Executive::new(cfg, CellLayout::default_cell(), model, table.clone()).unwrap();
    let mut queue = vec![];
    let mut history: Vec<String> = vec![];
    let p = table.predict::<String>(&[], Init::MostFrequent).unwrap();
    let wire = |p: &aip_core::Prediction, k: usize| aip_msgs::Prediction {
        stamp: 0.0,
        history_len: k as u32,
        next: p.next.clone(),
        sequence: p.sequence.clone(),
        row: None,
        distance: None,
        confidence: p.confidence,
    };
    queue.extend(exec.on_prediction(&wire(&p, 0), 0.0));
    while world.now() < limit && !world.finished() {
        let out = world.step();
        exec.on_joints(&world.arm_q());
        for s in &out.status {
            if !matches!(s.state, CommandState::Progress { .. }) {
                println!("{:8.3} status {} {:?}", world.now(), s.id, s.state);
            }
            queue.extend(exec.on_status(s));
        }
        if let Some(w) = &out.wrist {
            queue.extend(exec.on_wrist(w));
        }
        for e in &out.events {
            println!("{:8.3} world {e:?}", world.now());
        }
        if std::env::var("DIST").is_ok() && ((world.now() * 1000.0).round() as u64).is_multiple_of(2000) {
            println!(
                "{:8.3} wrist {:?} grasp {:?} dist {:.3}",
                world.now(),
                world.wrist().as_slice(),
                world.grasp_position().as_slice(),
                (world.wrist() - world.grasp_position()).norm()
            );
        }
        while !queue.is_empty() {
            let o = queue.remove(0);
            match &o {
                Output::Command(c) => {
                    let st = world.command(c.clone());
                    println!("{:8.3} command {} {:?} {} -> {:?}", world.now(), c.id, c.purpose, c.part, st.state);
                }
                Output::Action(a) => {
                    println!("{:8.3} action step {} {} ({}), predicted {:?}", world.now(), a.step, a.label, a.interaction, a.predicted);
                    history.truncate(a.step as usize);
                    history.push(a.label.clone());
                    let p = table.predict(&history, Init::MostFrequent).unwrap();
                    queue.extend(exec.on_prediction(&wire(&p, history.len()), a.stamp));
                }
                Output::Recognition(_) => {}
                Output::Handover(h) => println!("{:8.3} handover {h:?}", world.now()),
            }
        }
    }
}
