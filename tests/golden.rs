//! Golden snapshots: every task on the example data (scene synth-0003, seed
//! 42) and the lane-free tasks on the real keyframe, as readable text under
//! tests/golden/. Review a change with `git diff`; accept it with
//! `SAQA_UPDATE_GOLDEN=1 cargo test --test suite golden::`.

use crate::common;

use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::Path;

use saqa::generate::{PromptGeometry, QaRecord, Summary, generate};
use saqa::nuscenes::NuScenes;
use saqa::tasks::{TaskId, Templates};

/// Numbers in the snapshot: 3 decimals, so the text stays readable.
fn round_json(v: &serde_json::Value) -> serde_json::Value {
    match v {
        serde_json::Value::Number(n) => match n.as_f64() {
            Some(f) if n.is_f64() => serde_json::json!((f * 1000.0).round() / 1000.0),
            _ => v.clone(),
        },
        serde_json::Value::Array(a) => serde_json::Value::Array(a.iter().map(round_json).collect()),
        serde_json::Value::Object(o) => o.iter().map(|(k, v)| (k.clone(), round_json(v))).collect(),
        other => other.clone(),
    }
}

fn snapshot(records: &[QaRecord], summary: &Summary, task: TaskId) -> String {
    let mut s = String::new();
    let c = &summary.per_task[&task];
    let _ = writeln!(s, "# {task}: {} made", c.made);
    for (skip, n) in &c.skipped {
        let _ = writeln!(s, "# skipped: {} x{n}", skip.reason());
    }
    for r in records.iter().filter(|r| r.task == task) {
        let _ = writeln!(s, "\n[{}]", r.id);
        let _ = writeln!(s, "Q: {}", r.question);
        let _ = writeln!(s, "A: {}", r.answer);
        let target = round_json(&serde_json::to_value(&r.target).unwrap());
        let _ = writeln!(s, "target: {target}");
        for img in r.images.iter().filter(|i| i.rendered) {
            let prompts: Vec<String> = img
                .prompts
                .iter()
                .map(|p| match p {
                    PromptGeometry::Arrow { tail, tip } => {
                        format!(
                            "arrow {:.1},{:.1} -> {:.1},{:.1}",
                            tail[0], tail[1], tip[0], tip[1]
                        )
                    }
                    PromptGeometry::Mask { pixels, .. } => format!("mask {pixels:?}"),
                })
                .collect();
            let _ = writeln!(s, "image: {} {}", img.camera, prompts.join("; "));
        }
    }
    s
}

fn check(dir: &Path, name: &str, actual: &str) {
    let path = dir.join(name);
    if std::env::var_os("SAQA_UPDATE_GOLDEN").is_some() {
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(&path, actual).unwrap();
        return;
    }
    let expected = std::fs::read_to_string(&path).unwrap_or_else(|_| {
        panic!(
            "{} is missing: run SAQA_UPDATE_GOLDEN=1 cargo test --test suite golden::",
            path.display()
        )
    });
    if expected != actual {
        let line = expected
            .lines()
            .zip(actual.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(0);
        panic!(
            "{} differs at line {}:\n  expected: {}\n  actual:   {}\n(accept with SAQA_UPDATE_GOLDEN=1 if intended)",
            path.display(),
            line + 1,
            expected.lines().nth(line).unwrap_or("<end>"),
            actual.lines().nth(line).unwrap_or("<end>")
        );
    }
}

fn golden_dir(which: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(which)
}

#[test]
fn golden_example_data() {
    let tmp = tempfile::tempdir().unwrap();
    let config = common::gen_config(&["synth-0003"], tmp.path(), 1, 42);
    let summary = common::generate_on_fixtures(&config);
    let records = common::read_records(&tmp.path().join("qa.jsonl"));
    let mut files = BTreeMap::new();
    for t in TaskId::ALL {
        files.insert(format!("{}.txt", t.code()), snapshot(&records, &summary, t));
    }
    for (name, text) in files {
        check(&golden_dir("fixtures"), &name, &text);
    }
}

#[test]
fn golden_real_sample() {
    let Some(data) = common::shared_data("golden_real_sample") else {
        return;
    };
    let db = NuScenes::load(data.join("nuscenes-sample"), "v1.0-mini").unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let mut config = common::gen_config(&["scene-0061"], tmp.path(), 2, 42);
    config.tasks = vec![
        TaskId::Sp02,
        TaskId::Sp03,
        TaskId::Sp04,
        TaskId::Sr02,
        TaskId::Sr03,
        TaskId::Sr04,
    ];
    let summary = generate(
        &db,
        None,
        &Templates::bundled().unwrap(),
        &config,
        &|_, _| {},
    )
    .unwrap();
    let records = common::read_records(&tmp.path().join("qa.jsonl"));
    for &t in &config.tasks {
        check(
            &golden_dir("real_sample"),
            &format!("{}.txt", t.code()),
            &snapshot(&records, &summary, t),
        );
    }
}
