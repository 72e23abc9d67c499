//! SP-03, identify the object cued by an arrow.
//!
//! Asks: "Identify the object cued by the arrow and describe its 3D
//! information." The camera image gets a solid red arrow whose tip is at the
//! centre of the object's 2D box (its visible region in the image), starting
//! outside the box and staying inside the image (see `crate::render`).
//!
//! Derivation: as SP-02 (candidates, seeded k-th choice); the answer is the
//! SP-02 sentence, naming the camera. A pair whose arrow cannot fit is skipped.
//!
//! Example answer: "The object is a truck in the CAM_FRONT, location: (+28.0,
//! 0.0), length: 7.5, width: 2.5, height: 3.2, angles in degree: 0.0."

use std::collections::BTreeMap;

use super::sp02_box_query::{ANSWER_SLOTS, identified, pick_candidate};
use super::{Draft, Prompt, Skip, Task, TaskId, TaskInput, TemplateSpec};

pub struct Sp03;

impl Task for Sp03 {
    fn id(&self) -> TaskId {
        TaskId::Sp03
    }

    fn templates(&self) -> TemplateSpec {
        TemplateSpec {
            question_slots: &[],
            answer_forms: &[("answer", &ANSWER_SLOTS)],
        }
    }

    fn draw(&self, input: &TaskInput) -> Result<Draft, Skip> {
        let (target, camera, rect) = pick_candidate(input, self.id(), 0)?;
        Ok(identified(
            target,
            camera,
            BTreeMap::new(),
            vec![Prompt::Arrow {
                camera,
                box_2d: rect,
            }],
        ))
    }
}
