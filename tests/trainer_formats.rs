//! The trainer layouts (`--format sharegpt|internvl|qwen`) read back the way
//! each trainer reads them, record by record against `qa.jsonl`, and
//! `saqa export` agreeing with `generate`.

use crate::common;

use std::path::{Path, PathBuf};

use saqa::generate::trainer::ImageRoot;
use saqa::generate::trainer::{ExportError, export};
use saqa::generate::{Format, QaRecord, generate};
use saqa::tasks::{TaskId, Templates};
use serde_json::Value;

/// A run over one scene with prompted (rendered) and unprompted cameras.
fn run(out: &Path, format: Format, image_root: Option<ImageRoot>) -> Vec<QaRecord> {
    let mut config = common::gen_config(&["synth-0002"], out, 1, 3);
    config.format = format;
    config.tasks = vec![TaskId::Sp01, TaskId::Sp02, TaskId::Sp03, TaskId::Sp04];
    config.image_root = image_root;
    common::generate_on_fixtures(&config);
    common::read_records(&out.join("qa.jsonl"))
}

/// The image files a record names, resolved as generate means them.
fn record_files(r: &QaRecord, out: &Path) -> Vec<PathBuf> {
    let dataroot = common::fixtures().join("nuscenes");
    r.images
        .iter()
        .map(|i| {
            let base = if i.rendered { out } else { &dataroot };
            std::fs::canonicalize(base.join(&i.path)).unwrap()
        })
        .collect()
}

fn resolve(root: &Path, paths: &Value) -> Vec<PathBuf> {
    paths
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let p = Path::new(p.as_str().unwrap());
            std::fs::canonicalize(root.join(p))
                .unwrap_or_else(|e| panic!("{} under {}: {e}", p.display(), root.display()))
        })
        .collect()
}

fn read_json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn tags_then_question(text: &str, sep: &str, n: usize) -> String {
    let prefix = format!("<image>{sep}").repeat(n);
    assert_eq!(text.matches("<image>").count(), n, "{text}");
    text.strip_prefix(&prefix)
        .unwrap_or_else(|| panic!("tags first: {text}"))
        .to_string()
}

#[test]
fn sharegpt_reads_back_as_llama_factory_loads_it() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let records = run(&out, Format::Sharegpt, None);
    assert!(records.iter().any(|r| r.images.iter().any(|i| i.rendered)));
    // LLaMA-Factory: dataset_dir = OUT, `--dataset saqa` looks the entry up in
    // dataset_info.json; relative image paths are joined to media_dir
    // (dataset_dir by default).
    let info = read_json(&out.join("dataset_info.json"));
    let entry = &info["saqa"];
    assert_eq!(entry["formatting"], "sharegpt");
    assert_eq!(entry["columns"]["messages"], "messages");
    assert_eq!(entry["columns"]["images"], "images");
    assert_eq!(entry["tags"]["role_tag"], "role");
    assert_eq!(entry["tags"]["user_tag"], "user");
    let data = read_json(&out.join(entry["file_name"].as_str().unwrap()));
    let items = data.as_array().unwrap();
    assert_eq!(items.len(), records.len());
    for (item, r) in items.iter().zip(&records) {
        let m = item["messages"].as_array().unwrap();
        assert_eq!(m.len(), 2);
        assert_eq!(
            (m[0]["role"].as_str(), m[1]["role"].as_str()),
            (Some("user"), Some("assistant"))
        );
        let n = item["images"].as_array().unwrap().len();
        assert_eq!(n, 6, "one <image> tag per image, as LLaMA-Factory checks");
        assert_eq!(
            tags_then_question(m[0]["content"].as_str().unwrap(), "", n),
            r.question
        );
        assert_eq!(m[1]["content"], r.answer.as_str());
        assert!(!r.answer.contains("<image>"));
        assert_eq!(
            resolve(&out, &item["images"]),
            record_files(r, &out),
            "{}",
            r.id
        );
    }
}

