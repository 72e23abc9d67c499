//! Writing the example world to disk in the real formats.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;
use serde_json::{Value, json};

use super::lidar::sweep;
use super::render::render;
use super::world::{self, Actor, CameraSpec, LANE_WIDTH_M, SceneSpec};
use crate::geometry::{Box3, isometry_from_wxyz};
use crate::nuscenes::encode_pcd_bin;

pub const VERSION: &str = "v1.0-mini";
pub const LOCATION: &str = "synth-town";
const KEYFRAMES: usize = 10;
const KEYFRAME_US: i64 = 500_000;
/// Objects further than this from the ego (BEV) are not annotated.
const ANNOTATION_RANGE_M: f64 = 60.0;
const JPEG_QUALITY: u8 = 65;

/// Why writing a synthetic world failed.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A file or folder could not be created or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A table, image or map could not be encoded.
    #[error("encoding {}: {message}", path.display())]
    Encode {
        /// The file being written.
        path: PathBuf,
        /// The encoder's message.
        message: String,
    },
    /// The output folder could not be prepared or put in place.
    #[error(transparent)]
    Folder(#[from] crate::output::FolderError),
}

/// What was written.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SynthSummary {
    /// Scenes written.
    pub scenes: usize,
    /// Keyframes (`sample` records) written.
    pub samples: usize,
    /// `sample_annotation` records written.
    pub annotations: usize,
    /// Camera JPEGs written (none for the trainval preset).
    pub images: usize,
    /// LIDAR_TOP `.pcd.bin` sweeps written (none for the trainval preset).
    pub sweeps: usize,
    /// Points in all the sweeps written.
    pub lidar_points: usize,
    /// OpenLane-V2 frame files written.
    pub openlane_frames: usize,
    /// Files written in all.
    pub files: usize,
}

/// A 32-hex-character token from a name.
pub fn token(parts: &[&str]) -> String {
    crate::seed::token32(parts)
}

pub(super) fn wxyz(q: &nalgebra::UnitQuaternion<f64>) -> [f64; 4] {
    let q = q.quaternion();
    // nuScenes stores w >= 0.
    if q.w < 0.0 {
        [-q.w, -q.i, -q.j, -q.k]
    } else {
        [q.w, q.i, q.j, q.k]
    }
}

/// A pose as written, and the transform a reader rebuilds from it.
struct Pose {
    translation: [f64; 3],
    rotation: [f64; 4],
    iso: Isometry3<f64>,
}

impl Pose {
    fn new(iso: &Isometry3<f64>) -> Pose {
        let t = iso.translation.vector;
        let translation = [t.x, t.y, t.z];
        let rotation = wxyz(&iso.rotation);
        // Exactly what the reader will compute from the written numbers.
        let iso = isometry_from_wxyz(&translation, &rotation).unwrap_or(*iso);
        Pose {
            translation,
            rotation,
            iso,
        }
    }
}

fn rows3(m: &nalgebra::Matrix3<f64>) -> Value {
    json!([
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]]
    ])
}

struct Writer {
    root: PathBuf,
    files: usize,
}

