//! The example world (the bundled fixtures and the training world): every
//! scene's keyframes rendered, swept and annotated, written as nuScenes
//! tables, camera JPEGs, LIDAR_TOP sweeps, OpenLane-V2 frames and a map.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Point3};
use rayon::prelude::*;
use serde_json::{Value, json};

use super::lidar::sweep;
use super::map::write_map;
use super::openlane::openlane_frames;
use super::render::render;
use super::schema::{
    ATTRIBUTES, CATEGORIES, Pose, VISIBILITY, attribute_of, rows3, token, visibility_token,
};
use super::world::{self, CameraSpec, SceneSpec};
use super::writer::Writer;
use super::{SynthError, SynthSummary};
use saqa::geometry::Box3;
use saqa::nuscenes::encode_pcd_bin;

pub const VERSION: &str = "v1.0-mini";
pub const LOCATION: &str = "synth-town";
pub(super) const KEYFRAMES: usize = 10;
pub(super) const KEYFRAME_US: i64 = 500_000;
/// Objects further than this from the ego (BEV) are not annotated.
pub(super) const ANNOTATION_RANGE_M: f64 = 60.0;
pub(super) const JPEG_QUALITY: u8 = 65;

pub(super) const README: &str = "# Example data (generated)\n\n\
This folder is written by `saqa synth --out fixtures` and must not be edited by hand: \
a test regenerates it and compares every byte. It is a small synthetic world in the real \
formats: `nuscenes/` is a nuScenes dataroot (`v1.0-mini` tables, `samples/` camera JPEGs \
and LIDAR_TOP `.pcd.bin` sweeps, `maps/` with a map-expansion JSON, `splits.json`), and \
`openlane/` an OpenLane-V2 subset_B root (`data_dict_subset_B.json` and per-frame \
`info/<timestamp>.json` files with lane centerlines, and the same frames in the lane-segment \
form, `info/<timestamp>-ls.json`, with lane lines and road boundaries). See `crates/saqa-synth/src/` for what the world holds.\n";

/// Per-sample values the scene loop produces for the tables.
pub(super) struct SampleOut {
    sample: Value,
    sample_data: Vec<Value>,
    ego_poses: Vec<Value>,
    annotations: Vec<(usize, Value)>,
    openlane: Value,
    /// The same frame in the lane-segment form (`-ls.json`).
    openlane_ls: Value,
    cam_front_timestamp: i64,
    points: usize,
}

/// What [`write_world`] writes.
pub(super) struct WorldPlan {
    pub(super) scenes: Vec<SceneSpec>,
    pub(super) cameras: [CameraSpec; 6],
    pub(super) readme: &'static str,
}

/// The tables of the world, filled scene by scene in file order.
#[derive(Default)]
struct Tables {
    scene: Vec<Value>,
    log: Vec<Value>,
    sample: Vec<Value>,
    sample_data: Vec<Value>,
    ego_pose: Vec<Value>,
    calibrated_sensor: Vec<Value>,
    instance: Vec<Value>,
    sample_annotation: Vec<Value>,
}

fn sensor_token(channel: &str) -> String {
    token(&["sensor", channel])
}

/// One scene's names and times: every token of its records is made from these.
struct SceneNames<'a> {
    spec: &'a SceneSpec,
    scene: String,
    log: String,
    logfile: String,
    /// Keyframe timestamps, microseconds.
    timestamps: Vec<i64>,
    samples: Vec<String>,
}

impl<'a> SceneNames<'a> {
    fn new(spec: &'a SceneSpec) -> Self {
        let name = spec.name.as_str();
        let timestamps: Vec<i64> = (0..KEYFRAMES as i64)
            .map(|k| spec.start_us + k * KEYFRAME_US + ((k * 7919) % 11 - 5) * 1_000)
            .collect();
        SceneNames {
            spec,
            scene: token(&["scene", name]),
            log: token(&["log", name]),
            logfile: format!("{name}-log"),
            samples: timestamps
                .iter()
                .map(|ts| token(&["sample", name, &ts.to_string()]))
                .collect(),
            timestamps,
        }
    }
    fn calibrated_sensor(&self, channel: &str) -> String {
        token(&["calibrated_sensor", self.spec.name.as_str(), channel])
    }
    fn sample_data(&self, channel: &str, k: usize) -> String {
        token(&[
            "sample_data",
            self.spec.name.as_str(),
            channel,
            &k.to_string(),
        ])
    }
    fn annotation(&self, a: usize, k: usize) -> String {
        token(&[
            "sample_annotation",
            self.spec.name.as_str(),
            &a.to_string(),
            &k.to_string(),
        ])
    }
    fn instance(&self, a: usize) -> String {
        token(&["instance", self.spec.name.as_str(), &a.to_string()])
    }
    /// Seconds since the scene's start at keyframe `k`.
    fn seconds(&self, k: usize) -> f64 {
        (self.timestamps[k] - self.spec.start_us) as f64 * 1e-6
    }
}

