//! One OpenLane-V2 frame file (`info/<timestamp>.json`).
//!
//! Real subset_B releases differ from each other: ids are strings or
//! integers, topology entries integers or floats, centerlines have 201 points
//! (ground truth) or 11 (preprocessed), distortion any number of
//! coefficients, test-split frames have no `annotation`, and releases add
//! keys. Keys saqa does not read are kept aside and reported by name
//! ([`Frame::unknown_keys`]); a frame without `annotation` has no lanes.
//! What saqa does read is checked strictly (shapes, finite numbers, rotations).

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Point3};
use serde::{Deserialize, Serialize};

use super::{OpenLaneError, json_error};
use crate::geometry::isometry_from_matrix;

/// The on-disk frame, field for field (also used by the example-data writer).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawFrame {
    /// The release's format version string, e.g. `v2.0` (not checked).
    pub version: String,
    /// The segment (driving sequence) this frame belongs to.
    pub segment_id: String,
    /// Where the frame came from (its source dataset and scene).
    pub meta_data: RawMetaData,
    /// The frame's timestamp in microseconds: its CAM_FRONT keyframe's.
    pub timestamp: RawScalar,
    /// The cameras, by name (`CAM_FRONT`, ...).
    pub sensor: BTreeMap<String, RawSensor>,
    /// ego -> global.
    pub pose: RawPose,
    /// Absent in test-split frames: no lanes.
    #[serde(default)]
    pub annotation: Option<RawAnnotation>,
    /// Keys saqa does not read (reported, not used).
    #[serde(flatten, default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// The frame's `meta_data`: which dataset and scene it was made from.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawMetaData {
    /// The source dataset's name, e.g. `nuscenes` (not checked).
    pub source: String,
    /// The nuScenes scene token.
    pub source_id: String,
    /// Keys saqa does not read (reported, not used).
    #[serde(flatten, default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// A number or a string of digits (timestamps and ids appear as both).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RawScalar {
    /// A JSON integer.
    Int(i64),
    /// A JSON string (of digits, for timestamps).
    Text(String),
}

impl RawScalar {
    fn text(&self) -> String {
        match self {
            RawScalar::Int(i) => i.to_string(),
            RawScalar::Text(s) => s.clone(),
        }
    }
}

/// One camera of the frame (`sensor.<name>`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawSensor {
    /// The camera image, relative to the OpenLane-V2 root (not read by saqa).
    pub image_path: String,
    /// camera -> ego.
    pub extrinsic: RawPose,
    /// The camera's intrinsics.
    pub intrinsic: RawIntrinsic,
    /// Keys saqa does not read (reported, not used).
    #[serde(flatten, default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// A camera's intrinsics (`sensor.<name>.intrinsic`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawIntrinsic {
    /// The 3x3 camera matrix, row-major, in pixels.
    #[serde(rename = "K")]
    pub k: Vec<Vec<f64>>,
    /// Lens distortion coefficients, any number of them (not used).
    pub distortion: Vec<f64>,
    /// Keys saqa does not read (reported, not used).
    #[serde(flatten, default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// A rigid transform as the file stores it (`pose`, `extrinsic`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawPose {
    /// 3x3, row-major.
    pub rotation: Vec<Vec<f64>>,
    /// `[x, y, z]`, metres.
    pub translation: Vec<f64>,
    /// Keys saqa does not read (reported, not used).
    #[serde(flatten, default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// The frame's `annotation`: lanes, traffic elements and their topology.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct RawAnnotation {
    /// The lane centerlines.
    pub lane_centerline: Vec<RawLane>,
    /// The traffic lights and signs in the front image.
    pub traffic_element: Vec<RawTrafficElement>,
    /// Lane-to-lane topology, one row and one column per centerline (shape checked).
    pub topology_lclc: Vec<Vec<f64>>,
    /// Lane-to-traffic-element topology: a row per centerline, a column per
    /// traffic element (shape checked).
    pub topology_lcte: Vec<Vec<f64>>,
    /// Keys saqa does not read (reported, not used).
    #[serde(flatten, default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// One `lane_centerline` entry.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawLane {
    /// The lane's id within the frame (an integer or a string).
    pub id: RawScalar,
    /// `[x, y, z]` in the frame's ego frame, along the driving direction.
    pub points: Vec<Vec<f64>>,
    /// Whether the lane is part of an intersection or a connector through one.
    pub is_intersection_or_connector: bool,
    /// Keys saqa does not read (reported, not used).
    #[serde(flatten, default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// One `traffic_element` entry: a traffic light or sign in the front image.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawTrafficElement {
    /// The element's id within the frame (an integer or a string).
    pub id: RawScalar,
    /// The OpenLane-V2 category code (not used by saqa).
    pub category: i64,
    /// The OpenLane-V2 attribute code (not used by saqa).
    pub attribute: i64,
    /// `[[x1, y1], [x2, y2]]` in the front image, pixels.
    pub points: Vec<Vec<f64>>,
    /// Keys saqa does not read (reported, not used).
    #[serde(flatten, default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// A frame with its transforms checked and converted.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The segment (driving sequence) this frame belongs to.
    pub segment_id: String,
    /// The nuScenes scene token (`meta_data.source_id`).
    pub scene_token: String,
    /// The frame's timestamp, microseconds: its CAM_FRONT keyframe's.
    pub timestamp_us: i64,
    /// The frame's ego pose: from its own ego frame to the global frame.
    pub global_from_ego: Isometry3<f64>,
    /// Per camera name: (ego_from_camera, intrinsic).
    pub cameras: BTreeMap<String, (Isometry3<f64>, Matrix3<f64>)>,
    /// The lane centerlines, in file order (none without an `annotation`).
    pub lanes: Vec<FrameLane>,
    /// Whether the frame has an `annotation` (test-split frames do not).
    pub has_annotation: bool,
    /// Keys of the file saqa does not read, as `parent.key` (e.g.
    /// `lane_centerline.left_laneline`, `frame.sdmap`), each once.
    pub unknown_keys: Vec<String>,
}

