//! `saqa export`: an existing run's `qa.jsonl` in a trainer's layout, without
//! regenerating.

use std::path::PathBuf;

use saqa::generate::trainer::{ExportError, export};
use saqa::generate::{Format, ImageRoot};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run's qa.jsonl (rendered image paths are relative to its folder).
    qa: PathBuf,
    /// The layout: llava, sharegpt (LLaMA-Factory), internvl or qwen; or
    /// shards holding the images: webdataset or parquet.
    #[arg(long, value_parser = crate::named::<Format>(&Format::NAMES))]
    format: Format,
    /// The size a shard may reach (webdataset, parquet): 1G, 500M, 64MiB, ...
    #[arg(long, default_value = "1G", value_parser = saqa::generate::shards::parse_size)]
    shard_size: u64,
    /// Output folder for the layout's files, replaced as a whole (as
    /// `generate --out`); it must not hold the run or the dataroot.
    #[arg(long)]
    out: PathBuf,
    /// The dataroot the run read (original image paths are relative to it).
    /// Default: the bundled example data, fixtures/nuscenes.
    #[arg(long)]
    dataroot: Option<PathBuf>,
    /// Where the written image paths are rooted: OUT (default), a folder, or
    /// `absolute`.
    #[arg(long, value_name = "DIR|absolute")]
    image_root: Option<ImageRoot>,
    /// Replace OUT even when it is a non-empty folder saqa did not write.
    #[arg(long)]
    force: bool,
    /// Write image paths that do not resolve to their file from the image
    /// root (say, for a layout of folders on another machine); they are
    /// counted and reported. Without it they are an error.
    #[arg(long)]
    allow_unresolved: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let dataroot = args
        .dataroot
        .clone()
        .unwrap_or_else(saqa::source::bundled_dataroot);
    let summary = if args.format.is_shards() {
        saqa::generate::shards::export_shards(
            &args.qa,
            &dataroot,
            args.format,
            &args.out,
            args.force,
            args.shard_size,
        )
    } else {
        export(
            &args.qa,
            &dataroot,
            args.format,
            &args.out,
            args.image_root.as_ref(),
            args.force,
            args.allow_unresolved,
        )
    }
    .map_err(|e| match &e {
        ExportError::Output(f) => super::force_advice(f).unwrap_or(e.into()),
        _ => e.into(),
    })?;
    println!(
        "{}: {} records -> {} in {}",
        args.qa.display(),
        summary.records,
        summary.files.join(", "),
        args.out.display()
    );
    if summary.unresolved > 0 {
        eprintln!(
            "warning: {} image paths do not resolve to their file from the image root (written as asked)",
            summary.unresolved
        );
    }
    Ok(())
}
