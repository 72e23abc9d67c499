//! The loaded database: all 13 tables, one token index per table, reference
//! checks, and the rotations converted once into typed transforms.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::json_location::JsonLocation;
use nalgebra::{Isometry3, Matrix3, Point3};
use serde::de::DeserializeOwned;

use super::error::{LoadError, RecordProblem};
use super::tables::*;
use super::token::Token;
use crate::geometry::{Box3, isometry_from_wxyz};

pub const TABLE_NAMES: [&str; 13] = [
    "attribute",
    "calibrated_sensor",
    "category",
    "ego_pose",
    "instance",
    "log",
    "map",
    "sample",
    "sample_annotation",
    "sample_data",
    "scene",
    "sensor",
    "visibility",
];

/// A table record: knows its table name and its own token.
pub trait Record: DeserializeOwned + Send {
    const TABLE: &'static str;
    fn token(&self) -> &Token<Self>
    where
        Self: Sized;
}

macro_rules! record {
    ($($ty:ident => $name:literal),* $(,)?) => {$(
        impl Record for $ty {
            const TABLE: &'static str = $name;
            fn token(&self) -> &Token<Self> { &self.token }
        }
    )*};
}
record!(
    Attribute => "attribute", CalibratedSensor => "calibrated_sensor", Category => "category",
    EgoPose => "ego_pose", Instance => "instance", Log => "log", Map => "map", Sample => "sample",
    SampleAnnotation => "sample_annotation", SampleData => "sample_data", Scene => "scene",
    Sensor => "sensor", Visibility => "visibility",
);

/// One table: its records in file order and an index from token to position.
#[derive(Debug)]
pub struct Table<T: Record> {
    path: PathBuf,
    records: Vec<T>,
    index: HashMap<Token<T>, usize>,
}

impl<T: Record> Table<T> {
    fn load(dir: &Path) -> Result<Self, LoadError> {
        let path = dir.join(format!("{}.json", T::TABLE));
        let bytes = std::fs::read(&path).map_err(|source| {
            if source.kind() == std::io::ErrorKind::NotFound {
                LoadError::MissingTable {
                    dir: dir.to_path_buf(),
                    table: T::TABLE,
                }
            } else {
                LoadError::Io {
                    path: path.clone(),
                    source,
                }
            }
        })?;
        let records: Vec<T> = serde_json::from_slice(&bytes).map_err(|e| {
            let at = JsonLocation::from(&e);
            LoadError::Json {
                path: path.clone(),
                line: at.line,
                column: at.column,
                message: at.message,
            }
        })?;
        let mut index = HashMap::with_capacity(records.len());
        for (i, r) in records.iter().enumerate() {
            if let Some(first) = index.insert(r.token().clone(), i) {
                return Err(LoadError::Record {
                    path,
                    index: i,
                    token: r.token().to_string(),
                    problem: RecordProblem::DuplicateToken { first },
                });
            }
        }
        Ok(Table {
            path,
            records,
            index,
        })
    }

    pub fn records(&self) -> &[T] {
        &self.records
    }
    pub fn len(&self) -> usize {
        self.records.len()
    }
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }
    pub fn index_of(&self, token: &Token<T>) -> Option<usize> {
        self.index.get(token).copied()
    }
    pub fn get(&self, token: &Token<T>) -> Option<&T> {
        self.index_of(token).map(|i| &self.records[i])
    }
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn problem(&self, index: usize, problem: RecordProblem) -> LoadError {
        LoadError::Record {
            path: self.path.clone(),
            index,
            token: self.records[index].token().to_string(),
            problem,
        }
    }

    /// Check that `field` of record `index` names a record of `target`.
    fn check_ref<U: Record>(
        &self,
        index: usize,
        field: &'static str,
        target: &Table<U>,
        token: &Token<U>,
    ) -> Result<(), LoadError> {
        if target.index.contains_key(token) {
            Ok(())
        } else {
            Err(self.problem(
                index,
                RecordProblem::DanglingToken {
                    field,
                    table: U::TABLE,
                    token: token.to_string(),
                },
            ))
        }
    }
}