/// What the keyframes of one scene share.
struct SceneContext<'a> {
    names: SceneNames<'a>,
    cameras: &'a [CameraSpec; 6],
    camera_poses: Vec<Pose>,
    ego_from_lidar: Pose,
    /// Per actor, the keyframes that annotate it.
    annotated: Vec<Vec<usize>>,
    /// The OpenLane-V2 segment id.
    segment: String,
}

/// Calibration, one record per channel per scene (as nuScenes does per log).
fn calibration_records(ctx: &SceneContext) -> Vec<Value> {
    let names = &ctx.names;
    let mut out = Vec::new();
    for (c, pose) in ctx.cameras.iter().zip(&ctx.camera_poses) {
        let k = c.intrinsic();
        out.push(json!({
            "token": names.calibrated_sensor(c.channel.name()), "sensor_token": sensor_token(c.channel.name()),
            "translation": pose.translation, "rotation": pose.rotation, "camera_intrinsic": rows3(&k),
        }));
    }
    out.push(json!({
        "token": names.calibrated_sensor("LIDAR_TOP"), "sensor_token": sensor_token("LIDAR_TOP"),
        "translation": ctx.ego_from_lidar.translation, "rotation": ctx.ego_from_lidar.rotation, "camera_intrinsic": [],
    }));
    out
}

/// Per actor, the keyframes that annotate it: those where it is within
/// [`ANNOTATION_RANGE_M`] of the ego.
fn annotated_keyframes(names: &SceneNames) -> Vec<Vec<usize>> {
    let spec = names.spec;
    spec.actors
        .iter()
        .map(|actor| {
            (0..KEYFRAMES)
                .filter(|&k| {
                    let t = names.seconds(k);
                    let ego = spec.global_from_ego(t).translation.vector;
                    let b = actor.box_at(&spec.road, t).center;
                    ((b.x - ego.x).powi(2) + (b.y - ego.y).powi(2)).sqrt() <= ANNOTATION_RANGE_M
                })
                .collect()
        })
        .collect()
}

/// One instance record per annotated actor.
fn instance_records(ctx: &SceneContext) -> Vec<Value> {
    let names = &ctx.names;
    let mut out = Vec::new();
    for (a, frames) in ctx.annotated.iter().enumerate() {
        if let (Some(&first), Some(&last)) = (frames.first(), frames.last()) {
            out.push(json!({
                "token": names.instance(a), "category_token": token(&["category", names.spec.actors[a].kind.category]),
                "nbr_annotations": frames.len(),
                "first_annotation_token": names.annotation(a, first), "last_annotation_token": names.annotation(a, last),
            }));
        }
    }
    out
}

/// A camera capture of a keyframe: the camera, its file, its timestamp, and
/// the global-from-camera and global-from-ego transforms at that time.
type CameraFrame<'a> = (&'a CameraSpec, String, i64, Isometry3<f64>, Isometry3<f64>);

/// The sensor records of keyframe `k`: ego poses (the lidar's at the sample
/// time, each camera's at its own) and sample_data, LIDAR_TOP first.
struct SensorRecords<'a> {
    sample_data: Vec<Value>,
    ego_poses: Vec<Value>,
    lidar_pose: Pose,
    lidar_file: String,
    cameras: Vec<CameraFrame<'a>>,
}

fn link(k: Option<usize>, f: &dyn Fn(usize) -> String) -> String {
    k.map(f).unwrap_or_default()
}

