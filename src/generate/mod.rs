//! `saqa generate`: the SA-QA dataset for a split, written as it is made.
//!
//! Samples are processed in chunks, in parallel within a chunk, and written
//! in a fixed order (scene name, timestamp, task, k), so the same seed gives
//! byte-identical output whatever the thread count, and memory stays flat as
//! the split grows. `qa.jsonl` (and `llava.json`) are written to a temp file
//! and renamed when complete; each rendered image is written the same way.
//!
//! Shards: `--shard K/N` (0 <= K < N) keeps the K-th of N contiguous ranges
//! of the split's name-sorted scene list (`[K*n/N, (K+1)*n/N)`). Records
//! depend only on (seed, sample, task, k), so the shards' `qa.jsonl` files
//! concatenated in shard order are exactly the unsharded run's.

pub mod combine;
mod record;
pub mod run;
pub mod shards;
pub mod stats;
pub mod trainer;

pub use record::{ImageRef, PromptGeometry, QaRecord};
use trainer::ImageRoot;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::nuscenes::{KeyframeOptions, NuScenes, SceneError};
use crate::openlane::{OpenLaneError, SubsetIndex};
use crate::render::{draw_prompts, encode_jpeg, layout_prompts};
use crate::scene::Keyframe;
use crate::source::{Shard, keyframe_with_lanes};
use crate::tasks::{Pair, Prompt, Skip, TaskConfig, TaskId, TaskInput, Templates, make_pair, task};

/// Output layout: `qa.jsonl` always (typed targets, for evaluation), and the
/// records again in a trainer's layout (see [`trainer`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// `qa.jsonl` only.
    Jsonl,
    /// And `llava.json` (LLaVA's conversation list).
    Llava,
    /// And `sharegpt.json` with `dataset_info.json` (LLaMA-Factory).
    Sharegpt,
    /// And `internvl.jsonl` with `internvl_meta.json` (InternVL).
    Internvl,
    /// And `qwen.json` (Qwen-VL's fine-tuning annotation list).
    Qwen,
    /// And WebDataset tar shards with `saqa-index.json`, holding the images
    /// instead of `images/` (see [`shards`]).
    Webdataset,
    /// And Parquet shards under `data/` with `saqa-index.json` and
    /// `dataset_info.json`, holding the images instead of `images/` (cargo
    /// feature `parquet`; see [`shards`]).
    Parquet,
}

impl Format {
    /// Every layout, in `--format` order.
    pub const ALL: [Format; 7] = [
        Format::Jsonl,
        Format::Llava,
        Format::Sharegpt,
        Format::Internvl,
        Format::Qwen,
        Format::Webdataset,
        Format::Parquet,
    ];

    /// The `--format` name: jsonl, llava, sharegpt, internvl, qwen, webdataset, parquet.
    pub const fn name(self) -> &'static str {
        match self {
            Format::Jsonl => "jsonl",
            Format::Llava => "llava",
            Format::Sharegpt => "sharegpt",
            Format::Internvl => "internvl",
            Format::Qwen => "qwen",
            Format::Webdataset => "webdataset",
            Format::Parquet => "parquet",
        }
    }

    /// Whether this is a shard format (the images go into the shards, not `images/`).
    pub fn is_shards(self) -> bool {
        matches!(self, Format::Webdataset | Format::Parquet)
    }

    /// Why this build cannot write the format, if it cannot (Parquet without
    /// the `parquet` feature).
    pub fn unavailable(self) -> Option<String> {
        (self == Format::Parquet && !cfg!(feature = "parquet")).then(|| {
            "format parquet: this saqa was built without Parquet (cargo feature `parquet`; \
             the Python wheel has it)"
                .to_string()
        })
    }

    /// Every layout's name, in `--format` order (made from [`Format::ALL`]
    /// and [`Format::name`], so the three never disagree).
    pub const NAMES: [&'static str; 7] = {
        let mut names = [""; 7];
        let mut i = 0;
        while i < names.len() {
            names[i] = Format::ALL[i].name();
            i += 1;
        }
        names
    };

    /// The layout named `name` (see [`Format::name`]).
    pub fn from_name(name: &str) -> Option<Format> {
        Format::ALL.into_iter().find(|f| f.name() == name)
    }
}

