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

/// The error and its causes joined by ": ", leaving out a cause whose text
/// the message already ends with (library errors often name their source).
fn message(err: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in err.chain() {
        let part = cause.to_string();
        if text.ends_with(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}
