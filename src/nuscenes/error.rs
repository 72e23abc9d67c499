//! Errors of the nuScenes reader: each names the file and the record.

use std::path::PathBuf;

use crate::geometry::RotationError;

#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{dir}: missing table {table}.json (a nuScenes version folder holds all 13 tables: {all})",
        all = super::db::TABLE_NAMES.join(", ")
    )]
    MissingTable { dir: PathBuf, table: &'static str },
    #[error("{path}: {problem}")]
    NotAFile {
        path: PathBuf,
        problem: crate::files::FileProblem,
    },
    #[error("{path}:{line}:{column}: {message}")]
    Json {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{path}: record {index} (token {token}): {problem}")]
    Record {
        path: PathBuf,
        index: usize,
        token: String,
        problem: RecordProblem,
    },
    #[error("{path}: {message}")]
    Points { path: PathBuf, message: String },
    #[error(
        "{path}: the `next` links of {} records form a cycle ({}{}); a chain must end",
        tokens.len(),
        tokens.iter().take(6).map(String::as_str).collect::<Vec<_>>().join(" -> "),
        if tokens.len() > 6 { " -> ..." } else { "" }
    )]
    Cycle { path: PathBuf, tokens: Vec<String> },
}

/// What is wrong with one record.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RecordProblem {
    #[error("token appears again (first at record {first})")]
    DuplicateToken { first: usize },
    #[error("field `{field}` names {table} token {token:?}, which is not in {table}.json")]
    DanglingToken {
        field: &'static str,
        table: &'static str,
        token: String,
    },
    #[error("field `{field}`: {source}")]
    Rotation {
        field: &'static str,
        source: RotationError,
    },
    #[error("field `size` must be 3 positive finite numbers [w, l, h], found {0:?}")]
    Size(Vec<f64>),
    #[error("field `camera_intrinsic` must be a 3x3 matrix of finite numbers or [], found {0}")]
    Intrinsic(String),
    #[error(
        "field `camera_intrinsic` {0} is singular or has a non-positive focal length \
         (a camera needs fx > 0, fy > 0 and an invertible matrix)"
    )]
    SingularIntrinsic(String),
    #[error(
        "scene name {name:?} appears again (first at record {first}); splits name scenes, so names must be unique"
    )]
    DuplicateSceneName { name: String, first: usize },
    #[error("field `{field}` {value:?} {problem}")]
    UnconfinedPath {
        field: &'static str,
        value: String,
        problem: crate::files::PathProblem,
    },
    #[error(
        "field `{field}` {value:?} must be a plain name (no `/`, `\\`, `.` or `..`): it becomes part of a file name"
    )]
    NotAPlainName { field: &'static str, value: String },
}

/// Errors building the ego-frame model of one sample.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("sample {0:?} is not in sample.json")]
    UnknownSample(String),
    #[error("sample {sample}: no key-frame sample_data for channel {channel}")]
    MissingChannel {
        sample: String,
        channel: &'static str,
    },
    #[error(
        "sample {sample}: {channel} uses calibrated_sensor {calibrated_sensor}, which has no camera_intrinsic"
    )]
    NotACamera {
        sample: String,
        channel: &'static str,
        calibrated_sensor: String,
    },
    #[error(
        "sample {sample}: {channel} image {filename} is {width} x {height} pixels in sample_data; \
         a camera image needs a positive width and height"
    )]
    CameraSize {
        sample: String,
        channel: &'static str,
        filename: String,
        width: u32,
        height: u32,
    },
    #[error(transparent)]
    Load(#[from] LoadError),
}
