//! Streaming shards (`--format webdataset`, `parquet`) and `combine`: every
//! sample read back from the shards equals its `qa.jsonl` record and every
//! image the file a loose run writes or reads, byte for byte; `export` packs
//! a loose run into the same bytes; the parts of a sharded run combine into
//! the unsharded run; a failed run leaves the previous output as it was.

use crate::common;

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

/// `run`'s `qa.jsonl` exported into WebDataset shards of 3 MB in `out`,
/// its originals read under `dataroot`.
fn export_wds(
    run: &Path,
    dataroot: &Path,
    out: &Path,
) -> Result<saqa::generate::trainer::ExportSummary, saqa::generate::trainer::ExportError> {
    export_shards(
        &run.join("qa.jsonl"),
        dataroot,
        None,
        Format::Webdataset,
        out,
        false,
        3_000_000,
    )
}

/// `records` written as `qa` (a `qa.jsonl`), one a line.
fn write_records(qa: &Path, records: &[QaRecord]) {
    let text: String = records
        .iter()
        .map(|r| serde_json::to_string(r).unwrap() + "\n")
        .collect();
    std::fs::write(qa, text).unwrap();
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
    let loose_summary = whole_run(&loose, Format::Jsonl);
    let summary = whole_run(&shards, Format::Webdataset);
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
    whole_run(&loose, Format::Jsonl);
    whole_run(&shards, Format::Webdataset);
    let dataroot = common::fixtures().join("nuscenes");
    let s = export_wds(&loose, &dataroot, &exported).unwrap();
    assert_eq!(s.records, index_of(&shards).samples);
    // Every file: the shards, the index with the run's summary, qa.jsonl,
    // summary.json and the run record (so the folder combines as generate's).
    let visible = |dir: &Path| {
        let mut files = common::files_under(dir);
        files.retain(|k, _| !k.to_string_lossy().starts_with('.'));
        files
    };
    let (a, b) = (visible(&shards), visible(&exported));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, bytes) in &a {
        assert!(*bytes == b[name], "{}", name.display());
    }
}

#[test]
fn exported_shard_parts_combine_as_generated_ones() {
    let tmp = tempfile::tempdir().unwrap();
    let loose = sharded(tmp.path(), Format::Jsonl, 2);
    let dataroot = common::fixtures().join("nuscenes");
    let exported: Vec<PathBuf> = loose
        .iter()
        .enumerate()
        .map(|(k, part)| {
            let out = tmp.path().join(format!("exported-{k}"));
            export_wds(part, &dataroot, &out).unwrap();
            out
        })
        .collect();
    let out = tmp.path().join("combined");
    let c = combine(&exported, &out, false).unwrap();
    let whole = tmp.path().join("whole");
    whole_run(&whole, Format::Webdataset);
    assert_eq!(c.records, index_of(&whole).samples);
    assert!(members(&out) == members(&whole));
}

/// The example data's whole run in `format` at `out`, and its summary
/// (generated once per test process).
fn whole_run(out: &Path, format: Format) -> saqa::generate::Summary {
    made_once(&format!("{}-whole", format.name()), format, out, |made| {
        common::generate_on_fixtures(&config(made, format));
    });
    serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap()
}

/// A loose run of the example data whose `qa.jsonl` or images are edited.
fn loose_run_edited(dir: &Path, edit: impl FnOnce(&Path)) -> PathBuf {
    let run = dir.join("run");
    made_once("sp02-sp03", Format::Jsonl, &run, |made| {
        let mut c = config(made, Format::Jsonl);
        c.tasks = vec![saqa::tasks::TaskId::Sp02, saqa::tasks::TaskId::Sp03];
        common::generate_on_fixtures(&c);
    });
    edit(&run);
    run
}