impl std::str::FromStr for Format {
    type Err = String;
    /// A layout by its name, or an error listing the names.
    fn from_str(s: &str) -> Result<Self, String> {
        Format::from_name(s)
            .ok_or_else(|| format!("format {s:?}: expected one of {}", Format::NAMES.join(", ")))
    }
}

/// A validated generation run.
#[derive(Debug, Clone)]
pub struct GenerateConfig {
    /// Scene names of the split (from the split source), before sharding.
    pub split_scenes: Vec<String>,
    /// Tasks to draw, each sample's records written in this order; no task twice.
    pub tasks: Vec<TaskId>,
    /// Draws (k = 0 .. per_sample) per task per sample, 1 to
    /// [`MAX_PER_SAMPLE`](crate::tasks::MAX_PER_SAMPLE).
    pub per_sample: usize,
    /// Draws of the tasks named here instead of `per_sample` (the mix of a run).
    pub per_task: std::collections::BTreeMap<TaskId, usize>,
    /// Seed of every draw, with the sample, task and k.
    pub seed: u64,
    /// The loader epoch whose pairs are written: draws use
    /// [`epoch_draw_seed`](crate::seed::epoch_draw_seed)`(seed, epoch)`, so
    /// the records are exactly the loader's items of that epoch (0: the
    /// seed itself).
    pub epoch: u64,
    /// Which part of the split's scenes to generate (`0/1`: all of them).
    pub shard: Shard,
    /// Output folder, replaced as a whole when the run is complete.
    pub out: PathBuf,
    /// Trainer layout written beside `qa.jsonl`, if any.
    pub format: Format,
    /// Rule parameters of the tasks.
    pub task_config: TaskConfig,
    /// JPEG quality (1 to 100) of rendered images.
    pub jpeg_quality: u8,
    /// Render prompted cameras to JPEG (`false`: `--no-images`, records keep
    /// the original image and the prompt geometry to draw on it).
    pub images: bool,
    /// Samples per parallel chunk (bounds memory; divided by `per_sample`).
    pub chunk: usize,
    /// Replace `out` even when it is a non-empty folder saqa did not write.
    pub force: bool,
    /// Where the trainer layouts' image paths are rooted (`--image-root`);
    /// `None`: OUT, and `llava` keeps the records' own paths.
    pub image_root: Option<ImageRoot>,
    /// Write the layouts' image paths without checking that they resolve to
    /// their files (for a layout meant for folders elsewhere, or a world
    /// without camera images); `false` checks them.
    pub allow_unresolved: bool,
    /// Blank the sensors, as the loader's `blind`: every camera image of a
    /// record is dark grey ([`BLIND_GREY`](crate::render::BLIND_GREY)), the
    /// prompted ones rendered with their prompts, the others one shared
    /// `images/blind_<W>x<H>.jpg` per camera size; the records are the ones
    /// the same seed gives with the sensors on. Needs `images`.
    pub blind: bool,
    /// The size a shard may reach, in bytes (shard formats only): a shard
    /// is closed before a sample that would take it past this.
    pub shard_bytes: u64,
}

/// The shared blank image of a `blind` run for cameras of `w` x `h` pixels, under `images/`.
pub fn blind_image_name(w: u32, h: u32) -> String {
    format!("blind_{w}x{h}.jpg")
}

/// A rendered image's path in a record (relative to the run's folder): `images/<name>`.
fn rendered_path(name: &str) -> String {
    format!("images/{name}")
}

/// The blank camera images of a `blind` run, encoded once per camera size and
/// shared by every sample (written once under `images/`, or into each shard sample).
struct BlankImages {
    quality: u8,
    /// The JPEGs made so far, by camera size.
    made: std::sync::Mutex<BTreeMap<(u32, u32), Jpeg>>,
}

