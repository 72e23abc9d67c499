//! The three big tables (sample_data, ego_pose, sample_annotation) in
//! compact columns: references resolved to record positions once, strings in
//! one arena per column, no per-record allocation. At nuScenes v1.0-trainval
//! scale (6.4M records) they take about 1 GB, where typed records with
//! string tokens and hash maps take five.
//!
//! A table is read through row views ([`SampleDataRow`], [`EgoPoseRow`],
//! [`AnnotationRow`]) by position; a token is found with `index_of` (its
//! hash index is built on first use when the table came from the cache).

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nalgebra::{Isometry3, Point3};
use serde::Deserialize;

use super::error::{LoadError, RecordProblem};
use super::tables::timestamp_us;
use crate::geometry::{Box3, RotationError, isometry_from_wxyz};

/// "No record" in a position column.
pub(crate) const NONE: u32 = u32::MAX;

/// Strings end to end in one buffer.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub(crate) struct StrColumn {
    pub(crate) text: String,
    pub(crate) ends: Vec<u64>,
}

impl StrColumn {
    pub(crate) fn push(&mut self, s: &str) {
        self.text.push_str(s);
        self.ends.push(self.text.len() as u64);
    }
    pub(crate) fn get(&self, i: usize) -> &str {
        let start = if i == 0 { 0 } else { self.ends[i - 1] as usize };
        let end = self.ends[i] as usize;
        self.text.get(start..end).unwrap_or_default()
    }
    pub(crate) fn len(&self) -> usize {
        self.ends.len()
    }
    pub(crate) fn reserve(&mut self, n: usize, bytes_each: usize) {
        self.ends.reserve(n);
        self.text.reserve(n * bytes_each);
    }
    /// Check that the ends are in order, inside the text, and on char boundaries.
    pub(crate) fn is_consistent(&self) -> bool {
        let mut prev = 0u64;
        self.ends.iter().all(|&e| {
            let ok = e >= prev
                && (e as usize) <= self.text.len()
                && self.text.is_char_boundary(e as usize);
            prev = e;
            ok
        })
    }
}

/// An open-addressing hash index from token to position.
#[derive(Debug, Clone)]
pub(crate) struct TokenIndex {
    slots: Vec<u32>,
    shift: u32,
}

fn hash(s: &[u8]) -> u64 {
    let mut h = s.len() as u64;
    for chunk in s.chunks(8) {
        let mut w = [0u8; 8];
        w[..chunk.len()].copy_from_slice(chunk);
        h = (h.rotate_left(5) ^ u64::from_le_bytes(w)).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
    h ^ (h >> 29)
}

impl TokenIndex {
    /// Index `tokens`; `Err((i, first))` when token `i` repeats token `first`.
    pub(crate) fn build(tokens: &StrColumn) -> Result<Self, (usize, usize)> {
        let n = tokens.len();
        let bits = (2 * n.max(1)).next_power_of_two().trailing_zeros().max(1);
        let mut slots = vec![NONE; 1usize << bits];
        let shift = 64 - bits;
        let mask = slots.len() - 1;
        for i in 0..n {
            let s = tokens.get(i);
            let mut at = (hash(s.as_bytes()) >> shift) as usize;
            loop {
                match slots[at] {
                    NONE => {
                        slots[at] = i as u32;
                        break;
                    }
                    j if tokens.get(j as usize) == s => return Err((i, j as usize)),
                    _ => at = (at + 1) & mask,
                }
            }
        }
        Ok(TokenIndex { slots, shift })
    }

    pub(crate) fn find(&self, tokens: &StrColumn, s: &str) -> Option<usize> {
        let mask = self.slots.len() - 1;
        let mut at = (hash(s.as_bytes()) >> self.shift) as usize;
        loop {
            match self.slots[at] {
                NONE => return None,
                j if tokens.get(j as usize) == s => return Some(j as usize),
                _ => at = (at + 1) & mask,
            }
        }
    }
}

/// Tokens of a compact table and their index.
#[derive(Debug, Default)]
pub(crate) struct Tokens {
    pub(crate) column: StrColumn,
    index: OnceLock<TokenIndex>,
}

impl Tokens {
    pub(crate) fn new(column: StrColumn) -> Self {
        Tokens {
            column,
            index: OnceLock::new(),
        }
    }
    /// Build the index now, failing on a repeated token.
    pub(crate) fn index_now(&self) -> Result<(), (usize, usize)> {
        if self.index.get().is_none() {
            let index = TokenIndex::build(&self.column)?;
            let _ = self.index.set(index);
        }
        Ok(())
    }
    pub(crate) fn find(&self, s: &str) -> Option<usize> {
        let index = self.index.get_or_init(|| {
            // Tokens were checked unique when the table was first read.
            TokenIndex::build(&self.column).unwrap_or_else(|_| TokenIndex {
                slots: vec![NONE; 2],
                shift: 63,
            })
        });
        index.find(&self.column, s)
    }
}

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

// ---------------------------------------------------------------------------
// Reading the JSON tables into columns.

/// Resolves a token of another, already loaded table to its position.
pub(crate) type Resolver<'a> = &'a (dyn Fn(&str) -> Option<usize> + Sync);

/// A resolver that remembers its last answer: consecutive records often
/// name the same sample or sensor.
pub(crate) struct Lookup<'a> {
    resolve: Resolver<'a>,
    last: Option<(String, usize)>,
}

