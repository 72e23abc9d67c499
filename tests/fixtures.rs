//! The bundled example data: it regenerates byte for byte, and everything in
//! it loads through the same readers as real data and agrees with itself.

use crate::common;

use std::path::PathBuf;

use common::{files_under, fixtures};
use nalgebra::Point3;
use saqa::nuscenes::map_expansion::MapExpansion;
use saqa::nuscenes::{KeyframeOptions, NuScenes, read_pcd_bin};
use saqa::openlane::SubsetIndex;
use saqa::scene::{CameraChannel, DetectionClass, Keyframe};
use saqa::splits::{Splits, default_path};

fn dataroot() -> PathBuf {
    fixtures().join("nuscenes")
}

fn load() -> NuScenes {
    NuScenes::load(dataroot(), "v1.0-mini").expect("fixtures load")
}

fn all_scenes(db: &NuScenes) -> Vec<Keyframe> {
    db.sample_tokens_sorted()
        .iter()
        .map(|t| {
            db.build_keyframe(t, KeyframeOptions { load_points: true })
                .unwrap()
        })
        .collect()
}

#[test]
fn example_data_regenerates_byte_identically() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("fixtures");
    saqa_synth::generate(&out, saqa_synth::Preset::Fixtures, false, &|_, _| {}).unwrap();
    let fresh = files_under(&out);
    let committed = files_under(&fixtures());
    let fresh_names: Vec<_> = fresh.keys().collect();
    let committed_names: Vec<_> = committed.keys().collect();
    assert_eq!(fresh_names, committed_names, "file lists differ");
    for (name, bytes) in &fresh {
        assert!(
            bytes == &committed[name],
            "{} differs from the committed file",
            name.display()
        );
    }
    let total: usize = committed.values().map(Vec::len).sum();
    assert!(total < 15 * 1024 * 1024, "fixtures are {total} bytes");
}

#[test]
fn tables_have_the_promised_content() {
    let db = load();
    assert_eq!(db.scene.len(), 3);
    assert_eq!(db.report.total_dangling_links(), 0);
    let mut classes = std::collections::BTreeSet::new();
    let (mut moving, mut parked) = (0, 0);
    for scene in db.scene.records() {
        let samples = db.scene_samples(scene);
        assert!(samples.len() >= 10);
        for pair in samples.windows(2) {
            let dt = pair[1].timestamp - pair[0].timestamp;
            assert!(
                (490_000..=510_000).contains(&dt),
                "keyframes at 2 Hz, got {dt} us"
            );
        }
    }
    for s in all_scenes(&db) {
        for o in &s.objects {
            classes.insert(o.class);
            match o.velocity_in_ego_mps {
                Some([vx, vy]) if vx.hypot(vy) > 0.5 => moving += 1,
                Some(_) => parked += 1,
                None => {}
            }
            assert!(o.visibility.is_some());
        }
    }
    assert!(classes.len() >= 10, "{classes:?}");
    assert!(classes.contains(&None), "a non-target category is present");
    assert!(
        moving > 50 && parked > 50,
        "{moving} moving, {parked} static"
    );
    // Visibility levels vary.
    let levels: std::collections::BTreeSet<_> =
        db.sample_annotation.iter().map(|a| a.visibility).collect();
    assert!(levels.len() >= 3, "{levels:?}");
}

#[test]
fn lidar_counts_reproduce_num_lidar_pts() {
    let db = load();
    let mut checked = 0;
    for s in all_scenes(&db) {
        let raw = read_pcd_bin(&s.lidar.path).unwrap();
        let points: Vec<[f64; 3]> = raw
            .iter()
            .map(|p| [p[0] as f64, p[1] as f64, p[2] as f64])
            .collect();
        for o in &s.objects {
            let test = o
                .box_in_ego
                .transformed(&s.lidar.lidar_from_ego)
                .point_test();
            let n = points.iter().filter(|p| test.contains(**p)).count();
            assert_eq!(Some(n as u32), o.num_lidar_pts, "{}", o.annotation);
            checked += 1;
        }
    }
    assert_eq!(checked, db.sample_annotation.len());
}

#[test]
fn velocities_and_futures_follow_the_tracks() {
    let db = load();
    for s in all_scenes(&db) {
        for o in &s.objects {
            // Future annotations are later in time and their chain matches the instance.
            let mut last = 0;
            for f in &o.future {
                assert!(f.dt_us > last);
                last = f.dt_us;
            }
            // Constant-velocity tracks: the next box is where the velocity says (straight road exactly).
            if let (Some(v), Some(next)) = (o.velocity_in_ego_mps, o.future.first())
                && s.scene_name == "synth-0001"
            {
                let dt = next.dt_us as f64 * 1e-6;
                let predicted = o.box_in_ego.center + nalgebra::Vector3::new(v[0], v[1], 0.0) * dt;
                let err = (predicted - next.box_in_ego.center).xy().norm();
                assert!(err < 1e-3, "{}: {err}", o.annotation);
            }
        }
        // The ego moves forward along +x.
        let first = s.ego_future.first();
        assert!(first.is_none_or(|w| w.position_m.x > 2.0 && w.position_m.y.abs() < 0.5));
    }
}