/// An encoded image shared by every place that holds it.
type Jpeg = std::sync::Arc<[u8]>;

impl BlankImages {
    fn new(quality: u8) -> BlankImages {
        BlankImages {
            quality,
            made: Default::default(),
        }
    }

    /// The JPEG of the blank image for cameras of `w` x `h` pixels.
    fn get(&self, w: u32, h: u32) -> Result<Jpeg, GenerateError> {
        let made = || self.made.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(bytes) = made().get(&(w, h)) {
            return Ok(bytes.clone());
        }
        // Encoded outside the lock; the bytes are the same whoever encodes them.
        let bytes: Jpeg = encode_jpeg(&crate::render::blank_image(w, h), self.quality)
            .map_err(|message| GenerateError::Image {
                path: PathBuf::from(blind_image_name(w, h)),
                message,
            })?
            .into();
        Ok(made().entry((w, h)).or_insert(bytes).clone())
    }
}

/// What every sample of a run writes into, beside its records.
struct RunOutputs<'a> {
    /// How the trainer layout's image paths are written.
    paths: &'a trainer::PathMap,
    /// The staging folder the run is written into.
    staging: &'a Path,
    /// The blank images of a `blind` run.
    blanks: &'a BlankImages,
}

/// The JPEG quality of rendered images unless asked otherwise.
pub const DEFAULT_JPEG_QUALITY: u8 = 90;

/// Samples per parallel chunk unless asked otherwise: enough to keep the
/// threads busy, few enough that memory stays flat.
pub const DEFAULT_CHUNK: usize = 64;

impl GenerateConfig {
    /// A run over `split_scenes` into `out` with every default: all eight
    /// tasks, one draw each, seed 0, every scene, `qa.jsonl` only, images
    /// rendered at [`DEFAULT_JPEG_QUALITY`], OUT replaced only when saqa
    /// wrote it.
    pub fn new(split_scenes: Vec<String>, out: PathBuf) -> GenerateConfig {
        GenerateConfig {
            split_scenes,
            tasks: TaskId::ALL.to_vec(),
            per_sample: 1,
            per_task: Default::default(),
            seed: 0,
            epoch: 0,
            shard: Shard::ALL,
            out,
            format: Format::Jsonl,
            task_config: TaskConfig::default(),
            jpeg_quality: DEFAULT_JPEG_QUALITY,
            images: true,
            chunk: DEFAULT_CHUNK,
            force: false,
            image_root: None,
            allow_unresolved: false,
            blind: false,
            shard_bytes: shards::DEFAULT_SHARD_BYTES,
        }
    }

    /// Draws per sample of task `t`: its own count, else `per_sample`.
    pub fn draws(&self, t: TaskId) -> usize {
        crate::tasks::draws_of(self.per_sample, &self.per_task, t)
    }

