//! Bad input found by an adversarial trial: each is an error naming the
//! file (or a listed problem), never a silent wrong answer or a hang.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{files_under, fixtures, gen_config};
use saqa::generate::{GenerateError, generate};
use saqa::nuscenes::{LoadError, NuScenes, SceneError};
use saqa::tasks::{TaskId, Templates};

fn saqa() -> Command {
    Command::new(env!("CARGO_BIN_EXE_saqa"))
}

/// A copy of the example data's dataroot under `dir`.
fn copy_fixtures(dir: &Path) -> PathBuf {
    let root = dir.join("nuscenes");
    common::copy_tree(&fixtures().join("nuscenes"), &root);
    root
}

fn camera_images(root: &Path) -> Vec<PathBuf> {
    files_under(&root.join("samples"))
        .into_keys()
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .map(|p| root.join("samples").join(p))
        .collect()
}

fn generate_sp03(root: &Path, out: &Path) -> Result<saqa::generate::Summary, GenerateError> {
    let db = NuScenes::load(root, "v1.0-mini").unwrap();
    let mut config = gen_config(&["synth-0001"], out, 1, 0);
    config.tasks = vec![TaskId::Sp03];
    generate(
        &db,
        None,
        &Templates::bundled().unwrap(),
        &config,
        &|_, _| {},
    )
}

#[test]
fn truncated_jpeg_is_an_error_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let root = copy_fixtures(tmp.path());
    for p in camera_images(&root) {
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() * 2 / 3]).unwrap();
    }
    let err = generate_sp03(&root, &tmp.path().join("out")).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("truncated") && text.contains(".jpg"),
        "{text}"
    );
    assert!(!tmp.path().join("out").exists());
}

#[test]
fn camera_image_of_another_size_than_sample_data_is_an_error() {
    let tmp = tempfile::tempdir().unwrap();
    let root = copy_fixtures(tmp.path());
    for p in camera_images(&root) {
        image::RgbImage::from_pixel(800, 450, image::Rgb([9, 9, 9]))
            .save(&p)
            .unwrap();
    }
    let text = generate_sp03(&root, &tmp.path().join("out"))
        .unwrap_err()
        .to_string();
    assert!(
        text.contains("is 800 x 450 pixels, but sample_data gives 1600 x 900"),
        "{text}"
    );
}

#[cfg(unix)]
fn mkfifo(p: &Path) -> bool {
    Command::new("mkfifo")
        .arg(p)
        .status()
        .is_ok_and(|s| s.success())
}

#[cfg(unix)]
#[test]
fn fifo_in_place_of_an_image_or_a_table_is_refused_not_waited_on() {
    let tmp = tempfile::tempdir().unwrap();
    let root = copy_fixtures(tmp.path());
    for p in camera_images(&root) {
        std::fs::remove_file(&p).unwrap();
        if !mkfifo(&p) {
            eprintln!("SKIPPED fifo test: no mkfifo");
            return;
        }
    }
    let text = generate_sp03(&root, &tmp.path().join("out"))
        .unwrap_err()
        .to_string();
    assert!(text.contains("not a regular file"), "{text}");

    let table = root.join("v1.0-mini/log.json");
    std::fs::remove_file(&table).unwrap();
    assert!(mkfifo(&table));
    let err = NuScenes::load(&root, "v1.0-mini").unwrap_err();
    assert!(
        matches!(err, LoadError::NotAFile { .. }),
        "{err} should name a FIFO"
    );
    assert!(err.to_string().contains("log.json"), "{err}");
}

#[test]
fn table_that_is_a_folder_or_a_link_loop_is_not_called_missing() {
    let tmp = tempfile::tempdir().unwrap();
    let root = copy_fixtures(tmp.path());
    let table = root.join("v1.0-mini/map.json");
    std::fs::remove_file(&table).unwrap();
    std::fs::create_dir(&table).unwrap();
    let err = NuScenes::load(&root, "v1.0-mini").unwrap_err().to_string();
    assert!(err.contains("map.json: is a folder"), "{err}");
    #[cfg(unix)]
    {
        std::fs::remove_dir(&table).unwrap();
        std::os::unix::fs::symlink(&table, &table).unwrap();
        let err = NuScenes::load(&root, "v1.0-mini").unwrap_err().to_string();
        assert!(err.contains("symbolic link loop"), "{err}");
    }
}

