//! What a run made (`summary.json`): records, images and skipped draws per task.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::tasks::{Skip, TaskId};

/// Pairs made and skipped for one task.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TaskCounts {
    /// Pairs made (records written).
    pub made: usize,
    /// Draws that made no pair, by reason.
    pub skipped: BTreeMap<Skip, usize>,
}

/// What a run made (`summary.json`).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Summary {
    /// Scenes of the (sharded) split found in the tables.
    pub scenes: usize,
    /// Split scenes that are not in the tables (e.g. a mini database with the full split lists).
    pub scenes_not_in_tables: usize,
    /// Split scenes whose `first_sample_token` is not in sample.json: no samples.
    pub scenes_without_samples: usize,
    /// Keyframes of those scenes.
    pub samples: usize,
    /// Samples without OpenLane-V2 lanes, counted when a task that needs lanes
    /// (SP-01, SR-01) was asked for (otherwise lanes are not read at all).
    pub samples_without_lanes: usize,
    /// Records written to `qa.jsonl`.
    pub records: usize,
    /// Images rendered (JPEGs written under `images/`, or into the shards of a shard format).
    pub images_rendered: usize,
    /// Made and skipped counts of each task asked for.
    pub per_task: BTreeMap<TaskId, TaskCounts>,
}

impl Summary {
    /// Add the counts of `other` (another part of the same run) to these.
    pub fn add(&mut self, other: &Summary) {
        self.scenes += other.scenes;
        self.scenes_not_in_tables += other.scenes_not_in_tables;
        self.scenes_without_samples += other.scenes_without_samples;
        self.samples += other.samples;
        self.samples_without_lanes += other.samples_without_lanes;
        self.records += other.records;
        self.images_rendered += other.images_rendered;
        for (t, c) in &other.per_task {
            let mine = self.per_task.entry(*t).or_default();
            mine.made += c.made;
            for (skip, n) in &c.skipped {
                *mine.skipped.entry(*skip).or_default() += n;
            }
        }
    }
}
