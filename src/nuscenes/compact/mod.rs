//! The three big tables (sample_data, ego_pose, sample_annotation) in
//! compact columns: references resolved to record positions once, strings in
//! one arena per column, no per-record allocation. At nuScenes v1.0-trainval
//! scale (6.4M records) they take about 1 GB, where typed records with
//! string tokens and hash maps take five.
//!
//! A table is read through row views ([`SampleDataRow`], [`EgoPoseRow`],
//! [`AnnotationRow`]) by position; a token is found with `index_of` (its
//! hash index is built on first use when the table came from the cache).
//!
//! Split at its seams: the column primitives (string arenas, the token
//! index and hasher) in `columns`, the JSON row sinks and token resolution
//! in `sinks`, the tables and their row views here.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3};

use crate::geometry::{Box3, isometry_from_wxyz};

mod columns;
mod sinks;

pub(crate) use columns::{NONE, StrColumn, TokenHashBuilder, Tokens};
pub(crate) use sinks::*;

fn opt(v: u32) -> Option<usize> {
    (v != NONE).then_some(v as usize)
}

/// `sample_data.json`.
#[derive(Debug, Default)]
pub struct SampleDataTable {
    pub(crate) path: PathBuf,
    pub(crate) tokens: Tokens,
    pub(crate) sample: Vec<u32>,
    pub(crate) ego_pose: Vec<u32>,
    pub(crate) calibrated_sensor: Vec<u32>,
    pub(crate) timestamp: Vec<i64>,
    pub(crate) is_key_frame: Vec<bool>,
    pub(crate) width: Vec<u32>,
    pub(crate) height: Vec<u32>,
    pub(crate) prev: Vec<u32>,
    pub(crate) next: Vec<u32>,
    pub(crate) fileformat: StrColumn,
    pub(crate) filename: StrColumn,
}

/// One sample_data record, references as positions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleDataRow<'a> {
    /// Token of the record.
    pub token: &'a str,
    /// Position in the `sample` table of the sample this record belongs to.
    pub sample: usize,
    /// Position in the ego_pose table of the vehicle pose at this record's timestamp.
    pub ego_pose: usize,
    /// Position in the calibrated_sensor table of the sensor that captured it.
    pub calibrated_sensor: usize,
    /// Capture time, microseconds since the epoch.
    pub timestamp_us: i64,
    /// Whether this is its sample's key frame (the capture the sample is annotated on).
    pub is_key_frame: bool,
    /// Image width in pixels; 0 for lidar and radar.
    pub width: u32,
    /// Image height in pixels; 0 for lidar and radar.
    pub height: u32,
    /// File format, e.g. `jpg` or `pcd` (empty when absent).
    pub fileformat: &'a str,
    /// Relative to the dataroot.
    pub filename: &'a str,
    /// Position of the previous record of the same sensor; `None` at the start of its chain
    /// or where the link names no record of the table.
    pub prev: Option<usize>,
    /// Position of the next record of the same sensor; `None` at the end of its chain or
    /// where the link names no record of the table.
    pub next: Option<usize>,
}

impl SampleDataTable {
    /// Number of records.
    pub fn len(&self) -> usize {
        self.sample.len()
    }
    /// Whether the table has no records.
    pub fn is_empty(&self) -> bool {
        self.sample.is_empty()
    }
    /// The `sample_data.json` the table was read from (also when it came from the cache).
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// Position of the record with `token`.
    pub fn index_of(&self, token: &str) -> Option<usize> {
        self.tokens.find(token)
    }
    /// Record `i` (a position); panics if `i` is out of range.
    pub fn get(&self, i: usize) -> SampleDataRow<'_> {
        SampleDataRow {
            token: self.tokens.column.get(i),
            sample: self.sample[i] as usize,
            ego_pose: self.ego_pose[i] as usize,
            calibrated_sensor: self.calibrated_sensor[i] as usize,
            timestamp_us: self.timestamp[i],
            is_key_frame: self.is_key_frame[i],
            width: self.width[i],
            height: self.height[i],
            fileformat: self.fileformat.get(i),
            filename: self.filename.get(i),
            prev: opt(self.prev[i]),
            next: opt(self.next[i]),
        }
    }
    /// All records in file order.
    pub fn iter(&self) -> impl Iterator<Item = SampleDataRow<'_>> {
        (0..self.len()).map(|i| self.get(i))
    }
}

/// `ego_pose.json`.
#[derive(Debug, Default)]
pub struct EgoPoseTable {
    pub(crate) path: PathBuf,
    pub(crate) tokens: Tokens,
    pub(crate) timestamp: Vec<i64>,
    /// Per record: translation x, y, z, then rotation w, x, y, z.
    pub(crate) pose: Vec<[f64; 7]>,
}

/// One ego_pose record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoPoseRow<'a> {
    /// Token of the pose (what sample_data names as `ego_pose_token`).
    pub token: &'a str,
    /// Time of the pose, microseconds since the epoch.
    pub timestamp_us: i64,
    /// Ego position in the global frame, metres.
    pub translation: [f64; 3],
    /// Ego orientation in the global frame, `[w, x, y, z]`.
    pub rotation: [f64; 4],
}

