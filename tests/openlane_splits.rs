//! OpenLane-V2 and split sources: the real subset_B index and split lists,
//! and the frame reader's refusals on corrupted copies of fixture frames.

use crate::common;

use std::path::{Path, PathBuf};

use common::{fixtures, shared_data};
use nalgebra::Isometry3;
use saqa::openlane::{Frame, OpenLaneError, SubsetIndex};
use saqa::scene::{AreaCategory, LaneLineType};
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
        .filter(|p| !p.to_string_lossy().ends_with("-ls.json"))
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

/// The lane-segment form of the fixture frame (`<timestamp>-ls.json`).
fn fixture_ls_frame() -> (PathBuf, serde_json::Value) {
    let (path, _) = fixture_frame();
    let ls = path.with_file_name(format!(
        "{}-ls.json",
        path.file_stem().unwrap().to_str().unwrap()
    ));
    let v = common::read_json(&ls);
    (ls, v)
}

fn load_ls_edited(edit: impl FnOnce(&mut serde_json::Value)) -> Result<Frame, OpenLaneError> {
    let (_, mut v) = fixture_ls_frame();
    edit(&mut v);
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("frame-ls.json");
    std::fs::write(&p, serde_json::to_vec(&v).unwrap()).unwrap();
    Frame::load_lane_segments(&p)
}

#[test]
fn fixture_lane_segment_frame_parses_with_its_lines_areas_and_topology() {
    let (path, v) = fixture_ls_frame();
    let f = Frame::load_lane_segments(&path).unwrap();
    let map = f.lane_map.as_ref().unwrap();
    let raw = &v["annotation"];
    assert_eq!(
        map.segments.len(),
        raw["lane_segment"].as_array().unwrap().len()
    );
    assert_eq!(
        f.lanes.len(),
        map.segments.len(),
        "the segments' centerlines are the lanes"
    );
    assert!(f.unknown_keys.is_empty(), "{:?}", f.unknown_keys);
    for (s, l) in map.segments.iter().zip(&f.lanes) {
        assert_eq!(
            (s.id.as_str(), &s.centerline),
            (l.id.as_str(), &l.points_in_frame_ego)
        );
        // Half a lane to either side, the left one on the left of the driving direction.
        let (c0, c1, left) = (s.centerline[0], s.centerline[1], s.left_laneline[0]);
        let cross = (c1.x - c0.x) * (left.y - c0.y) - (c1.y - c0.y) * (left.x - c0.x);
        assert!(cross > 0.0, "segment {}: left lane line on the left", s.id);
        assert!(((left - c0).norm() - 1.75).abs() < 1e-6);
        assert!(
            [s.left_type, s.right_type]
                .iter()
                .all(|t| *t != LaneLineType::None)
        );
    }
    assert!(
        map.areas
            .iter()
            .all(|a| a.category == AreaCategory::RoadBoundary)
    );
    assert!(!map.areas.is_empty());
    let ones: usize = raw["topology_lsls"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .filter(|x| x.as_f64() == Some(1.0))
                .count()
        })
        .sum();
    assert_eq!(map.segment_successors.len(), ones);
    assert!(map.segment_elements.is_empty() && map.traffic_elements.is_empty());
}

/// An edit of a frame's JSON.
type Edit = Box<dyn FnOnce(&mut serde_json::Value)>;