#[test]
fn objects_appear_in_the_cameras_that_see_them() {
    let db = load();
    let mut candidates = 0;
    for s in all_scenes(&db) {
        assert_eq!(s.cameras.len(), 6);
        for c in &s.cameras {
            assert!(c.image_path.is_file());
        }
        for o in &s.objects {
            for (cam, r) in &o.boxes_2d {
                // A box in a camera means its centre or a corner projects into that image's half-space.
                let view = s.camera(*cam).unwrap();
                assert!(r.x1 >= 0.0 && r.x2 <= 1600.0 && r.y1 >= 0.0 && r.y2 <= 900.0);
                assert!((view.camera_from_ego * o.box_in_ego.center).z > -o.box_in_ego.size_lwh[0]);
                if o.is_candidate(*cam, 16.0) {
                    candidates += 1;
                }
            }
        }
        // Something ahead is seen by the front camera.
        assert!(
            s.objects
                .iter()
                .any(|o| o.box_2d(CameraChannel::Front).is_some())
        );
    }
    assert!(candidates > 100, "{candidates}");
}

#[test]
fn rendered_boxes_land_on_their_2d_boxes() {
    // The truck ahead in the first keyframe is a yellow solid: its 2D box's centre pixel is yellow.
    let db = load();
    let s = db
        .build_keyframe(&db.sample_tokens_sorted()[0], KeyframeOptions::default())
        .unwrap();
    let truck = s
        .objects
        .iter()
        .find(|o| o.class == Some(DetectionClass::Truck))
        .unwrap();
    let r = truck.box_2d(CameraChannel::Front).unwrap();
    let img = image::open(&s.camera(CameraChannel::Front).unwrap().image_path)
        .unwrap()
        .to_rgb8();
    let px = img.get_pixel(((r.x1 + r.x2) / 2.0) as u32, ((r.y1 + r.y2) / 2.0) as u32);
    assert!(
        px[0] > 80 && px[1] > 70 && px[2] < 60,
        "{px:?} is not truck yellow"
    );
}

#[test]
fn openlane_lanes_match_the_road_in_the_ego_frame() {
    let db = load();
    let index = SubsetIndex::load(&fixtures().join("openlane")).unwrap();
    for s in all_scenes(&db) {
        let front = s.camera(CameraChannel::Front).unwrap();
        let lanes = index
            .lanes_for(&s.scene_token, front.timestamp_us, &s.ego_from_global)
            .unwrap()
            .expect("every fixture sample has a frame");
        assert!(lanes.len() >= 8);
        // The ego drives on a centerline: the LIDAR_TOP ego origin is on one (to chord error),
        // which only holds if the frame's own CAM_FRONT-time pose was applied.
        let d = lanes
            .iter()
            .map(|l| distance_to_polyline([0.0, 0.0], &l.points_in_ego))
            .fold(f64::INFINITY, f64::min);
        assert!(
            d < 0.02,
            "{}: ego is {d} m from the nearest centerline",
            s.sample_token
        );
        // And centerlines run along the driving direction (the ego lane points forward).
        let ego_lane = lanes
            .iter()
            .find(|l| distance_to_polyline([0.0, 0.0], &l.points_in_ego) < 0.02)
            .unwrap();
        let (a, b) = (ego_lane.points_in_ego[0], ego_lane.points_in_ego[10]);
        assert!(b.x > a.x);
    }
}

fn distance_to_polyline(p: [f64; 2], line: &[Point3<f64>]) -> f64 {
    line.windows(2)
        .map(|w| {
            let (a, b) = (w[0].xy(), w[1].xy());
            let p = nalgebra::Point2::new(p[0], p[1]);
            let ab = b - a;
            let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
            (a + ab * t - p).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn splits_from_file_and_from_openlane_agree() {
    let db = load();
    let file = Splits::load(&default_path(&dataroot())).unwrap();
    assert_eq!(file.scenes("train").unwrap(), ["synth-0001", "synth-0002"]);
    assert_eq!(file.scenes("val").unwrap(), ["synth-0003"]);
    let index = SubsetIndex::load(&fixtures().join("openlane")).unwrap();
    let from_index = Splits::from_openlane(&index, &db);
    assert_eq!(
        from_index.scenes("train").unwrap(),
        file.scenes("train").unwrap()
    );
    assert_eq!(
        from_index.scenes("val").unwrap(),
        file.scenes("val").unwrap()
    );
    assert!(from_index.scenes("test").unwrap().is_empty());
}

#[test]
fn drivable_area_holds_the_ego() {
    let db = load();
    let map = MapExpansion::load(&dataroot(), "synth-town").unwrap();
    assert_eq!(map.drivable_area.len(), 3);
    assert_eq!(map.lanes.len(), 10, "4 + 4 + 2 lanes");
    for s in all_scenes(&db) {
        assert_eq!(s.location, "synth-town");
        let ego = s.ego_from_global.inverse().translation.vector;
        let inside = map
            .drivable_area
            .iter()
            .filter(|p| point_in_ring([ego.x, ego.y], &p.exterior))
            .count();
        assert_eq!(inside, 1, "{}", s.sample_token);
        // 15 m to the side of the road centre is not drivable.
        let side = s.ego_from_global.inverse() * Point3::new(0.0, -15.0, 0.0);
        assert!(
            !map.drivable_area
                .iter()
                .any(|p| point_in_ring([side.x, side.y], &p.exterior))
        );
    }
}

fn point_in_ring(p: [f64; 2], ring: &[[f64; 2]]) -> bool {
    let mut inside = false;
    for i in 0..ring.len() {
        let (a, b) = (ring[i], ring[(i + 1) % ring.len()]);
        if (a[1] > p[1]) != (b[1] > p[1])
            && p[0] < a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0])
        {
            inside = !inside;
        }
    }
    inside
}