#[test]
fn internvl_reads_back_with_its_meta_file() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let records = run(&out, Format::Internvl, None);
    // InternVL: the meta JSON names the annotation file and the root that
    // image paths are joined to.
    let meta = read_json(&out.join("internvl_meta.json"));
    let entry = &meta["saqa"];
    assert_eq!(entry["length"], records.len());
    assert_eq!(entry["repeat_time"], 1);
    assert_eq!(entry["data_augment"], false);
    let root = PathBuf::from(entry["root"].as_str().unwrap());
    assert!(root.is_absolute());
    let text = std::fs::read_to_string(entry["annotation"].as_str().unwrap()).unwrap();
    let lines: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), records.len());
    for (item, r) in lines.iter().zip(&records) {
        assert_eq!(item["id"], r.id.as_str());
        let files = resolve(&root, &item["image"]);
        assert_eq!(files, record_files(r, &out));
        for (k, f) in files.iter().enumerate() {
            let (w, h) = image::image_dimensions(f).unwrap();
            assert_eq!(
                (
                    item["width_list"][k].as_u64(),
                    item["height_list"][k].as_u64()
                ),
                (Some(u64::from(w)), Some(u64::from(h)))
            );
        }
        let c = item["conversations"].as_array().unwrap();
        assert_eq!(
            (c[0]["from"].as_str(), c[1]["from"].as_str()),
            (Some("human"), Some("gpt"))
        );
        assert_eq!(
            tags_then_question(c[0]["value"].as_str().unwrap(), "\n", 6),
            r.question
        );
        assert_eq!(c[1]["value"], r.answer.as_str());
    }
}

#[test]
fn qwen_reads_back_against_its_data_path() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let records = run(&out, Format::Qwen, None);
    // Qwen-VL's fine-tuning code: annotation_path = OUT/qwen.json, data_path = OUT.
    let data = read_json(&out.join("qwen.json"));
    let items = data.as_array().unwrap();
    assert_eq!(items.len(), records.len());
    for (item, r) in items.iter().zip(&records) {
        assert_eq!(resolve(&out, &item["image"]), record_files(r, &out));
        let c = item["conversations"].as_array().unwrap();
        assert_eq!(
            tags_then_question(c[0]["value"].as_str().unwrap(), "\n", 6),
            r.question
        );
        assert_eq!(c[1]["value"], r.answer.as_str());
    }
}

#[test]
fn image_root_absolute_and_elsewhere() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let records = run(&out, Format::Qwen, Some(ImageRoot::Absolute));
    let items = read_json(&out.join("qwen.json"));
    for (item, r) in items.as_array().unwrap().iter().zip(&records) {
        for p in item["image"].as_array().unwrap() {
            assert!(Path::new(p.as_str().unwrap()).is_absolute(), "{p}");
        }
        assert_eq!(
            resolve(Path::new("/"), &item["image"]),
            record_files(r, &out)
        );
    }
    let elsewhere = tmp.path().join("cluster/mount");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let out2 = tmp.path().join("out2");
    let records = run(&out2, Format::Qwen, Some(ImageRoot::Dir(elsewhere.clone())));
    let items = read_json(&out2.join("qwen.json"));
    for (item, r) in items.as_array().unwrap().iter().zip(&records) {
        assert!(item["image"][0].as_str().unwrap().starts_with("../../"));
        assert_eq!(resolve(&elsewhere, &item["image"]), record_files(r, &out2));
    }
}

/// LLaVA(-NeXT) joins every `image` entry to its one `--image_folder`
/// (`os.path.join(image_folder, f)`): with `--image-root` each path resolves
/// from that folder; without it llava.json keeps qa.jsonl's own paths.
#[test]
fn llava_with_an_image_root_finds_every_image_under_one_image_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let records = run(&out, Format::Llava, Some(ImageRoot::Absolute));
    let items = read_json(&out.join("llava.json"));
    let items = items.as_array().unwrap();
    assert_eq!(items.len(), records.len());
    assert!(records.iter().any(|r| r.images.iter().any(|i| i.rendered)));
    assert!(records.iter().any(|r| r.images.iter().any(|i| !i.rendered)));
    for (item, r) in items.iter().zip(&records) {
        assert_eq!(item["id"], r.id.as_str());
        assert_eq!(
            resolve(Path::new("/"), &item["image"]),
            record_files(r, &out)
        );
        let human = item["conversations"][0]["value"].as_str().unwrap();
        assert_eq!(tags_then_question(human, "\n", r.images.len()), r.question);
        assert_eq!(item["conversations"][1]["value"], r.answer.as_str());
    }
    let out2 = tmp.path().join("out2");
    let records = run(&out2, Format::Llava, Some(ImageRoot::Out));
    let items = read_json(&out2.join("llava.json"));
    for (item, r) in items.as_array().unwrap().iter().zip(&records) {
        assert_eq!(resolve(&out2, &item["image"]), record_files(r, &out2));
    }
    // No image root: the record's own (mixed) paths, as llava.json always had.
    let out3 = tmp.path().join("out3");
    let records = run(&out3, Format::Llava, None);
    let items = read_json(&out3.join("llava.json"));
    for (item, r) in items.as_array().unwrap().iter().zip(&records) {
        let own: Vec<&str> = r.images.iter().map(|i| i.path.as_str()).collect();
        assert_eq!(item["image"], serde_json::json!(own));
    }
}

