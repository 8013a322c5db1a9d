//! `savo-sweep`: the command line over the savo library (`savo::cli`).

fn main() -> std::process::ExitCode {
    savo::cli::main()
}
