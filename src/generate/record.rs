//! The QA record: one line of `qa.jsonl`. Other tools (eval, stats, show,
//! training code) read these fields; fields are only ever added.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use crate::render::PromptGeometry;
use crate::scene::CameraChannel;
use crate::tasks::{Target, TaskId};

/// One SA-QA pair as written to `qa.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QaRecord {
    /// `<TASK>-<sample_token>-<k>`: stable across runs with the same seed.
    pub id: String,
    /// The task that made it.
    pub task: TaskId,
    /// The nuScenes sample (keyframe) it was drawn from.
    pub sample_token: String,
    /// The scene's name (e.g. `scene-0061`).
    pub scene: String,
    /// Keyframe timestamp, microseconds.
    #[serde(rename = "timestamp")]
    pub timestamp_us: i64,
    /// The six cameras as the model sees them, in CAM_FRONT, CAM_FRONT_RIGHT,
    /// CAM_FRONT_LEFT, CAM_BACK, CAM_BACK_LEFT, CAM_BACK_RIGHT order.
    pub images: Vec<ImageRef>,
    /// The question, in one of the task's phrasings (chosen by seed).
    pub question: String,
    /// The reference answer, in one of its answer form's phrasings (chosen by seed).
    pub answer: String,
    /// The numbers behind the answer, which evaluation grades.
    pub target: Target,
}

/// One camera image of a record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageRef {
    /// Which of the six cameras this is.
    pub camera: CameraChannel,
    /// `rendered: false`: the original image, relative to the dataroot.
    /// `rendered: true`: the image with its prompts drawn, relative to the
    /// folder holding `qa.jsonl` (`images/<id>_<CAM>.jpg`).
    /// `rendered: false` with `prompts` (`--no-images`): the original image,
    /// on which the prompts are still to be drawn.
    pub path: String,
    /// Whether `path` is an image with the prompts drawn, written by saqa.
    pub rendered: bool,
    /// The prompts drawn on this image (or, with `--no-images`, to draw), in pixels; empty when
    /// none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub prompts: Vec<PromptGeometry>,
}

impl ImageRef {
    /// The file this image is: `path` under `qa_dir` (the folder of the
    /// record's `qa.jsonl`) when rendered, under the dataroot otherwise. A
    /// path that would leave its root is refused, never joined.
    pub fn file(
        &self,
        qa_dir: &Path,
        dataroot: &Path,
    ) -> Result<PathBuf, crate::files::PathProblem> {
        crate::files::confined(&self.path)?;
        let root = if self.rendered { qa_dir } else { dataroot };
        Ok(root.join(&self.path))
    }
}
