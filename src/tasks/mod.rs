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

pub mod format;
mod registry;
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

pub use registry::{TaskId, registry, task};
pub use sr01_lane_objects::describe as describe_object;
pub use sr02_nearest_in_sector::heading_words;
pub use target::{ObjectTarget, Sector, Target};
pub use templates::{Template, TemplateError, Templates};

use crate::geometry::Rect;
use crate::scene::{CameraChannel, Keyframe, Object};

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

/// The most draws of one task on one sample (`per_sample`): more than any
/// keyframe has distinct choices (a nuScenes keyframe has at most a few
/// hundred annotations).
pub const MAX_PER_SAMPLE: usize = 1000;

/// Check a number of draws per task per sample (`per_sample`, `--per-sample`).
pub fn check_per_sample(per_sample: usize) -> Result<(), String> {
    if (1..=MAX_PER_SAMPLE).contains(&per_sample) {
        Ok(())
    } else {
        Err(format!(
            "per_sample {per_sample}: expected 1 to {MAX_PER_SAMPLE} (no keyframe offers more \
             distinct draws; draws past a sample's choices are skipped as exhausted)"
        ))
    }
}

/// SP-01's settings (a wanted fraction of Yes answers, `sp01_yes`; a
/// drivable rule other than the default, `sp01_drivable`) need SP-01 among
/// the tasks: without it the setting would be ignored without a word.
pub fn check_sp01_settings(tasks: &[TaskId], config: &TaskConfig) -> Result<(), String> {
    if tasks.contains(&TaskId::Sp01) {
        return Ok(());
    }
    if let Some(p) = config.sp01_yes {
        return Err(format!(
            "sp01_yes {p}: SP-01 is not among the tasks, so there is no Yes fraction to set \
             (add SP-01, or drop --sp01-yes / sp01_yes)"
        ));
    }
    if config.sp01_drivable != DrivableRule::default() {
        return Err(format!(
            "sp01_drivable {}: SP-01 is not among the tasks, so there is no drivable rule to set \
             (add SP-01, or drop --sp01-drivable / sp01_drivable)",
            config.sp01_drivable.name()
        ));
    }
    Ok(())
}

/// The tasks of a list of codes (`SP-01`, `sp01`, ...), in the list's order:
/// an unknown code, a task listed twice (the records would share ids) or an
/// empty list is an error. Every front end parses `--tasks` / `tasks=` here.
pub fn parse_task_list<S: AsRef<str>>(codes: &[S]) -> Result<Vec<TaskId>, String> {
    let tasks = codes
        .iter()
        .map(|code| {
            let code = code.as_ref();
            TaskId::from_code(code).ok_or_else(|| {
                let known: Vec<&str> = TaskId::ALL.iter().map(|t| t.code()).collect();
                format!(
                    "unknown task {code:?}: expected one of {}",
                    known.join(", ")
                )
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    check_task_list(&tasks)?;
    Ok(tasks)
}

/// Check per-task draw counts (`per_task`, `--per-sample TASK=N`): each one
/// within [`check_per_sample`]'s range, each of a task the run draws.
pub fn check_per_task(tasks: &[TaskId], per_task: &BTreeMap<TaskId, usize>) -> Result<(), String> {
    for (t, &n) in per_task {
        if !tasks.contains(t) {
            return Err(format!(
                "per_sample {t}={n}: the run does not draw {t} (add it to the tasks)"
            ));
        }
        check_per_sample(n).map_err(|e| format!("{t}: {e}"))?;
    }
    Ok(())
}

/// Draws per sample of task `t`: its own count in `per_task`, else `per_sample`.
pub fn draws_of(per_sample: usize, per_task: &BTreeMap<TaskId, usize>, t: TaskId) -> usize {
    per_task.get(&t).copied().unwrap_or(per_sample)
}

/// Read `--per-sample`: `N` (every task), `TASK=N,...` (those tasks; the
/// others 1), or both (`2,SP-02=5`): the count for every task (if given) and
/// each task's own.
pub fn parse_per_sample(text: &str) -> Result<(Option<usize>, BTreeMap<TaskId, usize>), String> {
    let mut all = None;
    let mut by_task = BTreeMap::new();
    for item in text.split(',').map(str::trim) {
        let number = |s: &str| {
            s.trim().parse::<usize>().map_err(|_| {
                format!("per_sample {item:?}: expected a whole number, or TASK=N (e.g. SP-02=3)")
            })
        };
        match item.split_once('=') {
            None => {
                if all.replace(number(item)?).is_some() {
                    return Err(format!("per_sample {text:?}: two counts for every task"));
                }
            }
            Some((code, n)) => {
                let t = parse_task_list(&[code.trim()])?[0];
                if by_task.insert(t, number(n)?).is_some() {
                    return Err(format!("per_sample {text:?}: {t} is given twice"));
                }
            }
        }
    }
    Ok((all, by_task))
}

/// Check a list of tasks built in code: not empty, no task twice.
pub fn check_task_list(tasks: &[TaskId]) -> Result<(), String> {
    if tasks.is_empty() {
        return Err("no tasks given: name at least one".to_string());
    }
    for (i, t) in tasks.iter().enumerate() {
        if tasks[..i].contains(t) {
            return Err(format!(
                "task {t} is listed twice (its records would share ids)"
            ));
        }
    }
    Ok(())
}

impl std::fmt::Display for TaskId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.code())
    }
}

/// Rule parameters (the defaults are the book's task pages, `docs/src/tasks/`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskConfig {
    /// Candidate rule: smallest 2D box side, pixels.
    pub min_box_px: f64,
    /// SP-04: lidar points an object needs to be answerable from LiDAR.
    pub min_lidar_pts_masked: u32,
    /// SP-01 / SR-01: half-width of a lane around its centerline, metres.
    pub lane_half_width_m: f64,
    /// SR-04: furthest horizon, in 0.5 s keyframe steps.
    pub max_future_steps: u32,
    /// SR-03: chance to look for the second object in another camera first.
    pub cross_camera_probability: f64,
    /// SP-01: the wanted fraction of "Yes" answers. `None`: the plain draw
    /// (one uniform point, whatever its answer). `Some(p)`: each pair
    /// decides its wanted answer from its own seed (Yes with probability
    /// p), then draws points until one has it (at most [`SP01_TRIES`]); a
    /// sample where it does not occur is skipped
    /// ([`Skip::NoWantedAnswer`]), never given the other answer.
    pub sp01_yes: Option<f64>,
    /// What the object tasks (SP-02..04, SR-02..04) balance their target over.
    pub balance: TargetBalance,
    /// SP-01's drivable area.
    pub sp01_drivable: DrivableRule,
}