fn sensor_records<'a>(ctx: &'a SceneContext, k: usize) -> SensorRecords<'a> {
    let names = &ctx.names;
    let spec = names.spec;
    let ts = names.timestamps[k];
    let prev = k.checked_sub(1);
    let next = (k + 1 < KEYFRAMES).then_some(k + 1);
    let lidar_pose = Pose::new(&spec.global_from_ego(names.seconds(k)));
    let mut sample_data = Vec::new();
    let mut ego_poses = Vec::new();
    let logfile = &names.logfile;
    let lidar_file = format!("samples/LIDAR_TOP/{logfile}__LIDAR_TOP__{ts}.pcd.bin");
    let lidar_sd = names.sample_data("LIDAR_TOP", k);
    ego_poses.push(json!({"token": lidar_sd, "timestamp": ts, "translation": lidar_pose.translation, "rotation": lidar_pose.rotation}));
    sample_data.push(json!({
        "token": lidar_sd, "sample_token": names.samples[k], "ego_pose_token": lidar_sd,
        "calibrated_sensor_token": names.calibrated_sensor("LIDAR_TOP"), "timestamp": ts, "fileformat": "pcd",
        "is_key_frame": true, "height": 0, "width": 0, "filename": lidar_file,
        "prev": link(prev, &|j| names.sample_data("LIDAR_TOP", j)), "next": link(next, &|j| names.sample_data("LIDAR_TOP", j)),
    }));
    let mut cameras = Vec::new();
    for (c, mount) in ctx.cameras.iter().zip(&ctx.camera_poses) {
        let cts = ts + c.offset_us;
        let pose = Pose::new(&spec.global_from_ego((cts - spec.start_us) as f64 * 1e-6));
        let name = c.channel.name();
        let tok = names.sample_data(name, k);
        let file = format!("samples/{name}/{logfile}__{name}__{cts}.jpg");
        ego_poses.push(json!({"token": tok, "timestamp": cts, "translation": pose.translation, "rotation": pose.rotation}));
        sample_data.push(json!({
            "token": tok, "sample_token": names.samples[k], "ego_pose_token": tok,
            "calibrated_sensor_token": names.calibrated_sensor(name), "timestamp": cts, "fileformat": "jpg",
            "is_key_frame": true, "height": c.height, "width": c.width, "filename": file,
            "prev": link(prev, &|j| names.sample_data(name, j)), "next": link(next, &|j| names.sample_data(name, j)),
        }));
        cameras.push((c, file, cts, pose.iso * mount.iso, pose.iso));
    }
    SensorRecords {
        sample_data,
        ego_poses,
        lidar_pose,
        lidar_file,
        cameras,
    }
}

/// Every actor's box at `t_s`: as written, and as the reader rebuilds it.
fn boxes_at(spec: &SceneSpec, t_s: f64) -> Vec<(Box3, Pose)> {
    spec.actors
        .iter()
        .map(|actor| {
            let b = actor.box_at(&spec.road, t_s);
            let pose = Pose::new(&Isometry3::from_parts(b.center.coords.into(), b.rotation));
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
        .collect()
}

/// Render the cameras in parallel, encode and write them; per actor, its
/// (in front, visible) pixel counts over the six images.
fn write_cameras(
    w: &mut Writer,
    spec: &SceneSpec,
    cameras: &[CameraFrame],
    boxes: &[(Box3, Pose)],
) -> Result<Vec<(u64, u64)>, SynthError> {
    let render_boxes: Vec<(Box3, [u8; 3])> = boxes
        .iter()
        .zip(&spec.actors)
        .map(|((b, _), a)| (*b, a.kind.rgb))
        .collect();
    let root = w.root.clone();
    let rendered = cameras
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
            let jpeg = saqa::render::encode_jpeg_rgb(&img.rgb, c.width, c.height, JPEG_QUALITY)
                .map_err(|message| SynthError::Encode {
                    path: root.join(file),
                    message,
                })?;
            Ok((jpeg, img.coverage))
        })
        .collect::<Result<Vec<_>, SynthError>>()?;
    let mut coverage = vec![(0u64, 0u64); spec.actors.len()];
    for ((jpeg, cov), (_, file, ..)) in rendered.iter().zip(cameras) {
        w.write(&format!("nuscenes/{file}"), jpeg)?;
        for (acc, c) in coverage.iter_mut().zip(cov) {
            acc.0 += c.0;
            acc.1 += c.1;
        }
    }
    Ok(coverage)
}

