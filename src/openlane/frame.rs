//! One OpenLane-V2 frame file (`info/<timestamp>.json`), parsed strictly.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Point3};
use serde::{Deserialize, Serialize};

use super::{OpenLaneError, json_error};
use crate::geometry::isometry_from_matrix;

/// The on-disk frame, field for field (also used by the example-data writer).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFrame {
    pub version: String,
    pub segment_id: String,
    pub meta_data: RawMetaData,
    pub timestamp: RawScalar,
    pub sensor: BTreeMap<String, RawSensor>,
    /// ego -> global.
    pub pose: RawPose,
    pub annotation: RawAnnotation,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMetaData {
    pub source: String,
    /// The nuScenes scene token.
    pub source_id: String,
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
#[serde(deny_unknown_fields)]
pub struct RawSensor {
    pub image_path: String,
    /// camera -> ego.
    pub extrinsic: RawPose,
    pub intrinsic: RawIntrinsic,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawIntrinsic {
    #[serde(rename = "K")]
    pub k: Vec<Vec<f64>>,
    pub distortion: Vec<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPose {
    /// 3x3, row-major.
    pub rotation: Vec<Vec<f64>>,
    pub translation: Vec<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawAnnotation {
    pub lane_centerline: Vec<RawLane>,
    pub traffic_element: Vec<RawTrafficElement>,
    pub topology_lclc: Vec<Vec<f64>>,
    pub topology_lcte: Vec<Vec<f64>>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLane {
    pub id: RawScalar,
    /// `[x, y, z]` in the frame's ego frame, along the driving direction.
    pub points: Vec<Vec<f64>>,
    pub is_intersection_or_connector: bool,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTrafficElement {
    pub id: RawScalar,
    pub category: i64,
    pub attribute: i64,
    /// `[[x1, y1], [x2, y2]]` in the front image, pixels.
    pub points: Vec<Vec<f64>>,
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
        let ann = raw.annotation;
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
        })
    }
}
