//! Generation streams: peak memory does not grow with the number of samples
//! generated. One test in its own binary, so that no other test allocates
//! beside it; Linux only (peak resident memory from /proc/self/status).

use saqa::generate::{Format, GenerateConfig, generate};
use saqa::nuscenes::NuScenes;
use saqa::openlane::SubsetIndex;
use saqa::source::Shard;
use saqa::tasks::{TaskConfig, TaskId, Templates};

/// VmHWM (peak resident set) in bytes.
fn peak_rss() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse::<u64>()
        .ok()?;
    Some(kb * 1024)
}

#[test]
fn generation_memory_does_not_grow_with_samples() {
    if peak_rss().is_none() {
        use std::io::Write;
        let _ = writeln!(
            std::io::stderr().lock(),
            "SKIPPED generation_memory_does_not_grow_with_samples: no /proc/self/status (not Linux)"
        );
        return;
    }
    // A reduced trainval-scale world: 43 scenes, ~1,700 keyframes, ~59k annotations.
    let tmp = tempfile::tempdir().unwrap();
    let world = tmp.path().join("world");
    saqa_synth::generate(
        &world,
        saqa_synth::Preset::Trainval { scale: 0.05 },
        false,
        &|_, _| {},
    )
    .unwrap();
    let db = NuScenes::load(world.join("nuscenes"), "v1.0-trainval").unwrap();
    let openlane = SubsetIndex::load(&world.join("openlane")).unwrap();
    let templates = Templates::bundled().unwrap();
    let scenes: Vec<String> = db.scene.records().iter().map(|s| s.name.clone()).collect();
    let run = |shard: Shard, out: &str| {
        let config = GenerateConfig {
            split_scenes: scenes.clone(),
            tasks: TaskId::ALL.to_vec(),
            per_sample: 2,
            per_task: Default::default(),
            seed: 0,
            epoch: 0,
            shard,
            out: tmp.path().join(out),
            format: Format::Llava,
            task_config: TaskConfig::default(),
            jpeg_quality: 90,
            images: false,
            chunk: 64,
            force: false,
            image_root: Default::default(),
            // This world has tables but no camera images.
            allow_unresolved: true,
            blind: false,
            shard_bytes: saqa::generate::DEFAULT_SHARD_BYTES,
        };
        generate(&db, Some(&openlane), &templates, &config, &|_, _| {}).unwrap()
    };
    // A small run (one scene in forty), twice: allocator pools and lazily built state settle.
    let small = Shard {
        index: 0,
        count: 40,
    };
    run(small, "small");
    let few = run(small, "small");
    let peak_small = peak_rss().unwrap();
    // Then every scene: twenty times the samples and records.
    let all = run(Shard { index: 0, count: 1 }, "all");
    let peak_all = peak_rss().unwrap();
    assert!(
        all.samples >= 15 * few.samples && all.records >= 15 * few.records,
        "{} samples / {} records vs {} / {}",
        all.samples,
        all.records,
        few.samples,
        few.records
    );
    // Had the records been held until the end, the peak would have grown by
    // their size (qa.jsonl plus llava.json, tens of MiB); streaming keeps it
    // within allocator noise.
    let written = std::fs::metadata(tmp.path().join("all/qa.jsonl"))
        .unwrap()
        .len()
        + std::fs::metadata(tmp.path().join("all/llava.json"))
            .unwrap()
            .len();
    let growth = peak_all.saturating_sub(peak_small);
    assert!(
        growth < written / 8 && growth < 8 << 20,
        "peak grew by {} KiB while writing {} KiB ({} -> {} samples)",
        growth >> 10,
        written >> 10,
        few.samples,
        all.samples
    );
}
