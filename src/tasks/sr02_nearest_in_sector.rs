//! SR-02, nearest object in a direction.
//!
//! Asks: "What is the nearest object in the front left direction?"
//!
//! Derivation: the four sectors are relative to the ego heading: front is
//! x >= 0, left is y >= 0 (ego frame). Draw k takes the k-th non-empty sector
//! of a seeded permutation; the answer is the observable object (detection
//! class, >= 1 lidar point) with the smallest BEV Euclidean distance from the
//! ego origin in it (ties by annotation token).
//!
//! Answer: the SP-02 sentence with the direction instead of a camera, and
//! the object's heading relative to the ego: "same direction as you" (|yaw| <=
//! 45 deg), "opposite direction to you" (|yaw| >= 135 deg), else
//! "perpendicular to you". Example: "The object is a car in the front left,
//! same direction as you, location: (+12.3, +4.5), length: 4.5, width: 1.9,
//! height: 1.6, angles in degree: -3.2."

use std::collections::BTreeMap;

use super::{
    Draft, OBJECT_SLOTS, ObjectTarget, Sector, Skip, Target, Task, TaskId, TaskInput, TemplateSpec,
    is_observable, object_slots,
};

pub struct Sr02;

const ANSWER_SLOTS: [&str; 9] = [
    "direction",
    "heading",
    "class",
    "x",
    "y",
    "length",
    "width",
    "height",
    "yaw",
];

/// An object's heading relative to the ego, as SR-02's answers write it:
/// "same direction as you" (|yaw| <= 45 deg), "opposite direction to you"
/// (|yaw| >= 135 deg), else "perpendicular to you".
pub fn heading_words(yaw_deg: f64) -> &'static str {
    let a = yaw_deg.abs();
    if a <= 45.0 {
        "same direction as you"
    } else if a >= 135.0 {
        "opposite direction to you"
    } else {
        "perpendicular to you"
    }
}

impl Task for Sr02 {
    fn id(&self) -> TaskId {
        TaskId::Sr02
    }

    fn templates(&self) -> TemplateSpec {
        TemplateSpec {
            question_slots: &["direction"],
            answer_forms: &[("answer", &ANSWER_SLOTS)],
        }
    }

    fn draw(&self, input: &TaskInput) -> Result<Draft, Skip> {
        let mut nearest: BTreeMap<Sector, (f64, ObjectTarget)> = BTreeMap::new();
        for o in input.scene.objects.iter().filter(|o| is_observable(o)) {
            let Some(t) = ObjectTarget::of(o) else {
                continue;
            };
            let (x, y) = (t.center[0], t.center[1]);
            let d = x.hypot(y);
            let sector = Sector::of(x, y);
            // Objects are in annotation-token order, so a strict `<` keeps the first on ties.
            if nearest.get(&sector).is_none_or(|(best, _)| d < *best) {
                nearest.insert(sector, (d, t));
            }
        }
        if nearest.is_empty() {
            return Err(Skip::NoObject);
        }
        let sectors: Vec<Sector> = nearest.keys().copied().collect();
        // Balanced, the sectors are grouped by their nearest object.
        let groups: Vec<Option<usize>> = sectors
            .iter()
            .map(|s| {
                let t = &nearest[s].1;
                input
                    .config
                    .balance
                    .group(t.class, [t.center[0], t.center[1]])
            })
            .collect();
        let sector = sectors[input.kth_choice_in_groups(self.id(), &groups)?];
        let (distance, object) = nearest.remove(&sector).ok_or(Skip::NoObject)?;
        let mut answer = BTreeMap::from([
            ("direction", sector.words().to_string()),
            ("heading", heading_words(object.yaw_deg).to_string()),
        ]);
        object_slots(&object, &mut answer);
        debug_assert!(OBJECT_SLOTS.iter().all(|s| answer.contains_key(s)));
        Ok(Draft {
            question: BTreeMap::from([("direction", sector.words().to_string())]),
            answer_form: "answer",
            answer,
            prompts: Vec::new(),
            target: Target::NearestInSector {
                sector,
                object,
                distance_m: distance,
            },
        })
    }
}