#[test]
fn lidar_sweep_that_is_a_folder_is_named_by_inspect() {
    let tmp = tempfile::tempdir().unwrap();
    let root = copy_fixtures(tmp.path());
    for (rel, _) in files_under(&root.join("samples/LIDAR_TOP")) {
        let p = root.join("samples/LIDAR_TOP").join(rel);
        std::fs::remove_file(&p).unwrap();
        std::fs::create_dir(&p).unwrap();
    }
    let o = saqa()
        .args(["inspect", "--dataroot"])
        .arg(&root)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("is a folder"), "{err}");
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn eval_qa_with_a_numeric_id_says_the_id_is_not_a_string() {
    let tmp = tempfile::tempdir().unwrap();
    let qa = write(
        tmp.path(),
        "qa.jsonl",
        "{\"id\": 5, \"prediction\": \"x\"}\n",
    );
    let r = saqa::eval::qa::evaluate(&qa, None).unwrap();
    assert!(
        r.problems
            .iter()
            .any(|p| p.message.contains("`id` must be a string, found a number")),
        "{:?}",
        r.problems
    );
}

#[test]
fn absurd_answer_sizes_are_unparsed_and_never_poison_a_mean() {
    let answer = "The object is a car, location: (1.0, 2.0), length: 4.0, width: 1e308, height: 1.5, angles in degrees: 0.0";
    assert!(saqa::eval::parse::parse_object(answer).is_none());
    let ok = "The object is a car, location: (1.0, 2.0), length: 4.0, width: 1.8, height: 1.5, angles in degrees: 0.0";
    assert!(saqa::eval::parse::parse_object(ok).is_some());
}

#[test]
fn planning_needs_exactly_six_waypoints_and_a_finite_l2() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = serde_json::json!({
        "sample_token": "s1", "protocol": "omnidrive",
        "gt_trajectory": [[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0], [5.0, 0.0], [6.0, 0.0]],
        "obstacles": [[], [], [], [], [], []], "drivable": null, "boundary": null,
    });
    let gt2 = {
        let mut g = gt.clone();
        g["sample_token"] = "s2".into();
        g
    };
    let gt_path = write(tmp.path(), "gt.jsonl", &format!("{gt}\n{gt2}\n"));
    let long: Vec<[f64; 2]> = (0..300).map(|i| [i as f64, 0.0]).collect();
    let huge = vec![[1e308, 1e308]; 6];
    let preds = write(
        tmp.path(),
        "p.jsonl",
        &format!(
            "{}\n{}\n",
            serde_json::json!({"sample_token": "s1", "trajectory": long}),
            serde_json::json!({"sample_token": "s2", "trajectory": huge}),
        ),
    );
    let r = saqa::eval::planning::evaluate(&preds, &gt_path).unwrap();
    assert_eq!(r.n_valid, 0);
    assert_eq!(r.n_unparsed, 2);
    assert_eq!(r.l2, None);
    assert!(
        r.problems
            .iter()
            .any(|p| p.line == 1 && p.message.contains("300 waypoints")),
        "{:?}",
        r.problems
    );
    assert!(
        r.problems
            .iter()
            .any(|p| p.line == 2 && p.message.contains("is beyond +-1e4 m")),
        "{:?}",
        r.problems
    );
}

#[test]
fn overlong_line_is_reported_and_the_next_line_still_read() {
    let tmp = tempfile::tempdir().unwrap();
    let big = "x".repeat(3 << 20);
    let p = write(
        tmp.path(),
        "p.jsonl",
        &format!("{{\"id\": \"{big}\"}}\n{{\"id\": \"a\", \"prediction\": \"b\"}}\n"),
    );
    let lines = saqa::eval::input::read_jsonl(&p).unwrap();
    assert_eq!(lines.records.len(), 1);
    assert_eq!(lines.records[0].0, 2);
    assert_eq!(lines.problems.len(), 1);
    assert!(
        lines.problems[0]
            .message
            .contains("over the 1048576 byte limit"),
        "{:?}",
        lines.problems
    );
}

#[test]
fn readme_inspect_example_runs_without_a_version() {
    let Some(data) = common::shared_data("readme_inspect_example_runs_without_a_version") else {
        return;
    };
    let o = saqa()
        .args(["inspect", "--dataroot"])
        .arg(data.join("nuscenes-sample"))
        .args(["--sample", "ca9a282c9e77460f8360f564131a8af5"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["sample_token"], "ca9a282c9e77460f8360f564131a8af5");
}

fn edit_table(root: &Path, table: &str, f: impl FnOnce(&mut Vec<serde_json::Value>)) {
    let p = root.join("v1.0-mini").join(format!("{table}.json"));
    let mut v: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_vec(&v).unwrap()).unwrap();
}

#[test]
fn a_cycle_in_sample_next_is_an_error_naming_its_tokens() {
    let tmp = tempfile::tempdir().unwrap();
    let root = copy_fixtures(tmp.path());
    let db = NuScenes::load(&root, "v1.0-mini").unwrap();
    let scene = &db.scene.records()[0];
    let chain: Vec<String> = db
        .scene_samples(scene)
        .iter()
        .map(|s| s.token.to_string())
        .collect();
    let (first, last) = (chain[0].clone(), chain[chain.len() - 1].clone());
    edit_table(&root, "sample", |v| {
        for s in v.iter_mut() {
            if s["token"] == last.as_str() {
                s["next"] = first.clone().into();
            }
            if s["token"] == first.as_str() {
                s["prev"] = last.clone().into();
            }
        }
    });
    let err = NuScenes::load(&root, "v1.0-mini").unwrap_err();
    let LoadError::Cycle { tokens, .. } = &err else {
        panic!("{err}")
    };
    assert_eq!(tokens.len(), chain.len());
    assert!(err.to_string().contains(&first) && err.to_string().contains("sample.json"));
}

