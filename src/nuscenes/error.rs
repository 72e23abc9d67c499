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
    #[error(transparent)]
    Load(#[from] LoadError),
}