impl<'a> Lookup<'a> {
    pub(crate) fn new(resolve: Resolver<'a>) -> Self {
        Lookup {
            resolve,
            last: None,
        }
    }
    fn get(&mut self, token: &str) -> Option<usize> {
        if let Some((t, i)) = &self.last
            && t == token
        {
            return Some(*i);
        }
        let i = (self.resolve)(token)?;
        match &mut self.last {
            Some((t, j)) => {
                t.clear();
                t.push_str(token);
                *j = i;
            }
            None => self.last = Some((token.to_string(), i)),
        }
        Some(i)
    }
}

fn rotation_problem(source: RotationError) -> RecordProblem {
    let field = if matches!(source, RotationError::Translation(_)) {
        "translation"
    } else {
        "rotation"
    };
    RecordProblem::Rotation { field, source }
}

fn record_error(path: &Path, index: usize, token: &str, problem: RecordProblem) -> LoadError {
    LoadError::Record {
        path: path.to_path_buf(),
        index,
        token: token.to_string(),
        problem,
    }
}

/// A required reference to another table.
fn resolve(
    path: &Path,
    index: usize,
    token: &str,
    field: &'static str,
    table: &'static str,
    target: &str,
    resolver: &mut Lookup,
) -> Result<u32, LoadError> {
    resolver.get(target).map(|i| i as u32).ok_or_else(|| {
        record_error(
            path,
            index,
            token,
            RecordProblem::DanglingToken {
                field,
                table,
                token: target.to_string(),
            },
        )
    })
}

/// A string borrowed from the JSON text where it has no escapes.
pub(crate) struct Text<'a>(Cow<'a, str>);

impl std::ops::Deref for Text<'_> {
    type Target = str;
    fn deref(&self) -> &str {
        &self.0
    }
}

impl Default for Text<'_> {
    fn default() -> Self {
        Text(Cow::Borrowed(""))
    }
}

struct TextVisitor;

impl<'de> serde::de::Visitor<'de> for TextVisitor {
    type Value = Text<'de>;
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a string")
    }
    fn visit_borrowed_str<E: serde::de::Error>(self, v: &'de str) -> Result<Text<'de>, E> {
        Ok(Text(Cow::Borrowed(v)))
    }
    fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Text<'de>, E> {
        Ok(Text(Cow::Owned(v.to_owned())))
    }
    fn visit_string<E: serde::de::Error>(self, v: String) -> Result<Text<'de>, E> {
        Ok(Text(Cow::Owned(v)))
    }
}

impl<'de: 'a, 'a> Deserialize<'de> for Text<'a> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_str(TextVisitor)
    }
}

fn token_field<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Text<'de>, D::Error> {
    use serde::de::Error;
    let s = Text::deserialize(d)?;
    if s.is_empty() {
        return Err(D::Error::custom("empty token where a token is required"));
    }
    Ok(s)
}

