//! The eight SA-QA tasks: a [`Task`] trait, one file per task, and one
//! registry mapping the stable ids (`SP-01` ... `SR-04`) to them.
//!
//! Every pair is made from one keyframe's ground truth by rule, and every
//! draw is seeded: the same (seed, sample, task, k) gives the same pair on
//! any machine and thread count. Tasks read only the [`Keyframe`]; they never
//! learn which dataset it came from.
//!
//! Which objects a task may name: objects of the 10 detection classes. Tasks
//! that point into an image (SP-02/03/04, SR-03) use the candidate rule (the
//! book's `docs/src/conventions.md`); tasks about the BEV scene (SR-01, SR-02,
//! SR-04) use "observable" objects: a detection class and at least one lidar point (or
//! an uncounted one), since a model cannot be asked about what no sensor saw.
//!
//! # Adding a task
//! 1. Add a file `src/tasks/<id>.rs` that opens with what it asks, how the answer is
//!    derived, and an example, and declare it below.
//! 2. Implement [`Task`]: its template slots and `draw`.
//! 3. Add its line to the task table in `registry.rs` (code, variant, type): that makes
//!    the [`TaskId`] variant, its code, its registry entry and its bundled templates; and
//!    add `templates/<CODE>.json` (the paper's phrasing first).
//! 4. Add its golden snapshot and a property test re-deriving its answer.

mod candidates;
mod draws;
pub mod format;
mod registry;
mod settings;
mod slots;
mod sp01_drivable;
mod sp02_box_query;
mod sp03_arrow;
mod sp04_mask;
mod sr01_lane_objects;
mod sr02_nearest_in_sector;
mod sr03_distance;
mod sr04_future_position;
mod target;
mod templates;

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

pub use candidates::{Candidate, candidates, is_observable};
pub use draws::{
    DEFAULT_PER_SAMPLE, MAX_PER_SAMPLE, check_per_sample, check_per_task, check_task_list,
    draws_of, parse_per_sample, parse_task_list,
};
pub use registry::{TaskId, registry, task};
pub use settings::{DrivableRule, SP01_TRIES, TargetBalance, TaskConfig, check_sp01_settings};
pub use slots::{OBJECT_SLOTS, box_slots, object_slots};
pub use sp02_box_query::sp02_answer;
pub use sr01_lane_objects::describe as describe_object;
pub use sr02_nearest_in_sector::heading_words;
pub use target::{ObjectTarget, Sector, Target};
pub use templates::{Template, TemplateError, Templates};

use crate::geometry::Rect;
use crate::scene::{CameraChannel, Keyframe};

impl TaskId {
    /// SP-01 and SR-01 are drawn from OpenLane-V2 lane centerlines; the others never read them.
    pub fn needs_lanes(self) -> bool {
        matches!(self, TaskId::Sp01 | TaskId::Sr01)
    }

    /// SP-02, SR-01, SR-02 and SR-04 take draw k as the k-th of a sample's
    /// distinct choices (objects, lanes, sectors, object and horizon), so a
    /// sample runs out of them ([`Skip::Exhausted`]); the others draw anew
    /// for every k.
    pub fn has_distinct_choices(self) -> bool {
        matches!(
            self,
            TaskId::Sp02 | TaskId::Sr01 | TaskId::Sr02 | TaskId::Sr04
        )
    }

    /// Accepts `SP-01`, `sp01`, `SP01`.
    pub fn from_code(code: &str) -> Option<TaskId> {
        let norm: String = code
            .chars()
            .filter(|c| *c != '-' && *c != '_')
            .collect::<String>()
            .to_ascii_uppercase();
        TaskId::ALL
            .into_iter()
            .find(|t| t.code().replace('-', "") == norm)
    }
}

impl std::fmt::Display for TaskId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.code())
    }
}

/// What a task's templates may use: the question's slots, and each answer form with its slots.
#[derive(Debug, Clone, Copy)]
pub struct TemplateSpec {
    /// Slots that every question phrasing must use, exactly.
    pub question_slots: &'static [&'static str],
    /// Each answer form (e.g. "answer", "none") with the slots its phrasings must use.
    pub answer_forms: &'static [(&'static str, &'static [&'static str])],
}

