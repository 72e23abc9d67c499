//! The example world (the bundled fixtures and the training world): every
//! scene's keyframes rendered, swept and annotated, written as nuScenes
//! tables, camera JPEGs, LIDAR_TOP sweeps, OpenLane-V2 frames and a map.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3};
use rayon::prelude::*;
use serde_json::{Value, json};

use super::lidar::sweep;
use super::map::write_map;
use super::openlane::openlane_frame;
use super::render::render;
use super::schema::{
    ATTRIBUTES, CATEGORIES, Pose, VISIBILITY, attribute_of, rows3, token, visibility_token,
};
use super::world::{self, CameraSpec, SceneSpec};
use super::{SynthError, SynthSummary};
use crate::geometry::Box3;
use crate::nuscenes::encode_pcd_bin;

pub const VERSION: &str = "v1.0-mini";
pub const LOCATION: &str = "synth-town";
pub(super) const KEYFRAMES: usize = 10;
pub(super) const KEYFRAME_US: i64 = 500_000;
/// Objects further than this from the ego (BEV) are not annotated.
pub(super) const ANNOTATION_RANGE_M: f64 = 60.0;
pub(super) const JPEG_QUALITY: u8 = 65;

pub(super) struct Writer {
    pub(super) root: PathBuf,
    pub(super) files: usize,
}

impl Writer {
    pub(super) fn write(&mut self, rel: &str, bytes: &[u8]) -> Result<(), SynthError> {
        let path = self.root.join(rel);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|source| SynthError::Io {
                path: parent.to_path_buf(),
                source,
            })?;
        }
        std::fs::write(&path, bytes).map_err(|source| SynthError::Io { path, source })?;
        self.files += 1;
        Ok(())
    }

    /// nuScenes-style JSON: one space of indent.
    pub(super) fn json(&mut self, rel: &str, value: &Value) -> Result<(), SynthError> {
        let mut buf = Vec::new();
        let fmt = serde_json::ser::PrettyFormatter::with_indent(b" ");
        let mut ser = serde_json::Serializer::with_formatter(&mut buf, fmt);
        serde::Serialize::serialize(value, &mut ser).map_err(|e| SynthError::Encode {
            path: self.root.join(rel),
            message: e.to_string(),
        })?;
        buf.push(b'\n');
        self.write(rel, &buf)
    }
}

pub(super) const README: &str = "# Example data (generated)\n\n\
This folder is written by `saqa synth --out fixtures` and must not be edited by hand: \
a test regenerates it and compares every byte. It is a small synthetic world in the real \
formats: `nuscenes/` is a nuScenes dataroot (`v1.0-mini` tables, `samples/` camera JPEGs \
and LIDAR_TOP `.pcd.bin` sweeps, `maps/` with a map-expansion JSON, `splits.json`), and \
`openlane/` an OpenLane-V2 subset_B root (`data_dict_subset_B.json` and per-frame \
`info/<timestamp>.json` files with lane centerlines). See `src/synth/` for what the world holds.\n";

/// Per-sample values the scene loop produces for the tables.
pub(super) struct SampleOut {
    sample: Value,
    sample_data: Vec<Value>,
    ego_poses: Vec<Value>,
    annotations: Vec<(usize, Value)>,
    openlane: Value,
    cam_front_timestamp: i64,
    points: usize,
}

/// What [`write_world`] writes.
pub(super) struct WorldPlan {
    pub(super) scenes: Vec<SceneSpec>,
    pub(super) cameras: [CameraSpec; 6],
    pub(super) readme: &'static str,
}

