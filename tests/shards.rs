//! Streaming shards (`--format webdataset`, `parquet`) and `combine`: every
//! sample read back from the shards equals its `qa.jsonl` record and every
//! image the file a loose run writes or reads, byte for byte; `export` packs
//! a loose run into the same bytes; the parts of a sharded run combine into
//! the unsharded run; a failed run leaves the previous output as it was.

mod common;

use std::path::{Path, PathBuf};

use saqa::generate::combine::{CombineError, combine};
use saqa::generate::shards::{ShardIndex, export_shards, member_record, sample_id};
use saqa::generate::{Format, GenerateConfig, QaRecord};
use saqa::source::Shard;

/// The members of a tar file as (name, bytes), pax `path` records applied.
fn tar_members(path: &Path) -> Vec<(String, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    let mut out = Vec::new();
    let mut at = 0;
    let mut long_name = None;
    while at + 512 <= bytes.len() {
        let h = &bytes[at..at + 512];
        if h.iter().all(|&b| b == 0) {
            // The end: two zero blocks, then nothing.
            assert!(bytes[at..].iter().all(|&b| b == 0), "data after the end");
            assert_eq!(bytes.len() - at, 1024, "a tar ends with two zero blocks");
            return out;
        }
        let field = |a: usize, b: usize| {
            let f = &h[a..b];
            let end = f.iter().position(|&c| c == 0).unwrap_or(f.len());
            String::from_utf8(f[..end].to_vec()).unwrap()
        };
        let size = u64::from_str_radix(field(124, 136).trim(), 8).unwrap() as usize;
        let data = bytes[at + 512..at + 512 + size].to_vec();
        at += 512 + size.div_ceil(512) * 512;
        match h[156] {
            b'x' => {
                let text = String::from_utf8(data).unwrap();
                let (_, record) = text.split_once(' ').unwrap();
                long_name = Some(record.strip_prefix("path=").unwrap().trim_end().to_string());
            }
            b'0' => {
                assert_eq!(&h[257..263], b"ustar\0");
                let name = long_name.take().unwrap_or_else(|| field(0, 100));
                out.push((name, data));
            }
            t => panic!("member type {t}"),
        }
    }
    panic!("{}: no end blocks", path.display());
}

fn index_of(out: &Path) -> ShardIndex {
    serde_json::from_slice(&std::fs::read(out.join("saqa-index.json")).unwrap()).unwrap()
}

/// Every member of a webdataset output, shard by shard in the index's order.
fn members(out: &Path) -> Vec<(String, Vec<u8>)> {
    index_of(out)
        .shards
        .iter()
        .flat_map(|s| tar_members(&out.join(&s.file)))
        .collect()
}

fn all_scenes() -> Vec<String> {
    let db = common::fixtures_db();
    let mut names: Vec<String> = db.scene.records().iter().map(|s| s.name.clone()).collect();
    names.sort();
    names
}

fn config(out: &Path, format: Format) -> GenerateConfig {
    let scenes = all_scenes();
    let scenes: Vec<&str> = scenes.iter().map(String::as_str).collect();
    let mut c = common::gen_config(&scenes, out, 1, 5);
    c.format = format;
    c.shard_bytes = 3_000_000;
    c
}

/// The bytes of a record's image as a loose run has it.
fn loose_image(loose: &Path, r: &QaRecord, i: usize) -> Vec<u8> {
    let img = &r.images[i];
    let dataroot = common::fixtures().join("nuscenes");
    std::fs::read(img.file(loose, &dataroot).unwrap()).unwrap()
}