/// Up to four numbers without an allocation (more spill to the heap, to be reported).
pub(crate) enum Floats {
    Inline([f64; 4], usize),
    Heap(Vec<f64>),
}

impl Floats {
    pub(crate) fn as_slice(&self) -> &[f64] {
        match self {
            Floats::Inline(v, n) => &v[..*n],
            Floats::Heap(v) => v,
        }
    }
}

impl<'de> Deserialize<'de> for Floats {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Floats;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an array of numbers")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Floats, A::Error> {
                let mut v = [0.0; 4];
                let mut n = 0;
                while let Some(x) = seq.next_element::<f64>()? {
                    if n == 4 {
                        let mut heap = v.to_vec();
                        heap.push(x);
                        while let Some(x) = seq.next_element::<f64>()? {
                            heap.push(x);
                        }
                        return Ok(Floats::Heap(heap));
                    }
                    v[n] = x;
                    n += 1;
                }
                Ok(Floats::Inline(v, n))
            }
        }
        d.deserialize_seq(V)
    }
}

#[derive(Deserialize)]
pub(crate) struct EgoPoseJson<'a> {
    #[serde(borrow, deserialize_with = "token_field")]
    token: Text<'a>,
    #[serde(deserialize_with = "timestamp_us")]
    timestamp: i64,
    rotation: Floats,
    translation: Floats,
}

pub(crate) struct EgoPoseSink {
    pub(crate) table: EgoPoseTable,
}

impl super::stream::RowSink for EgoPoseSink {
    type Rec<'de> = EgoPoseJson<'de>;
    fn reserve(&mut self, n: usize, token_len: usize) {
        let t = &mut self.table;
        t.tokens.column.reserve(n, token_len);
        t.timestamp.reserve(n);
        t.pose.reserve(n);
    }
    fn push(&mut self, index: usize, r: EgoPoseJson<'_>) -> Result<(), LoadError> {
        let t = &mut self.table;
        let (p, q) = (r.translation.as_slice(), r.rotation.as_slice());
        isometry_from_wxyz(p, q)
            .map_err(|e| record_error(&t.path, index, &r.token, rotation_problem(e)))?;
        t.tokens.column.push(&r.token);
        t.timestamp.push(r.timestamp);
        t.pose.push([p[0], p[1], p[2], q[0], q[1], q[2], q[3]]);
        Ok(())
    }
}

#[derive(Deserialize)]
pub(crate) struct SampleDataJson<'a> {
    #[serde(borrow, deserialize_with = "token_field")]
    token: Text<'a>,
    #[serde(borrow, deserialize_with = "token_field")]
    sample_token: Text<'a>,
    #[serde(borrow, deserialize_with = "token_field")]
    ego_pose_token: Text<'a>,
    #[serde(borrow, deserialize_with = "token_field")]
    calibrated_sensor_token: Text<'a>,
    #[serde(deserialize_with = "timestamp_us")]
    timestamp: i64,
    #[serde(borrow, default)]
    fileformat: Text<'a>,
    is_key_frame: bool,
    #[serde(default)]
    height: u32,
    #[serde(default)]
    width: u32,
    #[serde(borrow)]
    filename: Text<'a>,
    #[serde(borrow)]
    prev: Text<'a>,
    #[serde(borrow)]
    next: Text<'a>,
}

/// Reads sample_data; ego_pose and prev/next tokens wait in `pending` until
/// their tables are indexed.
pub(crate) struct SampleDataSink<'r> {
    pub(crate) table: SampleDataTable,
    pub(crate) sample: Lookup<'r>,
    pub(crate) calibrated_sensor: Lookup<'r>,
    pub(crate) pending: [StrColumn; 3],
}

