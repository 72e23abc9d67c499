//! The `saqa` command: clap arguments turned into the library's typed
//! configs, one file per subcommand; the only code of saqa that prints.
//! `main` parses, runs and maps the outcome to an exit code in one place.
//!
//! Doc comments here are the `--help` text, where `<PLACEHOLDERS>` are meant.
#![allow(rustdoc::invalid_html_tags)]

mod bench;
mod combine;
mod dataset;
mod eval;
mod export;
mod gallery;
mod generate;
mod inspect;
mod show;
mod stats;
mod synth;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "saqa",
    version,
    about = "Spatial-aware QA for driving VLMs: nuScenes readers, SA-QA generation, evaluation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the ego-frame scene model of one keyframe as JSON.
    Inspect(inspect::Args),
    /// Build an evaluation benchmark (grounding, planning) for a split.
    #[command(subcommand)]
    Bench(bench::Which),
    /// Evaluate predictions (grounding, planning, language, qa).
    #[command(subcommand)]
    Eval(eval::Which),
    /// Generate the SA-QA pairs of a split (qa.jsonl, rendered images).
    Generate(generate::Args),
    /// Write a generated qa.jsonl in a trainer's layout (LLaVA, LLaMA-Factory, InternVL, Qwen-VL)
    /// or as shards (WebDataset, Parquet).
    Export(export::Args),
    /// Make the outputs of a run's scene shards (generate --shard K/N) into the run's output.
    Combine(combine::Args),
    /// A static HTML page to browse a run: stats, and per task pairs with their pictures.
    Gallery(gallery::Args),
    /// Draw one pair (its camera images beside a bird's-eye view of the answer) as a PNG.
    Show(show::Args),
    /// Summarise a generated qa.jsonl: counts per task and class, answer distributions.
    Stats(stats::Args),
    /// Train the fusion-model demo: image only vs LiDAR injected through the gates.
    #[cfg(feature = "model")]
    Train(saqa_cli::train::Args),
    /// Write the bundled example world (the `fixtures/` folder) in the real formats.
    Synth(synth::Args),
}

/// Parse the command line and run the subcommand.
fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Bench(w) => bench::run(w),
        Command::Eval(w) => eval::run(w),
        Command::Generate(args) => generate::run(args),
        Command::Export(args) => export::run(args),
        Command::Combine(args) => combine::run(args),
        Command::Gallery(args) => gallery::run(args),
        Command::Inspect(args) => inspect::run(args),
        Command::Show(args) => show::run(args),
        Command::Stats(args) => stats::run(args),
        Command::Synth(args) => synth::run(args),
        #[cfg(feature = "model")]
        Command::Train(args) => saqa_cli::train::run(args),
    }
}

/// A flag whose values are the names a library type parses (its `FromStr`),
/// listed in `--help`; the library owns the names and the parsing.
fn named<T>(names: &'static [&'static str]) -> impl clap::builder::TypedValueParser<Value = T>
where
    T: std::str::FromStr<Err = String> + Clone + Send + Sync + 'static,
{
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(names).try_map(|s: String| s.parse::<T>())
}

/// The CLI's advice for a folder saqa will not replace: `--force` (the
/// library's message names no flag).
fn force_advice(e: &saqa::output::FolderError) -> Option<anyhow::Error> {
    matches!(e, saqa::output::FolderError::Foreign { .. })
        .then(|| anyhow::anyhow!("{e}; pass --force to replace it (its contents are deleted)"))
}

/// Notes on what the OpenLane-V2 frames read held that saqa does not use.
fn print_openlane_notes(index: &saqa::openlane::SubsetIndex) {
    let notes = index.notes();
    if !notes.unknown_keys.is_empty() {
        let keys: Vec<String> = notes
            .unknown_keys
            .iter()
            .map(|(k, n)| format!("{k} (in {n} frames)"))
            .collect();
        eprintln!(
            "note: OpenLane-V2 frames hold keys saqa does not read, ignored: {}",
            keys.join(", ")
        );
    }
    if notes.without_annotation > 0 {
        eprintln!(
            "note: {} OpenLane-V2 frames have no annotation (test split): their samples have no lanes",
            notes.without_annotation
        );
    }
}

fn main() -> std::process::ExitCode {
    exit_quietly_on_a_closed_stdout();
    match run() {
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

/// `saqa stats qa.jsonl | head`: when the reader of stdout (or stderr) goes
/// away, stop as `cat` does (the status a shell gives a command SIGPIPE
/// ended, 141) instead of panicking with a backtrace inside `println!`.
fn exit_quietly_on_a_closed_stdout() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let text = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or_default();
        let printing = text.starts_with("failed printing to stdout")
            || text.starts_with("failed printing to stderr");
        if printing && text.contains("Broken pipe") {
            std::process::exit(141);
        }
        default(info);
    }));
}

fn message(err: &anyhow::Error) -> String {
    saqa::error_message(err.as_ref())
}