impl Writer {
    fn write(&mut self, rel: &str, bytes: &[u8]) -> Result<(), SynthError> {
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
    fn json(&mut self, rel: &str, value: &Value) -> Result<(), SynthError> {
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

pub(super) const CATEGORIES: [(&str, &str); 23] = [
    ("human.pedestrian.adult", "Adult subcategory."),
    ("human.pedestrian.child", "Child subcategory."),
    ("human.pedestrian.wheelchair", "Wheelchairs."),
    ("human.pedestrian.stroller", "Strollers."),
    (
        "human.pedestrian.personal_mobility",
        "A small electric or self-propelled vehicle.",
    ),
    ("human.pedestrian.police_officer", "Police officer."),
    (
        "human.pedestrian.construction_worker",
        "Construction worker.",
    ),
    ("animal", "All animals."),
    (
        "vehicle.car",
        "Vehicle designed primarily for personal use.",
    ),
    (
        "vehicle.motorcycle",
        "Gasoline or electric powered 2-wheeled vehicle.",
    ),
    (
        "vehicle.bicycle",
        "Human or electric powered 2-wheeled vehicle.",
    ),
    ("vehicle.bus.bendy", "Bendy bus subcategory."),
    ("vehicle.bus.rigid", "Rigid bus subcategory."),
    (
        "vehicle.truck",
        "Vehicles primarily designed to haul cargo.",
    ),
    (
        "vehicle.construction",
        "Vehicles primarily designed for construction.",
    ),
    ("vehicle.emergency.ambulance", "All types of ambulances."),
    ("vehicle.emergency.police", "All types of police vehicles."),
    ("vehicle.trailer", "Any vehicle trailer."),
    (
        "movable_object.barrier",
        "Temporary road barrier placed in the scene.",
    ),
    ("movable_object.trafficcone", "All types of traffic cones."),
    (
        "movable_object.pushable_pullable",
        "Objects that a pedestrian may push or pull.",
    ),
    (
        "movable_object.debris",
        "Movable object that is left on the driveable surface.",
    ),
    (
        "static_object.bicycle_rack",
        "Area or device intended to park or secure the bicycles.",
    ),
];

pub(super) const ATTRIBUTES: [(&str, &str); 8] = [
    ("vehicle.moving", "Vehicle is moving."),
    (
        "vehicle.stopped",
        "Vehicle, with a driver/rider in/on it, is currently stationary but has an intent to move.",
    ),
    (
        "vehicle.parked",
        "Vehicle is stationary (usually for longer duration) with no immediate intent to move.",
    ),
    (
        "cycle.with_rider",
        "There is a rider on the bicycle or motorcycle.",
    ),
    (
        "cycle.without_rider",
        "There is NO rider on the bicycle or motorcycle.",
    ),
    (
        "pedestrian.sitting_lying_down",
        "The human is sitting or lying down.",
    ),
    ("pedestrian.standing", "The human is standing."),
    ("pedestrian.moving", "The human is moving."),
];

fn attribute_of(actor: &Actor) -> Option<&'static str> {
    let c = actor.kind.category;
    Some(if c == "vehicle.motorcycle" || c == "vehicle.bicycle" {
        if actor.moving() {
            "cycle.with_rider"
        } else {
            "cycle.without_rider"
        }
    } else if c.starts_with("vehicle.") {
        if actor.moving() {
            "vehicle.moving"
        } else {
            "vehicle.parked"
        }
    } else if c.starts_with("human.") {
        if actor.moving() {
            "pedestrian.moving"
        } else {
            "pedestrian.standing"
        }
    } else {
        return None;
    })
}

pub(super) const VISIBILITY: [(&str, &str, &str); 4] = [
    (
        "1",
        "v0-40",
        "visibility of whole object is between 0 and 40%",
    ),
    (
        "2",
        "v40-60",
        "visibility of whole object is between 40 and 60%",
    ),
    (
        "3",
        "v60-80",
        "visibility of whole object is between 60 and 80%",
    ),
    (
        "4",
        "v80-100",
        "visibility of whole object is between 80 and 100%",
    ),
];

fn visibility_token(covered: u64, visible: u64) -> &'static str {
    if covered == 0 {
        return "1";
    }
    let f = visible as f64 / covered as f64;
    if f <= 0.4 {
        "1"
    } else if f <= 0.6 {
        "2"
    } else if f <= 0.8 {
        "3"
    } else {
        "4"
    }
}

const README: &str = "# Example data (generated)\n\n\
This folder is written by `saqa synth --out fixtures` and must not be edited by hand: \
a test regenerates it and compares every byte. It is a small synthetic world in the real \
formats: `nuscenes/` is a nuScenes dataroot (`v1.0-mini` tables, `samples/` camera JPEGs \
and LIDAR_TOP `.pcd.bin` sweeps, `maps/` with a map-expansion JSON, `splits.json`), and \
`openlane/` an OpenLane-V2 subset_B root (`data_dict_subset_B.json` and per-frame \
`info/<timestamp>.json` files with lane centerlines). See `src/synth/` for what the world holds.\n";

/// Per-sample values the scene loop produces for the tables.
struct SampleOut {
    sample: Value,
    sample_data: Vec<Value>,
    ego_poses: Vec<Value>,
    annotations: Vec<(usize, Value)>,
    openlane: Value,
    cam_front_timestamp: i64,
    points: usize,
}

/// Which world to write.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Preset {
    /// The bundled example data (`fixtures/`): images, sweeps, maps, OpenLane-V2.
    Fixtures,
    /// The fusion model's training world (`saqa train`): `train_scenes` +
    /// `val_scenes` procedurally laid out scenes of 10 keyframes, cameras at
    /// 800 x 450, in the same formats as the fixtures (see [`super::demo`]).
    Demo {
        /// Scenes in the `train` split.
        train_scenes: usize,
        /// Scenes in the `val` split.
        val_scenes: usize,
    },
    /// Tables at nuScenes v1.0-trainval's record counts times `scale` (no sensor files).
    Trainval {
        /// Factor on every record count (1 gives v1.0-trainval's; at least one scene).
        scale: f64,
    },
}

