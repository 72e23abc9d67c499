//! The scene source: the nuScenes tables joined with the OpenLane-V2 lanes,
//! and a split's scene names turned into its samples in order. Generation,
//! the loader, `inspect`, `show`, `bench` and `train` all read keyframes
//! through here.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::nuscenes::{KeyframeOptions, NuScenes, SceneError};
use crate::openlane::{OpenLaneError, SubsetIndex};
use crate::scene::{CameraChannel, Keyframe};

/// Why a keyframe could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The nuScenes tables or sensor files.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// The OpenLane-V2 frame of the keyframe.
    #[error(transparent)]
    OpenLane(#[from] OpenLaneError),
}

/// Why [`inspect`] failed.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    /// The keyframe could not be built.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// Something other than a regular file stands where the LIDAR_TOP sweep
    /// should be (a missing sweep is reported, not an error).
    #[error("{}: {problem}", path.display())]
    Sweep {
        /// The sweep's path.
        path: PathBuf,
        /// What is there instead.
        problem: crate::files::FileProblem,
    },
    /// Lanes were asked for, but the keyframe has no CAM_FRONT, by whose
    /// timestamp OpenLane-V2 frames are matched.
    #[error("sample {sample}: no CAM_FRONT, which OpenLane-V2 frames are matched by")]
    NoFrontCamera {
        /// The sample token.
        sample: String,
    },
}

/// A keyframe as `saqa inspect` shows it, and what a front end reports
/// beside it.
#[derive(Debug, Clone)]
pub struct Inspection {
    /// The inspect JSON ([`crate::scene::inspect_json`]); `lanes` only when
    /// an OpenLane-V2 index was given.
    pub json: serde_json::Value,
    /// The LIDAR_TOP sweep when its file does not exist (a tables-only
    /// world): `lidar_points` is then null.
    pub missing_sweep: Option<PathBuf>,
    /// An index was given but has no frame for the sample: `lanes` is empty.
    pub no_lane_frame: bool,
}

/// Inspect one keyframe: its scene model with the sweep's points when the
/// sweep exists, and its lanes when `openlane` is given. A missing sweep is
/// reported, not an error; anything else standing in its place is.
pub fn inspect(
    db: &NuScenes,
    openlane: Option<&SubsetIndex>,
    sample_token: &str,
) -> Result<Inspection, InspectError> {
    let mut scene = db
        .build_keyframe(sample_token, KeyframeOptions { load_points: false })
        .map_err(SourceError::from)?;
    let missing_sweep = match crate::files::regular_file(&scene.lidar.path) {
        Ok(()) => {
            let points =
                crate::nuscenes::sweep_points_in_ego(&scene.lidar).map_err(SourceError::from)?;
            scene.lidar.points = Some(points);
            None
        }
        Err(crate::files::FileProblem::Missing) => Some(scene.lidar.path.clone()),
        Err(problem) => {
            return Err(InspectError::Sweep {
                path: scene.lidar.path.clone(),
                problem,
            });
        }
    };
    let mut no_lane_frame = false;
    if let Some(index) = openlane {
        if scene.camera(CameraChannel::Front).is_none() {
            return Err(InspectError::NoFrontCamera {
                sample: sample_token.to_string(),
            });
        }
        match frame_of(index, &scene).map_err(SourceError::from)? {
            Some(frame) => {
                scene.lanes = frame.lanes;
                scene.lane_map = frame.lane_map;
            }
            None => no_lane_frame = true,
        }
    }
    Ok(Inspection {
        json: crate::scene::inspect_json(&scene, openlane.is_some()),
        missing_sweep,
        no_lane_frame,
    })
}

/// The nuScenes + OpenLane-V2 join: the lanes (and lane-segment map) of a
/// keyframe, in its ego frame, from the OpenLane-V2 frame of its scene at its
/// CAM_FRONT timestamp; `None` when the index has no such frame or the
/// keyframe no CAM_FRONT.
pub fn frame_of(
    index: &SubsetIndex,
    scene: &Keyframe,
) -> Result<Option<crate::openlane::FrameLanes>, OpenLaneError> {
    let Some(front) = scene.camera(CameraChannel::Front) else {
        return Ok(None);
    };
    index.frame_for(
        &scene.scene_token,
        front.timestamp_us,
        &scene.ego_from_global,
    )
}

/// The scene model of a sample with its lanes and lane-segment map (when
/// OpenLane-V2 covers it, see [`frame_of`]).
pub fn keyframe_with_lanes(
    db: &NuScenes,
    openlane: Option<&SubsetIndex>,
    token: &str,
    options: KeyframeOptions,
) -> Result<Keyframe, SourceError> {
    let mut scene = db.build_keyframe(token, options)?;
    if let Some(index) = openlane
        && let Some(frame) = frame_of(index, &scene)?
    {
        scene.lanes = frame.lanes;
        scene.lane_map = frame.lane_map;
    }
    Ok(scene)
}