/// The keyframe's annotations, their `num_lidar_pts` counted in the sweep
/// the way the reader will check them.
fn annotation_records(
    ctx: &SceneContext,
    k: usize,
    boxes: &[(Box3, Pose)],
    points: &[[f64; 3]],
    coverage: &[(u64, u64)],
    lidar_pose: &Pose,
) -> Vec<(usize, Value)> {
    let names = &ctx.names;
    let ego_from_global = lidar_pose.iso.inverse();
    let lidar_from_ego = ctx.ego_from_lidar.iso.inverse();
    let mut annotations = Vec::new();
    for (a, actor) in names.spec.actors.iter().enumerate() {
        let frames = &ctx.annotated[a];
        let Some(pos) = frames.iter().position(|&f| f == k) else {
            continue;
        };
        let (b, pose) = &boxes[a];
        let test = b
            .transformed(&ego_from_global)
            .transformed(&lidar_from_ego)
            .point_test();
        let n = points.iter().filter(|p| test.contains(**p)).count();
        let [wdt, len, hgt] = actor.kind.size_wlh;
        let attrs: Vec<String> = attribute_of(actor)
            .map(|n| token(&["attribute", n]))
            .into_iter()
            .collect();
        annotations.push((
            a,
            json!({
                "token": names.annotation(a, k), "sample_token": names.samples[k], "instance_token": names.instance(a),
                "visibility_token": visibility_token(coverage[a].0, coverage[a].1),
                "attribute_tokens": attrs, "translation": pose.translation, "size": [wdt, len, hgt],
                "rotation": pose.rotation,
                "prev": pos.checked_sub(1).map(|p| names.annotation(a, frames[p])).unwrap_or_default(),
                "next": frames.get(pos + 1).map(|&f| names.annotation(a, f)).unwrap_or_default(),
                "num_lidar_pts": n, "num_radar_pts": 0,
            }),
        ));
    }
    annotations
}

/// Keyframe `k` of a scene: its images and sweep written, its records made.
fn keyframe(
    w: &mut Writer,
    ctx: &SceneContext,
    k: usize,
    summary: &mut SynthSummary,
) -> Result<SampleOut, SynthError> {
    let names = &ctx.names;
    let spec = names.spec;
    let sensors = sensor_records(ctx, k);
    let boxes = boxes_at(spec, names.seconds(k));
    let coverage = write_cameras(w, spec, &sensors.cameras, &boxes)?;
    summary.images += sensors.cameras.len();

    // Lidar.
    let global_from_lidar = sensors.lidar_pose.iso * ctx.ego_from_lidar.iso;
    let lidar_boxes: Vec<(Box3, f32)> = boxes
        .iter()
        .zip(&spec.actors)
        .map(|((b, _), a)| (*b, a.kind.intensity))
        .collect();
    let points = sweep(&spec.road, &global_from_lidar, &lidar_boxes);
    w.write(
        &format!("nuscenes/{}", sensors.lidar_file),
        &encode_pcd_bin(&points),
    )?;
    summary.sweeps += 1;
    let points_f64: Vec<[f64; 3]> = points
        .iter()
        .map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])
        .collect();
    let annotations =
        annotation_records(ctx, k, &boxes, &points_f64, &coverage, &sensors.lidar_pose);

    // OpenLane-V2 frame at the CAM_FRONT timestamp, in its ego frame.
    let (front, _, front_ts, _, front_pose) = &sensors.cameras[0];
    debug_assert_eq!(front.channel, saqa::scene::CameraChannel::Front);
    let (openlane, openlane_ls) = openlane_frames(
        spec,
        &names.scene,
        &ctx.segment,
        *front_ts,
        front_pose,
        ctx.cameras,
        &ctx.camera_poses,
    );
    let prev = k.checked_sub(1);
    let next = (k + 1 < KEYFRAMES).then_some(k + 1);
    Ok(SampleOut {
        sample: json!({
            "token": names.samples[k], "timestamp": names.timestamps[k], "scene_token": names.scene,
            "prev": link(prev, &|j| names.samples[j].clone()), "next": link(next, &|j| names.samples[j].clone()),
        }),
        sample_data: sensors.sample_data,
        ego_poses: sensors.ego_poses,
        annotations,
        openlane,
        openlane_ls,
        cam_front_timestamp: *front_ts,
        points: points.len(),
    })
}

/// The tables that do not depend on the scenes: sensors, categories,
/// attributes and visibility levels.
fn write_fixed_tables(w: &mut Writer, db: &str, channels: &[&str]) -> Result<(), SynthError> {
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
    w.json(&format!("{db}/visibility.json"), &Value::Array(visibility))
}

