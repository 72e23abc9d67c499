//! The `saqa` command end to end: `--json` keys of the evaluators, `stats`
//! and `show` on a generated run, and the advice the CLI adds to library
//! errors.

use crate::common;

use common::{gen_config, read_records, run_in_pool, write_lines};

const ALL: [&str; 3] = ["synth-0001", "synth-0002", "synth-0003"];

/// `saqa ARGS` run in `dir`.
fn saqa_in(dir: &std::path::Path, args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_saqa"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

/// [`saqa_in`] of a command that must succeed: its stdout.
fn saqa_ok(dir: &std::path::Path, args: &[&str]) -> String {
    let out = saqa_in(dir, args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn eval_cli_json_keys() {
    let tmp = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_saqa");
    let run = |args: &[&str]| {
        let out = std::process::Command::new(bin).args(args).output().unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        out.stdout
    };
    let b = tmp.path().join("b.jsonl");
    run(&[
        "bench",
        "grounding",
        "--split",
        "val",
        "--out",
        b.to_str().unwrap(),
    ]);
    let lines: Vec<String> = std::fs::read_to_string(&b)
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            for k in [
                "id",
                "sample_token",
                "annotation_token",
                "camera",
                "box_2d",
                "range",
                "question",
                "answer",
                "target",
            ] {
                assert!(v.get(k).is_some(), "{k}");
            }
            v["prediction"] = v["answer"].clone();
            v.to_string()
        })
        .collect();
    let p = tmp.path().join("p.jsonl");
    write_lines(&p, &lines);
    let v: serde_json::Value =
        serde_json::from_slice(&run(&["eval", "grounding", p.to_str().unwrap(), "--json"]))
            .unwrap();
    for k in ["miou", "n", "n_unparsed", "class_accuracy"] {
        assert!(v.get(k).is_some(), "{k}");
    }
    for r in ["0-15", "15-30", "30-45", "45-inf"] {
        assert!(v["ranges"][r]["count"].is_u64() && v["ranges"][r]["miou"].is_f64());
    }
    let g = tmp.path().join("g.jsonl");
    run(&[
        "bench",
        "planning",
        "--split",
        "train",
        "--map",
        "--out",
        g.to_str().unwrap(),
    ]);
    let preds: Vec<String> = std::fs::read_to_string(&g)
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            serde_json::json!({"sample_token": v["sample_token"], "trajectory": v["gt_trajectory"]})
                .to_string()
        })
        .collect();
    let pp = tmp.path().join("pp.jsonl");
    write_lines(&pp, &preds);
    let v: serde_json::Value = serde_json::from_slice(&run(&[
        "eval",
        "planning",
        pp.to_str().unwrap(),
        "--gt",
        g.to_str().unwrap(),
        "--json",
    ]))
    .unwrap();
    for k in ["n_valid", "n_unparsed"] {
        assert!(v.get(k).is_some(), "{k}");
    }
    for m in [
        "l2",
        "collision",
        "intersection",
        "l2_at",
        "collision_mean",
        "collision_at",
        "intersection_mean",
        "intersection_at",
    ] {
        for h in ["1s", "2s", "3s", "avg"] {
            assert_eq!(v[m][h], 0.0, "{m} {h}");
        }
    }
    // The end-to-end codes' own numbers, named as their code names them.
    for (code, fields) in [
        (
            "vad",
            &[
                "plan_L2",
                "plan_L2_stp3",
                "plan_obj_col",
                "plan_obj_col_stp3",
                "plan_obj_box_col",
                "plan_obj_box_col_stp3",
            ][..],
        ),
        ("uniad", &["L2", "obj_col", "obj_box_col"][..]),
    ] {
        for f in fields {
            assert_eq!(v[code][f]["avg"], 0.0, "{code}.{f}");
        }
    }
    let l = tmp.path().join("l.jsonl");
    write_lines(&l, &[r#"{"id": "1", "prediction": "Go straight.", "references": ["go straight", "keep going straight"]}"#.into()]);
    let v: serde_json::Value =
        serde_json::from_slice(&run(&["eval", "language", l.to_str().unwrap(), "--json"])).unwrap();
    for k in [
        "n",
        "bleu_1",
        "bleu_2",
        "bleu_3",
        "bleu_4",
        "rouge_l",
        "cider",
        "cider_x100",
    ] {
        assert!(v.get(k).is_some(), "{k}");
    }
}

/// Pixels of a `saqa show` picture's bird's-eye view (x >= 1200) in the
/// colour of the objects the answer names.
fn target_pixels(img: &image::RgbImage) -> usize {
    (1200..img.width())
        .flat_map(|x| (0..img.height()).map(move |y| (x, y)))
        .filter(|&(x, y)| img.get_pixel(x, y).0 == [230, 40, 40])
        .count()
}

#[test]
fn stats_and_show_on_generated_pairs() {
    let tmp = tempfile::tempdir().unwrap();
    let s = run_in_pool(2, &gen_config(&ALL, tmp.path(), 2, 4));
    let qa = tmp.path().join("qa.jsonl");
    let records = read_records(&qa);
    let stats = saqa::generate::stats::DatasetStats::of(&records);
    assert_eq!(stats.records, s.records);
    for (task, n) in &stats.per_task {
        assert_eq!(*n, s.per_task[task].made);
    }
    assert_eq!(
        stats.sp01_yes + stats.sp01_no,
        s.per_task[&saqa::tasks::TaskId::Sp01].made
    );
    assert!(stats.sp01_no > 0, "the two-lane val scene gives No answers");
    // The CLI: stats as JSON, and one picture per task.
    let bin = env!("CARGO_BIN_EXE_saqa");
    let out = std::process::Command::new(bin)
        .args(["stats", qa.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["records"], s.records);
    let fixtures = common::fixtures().join("nuscenes");
    for task in saqa::tasks::TaskId::ALL {
        let r = records.iter().find(|r| r.task == task).unwrap();
        let png = tmp.path().join(format!("{}.png", task.code()));
        let out = std::process::Command::new(bin)
            .args([
                "show",
                &r.id,
                "--qa",
                qa.to_str().unwrap(),
                "--out",
                png.to_str().unwrap(),
            ])
            .args(["--dataroot", fixtures.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let img = image::open(&png).unwrap().to_rgb8();
        assert_eq!((img.width(), img.height()), (1800, 600));
        // The view is fitted to the answer: the named objects (red) are in
        // the bird's-eye view (x >= 1200) whatever their distance.
        let names_objects = match &r.target {
            saqa::tasks::Target::DrivablePoint { .. } => false,
            saqa::tasks::Target::LaneObjects { objects, .. } => !objects.is_empty(),
            _ => true,
        };
        let red = target_pixels(&img);
        assert_eq!(red > 0, names_objects, "{} ({red} target pixels)", r.id);
    }
    // The farthest SP-02 target of the run is in view too.
    let far = records
        .iter()
        .filter(|r| r.task == saqa::tasks::TaskId::Sp02)
        .max_by(|a, b| {
            let d = |r: &saqa::generate::QaRecord| match &r.target {
                saqa::tasks::Target::Object { object } => object.center[0].hypot(object.center[1]),
                _ => 0.0,
            };
            d(a).total_cmp(&d(b))
        })
        .unwrap();
    let png = tmp.path().join("far.png");
    let status = std::process::Command::new(bin)
        .args([
            "show",
            &far.id,
            "--qa",
            qa.to_str().unwrap(),
            "--out",
            png.to_str().unwrap(),
        ])
        .args(["--dataroot", fixtures.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(status.success());
    let img = image::open(&png).unwrap().to_rgb8();
    let red = target_pixels(&img);
    assert!(red > 20, "{}: {red} target pixels", far.id);
    // A bad line in qa.jsonl is an error naming its line.
    let bad = tmp.path().join("bad.jsonl");
    let mut text = std::fs::read_to_string(&qa).unwrap();
    text.push_str("{\"id\": 3}\n");
    std::fs::write(&bad, text).unwrap();
    let out = std::process::Command::new(bin)
        .args(["stats", bad.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("bad.jsonl:{}:", records.len() + 1)),
        "{err}"
    );
}

#[test]
fn missing_split_file_gets_the_flag_advice() {
    // The library names no flag (tests/openlane_splits.rs); the CLI adds it.
    let Some(data) = common::shared_data("missing_split_file_gets_the_flag_advice") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_saqa"))
        .args(["bench", "grounding", "--dataroot"])
        .arg(data.join("nuscenes-sample"))
        .arg("--out")
        .arg(tmp.path().join("b.jsonl"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("pass it with --splits FILE"),
        "{err}"
    );
}

#[test]
fn a_closed_stdout_ends_the_command_quietly_not_with_a_panic() {
    // `saqa inspect | head -1`: the reader is gone before saqa writes.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_saqa"))
        .arg("inspect")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(out.status.code(), Some(141), "{err}");
}

#[test]
fn the_blind_baseline_is_scored_beside_the_model() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| saqa_in(tmp.path(), args);
    let ok = |args: &[&str]| saqa_ok(tmp.path(), args);
    ok(&["generate", "--split", "val", "--no-images", "--out", "val"]);
    let said = ok(&[
        "bench",
        "baseline",
        "--split",
        "train",
        "--qa",
        "val/qa.jsonl",
        "--out",
        "blind.jsonl",
    ]);
    assert!(said.contains("blind answers in blind.jsonl"), "{said}");
    let table = ok(&[
        "eval",
        "qa",
        "blind.jsonl",
        "--qa",
        "val/qa.jsonl",
        "--baseline",
        "blind.jsonl",
    ]);
    assert!(table.contains("| baseline |"), "{table}");
    let json = ok(&[
        "eval",
        "qa",
        "blind.jsonl",
        "--qa",
        "val/qa.jsonl",
        "--baseline",
        "blind.jsonl",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    // The baseline scored as the model: the same report twice.
    assert_eq!(v["baseline"]["tasks"], v["tasks"], "{v}");
    assert_eq!(v["tasks"].as_object().unwrap().len(), 8);
    // Without records to answer, or over them, it refuses.
    let out = run(&["bench", "baseline", "--split", "train", "--out", "x.jsonl"]);
    assert!(!out.status.success());
    let out = run(&[
        "bench",
        "baseline",
        "--qa",
        "val/qa.jsonl",
        "--out",
        "val/qa.jsonl",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is the file of records to answer"), "{err}");
    assert!(
        std::fs::read_to_string(tmp.path().join("val/qa.jsonl"))
            .unwrap()
            .contains("\"question\"")
    );
}

#[test]
fn generate_and_stats_warn_of_lopsided_answers_with_the_fix() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_saqa"))
            .args(args)
            .current_dir(tmp.path())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    // The example data's train split: every SP-01 draw is Yes.
    let err = run(&[
        "generate",
        "--split",
        "train",
        "--no-images",
        "--out",
        "plain",
    ]);
    assert!(
        err.contains("warning: SP-01 answers are 100.0 % Yes") && err.contains("--sp01-yes 0.5"),
        "{err}"
    );
    assert!(run(&["stats", "plain/qa.jsonl"]).contains("warning: SP-01 answers are 100.0 % Yes"));
    let err = run(&[
        "generate",
        "--split",
        "train",
        "--no-images",
        "--sp01-yes",
        "0.5",
        "--out",
        "balanced",
    ]);
    assert!(!err.contains("warning"), "{err}");
}

#[test]
fn epoch_and_the_drivable_rule_reach_the_records_and_the_run_record() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        let common = [
            "generate",
            "--split",
            "train",
            "--tasks",
            "SP-01,SR-03",
            "--no-images",
        ];
        saqa_ok(tmp.path(), &[&common[..], args].concat());
    };
    run(&["--out", "e0"]);
    run(&["--epoch", "1", "--out", "e1"]);
    run(&["--sp01-drivable", "lane-segments", "--out", "ls"]);
    let read = |d: &str, f: &str| std::fs::read_to_string(tmp.path().join(d).join(f)).unwrap();
    assert_ne!(
        read("e0", "qa.jsonl"),
        read("e1", "qa.jsonl"),
        "epoch 1 re-draws"
    );
    let settings = |d: &str| {
        serde_json::from_str::<serde_json::Value>(&read(d, "saqa-run.json")).unwrap()["settings"]
            .clone()
    };
    assert_eq!(settings("e1")["epoch"], 1);
    assert_eq!(settings("e0")["sp01_drivable"], "centerlines");
    assert_eq!(settings("ls")["sp01_drivable"], "lane-segments");
    // The example's lane lines are half a lane from the centerlines: the two
    // rules agree on its points.
    assert_eq!(read("e0", "qa.jsonl"), read("ls", "qa.jsonl"));
}

#[test]
fn a_benchmark_carries_a_manifest_that_names_it_and_eval_checks_it() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| saqa_in(tmp.path(), args);
    let ok = |args: &[&str]| saqa_ok(tmp.path(), args);
    let manifest = |f: &str| -> serde_json::Value {
        serde_json::from_str(
            &std::fs::read_to_string(tmp.path().join(format!("{f}.manifest.json"))).unwrap(),
        )
        .unwrap()
    };
    ok(&["bench", "grounding", "--out", "a.jsonl"]);
    ok(&["bench", "grounding", "--out", "b.jsonl"]);
    let (a, b) = (manifest("a.jsonl"), manifest("b.jsonl"));
    // The same command on the same data: the same id and hash.
    assert_eq!(a, b);
    let bytes = std::fs::read(tmp.path().join("a.jsonl")).unwrap();
    let sha = saqa::bench::manifest::sha256_hex(&bytes);
    assert_eq!(a["sha256"], sha.as_str());
    assert_eq!(
        a["id"],
        format!("saqa-grounding-val-{}", &sha[..12]).as_str()
    );
    assert_eq!(a["records"], bytes.iter().filter(|&&c| c == b'\n').count());
    assert_eq!(
        (a["kind"].as_str(), a["split"].as_str(), a["seed"].as_u64()),
        (Some("grounding"), Some("val"), Some(0))
    );
    let tables = common_tables();
    assert_eq!(
        a["data"]["tables"]["sample.json"],
        saqa::bench::manifest::file_sha256(&tables.join("sample.json"))
            .unwrap()
            .as_str()
    );
    assert_eq!(a["data"]["version"], "v1.0-mini");
    assert_eq!(a["data"]["split_scenes"], 1);
    let id = a["id"].as_str().unwrap().to_string();
    // The baseline's answers carry the id; eval prints it and checks it.
    ok(&[
        "bench",
        "baseline",
        "--grounding",
        "a.jsonl",
        "--split",
        "train",
        "--out",
        "p.jsonl",
    ]);
    let preds = std::fs::read_to_string(tmp.path().join("p.jsonl")).unwrap();
    assert!(
        preds
            .lines()
            .all(|l| l.contains(&format!("\"benchmark\":\"{id}\"")))
    );
    let text = ok(&["eval", "grounding", "p.jsonl", "--bench", "a.jsonl"]);
    assert!(
        text.starts_with(&format!("benchmark {id} (sha256 {sha})")),
        "{text}"
    );
    let json: serde_json::Value = serde_json::from_str(&ok(&[
        "eval",
        "grounding",
        "p.jsonl",
        "--bench",
        "a.jsonl",
        "--json",
    ]))
    .unwrap();
    assert_eq!(
        json["benchmark"],
        serde_json::json!({"id": id, "sha256": sha})
    );
    // Predictions made for another benchmark are refused with both ids.
    std::fs::write(
        tmp.path().join("other.jsonl"),
        preds.replace(&id, "saqa-grounding-val-000000000000"),
    )
    .unwrap();
    let out = run(&["eval", "grounding", "other.jsonl", "--bench", "a.jsonl"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && err.contains("saqa-grounding-val-000000000000")
            && err.contains(&id),
        "{err}"
    );
    // A benchmark edited after it was written is refused by hash, before scoring.
    std::fs::write(
        tmp.path().join("a.jsonl"),
        [bytes.as_slice(), b"\n"].concat(),
    )
    .unwrap();
    let out = run(&["eval", "grounding", "p.jsonl", "--bench", "a.jsonl"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("changed after saqa wrote it") && err.contains(&sha),
        "{err}"
    );
    let out = run(&[
        "bench",
        "baseline",
        "--grounding",
        "a.jsonl",
        "--split",
        "train",
        "--out",
        "q.jsonl",
    ]);
    assert!(!out.status.success());
    // Planning: the protocol and the map files by hash.
    ok(&["bench", "planning", "--map", "--out", "plan.jsonl"]);
    let m = manifest("plan.jsonl");
    assert_eq!(m["kind"], "planning");
    assert_eq!(m["options"]["protocol"], "omnidrive");
    assert!(m["options"]["maps"]["synth-town.json"].is_string(), "{m}");
}

fn common_tables() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/nuscenes/v1.0-mini")
}

#[test]
fn shards_from_the_command_line_combine_into_the_unsharded_run() {
    let tmp = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_saqa");
    let run = |args: &[&str]| std::process::Command::new(bin).args(args).output().unwrap();
    let p = |name: &str| tmp.path().join(name).to_string_lossy().into_owned();
    let wds = [
        "--split",
        "train",
        "--format",
        "webdataset",
        "--shard-size",
        "2MB",
    ];
    let whole = run(&[&["generate", "--out", &p("whole")][..], &wds].concat());
    assert!(
        whole.status.success(),
        "{}",
        String::from_utf8_lossy(&whole.stderr)
    );
    for k in 0..2 {
        let shard = format!("{k}/2");
        let part = p(&format!("part-{k}"));
        let o = run(&[&["generate", "--out", &part, "--shard", &shard][..], &wds].concat());
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let o = run(&[
        "combine",
        &p("part-0"),
        &p("part-1"),
        "--out",
        &p("combined"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("2 parts (webdataset)"), "{stdout}");
    for file in ["qa.jsonl", "summary.json"] {
        assert_eq!(
            std::fs::read(tmp.path().join("combined").join(file)).unwrap(),
            std::fs::read(tmp.path().join("whole").join(file)).unwrap(),
            "{file}"
        );
    }
    // Export packs the loose files of a run into the same shards.
    let loose = run(&["generate", "--split", "train", "--out", &p("loose")]);
    assert!(loose.status.success());
    let qa = p("loose/qa.jsonl");
    let o = run(&[
        "export",
        &qa,
        "--format",
        "webdataset",
        "--shard-size",
        "2MB",
        "--out",
        &p("exported"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        common::files_under(&tmp.path().join("exported"))
            .into_iter()
            .filter(|(k, _)| k.extension().is_some_and(|e| e == "tar"))
            .eq(common::files_under(&tmp.path().join("whole"))
                .into_iter()
                .filter(|(k, _)| k.extension().is_some_and(|e| e == "tar"))),
        "export's shards are generate's"
    );
    // Refusals name what is wrong.
    let o = run(&["combine", &p("part-1"), &p("part-0"), "--out", &p("c2")]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("scene shard 1/2, expected 0/2"));
    let o = run(&["combine", &p("nowhere"), "--out", &p("c2")]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("nowhere: no such folder"));
    let o = run(&[
        "generate",
        "--format",
        "webdataset",
        "--shard-size",
        "1.5G",
        "--out",
        &p("c2"),
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("expected a byte count"));
    // Parquet: written by a build with the feature, refused with its name by one without.
    let o = run(&[
        "generate",
        "--split",
        "train",
        "--format",
        "parquet",
        "--out",
        &p("pq"),
    ]);
    if o.status.success() {
        assert!(tmp.path().join("pq/data/saqa-000000.parquet").is_file());
    } else {
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains("cargo feature `parquet`"), "{e}");
        assert!(!tmp.path().join("pq").exists());
    }
    assert!(!tmp.path().join("c2").exists());
}