#[test]
fn export_of_a_run_names_the_same_images_and_text_as_generate() {
    let tmp = tempfile::tempdir().unwrap();
    let run_dir = tmp.path().join("run");
    let records = run(&run_dir, Format::Jsonl, None);
    let dataroot = common::fixtures().join("nuscenes");
    for format in [
        Format::Llava,
        Format::Sharegpt,
        Format::Internvl,
        Format::Qwen,
    ] {
        let gen_dir = tmp.path().join(format!("gen-{}", format.name()));
        run(&gen_dir, format, Some(ImageRoot::Absolute));
        let exp_dir = tmp.path().join(format!("exp-{}", format.name()));
        let summary = export(
            &run_dir.join("qa.jsonl"),
            &dataroot,
            format,
            &exp_dir,
            Some(&ImageRoot::Absolute),
            false,
            false,
        )
        .unwrap();
        assert_eq!(summary.records, records.len());
        let file = &summary.files[0];
        let read = |dir: &Path| -> Vec<Value> {
            let text = std::fs::read_to_string(dir.join(file)).unwrap();
            if file.ends_with(".jsonl") {
                text.lines()
                    .map(|l| serde_json::from_str(l).unwrap())
                    .collect()
            } else {
                serde_json::from_str::<Value>(&text)
                    .unwrap()
                    .as_array()
                    .unwrap()
                    .clone()
            }
        };
        let (generated, exported) = (read(&gen_dir), read(&exp_dir));
        assert_eq!(generated.len(), exported.len());
        // Identical but for where the rendered images live (each run's own).
        let strip = |v: &Value, dir: &Path| {
            let s = v.to_string();
            let s = s.replace(&dir.display().to_string(), "RUN");
            serde_json::from_str::<Value>(&s).unwrap()
        };
        for (g, e) in generated.iter().zip(&exported) {
            assert_eq!(strip(g, &gen_dir), strip(e, &run_dir), "{}", format.name());
        }
    }
}

#[test]
fn export_refuses_jsonl_and_paths_leaving_their_root() {
    let tmp = tempfile::tempdir().unwrap();
    let run_dir = tmp.path().join("run");
    run(&run_dir, Format::Jsonl, None);
    let dataroot = common::fixtures().join("nuscenes");
    let qa = run_dir.join("qa.jsonl");
    let e = export(
        &qa,
        &dataroot,
        Format::Jsonl,
        &tmp.path().join("x"),
        None,
        false,
        false,
    );
    assert!(matches!(e, Err(ExportError::NotATrainerFormat)), "{e:?}");
    let text = std::fs::read_to_string(&qa).unwrap();
    let bad = text.replacen("\"path\":\"samples/", "\"path\":\"../../etc/", 1);
    let bad_qa = tmp.path().join("bad.jsonl");
    std::fs::write(&bad_qa, bad).unwrap();
    let out = tmp.path().join("y");
    let e = export(&bad_qa, &dataroot, Format::Qwen, &out, None, false, false).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("bad.jsonl:1") && msg.contains("../../etc/"),
        "{msg}"
    );
    assert!(!out.exists(), "nothing written on error");
}

#[test]
fn export_or_gallery_into_the_run_folder_is_refused_and_the_run_kept() {
    let tmp = tempfile::tempdir().unwrap();
    let run_dir = tmp.path().join("run");
    run(&run_dir, Format::Jsonl, None);
    let before = common::files_under(&run_dir);
    let dataroot = common::fixtures().join("nuscenes");
    let qa = run_dir.join("qa.jsonl");
    let e = export(&qa, &dataroot, Format::Qwen, &run_dir, None, true, false).unwrap_err();
    assert!(e.to_string().contains("which this run reads"), "{e}");
    let (db, index) = common::fixture_world();
    let e = saqa::gallery::gallery(&qa, &db, Some(&index), &run_dir, 2, 0, true).unwrap_err();
    assert!(e.to_string().contains("which this run reads"), "{e}");
    // Nor may generate's OUT hold the dataroot it reads.
    let mut config = common::gen_config(&["synth-0002"], &common::fixtures(), 1, 0);
    config.force = true;
    let e = generate(
        &db,
        Some(&index),
        &Templates::bundled().unwrap(),
        &config,
        &|_, _| {},
    )
    .unwrap_err();
    assert!(e.to_string().contains("which this run reads"), "{e}");
    assert_eq!(
        common::files_under(&run_dir),
        before,
        "the run is untouched"
    );
}

