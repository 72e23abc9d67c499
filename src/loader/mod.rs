//! The on-the-fly SA-QA loader: a dataset view over a split that turns an
//! index into a training item (question, answer, typed target, the six camera
//! images decoded with their prompts drawn in memory, the LIDAR_TOP points in
//! the ego frame, and the cameras' intrinsics and extrinsics).
//!
//! Deterministic: item = f(seed, epoch, index). Each epoch re-draws every pair
//! (other objects, lanes, horizons, phrasings, arrow directions) with
//! [`epoch_draw_seed`](crate::seed::epoch_draw_seed) (the seed itself in epoch
//! 0, so an epoch's pairs are `saqa generate --epoch K`'s records) and
//! reshuffles the order from `hash(seed, epoch)`. Partitioned:
//! rank r of a world of size w sees indices r, r + w, r + 2w, ... of the
//! epoch's order, so data-parallel trainers get disjoint parts. Parallel and
//! bounded: [`SaqaDataset::epoch`] decodes and renders one batch of
//! `prefetch` items at a time on the rayon pool, at most two batches ahead of
//! the consumer, so memory stays flat however long it runs.
//!
//! A slot whose pair cannot be made (no lanes, no candidate, no arrow fits)
//! is [`Slot::Skipped`] by [`SaqaDataset::get`] and left out by
//! [`SaqaDataset::epoch`]. [`SaqaDataset::item`], for map-style datasets
//! where every index must yield an item, serves such an index with the next
//! makeable slot of the same rank (wrapping): an epoch's items are then the
//! makeable pairs, each rank's a disjoint subset, a few served twice. Draws
//! past a sample's distinct choices of a task (SP-02, SR-01, SR-02, SR-04
//! drawn more than once a sample) are no slots at all: the loader counts each
//! sample's choices when it is made and the epoch is shorter by
//! [`SaqaDataset::capped_draws`], rather than padded with repeats.
//!
//! ```no_run
//! use saqa::loader::{LoaderConfig, SaqaDataset};
//! let db = saqa::nuscenes::NuScenes::load("fixtures/nuscenes", "v1.0-mini")?;
//! let lanes = saqa::openlane::SubsetIndex::load("fixtures/openlane".as_ref())?;
//! let scenes = vec!["synth-0001".to_string(), "synth-0002".to_string()];
//! let templates = saqa::tasks::Templates::bundled()?;
//! let ds = std::sync::Arc::new(SaqaDataset::new(db.into(), Some(lanes.into()), templates.into(), &scenes, LoaderConfig::default())?);
//! for batch in ds.epoch(0).batches(8).take(2) {
//!     for item in batch? {
//!         println!("{} {}: {} -> {}", item.task, item.sample_token, item.question, item.answer);
//!     }
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::sync::Arc;
use std::sync::mpsc::{Receiver, sync_channel};

use image::RgbImage;
use nalgebra::{Isometry3, Matrix3};
use rand::SeedableRng;
use rayon::prelude::*;

use crate::nuscenes::NuScenes;
use crate::openlane::SubsetIndex;
use crate::render::{PromptGeometry, layout_prompts};
use crate::scene::{CameraChannel, LidarPoint};
use crate::source::{SourceError, keyframe_with_lanes};
use crate::tasks::{
    ObjectTarget, Skip, Target, TaskConfig, TaskId, TaskInput, Templates, is_observable, make_pair,
    task,
};

/// A rank partition: which of `world_size` training processes a dataset
/// serves. Rank r takes every `world_size`-th slot of an epoch's shuffled
/// order, so the ranks' slots are disjoint and together the whole epoch.
/// (Splitting a split's scenes into contiguous ranges for job arrays is a
/// different thing, a scene [`Shard`](crate::source::Shard).)
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Partition {
    /// This process's rank, from 0.
    pub rank: usize,
    /// How many processes share the epoch.
    pub world_size: usize,
}

impl Partition {
    /// One process that serves the whole epoch.
    pub const WHOLE: Partition = Partition {
        rank: 0,
        world_size: 1,
    };

