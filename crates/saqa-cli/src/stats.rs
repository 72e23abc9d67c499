//! `saqa stats QA.jsonl`: what a generated dataset holds.

use std::collections::BTreeMap;
use std::path::PathBuf;

use saqa::generate::stats::{DatasetStats, read_qa};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A qa.jsonl written by `saqa generate`.
    qa: PathBuf,
    /// One JSON object instead of tables.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let records = read_qa(&args.qa)?;
    let s = DatasetStats::of(&records);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
        return Ok(());
    }
    println!(
        "{}: {} pairs from {} samples",
        args.qa.display(),
        s.records,
        s.samples
    );
    let total = s.sp01_yes + s.sp01_no;
    table(
        "pairs per task",
        s.per_task.iter().map(|(k, v)| (k.code().to_string(), *v)),
    );
    table(
        "target objects per class",
        s.per_class.iter().map(|(k, v)| (k.clone(), *v)),
    );
    if total > 0 {
        println!(
            "\nSP-01 answers: Yes {} ({:.1} %), No {} ({:.1} %)",
            s.sp01_yes,
            100.0 * s.sp01_yes as f64 / total as f64,
            s.sp01_no,
            100.0 * s.sp01_no as f64 / total as f64
        );
    }
    println!("\ntarget objects by BEV distance from the ego (m):");
    println!(
        "{:<6} {:>8} {:>8} {:>8} {:>8}",
        "task", "0-15", "15-30", "30-45", "45-inf"
    );
    for (task, ranges) in &s.object_ranges {
        let g = |k: &str| ranges.get(k).copied().unwrap_or(0);
        println!(
            "{:<6} {:>8} {:>8} {:>8} {:>8}",
            task.code(),
            g("0-15"),
            g("15-30"),
            g("30-45"),
            g("45-inf")
        );
    }
    table(
        "SR-03 distances (m)",
        s.sr03_distance_bins.iter().map(|(k, v)| (k.clone(), *v)),
    );
    table(
        "SR-01 objects per lane",
        s.sr01_objects_per_lane.iter().map(|(k, v)| (k.clone(), *v)),
    );
    table(
        "SR-04 horizons (s)",
        s.sr04_horizons.iter().map(|(k, v)| (k.clone(), *v)),
    );
    let cams: BTreeMap<&String, (usize, usize)> = s
        .question_cameras
        .keys()
        .chain(s.rendered_cameras.keys())
        .map(|c| {
            (
                c,
                (
                    s.question_cameras.get(c).copied().unwrap_or(0),
                    s.rendered_cameras.get(c).copied().unwrap_or(0),
                ),
            )
        })
        .collect();
    if !cams.is_empty() {
        println!("\n{:<16} {:>10} {:>10}", "camera", "targets", "rendered");
        for (c, (q, r)) in cams {
            println!("{c:<16} {q:>10} {r:>10}");
        }
    }
    for w in s.balance().warnings() {
        eprintln!("warning: {w}");
    }
    Ok(())
}

fn table(title: &str, rows: impl Iterator<Item = (String, usize)>) {
    let rows: Vec<_> = rows.collect();
    if rows.is_empty() {
        return;
    }
    println!("\n{title}:");
    for (k, v) in rows {
        println!("  {k:<22} {v:>8}");
    }
}
