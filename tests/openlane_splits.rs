//! OpenLane-V2 and split sources: the real subset_B index and split lists,
//! and the frame reader's refusals on corrupted copies of fixture frames.

mod common;

use std::path::{Path, PathBuf};

use common::{fixtures, shared_data};
use nalgebra::Isometry3;
use saqa::openlane::{Frame, OpenLaneError, SubsetIndex};
use saqa::splits::{SplitError, Splits};

#[test]
fn real_subset_b_index_locates_scene_0061() {
    let Some(data) = shared_data("real_subset_b_index_locates_scene_0061") else {
        return;
    };
    let index = SubsetIndex::load(&data.join("openlanev2")).unwrap();
    assert_eq!(index.segments("train").unwrap().len(), 696);
    assert_eq!(index.segments("val").unwrap().len(), 150);
    assert_eq!(index.segments("test").unwrap().len(), 150);
    let frames: usize = index
        .segments("train")
        .unwrap()
        .values()
        .map(Vec::len)
        .sum();
    assert_eq!(frames, 27_968);
    // scene-0061's CAM_FRONT keyframe timestamp, from the real sample.
    assert_eq!(
        index.locate(1_532_402_927_612_460),
        Some(("train", "01046"))
    );
    assert_eq!(index.segments("train").unwrap()["01046"].len(), 39);
    // The real sample's scene is in train by the OpenLane-V2 index too.
    let db = saqa::nuscenes::NuScenes::load(data.join("nuscenes-sample"), "v1.0-mini").unwrap();
    let splits = Splits::from_openlane(&index, &db);
    assert_eq!(splits.scenes("train").unwrap(), ["scene-0061"]);
    // No frame file ships: asking for its lanes is a clear I/O error naming the path.
    let err = index.lanes_for(
        "cc8c0bf57f984915a77078b10eb33198",
        1_532_402_927_612_460,
        &Isometry3::identity(),
    );
    let text = err.unwrap_err().to_string();
    assert!(
        text.contains("train/01046/info/1532402927612460.json"),
        "{text}"
    );
    // A timestamp the index does not list has no lanes, without error.
    assert!(
        index
            .lanes_for("x", 1, &Isometry3::identity())
            .unwrap()
            .is_none()
    );
}

#[test]
fn real_split_lists_load() {
    let Some(data) = shared_data("real_split_lists_load") else {
        return;
    };
    let splits = Splits::load(&data.join("splits/nuscenes_scene_splits.json")).unwrap();
    assert_eq!(splits.scenes("train").unwrap().len(), 700);
    assert_eq!(splits.scenes("val").unwrap().len(), 150);
    assert_eq!(splits.scenes("test").unwrap().len(), 150);
    assert_eq!(
        splits.scenes("mini_val").unwrap(),
        ["scene-0103", "scene-0916"]
    );
    assert!(
        splits
            .scenes("train")
            .unwrap()
            .contains(&"scene-0061".to_string())
    );
    let err = splits.scenes("trian").unwrap_err().to_string();
    assert!(
        err.contains("no split \"trian\"") && err.contains("train, train_detect"),
        "{err}"
    );
}

#[test]
fn missing_split_file_says_how_to_make_one() {
    let err = Splits::load(Path::new("/nonexistent/splits.json")).unwrap_err();
    assert!(matches!(err, SplitError::Missing { .. }));
    let text = err.to_string();
    assert!(
        !text.contains("--splits") && text.contains("create_splits_scenes"),
        "the library names no CLI flag: {text}"
    );
}