/// A nuScenes-schema database (nuScenes v1.0-trainval / -mini / -test, or Lyft).
#[derive(Debug)]
pub struct NuScenes {
    pub dataroot: PathBuf,
    pub version: String,
    pub attribute: Table<Attribute>,
    pub calibrated_sensor: Table<CalibratedSensor>,
    pub category: Table<Category>,
    pub ego_pose: Table<EgoPose>,
    pub instance: Table<Instance>,
    pub log: Table<Log>,
    pub map: Table<Map>,
    pub sample: Table<Sample>,
    pub sample_annotation: Table<SampleAnnotation>,
    pub sample_data: Table<SampleData>,
    pub scene: Table<Scene>,
    pub sensor: Table<Sensor>,
    pub visibility: Table<Visibility>,
    /// `global_from_ego` of each ego_pose record, by position.
    pub(crate) global_from_ego: Vec<Isometry3<f64>>,
    /// `ego_from_sensor` of each calibrated_sensor record, by position.
    pub(crate) ego_from_sensor: Vec<Isometry3<f64>>,
    /// Intrinsic of each calibrated_sensor record (`None` for non-cameras).
    pub(crate) intrinsic: Vec<Option<Matrix3<f64>>>,
    /// Each annotation's box in the global frame, by position.
    pub(crate) box_in_global: Vec<Box3>,
    /// Per sample (by position): the key-frame sample_data, as (channel, position), sorted by channel.
    pub(crate) keyframes: Vec<Vec<(String, usize)>>,
    /// Per sample (by position): its annotations' positions, sorted by token.
    pub(crate) annotations_of_sample: Vec<Vec<usize>>,
    /// What loading tolerated, for the caller to report.
    pub report: LoadReport,
}

/// Links (prev/next, first/last) that point outside the tables. A trimmed
/// database (a subset of scenes, Lyft's sample fixture) has them; the devkit
/// only follows links on demand, so they are not errors. saqa treats them as
/// absent and counts them here, per (table, field). Required references
/// (sample_token, instance_token, ego_pose_token, ...) must resolve.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LoadReport {
    pub dangling_links: std::collections::BTreeMap<(&'static str, &'static str), usize>,
}

impl LoadReport {
    fn count_link(&mut self, table: &'static str, field: &'static str) {
        *self.dangling_links.entry((table, field)).or_default() += 1;
    }
    pub fn total_dangling_links(&self) -> usize {
        self.dangling_links.values().sum()
    }
}

/// The transform of every record's (translation, `[w, x, y, z]` rotation), by position.
fn rigid_transforms<T: Record>(
    table: &Table<T>,
    pose: impl Fn(&T) -> (&Vec<f64>, &Vec<f64>),
) -> Result<Vec<Isometry3<f64>>, LoadError> {
    table
        .records
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let (t, q) = pose(r);
            isometry_from_wxyz(t, q).map_err(|source| {
                let field = if matches!(source, crate::geometry::RotationError::Translation(_)) {
                    "translation"
                } else {
                    "rotation"
                };
                table.problem(i, RecordProblem::Rotation { field, source })
            })
        })
        .collect()
}

/// Clear `prev`/`next` links of a table that name no record of it, counting them.
fn clear_dangling<T: Record>(
    table: &mut Table<T>,
    report: &mut LoadReport,
    links: impl Fn(&mut T) -> [&mut Option<Token<T>>; 2],
) {
    let Table { records, index, .. } = table;
    for r in records.iter_mut() {
        for (field, link) in ["prev", "next"].into_iter().zip(links(r)) {
            if link.as_ref().is_some_and(|t| !index.contains_key(t)) {
                *link = None;
                report.count_link(T::TABLE, field);
            }
        }
    }
}

