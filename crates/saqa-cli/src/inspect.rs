//! `saqa inspect`: the scene model of one keyframe as JSON on stdout.
//!
//! The shape is a contract other tools read; it is built by
//! [`saqa::scene::inspect_json`].

use std::path::PathBuf;

use anyhow::Context;

use super::dataset::DatasetArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    dataset: DatasetArgs,
    /// Sample token. Default: the first keyframe (by scene name, then time).
    #[arg(long)]
    sample: Option<String>,
    /// OpenLane-V2 subset_B root (with data_dict_subset_B.json): adds the
    /// sample's lanes. Default: the bundled lanes with the bundled data.
    #[arg(long)]
    openlane: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // Opened as every subcommand and the Python package open a dataset: the
    // bundled example data comes with its lanes, as `saqa.Source().inspect` does.
    let source = args.dataset.open(args.openlane.clone(), None)?;
    let db = &source.db;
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
    let index = source.openlane.as_deref();
    let inspection = saqa::source::inspect(db, index, &token)?;
    // Tables-only worlds (`saqa synth --preset trainval`) have no sweep files.
    if let Some(path) = &inspection.missing_sweep {
        eprintln!(
            "note: {} does not exist: lidar_points is null",
            path.display()
        );
    }
    if let Some(index) = index {
        super::print_openlane_notes(index);
    }
    if inspection.no_lane_frame {
        eprintln!("note: OpenLane-V2 index has no frame for this sample");
    }
    let out = inspection.json;
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}
