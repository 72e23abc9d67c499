//! `saqa train`: the fusion model learns to ground, and the paper's gate
//! ablation measured on saqa's own world. An application of the `model`
//! layer (as candle keeps its training loops in examples), beside the CLI.
//!
//! The [`grounding`] model answers the SP-02 question of
//! every observable object of every training frame (each object-camera
//! candidate is one training prompt), one frame's prompts a step. Each row of
//! the ablation ([`Row`]) is trained from the same seed: `image_only` never
//! sees the points; `no_gate`, `single_gate`, `multi_head_gate` and
//! `two_qformers` train image only for the first half of the epochs and get
//! the LiDAR points from the middle on (the paper's schedule), through no
//! gate (full strength), one zero-initialised gate shared by the heads, one
//! per head, or a second Q-Former of their own. The rows differ in nothing
//! else ([`Row::run_config`]). With masked prompts ([`PromptImage::Masked`])
//! every row's image path sees each prompt's box filled grey.
//!
//! Held out: the grounding benchmark of the held-out scenes, exactly as
//! `saqa bench grounding` builds it (`DIR/heldout_bench.jsonl`). Each run's
//! answers are written as SP-02 sentences through the bundled templates
//! (`DIR/<row>-seed<k>.grounding.jsonl`) and scored in memory by the
//! grounding evaluator on exactly those records, so `saqa eval grounding` on
//! the two files prints the report's mIoU. `DIR/loss.png`, `DIR/gates.png` and
//! `DIR/miou_by_range.png` picture the report ([`super::plots`]). Everything is a function of the seed: parameters are
//! initialised from a seeded generator, the frame order of each epoch is a
//! seeded shuffle, and candle's CPU kernels are deterministic.

use std::collections::BTreeMap;
use std::path::PathBuf;

use candle_core::{DType, Device, Result as CResult, Tensor};
use candle_nn::{Optimizer, VarBuilder, VarMap};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use saqa::bench::grounding::{GroundingRecord, frame_records};
use saqa::eval::grounding::RangeScore;
use saqa::eval::input::JsonLines;
use saqa::model::GateMode;
use saqa::model::grounding::{self, Fusion, GroundingNet};
use saqa::model::lidar::BevEncoder;

use super::inputs::{self, FrameBatch, Prompt, PromptImage, Truth};

use super::error::TrainError;
use super::init::{reinit, sorted_vars};

type Result<T, E = TrainError> = std::result::Result<T, E>;
use saqa::nuscenes::{KeyframeOptions, NuScenes};
use saqa::scene::Keyframe;
use saqa::tasks::{TaskConfig, Templates};

/// A row of the ablation table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Row {
    /// Never sees the points.
    ImageOnly,
    /// The points from the middle epoch on, at full strength (no gate).
    NoGate,
    /// The points from the middle epoch on, through one zero-initialised gate per layer.
    SingleGate,
    /// The points from the middle epoch on, through one zero-initialised gate per head.
    MultiHeadGate,
    /// The points from the middle epoch on, through a second Q-Former of
    /// their own ([`Fusion::TwoQFormers`]).
    #[serde(rename = "two_qformers")]
    TwoQFormers,
}

impl Row {
    /// Every row, in the table's order.
    pub const ALL: [Row; 5] = [
        Row::ImageOnly,
        Row::NoGate,
        Row::SingleGate,
        Row::MultiHeadGate,
        Row::TwoQFormers,
    ];

    /// The row's name in `report.json` and file names.
    pub fn name(self) -> &'static str {
        match self {
            Row::ImageOnly => "image_only",
            Row::NoGate => "no_gate",
            Row::SingleGate => "single_gate",
            Row::MultiHeadGate => "multi_head_gate",
            Row::TwoQFormers => "two_qformers",
        }
    }

    /// What this row trains: the shared settings, with the fusion and the
    /// LiDAR schedule of the row (points from the middle epoch on).
    pub fn run_config(self, base: &RunConfig) -> RunConfig {
        let mid = base.epochs / 2;
        let (fusion, lidar_from_epoch) = match self {
            Row::ImageOnly => (Fusion::Gated(GateMode::PerHead), None),
            Row::NoGate => (Fusion::Gated(GateMode::Open), Some(mid)),
            Row::SingleGate => (Fusion::Gated(GateMode::Single), Some(mid)),
            Row::MultiHeadGate => (Fusion::Gated(GateMode::PerHead), Some(mid)),
            Row::TwoQFormers => (Fusion::TwoQFormers, Some(mid)),
        };
        RunConfig {
            fusion,
            lidar_from_epoch,
            ..base.clone()
        }
    }
}