    /// Every rule a run's settings must follow, as one message: tasks (not
    /// empty, none twice), draws per sample (and per task), the task rules,
    /// the scene shard, the JPEG quality and the chunk size. [`generate`]
    /// checks it first; front ends call it to fail before opening anything.
    pub fn check(&self) -> Result<(), String> {
        crate::tasks::check_task_list(&self.tasks)?;
        self.task_config.check()?;
        crate::tasks::check_sp01_settings(&self.tasks, &self.task_config)?;
        crate::tasks::check_per_sample(self.per_sample)?;
        crate::tasks::check_per_task(&self.tasks, &self.per_task)?;
        Shard::new(self.shard.index, self.shard.count)?;
        if !(1..=100).contains(&self.jpeg_quality) {
            return Err(format!(
                "JPEG quality {}: expected 1 to 100",
                self.jpeg_quality
            ));
        }
        if let Some(why) = self.format.unavailable() {
            return Err(why);
        }
        if self.format.is_shards() && self.image_root.is_some() {
            return Err(format!(
                "image root: format {} holds the images in its shards, so there are no image \
                 paths to root",
                self.format.name()
            ));
        }
        if self.shard_bytes < shards::MIN_SHARD_BYTES {
            return Err(format!(
                "shard size {} bytes: expected at least {} (64 KiB)",
                self.shard_bytes,
                shards::MIN_SHARD_BYTES
            ));
        }
        if self.chunk == 0 {
            return Err("chunk 0: a chunk holds at least one sample".to_string());
        }
        if self.format.is_shards() && !self.images {
            return Err(format!(
                "no images: format {} packs the images the model sees, and without rendering \
                 (--no-images, images=False) the prompted cameras would be packed without their \
                 arrows and masks; drop --no-images, or write a loose run (jsonl or a trainer \
                 layout) whose records carry the prompts to draw",
                self.format.name()
            ));
        }
        if self.blind && !self.images {
            return Err(
                "blind: the blank camera images are rendered, so it cannot go with no images \
                 (--no-images, images=False)"
                    .to_string(),
            );
        }
        Ok(())
    }
}

/// Why a generation run failed.
#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    /// A file or folder could not be written (or a record could not be serialised into it).
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A sample's scene could not be built from the nuScenes tables.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// An OpenLane-V2 frame could not be read.
    #[error(transparent)]
    OpenLane(#[from] OpenLaneError),
    /// A camera image could not be read or decoded (`path`: the image), or a rendered one not
    /// encoded as JPEG (`path`: its file name).
    #[error("{}: {message}", path.display())]
    Image {
        /// The camera image read, or the rendered image's file name.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The output folder cannot be used, locked or replaced.
    #[error(transparent)]
    Folder(#[from] crate::output::FolderError),
    /// The run's settings are not usable (a repeated task, a draw count out of range).
    #[error("{0}")]
    Config(String),
    /// A trainer layout's image path does not lead to its file from the layout's root.
    #[error(
        "the image path {written:?} does not resolve from the image root (it is {}, no such file); \
         is OUT reached through a symbolic link? Use --image-root absolute, or OUT's real path",
        physical.display()
    )]
    Unresolved {
        /// The path as the layout writes it.
        written: String,
        /// Where the file system takes it.
        physical: PathBuf,
    },
}

impl From<crate::source::SourceError> for GenerateError {
    fn from(e: crate::source::SourceError) -> Self {
        match e {
            crate::source::SourceError::Scene(e) => GenerateError::Scene(e),
            crate::source::SourceError::OpenLane(e) => GenerateError::OpenLane(e),
        }
    }
}

impl From<crate::output::OutputError> for GenerateError {
    fn from(e: crate::output::OutputError) -> Self {
        GenerateError::Io {
            path: e.path,
            source: e.source,
        }
    }
}

use crate::output::{AtomicFile, FolderKind, OutputFolder};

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

/// One record as the writer writes it, serialised in the worker so that the
/// writer only writes bytes.
struct RecordOutput {
    task: TaskId,
    /// Its `qa.jsonl` line.
    line: Vec<u8>,
    /// Its trainer layout's item, if the format has one.
    item: Option<Vec<u8>>,
    /// It and its images' bytes, for a shard format.
    shard: Option<shards::ShardSample>,
}

struct SampleOutput {
    records: Vec<RecordOutput>,
    /// For a trainer layout: each written image path's (path, where the file
    /// system takes it from the layout's root), checked once the images are written.
    paths_to_check: Vec<(String, PathBuf)>,
    /// Skipped draws: task, reason, how many.
    skips: Vec<(TaskId, Skip, usize)>,
    /// Rendered images to write under `images/` (none for a shard format).
    images: Vec<(String, Vec<u8>)>,
    /// Images rendered (written under `images/` or packed into shards).
    rendered: usize,
    /// Camera sizes whose shared blank image the records refer to (`blind`).
    blanks: std::collections::BTreeSet<(u32, u32)>,
    has_lanes: bool,
}

