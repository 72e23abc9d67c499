//! The QA record: one line of `qa.jsonl`. Other tools (eval, stats, show,
//! training code) read these fields; fields are only ever added.

use serde::{Deserialize, Serialize};

pub use crate::render::PromptGeometry;
use crate::scene::CameraChannel;
use crate::tasks::{Target, TaskId};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QaRecord {
    /// `<TASK>-<sample_token>-<k>`: stable across runs with the same seed.
    pub id: String,
    pub task: TaskId,
    pub sample_token: String,
    pub scene: String,
    /// Keyframe timestamp, microseconds.
    pub timestamp: i64,
    /// The six cameras as the model sees them, in CAM_FRONT, CAM_FRONT_RIGHT,
    /// CAM_FRONT_LEFT, CAM_BACK, CAM_BACK_LEFT, CAM_BACK_RIGHT order.
    pub images: Vec<ImageRef>,
    pub question: String,
    pub answer: String,
    pub target: Target,
}

/// One camera image of a record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageRef {
    pub camera: CameraChannel,
    /// `rendered: false`: the original image, relative to the dataroot.
    /// `rendered: true`: the image with its prompts drawn, relative to the
    /// folder holding `qa.jsonl` (`images/<id>_<CAM>.jpg`).
    /// `rendered: false` with `prompts` (`--no-images`): the original image,
    /// on which the prompts are still to be drawn.
    pub path: String,
    pub rendered: bool,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub prompts: Vec<PromptGeometry>,
}
