//! `saqa combine`: the outputs of a run's scene shards made into the run's output.

use std::path::PathBuf;

use saqa::generate::combine::{CombineError, combine};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The parts: the output folders of `generate --shard 0/N` ... `--shard
    /// N-1/N` of one run, in shard order.
    #[arg(required = true)]
    parts: Vec<PathBuf>,
    /// Output folder, replaced as a whole when complete (as `generate
    /// --out`); it must not hold a part.
    #[arg(long)]
    out: PathBuf,
    /// Replace OUT even when it is a non-empty folder saqa did not write.
    #[arg(long)]
    force: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let summary = combine(&args.parts, &args.out, args.force).map_err(|e| match &e {
        CombineError::Folder(f) => super::force_advice(f).unwrap_or(e.into()),
        _ => e.into(),
    })?;
    let shards = saqa::generate::Format::from_name(&summary.format).is_some_and(|f| f.is_shards());
    let what = if shards { "shards" } else { "images" };
    println!(
        "{} parts ({}): {} records, {} {what} in {}",
        summary.parts,
        summary.format,
        summary.records,
        summary.files,
        args.out.display()
    );
    if summary.copied > 0 {
        println!(
            "note: {} of the {what} were copied (a hard link was not possible: another file system?)",
            summary.copied
        );
    }
    Ok(())
}