#[test]
fn a_camera_without_an_intrinsic_is_an_error_not_a_camera_left_out() {
    let tmp = tempfile::tempdir().unwrap();
    let root = copy_fixtures(tmp.path());
    let token = NuScenes::load(&root, "v1.0-mini")
        .unwrap()
        .sample_tokens_sorted()[0]
        .clone();
    let mut cs = String::new();
    edit_table(&root, "sample_data", |v| {
        let sd = v
            .iter()
            .find(|sd| {
                sd["sample_token"] == token.as_str()
                    && sd["is_key_frame"] == true
                    && sd["filename"]
                        .as_str()
                        .is_some_and(|f| f.contains("CAM_FRONT/"))
            })
            .unwrap();
        cs = sd["calibrated_sensor_token"].as_str().unwrap().to_string();
    });
    edit_table(&root, "calibrated_sensor", |v| {
        let c = v.iter_mut().find(|c| c["token"] == cs.as_str()).unwrap();
        c["camera_intrinsic"] = serde_json::json!([]);
    });
    let db = NuScenes::load(&root, "v1.0-mini").unwrap();
    let err = db.build_keyframe(&token, Default::default()).unwrap_err();
    assert!(matches!(err, SceneError::NotACamera { .. }), "{err}");
    let err = err.to_string();
    assert!(
        err.contains("CAM_FRONT") && err.contains(&cs) && err.contains(&token),
        "{err}"
    );
}

#[test]
fn a_singular_intrinsic_and_a_zero_image_size_are_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let root = copy_fixtures(tmp.path());
    edit_table(&root, "calibrated_sensor", |v| {
        let cam = v
            .iter_mut()
            .find(|c| {
                c["camera_intrinsic"]
                    .as_array()
                    .is_some_and(|a| !a.is_empty())
            })
            .unwrap();
        cam["camera_intrinsic"] =
            serde_json::json!([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]);
    });
    let err = NuScenes::load(&root, "v1.0-mini").unwrap_err().to_string();
    assert!(
        err.contains("calibrated_sensor.json") && err.contains("singular"),
        "{err}"
    );

    let root = copy_fixtures(&tmp.path().join("b"));
    edit_table(&root, "sample_data", |v| {
        for sd in v.iter_mut() {
            if sd["filename"]
                .as_str()
                .is_some_and(|f| f.contains("CAM_FRONT/"))
            {
                sd["width"] = 0.into();
            }
        }
    });
    let db = NuScenes::load(&root, "v1.0-mini").unwrap();
    let token = db.sample_tokens_sorted()[0].clone();
    let err = db
        .build_keyframe(&token, Default::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("CAM_FRONT") && err.contains("0 x 900"),
        "{err}"
    );
}

#[test]
fn duplicate_scene_names_are_an_error_and_dangling_first_samples_are_counted() {
    let tmp = tempfile::tempdir().unwrap();
    let root = copy_fixtures(tmp.path());
    edit_table(&root, "scene", |v| {
        let name = v[0]["name"].clone();
        v[1]["name"] = name;
    });
    let err = NuScenes::load(&root, "v1.0-mini").unwrap_err().to_string();
    assert!(
        err.contains("scene.json") && err.contains("appears again"),
        "{err}"
    );

    let root = copy_fixtures(&tmp.path().join("b"));
    edit_table(&root, "scene", |v| {
        v[2]["first_sample_token"] = "f".repeat(32).into();
    });
    let db = NuScenes::load(&root, "v1.0-mini").unwrap();
    let names: Vec<String> = db.scene.records().iter().map(|s| s.name.clone()).collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut config = gen_config(&names, &tmp.path().join("out"), 1, 0);
    config.tasks = vec![TaskId::Sr02];
    let s = generate(
        &db,
        None,
        &Templates::bundled().unwrap(),
        &config,
        &|_, _| {},
    )
    .unwrap();
    assert_eq!((s.scenes, s.scenes_without_samples), (3, 1));
}

