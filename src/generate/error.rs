//! Why a generation run failed ([`GenerateError`]).

use std::path::{Path, PathBuf};

use crate::nuscenes::SceneError;
use crate::openlane::OpenLaneError;

/// Why a generation run failed.
#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    /// A file or folder could not be written (or a record could not be serialised into it).
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A sample's scene could not be built from the nuScenes tables.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// An OpenLane-V2 frame could not be read.
    #[error(transparent)]
    OpenLane(#[from] OpenLaneError),
    /// A camera image could not be read or decoded (`path`: the image), or a rendered one not
    /// encoded as JPEG (`path`: its file name).
    #[error("{}: {message}", path.display())]
    Image {
        /// The camera image read, or the rendered image's file name.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The output folder cannot be used, locked or replaced.
    #[error(transparent)]
    Folder(#[from] crate::output::FolderError),
    /// The run's settings are not usable (a repeated task, a draw count out of range).
    #[error("{0}")]
    Config(String),
    /// A trainer layout's image path does not lead to its file from the layout's root.
    #[error(
        "the image path {written:?} does not resolve from the image root (it is {}, no such file); \
         is OUT reached through a symbolic link? Use --image-root absolute, or OUT's real path",
        physical.display()
    )]
    Unresolved {
        /// The path as the layout writes it.
        written: String,
        /// Where the file system takes it.
        physical: PathBuf,
    },
}

impl From<crate::source::SourceError> for GenerateError {
    fn from(e: crate::source::SourceError) -> Self {
        match e {
            crate::source::SourceError::Scene(e) => GenerateError::Scene(e),
            crate::source::SourceError::OpenLane(e) => GenerateError::OpenLane(e),
        }
    }
}

impl From<crate::output::OutputError> for GenerateError {
    fn from(e: crate::output::OutputError) -> Self {
        GenerateError::Io {
            path: e.path,
            source: e.source,
        }
    }
}

/// A file or folder of the run that could not be written.
pub(super) fn io_err(path: &Path, source: std::io::Error) -> GenerateError {
    GenerateError::Io {
        path: path.to_path_buf(),
        source,
    }
}
