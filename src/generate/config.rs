//! A generation run's settings ([`GenerateConfig`]) and the rules they follow.

use std::path::PathBuf;

use super::layouts::Format;
use super::trainer::ImageRoot;
use crate::source::Shard;
use crate::tasks::{TaskConfig, TaskId};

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

/// The shard size unless asked otherwise: about 1 GB.
pub const DEFAULT_SHARD_BYTES: u64 = 1_000_000_000;

/// The smallest shard size accepted (a tar's own end takes 1 KiB).
pub const MIN_SHARD_BYTES: u64 = 64 * 1024;

/// A shard size of `bytes` is at least [`MIN_SHARD_BYTES`].
pub(super) fn check_shard_bytes(bytes: u64) -> Result<(), String> {
    if bytes < MIN_SHARD_BYTES {
        return Err(format!(
            "shard size {bytes} bytes: expected at least {MIN_SHARD_BYTES} (64 KiB)"
        ));
    }
    Ok(())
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
            per_sample: crate::tasks::DEFAULT_PER_SAMPLE,
            per_task: Default::default(),
            seed: crate::seed::DEFAULT_SEED,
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
            shard_bytes: DEFAULT_SHARD_BYTES,
        }
    }

    /// Draws per sample of task `t`: its own count, else `per_sample`.
    pub fn draws(&self, t: TaskId) -> usize {
        crate::tasks::draws_of(self.per_sample, &self.per_task, t)
    }

    /// Every rule a run's settings must follow, as one message: tasks (not
    /// empty, none twice), draws per sample (and per task), the task rules,
    /// the scene shard, the JPEG quality and the chunk size. [`generate`](super::pipeline::generate)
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
        check_shard_bytes(self.shard_bytes)?;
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
