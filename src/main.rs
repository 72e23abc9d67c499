//! The `saqa` command: parse, run, map the outcome to an exit code.

fn main() -> std::process::ExitCode {
    match saqa::cli::run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("saqa: error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