/// Everything one training run depends on.
#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// Initialisation and frame-order seed.
    pub seed: u64,
    /// Passes over the training frames.
    pub epochs: usize,
    /// AdamW learning rate.
    pub lr: f64,
    /// The gates' learning rate over `lr`.
    pub gate_lr_scale: f64,
    /// The Q-Former's sizes.
    pub qformer: saqa::model::QFormerConfig,
    /// How the LiDAR points reach the queries.
    pub fusion: Fusion,
    /// The first epoch fed the LiDAR points (`None`: never).
    pub lidar_from_epoch: Option<usize>,
}

/// What [`train`] runs: every row over every seed.
#[derive(Debug, Clone)]
pub struct TrainConfig {
    /// Run seeds.
    pub seeds: Vec<u64>,
    /// Epochs of every run.
    pub epochs: usize,
    /// AdamW learning rate.
    pub lr: f64,
    /// The gates' learning rate over `lr`.
    pub gate_lr_scale: f64,
    /// The ablation rows to train.
    pub rows: Vec<Row>,
    /// What the image path sees of each prompt's object.
    pub prompt_image: PromptImage,
    /// The output folder.
    pub out: PathBuf,
    /// The LiDAR encoder's pretraining.
    pub encoder: super::encoder::EncoderConfig,
}

/// One run's line of `report.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RowReport {
    /// The ablation row.
    pub row: Row,
    /// The run's seed.
    pub seed: u64,
    /// Grounding BEV mIoU on the held-out benchmark.
    pub heldout_miou: f64,
    /// mIoU per distance range.
    pub heldout_ranges: BTreeMap<saqa::bench::grounding::DistanceRange, RangeScore>,
    /// Share of held-out records whose class was answered right.
    pub class_accuracy: f64,
    /// Held-out benchmark records scored.
    pub heldout_records: usize,
    /// Mean training loss of the last epoch.
    pub final_train_loss: f64,
    /// Mean training loss per epoch.
    pub loss_curve: Vec<f64>,
    /// The first step with points, its batch scored without and then with
    /// the points by the same parameters (`None` for `image_only`). With a
    /// zero-initialised gate the two are bitwise equal.
    pub loss_before_injection: Option<f64>,
    /// That batch's loss with the points.
    pub loss_after_injection: Option<f64>,
    /// The first epoch fed the points (`None` for `image_only`).
    pub lidar_from_epoch: Option<usize>,
    /// Per epoch (after it), per layer, per head `tanh(g)`.
    pub gates: Vec<Vec<Vec<f32>>>,
    /// Per epoch (after it), `tanh(g)` of the pointer's gate (`null` for
    /// the rows without one).
    #[serde(default)]
    pub pointer_gate: Vec<Option<f32>>,
    /// Wall-clock seconds of the run (training and scoring).
    pub seconds: f64,
    /// The predictions file, relative to the output folder.
    pub predictions: String,
}

/// A row's held-out mIoU over its seeds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RowSummary {
    /// The ablation row.
    pub row: Row,
    /// Its runs' seeds.
    pub seeds: Vec<u64>,
    /// Mean held-out mIoU over the seeds.
    pub miou_mean: f64,
    /// Standard deviation of the held-out mIoU over the seeds (n - 1 in the
    /// denominator; 0 for one seed).
    pub miou_std: f64,
    /// Lowest and highest held-out mIoU of a seed.
    pub miou_min: f64,
    /// See `miou_min`.
    pub miou_max: f64,
    /// The seed spread: `miou_max - miou_min`.
    pub miou_spread: f64,
    /// Mean class accuracy over the seeds.
    pub class_accuracy_mean: f64,
}

