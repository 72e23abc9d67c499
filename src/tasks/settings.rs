//! The rule parameters every task reads ([`TaskConfig`]), with the named
//! choices among them (SP-01's drivable rule, the object tasks' target
//! balance) and their checks.

use serde::Serialize;

use super::TaskId;
use crate::scene::Object;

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
    /// ([`Skip::NoWantedAnswer`](super::Skip::NoWantedAnswer)), never given the other answer.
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