/// The samples of a split's scenes.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SplitSamples {
    /// Sample tokens in (scene name, timestamp) order.
    pub samples: Vec<String>,
    /// Scenes found in the tables.
    pub scenes: usize,
    /// Scene names not in the tables (e.g. a mini database with the full split lists).
    pub scenes_not_in_tables: usize,
    /// Scenes in the tables whose `first_sample_token` is not in sample.json
    /// (a trimmed database): they give no samples.
    pub scenes_without_samples: usize,
}

/// A scene shard: the `index`-th of `count` contiguous ranges of a split's
/// name-sorted scenes (`--shard K/N`), for job arrays. Shards' outputs in
/// shard order are the unsharded output. (Dividing an epoch among training
/// processes is a rank [`Partition`](crate::loader::Partition).)
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// K: the range kept, from 0 (`index < count`).
    pub index: usize,
    /// N: how many contiguous ranges the sorted scene list is cut into.
    pub count: usize,
}

impl Shard {
    /// All of the split's scenes.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// The `index`-th of `count` contiguous scene ranges; `index < count`.
    pub fn new(index: usize, count: usize) -> Result<Shard, String> {
        if count == 0 || index >= count {
            return Err(format!(
                "scene shard {index}/{count}: need 0 <= K < N (the K-th of N contiguous ranges of the split's scenes)"
            ));
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    /// `K/N`, as `--shard` takes it.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    /// `K/N`, as `--shard` takes it.
    fn from_str(s: &str) -> Result<Self, String> {
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| format!("scene shard {s:?}: expected K/N, e.g. 0/4"))?;
        let index: usize = k
            .trim()
            .parse()
            .map_err(|_| format!("scene shard {s:?}: K is not a number"))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("scene shard {s:?}: N is not a number"))?;
        Shard::new(index, count)
    }
}

/// The split generate and the loader read unless another is named.
pub const DEFAULT_SPLIT: &str = "train";

/// The samples of the scenes named `names` (sorted by name, repeats
/// dropped), keeping scene shard K of N: the contiguous range
/// `[K * n / N, (K + 1) * n / N)` of that sorted list of n names, so the
/// shards' samples in shard order are the unsharded samples ([`Shard::ALL`]
/// keeps all).
pub fn split_samples(db: &NuScenes, names: &[String], shard: Shard) -> SplitSamples {
    let mut sorted: Vec<&String> = names.iter().collect();
    sorted.sort();
    sorted.dedup();
    let by_name: BTreeMap<&str, &crate::nuscenes::tables::Scene> = db
        .scene
        .records()
        .iter()
        .map(|s| (s.name.as_str(), s))
        .collect();
    let (index, count) = (shard.index, shard.count.max(1));
    let n = sorted.len();
    let range = index * n / count..((index + 1) * n / count).min(n);
    let mut out = SplitSamples::default();
    for name in sorted.get(range).unwrap_or_default() {
        match by_name.get(name.as_str()) {
            Some(scene) => {
                out.scenes += 1;
                let samples = db.scene_samples(scene);
                if samples.is_empty() {
                    out.scenes_without_samples += 1;
                }
                out.samples
                    .extend(samples.iter().map(|s| s.token.to_string()));
            }
            None => out.scenes_not_in_tables += 1,
        }
    }
    out
}

/// Where a dataset is: every field optional, as the CLI's `--dataroot`,
/// `--version`, `--openlane` and `--splits`.
#[derive(Debug, Clone, Default)]
pub struct OpenOptions {
    /// nuScenes dataroot. `None`: the bundled example data (with its lanes).
    pub dataroot: Option<PathBuf>,
    /// Table folder under the dataroot. `None`: the only folder holding a
    /// `sample.json`, or, of several, the only one named `v1.0-*`.
    pub version: Option<String>,
    /// OpenLane-V2 subset_B root. `None`: the bundled lanes when the
    /// dataroot is the bundled one, else no lanes.
    pub openlane: Option<PathBuf>,
    /// Splits JSON. `None`: `DATAROOT/splits.json`, else the OpenLane-V2
    /// index's splits when lanes are given.
    pub splits: Option<PathBuf>,
}

