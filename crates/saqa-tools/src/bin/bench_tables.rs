//! saqa's side of `scripts/bench-devkit` (nuscenes-devkit side by side).
//!
//! `bench_tables DATAROOT VERSION cold|prime|warm`: `cold` loads from the
//! JSON tables with the cache off (best of two); `prime` writes the cache at
//! `DATAROOT/.saqa-cache`; `warm` loads through it (run `prime` first, in
//! its own process, so that this process's peak is the warm load's). Prints
//! one JSON object: seconds, peak resident memory of this process (VmHWM,
//! MiB), record counts and the cache status.
//!
//! `bench_tables DATAROOT VERSION boxes N DUMP`: the 2D-box path on N train
//! samples spread over the split (every k-th): builds each sample's scene
//! model on one thread (which projects every annotation into the six
//! cameras, and more: futures, velocities) and writes DUMP, a JSON file with
//! the seconds per sample and, per sample, every 2D box and the SP-02
//! candidate count, for the devkit side to time the same samples and compare.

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
    if let [_, root, version, mode, n, dump] = args.as_slice()
        && mode == "boxes"
    {
        return boxes(root, version, n.parse()?, dump);
    }
    let [_, root, version, mode] = args.as_slice() else {
        anyhow::bail!("usage: bench_tables DATAROOT VERSION cold|prime|warm | boxes N DUMP");
    };
    let path = std::path::Path::new(root)
        .join(".saqa-cache")
        .join(format!("{version}.tables"));
    let (cache, runs) = match mode.as_str() {
        "cold" => (TableCache::Off, 2),
        "prime" | "warm" => (TableCache::At(path), 1),
        other => anyhow::bail!("{other}: expected cold, prime or warm"),
    };
    let mut seconds = f64::INFINITY;
    let mut loaded = None;
    for _ in 0..runs {
        drop(loaded.take());
        let t = Instant::now();
        let options = LoadOptions {
            cache: cache.clone(),
        };
        let db = NuScenes::load_with(root, version, &options)?;
        seconds = seconds.min(t.elapsed().as_secs_f64());
        loaded = Some(db);
    }
    let db = loaded.ok_or_else(|| anyhow::anyhow!("no run"))?;
    if mode == "warm" && !matches!(db.report.cache, saqa::nuscenes::CacheStatus::Hit(_)) {
        anyhow::bail!(
            "warm: the cache was not used ({:?}); run prime first",
            db.report.cache
        );
    }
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

fn boxes(root: &str, version: &str, n: usize, dump: &str) -> anyhow::Result<()> {
    use saqa::nuscenes::KeyframeOptions;
    let db = NuScenes::load(root, version)?;
    let splits =
        saqa::splits::Splits::load(&saqa::splits::default_path(std::path::Path::new(root)))?;
    let train: std::collections::BTreeSet<&str> =
        splits.scenes("train")?.iter().map(String::as_str).collect();
    let all: Vec<String> = db
        .sample_tokens_sorted()
        .into_iter()
        .filter(|t| {
            let s = &db.sample.records()[db.sample_index(t).unwrap_or(0)];
            db.scene
                .get(&s.scene_token)
                .is_some_and(|sc| train.contains(sc.name.as_str()))
        })
        .collect();
    let step = (all.len() / n.max(1)).max(1);
    let picked: Vec<&String> = all.iter().step_by(step).take(n).collect();
    // Time first (no dumping inside the timed loop), best of three.
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        let mut objects = 0;
        for tok in &picked {
            objects += db
                .build_keyframe(tok, KeyframeOptions::default())?
                .objects
                .len();
        }
        best = best.min(t.elapsed().as_secs_f64());
        std::hint::black_box(objects);
    }
    let config = saqa::tasks::TaskConfig::default();
    let mut samples = Vec::new();
    for tok in &picked {
        let scene = db.build_keyframe(tok, KeyframeOptions::default())?;
        let mut boxes = serde_json::Map::new();
        for o in &scene.objects {
            for (cam, r) in &o.boxes_2d {
                let per_cam = boxes
                    .entry(cam.name().to_string())
                    .or_insert_with(|| serde_json::json!({}));
                per_cam[o.annotation.as_str()] = serde_json::json!([r.x1, r.y1, r.x2, r.y2]);
            }
        }
        samples.push(serde_json::json!({
            "token": tok,
            "boxes": boxes,
            "sp02_candidates": saqa::tasks::candidates(&scene, &config).len(),
        }));
    }
    let out = serde_json::json!({
        "seconds_per_sample": best / picked.len() as f64,
        "samples": samples,
    });
    std::fs::write(dump, serde_json::to_vec(&out)?)?;
    println!(
        "{}",
        serde_json::json!({"mode": "boxes", "samples": picked.len(), "seconds_per_sample": best / picked.len() as f64})
    );
    Ok(())
}
