//! `saqa generate`: reproducible bytes whatever the thread count, shards that
//! partition the split, the LLaVA layout, and the summary's counts.

use crate::common;

use std::collections::BTreeSet;

use common::{fixture_world, gen_config, read_records, run_in_pool};
use saqa::generate::Format;
use saqa::source::Shard;

const ALL: [&str; 3] = ["synth-0001", "synth-0002", "synth-0003"];

fn image_bytes(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir.join("images"))
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn same_seed_same_bytes_on_one_and_two_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let sa = run_in_pool(1, &gen_config(&ALL, &a, 2, 7));
    let sb = run_in_pool(2, &gen_config(&ALL, &b, 2, 7));
    assert_eq!(sa, sb);
    let qa = std::fs::read(a.join("qa.jsonl")).unwrap();
    assert_eq!(qa, std::fs::read(b.join("qa.jsonl")).unwrap());
    assert_eq!(image_bytes(&a), image_bytes(&b));
    assert_eq!(
        std::fs::read(a.join("summary.json")).unwrap(),
        std::fs::read(b.join("summary.json")).unwrap()
    );
    // Another seed gives other pairs (their text: no image is rendered).
    let c = tmp.path().join("c");
    let mut other = gen_config(&ALL, &c, 2, 8);
    other.images = false;
    run_in_pool(2, &other);
    let texts = |dir: &std::path::Path| -> Vec<(String, String)> {
        read_records(&dir.join("qa.jsonl"))
            .into_iter()
            .map(|r| (r.question, r.answer))
            .collect()
    };
    assert_ne!(texts(&a), texts(&c));
    // No temp files are left behind.
    for dir in [&a, &b, &c] {
        for e in std::fs::read_dir(dir).unwrap() {
            assert!(
                !e.unwrap()
                    .file_name()
                    .to_string_lossy()
                    .contains(".partial")
            );
        }
    }
}

#[test]
fn three_shards_partition_the_unsharded_run() {
    let tmp = tempfile::tempdir().unwrap();
    let whole = tmp.path().join("whole");
    run_in_pool(2, &gen_config(&ALL, &whole, 2, 3));
    let whole_lines: Vec<String> = std::fs::read_to_string(whole.join("qa.jsonl"))
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    let mut union = Vec::new();
    let mut scenes_per_shard = Vec::new();
    for k in 0..3 {
        let dir = tmp.path().join(format!("shard{k}"));
        let mut config = gen_config(&ALL, &dir, 2, 3);
        config.shard = Shard { index: k, count: 3 };
        run_in_pool(2, &config);
        let lines: Vec<String> = std::fs::read_to_string(dir.join("qa.jsonl"))
            .unwrap()
            .lines()
            .map(String::from)
            .collect();
        let scenes: BTreeSet<String> = read_records(&dir.join("qa.jsonl"))
            .into_iter()
            .map(|r| r.scene)
            .collect();
        scenes_per_shard.push(scenes);
        union.extend(lines);
        // Rendered images of the shard are the whole run's images.
        for (name, bytes) in image_bytes(&dir) {
            assert_eq!(
                std::fs::read(whole.join("images").join(&name)).unwrap(),
                bytes,
                "{name}"
            );
        }
    }
    // Each shard holds whole scenes, no scene in two shards.
    for (i, a) in scenes_per_shard.iter().enumerate() {
        assert_eq!(a.len(), 1);
        for b in &scenes_per_shard[i + 1..] {
            assert!(a.is_disjoint(b));
        }
    }
    let mut sorted_union = union.clone();
    sorted_union.sort();
    let mut sorted_whole = whole_lines.clone();
    sorted_whole.sort();
    assert_eq!(sorted_union, sorted_whole);
    // Shards in scene order concatenate to the unsharded file exactly.
    assert_eq!(union, whole_lines);
}