impl super::stream::RowSink for SampleDataSink<'_> {
    type Rec<'de> = SampleDataJson<'de>;
    fn reserve(&mut self, n: usize, token_len: usize) {
        let t = &mut self.table;
        t.tokens.column.reserve(n, token_len);
        for v in [
            &mut t.sample,
            &mut t.calibrated_sensor,
            &mut t.width,
            &mut t.height,
        ] {
            v.reserve(n);
        }
        t.timestamp.reserve(n);
        t.is_key_frame.reserve(n);
        t.fileformat.reserve(n, 4);
        t.filename.reserve(n, 80);
        for p in &mut self.pending {
            p.reserve(n, token_len);
        }
    }
    fn push(&mut self, index: usize, r: SampleDataJson<'_>) -> Result<(), LoadError> {
        let t = &mut self.table;
        let path = &t.path;
        let sample = resolve(
            path,
            index,
            &r.token,
            "sample_token",
            "sample",
            &r.sample_token,
            &mut self.sample,
        )?;
        let cs = resolve(
            path,
            index,
            &r.token,
            "calibrated_sensor_token",
            "calibrated_sensor",
            &r.calibrated_sensor_token,
            &mut self.calibrated_sensor,
        )?;
        t.tokens.column.push(&r.token);
        t.sample.push(sample);
        t.calibrated_sensor.push(cs);
        t.timestamp.push(r.timestamp);
        t.is_key_frame.push(r.is_key_frame);
        t.width.push(r.width);
        t.height.push(r.height);
        t.fileformat.push(&r.fileformat);
        t.filename.push(&r.filename);
        self.pending[0].push(&r.ego_pose_token);
        self.pending[1].push(&r.prev);
        self.pending[2].push(&r.next);
        Ok(())
    }
}

#[derive(Deserialize)]
pub(crate) struct AnnotationJson<'a> {
    #[serde(borrow, deserialize_with = "token_field")]
    token: Text<'a>,
    #[serde(borrow, deserialize_with = "token_field")]
    sample_token: Text<'a>,
    #[serde(borrow, deserialize_with = "token_field")]
    instance_token: Text<'a>,
    #[serde(borrow, default)]
    visibility_token: Text<'a>,
    #[serde(borrow, default)]
    attribute_tokens: Vec<Text<'a>>,
    translation: Floats,
    size: Floats,
    rotation: Floats,
    #[serde(borrow)]
    prev: Text<'a>,
    #[serde(borrow)]
    next: Text<'a>,
    num_lidar_pts: i64,
    #[serde(default)]
    num_radar_pts: i64,
}

/// Reads sample_annotation; prev/next wait in `pending`.
pub(crate) struct AnnotationSink<'r> {
    pub(crate) table: AnnotationTable,
    pub(crate) sample: Lookup<'r>,
    pub(crate) instance: Lookup<'r>,
    pub(crate) visibility: Lookup<'r>,
    pub(crate) attribute: Lookup<'r>,
    pub(crate) pending: [StrColumn; 2],
}

impl super::stream::RowSink for AnnotationSink<'_> {
    type Rec<'de> = AnnotationJson<'de>;
    fn reserve(&mut self, n: usize, token_len: usize) {
        let t = &mut self.table;
        t.tokens.column.reserve(n, token_len);
        for v in [
            &mut t.sample,
            &mut t.instance,
            &mut t.visibility,
            &mut t.attributes,
        ] {
            v.reserve(n);
        }
        t.attribute_ends.reserve(n);
        t.geometry.reserve(n);
        t.num_lidar_pts.reserve(n);
        t.num_radar_pts.reserve(n);
        for p in &mut self.pending {
            p.reserve(n, token_len);
        }
    }
    fn push(&mut self, index: usize, r: AnnotationJson<'_>) -> Result<(), LoadError> {
        let t = &mut self.table;
        let path = &t.path;
        let sample = resolve(
            path,
            index,
            &r.token,
            "sample_token",
            "sample",
            &r.sample_token,
            &mut self.sample,
        )?;
        let instance = resolve(
            path,
            index,
            &r.token,
            "instance_token",
            "instance",
            &r.instance_token,
            &mut self.instance,
        )?;
        let visibility = if r.visibility_token.is_empty() {
            NONE
        } else {
            resolve(
                path,
                index,
                &r.token,
                "visibility_token",
                "visibility",
                &r.visibility_token,
                &mut self.visibility,
            )?
        };
        for a in &r.attribute_tokens {
            let a = resolve(
                path,
                index,
                &r.token,
                "attribute_tokens",
                "attribute",
                a,
                &mut self.attribute,
            )?;
            t.attributes.push(a);
        }
        let (p, q) = (r.translation.as_slice(), r.rotation.as_slice());
        isometry_from_wxyz(p, q)
            .map_err(|e| record_error(path, index, &r.token, rotation_problem(e)))?;
        let size = match r.size.as_slice() {
            [w, l, h] if [w, l, h].iter().all(|v| v.is_finite() && **v > 0.0) => [*w, *l, *h],
            other => {
                return Err(record_error(
                    path,
                    index,
                    &r.token,
                    RecordProblem::Size(other.to_vec()),
                ));
            }
        };
        t.tokens.column.push(&r.token);
        t.sample.push(sample);
        t.instance.push(instance);
        t.visibility.push(visibility);
        t.attribute_ends.push(t.attributes.len() as u64);
        t.geometry.push([
            p[0], p[1], p[2], size[0], size[1], size[2], q[0], q[1], q[2], q[3],
        ]);
        t.num_lidar_pts.push(r.num_lidar_pts);
        t.num_radar_pts.push(r.num_radar_pts);
        self.pending[0].push(&r.prev);
        self.pending[1].push(&r.next);
        Ok(())
    }
}

