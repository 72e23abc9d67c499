//! The ten small nuScenes tables as typed records, one struct a table (the
//! three big ones are compact columns, see `compact`).
//!
//! The schema itself is declared here: the table names ([`TABLE_NAMES`]),
//! the [`Record`] trait of a small table, and the big tables' optional links
//! whose dangling counts the cache keeps (`BIG_TABLE_LINKS`).
//!
//! Field names follow the nuScenes schema; unknown fields are ignored (newer
//! devkit versions add some). Lyft Level 5 writes the same schema with float
//! timestamps, 64-character tokens and empty visibility tokens.

use serde::{Deserialize, Deserializer};

use super::token::{Token, optional_token};
use serde::de::DeserializeOwned;

/// The 13 tables of a nuScenes version folder, by file stem (`sample` is `sample.json`).
pub const TABLE_NAMES: [&str; 13] = [
    "attribute",
    "calibrated_sensor",
    "category",
    "ego_pose",
    "instance",
    "log",
    "map",
    "sample",
    "sample_annotation",
    "sample_data",
    "scene",
    "sensor",
    "visibility",
];

/// A table record: knows its table name and its own token.
pub trait Record: DeserializeOwned + Send {
    /// The table's name, its file stem (`sample` for `sample.json`).
    const TABLE: &'static str;
    /// The record's own token.
    fn token(&self) -> &Token<Self>
    where
        Self: Sized;
}

macro_rules! record {
    ($($ty:ident => $name:literal),* $(,)?) => {$(
        impl Record for $ty {
            const TABLE: &'static str = $name;
            fn token(&self) -> &Token<Self> { &self.token }
        }
    )*};
}
record!(
    Attribute => "attribute", CalibratedSensor => "calibrated_sensor", Category => "category",
    Instance => "instance", Log => "log", Map => "map", Sample => "sample", Scene => "scene",
    Sensor => "sensor", Visibility => "visibility",
);

/// The links of the big tables whose dangling counts the cache keeps, in
/// [`DanglingLinks::counts`] order.
pub(crate) const BIG_TABLE_LINKS: [(&str, &str); 6] = [
    ("sample_annotation", "prev"),
    ("sample_annotation", "next"),
    ("sample_data", "prev"),
    ("sample_data", "next"),
    ("instance", "first_annotation_token"),
    ("instance", "last_annotation_token"),
];

/// How many links of the big tables point outside the tables (and were
/// treated as absent), link by link: found while resolving the JSON, kept
/// by the cache beside its columns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct DanglingLinks {
    /// `sample_annotation.prev`.
    pub(crate) annotation_prev: u64,
    /// `sample_annotation.next`.
    pub(crate) annotation_next: u64,
    /// `sample_data.prev`.
    pub(crate) sample_data_prev: u64,
    /// `sample_data.next`.
    pub(crate) sample_data_next: u64,
    /// `instance.first_annotation_token`.
    pub(crate) instance_first: u64,
    /// `instance.last_annotation_token`.
    pub(crate) instance_last: u64,
}

impl DanglingLinks {
    /// The counts in [`BIG_TABLE_LINKS`] order (the cache's layout).
    pub(crate) fn counts(&self) -> [u64; 6] {
        [
            self.annotation_prev,
            self.annotation_next,
            self.sample_data_prev,
            self.sample_data_next,
            self.instance_first,
            self.instance_last,
        ]
    }

    /// The counts read back in [`BIG_TABLE_LINKS`] order.
    pub(crate) fn from_counts(c: [u64; 6]) -> DanglingLinks {
        DanglingLinks {
            annotation_prev: c[0],
            annotation_next: c[1],
            sample_data_prev: c[2],
            sample_data_next: c[3],
            instance_first: c[4],
            instance_last: c[5],
        }
    }
}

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

/// An `attribute.json` record: a property of an object that can change while its
/// category stays, e.g. `vehicle.moving`.
#[derive(Debug, Clone, Deserialize)]
pub struct Attribute {
    /// Token that annotations name in `attribute_tokens`.
    pub token: Token<Attribute>,
    /// Attribute name, e.g. `vehicle.parked`.
    pub name: String,
    /// Free-text description (empty when absent).
    #[serde(default)]
    pub description: String,
}

/// A `calibrated_sensor.json` record: the calibration of one sensor on one vehicle.
#[derive(Debug, Clone, Deserialize)]
pub struct CalibratedSensor {
    /// Token that sample_data records name as `calibrated_sensor_token`.
    pub token: Token<CalibratedSensor>,
    /// Token of the sensor this calibrates.
    pub sensor_token: Token<Sensor>,
    /// Sensor position in the ego frame, metres.
    pub translation: Vec<f64>,
    /// Sensor orientation in the ego frame, `[w, x, y, z]`.
    pub rotation: Vec<f64>,
    /// 3x3 row-major for cameras, `[]` for other sensors.
    #[serde(default)]
    pub camera_intrinsic: Vec<Vec<f64>>,
}