#[test]
fn llava_layout_mirrors_the_records() {
    let tmp = tempfile::tempdir().unwrap();
    let mut config = gen_config(&["synth-0003"], tmp.path(), 1, 0);
    config.format = Format::Llava;
    run_in_pool(2, &config);
    let records = read_records(&tmp.path().join("qa.jsonl"));
    let llava: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("llava.json")).unwrap())
            .unwrap();
    let items = llava.as_array().unwrap();
    assert_eq!(items.len(), records.len());
    for (item, r) in items.iter().zip(&records) {
        assert_eq!(item["id"], r.id.as_str());
        let images = item["image"].as_array().unwrap();
        assert_eq!(images.len(), 6);
        let conv = item["conversations"].as_array().unwrap();
        assert_eq!(conv[0]["from"], "human");
        assert_eq!(conv[1]["from"], "gpt");
        let human = conv[0]["value"].as_str().unwrap();
        assert!(human.starts_with("<image>\n<image>\n<image>\n<image>\n<image>\n<image>\n"));
        assert!(human.ends_with(&r.question));
        assert_eq!(conv[1]["value"], r.answer.as_str());
    }
}

#[test]
fn summary_counts_every_pair_made_or_skipped() {
    let tmp = tempfile::tempdir().unwrap();
    let s = run_in_pool(2, &gen_config(&ALL, tmp.path(), 3, 1));
    assert_eq!(s.samples, 30);
    for (task, c) in &s.per_task {
        let skipped: usize = c.skipped.values().sum();
        assert_eq!(c.made + skipped, 30 * 3, "{task}");
    }
    let records = read_records(&tmp.path().join("qa.jsonl"));
    assert_eq!(records.len(), s.records);
    let ids: BTreeSet<&str> = records.iter().map(|r| r.id.as_str()).collect();
    assert_eq!(ids.len(), records.len(), "ids are unique");
    // Every task made pairs on the example data.
    assert!(s.per_task.values().all(|c| c.made > 0));
    // Rendered image files exist for every rendered reference.
    for r in &records {
        for img in &r.images {
            if img.rendered {
                assert!(tmp.path().join(&img.path).is_file(), "{}", img.path);
            } else {
                assert!(
                    common::fixtures()
                        .join("nuscenes")
                        .join(&img.path)
                        .is_file(),
                    "{}",
                    img.path
                );
            }
        }
    }
}

#[test]
fn no_images_records_the_same_pairs_and_prompt_geometry() {
    let with = tempfile::tempdir().unwrap();
    let without = tempfile::tempdir().unwrap();
    let a = run_in_pool(2, &gen_config(&ALL, with.path(), 2, 5));
    let mut config = gen_config(&ALL, without.path(), 2, 5);
    config.images = false;
    let b = run_in_pool(2, &config);
    assert!(a.images_rendered > 0);
    assert_eq!(b.images_rendered, 0);
    assert_eq!((a.records, &a.per_task), (b.records, &b.per_task));
    assert!(!without.path().join("images").exists());
    let (ra, rb) = (
        read_records(&with.path().join("qa.jsonl")),
        read_records(&without.path().join("qa.jsonl")),
    );
    let (db, _) = fixture_world();
    let mut prompted = 0;
    for (x, y) in ra.iter().zip(&rb) {
        // Same pair, target and prompt geometry; only where the image is differs.
        assert_eq!(
            (&x.id, &x.question, &x.answer, &x.target),
            (&y.id, &y.question, &y.answer, &y.target)
        );
        for (ix, iy) in x.images.iter().zip(&y.images) {
            assert_eq!((&ix.camera, &ix.prompts), (&iy.camera, &iy.prompts));
            assert!(!iy.rendered);
            // The text-only record points at the original camera image.
            assert!(db.dataroot.join(&iy.path).is_file(), "{}", iy.path);
            if ix.rendered {
                prompted += 1;
                assert!(!iy.prompts.is_empty());
            } else {
                assert_eq!(ix.path, iy.path);
            }
        }
    }
    assert_eq!(prompted, a.images_rendered);
}