#[test]
fn export_never_replaces_a_folder_holding_the_runs_images_or_inside_the_dataroot() {
    let tmp = tempfile::tempdir().unwrap();
    let run_dir = tmp.path().join("run");
    run(&run_dir, Format::Jsonl, None);
    let before = common::files_under(&run_dir);
    assert!(before.keys().any(|p| p.starts_with("images")));
    let dataroot = tmp.path().join("nuscenes");
    common::copy_tree(&common::fixtures().join("nuscenes"), &dataroot);
    let data_before = common::files_under(&dataroot);
    let qa = run_dir.join("qa.jsonl");
    let e = export(
        &qa,
        &dataroot,
        Format::Qwen,
        &run_dir.join("images"),
        None,
        true,
        false,
    )
    .unwrap_err();
    assert!(e.to_string().contains("which this run reads"), "{e}");
    let e = export(
        &qa,
        &dataroot,
        Format::Qwen,
        &dataroot.join("samples"),
        None,
        true,
        false,
    )
    .unwrap_err();
    assert!(e.to_string().contains("only reads"), "{e}");
    let e = export(
        &qa,
        &dataroot,
        Format::Qwen,
        &dataroot.join("new"),
        None,
        true,
        false,
    )
    .unwrap_err();
    assert!(e.to_string().contains("only reads"), "{e}");
    let db = saqa::nuscenes::NuScenes::load(&dataroot, "v1.0-mini").unwrap();
    let e =
        saqa::gallery::gallery(&qa, &db, None, &run_dir.join("images"), 2, 0, true).unwrap_err();
    assert!(e.to_string().contains("which this run reads"), "{e}");
    let e =
        saqa::gallery::gallery(&qa, &db, None, &dataroot.join("samples"), 2, 0, true).unwrap_err();
    assert!(e.to_string().contains("only reads"), "{e}");
    assert_eq!(common::files_under(&run_dir), before);
    assert_eq!(common::files_under(&dataroot), data_before);
    // A new folder inside the run is fine: it holds none of the run's files.
    export(
        &qa,
        &dataroot,
        Format::Qwen,
        &run_dir.join("qwen"),
        None,
        false,
        false,
    )
    .unwrap();
}

#[test]
fn exported_image_paths_that_do_not_resolve_are_an_error_unless_allowed() {
    let tmp = tempfile::tempdir().unwrap();
    let run_dir = tmp.path().join("run");
    run(&run_dir, Format::Jsonl, None);
    let dataroot = common::fixtures().join("nuscenes");
    let qa = run_dir.join("qa.jsonl");
    // OUT reached through a symbolic link: the lexical paths lead elsewhere.
    std::fs::create_dir_all(tmp.path().join("elsewhere/deep")).unwrap();
    std::os::unix::fs::symlink(tmp.path().join("elsewhere/deep"), tmp.path().join("link")).unwrap();
    let via_link = tmp.path().join("link/exp");
    let e = export(
        &qa,
        &dataroot,
        Format::Sharegpt,
        &via_link,
        None,
        false,
        false,
    )
    .unwrap_err();
    assert!(
        matches!(e, ExportError::Unresolved { .. }) && e.to_string().contains("no such file"),
        "{e}"
    );
    assert!(!via_link.exists(), "nothing written on error");
    // With the paths resolved the other way (absolute), the same OUT works.
    export(
        &qa,
        &dataroot,
        Format::Sharegpt,
        &via_link,
        Some(&ImageRoot::Absolute),
        false,
        false,
    )
    .unwrap();
    // An image root that is not a folder.
    for root in [tmp.path().join("absent"), qa.clone()] {
        let e = export(
            &qa,
            &dataroot,
            Format::Qwen,
            &tmp.path().join("q"),
            Some(&ImageRoot::Dir(root)),
            false,
            false,
        )
        .unwrap_err();
        assert!(matches!(e, ExportError::ImageRoot { .. }), "{e}");
    }
    // A missing image, in every layout; allowed, it is counted.
    let rendered = common::files_under(&run_dir.join("images"))
        .into_keys()
        .next()
        .unwrap();
    std::fs::remove_file(run_dir.join("images").join(&rendered)).unwrap();
    for format in [Format::Llava, Format::Sharegpt, Format::Qwen] {
        let out = tmp.path().join(format!("m-{}", format.name()));
        let e = export(&qa, &dataroot, format, &out, None, false, false).unwrap_err();
        assert!(
            e.to_string().contains(&*rendered.to_string_lossy()),
            "{}: {e}",
            format.name()
        );
        let s = export(&qa, &dataroot, format, &out, None, false, true).unwrap();
        assert_eq!(s.unresolved, 1, "{}", format.name());
    }
}

