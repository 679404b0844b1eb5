//! Prints the event stream of two purely reactive handovers in the simulated cell:
//! `cargo run -p aip-arm-sim --example reactive_trace`.
use aip_arm_sim::scripted::ReactiveDriver;
use aip_arm_sim::world::{World, WorldConfig};
fn main() {
    let fidelity = if std::env::args().any(|a| a == "physics") {
        aip_arm_sim::world::Fidelity::Physics
    } else {
        aip_arm_sim::world::Fidelity::Kinematic
    };
    let cfg = WorldConfig { fidelity, work_time: (3.0, 6.0), ..WorldConfig::default() };
    let mut world =
        World::new(cfg, std::env::var("SEQ").unwrap_or("FP SP SC SC FP".into()).split_whitespace().map(String::from).collect()).unwrap();
    let mut d = ReactiveDriver::new(Default::default());
    while world.now() < 2000.0 {
        let out = world.step();
        for s in &out.status {
            if !matches!(s.state, aip_msgs::CommandState::Progress { .. }) {
                println!("{:.3} status {} {:?}", world.now(), s.id, s.state);
            }
        }
        for e in &out.events {
            println!("{:.3} {:?} dist {:.3}", world.now(), e, (world.wrist() - world.grasp_position()).norm());
        }
        d.on_step(&mut world, &out).unwrap();
    }
}