    /// Rank `rank` of `world_size`: `rank < world_size`.
    pub fn new(rank: usize, world_size: usize) -> Result<Partition, String> {
        if world_size == 0 || rank >= world_size {
            return Err(format!(
                "rank {rank} of world size {world_size}: need 0 <= rank < world_size"
            ));
        }
        Ok(Partition { rank, world_size })
    }
}

/// The largest side of a resized camera image (`LoaderConfig::image_size`):
/// a batch of 8 items at 4096 x 4096 is already 2.4 GB of pixels.
pub const MAX_IMAGE_SIDE: u32 = 4096;

/// How the loader draws and partitions.
#[derive(Debug, Clone)]
pub struct LoaderConfig {
    /// The run's seed: with the epoch and index it fixes every item.
    pub seed: u64,
    /// The tasks drawn, in this order within a sample.
    pub tasks: Vec<TaskId>,
    /// This process's part of every epoch.
    pub partition: Partition,
    /// Items decoded ahead of the consumer (one batch).
    pub prefetch: usize,
    /// Read each keyframe's LIDAR_TOP sweep into `Item::points`.
    pub load_points: bool,
    /// The tasks' thresholds (visibility, distances), as for `generate`.
    pub task_config: TaskConfig,
    /// Draws per task per sample in an epoch (draw k takes the k-th distinct
    /// choice, as `generate --per-sample`); a slot is (sample, task, k).
    pub per_sample: usize,
    /// Draws of the tasks named here instead of `per_sample` (an epoch's
    /// mix); a sample's slots are its tasks' draws, in task order.
    pub per_task: std::collections::BTreeMap<TaskId, usize>,
    /// Resize every camera image to (width, height) for a VLM's input:
    /// JPEGs are decoded at a reduced DCT scale, then resized; prompts are
    /// laid out at the camera's own size (the same as full size) and drawn
    /// scaled, never thinner than 3 px. `None`: full size. Intrinsics and
    /// prompt geometry stay in the camera's own pixels.
    pub image_size: Option<(u32, u32)>,
    /// Blank the sensors: every camera image is [`BLIND_GREY`] (its prompts
    /// still drawn, at the same sizes) and `points`, when loaded, is empty.
    /// The same items otherwise, so a model's score on them is its score
    /// from the question text and the prompts alone.
    pub blind: bool,
}

pub use crate::render::BLIND_GREY;

impl Default for LoaderConfig {
    fn default() -> Self {
        LoaderConfig {
            seed: crate::seed::DEFAULT_SEED,
            tasks: TaskId::ALL.to_vec(),
            partition: Partition::WHOLE,
            prefetch: 16,
            load_points: true,
            task_config: TaskConfig::default(),
            per_sample: crate::tasks::DEFAULT_PER_SAMPLE,
            per_task: Default::default(),
            image_size: None,
            blind: false,
        }
    }
}

impl LoaderConfig {
    /// Every rule the settings must follow, as one message: the partition,
    /// the tasks (not empty, none twice), the draws per sample, the image
    /// size and the prefetch depth. [`SaqaDataset::new`] checks it, so
    /// every front end refuses the same settings with the same words.
    pub fn check(&self) -> Result<(), String> {
        Partition::new(self.partition.rank, self.partition.world_size)?;
        crate::tasks::check_task_list(&self.tasks)?;
        self.task_config.check()?;
        crate::tasks::check_sp01_settings(&self.tasks, &self.task_config)?;
        crate::tasks::check_per_sample(self.per_sample)?;
        crate::tasks::check_per_task(&self.tasks, &self.per_task)?;
        if let Some((w, h)) = self.image_size
            && !((1..=MAX_IMAGE_SIDE).contains(&w) && (1..=MAX_IMAGE_SIDE).contains(&h))
        {
            return Err(format!(
                "image_size ({w}, {h}): each side must be 1 to {MAX_IMAGE_SIDE} pixels"
            ));
        }
        if self.prefetch == 0 {
            return Err("prefetch 0: the loader decodes at least one item ahead".to_string());
        }
        Ok(())
    }
}