pub(super) fn write_world(
    root: &Path,
    plan: &WorldPlan,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SynthSummary, SynthError> {
    let mut w = Writer {
        root: root.to_path_buf(),
        files: 0,
    };
    let scenes = &plan.scenes;
    let cameras = plan.cameras;
    let mut summary = SynthSummary {
        scenes: scenes.len(),
        ..Default::default()
    };
    let total = scenes.len() * KEYFRAMES;
    let db = format!("nuscenes/{VERSION}");

    let sensor_token = |channel: &str| token(&["sensor", channel]);
    let mut channels: Vec<&str> = cameras.iter().map(|c| c.channel.name()).collect();
    channels.push("LIDAR_TOP");

    let mut t_scene = Vec::new();
    let mut t_log = Vec::new();
    let mut t_sample = Vec::new();
    let mut t_sample_data = Vec::new();
    let mut t_ego_pose = Vec::new();
    let mut t_calibrated = Vec::new();
    let mut t_instance = Vec::new();
    let mut t_annotation = Vec::new();
    let mut openlane_index: BTreeMap<&str, BTreeMap<String, Vec<String>>> = [
        ("train", BTreeMap::new()),
        ("val", BTreeMap::new()),
        ("test", BTreeMap::new()),
    ]
    .into();
    let mut done = 0;

    for (scene_i, spec) in scenes.iter().enumerate() {
        let scene_token = token(&["scene", spec.name.as_str()]);
        let log_token = token(&["log", spec.name.as_str()]);
        let logfile = format!("{}-log", spec.name.as_str());
        t_log.push(json!({
            "token": log_token, "logfile": logfile, "vehicle": "synth-ego",
            "date_captured": "2026-01-01", "location": LOCATION,
        }));

        // Calibration, one record per channel per scene (as nuScenes does per log).
        let ego_from_lidar = Pose::new(&world::ego_from_lidar());
        let camera_poses: Vec<Pose> = cameras
            .iter()
            .map(|c| Pose::new(&c.ego_from_camera()))
            .collect();
        let cs_token = |channel: &str| token(&["calibrated_sensor", spec.name.as_str(), channel]);
        for (c, pose) in cameras.iter().zip(&camera_poses) {
            let k = c.intrinsic();
            t_calibrated.push(json!({
                "token": cs_token(c.channel.name()), "sensor_token": sensor_token(c.channel.name()),
                "translation": pose.translation, "rotation": pose.rotation, "camera_intrinsic": rows3(&k),
            }));
        }
        t_calibrated.push(json!({
            "token": cs_token("LIDAR_TOP"), "sensor_token": sensor_token("LIDAR_TOP"),
            "translation": ego_from_lidar.translation, "rotation": ego_from_lidar.rotation, "camera_intrinsic": [],
        }));

        let timestamps: Vec<i64> = (0..KEYFRAMES as i64)
            .map(|k| spec.start_us + k * KEYFRAME_US + ((k * 7919) % 11 - 5) * 1_000)
            .collect();
        let sample_tokens: Vec<String> = timestamps
            .iter()
            .map(|ts| token(&["sample", spec.name.as_str(), &ts.to_string()]))
            .collect();
        let sd_token = |channel: &str, k: usize| {
            token(&["sample_data", spec.name.as_str(), channel, &k.to_string()])
        };

        // Instances: which keyframes annotate each actor.
        let annotated: Vec<Vec<usize>> = spec
            .actors
            .iter()
            .map(|actor| {
                (0..KEYFRAMES)
                    .filter(|&k| {
                        let t = (timestamps[k] - spec.start_us) as f64 * 1e-6;
                        let ego = spec.global_from_ego(t).translation.vector;
                        let b = actor.box_at(&spec.road, t).center;
                        ((b.x - ego.x).powi(2) + (b.y - ego.y).powi(2)).sqrt() <= ANNOTATION_RANGE_M
                    })
                    .collect()
            })
            .collect();
        let ann_token = |a: usize, k: usize| {
            token(&[
                "sample_annotation",
                spec.name.as_str(),
                &a.to_string(),
                &k.to_string(),
            ])
        };
        let inst_token = |a: usize| token(&["instance", spec.name.as_str(), &a.to_string()]);
        for (a, frames) in annotated.iter().enumerate() {
            if let (Some(&first), Some(&last)) = (frames.first(), frames.last()) {
                t_instance.push(json!({
                    "token": inst_token(a), "category_token": token(&["category", spec.actors[a].kind.category]),
                    "nbr_annotations": frames.len(),
                    "first_annotation_token": ann_token(a, first), "last_annotation_token": ann_token(a, last),
                }));
            }
        }

        let segment = format!(
            "{}{:03}",
            if spec.split.as_str() == "val" {
                "91"
            } else {
                "90"
            },
            scene_i + 1
        );
        let mut outs = Vec::with_capacity(KEYFRAMES);
        for k in 0..KEYFRAMES {
            let ts = timestamps[k];
            let t_s = (ts - spec.start_us) as f64 * 1e-6;
            let link =
                |k2: Option<usize>, f: &dyn Fn(usize) -> String| k2.map(f).unwrap_or_default();
            let prev = k.checked_sub(1);
            let next = (k + 1 < KEYFRAMES).then_some(k + 1);

            // Ego poses: the lidar's at the sample time, each camera's at its own.
            let lidar_pose = Pose::new(&spec.global_from_ego(t_s));
            let mut sample_data = Vec::new();
            let mut ego_poses = Vec::new();
            let lidar_file = format!("samples/LIDAR_TOP/{logfile}__LIDAR_TOP__{ts}.pcd.bin");
            let lidar_sd = sd_token("LIDAR_TOP", k);
            ego_poses.push(json!({"token": lidar_sd, "timestamp": ts, "translation": lidar_pose.translation, "rotation": lidar_pose.rotation}));
            sample_data.push(json!({
                "token": lidar_sd, "sample_token": sample_tokens[k], "ego_pose_token": lidar_sd,
                "calibrated_sensor_token": cs_token("LIDAR_TOP"), "timestamp": ts, "fileformat": "pcd",
                "is_key_frame": true, "height": 0, "width": 0, "filename": lidar_file,
                "prev": link(prev, &|j| sd_token("LIDAR_TOP", j)), "next": link(next, &|j| sd_token("LIDAR_TOP", j)),
            }));
            let mut camera_frames = Vec::new();
            for (c, mount) in cameras.iter().zip(&camera_poses) {
                let cts = ts + c.offset_us;
                let pose = Pose::new(&spec.global_from_ego((cts - spec.start_us) as f64 * 1e-6));
                let name = c.channel.name();
                let tok = sd_token(name, k);
                let file = format!("samples/{name}/{logfile}__{name}__{cts}.jpg");
                ego_poses.push(json!({"token": tok, "timestamp": cts, "translation": pose.translation, "rotation": pose.rotation}));
                sample_data.push(json!({
                    "token": tok, "sample_token": sample_tokens[k], "ego_pose_token": tok,
                    "calibrated_sensor_token": cs_token(name), "timestamp": cts, "fileformat": "jpg",
                    "is_key_frame": true, "height": c.height, "width": c.width, "filename": file,
                    "prev": link(prev, &|j| sd_token(name, j)), "next": link(next, &|j| sd_token(name, j)),
                }));
                camera_frames.push((c, file, cts, pose.iso * mount.iso, pose.iso));
            }

            // Boxes as written, and as the reader rebuilds them.
            let boxes: Vec<(Box3, Pose)> = spec
                .actors
                .iter()
                .map(|actor| {
                    let b = actor.box_at(&spec.road, t_s);
                    let pose =
                        Pose::new(&Isometry3::from_parts(b.center.coords.into(), b.rotation));
                    let rebuilt = Box3 {
                        center: Point3::from(pose.iso.translation.vector),
                        ..b
                    };
                    (
                        Box3 {
                            rotation: pose.iso.rotation,
                            ..rebuilt
                        },
                        pose,
                    )
                })
                .collect();

            // Cameras: render in parallel, then encode.
            let render_boxes: Vec<(Box3, [u8; 3])> = boxes
                .iter()
                .zip(&spec.actors)
                .map(|((b, _), a)| (*b, a.kind.rgb))
                .collect();
            let rendered = camera_frames
                .par_iter()
                .map(|(c, file, _, global_from_camera, _)| {
                    let img = render(
                        &spec.road,
                        global_from_camera,
                        &c.intrinsic(),
                        c.width,
                        c.height,
                        &render_boxes,
                    );
                    let jpeg =
                        crate::render::encode_jpeg_rgb(&img.rgb, c.width, c.height, JPEG_QUALITY)
                            .map_err(|message| SynthError::Encode {
                            path: root.join(file),
                            message,
                        })?;
                    Ok((jpeg, img.coverage))
                })
                .collect::<Result<Vec<_>, SynthError>>()?;
            let mut coverage = vec![(0u64, 0u64); spec.actors.len()];
            for ((file_jpeg, cov), (_, file, ..)) in rendered.iter().zip(&camera_frames) {
                w.write(&format!("nuscenes/{file}"), file_jpeg)?;
                for (acc, c) in coverage.iter_mut().zip(cov) {
                    acc.0 += c.0;
                    acc.1 += c.1;
                }
            }
            summary.images += rendered.len();

            // Lidar.
            let global_from_lidar = lidar_pose.iso * ego_from_lidar.iso;
            let lidar_boxes: Vec<(Box3, f32)> = boxes
                .iter()
                .zip(&spec.actors)
                .map(|((b, _), a)| (*b, a.kind.intensity))
                .collect();
            let points = sweep(&spec.road, &global_from_lidar, &lidar_boxes);
            w.write(&format!("nuscenes/{lidar_file}"), &encode_pcd_bin(&points))?;
            summary.sweeps += 1;
            let points_f64: Vec<[f64; 3]> = points
                .iter()
                .map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])
                .collect();

            // Annotations, counted the way the reader will check them.
            let ego_from_global = lidar_pose.iso.inverse();
            let lidar_from_ego = ego_from_lidar.iso.inverse();
            let mut annotations = Vec::new();
            for (a, actor) in spec.actors.iter().enumerate() {
                let frames = &annotated[a];
                let Some(pos) = frames.iter().position(|&f| f == k) else {
                    continue;
                };
                let (b, pose) = &boxes[a];
                let test = b
                    .transformed(&ego_from_global)
                    .transformed(&lidar_from_ego)
                    .point_test();
                let n = points_f64.iter().filter(|p| test.contains(**p)).count();
                let [wdt, len, hgt] = actor.kind.size_wlh;
                let attrs: Vec<String> = attribute_of(actor)
                    .map(|n| token(&["attribute", n]))
                    .into_iter()
                    .collect();
                annotations.push((
                    a,
                    json!({
                        "token": ann_token(a, k), "sample_token": sample_tokens[k], "instance_token": inst_token(a),
                        "visibility_token": visibility_token(coverage[a].0, coverage[a].1),
                        "attribute_tokens": attrs, "translation": pose.translation, "size": [wdt, len, hgt],
                        "rotation": pose.rotation,
                        "prev": pos.checked_sub(1).map(|p| ann_token(a, frames[p])).unwrap_or_default(),
                        "next": frames.get(pos + 1).map(|&f| ann_token(a, f)).unwrap_or_default(),
                        "num_lidar_pts": n, "num_radar_pts": 0,
                    }),
                ));
            }

            // OpenLane-V2 frame at the CAM_FRONT timestamp, in its ego frame.
            let (front, _, front_ts, _, front_pose) = &camera_frames[0];
            debug_assert_eq!(front.channel, crate::scene::CameraChannel::Front);
            let openlane = openlane_frame(
                spec,
                &scene_token,
                &segment,
                *front_ts,
                front_pose,
                &cameras,
                &camera_poses,
            );

            outs.push(SampleOut {
                sample: json!({
                    "token": sample_tokens[k], "timestamp": ts, "scene_token": scene_token,
                    "prev": link(prev, &|j| sample_tokens[j].clone()), "next": link(next, &|j| sample_tokens[j].clone()),
                }),
                sample_data,
                ego_poses,
                annotations,
                openlane,
                cam_front_timestamp: *front_ts,
                points: points.len(),
            });
            done += 1;
            progress(done, total);
        }

        t_scene.push(json!({
            "token": scene_token, "log_token": log_token, "nbr_samples": KEYFRAMES,
            "first_sample_token": sample_tokens[0], "last_sample_token": sample_tokens[KEYFRAMES - 1],
            "name": spec.name.as_str(), "description": spec.description.as_str(),
        }));
        let split_dir = spec.split.as_str();
        let mut frame_names = Vec::new();
        for o in outs {
            t_sample.push(o.sample);
            t_sample_data.extend(o.sample_data);
            t_ego_pose.extend(o.ego_poses);
            summary.annotations += o.annotations.len();
            t_annotation.extend(o.annotations.into_iter().map(|(_, v)| v));
            summary.lidar_points += o.points;
            let name = format!("{}.json", o.cam_front_timestamp);
            // OpenLane-V2 frames are compact JSON.
            let bytes = serde_json::to_vec(&o.openlane).unwrap_or_default();
            w.write(
                &format!("openlane/{split_dir}/{segment}/info/{name}"),
                &bytes,
            )?;
            summary.openlane_frames += 1;
            frame_names.push(name);
        }
        openlane_index
            .get_mut(split_dir)
            .map(|m| m.insert(segment.clone(), frame_names));
        summary.samples += KEYFRAMES;
    }

    let map_token = token(&["map", LOCATION]);
    let log_tokens: Vec<&Value> = t_log.iter().map(|l| &l["token"]).collect();
    w.json(
        &format!("{db}/map.json"),
        &json!([{
            "token": map_token, "log_tokens": log_tokens, "category": "semantic_prior",
            "filename": format!("maps/{map_token}.png"),
        }]),
    )?;
    w.json(&format!("{db}/scene.json"), &Value::Array(t_scene))?;
    w.json(&format!("{db}/log.json"), &Value::Array(t_log))?;
    w.json(&format!("{db}/sample.json"), &Value::Array(t_sample))?;
    w.json(
        &format!("{db}/sample_data.json"),
        &Value::Array(t_sample_data),
    )?;
    w.json(&format!("{db}/ego_pose.json"), &Value::Array(t_ego_pose))?;
    w.json(
        &format!("{db}/calibrated_sensor.json"),
        &Value::Array(t_calibrated),
    )?;
    w.json(&format!("{db}/instance.json"), &Value::Array(t_instance))?;
    w.json(
        &format!("{db}/sample_annotation.json"),
        &Value::Array(t_annotation),
    )?;
    let sensors: Vec<Value> = channels
        .iter()
        .map(|c| json!({"token": sensor_token(c), "channel": c, "modality": if *c == "LIDAR_TOP" { "lidar" } else { "camera" }}))
        .collect();
    w.json(&format!("{db}/sensor.json"), &Value::Array(sensors))?;
    let categories: Vec<Value> = CATEGORIES
        .iter()
        .map(|(n, d)| json!({"token": token(&["category", n]), "name": n, "description": d}))
        .collect();
    w.json(&format!("{db}/category.json"), &Value::Array(categories))?;
    let attributes: Vec<Value> = ATTRIBUTES
        .iter()
        .map(|(n, d)| json!({"token": token(&["attribute", n]), "name": n, "description": d}))
        .collect();
    w.json(&format!("{db}/attribute.json"), &Value::Array(attributes))?;
    let visibility: Vec<Value> = VISIBILITY
        .iter()
        .map(|(t, l, d)| json!({"token": t, "level": l, "description": d}))
        .collect();
    w.json(&format!("{db}/visibility.json"), &Value::Array(visibility))?;

    let mut splits: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for s in scenes {
        splits
            .entry(s.split.as_str())
            .or_default()
            .push(s.name.as_str());
    }
    w.json("nuscenes/splits.json", &json!(splits))?;
    w.json("openlane/data_dict_subset_B.json", &json!(openlane_index))?;
    write_map(&mut w, scenes, &map_token)?;
    w.write("README.md", plan.readme.as_bytes())?;
    summary.files = w.files;
    Ok(summary)
}