/// Generate the split into `config.out`.
///
/// The run is written into a staging folder beside `out` that replaces it
/// when everything is written (see [`OutputFolder`]): a failed or killed run
/// leaves the previous output exactly as it was, and a second run into the
/// same `out` at the same time fails on its lock.
pub fn generate(
    db: &NuScenes,
    openlane: Option<&SubsetIndex>,
    templates: &Templates,
    config: &GenerateConfig,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Summary, GenerateError> {
    check_config(config)?;
    let mut summary = Summary::default();
    for t in &config.tasks {
        summary.per_task.insert(*t, TaskCounts::default());
    }
    let split = crate::source::split_samples(db, &config.split_scenes, config.shard);
    summary.scenes = split.scenes;
    summary.scenes_not_in_tables = split.scenes_not_in_tables;
    summary.scenes_without_samples = split.scenes_without_samples;
    let samples = split.samples;
    summary.samples = samples.len();
    // Only SP-01 and SR-01 use lanes: otherwise no OpenLane-V2 frame is read.
    let wants_lanes = config.tasks.iter().any(|t| t.needs_lanes());
    let openlane = openlane.filter(|_| wants_lanes);

    crate::output::refuse_holding_inputs(&config.out, &[&db.dataroot])?;
    let folder = OutputFolder::begin(&config.out, FolderKind::Generated, config.force)?;
    let out = folder.path();
    let images_dir = out.join("images");
    let loose_images = config.images && !config.format.is_shards();
    if loose_images {
        std::fs::create_dir(&images_dir).map_err(|source| io_err(&images_dir, source))?;
    }
    let mut qa = AtomicFile::create(&out.join("qa.jsonl"))?;
    let mut qa_hash = run::ContentHash::default();
    let paths = trainer::PathMap::new(
        &config.out,
        &config.out,
        &db.dataroot,
        config.image_root.as_ref(),
    )
    .map_err(|source| io_err(&config.out, source))?;
    let mut trainer_file = match trainer::records_file(config.format) {
        Some((name, lines)) => Some(trainer::TrainerFile::create(&out.join(name), lines)?),
        None => None,
    };
    let mut shard_writer = shards::ShardWriter::create(out, config.format, config.shard_bytes)?;

    // Records of a chunk are held until written: fewer samples a chunk when
    // each gives more draws keeps memory flat.
    let most = config
        .tasks
        .iter()
        .map(|t| config.draws(*t))
        .max()
        .unwrap_or(1);
    let chunk = (config.chunk / most).max(1);
    let mut done = 0;
    let mut written_blanks = std::collections::BTreeSet::new();
    let blanks = BlankImages::new(config.jpeg_quality);
    let run = RunOutputs {
        paths: &paths,
        staging: out,
        blanks: &blanks,
    };
    for chunk in samples.chunks(chunk) {
        let outputs = chunk
            .par_iter()
            .map(|token| sample_pairs(db, openlane, templates, config, &run, token))
            .collect::<Result<Vec<_>, _>>()?;
        for o in outputs {
            for &(w, h) in &o.blanks {
                if written_blanks.insert((w, h)) {
                    summary.images_rendered += 1;
                    if !loose_images {
                        // A shard sample holds its own copy of the blank image.
                        continue;
                    }
                    let path = images_dir.join(blind_image_name(w, h));
                    std::fs::write(&path, blanks.get(w, h)?)
                        .map_err(|source| io_err(&path, source))?;
                }
            }
            for (name, bytes) in &o.images {
                let path = images_dir.join(name);
                std::fs::write(&path, bytes).map_err(|source| io_err(&path, source))?;
            }
            summary.images_rendered += o.rendered;
            if wants_lanes && !o.has_lanes {
                summary.samples_without_lanes += 1;
            }
            for (t, skip, n) in o.skips {
                *summary
                    .per_task
                    .entry(t)
                    .or_default()
                    .skipped
                    .entry(skip)
                    .or_default() += n;
            }
            // The layout's image paths must lead to their files, as the
            // trainer will open them (an OUT reached through a symbolic link
            // breaks paths computed lexically).
            if let Some((written, physical)) = o.paths_to_check.iter().find(|(_, p)| !p.is_file()) {
                return Err(GenerateError::Unresolved {
                    written: written.clone(),
                    physical: physical.clone(),
                });
            }
            for r in o.records {
                summary.per_task.entry(r.task).or_default().made += 1;
                summary.records += 1;
                qa.write(&r.line)?;
                qa_hash.update(&r.line);
                if let (Some(f), Some(item)) = (&mut trainer_file, r.item) {
                    f.write(&item)?;
                }
                if let (Some(w), Some(sample)) = (&mut shard_writer, r.shard) {
                    w.write(sample)?;
                }
            }
        }
        done += chunk.len();
        progress(done, samples.len());
    }
    if let Some(f) = trainer_file {
        f.commit()?;
    }
    if let Some(w) = shard_writer {
        let value = serde_json::to_value(&summary)
            .map_err(|e| io_err(&out.join(shards::INDEX_FILE), e.into()))?;
        w.finish(Some(value), Some(config.shard.to_string()))?;
    }
    if let Some((name, value)) =
        trainer::registration(config.format, &config.out, &paths, summary.records)
            .map_err(|source| io_err(&config.out, source))?
    {
        crate::output::write_json(&out.join(name), &value)?;
    }
    qa.commit()?;
    crate::output::write_json(&out.join("summary.json"), &summary)?;
    let record = run::RunRecord {
        saqa_version: env!("CARGO_PKG_VERSION").to_string(),
        scene_shard: config.shard.to_string(),
        settings: run::settings(config),
        dataroot: crate::files::lexical_absolute(&db.dataroot)
            .map_err(|source| io_err(&db.dataroot, source))?
            .to_string_lossy()
            .into_owned(),
        records: summary.records,
        qa_bytes: qa_hash.len(),
        qa_hash: qa_hash.hex(),
    };
    crate::output::write_json(&out.join(run::RUN_FILE), &record)?;
    folder.commit()?;
    Ok(summary)
}

fn check_config(config: &GenerateConfig) -> Result<(), GenerateError> {
    config.check().map_err(GenerateError::Config)
}

fn io_err(path: &Path, source: std::io::Error) -> GenerateError {
    GenerateError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn sample_pairs(
    db: &NuScenes,
    openlane: Option<&SubsetIndex>,
    templates: &Templates,
    config: &GenerateConfig,
    run: &RunOutputs,
    token: &str,
) -> Result<SampleOutput, GenerateError> {
    let paths = run.paths;
    let scene = keyframe_with_lanes(db, openlane, token, KeyframeOptions::default())?;
    let mut out = SampleOutput {
        records: Vec::new(),
        paths_to_check: Vec::new(),
        skips: Vec::new(),
        images: Vec::new(),
        rendered: 0,
        blanks: Default::default(),
        has_lanes: !scene.lanes.is_empty(),
    };
    // A shard sample's image bytes, read or encoded once per sample.
    let mut shard_files = ShardFiles::default();
    for &id in &config.tasks {
        for k in 0..config.draws(id) {
            let input = TaskInput {
                scene: &scene,
                config: &config.task_config,
                seed: crate::seed::epoch_draw_seed(config.seed, config.epoch),
                k,
            };
            let pair = match make_pair(task(id), &input, templates) {
                Ok(p) => p,
                // Draws past the sample's distinct choices are all exhausted:
                // count them at once rather than drawing each.
                Err(Skip::Exhausted) => {
                    out.skips.push((id, Skip::Exhausted, config.draws(id) - k));
                    break;
                }
                Err(skip) => {
                    out.skips.push((id, skip, 1));
                    continue;
                }
            };
            let record_id = format!("{}-{}-{}", id.code(), scene.sample_token, k);
            match render_images(&scene, &pair, &input, &record_id, config)? {
                Ok((images, rendered, blanks)) => {
                    out.rendered += rendered.len();
                    out.blanks.extend(blanks);
                    let record = QaRecord {
                        id: record_id,
                        task: id,
                        sample_token: scene.sample_token.clone(),
                        scene: scene.scene_name.clone(),
                        timestamp_us: scene.timestamp_us,
                        images,
                        question: pair.question,
                        answer: pair.answer,
                        target: pair.target,
                    };
                    let qa_path = || config.out.join("qa.jsonl");
                    let mut line =
                        serde_json::to_vec(&record).map_err(|e| io_err(&qa_path(), e.into()))?;
                    line.push(b'\n');
                    let sizes: Vec<(u32, u32)> = scene
                        .cameras
                        .iter()
                        .map(|c| (c.pinhole.width_px, c.pinhole.height_px))
                        .collect();
                    let item = trainer::item(config.format, &record, paths, &sizes)
                        .map(|v| serde_json::to_vec(&v))
                        .transpose()
                        .map_err(|e| io_err(&config.out, e.into()))?;
                    if item.is_some() && !config.allow_unresolved {
                        for (img, written) in record
                            .images
                            .iter()
                            .zip(paths.written(config.format, &record))
                        {
                            let physical = paths.physical(
                                config.format,
                                &written,
                                img.rendered,
                                &img.path,
                                run.staging,
                            );
                            out.paths_to_check.push((written, physical));
                        }
                    }
                    let shard = if config.format.is_shards() {
                        let images = shard_files.images(&scene, &record, rendered, run.blanks)?;
                        Some(shards::ShardSample { record, images })
                    } else {
                        out.images.extend(rendered);
                        None
                    };
                    out.records.push(RecordOutput {
                        task: id,
                        line,
                        item,
                        shard,
                    });
                }
                Err(skip) => out.skips.push((id, skip, 1)),
            }
        }
    }
    Ok(out)
}

/// The bytes of a sample's images for its shard samples: each original read
/// once per sample, by path.
#[derive(Default)]
struct ShardFiles {
    originals: std::collections::HashMap<String, std::sync::Arc<[u8]>>,
}

impl ShardFiles {
    /// The bytes of each of `record`'s images, taking the rendered ones from `rendered`.
    fn images(
        &mut self,
        scene: &Keyframe,
        record: &QaRecord,
        rendered: Vec<(String, Vec<u8>)>,
        blanks: &BlankImages,
    ) -> Result<Vec<std::sync::Arc<[u8]>>, GenerateError> {
        let mut rendered: BTreeMap<String, Vec<u8>> = rendered
            .into_iter()
            .map(|(name, bytes)| (rendered_path(&name), bytes))
            .collect();
        let mut out = Vec::with_capacity(record.images.len());
        for img in &record.images {
            if let Some(bytes) = rendered.remove(&img.path) {
                out.push(std::sync::Arc::from(bytes));
                continue;
            }
            let camera = scene
                .cameras
                .iter()
                .find(|c| c.channel == img.camera)
                .expect("a record's cameras are its scene's");
            if img.rendered {
                // The only rendered image not made for this record: the blank one.
                out.push(blanks.get(camera.pinhole.width_px, camera.pinhole.height_px)?);
                continue;
            }
            if let Some(bytes) = self.originals.get(&img.path) {
                out.push(bytes.clone());
                continue;
            }
            // Packed as they are, so checked as a rendered camera's are read:
            // a whole image of the camera's size.
            let image_err = |e: crate::render::CameraImageError| GenerateError::Image {
                path: e.path,
                message: e.message,
            };
            let bytes = crate::render::read_regular_file(&camera.image_path).map_err(image_err)?;
            crate::render::check_camera_bytes(
                &camera.image_path,
                &bytes,
                camera.pinhole.width_px,
                camera.pinhole.height_px,
            )
            .map_err(image_err)?;
            let bytes: std::sync::Arc<[u8]> = bytes.into();
            self.originals.insert(img.path.clone(), bytes.clone());
            out.push(bytes);
        }
        Ok(out)
    }
}

/// A pair's six image references, the images rendered for it, and the
/// camera sizes whose shared blank image it refers to (`blind`).
type Rendered = (Vec<ImageRef>, Vec<(String, Vec<u8>)>, Vec<(u32, u32)>);

/// The six image references of a pair, rendering the prompted cameras.
fn render_images(
    scene: &Keyframe,
    pair: &Pair,
    input: &TaskInput,
    record_id: &str,
    config: &GenerateConfig,
) -> Result<Result<Rendered, Skip>, GenerateError> {
    let mut refs = Vec::new();
    let mut files = Vec::new();
    let mut blanks = Vec::new();
    for camera in &scene.cameras {
        let prompts: Vec<&Prompt> = pair
            .prompts
            .iter()
            .filter(|p| p.camera() == camera.channel)
            .collect();
        let dataroot_rel = camera.image_file.clone();
        if prompts.is_empty() && config.blind {
            let (w, h) = (camera.pinhole.width_px, camera.pinhole.height_px);
            blanks.push((w, h));
            refs.push(ImageRef {
                camera: camera.channel,
                path: rendered_path(&blind_image_name(w, h)),
                rendered: true,
                prompts: Vec::new(),
            });
            continue;
        }
        if prompts.is_empty() {
            refs.push(ImageRef {
                camera: camera.channel,
                path: dataroot_rel,
                rendered: false,
                prompts: Vec::new(),
            });
            continue;
        }
        if !config.images {
            let (w, h) = (camera.pinhole.width_px, camera.pinhole.height_px);
            let Some(geometry) = layout_prompts(w, h, camera.channel, &prompts, pair.task, input)
            else {
                return Ok(Err(Skip::ArrowDoesNotFit));
            };
            refs.push(ImageRef {
                camera: camera.channel,
                path: dataroot_rel,
                rendered: false,
                prompts: geometry,
            });
            continue;
        }
        let mut img = if config.blind {
            crate::render::blank_image(camera.pinhole.width_px, camera.pinhole.height_px)
        } else {
            crate::render::read_camera_image(
                &camera.image_path,
                camera.pinhole.width_px,
                camera.pinhole.height_px,
            )
            .map_err(|e| GenerateError::Image {
                path: camera.image_path.clone(),
                message: e.message,
            })?
        };
        let Some(geometry) = draw_prompts(&mut img, camera.channel, &prompts, pair.task, input)
        else {
            return Ok(Err(Skip::ArrowDoesNotFit));
        };
        let name = format!("{record_id}_{}.jpg", camera.channel.name());
        let bytes =
            encode_jpeg(&img, config.jpeg_quality).map_err(|message| GenerateError::Image {
                path: PathBuf::from(&name),
                message,
            })?;
        files.push((name.clone(), bytes));
        refs.push(ImageRef {
            camera: camera.channel,
            path: rendered_path(&name),
            rendered: true,
            prompts: geometry,
        });
    }
    Ok(Ok((refs, files, blanks)))
}

/// The LLaVA conversation layout of a record: one `<image>` line per camera.
pub fn llava_item(r: &QaRecord) -> serde_json::Value {
    let images: Vec<String> = r.images.iter().map(|i| i.path.clone()).collect();
    llava_item_with(r, &images)
}

/// The LLaVA layout of a record with these image paths (one per image).
pub fn llava_item_with(r: &QaRecord, images: &[String]) -> serde_json::Value {
    let prefix = "<image>\n".repeat(images.len());
    serde_json::json!({
        "id": r.id,
        "image": images,
        "conversations": [
            {"from": "human", "value": format!("{prefix}{}", r.question)},
            {"from": "gpt", "value": r.answer},
        ],
    })
}
