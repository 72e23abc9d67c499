//! The command line: clap arguments, validated into typed configs, one file
//! per subcommand. The only place in the crate that prints.
//!
//! Doc comments here are the `--help` text, where `<PLACEHOLDERS>` are meant.
#![allow(rustdoc::invalid_html_tags)]

mod bench;
mod dataset;
mod eval;
mod export;
mod gallery;
mod generate;
mod inspect;
mod show;
mod stats;
mod synth;
#[cfg(feature = "model")]
pub mod train;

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
    /// Write a generated qa.jsonl in a trainer's layout (LLaVA, LLaMA-Factory, InternVL, Qwen-VL).
    Export(export::Args),
    /// A static HTML page to browse a run: stats, and per task pairs with their pictures.
    Gallery(gallery::Args),
    /// Draw one pair (its camera images beside a bird's-eye view of the answer) as a PNG.
    Show(show::Args),
    /// Summarise a generated qa.jsonl: counts per task and class, answer distributions.
    Stats(stats::Args),
    /// Train the fusion-model demo: image only vs LiDAR injected through the gates.
    #[cfg(feature = "model")]
    Train(train::Args),
    /// Write the bundled example world (the `fixtures/` folder) in the real formats.
    Synth(synth::Args),
}

/// Parse the command line and run the subcommand (the `saqa` binary's `main`).
pub fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Bench(w) => bench::run(w),
        Command::Eval(w) => eval::run(w),
        Command::Generate(args) => generate::run(args),
        Command::Export(args) => export::run(args),
        Command::Gallery(args) => gallery::run(args),
        Command::Inspect(args) => inspect::run(args),
        Command::Show(args) => show::run(args),
        Command::Stats(args) => stats::run(args),
        Command::Synth(args) => synth::run(args),
        #[cfg(feature = "model")]
        Command::Train(args) => train::run(args),
    }
}

/// The CLI's advice for a folder saqa will not replace: `--force` (the
/// library's message names no flag).
fn force_advice(e: &crate::output::FolderError) -> Option<anyhow::Error> {
    matches!(e, crate::output::FolderError::Foreign { .. })
        .then(|| anyhow::anyhow!("{e}; pass --force to replace it (its contents are deleted)"))
}

/// Notes on what the OpenLane-V2 frames read held that saqa does not use.
fn print_openlane_notes(index: &crate::openlane::SubsetIndex) {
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
