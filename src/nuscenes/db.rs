//! The loaded database: all 13 tables, one token index per table, reference
//! checks, and the rotations converted once into typed transforms.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::json_location::JsonLocation;
use nalgebra::{Isometry3, Matrix3};

use super::cache;
use super::compact::{
    AnnotationSink, AnnotationTable, EgoPoseSink, EgoPoseTable, Lookup, SampleDataRow,
    SampleDataSink, SampleDataTable, TokenHashBuilder, index_tokens, resolve_links,
    resolve_required,
};
use super::error::{LoadError, RecordProblem};
use super::stream::parse_array;
use super::tables::*;
use super::token::Token;
use crate::geometry::isometry_from_wxyz;

/// One table: its records in file order and an index from token to position.
#[derive(Debug)]
pub struct Table<T: Record> {
    path: PathBuf,
    records: Vec<T>,
    index: HashMap<Token<T>, usize, TokenHashBuilder>,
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
                LoadError::File(crate::files::FileError::Io {
                    path: path.clone(),
                    source,
                })
            }
        })?;
        let records: Vec<T> = serde_json::from_slice(&bytes).map_err(|e| {
            let at = JsonLocation::from(&e);
            crate::files::FileError::Json {
                path: path.clone(),
                line: at.line,
                column: at.column,
                message: at.message,
            }
        })?;
        let mut index =
            HashMap::with_capacity_and_hasher(records.len(), TokenHashBuilder::default());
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

    /// The records in file order; a position is an index into this slice.
    pub fn records(&self) -> &[T] {
        &self.records
    }
    /// Number of records.
    pub fn len(&self) -> usize {
        self.records.len()
    }
    /// Whether the table has no records.
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }
    /// Position in [`Table::records`] of the record with `token`.
    pub fn index_of(&self, token: &Token<T>) -> Option<usize> {
        self.index.get(token).copied()
    }
    /// The record with `token`, if there is one.
    pub fn get(&self, token: &Token<T>) -> Option<&T> {
        self.index_of(token).map(|i| &self.records[i])
    }
    /// [`Table::index_of`] for a token as text.
    pub fn index_of_str(&self, token: &str) -> Option<usize> {
        self.index.get(token).copied()
    }
    /// The JSON file the table was read from.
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

/// Whether and where to keep the compact cache of the big tables.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum TableCache {
    /// Never read or write a cache.
    Off,
    /// `DATAROOT/.saqa-cache/VERSION.tables`: read when valid; written when
    /// the tables add up to at least [`AUTO_CACHE_MIN_BYTES`] and the
    /// dataroot is writable (a read-only dataroot just loads from JSON).
    #[default]
    Auto,
    /// This file: read when valid, else written (whatever the table size).
    At(PathBuf),
}

/// Tables smaller than this together load from JSON faster than a cache pays off.
pub const AUTO_CACHE_MIN_BYTES: u64 = 64 << 20;

/// How to load.
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// Whether and where to keep the cache of the big tables (default [`TableCache::Auto`]).
    pub cache: TableCache,
}

/// What happened with the table cache.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum CacheStatus {
    /// No cache involved (off, or small tables under `Auto`).
    #[default]
    NotUsed,
    /// The big tables came from this cache.
    Hit(PathBuf),
    /// Loaded from JSON and wrote this cache (`reason`: why the old one, if any, was not used).
    Written {
        /// The cache file written.
        path: PathBuf,
        /// Why the cache there was not read, e.g. `no cache yet`.
        reason: String,
    },
    /// Loaded from JSON; the cache could not be written (`reason`).
    Unwritable {
        /// The cache file that could not be written.
        path: PathBuf,
        /// The error that stopped the write.
        reason: String,
    },
}