/// Why the loader could not make an item.
#[derive(Debug, thiserror::Error)]
pub enum LoaderError {
    /// The settings break a rule (see [`LoaderConfig::check`]).
    #[error("{0}")]
    Config(String),
    /// The keyframe could not be built (tables, sensor files, lanes).
    #[error(transparent)]
    Source(#[from] SourceError),
    /// A camera image could not be read or decoded.
    #[error("{}: {message}", path.display())]
    Image {
        /// The image file.
        path: std::path::PathBuf,
        /// What went wrong.
        message: String,
    },
    /// An index past this rank's epoch.
    #[error("index {index} is out of range: this rank's epoch has {len} items")]
    OutOfRange {
        /// The index asked for.
        index: usize,
        /// This rank's epoch length.
        len: usize,
    },
    /// No slot of this rank's epoch gives a pair (every one is skipped).
    #[error("no pair can be made from any of this rank's {len} slots (tasks: {tasks})")]
    NothingToMake {
        /// This rank's epoch length.
        len: usize,
        /// The tasks asked for.
        tasks: String,
    },
}

/// Each sample's slots per task (its draws capped at its distinct choices),
/// and where each sample's slots begin in the epoch's unshuffled order.
#[derive(Debug, Clone)]
struct Caps {
    per_sample: Vec<Vec<usize>>,
    offsets: Vec<usize>,
}

/// What one slot of an epoch gives.
#[derive(Debug, Clone)]
pub enum Slot {
    /// The slot's training item.
    Item(Box<Item>),
    /// The slot's pair cannot be made, and why.
    Skipped(Skip),
}

/// One camera as the model sees it.
#[derive(Debug, Clone)]
pub struct CameraImage {
    /// Which camera.
    pub channel: CameraChannel,
    /// The image at its stored size (or the loader's `image_size`), prompts drawn.
    pub rgb: RgbImage,
    /// Prompts drawn into this image (empty when it is the original).
    pub prompts: Vec<PromptGeometry>,
    /// The camera matrix K for `rgb`'s size.
    pub intrinsic: Matrix3<f64>,
    /// From the sample's ego frame to this camera.
    pub camera_from_ego: Isometry3<f64>,
}

/// One training item.
#[derive(Debug, Clone)]
pub struct Item {
    /// `<TASK>-<sample_token>-<k>` as in `qa.jsonl`: unique within an epoch.
    pub id: String,
    /// The epoch the item was drawn for.
    pub epoch: u64,
    /// Position in this rank's epoch.
    pub index: usize,
    /// The SA-QA task.
    pub task: TaskId,
    /// The keyframe's `sample` token.
    pub sample_token: String,
    /// The question, as in `qa.jsonl`.
    pub question: String,
    /// The answer, as in `qa.jsonl`.
    pub answer: String,
    /// The answer's structured form, as in `qa.jsonl`.
    pub target: Target,
    /// The six cameras in `CameraChannel::ALL` order.
    pub images: Vec<CameraImage>,
    /// LIDAR_TOP points in the ego frame (when `load_points`).
    pub points: Option<Vec<LidarPoint>>,
    /// Every observable object of the keyframe (detection class, >= 1 lidar
    /// point), for dense supervision such as a detection head's.
    pub objects: Vec<ObjectTarget>,
}

/// A dataset view over the samples of some scenes.
pub struct SaqaDataset {
    db: Arc<NuScenes>,
    openlane: Option<Arc<SubsetIndex>>,
    templates: Arc<Templates>,
    samples: Vec<String>,
    config: LoaderConfig,
    /// Each sample's slots per task, in task order, where some task draws
    /// more than one of its distinct choices (else every sample has the
    /// configured draws); see [`SaqaDataset::capped_draws`].
    caps: Option<Caps>,
    /// The last epoch's slot order, so random access does not reshuffle per item.
    order_cache: std::sync::Mutex<Option<(u64, Arc<Vec<usize>>)>>,
}

impl SaqaDataset {
    /// The samples of `scenes` (by name; names not in the tables are left out), in (scene, time) order.
    /// The database, lanes and templates are shared (several datasets, e.g.
    /// train and val, can stand on one loaded database).
    pub fn new(
        db: Arc<NuScenes>,
        openlane: Option<Arc<SubsetIndex>>,
        templates: Arc<Templates>,
        scenes: &[String],
        config: LoaderConfig,
    ) -> Result<Self, LoaderError> {
        config.check().map_err(LoaderError::Config)?;
        let samples = crate::source::split_samples(&db, scenes, crate::source::Shard::ALL).samples;
        let mut ds = SaqaDataset {
            db,
            openlane,
            templates,
            samples,
            config,
            caps: None,
            order_cache: std::sync::Mutex::new(None),
        };
        let capped = ds
            .config
            .tasks
            .iter()
            .any(|t| t.has_distinct_choices() && ds.draws(*t) > 1);
        if capped {
            ds.caps = Some(ds.count_caps()?);
        }
        Ok(ds)
    }