#[test]
fn paths_in_tables_that_leave_the_dataroot_are_errors_naming_record_and_field() {
    let tmp = tempfile::tempdir().unwrap();
    for (i, bad) in [
        "/etc/hostname",
        "../../x.jpg",
        "samples/../../../etc/passwd",
    ]
    .iter()
    .enumerate()
    {
        let root = copy_fixtures(&tmp.path().join(i.to_string()));
        edit_table(&root, "sample_data", |v| {
            v[3]["filename"] = (*bad).into();
        });
        let err = NuScenes::load(&root, "v1.0-mini").unwrap_err().to_string();
        assert!(
            err.contains("sample_data.json: record 3")
                && err.contains("field `filename`")
                && err.contains(bad),
            "{err}"
        );
    }
    let root = copy_fixtures(&tmp.path().join("log"));
    edit_table(&root, "log", |v| v[0]["location"] = "../../etc".into());
    let err = NuScenes::load(&root, "v1.0-mini").unwrap_err().to_string();
    assert!(
        err.contains("log.json") && err.contains("`location`"),
        "{err}"
    );

    // A sample token with a separator, renamed in every table that names it.
    let root = copy_fixtures(&tmp.path().join("token"));
    let old = NuScenes::load(&root, "v1.0-mini")
        .unwrap()
        .sample_tokens_sorted()[0]
        .clone();
    for e in std::fs::read_dir(root.join("v1.0-mini")).unwrap() {
        let p = e.unwrap().path();
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::write(&p, text.replace(&old, "ab/../cd")).unwrap();
    }
    let err = NuScenes::load(&root, "v1.0-mini").unwrap_err().to_string();
    assert!(
        err.contains("sample.json") && err.contains("plain name"),
        "{err}"
    );
}

#[test]
fn openlane_index_keys_that_leave_the_root_are_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let index = serde_json::json!({"train": {"../../etc": ["315970000000000000.json"]}});
    std::fs::write(
        tmp.path().join("data_dict_subset_B.json"),
        index.to_string(),
    )
    .unwrap();
    let err = saqa::openlane::SubsetIndex::load(tmp.path())
        .unwrap_err()
        .to_string();
    assert!(err.contains("segment key \"../../etc\""), "{err}");
}

#[test]
fn show_refuses_image_paths_that_leave_their_root() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = saqa()
        .args(["generate", "--tasks", "SR-02", "--no-images", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("qa.jsonl")).unwrap();
    let mut first: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    first["images"][0]["path"] = "/etc/passwd".into();
    let qa = tmp.path().join("qa.jsonl");
    std::fs::write(&qa, format!("{first}\n")).unwrap();
    let o = saqa()
        .args(["show", first["id"].as_str().unwrap(), "--qa"])
        .arg(&qa)
        .arg("--out")
        .arg(tmp.path().join("p.png"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("/etc/passwd") && err.contains("absolute"),
        "{err}"
    );
}

#[test]
fn grounding_records_of_no_group_or_no_box_are_listed_and_left_out() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = |id: &str, range: &str, w: f64| {
        serde_json::json!({
            "id": id, "sample_token": "s", "annotation_token": "a", "camera": "CAM_FRONT",
            "box_2d": [0.0, 0.0, 10.0, 10.0], "range": range, "question": "q", "answer": "a",
            "target": {"class": "car", "center": [5.0, 0.0, 0.0], "size_lwh": [4.0, w, 1.5], "yaw_deg": 0.0},
            "prediction": "The object is a car, location: (5.0, 0.0), length: 4.0, width: 2.0, height: 1.5, angles in degrees: 0.0",
        })
    };
    let p = write(
        tmp.path(),
        "b.jsonl",
        &format!(
            "{}\n{}\n{}\n",
            rec("ok", "0-15", 2.0),
            rec("far", "60-90", 2.0),
            rec("neg", "0-15", -2.0)
        ),
    );
    let r = saqa::eval::grounding::evaluate(&p, None).unwrap();
    assert_eq!(r.n, 1);
    assert!((r.miou - 1.0).abs() < 1e-9, "{}", r.miou);
    let lines: Vec<usize> = r.problems.iter().map(|p| p.line).collect();
    assert_eq!(lines, vec![2, 3], "{:?}", r.problems);
}

fn map_with(
    edit: impl FnOnce(&mut serde_json::Value),
) -> Result<saqa::nuscenes::map_expansion::MapExpansion, saqa::nuscenes::map_expansion::MapError> {
    let src = fixtures().join("nuscenes/maps/expansion/synth-town.json");
    let mut v = common::read_json(&src);
    edit(&mut v);
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("synth-town.json");
    std::fs::write(&p, serde_json::to_vec(&v).unwrap()).unwrap();
    saqa::nuscenes::map_expansion::MapExpansion::load_file(&p, "synth-town")
}

