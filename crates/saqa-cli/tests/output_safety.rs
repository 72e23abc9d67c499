//! Output folders: saqa never deletes what it did not write, a failed or
//! killed run leaves the previous output exactly as it was, two runs into
//! one folder cannot mix, and no temp file outlives its run.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{copy_tree, files_under, fixture_world, fixtures, gen_config};
use saqa::generate::{GenerateError, generate};
use saqa::output::{FolderError, FolderKind, OutputFolder};
use saqa::tasks::{TaskId, Templates};
use saqa_synth::{Preset, SynthError};

fn saqa() -> Command {
    Command::new(env!("CARGO_BIN_EXE_saqa"))
}

/// Names in `dir` that start with a dot (saqa's temp, lock and staging names).
fn hidden_entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    v.sort();
    v
}

fn small_config(out: &Path) -> saqa::generate::GenerateConfig {
    let mut c = gen_config(&["synth-0001"], out, 1, 0);
    c.tasks = vec![TaskId::Sp03, TaskId::Sp02];
    c
}

#[test]
fn synth_refuses_a_non_empty_folder_it_did_not_write() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("mine");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("thesis.tex"), b"years of work").unwrap();
    let err = saqa_synth::generate(&out, Preset::Trainval { scale: 0.001 }, false, &|_, _| {})
        .unwrap_err();
    assert!(
        matches!(err, SynthError::Folder(FolderError::Foreign { .. })),
        "{err}"
    );
    assert!(err.to_string().contains("thesis.tex"), "{err}");
    assert_eq!(
        std::fs::read(out.join("thesis.tex")).unwrap(),
        b"years of work"
    );
    assert_eq!(hidden_entries(tmp.path()), Vec::<String>::new());

    // The CLI says the same and names --force.
    let o = saqa()
        .args(["synth", "--preset", "trainval", "--scale", "0.001", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
    assert!(out.join("thesis.tex").is_file());

    // --force replaces it, and the world it writes is replaceable without.
    saqa_synth::generate(&out, Preset::Trainval { scale: 0.001 }, true, &|_, _| {}).unwrap();
    assert!(!out.join("thesis.tex").exists());
    assert!(out.join(".saqa-world").is_file());
    saqa_synth::generate(&out, Preset::Trainval { scale: 0.001 }, false, &|_, _| {}).unwrap();
    assert_eq!(hidden_entries(tmp.path()), Vec::<String>::new());
}

#[test]
fn synth_never_replaces_a_file_even_with_force() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("notes.txt");
    std::fs::write(&out, b"keep me").unwrap();
    for force in [false, true] {
        let err = saqa_synth::generate(&out, Preset::Trainval { scale: 0.001 }, force, &|_, _| {})
            .unwrap_err();
        assert!(
            matches!(err, SynthError::Folder(FolderError::NotAFolder { .. })),
            "{err}"
        );
        assert_eq!(std::fs::read(&out).unwrap(), b"keep me");
    }
}

#[test]
fn generate_refuses_a_non_empty_folder_it_did_not_write() {
    let (db, index) = fixture_world();
    let templates = Templates::bundled().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("data.csv"), b"1,2,3").unwrap();
    let config = small_config(tmp.path());
    let err = generate(&db, Some(&index), &templates, &config, &|_, _| {}).unwrap_err();
    assert!(
        matches!(err, GenerateError::Folder(FolderError::Foreign { .. })),
        "{err}"
    );
    assert_eq!(
        std::fs::read(tmp.path().join("data.csv")).unwrap(),
        b"1,2,3"
    );
}

#[test]
fn failed_rerun_leaves_the_previous_output_exactly_as_it_was() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let (db, index) = fixture_world();
    let templates = Templates::bundled().unwrap();
    let mut first = gen_config(&["synth-0001", "synth-0002"], &out, 1, 0);
    first.tasks = vec![TaskId::Sp03];
    generate(&db, Some(&index), &templates, &first, &|_, _| {}).unwrap();
    let before = files_under(&out);
    assert!(before.keys().any(|p| p.starts_with("images")));

    // A copy of the example data whose second scene lost its camera images:
    // the rerun (another seed, so other images) renders the first scene, then fails.
    let root = tmp.path().join("world");
    copy_tree(&fixtures().join("nuscenes"), &root);
    let broken = saqa::nuscenes::NuScenes::load(&root, "v1.0-mini").unwrap();
    for s in broken.scene_samples(
        broken
            .scene
            .records()
            .iter()
            .find(|s| s.name == "synth-0002")
            .unwrap(),
    ) {
        let scene = broken
            .build_keyframe(&s.token.to_string(), Default::default())
            .unwrap();
        for c in &scene.cameras {
            let _ = std::fs::remove_file(&c.image_path);
        }
    }
    let mut second = first.clone();
    second.seed = 7;
    let err = generate(&broken, Some(&index), &templates, &second, &|_, _| {}).unwrap_err();
    assert!(matches!(err, GenerateError::Image { .. }), "{err}");
    assert!(files_under(&out) == before, "the previous output changed");
    assert_eq!(hidden_entries(tmp.path()), Vec::<String>::new());
}

#[test]
fn second_run_into_a_locked_folder_fails_and_mixes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let (db, index) = fixture_world();
    let templates = Templates::bundled().unwrap();
    let config = small_config(&out);
    generate(&db, Some(&index), &templates, &config, &|_, _| {}).unwrap();
    let before = files_under(&out);

    let held = OutputFolder::begin(&out, FolderKind::Generated, false).unwrap();
    let mut other = config.clone();
    other.seed = 3;
    let err = generate(&db, Some(&index), &templates, &other, &|_, _| {}).unwrap_err();
    assert!(
        matches!(err, GenerateError::Folder(FolderError::Locked { .. })),
        "{err}"
    );
    assert!(err.to_string().contains("another saqa run"), "{err}");
    drop(held);
    assert!(files_under(&out) == before);
    // Released: the next run goes ahead and leaves no lock or staging behind.
    generate(&db, Some(&index), &templates, &other, &|_, _| {}).unwrap();
    assert_eq!(hidden_entries(tmp.path()), Vec::<String>::new());
}

