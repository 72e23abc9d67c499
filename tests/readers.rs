//! The nuScenes reader on real tables (Lyft, the second nuScenes sample) and
//! one test per class of bad input, on corrupted copies in a temp dir.

use crate::common;

use std::path::{Path, PathBuf};

use common::{f64s, read_json, shared_data};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use saqa::geometry::{Pinhole, isometry_from_wxyz};
use saqa::nuscenes::{KeyframeOptions, LoadError, NuScenes, RecordProblem};

#[test]
fn lyft_tables_load() {
    let Some(data) = shared_data("lyft_tables_load") else {
        return;
    };
    let db = NuScenes::load(data.join("lyft-sample"), "v1.01-train").expect("Lyft loads");
    assert_eq!(db.sample.len(), 1);
    assert_eq!(db.sample_annotation.len(), 4);
    assert_eq!(db.sensor.len(), 10);
    // Float timestamps are rounded to whole microseconds.
    assert_eq!(db.sample.records()[0].timestamp, 1_556_675_185_903_083);
    let token = db.sample.records()[0].token.to_string();
    assert_eq!(token.len(), 64);
    let scene = db
        .build_keyframe(&token, KeyframeOptions::default())
        .expect("scene builds");
    assert_eq!(scene.objects.len(), 4);
    for o in &scene.objects {
        assert_eq!(o.visibility, None, "Lyft visibility is empty");
        assert_eq!(o.num_lidar_pts, None, "Lyft writes -1: not counted");
        assert_eq!(o.class, Some(saqa::scene::DetectionClass::Car));
        assert!(o.box_in_ego.center.coords.norm() < 200.0);
    }
    // The one-sample fixture keeps links to records that were trimmed away:
    // they are counted, not errors.
    let links = &db.report.dangling_links;
    assert_eq!(links.get(&("sample_annotation", "prev")), Some(&4));
    assert_eq!(links.get(&("sample", "next")), Some(&1));
    assert!(db.sample_annotation.iter().all(|a| a.prev.is_none()));
    // Lyft's rig has 1920x1080 cameras and a CAM_FRONT_ZOOMED outside the six.
    assert!(scene.cameras.iter().all(|c| c.pinhole.width_px == 1920));
}

#[test]
fn second_sample_calibration_projects_centres() {
    // mmdetection3d's COCO export of scene-0001's first sample: camera-frame
    // box centres and their projections, with quaternion calibration.
    let Some(data) = shared_data("second_sample_calibration_projects_centres") else {
        return;
    };
    let coco = read_json(&data.join("nuscenes-mmdet3d-tests/nus_infos_mono3d.coco.json"));
    let images = coco["images"].as_array().unwrap();
    assert_eq!(images.len(), 6);
    let mut checked = 0;
    for ann in coco["annotations"].as_array().unwrap() {
        let img = images.iter().find(|i| i["id"] == ann["image_id"]).unwrap();
        let k = &img["cam_intrinsic"];
        let pinhole = Pinhole {
            intrinsic: nalgebra::Matrix3::from_fn(|r, c| k[r][c].as_f64().unwrap()),
            width_px: 1600,
            height_px: 900,
        };
        let b = f64s(&ann["bbox_cam3d"]);
        let expected = f64s(&ann["center2d"]);
        let [u, v] = pinhole.project(&Point3::new(b[0], b[1], b[2]));
        assert!(
            (u - expected[0]).abs() < 1e-3 && (v - expected[1]).abs() < 1e-3,
            "{u} {v} vs {expected:?}"
        );
        // The calibration quaternions load as proper rotations.
        let ego_from_cam = isometry_from_wxyz(
            &f64s(&img["cam2ego_translation"]),
            &f64s(&img["cam2ego_rotation"]),
        )
        .unwrap();
        let global_from_ego = isometry_from_wxyz(
            &f64s(&img["ego2global_translation"]),
            &f64s(&img["ego2global_rotation"]),
        )
        .unwrap();
        // A camera looks roughly horizontally: its optical axis (+z) has a small vertical part in the ego frame.
        let axis = ego_from_cam.rotation * Vector3::z();
        assert!(axis.z.abs() < 0.05, "{axis:?}");
        let up = global_from_ego.rotation * Vector3::z();
        assert!(up.z > 0.999);
        checked += 1;
    }
    assert_eq!(checked, 11);
    // The one image that ships is the CAM_BACK_LEFT one, and it is 1600x900.
    let img = image::open(
        data.join("nuscenes-mmdet3d-tests/samples/CAM_BACK_LEFT/n015-2018-07-18-11-07-57+0800__CAM_BACK_LEFT__1531883530447423.jpg"),
    )
    .unwrap();
    assert_eq!((img.width(), img.height()), (1600, 900));
    let _ = UnitQuaternion::<f64>::identity();
}

