//! SP-02, identify the object in a 2D box.
//!
//! Asks to identify the object in a camera's pixel box and describe it in
//! 3D: "Identify the object in <CAM_FRONT, 1207, 478, 1226, 514> and describe
//! its 3D information." (box corners rounded to whole pixels).
//!
//! Derivation: every annotation is projected into the six cameras (2D boxes as
//! nuscenes-devkit computes them); the candidates (the book's
//! `docs/src/conventions.md`: box at least 16 px a side, visibility >= 2
//! when known, >= 1 lidar point, a detection class) are ordered by (annotation token, camera) and draw k takes
//! the k-th of a seeded permutation, so the draws of one sample are distinct.
//!
//! Example answer: "The object is a car in the CAM_FRONT, location: (+18.6,
//! -0.2), length: 4.6, width: 1.9, height: 1.6, angles in degree: -3.2."
//! (ego frame; yaw counter-clockwise from the ego's heading).

use std::collections::BTreeMap;

use super::{
    Candidate, Draft, OBJECT_SLOTS, ObjectTarget, Prompt, Skip, Target, Task, TaskId, TaskInput,
    TemplateSpec, Templates, box_slots, candidates, format, object_slots,
};
use crate::geometry::Rect;
use crate::scene::CameraChannel;

pub struct Sp02;

pub(super) const ANSWER_SLOTS: [&str; 8] = [
    "camera", "class", "x", "y", "length", "width", "height", "yaw",
];

impl Task for Sp02 {
    fn id(&self) -> TaskId {
        TaskId::Sp02
    }

    fn templates(&self) -> TemplateSpec {
        TemplateSpec {
            question_slots: &["camera", "x1", "y1", "x2", "y2"],
            answer_forms: &[("answer", &ANSWER_SLOTS)],
        }
    }

    fn draw(&self, input: &TaskInput) -> Result<Draft, Skip> {
        let (target, camera, rect) = pick_candidate(input, self.id(), 0)?;
        let question = BTreeMap::from([
            ("camera", camera.name().to_string()),
            ("x1", format::pixel(rect.x1)),
            ("y1", format::pixel(rect.y1)),
            ("x2", format::pixel(rect.x2)),
            ("y2", format::pixel(rect.y2)),
        ]);
        Ok(identified(target, camera, question, Vec::new()))
    }
}

/// Draw k among the candidates with at least `min_lidar_pts` points.
pub(super) fn pick_candidate(
    input: &TaskInput,
    task: TaskId,
    min_lidar_pts: u32,
) -> Result<(ObjectTarget, CameraChannel, Rect), Skip> {
    let scene = input.scene;
    let all = candidates(scene, input.config);
    if all.is_empty() {
        return Err(Skip::NoCandidate);
    }
    let eligible: Vec<_> = all
        .into_iter()
        .filter(|c| {
            min_lidar_pts == 0
                || scene.objects[c.object]
                    .num_lidar_pts
                    .is_some_and(|n| n >= min_lidar_pts)
        })
        .collect();
    if eligible.is_empty() {
        return Err(Skip::NoLidarCandidate);
    }
    let Candidate {
        object: i,
        camera,
        box_2d: rect,
    } = {
        let groups: Vec<Option<usize>> = eligible
            .iter()
            .map(|c| input.config.group_of(&scene.objects[c.object]))
            .collect();
        eligible[input.kth_choice_in_groups(task, &groups)?]
    };
    let mut target = ObjectTarget::of(&scene.objects[i]).ok_or(Skip::NoCandidate)?;
    target.camera = Some(camera);
    target.box_2d = Some(rect.to_array());
    Ok((target, camera, rect))
}

/// The SP-02 style answer for an identified object.
pub(super) fn identified(
    target: ObjectTarget,
    camera: CameraChannel,
    question: BTreeMap<&'static str, String>,
    prompts: Vec<Prompt>,
) -> Draft {
    let mut answer = BTreeMap::from([("camera", camera.name().to_string())]);
    object_slots(&target, &mut answer);
    debug_assert!(OBJECT_SLOTS.iter().all(|s| answer.contains_key(s)));
    Draft {
        question,
        answer_form: "answer",
        answer,
        prompts,
        target: Target::Object { object: target },
    }
}

/// The SP-02 answer sentence for an object (class and 3D box) seen in `camera`: the templates'
/// first (the paper's) phrasing, as `saqa bench grounding` writes it and as a
/// model's grounding predictions are written for `saqa eval grounding`.
pub fn sp02_answer(
    templates: &Templates,
    camera: &str,
    class: crate::scene::DetectionClass,
    center: [f64; 3],
    size_lwh: [f64; 3],
    yaw_deg: f64,
) -> String {
    let mut slots = BTreeMap::new();
    box_slots(class, center, size_lwh, yaw_deg, &mut slots);
    slots.insert("camera", camera.to_string());
    // Templates are checked at load: SP-02 has its "answer" form.
    templates
        .of(TaskId::Sp02)
        .answers
        .get("answer")
        .and_then(|t| t.first())
        .map(|t| t.fill(&slots))
        .unwrap_or_default()
}