#[test]
fn webdataset_samples_are_the_records_and_the_images_of_a_loose_run() {
    let tmp = tempfile::tempdir().unwrap();
    let (loose, shards) = (tmp.path().join("loose"), tmp.path().join("wds"));
    let loose_summary = common::generate_on_fixtures(&config(&loose, Format::Jsonl));
    let summary = common::generate_on_fixtures(&config(&shards, Format::Webdataset));
    assert_eq!(summary, loose_summary);
    assert_eq!(
        std::fs::read(shards.join("qa.jsonl")).unwrap(),
        std::fs::read(loose.join("qa.jsonl")).unwrap()
    );
    assert!(
        !shards.join("images").exists(),
        "the images are in the shards"
    );

    let records = common::read_records(&loose.join("qa.jsonl"));
    let index = index_of(&shards);
    assert_eq!(index.format, "webdataset");
    assert_eq!(index.samples, records.len());
    assert_eq!(index.scene_shard.as_deref(), Some("0/1"));
    assert_eq!(
        index.summary.as_ref().unwrap(),
        &serde_json::to_value(&summary).unwrap()
    );
    assert!(
        index.shards.len() > 2,
        "a small shard size makes several shards"
    );
    let mut samples = 0;
    for s in &index.shards {
        let len = std::fs::metadata(shards.join(&s.file)).unwrap().len();
        assert_eq!(len, s.bytes);
        // One sample of 7 members is at most ~3 MB here: every shard stays within its size.
        assert!(s.bytes <= 3_000_000, "{} is {} bytes", s.file, s.bytes);
        assert_eq!(tar_members(&shards.join(&s.file)).len(), 7 * s.samples);
        samples += s.samples;
    }
    assert_eq!(samples, records.len());

    let members = members(&shards);
    assert_eq!(members.len(), 7 * records.len());
    for (r, group) in records.iter().zip(members.chunks(7)) {
        let key = group[0].0.strip_suffix(".json").unwrap();
        assert_eq!(sample_id(key).as_deref(), Some(r.id.as_str()));
        let json: QaRecord = serde_json::from_slice(&group[0].1).unwrap();
        assert_eq!(json, member_record(r));
        for (i, (name, bytes)) in group[1..].iter().enumerate() {
            assert_eq!(name, &json.images[i].path);
            assert_eq!(
                name,
                &format!("{key}.{}.jpg", r.images[i].camera.name()),
                "member names"
            );
            assert!(
                *bytes == loose_image(&loose, r, i),
                "{name}: not the bytes of {}",
                r.images[i].path
            );
        }
    }
}

#[test]
fn export_packs_a_loose_run_into_the_shards_generate_writes() {
    let tmp = tempfile::tempdir().unwrap();
    let (loose, shards, exported) = (
        tmp.path().join("loose"),
        tmp.path().join("wds"),
        tmp.path().join("exported"),
    );
    common::generate_on_fixtures(&config(&loose, Format::Jsonl));
    common::generate_on_fixtures(&config(&shards, Format::Webdataset));
    let dataroot = common::fixtures().join("nuscenes");
    let s = export_shards(
        &loose.join("qa.jsonl"),
        &dataroot,
        Format::Webdataset,
        &exported,
        false,
        3_000_000,
    )
    .unwrap();
    let (a, b) = (index_of(&shards), index_of(&exported));
    assert_eq!(s.records, a.samples);
    assert_eq!(a.shards, b.shards);
    assert_eq!(b.summary, None, "export has no run summary");
    for e in &a.shards {
        assert!(
            std::fs::read(shards.join(&e.file)).unwrap()
                == std::fs::read(exported.join(&e.file)).unwrap(),
            "{}",
            e.file
        );
    }
}

#[test]
fn the_same_run_gives_the_same_shard_bytes_on_one_and_two_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    common::run_in_pool(1, &config(&a, Format::Webdataset));
    common::run_in_pool(2, &config(&b, Format::Webdataset));
    assert!(common::files_under(&a) == common::files_under(&b));
}

fn sharded(dir: &Path, format: Format, n: usize) -> Vec<PathBuf> {
    (0..n)
        .map(|k| {
            let out = dir.join(format!("part-{k}"));
            let mut c = config(&out, format);
            c.shard = Shard::new(k, n).unwrap();
            common::generate_on_fixtures(&c);
            out
        })
        .collect()
}