    /// Each sample's draws of each task, capped at its distinct choices:
    /// the first k whose draw is exhausted, found by bisection (draw 0 is
    /// always a slot, made or skipped for its own reason; a sample whose
    /// draws all skip before choosing keeps only it). Text only, in parallel.
    fn count_caps(&self) -> Result<Caps, LoaderError> {
        let options = crate::nuscenes::KeyframeOptions { load_points: false };
        let per_sample: Vec<Vec<usize>> = self
            .samples
            .par_iter()
            .map(|token| -> Result<Vec<usize>, LoaderError> {
                let scene =
                    keyframe_with_lanes(&self.db, self.openlane.as_deref(), token, options)?;
                let exhausted = |t: TaskId, k: usize| {
                    let input = TaskInput {
                        scene: &scene,
                        config: &self.config.task_config,
                        seed: self.config.seed,
                        k,
                    };
                    matches!(
                        make_pair(task(t), &input, &self.templates),
                        Err(Skip::Exhausted)
                    )
                };
                Ok(self
                    .config
                    .tasks
                    .iter()
                    .map(|&t| {
                        let draws = self.draws(t);
                        if !t.has_distinct_choices() || draws <= 1 {
                            return draws;
                        }
                        if !exhausted(t, usize::MAX) {
                            // Every draw skips before it chooses.
                            return 1;
                        }
                        // The first exhausted k in 1..=draws (draws: none is).
                        let (mut lo, mut hi) = (1, draws);
                        while lo < hi {
                            let mid = lo + (hi - lo) / 2;
                            if exhausted(t, mid) {
                                hi = mid;
                            } else {
                                lo = mid + 1;
                            }
                        }
                        lo
                    })
                    .collect())
            })
            .collect::<Result<_, _>>()?;
        let mut offsets = Vec::with_capacity(per_sample.len() + 1);
        offsets.push(0);
        for caps in &per_sample {
            offsets.push(offsets.last().copied().unwrap_or(0) + caps.iter().sum::<usize>());
        }
        Ok(Caps {
            per_sample,
            offsets,
        })
    }

    /// Draws asked for that no slot holds because their sample has fewer
    /// distinct choices of the task (SP-02, SR-01, SR-02, SR-04 with more
    /// than one draw per sample): the epoch has that many fewer slots rather
    /// than that many padded with repeats.
    pub fn capped_draws(&self) -> usize {
        self.samples.len() * self.slots_per_sample() - self.total_slots()
    }

    /// Indices in one epoch for this rank: (samples x tasks) / world size, rounded up for low ranks.
    pub fn len(&self) -> usize {
        let total = self.total_slots();
        let (rank, world) = self.partition();
        total / world + usize::from(rank < total % world)
    }

    /// Whether this rank's epoch has no items.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Slots in one epoch over all ranks: samples x the draws of every task on
    /// a sample, less the [capped draws](SaqaDataset::capped_draws).
    pub fn total_slots(&self) -> usize {
        match &self.caps {
            Some(c) => c.offsets.last().copied().unwrap_or(0),
            None => self.samples.len() * self.slots_per_sample(),
        }
    }