/// SP-01's drivable area: which points count as drivable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DrivableRule {
    /// The lane centerlines buffered by the lane half-width (the paper's
    /// rule; every OpenLane-V2 frame has centerlines).
    #[default]
    Centerlines,
    /// The union of the lane segments' surfaces, each the area between its
    /// left and right lane lines (frames with the lane-segment form only).
    LaneSegments,
}

impl DrivableRule {
    /// The names `--sp01-drivable` takes.
    pub const NAMES: [&'static str; 2] = ["centerlines", "lane-segments"];

    /// The rule's name, as `--sp01-drivable` takes it.
    pub fn name(self) -> &'static str {
        match self {
            DrivableRule::Centerlines => "centerlines",
            DrivableRule::LaneSegments => "lane-segments",
        }
    }
}

impl std::str::FromStr for DrivableRule {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "centerlines" => Ok(DrivableRule::Centerlines),
            "lane-segments" | "lane_segments" => Ok(DrivableRule::LaneSegments),
            _ => Err(format!(
                "SP-01 drivable rule {s:?}: expected one of {}",
                DrivableRule::NAMES.join(", ")
            )),
        }
    }
}

/// What the object tasks draw their target uniformly over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetBalance {
    /// Every candidate alike (the paper's draw).
    #[default]
    Candidates,
    /// Each BEV distance group of the candidates alike (0-15 / 15-30 / 30-45 / 45+ m), then a
    /// candidate of the group.
    Distance,
    /// Each class among the candidates alike, then a candidate of the class.
    Class,
}

impl TargetBalance {
    /// The names `--balance-targets` takes.
    pub const NAMES: [&'static str; 3] = ["candidates", "distance", "class"];

    /// The balance's name, as `--balance-targets` takes it.
    pub fn name(self) -> &'static str {
        match self {
            TargetBalance::Candidates => "candidates",
            TargetBalance::Distance => "distance",
            TargetBalance::Class => "class",
        }
    }

    /// The group of an object of `class` at BEV `center` (`None`: no grouping).
    pub fn group(self, class: crate::scene::DetectionClass, center: [f64; 2]) -> Option<usize> {
        match self {
            TargetBalance::Candidates => None,
            TargetBalance::Distance => {
                let r = crate::scene::DistanceRange::of(center[0].hypot(center[1]));
                crate::scene::DistanceRange::ALL
                    .iter()
                    .position(|g| *g == r)
            }
            TargetBalance::Class => crate::scene::DetectionClass::ALL
                .iter()
                .position(|c| *c == class),
        }
    }
}