/// Index a freshly read table's tokens, reporting a repeated one.
pub(crate) fn index_tokens(path: &Path, tokens: &Tokens) -> Result<(), LoadError> {
    tokens.index_now().map_err(|(i, first)| {
        record_error(
            path,
            i,
            tokens.column.get(i),
            RecordProblem::DuplicateToken { first },
        )
    })
}

/// `token`'s position in `tokens`, trying `hint` first: tables often list a
/// record's `next` right after it, its `prev` right before it, and its
/// ego_pose at the same position (one string comparison instead of a hash
/// probe into a 2.6M-slot index).
fn find_near(tokens: &Tokens, token: &str, hint: Option<usize>) -> Option<usize> {
    match hint {
        Some(h) if h < tokens.column.len() && tokens.column.get(h) == token => Some(h),
        _ => tokens.find(token),
    }
}

/// Resolve prev/next links within a table (record i's link is tried at
/// i + `step` first): a link naming no record is cleared and counted
/// (returns the count). Runs in parallel.
pub(crate) fn resolve_links(
    pending: &StrColumn,
    tokens: &Tokens,
    step: isize,
) -> (Vec<u32>, usize) {
    use rayon::prelude::*;
    let out: Vec<u32> = (0..pending.len())
        .into_par_iter()
        .map(|i| match pending.get(i) {
            "" => NONE,
            t => find_near(tokens, t, i.checked_add_signed(step)).map_or(NONE - 1, |j| j as u32),
        })
        .collect();
    let dangling = out.iter().filter(|&&v| v == NONE - 1).count();
    let out = out
        .into_iter()
        .map(|v| if v == NONE - 1 { NONE } else { v })
        .collect();
    (out, dangling)
}

/// Resolve required references into `tokens`; `Err(i)` names the first record whose token is missing.
pub(crate) fn resolve_required(pending: &StrColumn, tokens: &Tokens) -> Result<Vec<u32>, usize> {
    use rayon::prelude::*;
    let out: Vec<u32> = (0..pending.len())
        .into_par_iter()
        .map(|i| find_near(tokens, pending.get(i), Some(i)).map_or(NONE, |j| j as u32))
        .collect();
    match out.iter().position(|&v| v == NONE) {
        Some(i) => Err(i),
        None => Ok(out),
    }
}

/// A fast hasher for token strings (the std SipHash is built for untrusted
/// keys; table tokens are data we index, at millions of lookups per load).
#[derive(Default, Clone, Copy)]
pub(crate) struct TokenHasher(u64);

impl std::hash::Hasher for TokenHasher {
    fn write(&mut self, bytes: &[u8]) {
        self.0 = (self.0.rotate_left(7) ^ hash(bytes)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

pub(crate) type TokenHashBuilder = std::hash::BuildHasherDefault<TokenHasher>;