#[test]
fn map_expansion_reads_real_v1_3_quirks_and_refuses_older_versions() {
    let base = map_with(|_| {}).unwrap();
    let m = map_with(|v| {
        v["polygon"].as_array_mut().unwrap().push(serde_json::json!(
            {"token": null, "exterior_node_tokens": [], "holes": []}
        ));
        v["road_block"] =
            serde_json::json!([{"token": "rb", "polygon_token": null, "from_edge_line_token": ""}]);
        v["lane"].as_array_mut().unwrap().push(serde_json::json!(
            {"token": "l-empty", "polygon_token": "", "lane_type": "CAR"}
        ));
        v["line"] = serde_json::json!([{"token": "ln", "node_tokens": []}]);
        v["traffic_light"] =
            serde_json::json!([{"token": "tl", "line_token": "ln", "items": [{"rel_pos": null}]}]);
    })
    .unwrap();
    assert_eq!(m.drivable_area, base.drivable_area);
    assert_eq!(m.lanes, base.lanes);
    assert_eq!(m.without_polygon, 1);
    let err = map_with(|v| v["version"] = "1.2".into())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("version \"1.2\"") && err.contains("1.3"),
        "{err}"
    );
}

#[test]
fn planning_with_no_scored_sample_has_no_l2_and_fails() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = serde_json::json!({
        "sample_token": "s1", "protocol": "omnidrive",
        "gt_trajectory": [[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0], [5.0, 0.0], [6.0, 0.0]],
        "obstacles": [[], [], [], [], [], []], "drivable": null, "boundary": null,
    });
    let gt_path = write(tmp.path(), "gt.jsonl", &format!("{gt}\n"));
    for preds in [
        "{\"sample_token\": \"s1\", \"prediction\": \"I cannot tell\"}\n",
        "{\"sample_token\": \"other\", \"trajectory\": [[1,0],[2,0],[3,0],[4,0],[5,0],[6,0]]}\n",
    ] {
        let p = write(tmp.path(), "p.jsonl", preds);
        let r = saqa::eval::planning::evaluate(&p, &gt_path).unwrap();
        assert_eq!(
            (r.n_valid, r.l2.as_ref(), r.collision.as_ref()),
            (0, None, None)
        );
        for json in [false, true] {
            let mut cmd = saqa();
            cmd.args(["eval", "planning"])
                .arg(&p)
                .arg("--gt")
                .arg(&gt_path);
            if json {
                cmd.arg("--json");
            }
            let out = cmd.output().unwrap();
            let (stdout, stderr) = (
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr),
            );
            assert!(!out.status.success(), "{stdout}");
            assert!(stderr.contains("no prediction could be scored"), "{stderr}");
            if json {
                let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
                assert!(v["l2"].is_null() && v["collision"].is_null(), "{v}");
            } else {
                assert!(
                    stdout.contains("| L2 (m) | - | - | - | - | mean"),
                    "{stdout}"
                );
            }
        }
    }
}