    /// Draws per sample of task `t`: its own count, else `per_sample`.
    pub fn draws(&self, t: TaskId) -> usize {
        crate::tasks::draws_of(self.config.per_sample, &self.config.per_task, t)
    }

    fn slots_per_sample(&self) -> usize {
        self.config.tasks.iter().map(|t| self.draws(*t)).sum()
    }

    /// The dataset's sample tokens, in (scene name, timestamp) order.
    pub fn samples(&self) -> &[String] {
        &self.samples
    }

    /// How the dataset draws and partitions.
    pub fn config(&self) -> &LoaderConfig {
        &self.config
    }

    /// (rank, world size), checked when the dataset was made.
    fn partition(&self) -> (usize, usize) {
        (self.config.partition.rank, self.config.partition.world_size)
    }

    /// The epoch's order of all (sample, task) slots, before partitioning
    /// (computed once per epoch and shared).
    fn order(&self, epoch: u64) -> Arc<Vec<usize>> {
        let mut cache = self
            .order_cache
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some((e, order)) = cache.as_ref()
            && *e == epoch
        {
            return Arc::clone(order);
        }
        let order = Arc::new(self.shuffled(epoch));
        *cache = Some((epoch, Arc::clone(&order)));
        order
    }

    fn shuffled(&self, epoch: u64) -> Vec<usize> {
        let mut order: Vec<usize> = (0..self.total_slots()).collect();
        let seed = crate::seed::hash64(&[
            &self.config.seed.to_string(),
            &epoch.to_string(),
            "loader-order",
        ]);
        rand::seq::SliceRandom::shuffle(
            order.as_mut_slice(),
            &mut rand_pcg::Pcg64::seed_from_u64(seed),
        );
        order
    }

    /// Slot `index` of `epoch` for this rank: its item, or why its pair
    /// cannot be made.
    pub fn get(&self, epoch: u64, index: usize) -> Result<Slot, LoaderError> {
        self.prepare_at(epoch, index)?.render()
    }

    /// Slot `index` of `epoch` up to its images: the pair made and its
    /// prompts laid out, nothing decoded yet.
    fn prepare_at(&self, epoch: u64, index: usize) -> Result<Planned, LoaderError> {
        let (rank, world) = self.partition();
        let order = self.order(epoch);
        let len = self.len();
        let Some(&slot) = order.get(index * world + rank).filter(|_| index < len) else {
            return Err(LoaderError::OutOfRange { index, len });
        };
        self.prepare_slot(epoch, index, slot)
    }

    /// Item `index` of `epoch` for this rank, never skipped: a slot whose
    /// pair cannot be made is served by the next makeable slot of this rank
    /// (index + 1, + 2, ..., wrapping). The item's `index` is the slot it came
    /// from.
    pub fn item(&self, epoch: u64, index: usize) -> Result<Item, LoaderError> {
        self.prepare(epoch, index)?.render()
    }

    /// [`SaqaDataset::item`] up to its images: the item is chosen, its pair
    /// made and its prompts laid out; [`Prepared::render`] or
    /// [`Prepared::render_into`] then decodes and draws the cameras. A
    /// batch can so learn its image sizes before any pixel is decoded, and
    /// decode straight into one buffer.
    pub fn prepare(&self, epoch: u64, index: usize) -> Result<Prepared, LoaderError> {
        let len = self.len();
        if index >= len {
            return Err(LoaderError::OutOfRange { index, len });
        }
        for step in 0..len {
            if let Planned::Ready(p) = self.prepare_at(epoch, (index + step) % len)? {
                return Ok(*p);
            }
        }
        Err(LoaderError::NothingToMake {
            len,
            tasks: self
                .config
                .tasks
                .iter()
                .map(|t| t.code())
                .collect::<Vec<_>>()
                .join(","),
        })
    }

