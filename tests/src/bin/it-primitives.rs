fn main() -> std::process::ExitCode {
    aip_primitives::service::main_entry()
}