/// A centerline in the frame's own ego frame.
#[derive(Debug, Clone)]
pub struct FrameLane {
    /// The lane's id as text (integer ids in decimal).
    pub id: String,
    /// At least two points, metres, in the frame's own ego frame, along the
    /// driving direction.
    pub points_in_frame_ego: Vec<Point3<f64>>,
    /// Whether the lane is part of an intersection or a connector through one.
    pub is_intersection_or_connector: bool,
}

impl Frame {
    /// Read one frame file and check it ([`Frame::from_raw`]); errors name the file.
    pub fn load(path: &Path) -> Result<Frame, OpenLaneError> {
        let bytes = std::fs::read(path).map_err(|source| crate::files::FileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let raw: RawFrame = serde_json::from_slice(&bytes).map_err(|e| json_error(path, e))?;
        Frame::from_raw(raw).map_err(|message| OpenLaneError::Format {
            path: path.to_path_buf(),
            message,
        })
    }

    /// Check and convert a parsed frame, noting its unknown keys. The error
    /// names the offending field (timestamp, a pose, a `K`, a topology shape, a
    /// lane's points).
    pub fn from_raw(raw: RawFrame) -> Result<Frame, String> {
        let mut unknown = std::collections::BTreeSet::new();
        let mut note = |parent: &str, extra: &BTreeMap<String, serde_json::Value>| {
            for k in extra.keys() {
                unknown.insert(format!("{parent}.{k}"));
            }
        };
        note("frame", &raw.extra);
        note("meta_data", &raw.meta_data.extra);
        note("pose", &raw.pose.extra);
        for s in raw.sensor.values() {
            note("sensor", &s.extra);
            note("extrinsic", &s.extrinsic.extra);
            note("intrinsic", &s.intrinsic.extra);
        }
        if let Some(a) = &raw.annotation {
            note("annotation", &a.extra);
            for l in &a.lane_centerline {
                note("lane_centerline", &l.extra);
            }
            for t in &a.traffic_element {
                note("traffic_element", &t.extra);
            }
        }
        let timestamp_us = raw.timestamp.text().parse::<i64>().map_err(|_| {
            format!(
                "timestamp {:?} is not an integer of microseconds",
                raw.timestamp
            )
        })?;
        let global_from_ego = isometry_from_matrix(&raw.pose.translation, &raw.pose.rotation)
            .map_err(|e| format!("pose: {e}"))?;
        let mut cameras = BTreeMap::new();
        for (name, s) in &raw.sensor {
            let ego_from_camera =
                isometry_from_matrix(&s.extrinsic.translation, &s.extrinsic.rotation)
                    .map_err(|e| format!("sensor.{name}.extrinsic: {e}"))?;
            let k = &s.intrinsic.k;
            if k.len() != 3
                || k.iter()
                    .any(|r| r.len() != 3 || r.iter().any(|v| !v.is_finite()))
            {
                return Err(format!(
                    "sensor.{name}.intrinsic.K: expected a 3x3 matrix, found {k:?}"
                ));
            }
            cameras.insert(
                name.clone(),
                (ego_from_camera, Matrix3::from_fn(|r, c| k[r][c])),
            );
        }
        let has_annotation = raw.annotation.is_some();
        let ann = raw.annotation.unwrap_or_default();
        let n = ann.lane_centerline.len();
        let k = ann.traffic_element.len();
        if ann.topology_lclc.len() != n || ann.topology_lclc.iter().any(|r| r.len() != n) {
            return Err(format!(
                "annotation.topology_lclc: expected {n} x {n} for {n} lane centerlines"
            ));
        }
        if ann.topology_lcte.len() != n || ann.topology_lcte.iter().any(|r| r.len() != k) {
            return Err(format!(
                "annotation.topology_lcte: expected {n} x {k} for {n} lane centerlines and {k} traffic elements"
            ));
        }
        let mut lanes = Vec::with_capacity(n);
        for (i, l) in ann.lane_centerline.into_iter().enumerate() {
            let id = l.id.text();
            if l.points.len() < 2 {
                return Err(format!(
                    "lane_centerline[{i}] (id {id}): needs at least 2 points"
                ));
            }
            let points = l
                .points
                .iter()
                .enumerate()
                .map(|(j, p)| match p.as_slice() {
                    [x, y, z] if x.is_finite() && y.is_finite() && z.is_finite() => Ok(Point3::new(*x, *y, *z)),
                    other => Err(format!("lane_centerline[{i}] (id {id}) point {j}: expected [x, y, z], found {other:?}")),
                })
                .collect::<Result<Vec<_>, _>>()?;
            lanes.push(FrameLane {
                id,
                points_in_frame_ego: points,
                is_intersection_or_connector: l.is_intersection_or_connector,
            });
        }
        Ok(Frame {
            segment_id: raw.segment_id,
            scene_token: raw.meta_data.source_id,
            timestamp_us,
            global_from_ego,
            cameras,
            lanes,
            has_annotation,
            unknown_keys: unknown.into_iter().collect(),
        })
    }
}