#[test]
fn bad_lane_segment_fields_are_refused_by_name_and_position() {
    let cases: Vec<(Edit, &str)> = vec![
        (
            Box::new(|v| v["annotation"]["lane_segment"][1]["left_laneline_type"] = 3.into()),
            "lane_segment[1] (id ",
        ),
        (
            Box::new(|v| {
                v["annotation"]["lane_segment"][2]["right_laneline"][3] = serde_json::json!([1.0])
            }),
            ".right_laneline point 3: expected [x, y, z]",
        ),
        (
            Box::new(|v| {
                v["annotation"]["lane_segment"][0]["centerline"] = serde_json::json!([[0, 0, 0]])
            }),
            ".centerline: needs at least 2 points",
        ),
        (
            Box::new(|v| v["annotation"]["area"][0]["category"] = 0.into()),
            "area[0] (id 9",
        ),
        (
            Box::new(|v| v["annotation"]["topology_lsls"][0][1] = 0.5.into()),
            "annotation.topology_lsls[0][1]: expected 0 or 1, found 0.5",
        ),
        (
            Box::new(|v| {
                v["annotation"]["topology_lste"]
                    .as_array_mut()
                    .unwrap()
                    .pop();
            }),
            "annotation.topology_lste: expected",
        ),
        (
            Box::new(|v| {
                v["annotation"]["traffic_element"] = serde_json::json!([{"id": 1, "category": 1, "attribute": 2, "points": [[1.0, 2.0]]}]);
                let n = v["annotation"]["lane_segment"].as_array().unwrap().len();
                v["annotation"]["topology_lste"] = serde_json::json!(vec![vec![0]; n]);
            }),
            "traffic_element[0] (id 1).points: expected [[x1, y1], [x2, y2]]",
        ),
    ];
    for (edit, want) in cases {
        let err = load_ls_edited(edit).unwrap_err().to_string();
        assert!(
            err.contains(want) && err.contains("frame-ls.json"),
            "{want}: {err}"
        );
    }
    // A traffic element with its topology is kept, the topology as index pairs.
    let f = load_ls_edited(|v| {
        v["annotation"]["traffic_element"] =
            serde_json::json!([{"id": "te", "category": 1, "attribute": 2, "points": [[1.0, 2.0], [30.0, 40.0]]}]);
        let n = v["annotation"]["lane_segment"].as_array().unwrap().len();
        let mut m = vec![vec![0]; n];
        m[2][0] = 1;
        v["annotation"]["topology_lste"] = serde_json::json!(m);
    })
    .unwrap();
    let map = f.lane_map.unwrap();
    assert_eq!(map.traffic_elements[0].box_px, [1.0, 2.0, 30.0, 40.0]);
    assert_eq!(map.segment_elements, vec![[2, 0]]);
}

/// The fixture OpenLane-V2 root copied, with its centerline frames or its
/// lane-segment frames left out.
fn openlane_copy(dir: &Path, keep_centerlines: bool, keep_segments: bool) -> SubsetIndex {
    copy_dir(&fixtures().join("openlane"), dir);
    for split in std::fs::read_dir(dir).unwrap() {
        let split = split.unwrap().path();
        if !split.is_dir() {
            continue;
        }
        for segment in std::fs::read_dir(&split).unwrap() {
            for f in std::fs::read_dir(segment.unwrap().path().join("info")).unwrap() {
                let f = f.unwrap().path();
                let ls = f.to_string_lossy().ends_with("-ls.json");
                if (ls && !keep_segments) || (!ls && !keep_centerlines) {
                    std::fs::remove_file(&f).unwrap();
                }
            }
        }
    }
    SubsetIndex::load(dir).unwrap()
}

#[test]
fn a_frame_with_only_the_lane_segment_form_gives_its_segments_centerlines_as_lanes() {
    let tmp = tempfile::tempdir().unwrap();
    let both = SubsetIndex::load(&fixtures().join("openlane")).unwrap();
    let only_ls = openlane_copy(&tmp.path().join("ls"), false, true);
    let only_cl = openlane_copy(&tmp.path().join("cl"), true, false);
    let db = common::fixtures_db();
    let mut frames = 0;
    for sample in db.sample.records() {
        let a = saqa::source::keyframe_with_lanes(
            &db,
            Some(&both),
            &sample.token.to_string(),
            Default::default(),
        )
        .unwrap();
        let b = saqa::source::keyframe_with_lanes(
            &db,
            Some(&only_ls),
            &sample.token.to_string(),
            Default::default(),
        )
        .unwrap();
        let c = saqa::source::keyframe_with_lanes(
            &db,
            Some(&only_cl),
            &sample.token.to_string(),
            Default::default(),
        )
        .unwrap();
        // The example frames hold the same pieces in both forms.
        assert_eq!(a.lanes, b.lanes);
        assert_eq!(a.lanes, c.lanes);
        assert!(!a.lanes.is_empty());
        assert_eq!(a.lane_map, b.lane_map);
        assert!(a.lane_map.is_some() && c.lane_map.is_none());
        frames += 1;
    }
    assert_eq!(frames, 30);
    // A frame the index lists with neither file is an error naming both.
    let none = openlane_copy(&tmp.path().join("none"), false, false);
    let token = &db.sample.records()[0].token.to_string();
    let err = saqa::source::keyframe_with_lanes(&db, Some(&none), token, Default::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(".json") && err.contains("-ls.json") && err.contains("neither"),
        "{err}"
    );
}