#[test]
fn leftovers_of_killed_runs_are_cleaned_and_an_interrupted_swap_restored() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let (db, index) = fixture_world();
    let templates = Templates::bundled().unwrap();
    let config = small_config(&out);
    generate(&db, Some(&index), &templates, &config, &|_, _| {}).unwrap();
    let before = files_under(&out);

    // A run killed while writing (its staging folder), and one killed between
    // the two renames of its commit (the previous output moved aside, no out).
    let stale = tmp.path().join(".out.partial-4000001");
    std::fs::create_dir_all(stale.join("images")).unwrap();
    std::fs::write(stale.join(".saqa-output"), b"saqa\n").unwrap();
    std::fs::write(stale.join("images/x.jpg"), b"half").unwrap();
    std::fs::rename(&out, tmp.path().join(".out.old-4000002")).unwrap();
    // Something else of the user's with a similar name is not touched.
    std::fs::create_dir(tmp.path().join(".out.partial-mine")).unwrap();
    std::fs::write(tmp.path().join(".out.partial-mine/keep"), b"k").unwrap();

    let held = OutputFolder::begin(&out, FolderKind::Generated, false).unwrap();
    assert!(
        files_under(&out) == before,
        "the moved-aside output is restored"
    );
    assert!(!stale.exists());
    drop(held);
    assert_eq!(
        hidden_entries(tmp.path()),
        vec![".out.partial-mine".to_string()]
    );
}

#[test]
fn kill_9_during_generate_leaves_the_previous_output_and_no_temp_files() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let run = |seed: &str| {
        let mut c = saqa();
        c.args(["generate", "--split", "train", "--seed", seed, "--out"])
            .arg(&out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null());
        c
    };
    assert!(run("0").status().unwrap().success());
    let before = files_under(&out);

    let mut child = run("1").spawn().unwrap();
    let staging = tmp.path().join(format!(".out.partial-{}", child.id()));
    // Kill it once it has written images into its staging folder.
    let mut seen = false;
    for _ in 0..2000 {
        if std::fs::read_dir(staging.join("images")).is_ok_and(|mut d| d.next().is_some()) {
            seen = true;
            break;
        }
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap_or(());
    child.wait().unwrap();
    assert!(seen, "the run was not caught writing its images");
    assert!(
        files_under(&out) == before,
        "a killed run changed the output"
    );
    assert!(staging.exists(), "the staging folder outlives a kill -9");
    // The next run cleans up after the killed one.
    assert!(run("0").status().unwrap().success());
    assert!(files_under(&out) == before);
    assert_eq!(hidden_entries(tmp.path()), Vec::<String>::new());
}

#[test]
fn repeated_tasks_are_rejected() {
    let (db, index) = fixture_world();
    let templates = Templates::bundled().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let mut config = small_config(tmp.path());
    config.tasks = vec![TaskId::Sp01, TaskId::Sp02, TaskId::Sp01];
    let err = generate(&db, Some(&index), &templates, &config, &|_, _| {}).unwrap_err();
    assert!(err.to_string().contains("SP-01 is listed twice"), "{err}");
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 0);
}

#[test]
fn per_sample_is_bounded_and_exhausted_draws_are_counted_not_made() {
    let (db, index) = fixture_world();
    let templates = Templates::bundled().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let out: PathBuf = tmp.path().join("out");
    let mut config = small_config(&out);
    config.per_sample = saqa::tasks::MAX_PER_SAMPLE + 1;
    let err = generate(&db, Some(&index), &templates, &config, &|_, _| {}).unwrap_err();
    assert!(matches!(err, GenerateError::Config(_)), "{err}");

    // At the bound, SP-02 makes each sample's distinct choices once and counts the rest.
    config.per_sample = saqa::tasks::MAX_PER_SAMPLE;
    config.tasks = vec![TaskId::Sp02];
    config.images = false;
    let summary = generate(&db, Some(&index), &templates, &config, &|_, _| {}).unwrap();
    let c = &summary.per_task[&TaskId::Sp02];
    let skipped: usize = c.skipped.values().sum();
    assert_eq!(c.made + skipped, summary.samples * config.per_sample);
    assert!(c.made > summary.samples && c.made < 100 * summary.samples);
    let ids: std::collections::BTreeSet<String> = common::read_records(&out.join("qa.jsonl"))
        .into_iter()
        .map(|r| r.id)
        .collect();
    assert_eq!(ids.len(), c.made, "every record id is distinct");

    let o = saqa()
        .args(["generate", "--per-sample", "4294967296", "--out"])
        .arg(tmp.path().join("cli"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("per_sample 4294967296: expected 1 to 1000"),
        "{err}"
    );
}

#[test]
fn a_user_file_named_like_the_lock_is_left_as_it_was() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    std::fs::write(tmp.path().join(".out.lock"), b"mine").unwrap();
    let (db, index) = fixture_world();
    generate(
        &db,
        Some(&index),
        &Templates::bundled().unwrap(),
        &small_config(&out),
        &|_, _| {},
    )
    .unwrap();
    assert_eq!(
        std::fs::read(tmp.path().join(".out.lock")).unwrap(),
        b"mine"
    );
}