/// A nuScenes-schema database (nuScenes v1.0-trainval / -mini / -test, or Lyft).
///
/// The ten small tables are typed records ([`Table`]); the three big ones
/// (sample_data, ego_pose, sample_annotation) are compact columns with
/// references resolved to positions ([`SampleDataTable`], [`EgoPoseTable`],
/// [`AnnotationTable`]).
#[derive(Debug)]
pub struct NuScenes {
    /// The dataset root: it holds the version folder, and sample_data filenames are
    /// relative to it.
    pub dataroot: PathBuf,
    /// The version folder under the dataroot, e.g. `v1.0-mini`.
    pub version: String,
    /// `attribute.json`: object properties such as `vehicle.moving`.
    pub attribute: Table<Attribute>,
    /// `calibrated_sensor.json`: sensor poses in the ego frame and camera intrinsics.
    pub calibrated_sensor: Table<CalibratedSensor>,
    /// `category.json`: object classes.
    pub category: Table<Category>,
    /// `ego_pose.json`: vehicle poses in the global frame.
    pub ego_pose: EgoPoseTable,
    /// `instance.json`: the annotated objects, each with its track of annotations.
    pub instance: Table<Instance>,
    /// `log.json`: the recorded drives and their locations.
    pub log: Table<Log>,
    /// `map.json`: map masks and the logs recorded on them.
    pub map: Table<Map>,
    /// `sample.json`: the annotated key frames.
    pub sample: Table<Sample>,
    /// `sample_annotation.json`: the 3D boxes in the global frame, one per object and sample.
    pub sample_annotation: AnnotationTable,
    /// `sample_data.json`: every camera image and lidar or radar sweep.
    pub sample_data: SampleDataTable,
    /// `scene.json`: the scenes, each a chain of samples.
    pub scene: Table<Scene>,
    /// `sensor.json`: the sensor channels.
    pub sensor: Table<Sensor>,
    /// `visibility.json`: the visibility bins of annotations.
    pub visibility: Table<Visibility>,
    /// `ego_from_sensor` of each calibrated_sensor record, by position.
    pub(crate) ego_from_sensor: Vec<Isometry3<f64>>,
    /// Intrinsic of each calibrated_sensor record (`None` for non-cameras).
    pub(crate) intrinsic: Vec<Option<Matrix3<f64>>>,
    /// Sensor position of each calibrated_sensor record.
    pub(crate) sensor_of: Vec<usize>,
    /// Category position of each instance.
    pub(crate) category_of: Vec<usize>,
    /// Per sample (by position): the key-frame sample_data, as (sensor, position), sorted by channel.
    pub(crate) keyframes: Vec<Vec<(u32, u32)>>,
    /// Per sample (by position): its annotations' positions, sorted by token.
    pub(crate) annotations_of_sample: Vec<Vec<u32>>,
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
    /// How many links dangle, per (table, field), e.g. `("sample_data", "prev")`; only
    /// fields with at least one are listed.
    pub dangling_links: std::collections::BTreeMap<(&'static str, &'static str), usize>,
    /// Whether the big tables came from the cache.
    pub cache: CacheStatus,
}

impl LoadReport {
    fn count_link(&mut self, table: &'static str, field: &'static str) {
        *self.dangling_links.entry((table, field)).or_default() += 1;
    }
    /// Dangling links of all tables and fields together.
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
    /// Load `dataroot/version/*.json` and check every reference and value,
    /// with the table cache under `TableCache::Auto`.
    pub fn load(dataroot: impl AsRef<Path>, version: &str) -> Result<Self, LoadError> {
        Self::load_with(dataroot, version, &LoadOptions::default())
    }