/// The tables filled by the scenes, and the map record naming their logs.
fn write_scene_tables(
    w: &mut Writer,
    db: &str,
    t: Tables,
    map_token: &str,
) -> Result<(), SynthError> {
    let log_tokens: Vec<&Value> = t.log.iter().map(|l| &l["token"]).collect();
    w.json(
        &format!("{db}/map.json"),
        &json!([{
            "token": map_token, "log_tokens": log_tokens, "category": "semantic_prior",
            "filename": format!("maps/{map_token}.png"),
        }]),
    )?;
    for (name, records) in [
        ("scene", t.scene),
        ("log", t.log),
        ("sample", t.sample),
        ("sample_data", t.sample_data),
        ("ego_pose", t.ego_pose),
        ("calibrated_sensor", t.calibrated_sensor),
        ("instance", t.instance),
        ("sample_annotation", t.sample_annotation),
    ] {
        w.json(&format!("{db}/{name}.json"), &Value::Array(records))?;
    }
    Ok(())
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
    let cameras = &plan.cameras;
    let mut summary = SynthSummary {
        scenes: scenes.len(),
        ..Default::default()
    };
    let total = scenes.len() * KEYFRAMES;
    let db = format!("nuscenes/{VERSION}");
    let mut channels: Vec<&str> = cameras.iter().map(|c| c.channel.name()).collect();
    channels.push("LIDAR_TOP");

    let mut t = Tables::default();
    let mut openlane_index: BTreeMap<&str, BTreeMap<String, Vec<String>>> = [
        ("train", BTreeMap::new()),
        ("val", BTreeMap::new()),
        ("test", BTreeMap::new()),
    ]
    .into();
    let mut done = 0;

    for (scene_i, spec) in scenes.iter().enumerate() {
        let names = SceneNames::new(spec);
        t.log.push(json!({
            "token": names.log, "logfile": names.logfile, "vehicle": "synth-ego",
            "date_captured": "2026-01-01", "location": LOCATION,
        }));
        let annotated = annotated_keyframes(&names);
        let ctx = SceneContext {
            camera_poses: cameras
                .iter()
                .map(|c| Pose::new(&c.ego_from_camera()))
                .collect(),
            ego_from_lidar: Pose::new(&world::ego_from_lidar()),
            annotated,
            segment: format!(
                "{}{:03}",
                if spec.split.as_str() == "val" {
                    "91"
                } else {
                    "90"
                },
                scene_i + 1
            ),
            cameras,
            names,
        };
        t.calibrated_sensor.extend(calibration_records(&ctx));
        t.instance.extend(instance_records(&ctx));

        let mut outs = Vec::with_capacity(KEYFRAMES);
        for k in 0..KEYFRAMES {
            outs.push(keyframe(&mut w, &ctx, k, &mut summary)?);
            done += 1;
            progress(done, total);
        }

        let names = &ctx.names;
        t.scene.push(json!({
            "token": names.scene, "log_token": names.log, "nbr_samples": KEYFRAMES,
            "first_sample_token": names.samples[0], "last_sample_token": names.samples[KEYFRAMES - 1],
            "name": spec.name.as_str(), "description": spec.description.as_str(),
        }));
        let split_dir = spec.split.as_str();
        let mut frame_names = Vec::new();
        for o in outs {
            t.sample.push(o.sample);
            t.sample_data.extend(o.sample_data);
            t.ego_pose.extend(o.ego_poses);
            summary.annotations += o.annotations.len();
            t.sample_annotation
                .extend(o.annotations.into_iter().map(|(_, v)| v));
            summary.lidar_points += o.points;
            let name = format!("{}.json", o.cam_front_timestamp);
            // OpenLane-V2 frames are compact JSON.
            let bytes = serde_json::to_vec(&o.openlane).unwrap_or_default();
            w.write(
                &format!("openlane/{split_dir}/{}/info/{name}", ctx.segment),
                &bytes,
            )?;
            let bytes = serde_json::to_vec(&o.openlane_ls).unwrap_or_default();
            w.write(
                &format!(
                    "openlane/{split_dir}/{}/info/{}-ls.json",
                    ctx.segment, o.cam_front_timestamp
                ),
                &bytes,
            )?;
            summary.openlane_frames += 1;
            frame_names.push(name);
        }
        openlane_index
            .get_mut(split_dir)
            .map(|m| m.insert(ctx.segment.clone(), frame_names));
        summary.samples += KEYFRAMES;
    }

    let map_token = token(&["map", LOCATION]);
    write_scene_tables(&mut w, &db, t, &map_token)?;
    write_fixed_tables(&mut w, &db, &channels)?;
    let mut splits: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for s in scenes {
        splits
            .entry(s.split.as_str())
            .or_default()
            .push(s.name.as_str());
    }
    w.json("nuscenes/splits.json", &json!(splits))?;
    w.json("openlane/data_dict_subset_B.json", &json!(openlane_index))?;
    write_map(&mut w, scenes, &map_token, LOCATION)?;
    w.write("README.md", plan.readme.as_bytes())?;
    summary.files = w.files;
    Ok(summary)
}