    fn prepare_slot(&self, epoch: u64, index: usize, slot: usize) -> Result<Planned, LoaderError> {
        // A sample's slots are its tasks' draws in task order: (sample, task,
        // k) as sample x tasks x per_sample when every task draws alike.
        let (sample, mut k, draws): (usize, usize, &[usize]) = match &self.caps {
            Some(c) => {
                let s = c.offsets.partition_point(|&o| o <= slot) - 1;
                (s, slot - c.offsets[s], &c.per_sample[s])
            }
            None => {
                let per_sample = self.slots_per_sample();
                (slot / per_sample, slot % per_sample, &[])
            }
        };
        let sample = &self.samples[sample];
        let mut id = self.config.tasks[0];
        for (i, &t) in self.config.tasks.iter().enumerate() {
            id = t;
            let n = draws.get(i).copied().unwrap_or_else(|| self.draws(t));
            if k < n {
                break;
            }
            k -= n;
        }
        let options = crate::nuscenes::KeyframeOptions {
            load_points: self.config.load_points && !self.config.blind,
        };
        let mut scene = keyframe_with_lanes(&self.db, self.openlane.as_deref(), sample, options)?;
        let seed = crate::seed::epoch_draw_seed(self.config.seed, epoch);
        let input = TaskInput {
            scene: &scene,
            config: &self.config.task_config,
            seed,
            k,
        };
        let pair = match make_pair(task(id), &input, &self.templates) {
            Ok(p) => p,
            Err(skip) => return Ok(Planned::Skipped(skip)),
        };
        let mut images = Vec::with_capacity(scene.cameras.len());
        let mut sources = Vec::with_capacity(scene.cameras.len());
        for camera in &scene.cameras {
            let (w, h) = (camera.pinhole.width_px, camera.pinhole.height_px);
            let prompts: Vec<_> = pair
                .prompts
                .iter()
                .filter(|p| p.camera() == camera.channel)
                .collect();
            // Laid out at the camera's own size (the same prompts whatever
            // size the image is decoded at).
            let Some(geometry) = layout_prompts(w, h, camera.channel, &prompts, id, &input) else {
                return Ok(Planned::Skipped(Skip::ArrowDoesNotFit));
            };
            images.push(CameraImage {
                channel: camera.channel,
                rgb: RgbImage::new(0, 0),
                prompts: geometry,
                intrinsic: camera.pinhole.intrinsic,
                camera_from_ego: camera.camera_from_ego,
            });
            sources.push(Source {
                path: camera.image_path.clone(),
                size: (w, h),
            });
        }
        let points = if self.config.blind && self.config.load_points {
            Some(Vec::new())
        } else {
            scene.lidar.points.take()
        };
        let objects = scene
            .objects
            .iter()
            .filter(|o| is_observable(o))
            .filter_map(ObjectTarget::of)
            .collect();
        Ok(Planned::Ready(Box::new(Prepared {
            item: Item {
                id: format!("{}-{}-{k}", id.code(), scene.sample_token),
                epoch,
                index,
                task: id,
                sample_token: scene.sample_token.clone(),
                question: pair.question,
                answer: pair.answer,
                target: pair.target,
                images,
                points,
                objects,
            },
            sources,
            image_size: self.config.image_size,
            blind: self.config.blind,
        })))
    }

