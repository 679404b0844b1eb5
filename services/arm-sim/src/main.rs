//! `aip-arm-sim`: see `aip_arm_sim::service`.

fn main() -> std::process::ExitCode {
    aip_arm_sim::service::main_entry()
}
