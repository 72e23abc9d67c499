//! Table-load benchmark at scale (run through `scripts/bench-devkit`).
//!
//! Usage: `bench_tables DATAROOT VERSION cold|warm`. `cold` loads from the
//! JSON tables with the cache off; `warm` loads through the cache (writing it
//! first if needed, in an untimed load). Prints one JSON object: seconds,
//! peak resident memory of this process (VmHWM, MiB), record counts and the
//! cache status.

use std::time::Instant;

use saqa::nuscenes::{LoadOptions, NuScenes, TableCache};

fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let [_, root, version, mode] = args.as_slice() else {
        anyhow::bail!("usage: bench_tables DATAROOT VERSION cold|warm");
    };
    let cache = match mode.as_str() {
        "cold" => TableCache::Off,
        "warm" => {
            let path = std::path::Path::new(root)
                .join(".saqa-cache")
                .join(format!("{version}.tables"));
            if !path.exists() {
                NuScenes::load_with(
                    root,
                    version,
                    &LoadOptions {
                        cache: TableCache::At(path.clone()),
                    },
                )?;
            }
            TableCache::At(path)
        }
        other => anyhow::bail!("{other}: expected cold or warm"),
    };
    let t = Instant::now();
    let db = NuScenes::load_with(root, version, &LoadOptions { cache })?;
    let seconds = t.elapsed().as_secs_f64();
    println!(
        "{}",
        serde_json::json!({
            "mode": mode, "seconds": seconds, "peak_rss_mib": peak_rss_mib(),
            "samples": db.sample.len(), "sample_annotation": db.sample_annotation.len(),
            "sample_data": db.sample_data.len(), "ego_pose": db.ego_pose.len(),
            "cache": format!("{:?}", db.report.cache),
        })
    );
    Ok(())
}