    /// This rank's items of `epoch`, in index order, skipped slots left out
    /// (see [`EpochIter::skipped`]). Decoding runs one batch ahead.
    pub fn epoch(self: &Arc<Self>, epoch: u64) -> EpochIter {
        let (tx, rx) = sync_channel::<Vec<Result<Slot, LoaderError>>>(1);
        let ds = Arc::clone(self);
        let order = ds.order(epoch);
        let (rank, world) = ds.partition();
        let mine: Vec<(usize, usize)> = if rank < world {
            order
                .iter()
                .copied()
                .skip(rank)
                .step_by(world)
                .enumerate()
                .collect()
        } else {
            Vec::new()
        };
        let prefetch = ds.config.prefetch.max(1);
        std::thread::spawn(move || {
            for chunk in mine.chunks(prefetch) {
                let batch: Vec<_> = chunk
                    .par_iter()
                    .map(|&(i, slot)| ds.prepare_slot(epoch, i, slot)?.render())
                    .collect();
                if tx.send(batch).is_err() {
                    return; // the consumer stopped
                }
            }
        });
        EpochIter {
            rx,
            buffer: std::collections::VecDeque::new(),
            skipped: 0,
        }
    }
}

/// A slot up to its images.
enum Planned {
    Ready(Box<Prepared>),
    Skipped(Skip),
}

impl Planned {
    /// The slot with its images decoded.
    fn render(self) -> Result<Slot, LoaderError> {
        Ok(match self {
            Planned::Ready(p) => Slot::Item(Box::new(p.render()?)),
            Planned::Skipped(s) => Slot::Skipped(s),
        })
    }
}

/// Where a camera's image comes from.
#[derive(Debug, Clone)]
struct Source {
    path: std::path::PathBuf,
    /// The size sample_data gives (the file must have it).
    size: (u32, u32),
}

/// An item chosen and its prompts laid out, its images not yet decoded
/// (from [`SaqaDataset::prepare`]).
#[derive(Debug, Clone)]
pub struct Prepared {
    item: Item,
    sources: Vec<Source>,
    image_size: Option<(u32, u32)>,
    blind: bool,
}

impl Prepared {
    /// The item's id (`<TASK>-<sample_token>-<k>`).
    pub fn id(&self) -> &str {
        &self.item.id
    }

    /// (width, height) of each camera's image as it will be decoded, in the
    /// item's camera order.
    pub fn image_sizes(&self) -> Vec<(u32, u32)> {
        self.sources
            .iter()
            .map(|s| self.image_size.unwrap_or(s.size))
            .collect()
    }

    /// Bytes [`Prepared::render_into`] writes: width x height x 3 summed over the cameras.
    pub fn image_bytes(&self) -> usize {
        self.image_sizes()
            .iter()
            .map(|&(w, h)| w as usize * h as usize * 3)
            .sum()
    }

    /// Decode the cameras and draw their prompts: the finished item.
    pub fn render(mut self) -> Result<Item, LoaderError> {
        for (camera, source) in self.item.images.iter_mut().zip(&self.sources) {
            let (w, h) = source.size;
            camera.rgb = if self.blind {
                let (w, h) = self.image_size.unwrap_or(source.size);
                crate::render::blank_image(w, h)
            } else {
                match self.image_size {
                    None => crate::render::read_camera_image(&source.path, w, h),
                    Some(target) => {
                        crate::render::read_camera_image_resized(&source.path, w, h, target)
                    }
                }
                .map_err(image_error)?
            };
            draw_camera(&mut camera.rgb, &camera.prompts, source.size);
        }
        Ok(self.item)
    }