/// A writable copy of the real sample's tables.
fn corrupt_copy(data: &Path) -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("v1.0-mini");
    std::fs::create_dir_all(&dir).unwrap();
    for entry in std::fs::read_dir(data.join("nuscenes-sample/v1.0-mini")).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), dir.join(entry.file_name())).unwrap();
    }
    (tmp, dir)
}

fn edit_table(dir: &Path, table: &str, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = dir.join(format!("{table}.json"));
    let mut v = read_json(&path);
    edit(&mut v);
    std::fs::write(&path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

fn load_err(tmp: &tempfile::TempDir) -> (LoadError, String) {
    let err = NuScenes::load(tmp.path(), "v1.0-mini").expect_err("corrupt input must not load");
    let text = err.to_string();
    (err, text)
}

#[test]
fn malformed_json_names_file_and_line() {
    let Some(data) = shared_data("malformed_json_names_file_and_line") else {
        return;
    };
    let (tmp, dir) = corrupt_copy(&data);
    let path = dir.join("sample_data.json");
    let text = std::fs::read_to_string(&path).unwrap();
    // Drop a comma between two fields on line 5.
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    assert!(lines[3].ends_with(','));
    lines[3].pop();
    std::fs::write(&path, lines.join("\n")).unwrap();
    let (err, text) = load_err(&tmp);
    assert!(
        matches!(
            err,
            LoadError::File(saqa::files::FileError::Json { line: 5, .. })
        ),
        "{text}"
    );
    assert!(text.contains("sample_data.json:5:"), "{text}");
}

#[test]
fn missing_table_is_named() {
    let Some(data) = shared_data("missing_table_is_named") else {
        return;
    };
    let (tmp, dir) = corrupt_copy(&data);
    std::fs::remove_file(dir.join("visibility.json")).unwrap();
    let (err, text) = load_err(&tmp);
    assert!(
        matches!(
            err,
            LoadError::MissingTable {
                table: "visibility",
                ..
            }
        ),
        "{text}"
    );
    assert!(text.contains("missing table visibility.json"), "{text}");
}

#[test]
fn dangling_token_names_record_and_field() {
    let Some(data) = shared_data("dangling_token_names_record_and_field") else {
        return;
    };
    let (tmp, dir) = corrupt_copy(&data);
    edit_table(&dir, "sample_annotation", |v| {
        v[7]["instance_token"] = "00000000000000000000000000000000".into();
    });
    let (err, text) = load_err(&tmp);
    match err {
        LoadError::Record {
            index: 7,
            problem: RecordProblem::DanglingToken { field, table, .. },
            ..
        } => {
            assert_eq!((field, table), ("instance_token", "instance"));
        }
        other => panic!("wrong error: {other}"),
    }
    assert!(
        text.contains("sample_annotation.json: record 7 (token "),
        "{text}"
    );
}

#[test]
fn bad_quaternion_is_reported() {
    let Some(data) = shared_data("bad_quaternion_is_reported") else {
        return;
    };
    for (bad, expect) in [
        (serde_json::json!([0.5, 0.5, 0.5]), "expected 4 numbers"),
        (serde_json::json!([0.0, 0.0, 0.0, 0.0]), "too close to 0"),
    ] {
        let (tmp, dir) = corrupt_copy(&data);
        edit_table(&dir, "ego_pose", |v| v[2]["rotation"] = bad.clone());
        let (err, text) = load_err(&tmp);
        assert!(
            matches!(
                err,
                LoadError::Record {
                    index: 2,
                    problem: RecordProblem::Rotation {
                        field: "rotation",
                        ..
                    },
                    ..
                }
            ),
            "{text}"
        );
        assert!(
            text.contains("ego_pose.json: record 2") && text.contains(expect),
            "{text}"
        );
    }
    // A string where a number belongs is a JSON error at its line.
    let (tmp, dir) = corrupt_copy(&data);
    edit_table(&dir, "calibrated_sensor", |v| {
        v[0]["rotation"][1] = "x".into()
    });
    let (err, text) = load_err(&tmp);
    assert!(
        matches!(err, LoadError::File(saqa::files::FileError::Json { .. }))
            && text.contains("calibrated_sensor.json:"),
        "{text}"
    );
}

#[test]
fn non_positive_size_is_reported() {
    let Some(data) = shared_data("non_positive_size_is_reported") else {
        return;
    };
    for bad in [
        serde_json::json!([1.9, 0.0, 1.5]),
        serde_json::json!([1.9, -4.0, 1.5]),
        serde_json::json!([1.9, 4.0]),
    ] {
        let (tmp, dir) = corrupt_copy(&data);
        edit_table(&dir, "sample_annotation", |v| v[11]["size"] = bad.clone());
        let (err, text) = load_err(&tmp);
        assert!(
            matches!(
                err,
                LoadError::Record {
                    index: 11,
                    problem: RecordProblem::Size(_),
                    ..
                }
            ),
            "{text}"
        );
        assert!(text.contains("positive"), "{text}");
    }
}

#[test]
fn duplicate_token_is_reported() {
    let Some(data) = shared_data("duplicate_token_is_reported") else {
        return;
    };
    let (tmp, dir) = corrupt_copy(&data);
    edit_table(&dir, "instance", |v| {
        let first = v[0]["token"].clone();
        v[3]["token"] = first;
    });
    let (err, text) = load_err(&tmp);
    assert!(
        matches!(
            err,
            LoadError::Record {
                index: 3,
                problem: RecordProblem::DuplicateToken { first: 0 },
                ..
            }
        ),
        "{text}"
    );
}

#[test]
fn garbage_never_panics() {
    let Some(data) = shared_data("garbage_never_panics") else {
        return;
    };
    // Truncate every table at a few points: each load is an error, never a panic.
    for table in saqa::nuscenes::TABLE_NAMES {
        let (tmp, dir) = corrupt_copy(&data);
        let path = dir.join(format!("{table}.json"));
        let bytes = std::fs::read(&path).unwrap();
        for cut in [1, bytes.len() / 3, bytes.len() - 2] {
            std::fs::write(&path, &bytes[..cut]).unwrap();
            let err = NuScenes::load(tmp.path(), "v1.0-mini").expect_err("truncated table");
            assert!(err.to_string().contains(&format!("{table}.json")), "{err}");
        }
    }
}

#[test]
fn trimmed_upstream_tables_name_the_missing_table() {
    let Some(data) = shared_data("trimmed_upstream_tables_name_the_missing_table") else {
        return;
    };
    let err = NuScenes::load(data.join("nuscenes-sample"), "upstream-trimmed-tables").unwrap_err();
    assert!(
        matches!(
            err,
            LoadError::MissingTable {
                table: "instance",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn a_missing_shared_data_folder_fails_when_required_and_skips_otherwise() {
    let tmp = tempfile::tempdir().unwrap();
    let absent = tmp.path().join("no-such-data");
    assert_eq!(common::shared_data_in("t", &absent, false), None);
    let required = std::panic::catch_unwind(|| common::shared_data_in("t", &absent, true));
    assert!(
        required.is_err(),
        "a required, missing folder must fail the test"
    );
    assert_eq!(
        common::shared_data_in("t", tmp.path(), true).as_deref(),
        Some(tmp.path())
    );
}