    /// [`NuScenes::load`] with explicit options.
    pub fn load_with(
        dataroot: impl AsRef<Path>,
        version: &str,
        options: &LoadOptions,
    ) -> Result<Self, LoadError> {
        let dataroot = dataroot.as_ref().to_path_buf();
        let plain = !version.is_empty()
            && version != "."
            && version != ".."
            && !version.contains(['/', '\\'])
            && !Path::new(version).is_absolute();
        if !plain {
            return Err(LoadError::Version {
                version: version.to_string(),
            });
        }
        let dir = dataroot.join(version);
        if !dir.is_dir() {
            return Err(LoadError::File(crate::files::FileError::Io {
                path: dir,
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "no such table folder (expected DATAROOT/VERSION, e.g. v1.0-trainval)",
                ),
            }));
        }
        for table in TABLE_NAMES {
            let path = dir.join(format!("{table}.json"));
            match crate::files::regular_file(&path) {
                Ok(()) => {}
                Err(crate::files::FileProblem::Missing) => {
                    return Err(LoadError::MissingTable {
                        dir: dir.clone(),
                        table,
                    });
                }
                Err(problem) => return Err(LoadError::NotAFile { path, problem }),
            }
        }
        let small = SmallTables::load(&dir)?;
        let key = cache::Key::of(&dir).ok();
        let cache_path = match (&options.cache, &key) {
            (TableCache::Off, _) | (_, None) => None,
            (TableCache::Auto, Some(_)) => Some(cache::auto_path(&dataroot, version)),
            (TableCache::At(p), Some(_)) => Some(p.clone()),
        };
        let mut report = LoadReport::default();
        let mut miss = None;
        let mut cached = None;
        if let (Some(path), Some(key)) = (&cache_path, &key) {
            match cache::read(path, key, &dir).and_then(|c| {
                cache::check_bounds(
                    &c,
                    small.sample.len(),
                    small.calibrated_sensor.len(),
                    small.instance.len(),
                    small.visibility.len(),
                    small.attribute.len(),
                )
                .map(|()| c)
            }) {
                Ok(c) => cached = Some(c),
                Err(m) => miss = Some(m),
            }
        }
        let (sample_data, ego_pose, sample_annotation, dangling) = match cached {
            Some(c) => {
                report.cache = CacheStatus::Hit(cache_path.clone().unwrap_or_default());
                (c.sample_data, c.ego_pose, c.sample_annotation, c.dangling)
            }
            None => {
                let (sd, ep, ann, mut dangling) = big_tables_from_json(&dir, &small)?;
                // instance first/last annotation links.
                let instances = &small.instance.records;
                let missing = |link: fn(&Instance) -> &str| {
                    instances
                        .iter()
                        .filter(|r| ann.index_of(link(r)).is_none())
                        .count() as u64
                };
                dangling.instance_first = missing(|r| r.first_annotation_token.as_str());
                dangling.instance_last = missing(|r| r.last_annotation_token.as_str());
                if let (Some(path), Some(key)) = (&cache_path, &key) {
                    let wanted = match options.cache {
                        TableCache::Auto => key.total_bytes() >= AUTO_CACHE_MIN_BYTES,
                        _ => true,
                    };
                    if wanted {
                        let reason = miss.as_ref().map(ToString::to_string).unwrap_or_default();
                        report.cache = match cache::write(path, key, &sd, &ep, &ann, &dangling) {
                            Ok(()) => CacheStatus::Written {
                                path: path.clone(),
                                reason,
                            },
                            Err(e) => CacheStatus::Unwritable {
                                path: path.clone(),
                                reason: e.to_string(),
                            },
                        };
                    }
                }
                (sd, ep, ann, dangling)
            }
        };
        for ((table, field), n) in BIG_TABLE_LINKS.iter().zip(dangling.counts()) {
            if n > 0 {
                report.dangling_links.insert((table, field), n as usize);
            }
        }
        let SmallTables {
            attribute,
            calibrated_sensor,
            category,
            instance,
            log,
            map,
            sample,
            scene,
            sensor,
            visibility,
        } = small;
        let mut db = NuScenes {
            attribute,
            calibrated_sensor,
            category,
            ego_pose,
            instance,
            log,
            map,
            sample,
            sample_annotation,
            sample_data,
            scene,
            sensor,
            visibility,
            dataroot,
            version: version.to_string(),
            ego_from_sensor: Vec::new(),
            intrinsic: Vec::new(),
            sensor_of: Vec::new(),
            category_of: Vec::new(),
            keyframes: Vec::new(),
            annotations_of_sample: Vec::new(),
            report,
        };
        db.check_small_references()?;
        db.check_scene_names()?;
        db.convert_values()?;
        db.build_indexes();
        db.check_chains()?;
        db.check_names_and_paths()?;
        Ok(db)
    }

    /// Paths and names that saqa joins to a root or writes into file names:
    /// `sample_data.filename` stays inside the dataroot, `log.location`
    /// (a map file name) and sample tokens (record ids, image names) are
    /// plain names.
    fn check_names_and_paths(&self) -> Result<(), LoadError> {
        let sd = &self.sample_data;
        for i in 0..sd.len() {
            let f = sd.filename.get(i);
            if let Err(problem) = crate::files::confined(f) {
                return Err(LoadError::Record {
                    path: self.dataroot.join(&self.version).join("sample_data.json"),
                    index: i,
                    token: sd.tokens.column.get(i).to_string(),
                    problem: RecordProblem::UnconfinedPath {
                        field: "filename",
                        value: f.to_string(),
                        problem,
                    },
                });
            }
        }
        let t = &self.log;
        for (i, r) in t.records.iter().enumerate() {
            if !crate::files::plain_name(&r.location) {
                return Err(t.problem(
                    i,
                    RecordProblem::NotAPlainName {
                        field: "location",
                        value: r.location.clone(),
                    },
                ));
            }
        }
        let t = &self.sample;
        for (i, r) in t.records.iter().enumerate() {
            let token = r.token.to_string();
            if !crate::files::plain_name(&token) {
                return Err(t.problem(
                    i,
                    RecordProblem::NotAPlainName {
                        field: "token",
                        value: token,
                    },
                ));
            }
        }
        Ok(())
    }

    /// Splits name scenes: two scenes of one name would silently share a split entry.
    fn check_scene_names(&self) -> Result<(), LoadError> {
        let t = &self.scene;
        let mut first: HashMap<&str, usize> = HashMap::new();
        for (i, r) in t.records.iter().enumerate() {
            if let Some(&f) = first.get(r.name.as_str()) {
                return Err(t.problem(
                    i,
                    RecordProblem::DuplicateSceneName {
                        name: r.name.clone(),
                        first: f,
                    },
                ));
            }
            first.insert(&r.name, i);
        }
        Ok(())
    }

    /// `next` chains (keyframes, annotation tracks) must end: a cycle would
    /// make every walk along it repeat records.
    fn check_chains(&self) -> Result<(), LoadError> {
        let samples = self.sample.records();
        let next = |i: usize| {
            samples[i]
                .next
                .as_ref()
                .and_then(|t| self.sample.index_of(t))
        };
        if let Some(cycle) = find_cycle(samples.len(), next) {
            return Err(LoadError::Cycle {
                path: self.sample.path().to_path_buf(),
                tokens: cycle
                    .into_iter()
                    .map(|i| samples[i].token.to_string())
                    .collect(),
            });
        }
        let anns = &self.sample_annotation;
        if let Some(cycle) = find_cycle(anns.len(), |i| anns.next_of(i)) {
            return Err(LoadError::Cycle {
                path: self
                    .dataroot
                    .join(&self.version)
                    .join("sample_annotation.json"),
                tokens: cycle
                    .into_iter()
                    .map(|i| anns.tokens.column.get(i).to_string())
                    .collect(),
            });
        }
        Ok(())
    }

    fn check_small_references(&mut self) -> Result<(), LoadError> {
        let t = &self.calibrated_sensor;
        for (i, r) in t.records.iter().enumerate() {
            t.check_ref(i, "sensor_token", &self.sensor, &r.sensor_token)?;
        }
        let t = &self.instance;
        for (i, r) in t.records.iter().enumerate() {
            t.check_ref(i, "category_token", &self.category, &r.category_token)?;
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
        Ok(())
    }

    fn convert_values(&mut self) -> Result<(), LoadError> {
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
                    let m = Matrix3::from_fn(|r, c| rows[r][c]);
                    let det = m.determinant();
                    if m[(0, 0)] > 0.0 && m[(1, 1)] > 0.0 && det.is_finite() && det.abs() > 1e-9 {
                        Ok(Some(m))
                    } else {
                        Err(t.problem(i, RecordProblem::SingularIntrinsic(format!("{rows:?}"))))
                    }
                }
                rows => Err(t.problem(i, RecordProblem::Intrinsic(format!("{rows:?}")))),
            })
            .collect::<Result<_, _>>()?;
        // References were checked, so these lookups succeed.
        self.sensor_of = t
            .records
            .iter()
            .map(|r| self.sensor.index_of(&r.sensor_token).unwrap_or(0))
            .collect();
        self.category_of = self
            .instance
            .records
            .iter()
            .map(|r| self.category.index_of(&r.category_token).unwrap_or(0))
            .collect();
        Ok(())
    }

    fn build_indexes(&mut self) {
        let n = self.sample.len();
        let sd = &self.sample_data;
        let mut keyframes: Vec<Vec<(u32, u32)>> = vec![Vec::new(); n];
        for i in 0..sd.len() {
            if sd.is_key_frame[i] {
                let sensor = self.sensor_of[sd.calibrated_sensor[i] as usize];
                keyframes[sd.sample[i] as usize].push((sensor as u32, i as u32));
            }
        }
        let sensors = self.sensor.records();
        for k in &mut keyframes {
            k.sort_by(|a, b| {
                (sensors[a.0 as usize].channel.as_str(), a.1)
                    .cmp(&(sensors[b.0 as usize].channel.as_str(), b.1))
            });
        }
        let ann = &self.sample_annotation;
        let mut anns: Vec<Vec<u32>> = vec![Vec::new(); n];
        for i in 0..ann.len() {
            anns[ann.sample[i] as usize].push(i as u32);
        }
        let tokens = &ann.tokens.column;
        use rayon::prelude::*;
        anns.par_iter_mut()
            .for_each(|a| a.sort_by(|x, y| tokens.get(*x as usize).cmp(tokens.get(*y as usize))));
        self.keyframes = keyframes;
        self.annotations_of_sample = anns;
    }

    /// Position of the key-frame sample_data of `sample` (by position) on `channel`.
    pub fn keyframe_index(&self, sample: usize, channel: &str) -> Option<usize> {
        let frames = self.keyframes.get(sample)?;
        let sensors = self.sensor.records();
        frames
            .iter()
            .find(|(s, _)| sensors[*s as usize].channel == channel)
            .map(|(_, i)| *i as usize)
    }

    /// The key-frame sample_data of `sample` (by position) on `channel`.
    pub fn keyframe(&self, sample: usize, channel: &str) -> Option<SampleDataRow<'_>> {
        self.keyframe_index(sample, channel)
            .map(|i| self.sample_data.get(i))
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

