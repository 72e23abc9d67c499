//! Evaluator throughput (run through `scripts/bench-eval`, which prints a
//! table): records per second for each `saqa eval`, file reading included.
//!
//! Inputs are built from the bundled example data and repeated to size:
//! grounding at the real benchmark's 20,258 records, planning at nuScenes
//! val's 6,019 samples, language at 20,000 items, SA-QA at 20,000 records.

use std::io::Write;
use std::time::Instant;

use saqa::nuscenes::map_expansion::MapExpansion;
use saqa::nuscenes::{KeyframeOptions, NuScenes};
use saqa::tasks::{TaskConfig, Templates};

fn write(path: &std::path::Path, lines: impl Iterator<Item = String>) -> anyhow::Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    for l in lines {
        writeln!(f, "{l}")?;
    }
    Ok(())
}

fn time<T>(f: impl FnOnce() -> anyhow::Result<T>) -> anyhow::Result<(T, f64)> {
    let t = Instant::now();
    let r = f()?;
    Ok((r, t.elapsed().as_secs_f64()))
}

fn main() -> anyhow::Result<()> {
    let tmp = std::env::temp_dir().join(format!("saqa-bench-eval-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    let db = NuScenes::load("fixtures/nuscenes", "v1.0-mini")?;
    let templates = Templates::bundled()?;
    let scenes: Vec<_> = db
        .sample_tokens_sorted()
        .iter()
        .map(|t| db.build_keyframe(t, KeyframeOptions::default()))
        .collect::<Result<_, _>>()?;
    let mut rows = Vec::new();

    // Grounding: 20,258 records, predictions = answers with the location nudged.
    let base: Vec<_> = scenes
        .iter()
        .flat_map(|s| {
            saqa::bench::grounding::frame_records(s, 0, &templates, &TaskConfig::default())
        })
        .collect();
    let n = 20_258;
    let preds = tmp.join("grounding.jsonl");
    write(
        &preds,
        (0..n).map(|i| {
            let mut r = serde_json::to_value(&base[i % base.len()]).unwrap_or_default();
            r["id"] = format!("G{i}").into();
            r["prediction"] = r["answer"]
                .as_str()
                .unwrap_or_default()
                .replace("location: (+", "location: (+1")
                .into();
            r.to_string()
        }),
    )?;
    let (_, t) = time(|| Ok(saqa::eval::grounding::evaluate(&preds, None)?))?;
    rows.push(("grounding (eval grounding)", n, t));

    // Planning: 6,019 GT samples with the drivable area, predictions = GT + noise.
    let map = MapExpansion::load(std::path::Path::new("fixtures/nuscenes"), "synth-town")?;
    let gts: Vec<_> = scenes
        .iter()
        .filter_map(|s| {
            saqa::bench::planning::frame_record(
                &db,
                s,
                saqa::eval::planning::Protocol::Omnidrive,
                Some(&map),
            )
            .ok()
            .flatten()
        })
        .collect();
    let n = 6_019;
    let (gt_file, pred_file) = (tmp.join("gt.jsonl"), tmp.join("plan.jsonl"));
    write(
        &gt_file,
        (0..n).map(|i| {
            let mut g = gts[i % gts.len()].clone();
            g.sample_token = format!("S{i}");
            serde_json::to_string(&g).unwrap_or_default()
        }),
    )?;
    write(
        &pred_file,
        (0..n).map(|i| {
            let g = &gts[i % gts.len()];
            let t: Vec<[f64; 2]> = g
                .gt_trajectory
                .iter()
                .map(|p| [p[0] * 1.1, p[1] + 0.3])
                .collect();
            serde_json::json!({"sample_token": format!("S{i}"), "trajectory": t}).to_string()
        }),
    )?;
    let (_, t) = time(|| Ok(saqa::eval::planning::evaluate(&pred_file, &gt_file)?))?;
    rows.push(("planning (eval planning, with intersection)", n, t));

    // Language: 20,000 items.
    let words = [
        "go",
        "straight",
        "turn",
        "left",
        "right",
        "at",
        "the",
        "intersection",
        "slow",
        "down",
        "and",
        "stop",
    ];
    let n = 20_000;
    let lang = tmp.join("lang.jsonl");
    write(&lang, (0..n).map(|i| {
        let s = |k: usize, len: usize| (0..len).map(|j| words[(k * 7 + j * 3) % words.len()]).collect::<Vec<_>>().join(" ");
        serde_json::json!({"id": i.to_string(), "prediction": s(i, 4 + i % 8), "references": [s(i + 1, 5 + i % 6), s(i, 3 + i % 9)]}).to_string()
    }))?;
    let (_, t) = time(|| Ok(saqa::eval::language::evaluate(&lang, false)?))?;
    rows.push(("language (eval language)", n, t));

    // SA-QA: 20,000 records from a generated set, each graded against its own answer.
    let out = tmp.join("qa");
    let index = saqa::openlane::SubsetIndex::load(std::path::Path::new("fixtures/openlane"))?;
    let split_scenes = db.scene.records().iter().map(|s| s.name.clone()).collect();
    let config = saqa::generate::GenerateConfig {
        per_sample: 3,
        jpeg_quality: 80,
        ..saqa::generate::GenerateConfig::new(split_scenes, out.clone())
    };
    saqa::generate::generate(&db, Some(&index), &templates, &config, &|_, _| {})?;
    let records = saqa::generate::stats::read_qa(&out.join("qa.jsonl"))?;
    let n = 20_000;
    let qa = tmp.join("qa.jsonl");
    write(
        &qa,
        (0..n).map(|i| {
            let mut r = serde_json::to_value(&records[i % records.len()]).unwrap_or_default();
            r["id"] = format!("Q{i}").into();
            r["prediction"] = r["answer"].clone();
            r.to_string()
        }),
    )?;
    let (_, t) = time(|| Ok(saqa::eval::qa::evaluate(&qa, None)?))?;
    rows.push(("SA-QA (eval qa, all eight tasks)", n, t));

    std::fs::remove_dir_all(&tmp).ok();
    println!("| evaluator | records | seconds | records per second |");
    println!("|---|---|---|---|");
    for (name, n, t) in rows {
        println!("| {name} | {n} | {t:.3} | {:.0} |", n as f64 / t);
    }
    println!("\n{} threads", rayon::current_num_threads());
    Ok(())
}
