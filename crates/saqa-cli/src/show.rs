//! `saqa show ID --qa QA.jsonl --out FILE.png`: one picture of a pair.

use std::path::PathBuf;

use anyhow::Context;

use super::dataset::DatasetArgs;
use saqa::generate::stats::read_qa;
use saqa::output::write_atomic;
use saqa::show::show_picture;
use saqa::source::keyframe_with_lanes;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The record id (e.g. SP-03-<sample_token>-0).
    id: String,
    /// The qa.jsonl holding it.
    #[arg(long)]
    qa: PathBuf,
    /// PNG to write.
    #[arg(long)]
    out: PathBuf,
    /// The dataroot the pairs were generated from (default: the bundled example data).
    #[command(flatten)]
    dataset: DatasetArgs,
    /// OpenLane-V2 root for the lanes (default: the bundled one with the bundled data).
    #[arg(long)]
    openlane: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let records = read_qa(&args.qa)?;
    let mut matching = records.iter().filter(|r| r.id == args.id);
    let record = matching
        .next()
        .with_context(|| format!("no record {:?} in {}", args.id, args.qa.display()))?;
    let more = matching.count();
    if more > 0 {
        anyhow::bail!(
            "{}: {} records have the id {:?}; ids must be unique to name one pair",
            args.qa.display(),
            more + 1,
            args.id
        );
    }
    let mut options = args.dataset.open_options();
    options.openlane = args.openlane.clone();
    let source = saqa::source::Source::open(&options)?;
    saqa::show::check_picture_out(&args.out, &args.qa, &source.dataroot)?;
    let scene = keyframe_with_lanes(
        &source.db,
        source.openlane.as_deref(),
        &record.sample_token,
        Default::default(),
    )?;
    let qa_dir = saqa::files::folder_of(&args.qa).to_path_buf();
    // Image paths come from the QA file: they must stay inside the folder of
    // qa.jsonl (rendered) or the dataroot (originals).
    let images = saqa::show::record_images(record, &qa_dir, &source.dataroot)
        .with_context(|| args.qa.display().to_string())?;
    let missing = images.iter().filter(|i| i.is_none()).count();
    let picture = show_picture(record, &scene, &images);
    let mut png = Vec::new();
    picture
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .context("encoding the PNG")?;
    write_atomic(&args.out, &png)?;
    println!(
        "{}\nQ: {}\nA: {}",
        record.id, record.question, record.answer
    );
    if missing > 0 {
        println!("note: {missing} of the record's images could not be read and are shown grey");
    }
    println!("wrote {}", args.out.display());
    Ok(())
}