/// The records of one cycle of the functional graph `next` over `0..n`, if
/// there is one (each record is visited once: linear time).
fn find_cycle(n: usize, next: impl Fn(usize) -> Option<usize>) -> Option<Vec<usize>> {
    // 0: not seen, 1: on the current walk, 2: known to reach an end.
    let mut state = vec![0u8; n];
    let mut walk = Vec::new();
    for start in 0..n {
        if state[start] != 0 {
            continue;
        }
        walk.clear();
        let mut cur = Some(start);
        while let Some(i) = cur {
            match state[i] {
                0 => {
                    state[i] = 1;
                    walk.push(i);
                    cur = next(i).filter(|&j| j < n);
                }
                1 => {
                    let from = walk.iter().position(|&w| w == i).unwrap_or(0);
                    return Some(walk[from..].to_vec());
                }
                _ => break,
            }
        }
        for &w in &walk {
            state[w] = 2;
        }
    }
    None
}

/// The ten small tables, typed.
struct SmallTables {
    attribute: Table<Attribute>,
    calibrated_sensor: Table<CalibratedSensor>,
    category: Table<Category>,
    instance: Table<Instance>,
    log: Table<Log>,
    map: Table<Map>,
    sample: Table<Sample>,
    scene: Table<Scene>,
    sensor: Table<Sensor>,
    visibility: Table<Visibility>,
}