/// A `category.json` record: an object class, e.g. `vehicle.car`.
#[derive(Debug, Clone, Deserialize)]
pub struct Category {
    /// Token that instances name as `category_token`.
    pub token: Token<Category>,
    /// Category name, subcategories after dots, e.g. `human.pedestrian.adult`.
    pub name: String,
    /// Free-text description (empty when absent).
    #[serde(default)]
    pub description: String,
}

/// An `instance.json` record: one object (e.g. a particular vehicle), with its track of
/// annotations across a scene.
#[derive(Debug, Clone, Deserialize)]
pub struct Instance {
    /// Token that annotations name as `instance_token`.
    pub token: Token<Instance>,
    /// Token of the object's category.
    pub category_token: Token<Category>,
    /// Number of annotations of the object.
    pub nbr_annotations: i64,
    /// Token of the object's first annotation (may be absent from a trimmed database).
    pub first_annotation_token: Token<super::compact::AnnotationTable>,
    /// Token of the object's last annotation (may be absent from a trimmed database).
    pub last_annotation_token: Token<super::compact::AnnotationTable>,
}

/// A `log.json` record: one recorded drive, which scenes are cut from.
#[derive(Debug, Clone, Deserialize)]
pub struct Log {
    /// Token that scenes and maps name the log by.
    pub token: Token<Log>,
    /// Name of the recorded log file (empty when absent).
    #[serde(default)]
    pub logfile: String,
    /// Name of the vehicle that recorded the log (empty when absent).
    #[serde(default)]
    pub vehicle: String,
    /// Date of the recording, `YYYY-MM-DD` (empty when absent).
    #[serde(default)]
    pub date_captured: String,
    /// Where the log was recorded, e.g. `singapore-onenorth`; names the map-expansion file.
    pub location: String,
}

/// A `map.json` record: a map mask and the logs recorded on it.
#[derive(Debug, Clone, Deserialize)]
pub struct Map {
    /// Token of the map.
    pub token: Token<Map>,
    /// Tokens of the logs recorded on this map.
    pub log_tokens: Vec<Token<Log>>,
    /// Map category, e.g. `semantic_prior` (empty when absent).
    #[serde(default)]
    pub category: String,
    /// The map mask image, relative to the dataroot.
    pub filename: String,
}

/// A `sample.json` record: an annotated key frame of a scene (2 Hz in nuScenes).
#[derive(Debug, Clone, Deserialize)]
pub struct Sample {
    /// Token that sample_data records and annotations name as `sample_token`.
    pub token: Token<Sample>,
    /// Time of the key frame, microseconds since the epoch.
    #[serde(deserialize_with = "timestamp_us")]
    pub timestamp: i64,
    /// Token of the scene the sample belongs to.
    pub scene_token: Token<Scene>,
    /// The previous sample of the scene; `None` for the first (and, in a loaded database,
    /// where the link named no sample of the table).
    #[serde(deserialize_with = "optional_token")]
    pub prev: Option<Token<Sample>>,
    /// The next sample of the scene; `None` for the last (and, in a loaded database, where
    /// the link named no sample of the table).
    #[serde(deserialize_with = "optional_token")]
    pub next: Option<Token<Sample>>,
}

/// A `scene.json` record: a stretch of one log (20 s in nuScenes), a chain of samples.
#[derive(Debug, Clone, Deserialize)]
pub struct Scene {
    /// Token that samples name as `scene_token`.
    pub token: Token<Scene>,
    /// Token of the log the scene was cut from.
    pub log_token: Token<Log>,
    /// Number of samples in the scene.
    pub nbr_samples: i64,
    /// Token of the scene's first sample (may be absent from a trimmed database).
    pub first_sample_token: Token<Sample>,
    /// Token of the scene's last sample (may be absent from a trimmed database).
    pub last_sample_token: Token<Sample>,
    /// Scene name, e.g. `scene-0061`; unique within a database, as splits list scenes by name.
    pub name: String,
    /// Free-text description (empty when absent).
    #[serde(default)]
    pub description: String,
}

/// A `sensor.json` record: one sensor channel of the vehicle.
#[derive(Debug, Clone, Deserialize)]
pub struct Sensor {
    /// Token that calibrated_sensor records name as `sensor_token`.
    pub token: Token<Sensor>,
    /// Sensor channel, e.g. `CAM_FRONT` or `LIDAR_TOP`.
    pub channel: String,
    /// Sensor modality: `camera`, `lidar` or `radar`.
    pub modality: String,
}

/// A `visibility.json` record: a bin of how much of an object the cameras see.
#[derive(Debug, Clone, Deserialize)]
pub struct Visibility {
    /// Token that annotations name as `visibility_token`.
    pub token: Token<Visibility>,
    /// The visibility bin, e.g. `v0-40` (0 to 40 % visible).
    pub level: String,
    /// Free-text description (empty when absent).
    #[serde(default)]
    pub description: String,
}