#[test]
fn combined_parts_are_the_unsharded_run() {
    let tmp = tempfile::tempdir().unwrap();
    for format in [Format::Webdataset, Format::Jsonl] {
        let dir = tmp.path().join(format.name());
        let whole = dir.join("whole");
        let summary = common::generate_on_fixtures(&config(&whole, format));
        let parts = sharded(&dir, format, 3);
        let out = dir.join("combined");
        let c = combine(&parts, &out, false).unwrap();
        assert_eq!(c.summary, summary);
        assert_eq!(c.parts, 3);
        assert_eq!(c.copied, 0, "one file system: hard links");
        for file in ["qa.jsonl", "summary.json"] {
            assert_eq!(
                std::fs::read(out.join(file)).unwrap(),
                std::fs::read(whole.join(file)).unwrap(),
                "{file}"
            );
        }
        if format == Format::Webdataset {
            assert!(
                members(&out) == members(&whole),
                "the same members in the same order"
            );
            let (a, b) = (index_of(&out), index_of(&whole));
            assert_eq!(
                (a.samples, &a.summary, &a.scene_shard),
                (b.samples, &b.summary, &b.scene_shard)
            );
            for (k, s) in a.shards.iter().enumerate() {
                assert_eq!(s.file, format!("saqa-{k:06}.tar"));
            }
        } else {
            let mut a = common::files_under(&out.join("images"));
            let b = common::files_under(&whole.join("images"));
            a.retain(|k, _| !k.to_string_lossy().starts_with('.'));
            assert!(a == b, "the loose images");
        }
    }
}

#[test]
fn combine_refuses_parts_out_of_order_twice_or_missing() {
    let tmp = tempfile::tempdir().unwrap();
    let parts = sharded(tmp.path(), Format::Webdataset, 3);
    let out = tmp.path().join("combined");
    let cases: [(Vec<PathBuf>, &str); 3] = [
        (
            vec![parts[1].clone(), parts[0].clone(), parts[2].clone()],
            "scene shard 1/3, expected 0/3",
        ),
        (
            vec![parts[0].clone(), parts[1].clone()],
            "scene shard 0/3, expected 0/2",
        ),
        (
            vec![parts[0].clone(), parts[0].clone(), parts[2].clone()],
            "scene shard 0/3, expected 1/3",
        ),
    ];
    for (given, want) in cases {
        let e = combine(&given, &out, false).unwrap_err().to_string();
        assert!(e.contains(want), "{e}");
        assert!(!out.exists(), "nothing written");
    }
    // Loose parts carry no part names: their scenes give the order away.
    let loose = sharded(&tmp.path().join("loose"), Format::Jsonl, 2);
    let e = combine(&[loose[1].clone(), loose[0].clone()], &out, false).unwrap_err();
    assert!(
        e.to_string()
            .contains("give the parts in shard order, each once"),
        "{e}"
    );
    let e = combine(&[parts[0].clone(), loose[1].clone()], &out, false).unwrap_err();
    assert!(
        e.to_string()
            .contains("format jsonl, but the first part's is webdataset"),
        "{e}"
    );
    assert!(matches!(
        combine(&[], &out, false),
        Err(CombineError::NoParts)
    ));
    // A part inside the output would be deleted with it.
    let inside = parts[0].join("sub");
    let e = combine(&parts, &parts[0], false).unwrap_err();
    assert!(matches!(e, CombineError::Folder(_)), "{e}");
    assert!(!inside.exists());
    assert!(parts[0].join("qa.jsonl").is_file(), "the part is as it was");
}