impl NuScenes {
    /// Load `dataroot/version/*.json` and check every reference and value.
    pub fn load(dataroot: impl AsRef<Path>, version: &str) -> Result<Self, LoadError> {
        let dataroot = dataroot.as_ref().to_path_buf();
        let dir = dataroot.join(version);
        if !dir.is_dir() {
            return Err(LoadError::Io {
                path: dir,
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "no such table folder (expected DATAROOT/VERSION, e.g. v1.0-trainval)",
                ),
            });
        }
        // The three big tables parse in parallel; the rest are small.
        let (sample_annotation, (sample_data, ego_pose)) = rayon::join(
            || Table::load(&dir),
            || rayon::join(|| Table::load(&dir), || Table::load(&dir)),
        );
        let mut db = NuScenes {
            attribute: Table::load(&dir)?,
            calibrated_sensor: Table::load(&dir)?,
            category: Table::load(&dir)?,
            ego_pose: ego_pose?,
            instance: Table::load(&dir)?,
            log: Table::load(&dir)?,
            map: Table::load(&dir)?,
            sample: Table::load(&dir)?,
            sample_annotation: sample_annotation?,
            sample_data: sample_data?,
            scene: Table::load(&dir)?,
            sensor: Table::load(&dir)?,
            visibility: Table::load(&dir)?,
            dataroot,
            version: version.to_string(),
            global_from_ego: Vec::new(),
            ego_from_sensor: Vec::new(),
            intrinsic: Vec::new(),
            box_in_global: Vec::new(),
            keyframes: Vec::new(),
            annotations_of_sample: Vec::new(),
            report: LoadReport::default(),
        };
        db.check_references()?;
        db.convert_values()?;
        db.build_indexes();
        Ok(db)
    }

    fn check_references(&mut self) -> Result<(), LoadError> {
        let t = &self.calibrated_sensor;
        for (i, r) in t.records.iter().enumerate() {
            t.check_ref(i, "sensor_token", &self.sensor, &r.sensor_token)?;
        }
        let t = &self.instance;
        for (i, r) in t.records.iter().enumerate() {
            t.check_ref(i, "category_token", &self.category, &r.category_token)?;
            let anns = &self.sample_annotation;
            for (field, link) in [
                ("first_annotation_token", &r.first_annotation_token),
                ("last_annotation_token", &r.last_annotation_token),
            ] {
                if anns.index_of(link).is_none() {
                    self.report.count_link("instance", field);
                }
            }
        }
        let t = &self.map;
        for (i, r) in t.records.iter().enumerate() {
            for log in &r.log_tokens {
                t.check_ref(i, "log_tokens", &self.log, log)?;
            }
        }
        let t = &self.sample;
        for (i, r) in t.records.iter().enumerate() {
            t.check_ref(i, "scene_token", &self.scene, &r.scene_token)?;
        }
        let t = &self.sample_annotation;
        for (i, r) in t.records.iter().enumerate() {
            t.check_ref(i, "sample_token", &self.sample, &r.sample_token)?;
            t.check_ref(i, "instance_token", &self.instance, &r.instance_token)?;
            if let Some(v) = &r.visibility_token {
                t.check_ref(i, "visibility_token", &self.visibility, v)?;
            }
            for a in &r.attribute_tokens {
                t.check_ref(i, "attribute_tokens", &self.attribute, a)?;
            }
        }
        let t = &self.sample_data;
        for (i, r) in t.records.iter().enumerate() {
            t.check_ref(i, "sample_token", &self.sample, &r.sample_token)?;
            t.check_ref(i, "ego_pose_token", &self.ego_pose, &r.ego_pose_token)?;
            let cs = &self.calibrated_sensor;
            t.check_ref(i, "calibrated_sensor_token", cs, &r.calibrated_sensor_token)?;
        }
        let t = &self.scene;
        for (i, r) in t.records.iter().enumerate() {
            t.check_ref(i, "log_token", &self.log, &r.log_token)?;
            for (field, link) in [
                ("first_sample_token", &r.first_sample_token),
                ("last_sample_token", &r.last_sample_token),
            ] {
                if self.sample.index_of(link).is_none() {
                    self.report.count_link("scene", field);
                }
            }
        }
        clear_dangling(&mut self.sample, &mut self.report, |r| {
            [&mut r.prev, &mut r.next]
        });
        clear_dangling(&mut self.sample_annotation, &mut self.report, |r| {
            [&mut r.prev, &mut r.next]
        });
        clear_dangling(&mut self.sample_data, &mut self.report, |r| {
            [&mut r.prev, &mut r.next]
        });
        Ok(())
    }

    fn convert_values(&mut self) -> Result<(), LoadError> {
        self.global_from_ego = rigid_transforms(&self.ego_pose, |r| (&r.translation, &r.rotation))?;
        self.ego_from_sensor =
            rigid_transforms(&self.calibrated_sensor, |r| (&r.translation, &r.rotation))?;
        let t = &self.calibrated_sensor;
        self.intrinsic = t
            .records
            .iter()
            .enumerate()
            .map(|(i, r)| match r.camera_intrinsic.as_slice() {
                [] => Ok(None),
                rows if rows.len() == 3
                    && rows
                        .iter()
                        .all(|row| row.len() == 3 && row.iter().all(|v| v.is_finite())) =>
                {
                    Ok(Some(Matrix3::from_fn(|r, c| rows[r][c])))
                }
                rows => Err(t.problem(i, RecordProblem::Intrinsic(format!("{rows:?}")))),
            })
            .collect::<Result<_, _>>()?;
        let t = &self.sample_annotation;
        self.box_in_global = t
            .records
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let pose = isometry_from_wxyz(&r.translation, &r.rotation).map_err(|source| {
                    let field = match source {
                        crate::geometry::RotationError::Translation(_) => "translation",
                        _ => "rotation",
                    };
                    t.problem(i, RecordProblem::Rotation { field, source })
                })?;
                let size_lwh = match r.size.as_slice() {
                    [w, l, h] if [w, l, h].iter().all(|v| v.is_finite() && **v > 0.0) => {
                        [*l, *w, *h]
                    }
                    other => return Err(t.problem(i, RecordProblem::Size(other.to_vec()))),
                };
                Ok(Box3 {
                    center: Point3::from(pose.translation.vector),
                    size_lwh,
                    rotation: pose.rotation,
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(())
    }

    fn build_indexes(&mut self) {
        let n = self.sample.len();
        let mut keyframes: Vec<Vec<(String, usize)>> = vec![Vec::new(); n];
        for (i, sd) in self.sample_data.records.iter().enumerate() {
            if !sd.is_key_frame {
                continue;
            }
            // References were checked, so these lookups succeed.
            let (Some(s), Some(cs)) = (
                self.sample.index_of(&sd.sample_token),
                self.calibrated_sensor.get(&sd.calibrated_sensor_token),
            ) else {
                continue;
            };
            if let Some(sensor) = self.sensor.get(&cs.sensor_token) {
                keyframes[s].push((sensor.channel.clone(), i));
            }
        }
        for k in &mut keyframes {
            k.sort();
        }
        let mut anns: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (i, a) in self.sample_annotation.records.iter().enumerate() {
            if let Some(s) = self.sample.index_of(&a.sample_token) {
                anns[s].push(i);
            }
        }
        let records = &self.sample_annotation.records;
        for a in &mut anns {
            a.sort_by(|x, y| records[*x].token.cmp(&records[*y].token));
        }
        self.keyframes = keyframes;
        self.annotations_of_sample = anns;
    }

    /// The key-frame sample_data of `sample` (by position) on `channel`.
    pub fn keyframe(&self, sample: usize, channel: &str) -> Option<&SampleData> {
        let frames = self.keyframes.get(sample)?;
        let i = frames.iter().find(|(c, _)| c == channel)?.1;
        Some(&self.sample_data.records[i])
    }

    /// The samples of a scene in time order, following `first_sample_token` and `next`.
    pub fn scene_samples(&self, scene: &Scene) -> Vec<&Sample> {
        let mut out = Vec::new();
        let mut cur = self.sample.get(&scene.first_sample_token);
        while let Some(s) = cur {
            // A cyclic next chain would loop forever; the table length bounds it.
            if out.len() > self.sample.len() {
                break;
            }
            out.push(s);
            cur = s.next.as_ref().and_then(|n| self.sample.get(n));
        }
        out
    }
}
