//! The OpenLane-V2 frame of a keyframe: its lane centerlines in the
//! frame's own ego coordinates, as subset_B stores them.

use nalgebra::{Isometry3, Point3};
use serde_json::{Value, json};

use super::schema::{Pose, rows3};
use super::world::{self, SceneSpec};

/// Lane centerlines in 20 m segments of 11 points, in the frame's ego frame,
/// kept where they reach the OpenLane-V2 range (|x| <= 50 m, |y| <= 25 m).
pub(super) fn openlane_frame(
    spec: &SceneSpec,
    scene_token: &str,
    segment: &str,
    timestamp: i64,
    global_from_ego: &Isometry3<f64>,
    cameras: &[world::CameraSpec],
    camera_poses: &[Pose],
) -> Value {
    const SEGMENT_M: f64 = 20.0;
    let ego_from_global = global_from_ego.inverse();
    let n_segments = (spec.road.length_m / SEGMENT_M) as usize;
    // (lane, segment index, points)
    let mut lanes: Vec<(usize, usize, Vec<[f64; 3]>)> = Vec::new();
    let offsets = spec.road.lane_offsets();
    for (li, &d) in offsets.iter().enumerate() {
        for si in 0..n_segments {
            let mut pts: Vec<[f64; 3]> = (0..11)
                .map(|j| {
                    let s = SEGMENT_M * (si as f64 + j as f64 / 10.0);
                    let [x, y] = spec.road.point(s, d);
                    let p = ego_from_global * Point3::new(x, y, 0.0);
                    [p.x, p.y, p.z]
                })
                .collect();
            if d > 0.0 {
                pts.reverse(); // oncoming lanes run against s
            }
            if pts.iter().any(|p| p[0].abs() <= 50.0 && p[1].abs() <= 25.0) {
                lanes.push((li, si, pts));
            }
        }
    }
    let n = lanes.len();
    let mut lclc: Vec<Vec<i32>> = vec![vec![0; n]; n];
    for (i, a) in lanes.iter().enumerate() {
        for (j, b) in lanes.iter().enumerate() {
            let forward = offsets[a.0] < 0.0;
            if a.0 == b.0 && ((forward && b.1 == a.1 + 1) || (!forward && b.1 + 1 == a.1)) {
                lclc[i][j] = 1;
            }
        }
    }
    let centerlines: Vec<Value> = lanes
        .iter()
        .map(|(li, si, pts)| json!({"id": (li + 1) * 100 + si, "points": pts, "is_intersection_or_connector": false}))
        .collect();
    let mounts: Vec<_> = cameras
        .iter()
        .zip(camera_poses)
        .map(|(c, pose)| (c, pose.translation, pose.iso.rotation))
        .collect();
    openlane_frame_json(
        spec.split.as_str(),
        segment,
        scene_token,
        timestamp,
        global_from_ego,
        &mounts,
        centerlines,
        lclc,
    )
}

/// An OpenLane-V2 frame file: the cameras (mount as written, intrinsic),
/// the ego pose, and the lane centerlines with their lane-lane topology.
#[allow(clippy::too_many_arguments)]
pub(super) fn openlane_frame_json(
    split: &str,
    segment: &str,
    scene_token: &str,
    timestamp: i64,
    global_from_ego: &Isometry3<f64>,
    cameras: &[(&world::CameraSpec, [f64; 3], nalgebra::UnitQuaternion<f64>)],
    centerlines: Vec<Value>,
    lclc: Vec<Vec<i32>>,
) -> Value {
    let n = centerlines.len();
    let mut sensor = serde_json::Map::new();
    for (c, translation, rotation) in cameras {
        let name = c.channel.name();
        sensor.insert(
            name.to_string(),
            json!({
                "image_path": format!("{split}/{segment}/image/{name}/{timestamp}.jpg"),
                "extrinsic": {"rotation": rows3(&rotation.to_rotation_matrix().into_inner()), "translation": translation},
                "intrinsic": {"K": rows3(&c.intrinsic()), "distortion": [0.0, 0.0, 0.0, 0.0, 0.0]},
            }),
        );
    }
    let t = global_from_ego.translation.vector;
    json!({
        "version": "v2.0", "segment_id": segment,
        "meta_data": {"source": "nuscenes", "source_id": scene_token},
        "timestamp": timestamp.to_string(),
        "sensor": sensor,
        "pose": {"rotation": rows3(&global_from_ego.rotation.to_rotation_matrix().into_inner()), "translation": [t.x, t.y, t.z]},
        "annotation": {
            "lane_centerline": centerlines, "traffic_element": [],
            "topology_lclc": lclc, "topology_lcte": vec![Vec::<i32>::new(); n],
        },
    })
}