/// Why a dataset could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The dataroot is not a folder.
    #[error("dataroot {} is not a folder", path.display())]
    NoDataroot {
        /// The dataroot.
        path: PathBuf,
    },
    /// The dataroot holds no, or several, table folders.
    #[error("{}: {message}", path.display())]
    Version {
        /// The dataroot.
        path: PathBuf,
        /// What was found.
        message: String,
    },
    /// The tables.
    #[error("loading {}/{version}: {source}", dataroot.display())]
    Load {
        /// The dataroot.
        dataroot: PathBuf,
        /// The table folder.
        version: String,
        /// Why.
        source: Box<crate::nuscenes::LoadError>,
    },
    /// The OpenLane-V2 index.
    #[error(transparent)]
    OpenLane(#[from] OpenLaneError),
    /// The splits.
    #[error(transparent)]
    Splits(#[from] crate::splits::SplitError),
}

/// The bundled example data: `fixtures/nuscenes` under the current folder,
/// or under the source checkout saqa was built from.
pub fn bundled_dataroot() -> PathBuf {
    let here = PathBuf::from("fixtures/nuscenes");
    if here.is_dir() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/nuscenes")
}

/// The table folder of `dataroot`: the only subfolder holding a
/// `sample.json`, or, of several, the only one named `v1.0-*`.
pub fn resolve_version(dataroot: &Path) -> Result<String, OpenError> {
    let err = |message: String| OpenError::Version {
        path: dataroot.to_path_buf(),
        message,
    };
    let mut found: Vec<String> = std::fs::read_dir(dataroot)
        .map_err(|e| err(format!("cannot read the folder ({e})")))?
        .filter_map(Result::ok)
        .filter(|e| e.path().join("sample.json").is_file())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    found.sort();
    let nuscenes: Vec<&String> = found.iter().filter(|v| v.starts_with("v1.0-")).collect();
    match (found.as_slice(), nuscenes.as_slice()) {
        ([one], _) => Ok(one.clone()),
        ([], _) => Err(err("no table folder with a sample.json".into())),
        (_, [one]) => Ok((*one).clone()),
        (many, _) => Err(err(format!(
            "several table folders ({}); name the version",
            many.join(", ")
        ))),
    }
}

/// An opened dataset: the tables, the lanes and the splits.
#[derive(Clone)]
pub struct Source {
    /// The dataroot.
    pub dataroot: PathBuf,
    /// The table folder.
    pub version: String,
    /// The tables.
    pub db: Arc<NuScenes>,
    /// The OpenLane-V2 lanes, when given (or bundled).
    pub openlane: Option<Arc<SubsetIndex>>,
    /// The splits, when a source for them was found.
    pub splits: Option<Arc<crate::splits::Splits>>,
}

impl Source {
    /// Open a dataset (see [`OpenOptions`] for the defaults).
    pub fn open(options: &OpenOptions) -> Result<Source, OpenError> {
        let bundled = options.dataroot.is_none();
        let dataroot = options.dataroot.clone().unwrap_or_else(bundled_dataroot);
        if !dataroot.is_dir() {
            return Err(OpenError::NoDataroot { path: dataroot });
        }
        let version = match &options.version {
            Some(v) => v.clone(),
            None => resolve_version(&dataroot)?,
        };
        let openlane_root = options.openlane.clone().or_else(|| {
            let root = dataroot.with_file_name("openlane");
            (bundled && root.is_dir()).then_some(root)
        });
        let db = NuScenes::load(&dataroot, &version).map_err(|source| OpenError::Load {
            dataroot: dataroot.clone(),
            version: version.clone(),
            source: Box::new(source),
        })?;
        let openlane = openlane_root
            .as_deref()
            .map(SubsetIndex::load)
            .transpose()?;
        let default_splits = crate::splits::default_path(&dataroot);
        let splits = match (&options.splits, &openlane) {
            (Some(file), _) => Some(crate::splits::Splits::load(file)?),
            (None, Some(index)) if !default_splits.is_file() => {
                Some(crate::splits::Splits::from_openlane(index, &db))
            }
            (None, _) if default_splits.is_file() => {
                Some(crate::splits::Splits::load(&default_splits)?)
            }
            (None, _) => None,
        };
        Ok(Source {
            dataroot,
            version,
            db: Arc::new(db),
            openlane: openlane.map(Arc::new),
            splits: splits.map(Arc::new),
        })
    }

    /// The scene names of `split`.
    pub fn split_scenes(&self, split: &str) -> Result<Vec<String>, crate::splits::SplitError> {
        match &self.splits {
            Some(s) => Ok(s.scenes(split)?.to_vec()),
            None => Err(crate::splits::SplitError::Missing {
                path: crate::splits::default_path(&self.dataroot),
            }),
        }
    }

    /// The samples of `split`'s scenes, in (scene name, timestamp) order.
    pub fn split_samples(&self, split: &str) -> Result<SplitSamples, crate::splits::SplitError> {
        Ok(split_samples(
            &self.db,
            &self.split_scenes(split)?,
            Shard::ALL,
        ))
    }

    /// The scene model of a sample, with its lanes.
    pub fn keyframe(&self, token: &str, options: KeyframeOptions) -> Result<Keyframe, SourceError> {
        keyframe_with_lanes(&self.db, self.openlane.as_deref(), token, options)
    }
}