    /// [`Prepared::render`] into `out`: the cameras' RGB rows one after the
    /// other (the sizes of [`Prepared::image_sizes`]), decoded straight into
    /// it where the image allows (a full-size colour JPEG). The returned
    /// item's images are empty (0 x 0); its pixels are in `out`.
    ///
    /// # Errors
    /// [`LoaderError::Image`] for an unreadable image, or when `out` is not
    /// [`Prepared::image_bytes`] long.
    pub fn render_into(self, out: &mut [u8]) -> Result<Item, LoaderError> {
        if out.len() != self.image_bytes() {
            return Err(LoaderError::Image {
                path: self
                    .sources
                    .first()
                    .map(|s| s.path.clone())
                    .unwrap_or_default(),
                message: format!(
                    "the output buffer has {} bytes, but the item's images take {}",
                    out.len(),
                    self.image_bytes()
                ),
            });
        }
        let sizes = self.image_sizes();
        let mut rest = out;
        for ((camera, source), (w, h)) in self.item.images.iter().zip(&self.sources).zip(sizes) {
            let (chunk, tail) = rest.split_at_mut(w as usize * h as usize * 3);
            rest = tail;
            let (sw, sh) = source.size;
            if self.blind {
                for px in chunk.chunks_exact_mut(3) {
                    px.copy_from_slice(&BLIND_GREY);
                }
            } else {
                match self.image_size {
                    None => crate::render::read_camera_image_into(&source.path, sw, sh, chunk),
                    Some(target) => {
                        crate::render::read_camera_image_resized(&source.path, sw, sh, target)
                            .map(|img| chunk.copy_from_slice(img.as_raw()))
                    }
                }
                .map_err(image_error)?;
            }
            let mut view = image::ImageBuffer::<image::Rgb<u8>, &mut [u8]>::from_raw(w, h, chunk)
                .ok_or_else(|| LoaderError::Image {
                path: source.path.clone(),
                message: "image buffer of the wrong size".into(),
            })?;
            draw_camera(&mut view, &camera.prompts, source.size);
        }
        Ok(self.item)
    }
}

fn image_error(e: crate::render::CameraImageError) -> LoaderError {
    LoaderError::Image {
        path: e.path,
        message: e.message,
    }
}

/// Draw prompts laid out at the camera's `size` into `img`: at that size as
/// they are, at another (the loader's `image_size`) scaled.
fn draw_camera<C>(
    img: &mut image::ImageBuffer<image::Rgb<u8>, C>,
    geometry: &[PromptGeometry],
    size: (u32, u32),
) where
    C: std::ops::Deref<Target = [u8]> + std::ops::DerefMut,
{
    if img.dimensions() == size {
        crate::render::draw_at_own_size(img, geometry);
    } else {
        draw_scaled(img, geometry, size.0, size.1);
    }
}

/// Draw prompts laid out in a `w` x `h` image into `img` (another size),
/// arrows scaled but never thinner than 3 px.
fn draw_scaled<C>(
    img: &mut image::ImageBuffer<image::Rgb<u8>, C>,
    geometry: &[PromptGeometry],
    w: u32,
    h: u32,
) where
    C: std::ops::Deref<Target = [u8]> + std::ops::DerefMut,
{
    let (sx, sy) = (
        f64::from(img.width()) / f64::from(w),
        f64::from(img.height()) / f64::from(h),
    );
    let full = crate::render::ArrowStyle::for_width(w);
    let s = sx.min(sy);
    let style = crate::render::ArrowStyle {
        shaft_width_px: (full.shaft_width_px * s).max(3.0),
        head_length_px: (full.head_length_px * s).max(9.0),
        head_width_px: (full.head_width_px * s).max(9.0),
        min_length_px: full.min_length_px * s,
        clearance_px: full.clearance_px * s,
    };
    crate::render::draw_geometry(img, geometry, (sx, sy), &style);
}

/// Items of one epoch (see [`SaqaDataset::epoch`]).
pub struct EpochIter {
    rx: Receiver<Vec<Result<Slot, LoaderError>>>,
    buffer: std::collections::VecDeque<Result<Slot, LoaderError>>,
    skipped: usize,
}

impl EpochIter {
    /// Slots skipped so far (their pair could not be made).
    pub fn skipped(&self) -> usize {
        self.skipped
    }

    /// Group items into batches of `n` (the last may be shorter).
    pub fn batches(self, n: usize) -> Batches {
        Batches {
            inner: self,
            n: n.max(1),
        }
    }
}

impl Iterator for EpochIter {
    type Item = Result<Item, LoaderError>;
    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(r) = self.buffer.pop_front() {
                match r {
                    Ok(Slot::Item(item)) => return Some(Ok(*item)),
                    Ok(Slot::Skipped(_)) => self.skipped += 1,
                    Err(e) => return Some(Err(e)),
                }
                continue;
            }
            self.buffer.extend(self.rx.recv().ok()?);
        }
    }
}

/// Batches of items.
pub struct Batches {
    inner: EpochIter,
    n: usize,
}

impl Iterator for Batches {
    type Item = Result<Vec<Item>, LoaderError>;
    fn next(&mut self) -> Option<Self::Item> {
        let mut batch = Vec::with_capacity(self.n);
        for r in self.inner.by_ref() {
            match r {
                Ok(item) => batch.push(item),
                Err(e) => return Some(Err(e)),
            }
            if batch.len() == self.n {
                break;
            }
        }
        (!batch.is_empty()).then_some(Ok(batch))
    }
}