impl SmallTables {
    fn load(dir: &Path) -> Result<Self, LoadError> {
        // The three largest parse beside the rest.
        let ((instance, sample), (calibrated_sensor, rest)) = rayon::join(
            || rayon::join(|| Table::load(dir), || Table::load(dir)),
            || {
                rayon::join(
                    || Table::load(dir),
                    || -> Result<_, LoadError> {
                        Ok((
                            Table::load(dir)?,
                            Table::load(dir)?,
                            Table::load(dir)?,
                            Table::load(dir)?,
                            Table::load(dir)?,
                            Table::load(dir)?,
                            Table::load(dir)?,
                        ))
                    },
                )
            },
        );
        let (attribute, category, log, map, scene, sensor, visibility) = rest?;
        Ok(SmallTables {
            attribute,
            calibrated_sensor: calibrated_sensor?,
            category,
            instance: instance?,
            log,
            map,
            sample: sample?,
            scene,
            sensor,
            visibility,
        })
    }
}

/// Read the three big tables from JSON, resolve their references, and
/// count their dangling prev/next links (the instance links are counted by
/// the caller).
fn big_tables_from_json(
    dir: &Path,
    small: &SmallTables,
) -> Result<
    (
        SampleDataTable,
        EgoPoseTable,
        AnnotationTable,
        DanglingLinks,
    ),
    LoadError,
