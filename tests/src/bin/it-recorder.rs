fn main() -> std::process::ExitCode {
    aip_recorder::main_entry()
}