/// Why a pair could not be made (counted and reported, never silent).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Skip {
    /// No lane centerlines for the sample (no OpenLane-V2 frame).
    NoLanes,
    /// No candidate object in any camera.
    NoCandidate,
    /// No candidate with enough lidar points (SP-04).
    NoLidarCandidate,
    /// No observable object around the ego (SR-02).
    NoObject,
    /// No object with a future annotation in range (SR-04).
    NoFuture,
    /// Fewer than two distinct candidates (SR-03).
    NoPair,
    /// Draw k is past the number of distinct choices this sample offers.
    Exhausted,
    /// No arrow of the required length fits inside the image.
    ArrowDoesNotFit,
    /// SP-01 with a wanted answer (`sp01_yes`): none of the points drawn has it.
    NoWantedAnswer,
    /// SP-01 with the lane-segment drivable rule: the sample's OpenLane-V2
    /// frame has no lane-segment form (or no segments).
    NoLaneSegments,
}

impl Skip {
    /// The reason in words, as the run summary prints it.
    pub fn reason(self) -> &'static str {
        match self {
            Skip::NoLanes => "no lane centerlines",
            Skip::NoCandidate => "no candidate object",
            Skip::NoLidarCandidate => "no candidate with enough lidar points",
            Skip::NoObject => "no observable object",
            Skip::NoFuture => "no object with a future annotation",
            Skip::NoPair => "fewer than two candidates",
            Skip::Exhausted => "fewer distinct choices than draws asked per sample",
            Skip::ArrowDoesNotFit => "no arrow fits in the image",
            Skip::NoWantedAnswer => "the wanted SP-01 answer does not occur in the region",
            Skip::NoLaneSegments => "no lane segments (the lane-segment drivable rule)",
        }
    }
}

/// A change drawn into a camera image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Prompt {
    /// A red arrow pointing at the centre of `box_2d`.
    Arrow {
        /// The camera whose image gets the arrow.
        camera: CameraChannel,
        /// The object's 2D box in that camera, pixels.
        box_2d: Rect,
    },
    /// `box_2d` filled.
    Mask {
        /// The camera whose image gets the mask.
        camera: CameraChannel,
        /// The object's 2D box in that camera, pixels: the region filled.
        box_2d: Rect,
    },
}

impl Prompt {
    /// The camera whose image the prompt is drawn into.
    pub fn camera(&self) -> CameraChannel {
        match self {
            Prompt::Arrow { camera, .. } | Prompt::Mask { camera, .. } => *camera,
        }
    }
}

/// What a task draws: slot values, the answer form, image prompts, the target.
#[derive(Debug, Clone)]
pub struct Draft {
    /// Values of the question's slots, by slot name.
    pub question: BTreeMap<&'static str, String>,
    /// The answer form that phrases the answer (e.g. "answer", "none").
    pub answer_form: &'static str,
    /// Values of that answer form's slots, by slot name.
    pub answer: BTreeMap<&'static str, String>,
    /// What to draw into camera images (empty for text-only tasks).
    pub prompts: Vec<Prompt>,
    /// The numbers behind the answer.
    pub target: Target,
}

/// The inputs of one draw.
pub struct TaskInput<'a> {
    /// The keyframe's scene model (ego frame).
    pub scene: &'a Keyframe,
    /// The rule parameters.
    pub config: &'a TaskConfig,
    /// The run's seed.
    pub seed: u64,
    /// Index of this draw within (seed, sample, task), from 0 (see [`TaskInput::kth_choice`]).
    pub k: usize,
}