/// How the multi-head gate fares against another row.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Margin {
    /// The other row.
    pub row: Row,
    /// `multi_head_gate`'s mean held-out mIoU minus this row's.
    pub margin: f64,
    /// This row's seed spread.
    pub spread: f64,
    /// Whether the margin exceeds the spread.
    pub beaten: bool,
}

/// The ablation's target: the multi-head gate at least [`WANTED_RATIO`]
/// times image only, and its mean above every other row's by more than that
/// row's seed spread.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Target {
    /// `multi_head_gate`'s mean held-out mIoU over `image_only`'s.
    pub ratio_to_image_only: f64,
    /// The ratio wanted.
    pub wanted_ratio: f64,
    /// Against every other row trained.
    pub margins: Vec<Margin>,
    /// Both parts hold.
    pub met: bool,
}

/// The multi-head gate's wanted held-out mIoU over image only's.
pub const WANTED_RATIO: f64 = 1.5;

/// Each row's summary over its seeds, in the table's order.
pub fn summarise(rows: &[RowReport]) -> Vec<RowSummary> {
    let mut names: Vec<Row> = rows.iter().map(|r| r.row).collect();
    names.sort();
    names.dedup();
    names
        .into_iter()
        .map(|row| {
            let runs: Vec<&RowReport> = rows.iter().filter(|r| r.row == row).collect();
            let n = runs.len() as f64;
            let v: Vec<f64> = runs.iter().map(|r| r.heldout_miou).collect();
            let mean = v.iter().sum::<f64>() / n;
            let var = if runs.len() > 1 {
                v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
            } else {
                0.0
            };
            let (lo, hi) = v
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                    (lo.min(*x), hi.max(*x))
                });
            RowSummary {
                row,
                seeds: runs.iter().map(|r| r.seed).collect(),
                miou_mean: mean,
                miou_std: var.sqrt(),
                miou_min: lo,
                miou_max: hi,
                miou_spread: hi - lo,
                class_accuracy_mean: runs.iter().map(|r| r.class_accuracy).sum::<f64>() / n,
            }
        })
        .collect()
}

/// The target of `summary`, when it has both `image_only` and
/// `multi_head_gate` and every row has at least two seeds (one seed has no
/// spread to beat).
pub fn target(summary: &[RowSummary]) -> Option<Target> {
    if summary.iter().any(|s| s.seeds.len() < 2) {
        return None;
    }
    let get = |row| summary.iter().find(|s| s.row == row);
    let (image, multi) = (get(Row::ImageOnly)?, get(Row::MultiHeadGate)?);
    let margins: Vec<Margin> = summary
        .iter()
        .filter(|s| s.row != Row::MultiHeadGate)
        .map(|s| {
            let margin = multi.miou_mean - s.miou_mean;
            Margin {
                row: s.row,
                margin,
                spread: s.miou_spread,
                beaten: margin > s.miou_spread,
            }
        })
        .collect();
    let ratio = multi.miou_mean / image.miou_mean;
    Some(Target {
        ratio_to_image_only: ratio,
        wanted_ratio: WANTED_RATIO,
        met: ratio >= WANTED_RATIO && margins.iter().all(|m| m.beaten),
        margins,
    })
}

/// `report.json`: the settings and every run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainReport {
    /// Epochs of every run.
    pub epochs: usize,
    /// AdamW learning rate.
    pub lr: f64,
    /// The gates' learning rate over `lr`.
    #[serde(default = "one")]
    pub gate_lr_scale: f64,
    /// What the image path saw of each prompt's object.
    #[serde(default)]
    pub prompt_image: PromptImage,
    /// Scene names trained on.
    pub train_scenes: Vec<String>,
    /// Scene names of the held-out benchmark.
    pub heldout_scenes: Vec<String>,
    /// Training frames with at least one prompt.
    pub train_frames: usize,
    /// Training prompts (object-camera candidates) over those frames.
    pub train_prompts: usize,
    /// Held-out benchmark records.
    pub heldout_records: usize,
    /// One line per (seed, row), seeds outer.
    pub rows: Vec<RowReport>,
    /// Each row over its seeds.
    #[serde(default)]
    pub summary: Vec<RowSummary>,
    /// The multi-head gate against the other rows (with both it and image only
    /// trained, over at least two seeds each).
    #[serde(default)]
    pub target: Option<Target>,
    /// The LiDAR encoder the runs read the points through.
    #[serde(default)]
    pub encoder: Option<super::encoder::EncoderReport>,
    /// Wall-clock seconds of the whole command.
    pub seconds: f64,
}