/// Write the world under `out`, atomically: everything goes to a sibling
/// staging folder first, which replaces `out` at the end (see
/// [`OutputFolder`](crate::output::OutputFolder)). `out` must be absent,
/// empty or a world saqa wrote before (its `.saqa-world` marker), unless
/// `force`; a file is never replaced.
pub fn generate(
    out: &Path,
    preset: Preset,
    force: bool,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SynthSummary, SynthError> {
    let folder = crate::output::OutputFolder::begin(out, crate::output::FolderKind::World, force)?;
    let tmp = folder.path();
    let summary = match preset {
        Preset::Fixtures => write_world(
            tmp,
            &WorldPlan {
                scenes: world::scenes(),
                cameras: world::cameras(),
                readme: README,
            },
            progress,
        ),
        Preset::Demo {
            train_scenes,
            val_scenes,
        } => write_world(
            tmp,
            &WorldPlan {
                scenes: super::demo::scenes(train_scenes, val_scenes),
                cameras: world::cameras().map(|c| c.scaled(0.5)),
                readme: super::demo::README,
            },
            progress,
        ),
        Preset::Trainval { scale } => super::trainval::write_trainval(
            tmp,
            &super::trainval::Counts::TRAINVAL.scaled(scale),
            progress,
        ),
    }?;
    folder.commit()?;
    Ok(summary)
}

/// What [`write_world`] writes.
struct WorldPlan {
    scenes: Vec<SceneSpec>,
    cameras: [CameraSpec; 6],
    readme: &'static str,
}

fn write_world(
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
                    let mut jpeg = Vec::new();
                    let mut enc = jpeg_encoder::Encoder::new(&mut jpeg, JPEG_QUALITY);
                    enc.set_sampling_factor(jpeg_encoder::SamplingFactor::F_2_2);
                    enc.encode(
                        &img.rgb,
                        c.width as u16,
                        c.height as u16,
                        jpeg_encoder::ColorType::Rgb,
                    )
                    .map_err(|e| SynthError::Encode {
                        path: root.join(file),
                        message: e.to_string(),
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

/// Lane centerlines in 20 m segments of 11 points, in the frame's ego frame,
/// kept where they reach the OpenLane-V2 range (|x| <= 50 m, |y| <= 25 m).
fn openlane_frame(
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

/// The map-expansion JSON (drivable area, road segments, lanes as polygons
/// along each road) and a 1 px/m raster of the drivable area for the map PNG.
fn write_map(w: &mut Writer, scenes: &[SceneSpec], map_token: &str) -> Result<(), SynthError> {
    let mut nodes = Vec::new();
    let mut polygons = Vec::new();
    let mut drivable = Vec::new();
    let mut road_segments = Vec::new();
    let mut lanes = Vec::new();
    let mut band = |name: String, road: &world::Road, d0: f64, d1: f64| -> String {
        let steps = ((road.length_m + 60.0) / 5.0) as usize;
        let s_at = |i: usize| -30.0 + 5.0 * i as f64;
        let mut ring = Vec::new();
        for i in 0..=steps {
            ring.push(road.point(s_at(i), d0));
        }
        for i in (0..=steps).rev() {
            ring.push(road.point(s_at(i), d1));
        }
        let mut node_tokens = Vec::new();
        for (i, [x, y]) in ring.iter().enumerate() {
            let t = token(&["node", &name, &i.to_string()]);
            nodes.push(json!({"token": t, "x": x, "y": y}));
            node_tokens.push(t);
        }
        let pt = token(&["polygon", &name]);
        polygons.push(json!({"token": pt, "exterior_node_tokens": node_tokens, "holes": []}));
        pt
    };
    for spec in scenes {
        let p = band(
            format!("{}/road", spec.name.as_str()),
            &spec.road,
            -spec.road.road_half_width(),
            spec.road.road_half_width(),
        );
        drivable.push(
            json!({"token": token(&["drivable_area", spec.name.as_str()]), "polygon_tokens": [p]}),
        );
        road_segments.push(json!({"token": token(&["road_segment", spec.name.as_str()]), "polygon_token": p, "is_intersection": false}));
        for (li, d) in spec.road.lane_offsets().iter().enumerate() {
            let p = band(
                format!("{}/lane{li}", spec.name.as_str()),
                &spec.road,
                d - LANE_WIDTH_M / 2.0,
                d + LANE_WIDTH_M / 2.0,
            );
            lanes.push(json!({"token": token(&["lane", spec.name.as_str(), &li.to_string()]), "polygon_token": p, "lane_type": "CAR"}));
        }
    }
    // Raster bounds: all nodes, 1 px per metre.
    let xs = nodes.iter().filter_map(|n| n["x"].as_f64());
    let ys = nodes.iter().filter_map(|n| n["y"].as_f64());
    let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let (y0, y1) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let (x0, y0) = (x0.floor() - 10.0, y0.floor() - 10.0);
    let (width, height) = ((x1 - x0) as u32 + 20, (y1 - y0) as u32 + 20);
    let mut raster = vec![0u8; (width * height) as usize];
    // Each road's pixels, searched within its own bounding box (sampled every
    // metre along both edges, padded): a pixel is on the map where any road
    // covers it, as if every pixel were tested against every road.
    for s in scenes {
        let (half, road) = (s.road.road_half_width(), &s.road);
        let edge = (0..=(road.length_m as usize + 60))
            .flat_map(|i| [-half, half].map(|d| road.point(i as f64 - 30.0, d)));
        let (mut bx0, mut by0, mut bx1, mut by1) = (
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        );
        for [x, y] in edge {
            (bx0, by0, bx1, by1) = (bx0.min(x), by0.min(y), bx1.max(x), by1.max(y));
        }
        let col = |x: f64| {
            (
                (x - 2.0 - x0).floor().max(0.0) as u32,
                ((x + 2.0 - x0).ceil().max(0.0) as u32).min(width),
            )
        };
        let (c0, c1) = (col(bx0).0, col(bx1).1);
        let (r0, r1) = (
            ((by0 - 2.0 - y0).floor().max(0.0) as u32).min(height),
            ((by1 + 2.0 - y0).ceil().max(0.0) as u32).min(height),
        );
        // Rows counted from the bottom (y0) here; row 0 of the image is the top.
        for yi in r0..r1 {
            let row = height - 1 - yi;
            for c in c0..c1 {
                let (x, y) = (x0 + c as f64 + 0.5, y0 + yi as f64 + 0.5);
                let (sa, d) = road.to_sd(x, y);
                if d.abs() <= half && (-30.0..=road.length_m + 30.0).contains(&sa) {
                    raster[(row * width + c) as usize] = 255;
                }
            }
        }
    }
    let mut png = Vec::new();
    let enc = image::codecs::png::PngEncoder::new(&mut png);
    let png_path = format!("nuscenes/maps/{map_token}.png");
    image::ImageEncoder::write_image(enc, &raster, width, height, image::ExtendedColorType::L8)
        .map_err(|e| SynthError::Encode {
            path: w.root.join(&png_path),
            message: e.to_string(),
        })?;
    w.write(&png_path, &png)?;
    let empty: Vec<Value> = Vec::new();
    w.json(
        &format!("nuscenes/maps/expansion/{LOCATION}.json"),
        &json!({
            "version": "1.3", "canvas_edge": [width, height],
            "node": nodes, "line": empty, "polygon": polygons,
            "drivable_area": drivable, "road_segment": road_segments, "road_block": empty, "lane": lanes,
            "ped_crossing": empty, "walkway": empty, "stop_line": empty, "carpark_area": empty,
            "road_divider": empty, "lane_divider": empty, "traffic_light": empty,
            "lane_connector": empty, "arcline_path_3": {}, "connectivity": {},
        }),
    )?;
    let _ = Vector3::<f64>::zeros();
    Ok(())
}