#[test]
fn two_shards_of_three_scenes_concatenate_to_the_unsharded_file() {
    let tmp = tempfile::tempdir().unwrap();
    let config = |out: &std::path::Path, shard: Shard| {
        let mut c = gen_config(&ALL, out, 1, 0);
        c.tasks = vec![saqa::tasks::TaskId::Sp02, saqa::tasks::TaskId::Sr02];
        c.images = false;
        c.shard = shard;
        c
    };
    let whole = tmp.path().join("whole");
    run_in_pool(2, &config(&whole, Shard { index: 0, count: 1 }));
    let mut joined = Vec::new();
    let mut scenes = Vec::new();
    for k in 0..2 {
        let dir = tmp.path().join(format!("shard{k}"));
        let s = run_in_pool(2, &config(&dir, Shard { index: k, count: 2 }));
        scenes.push(s.scenes);
        joined.extend(std::fs::read(dir.join("qa.jsonl")).unwrap());
    }
    assert_eq!(
        scenes,
        vec![1, 2],
        "contiguous ranges of the sorted scene list"
    );
    assert!(joined == std::fs::read(whole.join("qa.jsonl")).unwrap());
}

#[test]
fn blind_records_the_same_pairs_on_grey_images() {
    let seeing = tempfile::tempdir().unwrap();
    let blind = tempfile::tempdir().unwrap();
    let a = run_in_pool(2, &gen_config(&ALL, seeing.path(), 2, 5));
    let mut config = gen_config(&ALL, blind.path(), 2, 5);
    config.blind = true;
    let b = run_in_pool(2, &config);
    assert_eq!((a.records, &a.per_task), (b.records, &b.per_task));
    let (ra, rb) = (
        read_records(&seeing.path().join("qa.jsonl")),
        read_records(&blind.path().join("qa.jsonl")),
    );
    let mut shared = BTreeSet::new();
    // (dark pixels, all pixels) of each image file, decoded once: the shared
    // blank images are every record's.
    let mut darkness = std::collections::HashMap::new();
    for (x, y) in ra.iter().zip(&rb) {
        assert_eq!(
            (&x.id, &x.question, &x.answer, &x.target),
            (&y.id, &y.question, &y.answer, &y.target)
        );
        for (ix, iy) in x.images.iter().zip(&y.images) {
            assert_eq!((&ix.camera, &ix.prompts), (&iy.camera, &iy.prompts));
            // Every image is the run's own: none is read from the dataroot.
            assert!(iy.rendered, "{}", iy.path);
            let &mut (dark, all) = darkness.entry(iy.path.clone()).or_insert_with(|| {
                let img = image::open(blind.path().join(&iy.path)).unwrap().to_rgb8();
                let dark = img
                    .as_raw()
                    .chunks_exact(3)
                    .filter(|p| p.iter().all(|c| c.abs_diff(64) <= 2))
                    .count();
                (dark, (img.width() * img.height()) as usize)
            });
            if ix.rendered {
                // The prompted camera: its prompt drawn on the grey (an
                // SP-04 mask of a near object may cover most of it).
                assert_eq!(iy.path, ix.path);
                assert!(dark > 0 && dark < all, "{}: {dark} of {all}", iy.path);
            } else {
                assert!(iy.path.starts_with("images/blind_"), "{}", iy.path);
                assert_eq!(dark, all, "{}", iy.path);
                shared.insert(iy.path.clone());
            }
        }
    }
    // One blank per camera size, counted once.
    assert_eq!(shared.len(), 1, "{shared:?}");
    assert_eq!(b.images_rendered, a.images_rendered + shared.len());
    // Blind needs rendered images.
    let mut text_only = gen_config(&ALL, blind.path(), 2, 5);
    text_only.blind = true;
    text_only.images = false;
    let e = text_only.check().unwrap_err();
    assert!(e.contains("blind") && e.contains("no images"), "{e}");
}