#[test]
fn malformed_split_file_is_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("s.json");
    std::fs::write(&p, r#"{"train": ["scene-1", 7]}"#).unwrap();
    let text = Splits::load(&p).unwrap_err().to_string();
    assert!(text.contains("split \"train\" item 1"), "{text}");
    std::fs::write(&p, r#"{"train": ["scene-1",}"#).unwrap();
    assert!(matches!(
        Splits::load(&p).unwrap_err(),
        SplitError::File(saqa::files::FileError::Json { line: 1, .. })
    ));
}

fn fixture_frame() -> (PathBuf, serde_json::Value) {
    let dir = fixtures().join("openlane/train/90001/info");
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    let path = names[0].clone();
    let v = common::read_json(&path);
    (path, v)
}

fn load_edited(edit: impl FnOnce(&mut serde_json::Value)) -> Result<Frame, OpenLaneError> {
    let (_, mut v) = fixture_frame();
    edit(&mut v);
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("frame.json");
    std::fs::write(&p, serde_json::to_vec(&v).unwrap()).unwrap();
    Frame::load(&p)
}

#[test]
fn fixture_frame_parses() {
    let (path, _) = fixture_frame();
    let f = Frame::load(&path).unwrap();
    assert_eq!(f.cameras.len(), 6);
    assert!(f.lanes.iter().all(|l| l.points_in_frame_ego.len() == 11));
}

#[test]
fn unknown_frame_keys_are_ignored_and_named() {
    let f = load_edited(|v| {
        v["annotation"]["lane_centerline"][0]["left_laneline"] = serde_json::json!([]);
        v["sdmap"] = serde_json::json!([{"points": [[0, 0]]}]);
    })
    .unwrap();
    assert_eq!(
        f.unknown_keys,
        vec![
            "frame.sdmap".to_string(),
            "lane_centerline.left_laneline".to_string()
        ]
    );
    assert!(!f.lanes.is_empty());
}

#[test]
fn real_release_variants_are_read() {
    // String ids, integer topology, 201-point centerlines, 3 distortion coefficients.
    let f = load_edited(|v| {
        let lanes = v["annotation"]["lane_centerline"].as_array_mut().unwrap();
        for (i, l) in lanes.iter_mut().enumerate() {
            l["id"] = format!("{}", 100 + i).into();
            let pts: Vec<serde_json::Value> = (0..201)
                .map(|k| serde_json::json!([k as f64 * 0.1, 0.0, 0.0]))
                .collect();
            l["points"] = pts.into();
        }
        let n = lanes.len();
        v["annotation"]["topology_lclc"] = serde_json::json!(vec![vec![0; n]; n]);
        for s in v["sensor"].as_object_mut().unwrap().values_mut() {
            s["intrinsic"]["distortion"] = serde_json::json!([0.0, 0.0, 0.0]);
        }
    })
    .unwrap();
    assert!(f.lanes.iter().all(|l| l.points_in_frame_ego.len() == 201));
    assert_eq!(f.lanes[0].id, "100");
    assert!(f.has_annotation && f.unknown_keys.is_empty());
}

#[test]
fn a_test_split_frame_without_annotation_gives_no_lanes() {
    let f = load_edited(|v| {
        v.as_object_mut().unwrap().remove("annotation");
    })
    .unwrap();
    assert!(!f.has_annotation && f.lanes.is_empty());
}

#[test]
fn bad_frame_geometry_is_refused() {
    let err = load_edited(|v| v["pose"]["rotation"][0][0] = 3.0.into()).unwrap_err();
    assert!(
        err.to_string().contains("pose: matrix is not a rotation"),
        "{err}"
    );
    let err = load_edited(|v| {
        v["annotation"]["lane_centerline"][2]["points"][4] = serde_json::json!([1.0, 2.0])
    })
    .unwrap_err();
    assert!(
        err.to_string().contains("lane_centerline[2]") && err.to_string().contains("point 4"),
        "{err}"
    );
    let err = load_edited(|v| {
        v["annotation"]["topology_lclc"]
            .as_array_mut()
            .unwrap()
            .pop();
    })
    .unwrap_err();
    assert!(err.to_string().contains("topology_lclc"), "{err}");
}

#[test]
fn frame_of_another_scene_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    // A copy of the fixture OpenLane-V2 root, then ask for the frame with the wrong scene token.
    let src = fixtures().join("openlane");
    copy_dir(&src, tmp.path());
    let index = SubsetIndex::load(tmp.path()).unwrap();
    let (path, v) = fixture_frame();
    let ts: i64 = path.file_stem().unwrap().to_str().unwrap().parse().unwrap();
    let err = index
        .lanes_for("not-the-scene", ts, &Isometry3::identity())
        .unwrap_err();
    assert!(matches!(err, OpenLaneError::SceneMismatch { .. }), "{err}");
    let real = v["meta_data"]["source_id"].as_str().unwrap();
    assert!(
        index
            .lanes_for(real, ts, &Isometry3::identity())
            .unwrap()
            .is_some()
    );
}

fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let e = e.unwrap();
        let to = dst.join(e.file_name());
        if e.path().is_dir() {
            copy_dir(&e.path(), &to);
        } else {
            std::fs::copy(e.path(), to).unwrap();
        }
    }
}
