//! Load-time and peak-memory benchmark of the nuScenes reader (run through
//! `scripts/bench-load`, which prints a table).
//!
//! Usage: `bench_load LABEL DATAROOT VERSION [REPEATS] [no-points]`. Prints one Markdown
//! table row: tables load (median), scene build for every sample with lidar
//! points (median), samples, annotations, and the process's peak resident
//! memory (VmHWM). Run one dataset per process so peaks don't mix.

use std::time::Instant;

use saqa::nuscenes::{KeyframeOptions, NuScenes};

fn median_ms(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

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
    let [_, label, root, version, rest @ ..] = args.as_slice() else {
        anyhow::bail!("usage: bench_load LABEL DATAROOT VERSION [REPEATS] [no-points]");
    };
    let repeats: usize = rest.first().map(|r| r.parse()).transpose()?.unwrap_or(5);
    let load_points = rest.get(1).map(String::as_str) != Some("no-points");
    let mut load = Vec::new();
    let mut build = Vec::new();
    let mut counts = (0, 0);
    for _ in 0..repeats {
        let t = Instant::now();
        let db = NuScenes::load(root, version)?;
        load.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let tokens = db.sample_tokens_sorted();
        let mut annotations = 0;
        for tok in &tokens {
            let s = db.build_keyframe(tok, KeyframeOptions { load_points })?;
            annotations += s.objects.len();
        }
        build.push(t.elapsed().as_secs_f64() * 1e3);
        counts = (tokens.len(), annotations);
    }
    println!(
        "| {label} | {:.2} | {:.2} | {} | {} | {:.1} |",
        median_ms(load),
        median_ms(build),
        counts.0,
        counts.1,
        peak_rss_mib()
    );
    Ok(())
}
