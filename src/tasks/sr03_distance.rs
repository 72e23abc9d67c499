//! SR-03, distance between two indicated objects.
//!
//! Asks: "Please determine the metric distance (in meters) separating the two
//! indicated objects." Each object gets a red arrow in its camera image (one
//! image with two arrows when both are in the same camera).
//!
//! Derivation: the first object is a uniformly drawn candidate (the candidate rule);
//! the second is another object, drawn among candidates in OTHER cameras with
//! probability 0.75 when there are any (so pairs span cameras more often than
//! not), otherwise among the remaining candidates. The answer is the distance
//! between the two 3D box centres, in metres, rounded to 0.1.
//!
//! Example: "... separating the two indicated objects." -> "23.4".

use std::collections::BTreeMap;

use rand::RngExt;

use super::{
    Draft, ObjectTarget, Prompt, Skip, Target, Task, TaskId, TaskInput, TemplateSpec, candidates,
    format,
};

pub struct Sr03;

impl Task for Sr03 {
    fn id(&self) -> TaskId {
        TaskId::Sr03
    }

    fn templates(&self) -> TemplateSpec {
        TemplateSpec {
            question_slots: &[],
            answer_forms: &[("answer", &["distance"])],
        }
    }

    fn draw(&self, input: &TaskInput) -> Result<Draft, Skip> {
        let all = candidates(input.scene, input.config);
        let mut objects: Vec<usize> = all.iter().map(|c| c.object).collect();
        objects.dedup();
        if objects.len() < 2 {
            return Err(if all.is_empty() {
                Skip::NoCandidate
            } else {
                Skip::NoPair
            });
        }
        let mut rng = input.rng(self.id(), "pair");
        let groups: Vec<Option<usize>> = all
            .iter()
            .map(|c| input.config.group_of(&input.scene.objects[c.object]))
            .collect();
        let first = if groups.iter().any(Option::is_none) {
            all[rng.random_range(0..all.len())]
        } else {
            // Balanced: a group alike, then a candidate of it.
            let mut names: Vec<usize> = groups.iter().flatten().copied().collect();
            names.sort_unstable();
            names.dedup();
            let g = names[rng.random_range(0..names.len())];
            let members: Vec<usize> = (0..all.len()).filter(|&i| groups[i] == Some(g)).collect();
            all[members[rng.random_range(0..members.len())]]
        };
        let others: Vec<_> = all
            .iter()
            .filter(|c| c.object != first.object)
            .copied()
            .collect();
        let cross: Vec<_> = others
            .iter()
            .filter(|c| c.camera != first.camera)
            .copied()
            .collect();
        let pool = if !cross.is_empty() && rng.random_bool(input.config.cross_camera_probability) {
            &cross
        } else {
            &others
        };
        let second = pool[rng.random_range(0..pool.len())];

        let target = |c: super::Candidate| {
            ObjectTarget::of(&input.scene.objects[c.object]).map(|mut t| {
                t.camera = Some(c.camera);
                t.box_2d = Some(c.box_2d.to_array());
                t
            })
        };
        let (a, b) = (
            target(first).ok_or(Skip::NoPair)?,
            target(second).ok_or(Skip::NoPair)?,
        );
        let d = ((a.center[0] - b.center[0]).powi(2)
            + (a.center[1] - b.center[1]).powi(2)
            + (a.center[2] - b.center[2]).powi(2))
        .sqrt();
        Ok(Draft {
            question: BTreeMap::new(),
            answer_form: "answer",
            answer: BTreeMap::from([("distance", format::unsigned(d))]),
            prompts: vec![
                Prompt::Arrow {
                    camera: first.camera,
                    box_2d: first.box_2d,
                },
                Prompt::Arrow {
                    camera: second.camera,
                    box_2d: second.box_2d,
                },
            ],
            target: Target::Distance {
                objects: [a, b],
                distance_m: d,
            },
        })
    }
}