impl EgoPoseTable {
    /// Number of records.
    pub fn len(&self) -> usize {
        self.timestamp.len()
    }
    /// Whether the table has no records.
    pub fn is_empty(&self) -> bool {
        self.timestamp.is_empty()
    }
    /// The `ego_pose.json` the table was read from (also when it came from the cache).
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// Position of the record with `token`.
    pub fn index_of(&self, token: &str) -> Option<usize> {
        self.tokens.find(token)
    }
    /// Record `i` (a position); panics if `i` is out of range.
    pub fn get(&self, i: usize) -> EgoPoseRow<'_> {
        let p = self.pose[i];
        EgoPoseRow {
            token: self.tokens.column.get(i),
            timestamp_us: self.timestamp[i],
            translation: [p[0], p[1], p[2]],
            rotation: [p[3], p[4], p[5], p[6]],
        }
    }
    /// `global_from_ego` of record `i` (values were checked at load).
    pub fn global_from_ego(&self, i: usize) -> Isometry3<f64> {
        let p = self.pose[i];
        isometry_from_wxyz(&p[..3], &p[3..]).unwrap_or_else(|_| Isometry3::identity())
    }
}

/// `sample_annotation.json`.
#[derive(Debug, Default)]
pub struct AnnotationTable {
    pub(crate) path: PathBuf,
    pub(crate) tokens: Tokens,
    pub(crate) sample: Vec<u32>,
    pub(crate) instance: Vec<u32>,
    pub(crate) visibility: Vec<u32>,
    /// Attribute positions of all records end to end; `attribute_ends[i]` closes record i's.
    pub(crate) attributes: Vec<u32>,
    pub(crate) attribute_ends: Vec<u64>,
    /// Per record: translation x, y, z, size w, l, h, rotation w, x, y, z.
    pub(crate) geometry: Vec<[f64; 10]>,
    pub(crate) prev: Vec<u32>,
    pub(crate) next: Vec<u32>,
    pub(crate) num_lidar_pts: Vec<i64>,
    pub(crate) num_radar_pts: Vec<i64>,
}

/// One sample_annotation record, references as positions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnnotationRow<'a> {
    /// Token of the annotation.
    pub token: &'a str,
    /// Position in the `sample` table of the sample the box is annotated at.
    pub sample: usize,
    /// Position in the `instance` table of the object the box belongs to.
    pub instance: usize,
    /// Position in visibility.json; `None` where the token is empty (Lyft).
    pub visibility: Option<usize>,
    /// Positions in attribute.json.
    pub attributes: &'a [u32],
    /// Box centre in the global frame, metres.
    pub translation: [f64; 3],
    /// `[w, l, h]`, metres (width first, as nuScenes stores it).
    pub size_wlh: [f64; 3],
    /// Box orientation in the global frame, `[w, x, y, z]`.
    pub rotation: [f64; 4],
    /// Position of the same object's previous annotation; `None` at the start of its track
    /// or where the link names no record of the table.
    pub prev: Option<usize>,
    /// Position of the same object's next annotation; `None` at the end of its track or
    /// where the link names no record of the table.
    pub next: Option<usize>,
    /// Lidar points inside the box; Lyft writes -1 for "not counted".
    pub num_lidar_pts: i64,
    /// Radar points inside the box (0 when the field is absent).
    pub num_radar_pts: i64,
}

impl AnnotationTable {
    /// Number of records.
    pub fn len(&self) -> usize {
        self.sample.len()
    }
    /// Whether the table has no records.
    pub fn is_empty(&self) -> bool {
        self.sample.is_empty()
    }
    /// The `sample_annotation.json` the table was read from (also when it came from the
    /// cache).
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// Position of the record with `token`.
    pub fn index_of(&self, token: &str) -> Option<usize> {
        self.tokens.find(token)
    }
    /// Record `i` (a position); panics if `i` is out of range.
    pub fn get(&self, i: usize) -> AnnotationRow<'_> {
        let g = self.geometry[i];
        let start = if i == 0 {
            0
        } else {
            self.attribute_ends[i - 1] as usize
        };
        let end = self.attribute_ends[i] as usize;
        AnnotationRow {
            token: self.tokens.column.get(i),
            sample: self.sample[i] as usize,
            instance: self.instance[i] as usize,
            visibility: opt(self.visibility[i]),
            attributes: self.attributes.get(start..end).unwrap_or_default(),
            translation: [g[0], g[1], g[2]],
            size_wlh: [g[3], g[4], g[5]],
            rotation: [g[6], g[7], g[8], g[9]],
            prev: opt(self.prev[i]),
            next: opt(self.next[i]),
            num_lidar_pts: self.num_lidar_pts[i],
            num_radar_pts: self.num_radar_pts[i],
        }
    }
    /// All records in file order.
    pub fn iter(&self) -> impl Iterator<Item = AnnotationRow<'_>> {
        (0..self.len()).map(|i| self.get(i))
    }
    /// The box of record `i` in the global frame (size as length, width, height).
    pub fn box_in_global(&self, i: usize) -> Box3 {
        let g = self.geometry[i];
        let pose = isometry_from_wxyz(&g[..3], &g[6..]).unwrap_or_else(|_| Isometry3::identity());
        Box3 {
            center: Point3::from(pose.translation.vector),
            size_lwh: [g[4], g[3], g[5]],
            rotation: pose.rotation,
        }
    }
    /// Position of the annotation after record `i` on its track.
    pub fn next_of(&self, i: usize) -> Option<usize> {
        opt(self.next[i])
    }
    /// Centre of record `i` in the global frame.
    pub fn center(&self, i: usize) -> [f64; 3] {
        let g = self.geometry[i];
        [g[0], g[1], g[2]]
    }
}