#[test]
fn export_refuses_camera_files_that_generate_refuses() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("nuscenes");
    common::copy_tree(&common::fixtures().join("nuscenes"), &root);
    let run = loose_run_edited(tmp.path(), |_| {});
    let first: QaRecord = common::read_records(&run.join("qa.jsonl")).remove(0);
    let original = first.images.iter().find(|i| !i.rendered).unwrap();
    let file = root.join(&original.path);
    let good = std::fs::read(&file).unwrap();
    let mut wrong_size = Vec::new();
    image::RgbImage::from_pixel(800, 450, image::Rgb([9, 9, 9]))
        .write_to(
            &mut std::io::Cursor::new(&mut wrong_size),
            image::ImageFormat::Jpeg,
        )
        .unwrap();
    let cases: [(&str, Vec<u8>, &str); 3] = [
        ("text", b"not a picture".to_vec(), "unreadable image header"),
        (
            "truncated",
            good[..good.len() * 2 / 3].to_vec(),
            "truncated",
        ),
        (
            "size",
            wrong_size,
            "is 800 x 450 pixels, but sample_data gives",
        ),
    ];
    for (name, bytes, want) in cases {
        std::fs::write(&file, &bytes).unwrap();
        let out = tmp.path().join(format!("out-{name}"));
        let e = export_wds(&run, &root, &out).unwrap_err().to_string();
        assert!(
            e.contains(want) && e.contains(&original.path),
            "{name}: {e}"
        );
        assert!(!out.exists());
    }
    std::fs::write(&file, &good).unwrap();
}