fn one() -> f64 {
    1.0
}

/// A frame's cameras decoded, in `scene.cameras` order.
fn camera_images(scene: &Keyframe) -> Result<Vec<image::RgbImage>> {
    scene
        .cameras
        .iter()
        .map(|c| {
            saqa::render::read_camera_image(&c.image_path, c.pinhole.width_px, c.pinhole.height_px)
                .map_err(TrainError::from)
        })
        .collect()
}

/// Training batches: every candidate (object, camera) of each frame, with its truth.
pub fn training_frames(
    db: &NuScenes,
    samples: &[String],
    encoder: &BevEncoder,
    depth_bins: usize,
    view: PromptImage,
) -> Result<Vec<FrameBatch>> {
    let frames = samples
        .par_iter()
        .map(|t| -> Result<Option<FrameBatch>> {
            let scene = db.build_keyframe(t, KeyframeOptions { load_points: true })?;
            let mut prompts = Vec::new();
            let mut truths = Vec::new();
            for c in saqa::tasks::candidates(&scene, &TaskConfig::default()) {
                let (Some(camera), Some(class)) = (
                    scene.cameras.iter().position(|v| v.channel == c.camera),
                    scene.objects[c.object].class,
                ) else {
                    continue;
                };
                let b = &scene.objects[c.object].box_in_ego;
                let depth_m = (scene.cameras[camera].camera_from_ego * b.center).z;
                prompts.push(Prompt {
                    camera,
                    box_2d: c.box_2d.to_array(),
                });
                truths.push(Truth {
                    class,
                    center: [b.center.x, b.center.y, b.center.z],
                    size_lwh: b.size_lwh,
                    yaw_rad: b.yaw_rad(),
                    depth_m,
                });
            }
            if prompts.is_empty() {
                return Ok(None);
            }
            let images = camera_images(&scene)?;
            let bev = super::encoder::bev_map(encoder, &scene)?;
            Ok(Some(inputs::frame_batch(
                &scene, &images, &bev, prompts, truths, depth_bins, view,
            )?))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(frames.into_iter().flatten().collect())
}

/// The held-out benchmark (as `saqa bench grounding` builds it, seed `seed`)
/// and each frame's batch of its records' prompts.
pub fn heldout_frames(
    db: &NuScenes,
    samples: &[String],
    seed: u64,
    templates: &Templates,
    encoder: &BevEncoder,
    depth_bins: usize,
    view: PromptImage,
) -> Result<Vec<(FrameBatch, Vec<GroundingRecord>)>> {
    let frames = samples
        .par_iter()
        .map(|t| -> Result<Option<(FrameBatch, Vec<GroundingRecord>)>> {
            let scene = db.build_keyframe(t, KeyframeOptions { load_points: true })?;
            let records = frame_records(&scene, seed, templates, &TaskConfig::default());
            let prompts = records
                .iter()
                .map(|r| {
                    scene
                        .cameras
                        .iter()
                        .position(|c| c.channel == r.camera)
                        .map(|camera| Prompt {
                            camera,
                            box_2d: r.box_2d,
                        })
                        .ok_or_else(|| TrainError::NoCamera {
                            id: r.id.clone(),
                            camera: r.camera.name().to_string(),
                        })
                })
                .collect::<Result<Vec<_>>>()?;
            if prompts.is_empty() {
                return Ok(None);
            }
            let images = camera_images(&scene)?;
            let bev = super::encoder::bev_map(encoder, &scene)?;
            let batch =
                inputs::frame_batch(&scene, &images, &bev, prompts, Vec::new(), depth_bins, view)?;
            Ok(Some((batch, records)))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(frames.into_iter().flatten().collect())
}

/// Whether a parameter is a cross-attention gate.
fn is_gate(name: &str) -> bool {
    name.ends_with(".gate") && !is_pointer_gate(name)
}

/// Whether a parameter is the pointer's gate.
fn is_pointer_gate(name: &str) -> bool {
    name == "pointer.gate"
}

/// Epochs with points before the pointer's gate moves: its read (trained by
/// its own loss from injection on) is untrained at first, and a gate moved
/// by it then would learn to shut. The gate descends the soft miss rate of
/// the answered box ([`inputs::Loss::gate`]) at the cross-attention gates'
/// learning rate.
pub const POINTER_GATE_WARMUP: usize = 2;

/// The optimizer of a run: AdamW, the cross-attention gates at `lr *
/// gate_lr_scale`, the pointer's gate too but in an optimizer of its own (it
/// stands still for [`POINTER_GATE_WARMUP`] epochs after injection).
pub struct Optim {
    rest: candle_nn::AdamW,
    gates: candle_nn::AdamW,
    pointer_gate: candle_nn::AdamW,
}

impl Optim {
    /// One step down the gradient of `loss` (the pointer's gate held where
    /// it is unless `pointer_gate`).
    pub fn backward_step(&mut self, loss: &Tensor, pointer_gate: bool) -> CResult<()> {
        let grads = loss.backward()?;
        self.rest.step(&grads)?;
        self.gates.step(&grads)?;
        if pointer_gate {
            self.pointer_gate.step(&grads)?;
        }
        Ok(())
    }
}

/// A model of `rc`'s configuration, initialised from its seed, and its optimizer.
pub fn model(rc: &RunConfig) -> CResult<(VarMap, GroundingNet, Optim)> {
    let vm = VarMap::new();
    let net = GroundingNet::with_fusion(
        rc.qformer,
        rc.fusion,
        VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu),
    )?;
    reinit(&vm, rc.seed)?;
    let adamw = |vars, lr| {
        candle_nn::AdamW::new(
            vars,
            candle_nn::ParamsAdamW {
                lr,
                weight_decay: 1e-4,
                ..Default::default()
            },
        )
    };
    let opt = Optim {
        rest: adamw(
            sorted_vars(&vm, |n| !is_gate(n) && !is_pointer_gate(n)),
            rc.lr,
        )?,
        gates: adamw(sorted_vars(&vm, is_gate), rc.lr * rc.gate_lr_scale)?,
        pointer_gate: adamw(sorted_vars(&vm, is_pointer_gate), rc.lr * rc.gate_lr_scale)?,
    };
    Ok((vm, net, opt))
}

/// What one run gives before it is scored.
pub struct Trained {
    /// The parameters (saved as safetensors).
    pub vm: VarMap,
    /// The trained model.
    pub net: GroundingNet,
    /// Mean training loss per epoch.
    pub loss_curve: Vec<f64>,
    /// Per epoch, per layer, per head `tanh(g)`.
    pub gates: Vec<Vec<Vec<f32>>>,
    /// Per epoch (after it), `tanh(g)` of the pointer's gate.
    pub pointer_gate: Vec<Option<f32>>,
    /// See [`RowReport::loss_before_injection`].
    pub loss_before_injection: Option<f64>,
    /// See [`RowReport::loss_after_injection`].
    pub loss_after_injection: Option<f64>,
}

/// The frames of one epoch in a seeded order.
fn shuffled(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    rand::seq::SliceRandom::shuffle(
        order.as_mut_slice(),
        &mut <rand_pcg::Pcg64 as rand::SeedableRng>::seed_from_u64(saqa::seed::hash64(&[
            &seed.to_string(),
            &epoch.to_string(),
        ])),
    );
    order
}

/// Train one run on `train`.
pub fn train_run(
    rc: &RunConfig,
    train: &[FrameBatch],
    progress: &dyn Fn(&str),
) -> CResult<Trained> {
    let (vm, net, mut opt) = model(rc)?;
    let mut loss_curve = Vec::with_capacity(rc.epochs);
    let mut gates = Vec::with_capacity(rc.epochs);
    let mut pointer_gate = Vec::with_capacity(rc.epochs);
    let (mut before, mut after) = (None, None);
    for epoch in 0..rc.epochs {
        let with_points = rc.lidar_from_epoch.is_some_and(|e| epoch >= e);
        let gate_moves = rc
            .lidar_from_epoch
            .is_some_and(|e| epoch >= e + POINTER_GATE_WARMUP);
        let order = shuffled(train.len(), rc.seed, epoch);
        let mut total = 0.0;
        for i in order {
            let parts = inputs::loss(&net, &train[i], with_points)?;
            if with_points && after.is_none() {
                // The answer's loss with and without the points, by the same parameters.
                let without = inputs::loss(&net, &train[i], false)?.answer;
                before = Some(f64::from(without.to_scalar::<f32>()?));
                after = Some(f64::from(parts.answer.to_scalar::<f32>()?));
            }
            total += f64::from(parts.answer.to_scalar::<f32>()?);
            opt.backward_step(&parts.total()?, gate_moves)?;
        }
        loss_curve.push(total / train.len().max(1) as f64);
        gates.push(net.qf.gates()?);
        pointer_gate.push(match rc.lidar_from_epoch {
            Some(_) => net.pointer_gate()?,
            None => None,
        });
        progress(&format!(
            "epoch {epoch}: loss {:.4}{}",
            loss_curve[epoch],
            match (with_points, pointer_gate[epoch]) {
                (false, _) => String::new(),
                (true, None) => " (with LiDAR)".into(),
                (true, Some(g)) => format!(" (with LiDAR; pointer gate {g:.3})"),
            }
        ));
    }
    Ok(Trained {
        vm,
        net,
        loss_curve,
        gates,
        pointer_gate,
        loss_before_injection: before,
        loss_after_injection: after,
    })
}

/// The held-out predictions of a trained run: each benchmark record with its
/// `prediction`, the SP-02 sentence of the model's box (a line each of the predictions file).
pub fn predictions(
    t: &Trained,
    with_points: bool,
    heldout: &[(FrameBatch, Vec<GroundingRecord>)],
    templates: &Templates,
) -> Result<Vec<serde_json::Value>> {
    let mut lines = Vec::new();
    for (batch, records) in heldout {
        for (a, r) in inputs::answers(&t.net, batch, with_points)?
            .iter()
            .zip(records)
        {
            let mut v = serde_json::to_value(r)?;
            v["prediction"] = saqa::tasks::sp02_answer(
                templates,
                r.camera.name(),
                a.class,
                a.center,
                a.size_lwh,
                a.yaw_deg,
            )
            .into();
            lines.push(v);
        }
    }
    Ok(lines)
}

/// Train the rows of `tc` on `train_scenes`, score them on the grounding
/// benchmark of `heldout_scenes`, write `tc.out/`.
pub fn train(
    db: &NuScenes,
    train_scenes: &[String],
    heldout_scenes: &[String],
    tc: &TrainConfig,
    progress: &dyn Fn(&str),
) -> Result<TrainReport> {
    let t0 = std::time::Instant::now();
    let templates = Templates::bundled()?;
    let qformer = grounding::config();
    let train_samples =
        saqa::source::split_samples(db, train_scenes, saqa::source::Shard::ALL).samples;
    let heldout_samples =
        saqa::source::split_samples(db, heldout_scenes, saqa::source::Shard::ALL).samples;
    // The benchmark's seed: the first run seed (its records do not depend on the model).
    let bench_seed = tc.seeds.first().copied().unwrap_or(0);
    let (encoder, encoder_report) = super::encoder::load_or_pretrain(
        db,
        &train_samples,
        &heldout_samples,
        &tc.encoder,
        &tc.out,
        progress,
    )?;
    let train = training_frames(
        db,
        &train_samples,
        &encoder,
        qformer.depth_bins,
        tc.prompt_image,
    )?;
    let heldout = heldout_frames(
        db,
        &heldout_samples,
        bench_seed,
        &templates,
        &encoder,
        qformer.depth_bins,
        tc.prompt_image,
    )?;
    if train.is_empty() {
        return Err(TrainError::NoPrompts {
            scenes: train_scenes.to_vec(),
        });
    }
    std::fs::create_dir_all(&tc.out).map_err(|source| TrainError::Folder {
        path: tc.out.clone(),
        source,
    })?;
    let bench_path = tc.out.join("heldout_bench.jsonl");
    let mut bench = Vec::new();
    for (_, records) in &heldout {
        for r in records {
            bench.extend(serde_json::to_vec(r)?);
            bench.push(b'\n');
        }
    }
    saqa::output::write_atomic(&bench_path, &bench)?;
    let bench_lines = JsonLines::from_values(
        &bench_path.display().to_string(),
        heldout
            .iter()
            .flat_map(|(_, records)| records)
            .map(serde_json::to_value)
            .collect::<Result<_, _>>()?,
    )
    .map_err(|_| TrainError::NoPrompts {
        scenes: heldout_scenes.to_vec(),
    })?;
    let heldout_records: usize = heldout.iter().map(|(_, r)| r.len()).sum();
    let train_prompts: usize = train.iter().map(FrameBatch::len).sum();
    progress(&format!(
        "{} training frames ({train_prompts} prompts), {} held-out frames ({heldout_records} benchmark records)",
        train.len(),
        heldout.len()
    ));
    let mut rows = Vec::new();
    for &seed in &tc.seeds {
        let base = RunConfig {
            seed,
            epochs: tc.epochs,
            lr: tc.lr,
            gate_lr_scale: tc.gate_lr_scale,
            qformer,
            fusion: Fusion::Gated(GateMode::PerHead),
            lidar_from_epoch: None,
        };
        for &row in &tc.rows {
            let rc = row.run_config(&base);
            let t_run = std::time::Instant::now();
            progress(&format!("{} seed {seed}", row.name()));
            let trained = train_run(&rc, &train, progress)?;
            let stem = format!("{}-seed{seed}", row.name());
            let preds_name = format!("{stem}.grounding.jsonl");
            let preds_path = tc.out.join(&preds_name);
            let lines = predictions(
                &trained,
                rc.lidar_from_epoch.is_some(),
                &heldout,
                &templates,
            )?;
            let text: String = lines.iter().map(|v| format!("{v}\n")).collect();
            saqa::output::write_atomic(&preds_path, text.as_bytes())?;
            trained
                .vm
                .save(tc.out.join(format!("{stem}.safetensors")))?;
            // Scored in memory on the records just written, as `saqa eval
            // grounding` scores the two files.
            let report = saqa::eval::grounding::evaluate_lines(
                &JsonLines::from_values(&preds_name, lines).unwrap_or_default(),
                Some(&bench_lines),
            );
            progress(&format!(
                "{} seed {seed}: held-out mIoU {:.4}, class accuracy {:.3}",
                row.name(),
                report.miou,
                report.class_accuracy
            ));
            rows.push(RowReport {
                row,
                seed,
                heldout_miou: report.miou,
                heldout_ranges: report.ranges,
                class_accuracy: report.class_accuracy,
                heldout_records: report.n,
                final_train_loss: trained.loss_curve.last().copied().unwrap_or(f64::NAN),
                loss_curve: trained.loss_curve,
                loss_before_injection: trained.loss_before_injection,
                loss_after_injection: trained.loss_after_injection,
                lidar_from_epoch: rc.lidar_from_epoch,
                gates: trained.gates,
                pointer_gate: trained.pointer_gate,
                seconds: t_run.elapsed().as_secs_f64(),
                predictions: preds_name,
            });
        }
    }
    let summary = summarise(&rows);
    let report = TrainReport {
        epochs: tc.epochs,
        lr: tc.lr,
        gate_lr_scale: tc.gate_lr_scale,
        prompt_image: tc.prompt_image,
        target: target(&summary),
        summary,
        train_scenes: train_scenes.to_vec(),
        heldout_scenes: heldout_scenes.to_vec(),
        train_frames: train.len(),
        train_prompts,
        heldout_records,
        rows,
        encoder: Some(encoder_report),
        seconds: t0.elapsed().as_secs_f64(),
    };
    saqa::output::write_json(&tc.out.join("report.json"), &report)?;
    Ok(report)
}