#[test]
fn a_run_failing_mid_shard_leaves_the_previous_output_as_it_was() {
    let tmp = tempfile::tempdir().unwrap();
    // A copy of the example data with one camera image of the last scene gone.
    let root = tmp.path().join("data");
    common::copy_tree(&common::fixtures(), &root);
    let db = saqa::nuscenes::NuScenes::load(root.join("nuscenes"), "v1.0-mini").unwrap();
    let scenes = all_scenes();
    let last = saqa::source::split_samples(&db, &[scenes.last().unwrap().clone()], Shard::ALL);
    let options = saqa::nuscenes::KeyframeOptions::default();
    let kf = saqa::source::keyframe_with_lanes(&db, None, last.samples.last().unwrap(), options)
        .unwrap();
    std::fs::remove_file(&kf.cameras[3].image_path).unwrap();

    let out = tmp.path().join("wds");
    let mut c = config(&out, Format::Webdataset);
    let index = saqa::openlane::SubsetIndex::load(&root.join("openlane")).unwrap();
    let templates = saqa::tasks::Templates::bundled().unwrap();
    // First a good run into OUT (only the first scene).
    c.split_scenes = vec![scenes[0].clone()];
    saqa::generate::generate(&db, Some(&index), &templates, &c, &|_, _| {}).unwrap();
    let before = common::files_under(&out);
    // Then a run that fails on the missing image, after shards were written.
    c.split_scenes = scenes.clone();
    let e = saqa::generate::generate(&db, Some(&index), &templates, &c, &|_, _| {}).unwrap_err();
    assert!(
        e.to_string()
            .contains(&kf.cameras[3].image_path.display().to_string()),
        "{e}"
    );
    assert!(common::files_under(&out) == before, "OUT is as it was");
    let left: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        left.len(),
        2,
        "no staging folder or partial shard left: {left:?}"
    );
}

#[test]
fn shard_formats_refuse_an_image_root_and_a_tiny_shard_size() {
    let tmp = tempfile::tempdir().unwrap();
    let mut c = config(&tmp.path().join("o"), Format::Webdataset);
    c.image_root = Some(saqa::generate::ImageRoot::Absolute);
    assert!(
        c.check()
            .unwrap_err()
            .contains("holds the images in its shards")
    );
    c.image_root = None;
    c.shard_bytes = 1000;
    assert!(c.check().unwrap_err().contains("expected at least 65536"));
}

#[test]
fn a_member_name_over_100_bytes_is_written_with_a_pax_path_record() {
    let tmp = tempfile::tempdir().unwrap();
    let loose = tmp.path().join("loose");
    let mut c = config(&loose, Format::Jsonl);
    c.split_scenes.truncate(1);
    common::generate_on_fixtures(&c);
    let mut record = common::read_records(&loose.join("qa.jsonl")).remove(0);
    let images = (0..record.images.len())
        .map(|i| std::sync::Arc::from(loose_image(&loose, &record, i)))
        .collect();
    record.id = format!("SP-02-{}-0", "t.".repeat(60));
    let dir = tmp.path().join("shards");
    std::fs::create_dir(&dir).unwrap();
    let mut w = saqa::generate::shards::ShardWriter::create(&dir, Format::Webdataset, 1 << 20)
        .unwrap()
        .unwrap();
    let sample = saqa::generate::shards::ShardSample { record, images };
    w.write(sample.clone()).unwrap();
    let index = w.finish(None, None).unwrap();
    let members = tar_members(&dir.join(&index.shards[0].file));
    let key = saqa::generate::shards::sample_key(&sample.record.id);
    assert!(key.len() > 100, "{key}");
    assert_eq!(members[0].0, format!("{key}.json"));
    assert_eq!(sample_id(&key).as_deref(), Some(sample.record.id.as_str()));
    assert_eq!(members.len(), 7);
    assert_eq!(
        index.shards[0].bytes,
        std::fs::metadata(dir.join(&index.shards[0].file))
            .unwrap()
            .len()
    );
}

#[test]
fn a_blind_webdataset_run_packs_the_blind_loose_runs_images() {
    let tmp = tempfile::tempdir().unwrap();
    let (loose, shards) = (tmp.path().join("loose"), tmp.path().join("wds"));
    let mut c = config(&loose, Format::Jsonl);
    c.blind = true;
    let loose_summary = common::generate_on_fixtures(&c);
    let mut c = config(&shards, Format::Webdataset);
    c.blind = true;
    assert_eq!(common::generate_on_fixtures(&c), loose_summary);
    let records = common::read_records(&loose.join("qa.jsonl"));
    let members = members(&shards);
    assert_eq!(members.len(), 7 * records.len());
    for (r, group) in records.iter().zip(members.chunks(7)) {
        for (i, (name, bytes)) in group[1..].iter().enumerate() {
            assert!(*bytes == loose_image(&loose, r, i), "{name}");
        }
    }
}