impl std::str::FromStr for TargetBalance {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "candidates" => Ok(TargetBalance::Candidates),
            "distance" => Ok(TargetBalance::Distance),
            "class" => Ok(TargetBalance::Class),
            _ => Err(format!(
                "balance {s:?}: expected one of {}",
                TargetBalance::NAMES.join(", ")
            )),
        }
    }
}

/// SP-01 with a wanted answer: the points drawn before the sample is skipped.
pub const SP01_TRIES: usize = 1000;

impl TaskConfig {
    /// A scene object's group under [`TaskConfig::balance`] (see [`TargetBalance::group`]).
    pub fn group_of(&self, o: &Object) -> Option<usize> {
        let center = [o.box_in_ego.center.x, o.box_in_ego.center.y];
        o.class.and_then(|class| self.balance.group(class, center))
    }

    /// Every rule parameter by name (as a run's and a benchmark's records
    /// of what made them write it).
    pub fn settings(&self) -> std::collections::BTreeMap<String, serde_json::Value> {
        use serde_json::json;
        [
            ("min_box_px", json!(self.min_box_px)),
            ("min_lidar_pts_masked", json!(self.min_lidar_pts_masked)),
            ("lane_half_width_m", json!(self.lane_half_width_m)),
            ("max_future_steps", json!(self.max_future_steps)),
            (
                "cross_camera_probability",
                json!(self.cross_camera_probability),
            ),
            ("sp01_yes", json!(self.sp01_yes)),
            ("balance_targets", json!(self.balance)),
            ("sp01_drivable", json!(self.sp01_drivable.name())),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }

    /// The rules the settings must follow, as one message (shared by every front end).
    pub fn check(&self) -> Result<(), String> {
        if let Some(p) = self.sp01_yes
            && !(0.0..=1.0).contains(&p)
        {
            return Err(format!(
                "sp01_yes {p}: the wanted fraction of Yes answers must be 0 to 1"
            ));
        }
        Ok(())
    }
}

impl Default for TaskConfig {
    fn default() -> Self {
        TaskConfig {
            min_box_px: 16.0,
            min_lidar_pts_masked: 5,
            lane_half_width_m: 1.75,
            max_future_steps: 6,
            cross_camera_probability: 0.75,
            sp01_yes: None,
            balance: TargetBalance::default(),
            sp01_drivable: DrivableRule::default(),
        }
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

/// An object that is a candidate (the candidate rule, `docs/src/conventions.md`) in one camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Index into `scene.objects`.
    pub object: usize,
    /// The camera it is a candidate in.
    pub camera: CameraChannel,
    /// Its 2D box in that camera, pixels.
    pub box_2d: Rect,
}

/// Objects that are candidates in some camera, in (annotation token, camera) order.
pub fn candidates(scene: &Keyframe, config: &TaskConfig) -> Vec<Candidate> {
    let mut out = Vec::new();
    for (i, o) in scene.objects.iter().enumerate() {
        if o.class.is_none() {
            continue;
        }
        for (camera, rect) in &o.boxes_2d {
            if o.is_candidate(*camera, config.min_box_px) {
                out.push(Candidate {
                    object: i,
                    camera: *camera,
                    box_2d: *rect,
                });
            }
        }
    }
    out
}

/// A detection class and at least one lidar point (or not counted).
pub fn is_observable(o: &Object) -> bool {
    o.class.is_some() && o.num_lidar_pts.is_none_or(|n| n >= 1)
}

/// The slots of an object description: class, x, y, length, width, height, yaw.
pub fn object_slots(o: &ObjectTarget, slots: &mut BTreeMap<&'static str, String>) {
    box_slots(o.class, o.center, o.size_lwh, o.yaw_deg, slots);
}

/// The slots of an object's class and 3D box, as the answers write them.
pub fn box_slots(
    class: crate::scene::DetectionClass,
    center: [f64; 3],
    size_lwh: [f64; 3],
    yaw_deg: f64,
    slots: &mut BTreeMap<&'static str, String>,
) {
    slots.insert("class", class.name().to_string());
    slots.insert("x", format::signed(center[0]));
    slots.insert("y", format::signed(center[1]));
    slots.insert("length", format::unsigned(size_lwh[0]));
    slots.insert("width", format::unsigned(size_lwh[1]));
    slots.insert("height", format::unsigned(size_lwh[2]));
    slots.insert("yaw", format::signed(yaw_deg));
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

/// The slots of an SP-02 style answer.
pub const OBJECT_SLOTS: [&str; 7] = ["class", "x", "y", "length", "width", "height", "yaw"];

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
