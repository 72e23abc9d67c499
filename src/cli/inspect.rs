//! `saqa inspect`: the scene model of one keyframe as JSON on stdout.
//!
//! The shape is a contract other tools read:
//! `{"sample_token", "scene", "timestamp", "location", "objects": [{"annotation_token",
//! "instance_token", "class", "category", "center", "size_lwh", "yaw_deg", "velocity",
//! "num_lidar_pts", "visibility", "boxes_2d": {"CAM_X": [x1, y1, x2, y2]}}], "cameras": [{"channel",
//! "image_path", "width", "height", "timestamp", "intrinsic", "camera_from_ego": {"translation",
//! "rotation_wxyz"}}], "ego_future": [{"dt_s", "position": [x, y, z], "yaw_deg"}], "lidar_points" (null when the sweep file is absent),
//! "lanes" (only with --openlane)}`, all in the sample's ego frame, objects sorted by
//! annotation token.

use std::path::PathBuf;

use anyhow::Context;
use serde_json::{Value, json};

use super::dataset::DatasetArgs;
use crate::nuscenes::{NuScenes, SceneOptions};
use crate::openlane::SubsetIndex;
use crate::scene::Scene;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    dataset: DatasetArgs,
    /// Sample token. Default: the first keyframe (by scene name, then time).
    #[arg(long)]
    sample: Option<String>,
    /// OpenLane-V2 subset_B root (with data_dict_subset_B.json): adds the
    /// sample's lane centerlines.
    #[arg(long)]
    openlane: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let ds = args.dataset.resolve()?;
    let db = NuScenes::load(&ds.dataroot, &ds.version)
        .with_context(|| format!("loading {}/{}", ds.dataroot.display(), ds.version))?;
    let report = &db.report;
    if report.total_dangling_links() > 0 {
        eprintln!(
            "note: {} prev/next/first/last links point outside the tables and were treated as absent: {}",
            report.total_dangling_links(),
            report
                .dangling_links
                .iter()
                .map(|((t, f), n)| format!("{t}.{f} x{n}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let token = match args.sample {
        Some(t) => t,
        None => {
            let first = db
                .sample_tokens_sorted()
                .into_iter()
                .next()
                .context("the database has no samples")?;
            eprintln!("inspecting the first sample, {first} (pass --sample TOKEN for another)");
            first
        }
    };
    // Tables-only worlds (`saqa synth --preset trainval`) have no sweep files:
    // inspect them without points, and say so.
    let mut scene = db.build_scene(&token, SceneOptions { load_points: false })?;
    if scene.lidar.path.is_file() {
        scene.lidar.points = Some(crate::nuscenes::sweep_points_in_ego(&scene.lidar)?);
    } else {
        eprintln!(
            "note: {} is not there: lidar_points is null",
            scene.lidar.path.display()
        );
    }
    let mut out = scene_json(&scene);
    if let Some(root) = &args.openlane {
        let index = SubsetIndex::load(root)?;
        let front = scene
            .camera(crate::scene::CameraChannel::Front)
            .context("the sample has no CAM_FRONT, which OpenLane-V2 frames are matched by")?;
        let lanes = index.lanes_for(
            &scene.scene_token,
            front.timestamp_us,
            &scene.ego_from_global,
        )?;
        match lanes {
            Some(l) => scene.lanes = l,
            None => eprintln!("note: OpenLane-V2 index has no frame for this sample"),
        }
        out["lanes"] = scene
            .lanes
            .iter()
            .map(|l| {
                json!({
                    "id": l.id,
                    "is_intersection_or_connector": l.is_intersection_or_connector,
                    "points": l.points_in_ego.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>(),
                })
            })
            .collect();
    }
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

fn scene_json(scene: &Scene) -> Value {
    let objects: Vec<Value> = scene
        .objects
        .iter()
        .map(|o| {
            let b = &o.box_in_ego;
            let boxes: serde_json::Map<String, Value> = o
                .boxes_2d
                .iter()
                .map(|(c, r)| (c.name().to_string(), json!(r.to_array())))
                .collect();
            json!({
                "annotation_token": o.annotation.as_str(),
                "instance_token": o.instance.0,
                "class": o.class.map(|c| c.name()),
                "category": o.category,
                "center": [b.center.x, b.center.y, b.center.z],
                "size_lwh": b.size_lwh,
                "yaw_deg": b.yaw_rad().to_degrees(),
                "velocity": o.velocity_in_ego_mps,
                "num_lidar_pts": o.num_lidar_pts,
                "visibility": o.visibility.map(|v| v.level()),
                "boxes_2d": boxes,
            })
        })
        .collect();
    let cameras: Vec<Value> = scene
        .cameras
        .iter()
        .map(|c| {
            let k = &c.pinhole.intrinsic;
            let t = c.camera_from_ego.translation.vector;
            let q = c.camera_from_ego.rotation.quaternion();
            json!({
                "channel": c.channel.name(),
                "image_path": c.image_path,
                "width": c.pinhole.width_px,
                "height": c.pinhole.height_px,
                "timestamp": c.timestamp_us,
                "intrinsic": (0..3).map(|r| (0..3).map(|col| k[(r, col)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
                "camera_from_ego": {"translation": [t.x, t.y, t.z], "rotation_wxyz": [q.w, q.i, q.j, q.k]},
            })
        })
        .collect();
    let ego_future: Vec<Value> = scene
        .ego_future
        .iter()
        .map(|w| {
            json!({
                "dt_s": w.dt_us as f64 * 1e-6,
                "position": [w.position_m.x, w.position_m.y, w.position_m.z],
                "yaw_deg": w.yaw_rad.to_degrees(),
            })
        })
        .collect();
    json!({
        "sample_token": scene.sample_token,
        "scene": scene.scene_name,
        "timestamp": scene.timestamp_us,
        "location": scene.location,
        "objects": objects,
        "cameras": cameras,
        "ego_future": ego_future,
        "lidar_points": scene.lidar.points.as_ref().map(Vec::len),
    })
}