#[test]
fn sp01_yes_sets_the_wanted_answer_and_skips_samples_without_it() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |name: &str, p: Option<f64>, threads: usize| {
        let mut config = gen_config(&ALL, &tmp.path().join(name), 3, 4);
        config.tasks = vec![saqa::tasks::TaskId::Sp01];
        config.images = false;
        config.task_config.sp01_yes = p;
        let summary = run_in_pool(threads, &config);
        let records = read_records(&tmp.path().join(name).join("qa.jsonl"));
        (summary, records)
    };
    let drivable = |r: &saqa::generate::QaRecord| match r.target {
        saqa::tasks::Target::DrivablePoint { drivable, .. } => drivable,
        _ => unreachable!(),
    };
    let (plain, plain_records) = run("plain", None, 2);
    let no_wanted = |s: &saqa::generate::Summary| {
        s.per_task[&saqa::tasks::TaskId::Sp01]
            .skipped
            .get(&saqa::tasks::Skip::NoWantedAnswer)
            .copied()
            .unwrap_or(0)
    };
    assert_eq!(no_wanted(&plain), 0);
    for (p, want) in [(1.0, true), (0.0, false)] {
        let (s, records) = run(&format!("p{p}"), Some(p), 2);
        assert!(records.iter().all(|r| drivable(r) == want), "p = {p}");
        // Every draw is made or skipped with its reason, never answered otherwise.
        assert_eq!(s.records + no_wanted(&s), plain.records, "p = {p}");
        // A pair whose plain draw already has the wanted answer is the plain pair.
        for r in &plain_records {
            if drivable(r) == want {
                assert!(
                    records
                        .iter()
                        .any(|x| x.id == r.id && x.question == r.question)
                );
            }
        }
    }
    let (half, records) = run("half", Some(0.5), 2);
    let yes = records.iter().filter(|r| drivable(r)).count();
    assert!(yes > 0 && yes < records.len(), "{yes} of {}", records.len());
    assert_eq!(half.records + no_wanted(&half), plain.records);
    // The same bytes on one thread.
    let _ = run("half1", Some(0.5), 1);
    assert_eq!(
        std::fs::read(tmp.path().join("half/qa.jsonl")).unwrap(),
        std::fs::read(tmp.path().join("half1/qa.jsonl")).unwrap()
    );
    // A fraction outside 0..1 is refused before anything is read.
    let mut bad = gen_config(&ALL, &tmp.path().join("bad"), 1, 0);
    bad.task_config.sp01_yes = Some(1.5);
    assert!(bad.check().unwrap_err().contains("sp01_yes 1.5"));
    bad.task_config.sp01_yes = Some(f64::NAN);
    assert!(bad.check().is_err());
    let loader = saqa::loader::LoaderConfig {
        task_config: saqa::tasks::TaskConfig {
            sp01_yes: Some(-0.1),
            ..Default::default()
        },
        ..Default::default()
    };
    assert!(loader.check().unwrap_err().contains("sp01_yes"));
}

#[test]
fn per_task_draws_set_the_mix_and_keep_every_other_pair() {
    let tmp = tempfile::tempdir().unwrap();
    // The mix is in the records and counts: no image is rendered.
    let mut plain_config = gen_config(&ALL, &tmp.path().join("plain"), 1, 3);
    plain_config.images = false;
    let plain = run_in_pool(2, &plain_config);
    let mut config = gen_config(&ALL, &tmp.path().join("mix"), 1, 3);
    config.images = false;
    config.per_task.insert(saqa::tasks::TaskId::Sp02, 3);
    let mix = run_in_pool(2, &config);
    let drawn = |s: &saqa::generate::Summary, t| {
        let c = &s.per_task[&t];
        c.made + c.skipped.values().sum::<usize>()
    };
    for t in saqa::tasks::TaskId::ALL {
        let factor = if t == saqa::tasks::TaskId::Sp02 { 3 } else { 1 };
        assert_eq!(drawn(&mix, t), factor * drawn(&plain, t), "{t}");
    }
    // Draw 0 of every task is the plain run's pair; SP-02 adds draws 1 and 2.
    let (a, b) = (
        read_records(&tmp.path().join("plain/qa.jsonl")),
        read_records(&tmp.path().join("mix/qa.jsonl")),
    );
    let extra: Vec<_> = b
        .iter()
        .filter(|r| !a.iter().any(|x| x.id == r.id))
        .collect();
    assert!(!extra.is_empty());
    assert!(
        extra
            .iter()
            .all(|r| r.task == saqa::tasks::TaskId::Sp02 && !r.id.ends_with("-0"))
    );
    for r in &a {
        let same = b.iter().find(|x| x.id == r.id).expect("kept");
        assert_eq!((&same.question, &same.target), (&r.question, &r.target));
    }
    // A count for a task the run does not draw, or out of range, is refused.
    let mut bad = gen_config(&ALL, &tmp.path().join("bad"), 1, 0);
    bad.tasks = vec![saqa::tasks::TaskId::Sp01];
    bad.per_task.insert(saqa::tasks::TaskId::Sp02, 2);
    assert!(bad.check().unwrap_err().contains("does not draw SP-02"));
    bad.tasks = vec![saqa::tasks::TaskId::Sp02];
    bad.per_task.insert(saqa::tasks::TaskId::Sp02, 0);
    assert!(bad.check().unwrap_err().contains("SP-02: per_sample 0"));
    assert_eq!(
        saqa::tasks::parse_per_sample("2, SP-02=5,sr01=1").unwrap(),
        (
            Some(2),
            [
                (saqa::tasks::TaskId::Sp02, 5),
                (saqa::tasks::TaskId::Sr01, 1)
            ]
            .into_iter()
            .collect()
        )
    );
    for bad in ["2,3", "SP-02=1,SP-02=2", "SP-02=x", "x"] {
        assert!(saqa::tasks::parse_per_sample(bad).is_err(), "{bad}");
    }
}

