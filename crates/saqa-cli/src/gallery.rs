//! `saqa gallery QA.jsonl --out DIR`: a static HTML page of a run.

use std::path::PathBuf;

use super::dataset::DatasetArgs;
use saqa::gallery::{GalleryError, gallery};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run's qa.jsonl.
    qa: PathBuf,
    /// Output folder (index.html and img/), replaced as a whole.
    #[arg(long)]
    out: PathBuf,
    /// Pairs shown per task (chosen by --seed).
    #[arg(long, default_value_t = saqa::gallery::DEFAULT_PER_TASK)]
    per_task: usize,
    #[arg(long, default_value_t = saqa::seed::DEFAULT_SEED)]
    seed: u64,
    /// The dataroot the run read (default: the bundled example data).
    #[command(flatten)]
    dataset: DatasetArgs,
    /// OpenLane-V2 root for the lanes in the bird's-eye views (default: the
    /// bundled one with the bundled data).
    #[arg(long)]
    openlane: Option<PathBuf>,
    /// Replace OUT even when it is a non-empty folder saqa did not write.
    #[arg(long)]
    force: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut options = args.dataset.open_options();
    options.openlane = args.openlane.clone();
    let source = saqa::source::Source::open(&options)?;
    let summary = gallery(
        &args.qa,
        &source.db,
        source.openlane.as_deref(),
        &args.out,
        args.per_task,
        args.seed,
        args.force,
    )
    .map_err(|e| match &e {
        GalleryError::Output(f) => super::force_advice(f).unwrap_or(e.into()),
        _ => e.into(),
    })?;
    let per_task: Vec<String> = summary
        .per_task
        .iter()
        .map(|(t, n)| format!("{} {n}", t.code()))
        .collect();
    println!(
        "{} pairs ({}), {} pictures -> {}",
        summary.pairs,
        per_task.join(", "),
        summary.pictures,
        args.out.join("index.html").display()
    );
    Ok(())
}