#[test]
fn export_refuses_an_empty_or_repeated_id_as_a_shard_key() {
    let tmp = tempfile::tempdir().unwrap();
    let dataroot = common::fixtures().join("nuscenes");
    for (name, want) in [
        ("empty", "id is empty"),
        ("repeated", "repeats the record on line 1"),
    ] {
        let run = loose_run_edited(&tmp.path().join(name), |run| {
            let qa = run.join("qa.jsonl");
            let mut records = common::read_records(&qa);
            if name == "empty" {
                records[1].id.clear();
            } else {
                records[1].id = records[0].id.clone();
            }
            write_records(&qa, &records);
        });
        let out = tmp.path().join(format!("out-{name}"));
        let e = export_wds(&run, &dataroot, &out).unwrap_err().to_string();
        assert!(
            e.contains("qa.jsonl:2: ") && e.contains(want),
            "{name}: {e}"
        );
        assert!(!out.exists());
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

/// A run made by `make` into `out`: generated once per test process and
/// copied where its files name no folder (qa.jsonl and the shard formats),
/// made in place for a trainer layout (its image paths lead from OUT).
fn made_once(key: &str, format: Format, out: &Path, make: impl FnOnce(&Path)) {
    if format.trainer().is_some() {
        make(out);
    } else {
        common::cached_run(key, out, make);
    }
}

/// The example data's `n` scene shards in `format`, as parts `dir/part-K`.
fn sharded(dir: &Path, format: Format, n: usize) -> Vec<PathBuf> {
    (0..n)
        .map(|k| {
            let out = dir.join(format!("part-{k}"));
            made_once(
                &format!("{}-{k}-of-{n}", format.name()),
                format,
                &out,
                |made| {
                    let mut c = config(made, format);
                    c.shard = Shard::new(k, n).unwrap();
                    common::generate_on_fixtures(&c);
                },
            );
            out
        })
        .collect()
}

#[test]
fn combined_parts_are_the_unsharded_run() {
    let tmp = tempfile::tempdir().unwrap();
    for format in [Format::Webdataset, Format::Jsonl, Format::Sharegpt] {
        let dir = tmp.path().join(format.name());
        let whole = dir.join("whole");
        let summary = whole_run(&whole, format);
        let parts = sharded(&dir, format, 3);
        let out = dir.join("combined");
        let c = combine(&parts, &out, false).unwrap();
        assert_eq!(c.summary, summary);
        assert_eq!(c.parts, 3);
        assert_eq!(c.copied, 0, "one file system: hard links");
        let mut same = vec!["qa.jsonl", "summary.json", "saqa-run.json"];
        if format == Format::Sharegpt {
            same.extend(["sharegpt.json", "dataset_info.json"]);
        }
        for file in same {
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
            "2 parts were given, but they are scene shards of a run of 3",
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
    // Loose parts name their scene shard as shard parts do.
    let loose = sharded(&tmp.path().join("loose"), Format::Jsonl, 2);
    let e = combine(&[loose[1].clone(), loose[0].clone()], &out, false).unwrap_err();
    assert!(
        e.to_string().contains("scene shard 1/2, expected 0/2"),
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
    let e = combine(&parts, tmp.path(), false).unwrap_err();
    assert!(matches!(e, CombineError::Folder(_)), "{e}");
    let e = combine(&parts, &parts[0], false).unwrap_err();
    assert!(e.to_string().contains("is the part"), "{e}");
    assert!(parts[0].join("qa.jsonl").is_file(), "the part is as it was");
}

#[test]
fn loose_parts_name_their_scene_shard_so_an_incomplete_set_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let loose = sharded(tmp.path(), Format::Jsonl, 2);
    let out = tmp.path().join("combined");
    let e = combine(&loose[1..], &out, false).unwrap_err().to_string();
    assert!(
        e.contains("1 parts were given, but they are scene shards of a run of 2"),
        "{e}"
    );
    let e = combine(&loose[..1], &out, false).unwrap_err().to_string();
    assert!(e.contains("of a run of 2"), "{e}");
    assert!(!out.exists());
}

#[test]
fn an_out_inside_a_part_is_refused_so_rerunning_the_part_cannot_delete_it() {
    let tmp = tempfile::tempdir().unwrap();
    let parts = sharded(tmp.path(), Format::Jsonl, 2);
    let out = parts[1].join("combined");
    let e = combine(&parts, &out, false).unwrap_err().to_string();
    assert!(e.contains("is inside the part"), "{e}");
    assert!(!out.exists());
}

/// A part's files edited after `generate` wrote them, and what combine must say.
fn tampered(dir: &Path, name: &str, edit: impl FnOnce(&Path)) -> (Vec<PathBuf>, PathBuf) {
    let parts = sharded(&dir.join(name), Format::Webdataset, 2);
    edit(&parts[1]);
    (parts, dir.join(name).join("combined"))
}

fn edit_index(part: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let path = part.join("saqa-index.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&path, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

#[test]
fn combine_refuses_an_index_naming_files_outside_the_part() {
    let tmp = tempfile::tempdir().unwrap();
    let secret = tmp.path().join("secret.txt");
    std::fs::write(&secret, "not a shard").unwrap();
    let secret_abs = secret.to_string_lossy().into_owned();
    for (name, file) in [("rel", "../../secret.txt".to_string()), ("abs", secret_abs)] {
        let (parts, out) = tampered(tmp.path(), name, |p| {
            edit_index(p, |v| v["shards"][0]["file"] = file.clone().into())
        });
        let e = combine(&parts, &out, false).unwrap_err().to_string();
        assert!(
            e.contains("generate names it \"saqa-000000.tar\""),
            "{name}: {e}"
        );
        assert!(!out.exists(), "{name}: nothing written");
    }
}

#[test]
fn combine_refuses_a_truncated_or_linked_shard_and_a_shortened_qa_jsonl() {
    let tmp = tempfile::tempdir().unwrap();
    // A tar cut short, its index still listing the old size.
    let (parts, out) = tampered(tmp.path(), "cut", |p| {
        let tar = p.join("saqa-000000.tar");
        let bytes = std::fs::read(&tar).unwrap();
        std::fs::write(&tar, &bytes[..bytes.len() - 4096]).unwrap();
    });
    let e = combine(&parts, &out, false).unwrap_err().to_string();
    assert!(
        e.contains("saqa-000000.tar is") && e.contains("cut short"),
        "{e}"
    );
    // The index rewritten to the cut size: the walk finds the missing end.
    edit_index(&parts[1], |v| {
        let len = std::fs::metadata(parts[1].join("saqa-000000.tar"))
            .unwrap()
            .len();
        v["shards"][0]["bytes"] = len.into();
    });
    let e = combine(&parts, &out, false).unwrap_err().to_string();
    assert!(e.contains("truncated"), "{e}");
    // A shard that is a symbolic link to a copy of itself.
    let (parts, out) = tampered(tmp.path(), "link", |p| {
        let tar = p.join("saqa-000000.tar");
        let copy = p.with_extension("copy.tar");
        std::fs::rename(&tar, &copy).unwrap();
        std::os::unix::fs::symlink(&copy, &tar).unwrap();
    });
    let e = combine(&parts, &out, false).unwrap_err().to_string();
    assert!(e.contains("saqa-000000.tar is a symbolic link"), "{e}");
    // qa.jsonl without its last record.
    let (parts, out) = tampered(tmp.path(), "short", |p| {
        let qa = p.join("qa.jsonl");
        let text = std::fs::read_to_string(&qa).unwrap();
        let cut = text.trim_end().rfind('\n').unwrap() + 1;
        std::fs::write(&qa, &text[..cut]).unwrap();
    });
    let e = combine(&parts, &out, false).unwrap_err().to_string();
    assert!(
        e.contains("qa.jsonl is") && e.contains("cut short or changed"),
        "{e}"
    );
    assert!(!out.exists());
    // A loose part missing a rendered image its records name.
    let loose = sharded(&tmp.path().join("loose"), Format::Jsonl, 2);
    let images = loose[1].join("images");
    let gone = common::files_under(&images).into_keys().next().unwrap();
    std::fs::remove_file(images.join(&gone)).unwrap();
    let e = combine(&loose, &tmp.path().join("loose-out"), false)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(&format!("images/{} is missing", gone.display())),
        "{e}"
    );
}

#[test]
fn combine_refuses_parts_made_with_other_settings_naming_the_setting() {
    let tmp = tempfile::tempdir().unwrap();
    let base = |out: &Path, k: usize| {
        let mut c = config(out, Format::Jsonl);
        c.tasks = vec![saqa::tasks::TaskId::Sp02, saqa::tasks::TaskId::Sp03];
        c.shard = Shard::new(k, 2).unwrap();
        c
    };
    let first = tmp.path().join("part-0");
    common::generate_on_fixtures(&base(&first, 0));
    type Edit = fn(&mut GenerateConfig);
    let cases: [(&str, Edit, Format); 10] = [
        ("seed", |c| c.seed += 1, Format::Jsonl),
        ("blind", |c| c.blind = true, Format::Jsonl),
        ("images", |c| c.images = false, Format::Jsonl),
        ("per_sample", |c| c.per_sample = 2, Format::Jsonl),
        (
            "tasks",
            |c| {
                c.tasks.pop();
            },
            Format::Jsonl,
        ),
        (
            "sp01_yes",
            |c| {
                // (SP-01 drawn too: the fraction needs it; sp01_yes is named first.)
                c.tasks.insert(0, saqa::tasks::TaskId::Sp01);
                c.task_config.sp01_yes = Some(0.5);
            },
            Format::Jsonl,
        ),
        (
            "balance_targets",
            |c| c.task_config.balance = saqa::tasks::TargetBalance::Class,
            Format::Jsonl,
        ),
        ("jpeg_quality", |c| c.jpeg_quality = 70, Format::Jsonl),
        (
            "per_task",
            |c| {
                c.per_task.insert(saqa::tasks::TaskId::Sp02, 3);
            },
            Format::Jsonl,
        ),
        ("format", |_| {}, Format::Sharegpt),
    ];
    for (name, edit, format) in cases {
        let second = tmp.path().join(format!("part-1-{name}"));
        let mut c = base(&second, 1);
        c.format = format;
        edit(&mut c);
        common::generate_on_fixtures(&c);
        let out = tmp.path().join("combined");
        let e = combine(&[first.clone(), second], &out, false)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("made with {name} ")) || e.contains("format sharegpt, but"),
            "{name}: {e}"
        );
        assert!(!out.exists());
    }
    // The shard size of a shard format.
    let a = tmp.path().join("wds-0");
    let b = tmp.path().join("wds-1");
    let mut c = base(&a, 0);
    c.format = Format::Webdataset;
    common::generate_on_fixtures(&c);
    let mut c = base(&b, 1);
    c.format = Format::Webdataset;
    c.shard_bytes = 2_000_000;
    common::generate_on_fixtures(&c);
    let e = combine(&[a, b], &tmp.path().join("combined"), false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("made with shard_size 2000000"), "{e}");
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
    c.image_root = Some(saqa::generate::trainer::ImageRoot::Absolute);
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
fn a_shard_run_without_rendered_images_is_refused_not_packed_without_its_prompts() {
    let tmp = tempfile::tempdir().unwrap();
    // (Parquet too, in a build with it; without, its absence is said first.)
    let mut c = config(&tmp.path().join("o"), Format::Webdataset);
    c.images = false;
    let e = c.check().unwrap_err();
    assert!(e.contains("without their arrows and masks"), "{e}");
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

/// Make a part's `saqa-run.json` and `summary.json` agree with its
/// `qa.jsonl` again after an edit (the consistent lie a careless script tells).
fn restate(part: &Path) {
    use saqa::generate::run::{ContentHash, RunRecord};
    let qa = part.join("qa.jsonl");
    let text = std::fs::read_to_string(&qa).unwrap();
    let records = text.lines().filter(|l| !l.trim().is_empty()).count();
    let path = part.join("saqa-run.json");
    let mut run: RunRecord = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let hash = ContentHash::of_file(&qa).unwrap();
    (run.records, run.qa_bytes, run.qa_hash) = (records, hash.len(), hash.hex());
    std::fs::write(&path, serde_json::to_vec_pretty(&run).unwrap()).unwrap();
    let path = part.join("summary.json");
    let mut summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    summary["records"] = records.into();
    std::fs::write(&path, serde_json::to_vec_pretty(&summary).unwrap()).unwrap();
}

fn combine_error(parts: &[PathBuf], out: &Path) -> String {
    let e = combine(parts, out, false).unwrap_err().to_string();
    assert!(!out.exists(), "nothing written: {e}");
    e
}

#[test]
fn combine_checks_each_tar_member_against_the_records_in_order() {
    let tmp = tempfile::tempdir().unwrap();
    let parts = sharded(tmp.path(), Format::Webdataset, 2);
    // Part 0's first shard replaced by part 1's, its index listing the new size.
    let (a, b) = (
        parts[0].join("saqa-000000.tar"),
        parts[1].join("saqa-000000.tar"),
    );
    std::fs::remove_file(&a).unwrap();
    std::fs::hard_link(&b, &a).unwrap();
    let size = std::fs::metadata(&a).unwrap().len();
    let samples = index_of(&parts[1]).shards[0].samples;
    edit_index(&parts[0], |v| {
        v["shards"][0]["bytes"] = size.into();
        v["shards"][0]["samples"] = samples.into();
    });
    let e = combine_error(&parts, &tmp.path().join("out"));
    assert!(e.contains("where qa.jsonl's records give"), "{e}");
}

#[test]
fn combine_refuses_a_part_whose_files_were_edited_and_restated() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    type Edit = fn(&Path);
    let cases: [(&str, Edit, &str); 6] = [
        (
            "no final newline",
            |p| {
                let qa = p.join("qa.jsonl");
                let text = std::fs::read_to_string(&qa).unwrap();
                std::fs::write(&qa, text.trim_end()).unwrap();
            },
            "the last line has no newline",
        ),
        (
            "CR LF",
            |p| {
                let qa = p.join("qa.jsonl");
                let text = std::fs::read_to_string(&qa).unwrap();
                std::fs::write(&qa, text.replace('\n', "\r\n")).unwrap();
            },
            "not the line generate writes",
        ),
        (
            "a record twice",
            |p| {
                let qa = p.join("qa.jsonl");
                let text = std::fs::read_to_string(&qa).unwrap();
                let first = text.lines().next().unwrap().to_string();
                std::fs::write(&qa, format!("{first}\n{text}")).unwrap();
            },
            "summary.json says",
        ),
        (
            "an original outside the dataroot",
            |p| {
                let qa = p.join("qa.jsonl");
                let text = std::fs::read_to_string(&qa).unwrap();
                let mut records: Vec<QaRecord> = text
                    .lines()
                    .map(|l| serde_json::from_str(l).unwrap())
                    .collect();
                let img = records[0].images.iter_mut().find(|i| !i.rendered).unwrap();
                img.path = "../../../etc/passwd".into();
                write_records(&qa, &records);
            },
            "\"../../../etc/passwd\"",
        ),
        (
            "a task's count",
            |p| {
                let path = p.join("summary.json");
                let mut v: serde_json::Value =
                    serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
                v["per_task"]["SP-02"]["made"] = 999.into();
                std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
            },
            "summary.json says SP-02 made 999",
        ),
        (
            "the scene shard",
            |p| {
                let path = p.join("saqa-run.json");
                let text = std::fs::read_to_string(&path).unwrap();
                std::fs::write(&path, text.replace("\"1/2\"", "\"0/1\"")).unwrap();
            },
            "scenes, but scene shard 0/1 of the split's 3 scenes has 3",
        ),
    ];
    for (name, edit, want) in cases {
        let parts = sharded(&tmp.path().join(name), Format::Jsonl, 2);
        edit(&parts[1]);
        restate(&parts[1]);
        let given = if name == "the scene shard" {
            &parts[1..]
        } else {
            &parts[..]
        };
        let e = combine_error(given, &out);
        assert!(e.contains(want), "{name}: {e}");
    }
    // The same record in two parts.
    let parts = sharded(&tmp.path().join("twice"), Format::Jsonl, 2);
    let first = std::fs::read_to_string(parts[0].join("qa.jsonl")).unwrap();
    let line = first.lines().last().unwrap();
    let qa = parts[1].join("qa.jsonl");
    let text = std::fs::read_to_string(&qa).unwrap();
    std::fs::write(&qa, format!("{line}\n{text}")).unwrap();
    restate(&parts[1]);
    let e = combine_error(&parts, &out);
    assert!(
        e.contains("summary.json says") || e.contains("is also in"),
        "{e}"
    );
}

#[test]
fn combine_refuses_linked_folders_empty_images_and_blank_images_that_differ() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    // images/ a symbolic link to a folder outside the part.
    let parts = sharded(&tmp.path().join("link"), Format::Jsonl, 2);
    let outside = tmp.path().join("outside");
    std::fs::rename(parts[0].join("images"), &outside).unwrap();
    std::os::unix::fs::symlink(&outside, parts[0].join("images")).unwrap();
    assert!(combine_error(&parts, &out).contains("images/ is a symbolic link"));
    // An empty rendered image.
    let parts = sharded(&tmp.path().join("empty"), Format::Jsonl, 2);
    let name = common::files_under(&parts[1].join("images"))
        .into_keys()
        .next()
        .unwrap();
    std::fs::write(parts[1].join("images").join(&name), b"").unwrap();
    assert!(combine_error(&parts, &out).contains("0 bytes: not a JPEG"));
    // Blind parts whose shared blank images differ.
    let blind: Vec<PathBuf> = (0..2)
        .map(|k| {
            let dir = tmp.path().join(format!("blind-{k}"));
            let mut c = config(&dir, Format::Jsonl);
            c.blind = true;
            c.shard = Shard::new(k, 2).unwrap();
            common::generate_on_fixtures(&c);
            dir
        })
        .collect();
    let blank = common::files_under(&blind[1].join("images"))
        .into_keys()
        .find(|k| k.to_string_lossy().starts_with("blind_"))
        .unwrap();
    let path = blind[1].join("images").join(&blank);
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[100] ^= 0xFF;
    std::fs::write(&path, bytes).unwrap();
    let e = combine(&blind, &out, false).unwrap_err().to_string();
    assert!(
        e.contains("differs from the one an earlier part holds"),
        "{e}"
    );
}

#[test]
fn combine_never_replaces_a_folder_holding_the_runs_dataroot_even_forced() {
    let tmp = tempfile::tempdir().unwrap();
    let holder = tmp.path().join("holder");
    let root = holder.join("data");
    common::copy_tree(&common::fixtures().join("nuscenes"), &root);
    let db = saqa::nuscenes::NuScenes::load(&root, "v1.0-mini").unwrap();
    let templates = saqa::tasks::Templates::bundled().unwrap();
    let parts: Vec<PathBuf> = (0..2)
        .map(|k| {
            let dir = tmp.path().join(format!("p{k}"));
            let mut c = config(&dir, Format::Sharegpt);
            c.tasks = vec![saqa::tasks::TaskId::Sp02];
            c.shard = Shard::new(k, 2).unwrap();
            c.allow_unresolved = true;
            saqa::generate::generate(&db, None, &templates, &c, &|_, _| {}).unwrap();
            dir
        })
        .collect();
    let e = combine(&parts, &holder, true).unwrap_err().to_string();
    assert!(e.contains("which this run reads"), "{e}");
    assert!(root.join("v1.0-mini").is_dir(), "the dataroot is as it was");
}

#[test]
fn export_into_shards_refuses_a_no_images_run_and_a_camera_of_another_file() {
    let tmp = tempfile::tempdir().unwrap();
    let dataroot = common::fixtures().join("nuscenes");
    let run = tmp.path().join("run");
    let mut c = config(&run, Format::Jsonl);
    c.images = false;
    common::generate_on_fixtures(&c);
    let out = tmp.path().join("out");
    let e = export_wds(&run, &dataroot, &out).unwrap_err().to_string();
    assert!(
        e.contains("has prompts to draw on an original image"),
        "{e}"
    );
    // A record whose CAM_FRONT names another camera's file.
    let run = loose_run_edited(&tmp.path().join("swap"), |run| {
        let qa = run.join("qa.jsonl");
        let mut records = common::read_records(&qa);
        let other = records[0]
            .images
            .iter()
            .find(|i| !i.rendered && i.camera.name() != "CAM_FRONT")
            .unwrap()
            .path
            .clone();
        let front = records[0]
            .images
            .iter_mut()
            .find(|i| i.camera.name() == "CAM_FRONT")
            .unwrap();
        front.path = other;
        front.rendered = false;
        front.prompts.clear();
        write_records(&qa, &records);
    });
    let e = export_wds(&run, &dataroot, &out).unwrap_err().to_string();
    assert!(
        e.contains("CAM_FRONT names the original") && e.contains("the tables give"),
        "{e}"
    );
    assert!(!out.exists());
}

#[test]
fn an_export_of_an_edited_qa_jsonl_carries_no_run_files_over_and_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let dataroot = common::fixtures().join("nuscenes");
    let run = loose_run_edited(tmp.path(), |run| {
        let qa = run.join("qa.jsonl");
        let text = std::fs::read_to_string(&qa).unwrap();
        let kept: String = text.lines().skip(3).map(|l| format!("{l}\n")).collect();
        std::fs::write(&qa, kept).unwrap();
    });
    let out = tmp.path().join("out");
    let s = export_wds(&run, &dataroot, &out).unwrap();
    assert!(
        s.notes[0].contains("is not the qa.jsonl its run wrote"),
        "{:?}",
        s.notes
    );
    assert!(!out.join("summary.json").exists() && !out.join("saqa-run.json").exists());
    assert!(out.join("qa.jsonl").is_file());
}

#[test]
fn a_relative_image_root_is_recorded_as_the_folder_it_names() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let mut c = config(&out, Format::Sharegpt);
    c.tasks = vec![saqa::tasks::TaskId::Sp02];
    c.image_root = Some(saqa::generate::trainer::ImageRoot::Dir(PathBuf::from(
        "some/../root",
    )));
    c.allow_unresolved = true;
    common::generate_on_fixtures(&c);
    let run: saqa::generate::run::RunRecord =
        serde_json::from_slice(&std::fs::read(out.join("saqa-run.json")).unwrap()).unwrap();
    let want = std::env::current_dir().unwrap().join("root");
    assert_eq!(run.settings["image_root"], want.to_string_lossy().as_ref());
}

#[test]
fn combine_never_replaces_a_folder_holding_any_parts_dataroot() {
    let tmp = tempfile::tempdir().unwrap();
    let holder = tmp.path().join("holder");
    let root = holder.join("nuscenes");
    common::copy_tree(&common::fixtures().join("nuscenes"), &root);
    let (fixture_db, index) = common::fixture_world();
    let db = saqa::nuscenes::NuScenes::load(&root, "v1.0-mini").unwrap();
    let templates = saqa::tasks::Templates::bundled().unwrap();
    let parts: Vec<PathBuf> = (0..2)
        .map(|k| {
            let dir = tmp.path().join(format!("p{k}"));
            let mut c = config(&dir, Format::Jsonl);
            c.shard = Shard::new(k, 2).unwrap();
            // Part 0 reads the bundled data, part 1 the copy inside OUT.
            let db = if k == 0 { &fixture_db } else { &db };
            saqa::generate::generate(db, Some(&index), &templates, &c, &|_, _| {}).unwrap();
            dir
        })
        .collect();
    let e = combine(&parts, &holder, true).unwrap_err().to_string();
    assert!(e.contains("which this run reads"), "{e}");
    let e = combine(&parts, &root.join("x"), true)
        .unwrap_err()
        .to_string();
    assert!(e.contains("which this run only reads"), "{e}");
    assert!(root.join("v1.0-mini").is_dir(), "the dataroot is as it was");
}

#[test]
fn combine_compares_each_samples_record_member_with_qa_jsonl() {
    let tmp = tempfile::tempdir().unwrap();
    let parts = sharded(tmp.path(), Format::Webdataset, 2);
    // The same scene shard of another seed: the same ids, other pairs.
    let other = tmp.path().join("other");
    let mut c = config(&other, Format::Webdataset);
    c.shard = Shard::new(0, 2).unwrap();
    c.seed += 1;
    common::generate_on_fixtures(&c);
    let (mine, theirs) = (index_of(&parts[0]), index_of(&other));
    assert_eq!(
        mine.shards[0].samples, theirs.shards[0].samples,
        "same ids, same split"
    );
    let tar = parts[0].join("saqa-000000.tar");
    std::fs::remove_file(&tar).unwrap();
    std::fs::copy(other.join("saqa-000000.tar"), &tar).unwrap();
    let size = std::fs::metadata(&tar).unwrap().len();
    edit_index(&parts[0], |v| v["shards"][0]["bytes"] = size.into());
    let e = combine_error(&parts, &tmp.path().join("out"));
    assert!(e.contains("is not the record qa.jsonl holds for it"), "{e}");
}

#[test]
fn combine_reads_tar_names_as_tar_readers_do() {
    let tmp = tempfile::tempdir().unwrap();
    for (name, at, byte) in [("prefix", 345, b'e'), ("trailing space", 0, b' ')] {
        let parts = sharded(&tmp.path().join(name), Format::Webdataset, 2);
        let tar = parts[0].join("saqa-000000.tar");
        let mut b = std::fs::read(&tar).unwrap();
        let at = if at == 0 {
            // Just after the first member's name.
            b[..100].iter().position(|&c| c == 0).unwrap()
        } else {
            at
        };
        b[at] = byte;
        b[148..156].copy_from_slice(b"        ");
        let sum: u32 = b[..512].iter().map(|&c| u32::from(c)).sum();
        b[148..156].copy_from_slice(format!("{sum:06o}\0 ").as_bytes());
        std::fs::write(&tar, b).unwrap();
        let e = combine_error(&parts, &tmp.path().join("out"));
        // (A name with a trailing space is no `.json` member: the sample is missing.)
        let refused = ["prefix", "where qa.jsonl's records give", "samples, but"];
        assert!(refused.iter().any(|w| e.contains(w)), "{name}: {e}");
    }
}

#[test]
fn combine_refuses_a_summary_whose_draws_do_not_add_up_and_an_empty_listed_shard() {
    let tmp = tempfile::tempdir().unwrap();
    let parts = sharded(&tmp.path().join("samples"), Format::Jsonl, 2);
    let path = parts[1].join("summary.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    v["samples"] = 1000.into();
    std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
    let e = combine_error(&parts, &tmp.path().join("out"));
    assert!(
        e.contains("samples with 1 draws each are 1000 draws"),
        "{e}"
    );
    // A hand-added empty tar in the index.
    let parts = sharded(&tmp.path().join("empty"), Format::Webdataset, 2);
    let n = index_of(&parts[1]).shards.len();
    std::fs::write(parts[1].join(format!("saqa-{n:06}.tar")), [0u8; 1024]).unwrap();
    edit_index(&parts[1], |v| {
        v["shards"].as_array_mut().unwrap().push(serde_json::json!(
            {"file": format!("saqa-{n:06}.tar"), "samples": 0, "bytes": 1024}
        ))
    });
    let e = combine_error(&parts, &tmp.path().join("out"));
    assert!(e.contains("with no sample"), "{e}");
}

#[test]
fn combine_keeps_the_parts_saqa_version_and_names_a_record_twice_in_one_part() {
    let tmp = tempfile::tempdir().unwrap();
    let parts = sharded(&tmp.path().join("version"), Format::Jsonl, 2);
    for p in &parts {
        let path = p.join("saqa-run.json");
        let text = std::fs::read_to_string(&path).unwrap();
        let v = format!("\"saqa_version\": \"{}\"", env!("CARGO_PKG_VERSION"));
        std::fs::write(&path, text.replace(&v, "\"saqa_version\": \"0.0.9\"")).unwrap();
    }
    let out = tmp.path().join("out");
    combine(&parts, &out, false).unwrap();
    let run: saqa::generate::run::RunRecord =
        serde_json::from_slice(&std::fs::read(out.join("saqa-run.json")).unwrap()).unwrap();
    assert_eq!(run.saqa_version, "0.0.9");
}

#[test]
fn exported_parts_of_a_text_only_run_without_prompts_combine() {
    let tmp = tempfile::tempdir().unwrap();
    let dataroot = common::fixtures().join("nuscenes");
    let exported: Vec<PathBuf> = (0..2)
        .map(|k| {
            let run = tmp.path().join(format!("n{k}"));
            let mut c = config(&run, Format::Jsonl);
            c.tasks = vec![saqa::tasks::TaskId::Sp02, saqa::tasks::TaskId::Sr02];
            c.images = false;
            c.shard = Shard::new(k, 2).unwrap();
            common::generate_on_fixtures(&c);
            let out = tmp.path().join(format!("x{k}"));
            export_wds(&run, &dataroot, &out).unwrap();
            out
        })
        .collect();
    combine(&exported, &tmp.path().join("out"), false).unwrap();
}
