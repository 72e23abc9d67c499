//! The 13 nuScenes tables as typed records, one struct a table.
//!
//! Field names follow the nuScenes schema; unknown fields are ignored (newer
//! devkit versions add some). Lyft Level 5 writes the same schema with float
//! timestamps, 64-character tokens and empty visibility tokens.

use serde::{Deserialize, Deserializer};

use super::token::{Token, optional_token};

/// Microseconds since the epoch. Lyft stores floats with sub-microsecond
/// noise (`1556675185903083.2`); they are rounded to the nearest microsecond.
pub fn timestamp_us<'de, D: Deserializer<'de>>(d: D) -> Result<i64, D::Error> {
    use serde::de::Error;
    let v = serde_json::Number::deserialize(d)?;
    if let Some(i) = v.as_i64() {
        return Ok(i);
    }
    match v.as_f64() {
        Some(f) if f.is_finite() && f.abs() < 9.0e18 => Ok(f.round() as i64),
        _ => Err(D::Error::custom(format!(
            "timestamp {v} is not a number of microseconds"
        ))),
    }
}

#[derive(Debug, Clone, Deserialize)]
pub struct Attribute {
    pub token: Token<Attribute>,
    pub name: String,
    #[serde(default)]
    pub description: String,
}

#[derive(Debug, Clone, Deserialize)]
pub struct CalibratedSensor {
    pub token: Token<CalibratedSensor>,
    pub sensor_token: Token<Sensor>,
    /// Sensor position in the ego frame, metres.
    pub translation: Vec<f64>,
    /// Sensor orientation in the ego frame, `[w, x, y, z]`.
    pub rotation: Vec<f64>,
    /// 3x3 row-major for cameras, `[]` for other sensors.
    #[serde(default)]
    pub camera_intrinsic: Vec<Vec<f64>>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Category {
    pub token: Token<Category>,
    pub name: String,
    #[serde(default)]
    pub description: String,
}

#[derive(Debug, Clone, Deserialize)]
pub struct EgoPose {
    pub token: Token<EgoPose>,
    #[serde(deserialize_with = "timestamp_us")]
    pub timestamp: i64,
    /// Ego orientation in the global frame, `[w, x, y, z]`.
    pub rotation: Vec<f64>,
    /// Ego position in the global frame, metres.
    pub translation: Vec<f64>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Instance {
    pub token: Token<Instance>,
    pub category_token: Token<Category>,
    pub nbr_annotations: i64,
    pub first_annotation_token: Token<SampleAnnotation>,
    pub last_annotation_token: Token<SampleAnnotation>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Log {
    pub token: Token<Log>,
    #[serde(default)]
    pub logfile: String,
    #[serde(default)]
    pub vehicle: String,
    #[serde(default)]
    pub date_captured: String,
    pub location: String,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Map {
    pub token: Token<Map>,
    pub log_tokens: Vec<Token<Log>>,
    #[serde(default)]
    pub category: String,
    pub filename: String,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Sample {
    pub token: Token<Sample>,
    #[serde(deserialize_with = "timestamp_us")]
    pub timestamp: i64,
    pub scene_token: Token<Scene>,
    #[serde(deserialize_with = "optional_token")]
    pub prev: Option<Token<Sample>>,
    #[serde(deserialize_with = "optional_token")]
    pub next: Option<Token<Sample>>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct SampleAnnotation {
    pub token: Token<SampleAnnotation>,
    pub sample_token: Token<Sample>,
    pub instance_token: Token<Instance>,
    #[serde(deserialize_with = "optional_token", default)]
    pub visibility_token: Option<Token<Visibility>>,
    #[serde(default)]
    pub attribute_tokens: Vec<Token<Attribute>>,
    /// Box centre in the global frame, metres.
    pub translation: Vec<f64>,
    /// `[w, l, h]`, metres (width first!).
    pub size: Vec<f64>,
    /// Box orientation in the global frame, `[w, x, y, z]`.
    pub rotation: Vec<f64>,
    #[serde(deserialize_with = "optional_token")]
    pub prev: Option<Token<SampleAnnotation>>,
    #[serde(deserialize_with = "optional_token")]
    pub next: Option<Token<SampleAnnotation>>,
    /// Lidar points inside the box; Lyft writes -1 for "not counted".
    pub num_lidar_pts: i64,
    #[serde(default)]
    pub num_radar_pts: i64,
}

#[derive(Debug, Clone, Deserialize)]
pub struct SampleData {
    pub token: Token<SampleData>,
    pub sample_token: Token<Sample>,
    pub ego_pose_token: Token<EgoPose>,
    pub calibrated_sensor_token: Token<CalibratedSensor>,
    #[serde(deserialize_with = "timestamp_us")]
    pub timestamp: i64,
    #[serde(default)]
    pub fileformat: String,
    pub is_key_frame: bool,
    #[serde(default)]
    pub height: u32,
    #[serde(default)]
    pub width: u32,
    /// Relative to the dataroot.
    pub filename: String,
    #[serde(deserialize_with = "optional_token")]
    pub prev: Option<Token<SampleData>>,
    #[serde(deserialize_with = "optional_token")]
    pub next: Option<Token<SampleData>>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Scene {
    pub token: Token<Scene>,
    pub log_token: Token<Log>,
    pub nbr_samples: i64,
    pub first_sample_token: Token<Sample>,
    pub last_sample_token: Token<Sample>,
    pub name: String,
    #[serde(default)]
    pub description: String,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Sensor {
    pub token: Token<Sensor>,
    pub channel: String,
    pub modality: String,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Visibility {
    pub token: Token<Visibility>,
    pub level: String,
    #[serde(default)]
    pub description: String,
}
