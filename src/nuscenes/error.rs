//! Errors of the nuScenes reader: each names the file and the record.

use std::path::PathBuf;

use crate::geometry::RotationError;

/// Errors loading a nuScenes database ([`NuScenes::load`](super::NuScenes::load)) or a
/// lidar sweep ([`read_pcd_bin`](super::read_pcd_bin)).
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// A file could not be read, or its JSON not parsed.
    #[error(transparent)]
    File(#[from] crate::files::FileError),
    /// The version is not the name of a folder in the dataroot (a path:
    /// absolute, with a separator, `.` or `..`), so its tables and their
    /// cache would be read and written outside the dataroot.
    #[error(
        "version {version:?}: give the name of a version folder inside the dataroot (such as \
         v1.0-mini or v1.0-trainval), not a path; to read tables elsewhere, pass their parent as the dataroot"
    )]
    Version {
        /// The version as given.
        version: String,
    },
    /// A `TABLE.json` file is not in the version folder (`dir` is that folder, `table` the
    /// missing table's name).
    #[error(
        "{dir}: missing table {table}.json (a nuScenes version folder holds all 13 tables: {all})",
        all = super::tables::TABLE_NAMES.join(", ")
    )]
    MissingTable {
        /// The version folder, `DATAROOT/VERSION`.
        dir: PathBuf,
        /// The missing table's name, e.g. `sample`.
        table: &'static str,
    },
    /// A table file or sweep is not a regular file: missing (for a sweep), a folder, a
    /// symbolic link loop, a FIFO or device, or unreadable.
    #[error("{path}: {problem}")]
    NotAFile {
        /// The path that should be a regular file.
        path: PathBuf,
        /// What is there instead.
        problem: crate::files::FileProblem,
    },
    /// A record parsed but is refused: see [`RecordProblem`].
    #[error("{path}: record {index} (token {token}): {problem}")]
    Record {
        /// The table file holding the record.
        path: PathBuf,
        /// Position of the record in the file's array, counted from 0.
        index: usize,
        /// Token of the record.
        token: String,
        /// What is wrong with the record.
        problem: RecordProblem,
    },
    /// A `.pcd.bin` sweep is not a whole number of 20-byte points (`path` is the sweep,
    /// `message` gives the file's length).
    #[error("{path}: {message}")]
    Points {
        /// The sweep file.
        path: PathBuf,
        /// What is wrong with its length.
        message: String,
    },
    /// The `next` links of `sample.json` or `sample_annotation.json` loop, so a chain never
    /// ends (`path` is the table, `tokens` the tokens of the loop's records, in link order).
    #[error(
        "{path}: the `next` links of {} records form a cycle ({}{}); a chain must end",
        tokens.len(),
        tokens.iter().take(6).map(String::as_str).collect::<Vec<_>>().join(" -> "),
        if tokens.len() > 6 { " -> ..." } else { "" }
    )]
    Cycle {
        /// The table whose links loop.
        path: PathBuf,
        /// Tokens of the records on the loop, in link order.
        tokens: Vec<String>,
    },
}