#[test]
fn balanced_targets_spread_over_distance_groups_and_stay_distinct() {
    use saqa::tasks::{TargetBalance, TaskId};
    let tmp = tempfile::tempdir().unwrap();
    let share = |balance: TargetBalance, per_sample: usize, name: &str| {
        let mut config = gen_config(&ALL, &tmp.path().join(name), per_sample, 0);
        config.images = false;
        config.tasks = vec![TaskId::Sp02, TaskId::Sr04];
        config.task_config.balance = balance;
        let summary = run_in_pool(2, &config);
        let records = read_records(&tmp.path().join(name).join("qa.jsonl"));
        let mut groups = std::collections::BTreeMap::<usize, usize>::new();
        for r in records.iter().filter(|r| r.task == TaskId::Sp02) {
            if let saqa::tasks::Target::Object { object } = &r.target {
                let g = TargetBalance::Distance
                    .group(object.class, [object.center[0], object.center[1]]);
                *groups.entry(g.unwrap()).or_default() += 1;
            }
        }
        let n: usize = groups.values().sum();
        (
            summary,
            records,
            *groups.values().max().unwrap() as f64 / n as f64,
        )
    };
    let (plain, _, plain_share) = share(TargetBalance::Candidates, 1, "plain");
    let (balanced, _, balanced_share) = share(TargetBalance::Distance, 1, "distance");
    // The near group dominates the plain draw; balanced, it holds less.
    assert!(
        balanced_share < plain_share,
        "{balanced_share} vs {plain_share}"
    );
    assert_eq!(plain.records, balanced.records);
    // Every draw of a sample is still a distinct target: all of them, in another order.
    let (_, all_plain, _) = share(TargetBalance::Candidates, 1000, "all-plain");
    let (_, all_balanced, _) = share(TargetBalance::Class, 1000, "all-class");
    let targets = |rs: &[saqa::generate::QaRecord]| {
        let mut v: Vec<String> = rs
            .iter()
            .map(|r| {
                format!(
                    "{} {}",
                    r.sample_token,
                    serde_json::to_string(&r.target).unwrap()
                )
            })
            .collect();
        v.sort();
        v
    };
    assert_eq!(targets(&all_plain), targets(&all_balanced));
}

#[test]
fn balanced_and_mixed_runs_are_the_same_bytes_on_one_and_two_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |threads: usize, name: &str| {
        let mut config = gen_config(&ALL, &tmp.path().join(name), 2, 9);
        config.images = false;
        config.task_config.balance = saqa::tasks::TargetBalance::Class;
        config.task_config.sp01_yes = Some(0.5);
        config.per_task.insert(saqa::tasks::TaskId::Sr04, 4);
        run_in_pool(threads, &config);
        std::fs::read(tmp.path().join(name).join("qa.jsonl")).unwrap()
    };
    assert_eq!(run(1, "one"), run(2, "two"));
}
