//! The `saqa` command: parse, run, map the outcome to an exit code.

fn main() -> std::process::ExitCode {
    match saqa::cli::run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            let mut text = message(&err);
            // Library errors name no flags; the CLI adds its advice.
            if err.chain().any(|c| {
                matches!(
                    c.downcast_ref::<saqa::splits::SplitError>(),
                    Some(saqa::splits::SplitError::Missing { .. })
                )
            }) {
                text.push_str(" (pass it with --splits FILE)");
            }
            eprintln!("saqa: error: {text}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn message(err: &anyhow::Error) -> String {
    saqa::error_message(err.as_ref())
}
