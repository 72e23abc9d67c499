//! Loader throughput and memory (run through `scripts/bench-loader`): items per
//! second with six decoded images (prompts drawn) and the lidar points,
//! against the floor of just decoding the same JPEGs, and resident memory
//! after each epoch of a long run.

use std::sync::Arc;
use std::time::Instant;

use rayon::prelude::*;
use saqa::loader::{LoaderConfig, SaqaDataset};

fn rss_mib(field: &str) -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix(field))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn main() -> anyhow::Result<()> {
    let epochs: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(4);
    let db = saqa::nuscenes::NuScenes::load("fixtures/nuscenes", "v1.0-mini")?;
    let index = saqa::openlane::SubsetIndex::load(std::path::Path::new("fixtures/openlane"))?;
    let scenes: Vec<String> = db.scene.records().iter().map(|s| s.name.clone()).collect();
    let images: Vec<std::path::PathBuf> = db
        .sample_tokens_sorted()
        .iter()
        .flat_map(|t| {
            db.build_keyframe(t, Default::default())
                .map(|s| {
                    s.cameras
                        .iter()
                        .map(|c| c.image_path.clone())
                        .collect::<Vec<_>>()
                })
                .unwrap_or_default()
        })
        .collect();
    let ds = Arc::new(SaqaDataset::new(
        Arc::new(db),
        Some(Arc::new(index)),
        Arc::new(saqa::tasks::Templates::bundled()?),
        &scenes,
        LoaderConfig::default(),
    )?);
    println!("| epoch | items | seconds | items per second | RSS after (MiB) |");
    println!("|---|---|---|---|---|");
    let mut rates = Vec::new();
    for e in 0..epochs {
        let t = Instant::now();
        let mut n = 0;
        for item in ds.epoch(e) {
            let item = item?;
            n += 1;
            std::hint::black_box(&item);
        }
        let s = t.elapsed().as_secs_f64();
        rates.push(n as f64 / s);
        println!(
            "| {e} | {n} | {s:.2} | {:.1} | {:.0} |",
            n as f64 / s,
            rss_mib("VmRSS:")
        );
    }
    // The floor: decoding six JPEGs per item, nothing else.
    let t = Instant::now();
    images
        .par_iter()
        .try_for_each(|p| image::open(p).map(|i| drop(std::hint::black_box(i.to_rgb8()))))?;
    let per_sample = t.elapsed().as_secs_f64() / (images.len() / 6) as f64;
    println!(
        "\nfloor: decoding 6 JPEGs takes {:.1} ms, i.e. {:.1} items per second",
        1e3 * per_sample,
        1.0 / per_sample
    );
    println!(
        "peak RSS {:.0} MiB; {} threads",
        rss_mib("VmHWM:"),
        rayon::current_num_threads()
    );
    Ok(())
}
