//! `saqa inspect` prints the documented shape, on the example data and on the real sample.

use crate::common;

use std::process::Command;

use serde_json::Value;

fn inspect(args: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_saqa"))
        .arg("inspect")
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn keys(v: &Value) -> Vec<&str> {
    let mut k: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    k.sort();
    k
}

fn check_shape(v: &Value) {
    for k in [
        "sample_token",
        "scene",
        "timestamp",
        "objects",
        "cameras",
        "lidar_points",
    ] {
        assert!(v.get(k).is_some(), "missing {k}");
    }
    let objects = v["objects"].as_array().unwrap();
    let tokens: Vec<&str> = objects
        .iter()
        .map(|o| o["annotation_token"].as_str().unwrap())
        .collect();
    let mut sorted = tokens.clone();
    sorted.sort();
    assert_eq!(tokens, sorted, "objects sorted by annotation token");
    for o in objects {
        assert_eq!(
            keys(o),
            [
                "annotation_token",
                "boxes_2d",
                "category",
                "center",
                "class",
                "instance_token",
                "num_lidar_pts",
                "size_lwh",
                "velocity",
                "visibility",
                "yaw_deg"
            ]
        );
        assert_eq!(o["center"].as_array().unwrap().len(), 3);
        assert_eq!(o["size_lwh"].as_array().unwrap().len(), 3);
        assert!(o["velocity"].is_null() || o["velocity"].as_array().unwrap().len() == 2);
        let yaw = o["yaw_deg"].as_f64().unwrap();
        assert!(yaw > -180.0 && yaw <= 180.0);
        assert!(o["visibility"].is_null() || (1..=4).contains(&o["visibility"].as_u64().unwrap()));
        for (cam, b) in o["boxes_2d"].as_object().unwrap() {
            assert!(cam.starts_with("CAM_"));
            let b: Vec<f64> = b
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            assert!(b.len() == 4 && b[0] < b[2] && b[1] < b[3]);
        }
    }
    assert_eq!(v["cameras"].as_array().unwrap().len(), 6);
}

#[test]
fn inspect_example_data() {
    let root = common::fixtures().join("nuscenes");
    let v = inspect(&[
        "--dataroot",
        root.to_str().unwrap(),
        "--openlane",
        common::fixtures().join("openlane").to_str().unwrap(),
    ]);
    check_shape(&v);
    assert_eq!(v["scene"], "synth-0001");
    assert!(v["lidar_points"].as_u64().unwrap() > 1000);
    assert!(v["lanes"].as_array().unwrap().len() >= 8);
    assert!(
        v["objects"]
            .as_array()
            .unwrap()
            .iter()
            .any(|o| o["class"].is_null())
    );
}

#[test]
fn inspect_real_sample() {
    let Some(data) = common::shared_data("inspect_real_sample") else {
        return;
    };
    let root = data.join("nuscenes-sample");
    let v = inspect(&[
        "--dataroot",
        root.to_str().unwrap(),
        "--version",
        "v1.0-mini",
        "--sample",
        "ca9a282c9e77460f8360f564131a8af5",
    ]);
    check_shape(&v);
    assert_eq!(v["scene"], "scene-0061");
    assert_eq!(v["lidar_points"], 34_688);
    assert_eq!(v["objects"].as_array().unwrap().len(), 69);
    // A verbatim annotation: its visibility token is "1" and it has one lidar point.
    let o = v["objects"]
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["annotation_token"] == "ef63a697930c4b20a6b9791f423351da")
        .unwrap();
    assert_eq!(o["visibility"], 1);
    assert_eq!(o["num_lidar_pts"], 1);
    assert_eq!(o["class"], "pedestrian");
}

#[test]
fn inspect_unknown_sample_is_a_clear_error() {
    let root = common::fixtures().join("nuscenes");
    let out = Command::new(env!("CARGO_BIN_EXE_saqa"))
        .args([
            "inspect",
            "--dataroot",
            root.to_str().unwrap(),
            "--sample",
            "nope",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("sample \"nope\" is not in sample.json"),
        "{err}"
    );
}
