fn main() -> std::process::ExitCode {
    aip_arm_sim::service::main_entry()
}
