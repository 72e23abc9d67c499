//! SP-01, drivable area.
//!
//! Asks whether a potential future position is drivable: "For a potential
//! future position at (x, y), is it in a drivable area?"
//!
//! Derivation: (x, y) is drawn uniformly in 5 <= x <= 20, -5 <= y <= 5 m of
//! the ego frame and rounded to 0.1 as written; the answer is computed for
//! the written point. The drivable area is the union of the lane centerlines
//! buffered by 1.75 m, so the point is drivable exactly when its BEV distance
//! to some centerline polyline is at most 1.75 m (exact point-to-polyline
//! distance; no buffered polygon is built). Samples without lanes are skipped.
//!
//! Example: "For a potential future position at (+12.3, -1.5), is it in a
//! drivable area?" -> "Yes".

use std::collections::BTreeMap;

use rand::RngExt;

use super::{Draft, Skip, Target, Task, TaskId, TaskInput, TemplateSpec, format};
use crate::geometry::distance_to_polyline;

pub struct Sp01;

impl Task for Sp01 {
    fn id(&self) -> TaskId {
        TaskId::Sp01
    }

    fn templates(&self) -> TemplateSpec {
        TemplateSpec {
            question_slots: &["x", "y"],
            answer_forms: &[("answer", &["yes_no"])],
        }
    }

    fn draw(&self, input: &TaskInput) -> Result<Draft, Skip> {
        let lanes = &input.scene.lanes;
        if lanes.is_empty() {
            return Err(Skip::NoLanes);
        }
        let mut rng = input.rng(self.id(), "point");
        let x = format::round1(rng.random_range(5.0..=20.0));
        let y = format::round1(rng.random_range(-5.0..=5.0));
        let distance = lanes
            .iter()
            .map(|l| {
                let line: Vec<[f64; 2]> = l.points_in_ego.iter().map(|p| [p.x, p.y]).collect();
                distance_to_polyline([x, y], &line)
            })
            .fold(f64::INFINITY, f64::min);
        let drivable = distance <= input.config.lane_half_width_m;
        Ok(Draft {
            question: BTreeMap::from([("x", format::signed(x)), ("y", format::signed(y))]),
            answer_form: "answer",
            answer: BTreeMap::from([("yes_no", if drivable { "Yes" } else { "No" }.to_string())]),
            prompts: Vec::new(),
            target: Target::DrivablePoint {
                point: [x, y],
                drivable,
                distance_to_lane_m: distance,
            },
        })
    }
}
