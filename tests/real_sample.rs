//! The real nuScenes keyframe in ../shared/data/nuscenes-sample against the
//! independent mmdetection3d oracle (mmdet3d_demo_info.json).

use crate::common;

use common::{angle_diff, f64s, read_json, shared_data};
use nalgebra::Point3;
use saqa::nuscenes::{KeyframeOptions, NuScenes, read_pcd_bin};
use saqa::scene::{CameraChannel, Keyframe};

const SAMPLE: &str = "ca9a282c9e77460f8360f564131a8af5";

fn load(test: &str) -> Option<(NuScenes, Keyframe, serde_json::Value)> {
    let data = shared_data(test)?;
    let root = data.join("nuscenes-sample");
    let db = NuScenes::load(&root, "v1.0-mini").expect("real sample loads");
    let scene = db
        .build_keyframe(SAMPLE, KeyframeOptions { load_points: true })
        .expect("scene builds");
    let oracle = read_json(&root.join("mmdet3d_demo_info.json"));
    Some((db, scene, oracle["data_list"][0].clone()))
}

#[test]
fn boxes_in_lidar_frame_match_mmdet3d() {
    let Some((db, scene, oracle)) = load("boxes_in_lidar_frame_match_mmdet3d") else {
        return;
    };
    assert_eq!(scene.objects.len(), 69);
    let instances = oracle["instances"].as_array().unwrap();
    assert_eq!(instances.len(), 69);
    // mmdet3d lists instances in the order of sample.anns, which is the table's order.
    for (ann, inst) in db.sample_annotation.iter().zip(instances) {
        let obj = scene
            .objects
            .iter()
            .find(|o| o.annotation.as_str() == ann.token)
            .unwrap();
        let in_lidar = obj.box_in_ego.transformed(&scene.lidar.lidar_from_ego);
        let expected = f64s(&inst["bbox_3d"]);
        let centre_err =
            (in_lidar.center - Point3::new(expected[0], expected[1], expected[2])).norm();
        assert!(
            centre_err < 1e-6,
            "{}: centre off by {centre_err}",
            ann.token
        );
        for k in 0..3 {
            assert!(
                (in_lidar.size_lwh[k] - expected[3 + k]).abs() < 1e-9,
                "{}: size",
                ann.token
            );
        }
        let yaw_err = angle_diff(in_lidar.yaw_rad(), expected[6]);
        assert!(yaw_err < 1e-6, "{}: yaw off by {yaw_err}", ann.token);
    }
}

#[test]
fn boxes_2d_match_mmdet3d() {
    let Some((_db, scene, oracle)) = load("boxes_2d_match_mmdet3d") else {
        return;
    };
    let mut matched = 0;
    for (cam_name, boxes) in oracle["cam_instances"].as_object().unwrap() {
        let channel = CameraChannel::from_name(cam_name).unwrap();
        let camera = scene.camera(channel).unwrap();
        for b in boxes.as_array().unwrap() {
            // Identify the object by its centre in the camera frame.
            let c = f64s(&b["bbox_3d"]);
            let expected_centre = Point3::new(c[0], c[1], c[2]);
            let obj = scene
                .objects
                .iter()
                .find(|o| {
                    ((camera.camera_from_ego * o.box_in_ego.center) - expected_centre).norm() < 1e-4
                })
                .unwrap_or_else(|| panic!("{cam_name}: no object at {expected_centre:?}"));
            let ours = obj
                .box_2d(channel)
                .unwrap_or_else(|| panic!("{}: no box in {cam_name}", obj.annotation));
            let expected = f64s(&b["bbox"]);
            for (o, e) in ours.to_array().iter().zip(&expected) {
                assert!(
                    (o - e).abs() < 1e-3,
                    "{} in {cam_name}: {ours:?} vs {expected:?}",
                    obj.annotation
                );
            }
            matched += 1;
        }
    }
    assert_eq!(matched, 84);
    // The devkit's 85th box is the hand cart (not a detection class), which mmdet3d skips.
    let total: usize = scene.objects.iter().map(|o| o.boxes_2d.len()).sum();
    assert_eq!(total, 85);
}

#[test]
fn points_in_boxes_reproduce_num_lidar_pts() {
    let Some((_db, scene, _)) = load("points_in_boxes_reproduce_num_lidar_pts") else {
        return;
    };
    let raw = read_pcd_bin(&scene.lidar.path).unwrap();
    assert_eq!(raw.len(), 34_688);
    let points: Vec<[f64; 3]> = raw
        .iter()
        .map(|p| [p[0] as f64, p[1] as f64, p[2] as f64])
        .collect();
    for obj in &scene.objects {
        let test = obj
            .box_in_ego
            .transformed(&scene.lidar.lidar_from_ego)
            .point_test();
        let n = points.iter().filter(|p| test.contains(**p)).count();
        assert_eq!(Some(n as u32), obj.num_lidar_pts, "{}", obj.annotation);
    }
    // The same count in the ego frame, with the loaded points.
    let ego_points = scene.lidar.points.as_ref().unwrap();
    assert_eq!(ego_points.len(), raw.len());
    let mismatches = scene
        .objects
        .iter()
        .filter(|obj| {
            let test = obj.box_in_ego.point_test();
            let n = ego_points
                .iter()
                .filter(|p| test.contains(p.xyz_in_ego.map(f64::from)))
                .count();
            Some(n as u32) != obj.num_lidar_pts
        })
        .count();
    assert_eq!(mismatches, 0, "boxes whose count differs in the ego frame");
}

#[test]
fn calibration_matches_mmdet3d_matrices() {
    let Some((_db, scene, oracle)) = load("calibration_matches_mmdet3d_matrices") else {
        return;
    };
    let lidar2ego = &oracle["lidar_points"]["lidar2ego"];
    let ego_from_lidar = scene.lidar.lidar_from_ego.inverse().to_homogeneous();
    for r in 0..3 {
        for c in 0..4 {
            let e = lidar2ego[r][c].as_f64().unwrap();
            assert!(
                (ego_from_lidar[(r, c)] - e).abs() < 1e-6,
                "lidar2ego[{r}][{c}]"
            );
        }
    }
    for camera in &scene.cameras {
        let img = &oracle["images"][camera.channel.name()];
        let k = &img["cam2img"];
        for r in 0..3 {
            for c in 0..3 {
                assert_eq!(camera.pinhole.intrinsic[(r, c)], k[r][c].as_f64().unwrap());
            }
        }
        // lidar2cam: our camera_from_ego composed with ego_from_lidar.
        let cam_from_lidar =
            (camera.camera_from_ego * scene.lidar.lidar_from_ego.inverse()).to_homogeneous();
        for r in 0..3 {
            for c in 0..4 {
                let e = img["lidar2cam"][r][c].as_f64().unwrap();
                assert!(
                    (cam_from_lidar[(r, c)] - e).abs() < 1e-5,
                    "{} lidar2cam[{r}][{c}]",
                    camera.channel
                );
            }
        }
        assert_eq!(
            (camera.pinhole.width_px, camera.pinhole.height_px),
            (1600, 900)
        );
        assert!(
            camera.image_path.is_file(),
            "{}",
            camera.image_path.display()
        );
    }
}
