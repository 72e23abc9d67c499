//! `saqa export`: an existing run's `qa.jsonl` in a trainer's layout, without
//! regenerating.

use std::path::PathBuf;

use saqa::generate::Format;
use saqa::generate::trainer::ImageRoot;
use saqa::generate::trainer::{ExportError, export};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run's qa.jsonl (rendered image paths are relative to its folder).
    qa: PathBuf,
    /// The layout: llava, sharegpt (LLaMA-Factory), internvl or qwen; or
    /// shards holding the images: webdataset or parquet.
    #[arg(long, value_parser = crate::named::<Format>(&saqa::generate::trainer::EXPORT_FORMATS))]
    format: Format,
    /// The size a shard may reach (webdataset, parquet only; default 1G):
    /// a byte count with an optional unit, K/M/G/T in powers of 1000 (64K =
    /// 64000 bytes) or KiB/MiB/GiB/TiB in powers of 1024; at least 64 KiB.
    #[arg(long, value_parser = saqa::generate::shards::parse_size)]
    shard_size: Option<u64>,
    /// Output folder for the layout's files, replaced as a whole (as
    /// `generate --out`); it must not hold the run or the dataroot.
    #[arg(long)]
    out: PathBuf,
    /// The dataroot the run read (original image paths are relative to it).
    /// Default: the bundled example data, fixtures/nuscenes.
    #[arg(long)]
    dataroot: Option<PathBuf>,
    /// The dataroot's table folder, e.g. v1.0-trainval (a shard format reads
    /// the cameras' sizes from it). Default: the only one there.
    #[arg(long)]
    version: Option<String>,
    /// Where the written image paths are rooted (trainer layouts only): OUT
    /// (default), a folder, or `absolute`.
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
    let shard_size = saqa::generate::shards::check_export_options(
        args.format,
        args.image_root.is_some(),
        args.shard_size,
    )
    .map_err(anyhow::Error::msg)?;
    let summary = if args.format.is_shards() {
        saqa::generate::shards::export_shards(
            &args.qa,
            &dataroot,
            args.version.as_deref(),
            args.format,
            &args.out,
            args.force,
            shard_size,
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
    for note in &summary.notes {
        eprintln!("note: {note}");
    }
    if summary.unresolved > 0 {
        eprintln!(
            "warning: {} image paths do not resolve to their file from the image root (written as asked)",
            summary.unresolved
        );
    }
    Ok(())
}
