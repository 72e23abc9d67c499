//! Generation throughput on the bundled example data (run through
//! `scripts/bench-generate`, which prints a table).
//!
//! Rows: text-only tasks (SP-01, SP-02, SR-01, SR-02, SR-04) in pairs per
//! second, end to end (scene model, pairs, qa.jsonl); rendered tasks (SP-03,
//! SP-04, SR-03) in rendered images per second (decode, draw, encode, write);
//! and the floor: decoding and re-encoding the same source JPEGs with the same
//! encoder and thread count, no drawing or writing.

use std::time::Instant;

use rayon::prelude::*;
use saqa::generate::{GenerateConfig, generate};
use saqa::nuscenes::NuScenes;
use saqa::openlane::SubsetIndex;
use saqa::tasks::{TaskId, Templates};

fn main() -> anyhow::Result<()> {
    let repeats: usize = std::env::args()
        .nth(1)
        .map(|r| r.parse())
        .transpose()?
        .unwrap_or(3);
    let db = NuScenes::load("fixtures/nuscenes", "v1.0-mini")?;
    let index = SubsetIndex::load(std::path::Path::new("fixtures/openlane"))?;
    let templates = Templates::bundled()?;
    let scenes: Vec<String> = db.scene.records().iter().map(|s| s.name.clone()).collect();
    let tmp = std::env::temp_dir().join(format!("saqa-bench-{}", std::process::id()));
    let config = |tasks: Vec<TaskId>, per_sample| GenerateConfig {
        tasks,
        per_sample,
        ..GenerateConfig::new(scenes.clone(), tmp.clone())
    };
    let best = |f: &mut dyn FnMut() -> anyhow::Result<usize>| -> anyhow::Result<(usize, f64)> {
        let mut times = Vec::new();
        let mut n = 0;
        for _ in 0..repeats {
            let t = Instant::now();
            n = f()?;
            times.push(t.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        Ok((n, times[times.len() / 2]))
    };

    let text = vec![
        TaskId::Sp01,
        TaskId::Sp02,
        TaskId::Sr01,
        TaskId::Sr02,
        TaskId::Sr04,
    ];
    let (pairs, t_text) = best(&mut || {
        Ok(generate(
            &db,
            Some(&index),
            &templates,
            &config(text.clone(), 10),
            &|_, _| {},
        )?
        .records)
    })?;
    let rendered = vec![TaskId::Sp03, TaskId::Sp04, TaskId::Sr03];
    let (images, t_render) = best(&mut || {
        Ok(generate(
            &db,
            Some(&index),
            &templates,
            &config(rendered.clone(), 2),
            &|_, _| {},
        )?
        .images_rendered)
    })?;
    // The floor: the same source images, decoded and re-encoded.
    let records = saqa::generate::stats::read_qa(&tmp.join("qa.jsonl"))?;
    // The original file of each rendered camera image.
    let mut sources = Vec::new();
    for r in &records {
        let scene = db.build_keyframe(&r.sample_token, Default::default())?;
        for i in r.images.iter().filter(|i| i.rendered) {
            if let Some(c) = scene.cameras.iter().find(|c| c.channel == i.camera) {
                sources.push(c.image_path.clone());
            }
        }
    }
    let (floor_n, t_floor) = best(&mut || {
        sources.par_iter().try_for_each(|p| -> anyhow::Result<()> {
            let img = image::open(p)?.to_rgb8();
            saqa::render::encode_jpeg(&img, 90).map_err(anyhow::Error::msg)?;
            Ok(())
        })?;
        Ok(sources.len())
    })?;
    std::fs::remove_dir_all(&tmp).ok();
    let threads = rayon::current_num_threads();
    println!("| what | count | seconds | per second | per item (ms) |");
    println!("|---|---|---|---|---|");
    println!(
        "| text-only pairs (SP-01, SP-02, SR-01, SR-02, SR-04) | {pairs} | {t_text:.3} | {:.0} | {:.3} |",
        pairs as f64 / t_text,
        1e3 * t_text / pairs as f64
    );
    println!(
        "| rendered images (SP-03, SP-04, SR-03) | {images} | {t_render:.3} | {:.1} | {:.2} |",
        images as f64 / t_render,
        1e3 * t_render / images as f64
    );
    println!(
        "| floor: decode + encode the same JPEGs | {floor_n} | {t_floor:.3} | {:.1} | {:.2} |",
        floor_n as f64 / t_floor,
        1e3 * t_floor / floor_n as f64
    );
    println!(
        "\n{threads} threads; rendered / floor time per image: {:.2}x",
        (t_render / images as f64) / (t_floor / floor_n as f64)
    );
    Ok(())
}
