//! `saqa bench grounding`: for every frame, the GT objects grouped by BEV
//! distance from the ego into [0,15), [15,30), [30,45), [45,inf) m, and one
//! camera-visible object (a candidate of the candidate rule in some camera) drawn
//! uniformly from each non-empty group, seeded by (seed, sample, group); it is
//! asked about in the camera where its 2D box is largest. The question
//! is SP-02's (the paper's phrasing) for that object's box in that camera.
//! (On real nuScenes val the paper's counts were 5,304 / 5,684 / 5,367 / 3,903.)

use std::collections::BTreeMap;

use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

pub use crate::scene::DistanceRange;
use crate::scene::{CameraChannel, DetectionClass, Keyframe};
use crate::tasks::{TaskConfig, TaskId, Templates, candidates, format};

/// The GT box of a benchmark record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundingTarget {
    /// The object's detection class.
    pub class: DetectionClass,
    /// Box centre in the sample's ego frame (x forward, y left, z up), metres.
    pub center: [f64; 3],
    /// Box length, width and height, metres.
    pub size_lwh: [f64; 3],
    /// Heading in degrees, counter-clockwise from the ego's +x axis, in (-180, 180].
    pub yaw_deg: f64,
}

/// One benchmark record (other tools read these fields).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundingRecord {
    /// `GR-<sample_token>-<range>`: one record per frame and distance group.
    pub id: String,
    /// The nuScenes sample (keyframe) the question is about.
    pub sample_token: String,
    /// The nuScenes `sample_annotation` token of the target object.
    pub annotation_token: String,
    /// The camera the question points into (e.g. `CAM_FRONT`): of the cameras where the object is
    /// a candidate, the one where its 2D box is largest.
    pub camera: CameraChannel,
    /// The object's 2D box in `camera`, `[x1, y1, x2, y2]` in pixels (the question rounds them).
    pub box_2d: [f64; 4],
    /// "0-15", "15-30", "30-45" or "45-inf".
    pub range: DistanceRange,
    /// The SP-02 question (the paper's phrasing) for `box_2d` in `camera`.
    pub question: String,
    /// The reference answer: the SP-02 sentence for the GT box, in the paper's phrasing.
    pub answer: String,
    /// The GT box that `saqa eval grounding` scores predictions against.
    pub target: GroundingTarget,
}

/// The benchmark records of one frame, in range order.
pub fn frame_records(
    scene: &Keyframe,
    seed: u64,
    templates: &Templates,
    config: &TaskConfig,
) -> Vec<GroundingRecord> {
    let mut groups: BTreeMap<DistanceRange, Vec<crate::tasks::Candidate>> = BTreeMap::new();
    for c in candidates(scene, config) {
        let o = &scene.objects[c.object];
        let d = o.box_in_ego.center.x.hypot(o.box_in_ego.center.y);
        groups.entry(DistanceRange::of(d)).or_default().push(c);
    }
    let t = templates.of(TaskId::Sp02);
    let mut out = Vec::new();
    for (range, members) in groups {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(crate::seed::hash64(&[
            &seed.to_string(),
            &scene.sample_token,
            "grounding",
            range.name(),
        ]));
        // Uniform over the group's objects (not over object-camera pairs, which
        // would favour objects seen by two cameras); the object's camera is the
        // one where its 2D box is largest.
        let mut objects: Vec<usize> = members.iter().map(|m| m.object).collect();
        objects.dedup();
        let pick = objects[rng.random_range(0..objects.len())];
        let Some(&crate::tasks::Candidate {
            object: i,
            camera,
            box_2d: rect,
        }) = members.iter().filter(|m| m.object == pick).max_by(|a, b| {
            (a.box_2d.width() * a.box_2d.height())
                .total_cmp(&(b.box_2d.width() * b.box_2d.height()))
                .then(b.camera.cmp(&a.camera))
        })
        else {
            continue;
        };
        let o = &scene.objects[i];
        let Some(class) = o.class else { continue };
        let b = &o.box_in_ego;
        let target = GroundingTarget {
            class,
            center: [b.center.x, b.center.y, b.center.z],
            size_lwh: b.size_lwh,
            yaw_deg: b.yaw_rad().to_degrees(),
        };
        let q = BTreeMap::from([
            ("camera", camera.name().to_string()),
            ("x1", format::pixel(rect.x1)),
            ("y1", format::pixel(rect.y1)),
            ("x2", format::pixel(rect.x2)),
            ("y2", format::pixel(rect.y2)),
        ]);
        out.push(GroundingRecord {
            id: format!("GR-{}-{range}", scene.sample_token),
            sample_token: scene.sample_token.clone(),
            annotation_token: o.annotation.to_string(),
            camera,
            box_2d: rect.to_array(),
            range,
            question: t.questions[0].fill(&q),
            answer: crate::tasks::sp02_answer(
                templates,
                camera.name(),
                class,
                target.center,
                target.size_lwh,
                target.yaw_deg,
            ),
            target,
        });
    }
    out
}
/// The grounding benchmark of `samples` (sample tokens, in order): each
/// frame's [`frame_records`], built in parallel, in sample order.
pub fn benchmark(
    db: &crate::nuscenes::NuScenes,
    samples: &[String],
    seed: u64,
    templates: &Templates,
    config: &TaskConfig,
) -> Result<Vec<GroundingRecord>, crate::nuscenes::SceneError> {
    use rayon::prelude::*;
    let per_frame = samples
        .par_iter()
        .map(|t| {
            Ok(frame_records(
                &db.build_keyframe(t, crate::nuscenes::KeyframeOptions::default())?,
                seed,
                templates,
                config,
            ))
        })
        .collect::<Result<Vec<_>, crate::nuscenes::SceneError>>()?;
    Ok(per_frame.into_iter().flatten().collect())
}
