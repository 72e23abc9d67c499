//! SR-04, future position of an object.
//!
//! Asks: "What is the future position of the object at (x, y) after T
//! second?"
//!
//! Derivation: the choices are (observable object, step) pairs where the
//! object's instance has an annotation T = 0.5 * step seconds later (steps 1..6,
//! keyframes are 2 Hz; the future keyframe within 0.25 s of T is taken). Draw
//! k takes the k-th pair of a seeded permutation. (x, y) is the object's
//! current BEV centre; the answer is the future annotation's centre moved into
//! the CURRENT ego frame (not the future one).
//!
//! Example: "What is the future position of the object at (+10.0, -3.5) after
//! 1.5 second?" -> "(+23.5, -3.5)".

use std::collections::BTreeMap;

use super::{
    Draft, ObjectTarget, Skip, Target, Task, TaskId, TaskInput, TemplateSpec, format, is_observable,
};

pub struct Sr04;

impl Task for Sr04 {
    fn id(&self) -> TaskId {
        TaskId::Sr04
    }

    fn templates(&self) -> TemplateSpec {
        TemplateSpec {
            question_slots: &["x", "y", "t"],
            answer_forms: &[("answer", &["x", "y"])],
        }
    }

    fn draw(&self, input: &TaskInput) -> Result<Draft, Skip> {
        // (object index, step, future index)
        let mut choices = Vec::new();
        for (i, o) in input.scene.objects.iter().enumerate() {
            if !is_observable(o) {
                continue;
            }
            for step in 1..=input.config.max_future_steps {
                let t_us = i64::from(step) * 500_000;
                let best = o
                    .future
                    .iter()
                    .enumerate()
                    .min_by_key(|(_, f)| (f.dt_us - t_us).abs())
                    .filter(|(_, f)| (f.dt_us - t_us).abs() <= 250_000);
                if let Some((fi, _)) = best {
                    choices.push((i, step, fi));
                }
            }
        }
        if choices.is_empty() {
            return Err(Skip::NoFuture);
        }
        let groups: Vec<Option<usize>> = choices
            .iter()
            .map(|&(i, _, _)| input.config.group_of(&input.scene.objects[i]))
            .collect();
        let (i, step, fi) = choices[input.kth_choice_in_groups(self.id(), &groups)?];
        let o = &input.scene.objects[i];
        let future = &o.future[fi];
        let object = ObjectTarget::of(o).ok_or(Skip::NoFuture)?;
        let position = [future.box_in_ego.center.x, future.box_in_ego.center.y];
        let dt_s = f64::from(step) * 0.5;
        Ok(Draft {
            question: BTreeMap::from([
                ("x", format::signed(object.center[0])),
                ("y", format::signed(object.center[1])),
                ("t", format::unsigned(dt_s)),
            ]),
            answer_form: "answer",
            answer: BTreeMap::from([
                ("x", format::signed(position[0])),
                ("y", format::signed(position[1])),
            ]),
            prompts: Vec::new(),
            target: Target::FuturePosition {
                object,
                dt_s,
                future_annotation_token: future.annotation.to_string(),
                position,
            },
        })
    }
}