#[test]
fn qa_lines_that_are_not_utf8_or_lack_cameras_are_errors_naming_their_line() {
    let tmp = tempfile::tempdir().unwrap();
    let run_dir = tmp.path().join("run");
    run(&run_dir, Format::Jsonl, None);
    let dataroot = common::fixtures().join("nuscenes");
    let text = std::fs::read_to_string(run_dir.join("qa.jsonl")).unwrap();
    let first = text.lines().next().unwrap();
    let mut record: Value = serde_json::from_str(first).unwrap();
    let images = record["images"].as_array().unwrap().clone();
    let mut bytes = format!("{first}\n{first}\n").into_bytes();
    bytes.extend_from_slice(b"{\"id\": \"\xff\"}\n");
    let not_utf8 = tmp.path().join("latin1.jsonl");
    std::fs::write(&not_utf8, bytes).unwrap();
    record["images"] = Value::Array(vec![]);
    let none = serde_json::to_string(&record).unwrap();
    record["images"] = Value::Array(images.iter().chain(&images[..1]).cloned().collect());
    let seven = serde_json::to_string(&record).unwrap();
    for (name, lines, want) in [
        ("latin1.jsonl", None, ":3: the line is not UTF-8"),
        (
            "none.jsonl",
            Some(vec![first.to_string(), none]),
            ":2: record",
        ),
        (
            "seven.jsonl",
            Some(vec![seven, first.to_string()]),
            ":1: record",
        ),
    ] {
        let qa = run_dir.join(name);
        match lines {
            Some(lines) => common::write_lines(&qa, &lines),
            None => std::fs::rename(&not_utf8, &qa).unwrap(),
        }
        let e = export(
            &qa,
            &dataroot,
            Format::Qwen,
            &tmp.path().join("x"),
            None,
            false,
            false,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains(&format!("{name}{want}")), "{e}");
        if want.contains("record") {
            assert!(e.contains("six cameras"), "{e}");
        }
        let e = saqa::generate::stats::read_qa(&qa).unwrap_err().to_string();
        assert!(e.contains(&format!("{name}{want}")), "{e}");
    }
}

#[test]
fn generated_layouts_whose_paths_do_not_resolve_are_an_error() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(tmp.path().join("elsewhere/deep")).unwrap();
    std::os::unix::fs::symlink(tmp.path().join("elsewhere/deep"), tmp.path().join("link")).unwrap();
    let out = tmp.path().join("link/run");
    let (db, index) = common::fixture_world();
    let templates = Templates::bundled().unwrap();
    let mut config = common::gen_config(&["synth-0002"], &out, 1, 3);
    config.format = Format::Sharegpt;
    config.tasks = vec![TaskId::Sp03];
    // OUT behind a link: the lexical `..` paths to the dataroot lead elsewhere.
    let e = generate(&db, Some(&index), &templates, &config, &|_, _| {}).unwrap_err();
    assert!(e.to_string().contains("does not resolve"), "{e}");
    assert!(!out.exists(), "nothing written on error");
    // Asked for on purpose, the paths are written as they are.
    config.allow_unresolved = true;
    generate(&db, Some(&index), &templates, &config, &|_, _| {}).unwrap();
    assert!(out.join("sharegpt.json").is_file());
    config.allow_unresolved = false;
    config.image_root = Some(ImageRoot::Absolute);
    config.force = true;
    generate(&db, Some(&index), &templates, &config, &|_, _| {}).unwrap();
    // The ordinary case (a real OUT) resolves, rendered images included.
    config.image_root = None;
    config.out = tmp.path().join("real");
    generate(&db, Some(&index), &templates, &config, &|_, _| {}).unwrap();
}
