//! SP-04, identify the object in a masked region.
//!
//! Asks: "Identify the object in the masked region and describe its 3D
//! information." The object's 2D box is filled in the camera image, so the
//! answer has to come from LiDAR.
//!
//! Derivation: as SP-02, among candidates with at least
//! `min_lidar_pts_masked` (default 5) lidar points, so the question is
//! answerable from the point cloud; uncounted objects (Lyft) are excluded.
//!
//! Example answer: "The object is a car in the CAM_FRONT_RIGHT, location:
//! (+10.0, -3.5), length: 4.6, width: 1.9, height: 1.6, angles in degree: 0.0."

use std::collections::BTreeMap;

use super::sp02_box_query::{ANSWER_SLOTS, identified, pick_candidate};
use super::{Draft, Prompt, Skip, Task, TaskId, TaskInput, TemplateSpec};

pub struct Sp04;

impl Task for Sp04 {
    fn id(&self) -> TaskId {
        TaskId::Sp04
    }

    fn templates(&self) -> TemplateSpec {
        TemplateSpec {
            question_slots: &[],
            answer_forms: &[("answer", &ANSWER_SLOTS)],
        }
    }

    fn draw(&self, input: &TaskInput) -> Result<Draft, Skip> {
        let min = input.config.min_lidar_pts_masked.max(1);
        let (target, camera, rect) = pick_candidate(input, self.id(), min)?;
        Ok(identified(
            target,
            camera,
            BTreeMap::new(),
            vec![Prompt::Mask {
                camera,
                box_2d: rect,
            }],
        ))
    }
}
