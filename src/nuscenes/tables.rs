//! The ten small nuScenes tables as typed records, one struct a table (the
//! three big ones are compact columns, see `compact`).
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
pub struct Instance {
    pub token: Token<Instance>,
    pub category_token: Token<Category>,
    pub nbr_annotations: i64,
    pub first_annotation_token: Token<super::compact::AnnotationTable>,
    pub last_annotation_token: Token<super::compact::AnnotationTable>,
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
