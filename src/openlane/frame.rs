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
    pub version: String,
    pub segment_id: String,
    pub meta_data: RawMetaData,
    pub timestamp: RawScalar,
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

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawMetaData {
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
    Int(i64),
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

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawSensor {
    pub image_path: String,
    /// camera -> ego.
    pub extrinsic: RawPose,
    pub intrinsic: RawIntrinsic,
    /// Keys saqa does not read (reported, not used).
    #[serde(flatten, default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, serde_json::Value>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawIntrinsic {
    #[serde(rename = "K")]
    pub k: Vec<Vec<f64>>,
    pub distortion: Vec<f64>,
    /// Keys saqa does not read (reported, not used).
    #[serde(flatten, default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, serde_json::Value>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawPose {
    /// 3x3, row-major.
    pub rotation: Vec<Vec<f64>>,
    pub translation: Vec<f64>,
    /// Keys saqa does not read (reported, not used).
    #[serde(flatten, default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, serde_json::Value>,
}

#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct RawAnnotation {
    pub lane_centerline: Vec<RawLane>,
    pub traffic_element: Vec<RawTrafficElement>,
    pub topology_lclc: Vec<Vec<f64>>,
    pub topology_lcte: Vec<Vec<f64>>,
    /// Keys saqa does not read (reported, not used).
    #[serde(flatten, default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, serde_json::Value>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawLane {
    pub id: RawScalar,
    /// `[x, y, z]` in the frame's ego frame, along the driving direction.
    pub points: Vec<Vec<f64>>,
    pub is_intersection_or_connector: bool,
    /// Keys saqa does not read (reported, not used).
    #[serde(flatten, default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, serde_json::Value>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawTrafficElement {
    pub id: RawScalar,
    pub category: i64,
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
    pub segment_id: String,
    pub scene_token: String,
    pub timestamp_us: i64,
    pub global_from_ego: Isometry3<f64>,
    /// Per camera name: (ego_from_camera, intrinsic).
    pub cameras: BTreeMap<String, (Isometry3<f64>, Matrix3<f64>)>,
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
    pub id: String,
    pub points_in_frame_ego: Vec<Point3<f64>>,
    pub is_intersection_or_connector: bool,
}

impl Frame {
    pub fn load(path: &Path) -> Result<Frame, OpenLaneError> {
        let bytes = std::fs::read(path).map_err(|source| OpenLaneError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let raw: RawFrame = serde_json::from_slice(&bytes).map_err(|e| json_error(path, e))?;
        Frame::from_raw(raw).map_err(|message| OpenLaneError::Format {
            path: path.to_path_buf(),
            message,
        })
    }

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