#[test]
fn show_writes_a_png_only_where_nothing_else_would_be_overwritten() {
    let tmp = tempfile::tempdir().unwrap();
    let root = copy_fixtures(tmp.path());
    let run = tmp.path().join("run");
    let o = saqa()
        .args(["generate", "--tasks", "SP-02", "--dataroot"])
        .arg(&root)
        .arg("--out")
        .arg(&run)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let qa = run.join("qa.jsonl");
    let text = std::fs::read_to_string(&qa).unwrap();
    let first: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    let id = first["id"].as_str().unwrap().to_string();
    let show = |qa: &Path, out: &Path| {
        let o = saqa()
            .args(["show", &id, "--qa"])
            .arg(qa)
            .arg("--dataroot")
            .arg(&root)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let camera = camera_images(&root).remove(0);
    let jpeg_named_png = tmp.path().join("photo.png");
    std::fs::copy(&camera, &jpeg_named_png).unwrap();
    let map_png = root.join("maps/raster.png");
    std::fs::create_dir_all(map_png.parent().unwrap()).unwrap();
    let mut png = Vec::new();
    image::RgbImage::new(2, 2)
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    std::fs::write(&map_png, &png).unwrap();
    std::fs::create_dir(tmp.path().join("folder.png")).unwrap();
    let before = files_under(tmp.path());
    for (out, why) in [
        (qa.clone(), "must end in .png"),
        (camera.clone(), "must end in .png"),
        (tmp.path().join("x.jpg"), "must end in .png"),
        (jpeg_named_png.clone(), "is not a PNG"),
        (map_png.clone(), "inside the dataroot"),
        (tmp.path().join("folder.png"), "is not a PNG"),
    ] {
        let (ok, err) = show(&qa, &out);
        assert!(!ok && err.contains(why), "{}: {err}", out.display());
    }
    assert_eq!(files_under(tmp.path()), before, "a refused show wrote");
    // A fresh name, then the same name again (its own picture is replaced).
    let picture = tmp.path().join("pair.png");
    for _ in 0..2 {
        let (ok, err) = show(&qa, &picture);
        assert!(ok, "{err}");
    }
    assert!(image::open(&picture).is_ok());
    // Two records with the id: which pair is meant is not guessed.
    let dup = tmp.path().join("dup.jsonl");
    std::fs::write(&dup, format!("{0}\n{0}\n", text.lines().next().unwrap())).unwrap();
    let (ok, err) = show(&dup, &tmp.path().join("dup.png"));
    assert!(!ok && err.contains("2 records have the id"), "{err}");
}

#[test]
fn a_qa_file_named_without_a_folder_is_read_from_the_current_one() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let o = saqa()
        .args(["generate", "--tasks", "SP-03", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = saqa()
        .current_dir(&run)
        .args([
            "export", "qa.jsonl", "--format", "sharegpt", "--out", "../exp",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(tmp.path().join("exp/sharegpt.json").is_file());
    let id = std::fs::read_to_string(run.join("qa.jsonl")).unwrap();
    let id: serde_json::Value = serde_json::from_str(id.lines().next().unwrap()).unwrap();
    for args in [
        vec![
            "gallery",
            "qa.jsonl",
            "--out",
            "../gallery",
            "--per-task",
            "1",
        ],
        vec![
            "show",
            id["id"].as_str().unwrap(),
            "--qa",
            "qa.jsonl",
            "--out",
            "../p.png",
        ],
    ] {
        let o = saqa().current_dir(&run).args(&args).output().unwrap();
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

#[test]
fn a_version_that_is_a_path_is_refused_and_no_cache_is_written_outside_the_dataroot() {
    let tmp = tempfile::tempdir().unwrap();
    let root = copy_fixtures(tmp.path());
    let before = files_under(tmp.path());
    for version in [
        "../nuscenes/v1.0-mini".to_string(),
        root.join("v1.0-mini").display().to_string(),
        "..".to_string(),
        ".".to_string(),
        String::new(),
        "v1.0-mini/".to_string(),
    ] {
        let e = NuScenes::load(&root, &version).unwrap_err();
        assert!(matches!(e, LoadError::Version { .. }), "{version:?}: {e}");
        let o = saqa()
            .args(["inspect", "--dataroot"])
            .arg(&root)
            .args(["--version", &version])
            .output()
            .unwrap();
        assert!(!o.status.success(), "{version:?}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains("not a path"),
            "{version:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    assert_eq!(files_under(tmp.path()), before);
}

/// `saqa ARGS` in `dir`: (exit code, stdout, stderr).
fn saqa_in(dir: &Path, args: &[&str]) -> (i32, String, String) {
    let out = saqa().args(args).current_dir(dir).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// [`saqa_in`] of a command that must succeed.
fn saqa_ok(dir: &Path, args: &[&str]) {
    let (code, out, err) = saqa_in(dir, args);
    assert_eq!(code, 0, "saqa {args:?}: {out}{err}");
}

#[test]
fn a_baseline_that_does_not_answer_every_evaluated_record_is_refused_not_printed_as_zeros() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let ok = |args: &[&str]| saqa_ok(d, args);
    ok(&["bench", "grounding", "--split", "val", "--out", "val.jsonl"]);
    ok(&[
        "bench",
        "grounding",
        "--split",
        "train",
        "--out",
        "train.jsonl",
    ]);
    for (name, bench) in [
        ("blind-val.jsonl", "val.jsonl"),
        ("blind-train.jsonl", "train.jsonl"),
    ] {
        ok(&[
            "bench",
            "baseline",
            "--split",
            "train",
            "--grounding",
            bench,
            "--out",
            name,
        ]);
    }
    let full = std::fs::read_to_string(d.join("blind-val.jsonl")).unwrap();
    let lines: Vec<&str> = full.lines().collect();
    assert!(lines.len() >= 4, "{full}");
    write(
        d,
        "half.jsonl",
        &(lines[..lines.len() / 2].join("\n") + "\n"),
    );
    write(
        d,
        "no-prediction.jsonl",
        &format!("{full}{{\"id\": \"GR-x\"}}\n"),
    );
    // The baseline against itself is whole: accepted.
    ok(&[
        "eval",
        "grounding",
        "blind-val.jsonl",
        "--bench",
        "val.jsonl",
        "--baseline",
        "blind-val.jsonl",
    ]);
    for (baseline, want) in [
        // Answers of another benchmark (the train split's): refused by its id.
        (
            "blind-train.jsonl",
            "these predictions were made for benchmark saqa-grounding-train-".to_string(),
        ),
        (
            "half.jsonl",
            format!(
                "it has a line for {} of the {}",
                lines.len() / 2,
                lines.len()
            ),
        ),
        (
            "no-prediction.jsonl",
            "could not be used (first: line".to_string(),
        ),
    ] {
        for json in [false, true] {
            let mut args = vec![
                "eval",
                "grounding",
                "blind-val.jsonl",
                "--bench",
                "val.jsonl",
                "--baseline",
                baseline,
            ];
            if json {
                args.push("--json");
            }
            let (code, out, err) = saqa_in(d, &args);
            assert_ne!(code, 0, "{baseline}: {out}");
            assert!(
                err.contains(baseline) && err.contains(&want),
                "{baseline}: {err}"
            );
            assert!(
                !out.contains("| **all**"),
                "no table with a baseline column: {out}"
            );
        }
    }
    // The same rule for SA-QA answers.
    ok(&[
        "generate",
        "--split",
        "val",
        "--no-images",
        "--out",
        "qa-val",
    ]);
    ok(&[
        "bench",
        "baseline",
        "--split",
        "train",
        "--qa",
        "qa-val/qa.jsonl",
        "--out",
        "blind-qa.jsonl",
    ]);
    let qa = std::fs::read_to_string(d.join("blind-qa.jsonl")).unwrap();
    let first: Vec<&str> = qa.lines().take(3).collect();
    write(d, "blind-qa-cut.jsonl", &(first.join("\n") + "\n"));
    ok(&[
        "eval",
        "qa",
        "blind-qa.jsonl",
        "--qa",
        "qa-val/qa.jsonl",
        "--baseline",
        "blind-qa.jsonl",
    ]);
    let (code, _, err) = saqa_in(
        d,
        &[
            "eval",
            "qa",
            "blind-qa.jsonl",
            "--qa",
            "qa-val/qa.jsonl",
            "--baseline",
            "blind-qa-cut.jsonl",
        ],
    );
    assert_ne!(code, 0);
    assert!(err.contains("it has a line for 3 of the"), "{err}");
}

#[test]
fn bench_baseline_refuses_a_file_of_the_other_kind_and_warns_on_its_own_split() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let (code, _, err) = saqa_in(
        d,
        &["bench", "grounding", "--split", "val", "--out", "val.jsonl"],
    );
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = saqa_in(
        d,
        &[
            "bench",
            "baseline",
            "--split",
            "train",
            "--qa",
            "val.jsonl",
            "--out",
            "b.jsonl",
        ],
    );
    assert_ne!(code, 0);
    assert!(
        err.contains("holds no QA records") && err.contains("--grounding"),
        "{err}"
    );
    assert!(!d.join("b.jsonl").exists(), "no empty predictions file");
    // Statistics of the split whose records it answers: said.
    let (code, _, err) = saqa_in(
        d,
        &[
            "bench",
            "baseline",
            "--split",
            "val",
            "--grounding",
            "val.jsonl",
            "--out",
            "b.jsonl",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("whose pairs the statistics came from"),
        "{err}"
    );
}

#[test]
fn a_closed_stderr_ends_a_command_as_sigpipe_would_not_with_a_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let preds = write(tmp.path(), "p.jsonl", "not json\n{\"id\": 3}\n");
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let status = saqa()
        .args(["eval", "language"])
        .arg(&preds)
        .stdout(std::process::Stdio::null())
        .stderr(writer)
        .status()
        .unwrap();
    assert_eq!(status.code(), Some(141), "{status:?}");
}

#[test]
fn the_lidar_readout_is_refused_for_qa_records_and_for_sweeps_it_cannot_read() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let root = copy_fixtures(d);
    let ok = |args: &[&str]| saqa_ok(d, args);
    ok(&[
        "generate",
        "--split",
        "val",
        "--no-images",
        "--out",
        "qa-val",
    ]);
    ok(&["bench", "grounding", "--split", "val", "--out", "val.jsonl"]);
    let (code, _, err) = saqa_in(
        d,
        &[
            "bench",
            "baseline",
            "--split",
            "train",
            "--qa",
            "qa-val/qa.jsonl",
            "--lidar",
            "--out",
            "l.jsonl",
        ],
    );
    assert_ne!(code, 0);
    assert!(
        err.contains("--lidar: the LiDAR readout answers the grounding"),
        "{err}"
    );
    assert!(!d.join("l.jsonl").exists());
    // The sweeps gone: no readout, rather than the blind answers under its name.
    std::fs::remove_dir_all(root.join("samples/LIDAR_TOP")).unwrap();
    let dataroot = root.to_string_lossy().into_owned();
    let (code, _, err) = saqa_in(
        d,
        &[
            "bench",
            "baseline",
            "--dataroot",
            &dataroot,
            "--openlane",
            &common::fixtures().join("openlane").to_string_lossy(),
            "--split",
            "train",
            "--grounding",
            "val.jsonl",
            "--lidar",
            "--out",
            "l.jsonl",
        ],
    );
    assert_ne!(code, 0);
    assert!(err.contains("could not read the sweep of"), "{err}");
    assert!(!d.join("l.jsonl").exists());
}

#[test]
fn eval_of_a_file_without_records_fails_rather_than_print_an_empty_table() {
    let tmp = tempfile::tempdir().unwrap();
    let preds = write(
        tmp.path(),
        "p.jsonl",
        "{\"id\": \"SP-01-x-0\", \"prediction\": \"Yes\"}\n",
    );
    for which in ["qa", "grounding"] {
        let (code, out, err) = saqa_in(tmp.path(), &["eval", which, "p.jsonl"]);
        assert_ne!(code, 0, "{which}: {out}");
        assert!(
            err.contains("nothing to score") && err.contains("p.jsonl holds no"),
            "{which}: {err}"
        );
    }
    let _ = preds;
}

#[test]
fn bench_out_never_replaces_a_link_a_folder_or_a_pipe_and_writes_both_files_or_neither() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::write(d.join("target.txt"), "mine").unwrap();
    std::os::unix::fs::symlink("target.txt", d.join("link.jsonl")).unwrap();
    std::fs::create_dir(d.join("dir.jsonl")).unwrap();
    let pipe = d.join("pipe.jsonl");
    let have_pipe = mkfifo(&pipe);
    for (out, what) in [
        ("link.jsonl", "is a symbolic link"),
        ("dir.jsonl", "is a folder"),
    ]
    .into_iter()
    .chain(have_pipe.then_some(("pipe.jsonl", "not a regular file")))
    {
        let (code, _, err) = saqa_in(d, &["bench", "grounding", "--out", out]);
        assert!(code != 0 && err.contains(what), "{out}: {err}");
    }
    assert!(
        std::fs::symlink_metadata(d.join("link.jsonl"))
            .unwrap()
            .file_type()
            .is_symlink()
    );
    assert_eq!(
        std::fs::read_to_string(d.join("target.txt")).unwrap(),
        "mine"
    );
    // The manifest's place taken: neither file is written.
    std::fs::create_dir(d.join("m.jsonl.manifest.json")).unwrap();
    let (code, _, err) = saqa_in(d, &["bench", "grounding", "--out", "m.jsonl"]);
    assert!(
        code != 0 && err.contains("m.jsonl.manifest.json: is a folder"),
        "{err}"
    );
    assert!(!d.join("m.jsonl").exists());
    // A benchmark never takes a manifest's name (it would replace another's manifest).
    saqa_ok(d, &["bench", "grounding", "--out", "a.jsonl"]);
    let (code, _, err) = saqa_in(d, &["bench", "planning", "--out", "a.jsonl.manifest.json"]);
    assert!(
        code != 0 && err.contains("are benchmark manifests"),
        "{err}"
    );
}

#[test]
fn predictions_of_another_benchmark_are_refused_even_without_a_manifest_and_a_non_id_benchmark_field_too()
 {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    saqa_ok(d, &["bench", "grounding", "--out", "a.jsonl"]);
    saqa_ok(
        d,
        &[
            "bench",
            "baseline",
            "--grounding",
            "a.jsonl",
            "--split",
            "train",
            "--out",
            "p.jsonl",
        ],
    );
    std::fs::create_dir(d.join("lone")).unwrap();
    std::fs::copy(d.join("a.jsonl"), d.join("lone/a.jsonl")).unwrap();
    let preds = std::fs::read_to_string(d.join("p.jsonl")).unwrap();
    let id = serde_json::from_str::<serde_json::Value>(preds.lines().next().unwrap()).unwrap()["benchmark"]
        .as_str()
        .unwrap()
        .to_string();
    // Without its manifest the file still has its hash: its own answers are scored ...
    saqa_ok(
        d,
        &["eval", "grounding", "p.jsonl", "--bench", "lone/a.jsonl"],
    );
    // ... and another benchmark's are refused.
    write(
        d,
        "o.jsonl",
        &preds.replace(&id, "saqa-grounding-val-000000000000"),
    );
    let (code, _, err) = saqa_in(
        d,
        &["eval", "grounding", "o.jsonl", "--bench", "lone/a.jsonl"],
    );
    assert!(
        code != 0 && err.contains("saqa-grounding-val-000000000000") && err.contains("no manifest"),
        "{err}"
    );
    for bad in ["5", "{\"id\": \"x\"}", "[]"] {
        write(d, "b.jsonl", &preds.replacen(&format!("\"{id}\""), bad, 1));
        let (code, _, err) = saqa_in(d, &["eval", "grounding", "b.jsonl", "--bench", "a.jsonl"]);
        assert!(
            code != 0 && err.contains("`benchmark` must be a benchmark's id"),
            "{bad}: {err}"
        );
    }
    // null means no id: scored.
    write(d, "n.jsonl", &preds.replace(&format!("\"{id}\""), "null"));
    saqa_ok(d, &["eval", "grounding", "n.jsonl", "--bench", "a.jsonl"]);
    // A manifest of another kind is not this file's.
    saqa_ok(d, &["bench", "planning", "--out", "pl.jsonl"]);
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("pl.jsonl.manifest.json")).unwrap())
            .unwrap();
    m["kind"] = "grounding".into();
    std::fs::write(d.join("pl.jsonl.manifest.json"), m.to_string()).unwrap();
    let (code, _, err) = saqa_in(d, &["eval", "planning", "pl.jsonl", "--gt", "pl.jsonl"]);
    assert!(
        code != 0 && err.contains("not this benchmark's manifest"),
        "{err}"
    );
}
