//! Reading the three big JSON tables into columns: borrowed text, the
//! per-table row sinks the streaming parser feeds, and resolving tokens to
//! positions.

use std::borrow::Cow;
use std::path::Path;

use serde::Deserialize;

use super::*;
use crate::geometry::{RotationError, isometry_from_wxyz};
use crate::nuscenes::error::{LoadError, RecordProblem};
use crate::nuscenes::tables::timestamp_us;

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

impl crate::nuscenes::stream::RowSink for EgoPoseSink {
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

impl crate::nuscenes::stream::RowSink for SampleDataSink<'_> {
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

impl crate::nuscenes::stream::RowSink for AnnotationSink<'_> {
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