/// What is wrong with one record.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RecordProblem {
    /// The token was already used by an earlier record of the same table (`first` is that
    /// record's position, counted from 0).
    #[error("token appears again (first at record {first})")]
    DuplicateToken {
        /// Position of the first record with the token, counted from 0.
        first: usize,
    },
    /// A required reference names a token that is not in the table it refers to.
    #[error("field `{field}` names {table} token {token:?}, which is not in {table}.json")]
    DanglingToken {
        /// The referencing field, e.g. `sample_token`.
        field: &'static str,
        /// The table the field refers to, e.g. `sample`.
        table: &'static str,
        /// The token that is not in that table.
        token: String,
    },
    /// A pose field is not a valid translation (3 finite numbers) or rotation quaternion.
    #[error("field `{field}`: {source}")]
    Rotation {
        /// `translation` or `rotation`.
        field: &'static str,
        /// Why the value was refused.
        source: RotationError,
    },
    /// A box `size` is not 3 positive finite numbers; holds the numbers found.
    #[error("field `size` must be 3 positive finite numbers [w, l, h], found {0:?}")]
    Size(Vec<f64>),
    /// `camera_intrinsic` is neither `[]` nor a 3x3 matrix of finite numbers; holds the value
    /// found, as text.
    #[error("field `camera_intrinsic` must be a 3x3 matrix of finite numbers or [], found {0}")]
    Intrinsic(String),
    /// `camera_intrinsic` is a 3x3 matrix but no usable camera: singular, or `fx` or `fy` not
    /// positive; holds the matrix, as text.
    #[error(
        "field `camera_intrinsic` {0} is singular or has a non-positive focal length \
         (a camera needs fx > 0, fy > 0 and an invertible matrix)"
    )]
    SingularIntrinsic(String),
    /// Two scenes have the same name (`name`; `first` is the position of the first, counted
    /// from 0).
    #[error(
        "scene name {name:?} appears again (first at record {first}); splits name scenes, so names must be unique"
    )]
    DuplicateSceneName {
        /// The repeated scene name.
        name: String,
        /// Position of the first scene with the name, counted from 0.
        first: usize,
    },
    /// A relative path (`sample_data.filename`) is empty, absolute or has a `..` component,
    /// so it could leave the dataroot.
    #[error("field `{field}` {value:?} {problem}")]
    UnconfinedPath {
        /// The field holding the path.
        field: &'static str,
        /// The path found.
        value: String,
        /// Why the path is refused.
        problem: crate::files::PathProblem,
    },
    /// A value that becomes part of a file name (`log.location`, a sample token) is empty,
    /// `.` or `..`, or has a `/`, `\` or NUL (`field` names the field, `value` holds it).
    #[error(
        "field `{field}` {value:?} must be a plain name (no `/`, `\\`, `.` or `..`): it becomes part of a file name"
    )]
    NotAPlainName {
        /// The field holding the value: `location` or `token`.
        field: &'static str,
        /// The value found.
        value: String,
    },
}

/// Errors building the ego-frame model of one sample.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The sample token passed in is not in `sample.json`; holds that token.
    #[error("sample {0:?} is not in sample.json")]
    UnknownSample(String),
    /// The sample has no key-frame sample_data on a channel the model needs (`LIDAR_TOP`).
    #[error("sample {sample}: no key-frame sample_data for channel {channel}")]
    MissingChannel {
        /// Token of the sample.
        sample: String,
        /// The missing channel.
        channel: &'static str,
    },
    /// A camera channel's key frame uses a calibrated_sensor with an empty
    /// `camera_intrinsic` (a record for a lidar or radar).
    #[error(
        "sample {sample}: {channel} uses calibrated_sensor {calibrated_sensor}, which has no camera_intrinsic"
    )]
    NotACamera {
        /// Token of the sample.
        sample: String,
        /// The camera channel, e.g. `CAM_FRONT`.
        channel: &'static str,
        /// Token of the calibrated_sensor record that lacks the intrinsic.
        calibrated_sensor: String,
    },
    /// A camera key frame has a zero image width or height in sample_data.
    #[error(
        "sample {sample}: {channel} image {filename} is {width} x {height} pixels in sample_data; \
         a camera image needs a positive width and height"
    )]
    CameraSize {
        /// Token of the sample.
        sample: String,
        /// The camera channel, e.g. `CAM_FRONT`.
        channel: &'static str,
        /// The image file, relative to the dataroot.
        filename: String,
        /// Image width in pixels, as sample_data records it.
        width: u32,
        /// Image height in pixels, as sample_data records it.
        height: u32,
    },
    /// Reading the lidar sweep's `.pcd.bin` failed.
    #[error(transparent)]
    Load(#[from] LoadError),
}
