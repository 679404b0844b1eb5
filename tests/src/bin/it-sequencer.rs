fn main() -> std::process::ExitCode {
    aip_sequencer::main_entry()
}
