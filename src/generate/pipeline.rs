//! The generation pipeline: samples in chunks, in parallel within a chunk,
//! written in a fixed order into a staging folder that replaces OUT.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::config::GenerateConfig;
use super::error::{GenerateError, io_err};
use super::images::{BlankImages, ShardFiles, blind_image_name, render_images};
use super::record::QaRecord;
use super::summary::{Summary, TaskCounts};
use super::{run, shards, trainer};
use crate::nuscenes::{KeyframeOptions, NuScenes};
use crate::openlane::SubsetIndex;
use crate::output::{AtomicFile, FolderKind, OutputFolder};
use crate::source::keyframe_with_lanes;
use crate::tasks::{Skip, TaskId, TaskInput, Templates, make_pair, task};

/// What every sample of a run writes into, beside its records.
struct RunOutputs<'a> {
    /// How the trainer layout's image paths are written.
    paths: &'a trainer::PathMap,
    /// The staging folder the run is written into.
    staging: &'a Path,
    /// The blank images of a `blind` run.
    blanks: &'a BlankImages,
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
    let mut trainer_file = match config.format.trainer().map(|l| l.records_file()) {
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
                    let item = match trainer::item(config.format, &record, paths, &sizes) {
                        None => None,
                        Some((value, written)) => {
                            if !config.allow_unresolved {
                                for (img, written) in record.images.iter().zip(written) {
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
                            let bytes = serde_json::to_vec(&value)
                                .map_err(|e| io_err(&config.out, e.into()))?;
                            Some(bytes)
                        }
                    };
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
