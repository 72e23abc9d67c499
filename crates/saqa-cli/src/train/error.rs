//! Why `saqa train` could not train or write what it trained.

use std::path::PathBuf;

/// Why a training run could not be made or written.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The bundled templates.
    #[error(transparent)]
    Templates(#[from] saqa::tasks::TemplateError),
    /// A keyframe could not be built.
    #[error(transparent)]
    Scene(#[from] saqa::nuscenes::SceneError),
    /// A camera image could not be read.
    #[error(transparent)]
    Image(#[from] saqa::render::CameraImageError),
    /// A candle operation failed.
    #[error("the model: {0}")]
    Model(#[from] candle_core::Error),
    /// The output folder could not be made.
    #[error("{}: {source}", path.display())]
    Folder {
        /// The folder.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A sweep could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// An output file could not be written.
    #[error(transparent)]
    Write(#[from] saqa::output::OutputError),
    /// A record or picture could not be encoded.
    #[error("encoding a record or picture: {0}")]
    Encode(String),
    /// A benchmark record names a camera its frame does not have.
    #[error("{id}: the frame has no camera {camera}")]
    NoCamera {
        /// The record's id.
        id: String,
        /// The camera it names.
        camera: String,
    },
    /// The training (or held-out) scenes give nothing to train (or score) on.
    #[error("no prompts in scenes {scenes:?} (no observable object of a known class)")]
    NoPrompts {
        /// The scenes.
        scenes: Vec<String>,
    },
}

impl From<serde_json::Error> for TrainError {
    fn from(e: serde_json::Error) -> Self {
        TrainError::Encode(e.to_string())
    }
}

impl From<image::ImageError> for TrainError {
    fn from(e: image::ImageError) -> Self {
        TrainError::Encode(e.to_string())
    }
}
