//! `saqa inspect`: the scene model of one keyframe as JSON on stdout.
//!
//! The shape is a contract other tools read; it is built by
//! [`saqa::scene::inspect_json`].

use std::path::PathBuf;

use anyhow::Context;

use super::dataset::DatasetArgs;
use saqa::nuscenes::NuScenes;
use saqa::openlane::SubsetIndex;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    dataset: DatasetArgs,
    /// Sample token. Default: the first keyframe (by scene name, then time).
    #[arg(long)]
    sample: Option<String>,
    /// OpenLane-V2 subset_B root (with data_dict_subset_B.json): adds the
    /// sample's lane centerlines.
    #[arg(long)]
    openlane: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let ds = args.dataset.resolve()?;
    let db = NuScenes::load(&ds.dataroot, &ds.version)
        .with_context(|| format!("loading {}/{}", ds.dataroot.display(), ds.version))?;
    let report = &db.report;
    if report.total_dangling_links() > 0 {
        eprintln!(
            "note: {} prev/next/first/last links point outside the tables and were treated as absent: {}",
            report.total_dangling_links(),
            report
                .dangling_links
                .iter()
                .map(|((t, f), n)| format!("{t}.{f} x{n}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let token = match args.sample {
        Some(t) => t,
        None => {
            let first = db
                .sample_tokens_sorted()
                .into_iter()
                .next()
                .context("the database has no samples")?;
            eprintln!("inspecting the first sample, {first} (pass --sample TOKEN for another)");
            first
        }
    };
    let index = args
        .openlane
        .as_deref()
        .map(SubsetIndex::load)
        .transpose()?;
    let inspection = saqa::source::inspect(&db, index.as_ref(), &token)?;
    // Tables-only worlds (`saqa synth --preset trainval`) have no sweep files.
    if let Some(path) = &inspection.missing_sweep {
        eprintln!(
            "note: {} does not exist: lidar_points is null",
            path.display()
        );
    }
    if let Some(index) = &index {
        super::print_openlane_notes(index);
    }
    if inspection.no_lane_frame {
        eprintln!("note: OpenLane-V2 index has no frame for this sample");
    }
    let out = inspection.json;
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}