impl TaskInput<'_> {
    /// The generator for draw k of this (seed, sample, task).
    pub fn rng(&self, task: TaskId, purpose: &str) -> Pcg64 {
        let seed = self.seed.to_string();
        let k = self.k.to_string();
        Pcg64::seed_from_u64(crate::seed::hash64(&[
            &seed,
            &self.scene.sample_token,
            task.code(),
            &k,
            purpose,
        ]))
    }

    /// A generator shared by all draws of this (seed, sample, task), for
    /// `purpose`: used to order choices once so that draws 0, 1, 2 ... take
    /// distinct ones.
    pub fn shared_rng(&self, task: TaskId, purpose: &str) -> Pcg64 {
        let seed = self.seed.to_string();
        Pcg64::seed_from_u64(crate::seed::hash64(&[
            &seed,
            &self.scene.sample_token,
            task.code(),
            purpose,
        ]))
    }

    /// Choice k of items in groups (`groups[i]`: item i's, see
    /// [`TargetBalance::group`]), without repeats across k: with no grouping
    /// [`TaskInput::kth_choice`]; else a seeded permutation that takes the
    /// groups in a seeded order, one item of each in turn (each group's items
    /// shuffled), so draw 0 picks each group alike, then an item of it.
    pub fn kth_choice_in_groups(
        &self,
        task: TaskId,
        groups: &[Option<usize>],
    ) -> Result<usize, Skip> {
        if groups.iter().any(Option::is_none) || groups.is_empty() {
            return self.kth_choice(task, groups.len());
        }
        if self.k >= groups.len() {
            return Err(Skip::Exhausted);
        }
        let mut members: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for (i, g) in groups.iter().enumerate() {
            members.entry(g.unwrap_or(0)).or_default().push(i);
        }
        let mut rng = self.shared_rng(task, "balanced order");
        let mut lists: Vec<Vec<usize>> = members.into_values().collect();
        for l in &mut lists {
            rand::seq::SliceRandom::shuffle(l.as_mut_slice(), &mut rng);
        }
        rand::seq::SliceRandom::shuffle(lists.as_mut_slice(), &mut rng);
        let mut order = Vec::with_capacity(groups.len());
        for round in 0.. {
            let before = order.len();
            order.extend(lists.iter().filter_map(|l| l.get(round).copied()));
            if order.len() == before {
                break;
            }
        }
        Ok(order[self.k])
    }

    /// Choice k of `n`, without repeats across k (a seeded permutation).
    pub fn kth_choice(&self, task: TaskId, n: usize) -> Result<usize, Skip> {
        if self.k >= n {
            return Err(Skip::Exhausted);
        }
        let mut order: Vec<usize> = (0..n).collect();
        rand::seq::SliceRandom::shuffle(order.as_mut_slice(), &mut self.shared_rng(task, "order"));
        Ok(order[self.k])
    }
}

/// One SA-QA task.
pub trait Task: Sync {
    /// The task's stable id.
    fn id(&self) -> TaskId;
    /// The slots its question and each answer form must use (checked when templates load).
    fn templates(&self) -> TemplateSpec;
    /// Draw k on the input's scene: slot values, prompts and target, or why no pair can be made.
    fn draw(&self, input: &TaskInput) -> Result<Draft, Skip>;
}

/// A made pair: question and answer text, prompts, target.
#[derive(Debug, Clone)]
pub struct Pair {
    /// The task that made it.
    pub task: TaskId,
    /// The question, in one of the task's phrasings (chosen by seed).
    pub question: String,
    /// The answer, in one of its answer form's phrasings (chosen by seed).
    pub answer: String,
    /// What to draw into camera images (empty for text-only tasks).
    pub prompts: Vec<Prompt>,
    /// The numbers behind the answer.
    pub target: Target,
}

/// Draw k of `task` on `scene` and phrase it with `templates`.
pub fn make_pair(task: &dyn Task, input: &TaskInput, templates: &Templates) -> Result<Pair, Skip> {
    let draft = task.draw(input)?;
    let t = templates.of(task.id());
    let mut rng = input.rng(task.id(), "phrasing");
    let q = &t.questions[rand::RngExt::random_range(&mut rng, 0..t.questions.len())];
    // Forms are checked at load against the task's spec, which lists every form `draw` uses.
    let forms = t
        .answers
        .get(draft.answer_form)
        .map(Vec::as_slice)
        .unwrap_or_default();
    let answer = if forms.is_empty() {
        String::new()
    } else {
        forms[rand::RngExt::random_range(&mut rng, 0..forms.len())].fill(&draft.answer)
    };
    Ok(Pair {
        task: task.id(),
        question: q.fill(&draft.question),
        answer,
        prompts: draft.prompts,
        target: draft.target,
    })
}