> {
    let sample = |t: &str| small.sample.index_of_str(t);
    let calibrated_sensor = |t: &str| small.calibrated_sensor.index_of_str(t);
    let instance = |t: &str| small.instance.index_of_str(t);
    let visibility = |t: &str| small.visibility.index_of_str(t);
    let attribute = |t: &str| small.attribute.index_of_str(t);
    let (sd, (ep, ann)) = rayon::join(
        || {
            let mut sink = SampleDataSink {
                table: SampleDataTable {
                    path: dir.join("sample_data.json"),
                    ..Default::default()
                },
                sample: Lookup::new(&sample),
                calibrated_sensor: Lookup::new(&calibrated_sensor),
                pending: Default::default(),
            };
            parse_array(&sink.table.path.clone(), &mut sink)?;
            index_tokens(&sink.table.path, &sink.table.tokens)?;
            Ok::<_, LoadError>(sink)
        },
        || {
            rayon::join(
                || {
                    let mut sink = EgoPoseSink {
                        table: EgoPoseTable {
                            path: dir.join("ego_pose.json"),
                            ..Default::default()
                        },
                    };
                    parse_array(&sink.table.path.clone(), &mut sink)?;
                    index_tokens(&sink.table.path, &sink.table.tokens)?;
                    Ok::<_, LoadError>(sink.table)
                },
                || {
                    let mut sink = AnnotationSink {
                        table: AnnotationTable {
                            path: dir.join("sample_annotation.json"),
                            ..Default::default()
                        },
                        sample: Lookup::new(&sample),
                        instance: Lookup::new(&instance),
                        visibility: Lookup::new(&visibility),
                        attribute: Lookup::new(&attribute),
                        pending: Default::default(),
                    };
                    parse_array(&sink.table.path.clone(), &mut sink)?;
                    index_tokens(&sink.table.path, &sink.table.tokens)?;
                    let (prev, a) = resolve_links(&sink.pending[0], &sink.table.tokens, -1);
                    let (next, b) = resolve_links(&sink.pending[1], &sink.table.tokens, 1);
                    sink.table.prev = prev;
                    sink.table.next = next;
                    Ok::<_, LoadError>((sink.table, [a as u64, b as u64]))
                },
            )
        },
    );
    let mut sd = sd?;
    let ep = ep?;
    let (ann, ann_dangling) = ann?;
    // sample_data -> ego_pose is required; prev/next may dangle.
    let ego = resolve_required(&sd.pending[0], &ep.tokens).map_err(|i| LoadError::Record {
        path: sd.table.path.clone(),
        index: i,
        token: sd.table.tokens.column.get(i).to_string(),
        problem: RecordProblem::DanglingToken {
            field: "ego_pose_token",
            table: "ego_pose",
            token: sd.pending[0].get(i).to_string(),
        },
    })?;
    sd.table.ego_pose = ego;
    let (prev, a) = resolve_links(&sd.pending[1], &sd.table.tokens, -1);
    let (next, b) = resolve_links(&sd.pending[2], &sd.table.tokens, 1);
    sd.table.prev = prev;
    sd.table.next = next;
    Ok((
        sd.table,
        ep,
        ann,
        DanglingLinks {
            annotation_prev: ann_dangling[0],
            annotation_next: ann_dangling[1],
            sample_data_prev: a as u64,
            sample_data_next: b as u64,
            ..DanglingLinks::default()
        },
    ))
}
