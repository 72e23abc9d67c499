//! The LiDAR encoder's pretraining, `saqa train`'s first stage: the
//! [`BevEncoder`] learns to detect the training scenes' 3D boxes from their
//! sweeps (CenterPoint's objective: a focal loss on a Gaussian centre
//! heatmap per class, L1 on the box at the cells around each centre), is
//! scored on the held-out scenes by nuScenes' detection AP at a 2 m
//! centre distance, and is then frozen while the grounding model trains.
//!
//! The trained encoder is cached in the output folder
//! (`encoder.safetensors`, `encoder.json`): a later run with the same
//! settings and the same training frames (their boxes and their sweeps'
//! bytes, not only their names) loads it instead of training again.

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{DType, Device, Result as CResult, Tensor};
use candle_nn::{Optimizer, VarBuilder, VarMap};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use saqa::model::lidar::{
    BEV_CELL_M, BEV_CELLS, BEV_INPUT_CELLS, BEV_INPUT_CHANNELS, BOX_CHANNELS, BevEncoder, BevMap,
    HEAT_CHANNELS, bev_input, cell_center, feature_cell,
};
use saqa::nuscenes::{KeyframeOptions, NuScenes};
use saqa::scene::{DetectionClass, Keyframe};

use super::error::TrainError;
use super::init::{reinit, sorted_vars};

type Result<T, E = TrainError> = std::result::Result<T, E>;

/// The centre distance (metres, in the ground plane) of a true detection.
pub const AP_DISTANCE_M: f64 = 2.0;
/// The lowest class score a detection is kept at.
pub const DETECTION_THRESHOLD: f32 = 0.1;

/// What the pretraining depends on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EncoderConfig {
    /// Passes over the training frames.
    pub epochs: usize,
    /// AdamW learning rate.
    pub lr: f64,
    /// Initialisation, frame-order and flip seed.
    pub seed: u64,
}

/// `encoder.json`: how the cached encoder was made and how well it detects.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EncoderReport {
    /// Its settings.
    pub config: EncoderConfig,
    /// A hash of the settings and of what the encoder learns from (each
    /// training frame's objects, its sweep's calibration and bytes, see
    /// [`frames_digest`]): a cached encoder is reused only when it matches.
    pub key: String,
    /// Training frames.
    pub train_frames: usize,
    /// Mean training loss per epoch.
    pub loss_curve: Vec<f64>,
    /// Held-out detection AP at [`AP_DISTANCE_M`] per class with held-out boxes.
    pub heldout_ap: BTreeMap<String, f64>,
    /// The mean of `heldout_ap`.
    pub heldout_map: f64,
    /// The mean centre distance (metres) of the held-out true detections.
    pub heldout_ate_m: f64,
    /// Held-out frames scored.
    pub heldout_frames: usize,
    /// Wall-clock seconds of the pretraining.
    pub seconds: f64,
}

/// One frame's training example: the input and, flipped and not, the targets.
struct Example {
    input: [Vec<f32>; 2],
    heat: [Vec<f32>; 2],
    boxes: [Vec<f32>; 2],
    mask: [Vec<f32>; 2],
}

/// The boxes the encoder learns and is scored on: every object of a
/// detection class with at least one LiDAR point, centre in the grid.
pub fn frame_boxes(scene: &Keyframe) -> Vec<(usize, [f64; 3], [f64; 3], f64)> {
    scene
        .objects
        .iter()
        .filter(|o| o.num_lidar_pts.is_none_or(|n| n >= 1))
        .filter_map(|o| {
            let class = o.class?;
            let k = DetectionClass::ALL.iter().position(|c| *c == class)?;
            let b = &o.box_in_ego;
            feature_cell(b.center.x, b.center.y)?;
            Some((
                k,
                [b.center.x, b.center.y, b.center.z],
                b.size_lwh,
                b.yaw_rad(),
            ))
        })
        .collect()
}

/// The heatmap, box and box-mask targets of `boxes` (mirrored across the
/// ego's x axis when `flip`): a Gaussian of each box's class around its
/// centre cell (1 there), and the box at the 3 x 3 cells around it (the
/// box whose Gaussian is highest at a cell owns it).
fn targets(
    boxes: &[(usize, [f64; 3], [f64; 3], f64)],
    flip: bool,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let n = BEV_CELLS;
    let cells = n * n;
    let mut heat = vec![0f32; HEAT_CHANNELS * cells];
    let mut reg = vec![0f32; BOX_CHANNELS * cells];
    let mut mask = vec![0f32; cells];
    let mut owner = vec![0f32; cells];
    for &(k, c, size, yaw) in boxes {
        let (x, y, yaw) = if flip {
            (c[0], -c[1], -yaw)
        } else {
            (c[0], c[1], yaw)
        };
        let Some((r0, c0)) = feature_cell(x, y) else {
            continue;
        };
        let sigma = (size[0].max(size[1]) / BEV_CELL_M / 4.0).max(0.6);
        let reach = (3.0 * sigma).ceil() as usize;
        for r in r0.saturating_sub(reach)..(r0 + reach + 1).min(n) {
            for cc in c0.saturating_sub(reach)..(c0 + reach + 1).min(n) {
                let d2 = (r as f64 - r0 as f64).powi(2) + (cc as f64 - c0 as f64).powi(2);
                let g = (-d2 / (2.0 * sigma * sigma)).exp() as f32;
                let cell = r * n + cc;
                let h = &mut heat[k * cells + cell];
                *h = h.max(g);
                let near = r.abs_diff(r0) <= 1 && cc.abs_diff(c0) <= 1;
                if near && g > owner[cell] {
                    owner[cell] = g;
                    mask[cell] = 1.0;
                    let [mx, my] = cell_center(r, cc);
                    let v = [
                        (x - mx) / BEV_CELL_M,
                        (y - my) / BEV_CELL_M,
                        c[2],
                        size[0].max(0.05).ln(),
                        size[1].max(0.05).ln(),
                        size[2].max(0.05).ln(),
                        (2.0 * yaw).sin(),
                        (2.0 * yaw).cos(),
                    ];
                    for (j, v) in v.iter().enumerate() {
                        reg[j * cells + cell] = *v as f32;
                    }
                }
            }
        }
    }
    (heat, reg, mask)
}

/// A digest of what the encoder learns from `samples`: each frame's objects
/// in its ego frame (boxes, classes, point counts), the sweep's calibration
/// and the sweep file's bytes; not where the dataroot lies. A world made
/// again with other boxes or other sweeps under the same sample tokens gives
/// another digest.
pub fn frames_digest(db: &NuScenes, samples: &[String]) -> Result<String> {
    let parts = samples
        .par_iter()
        .map(|t| {
            let scene = db.build_keyframe(t, KeyframeOptions { load_points: false })?;
            let sweep = std::fs::read(&scene.lidar.path).map_err(|source| TrainError::Read {
                path: scene.lidar.path.clone(),
                source,
            })?;
            let mut h = saqa::generate::run::ContentHash::default();
            h.update(format!("{:?} {:?}", scene.objects, scene.lidar.lidar_from_ego).as_bytes());
            h.update(&sweep);
            Ok(h.hex())
        })
        .collect::<Result<Vec<String>>>()?;
    Ok(parts.join(","))
}

/// The frames of `samples` with their sweeps (`load_points`).
pub fn keyframes(db: &NuScenes, samples: &[String]) -> Result<Vec<Keyframe>> {
    samples
        .par_iter()
        .map(|t| Ok(db.build_keyframe(t, KeyframeOptions { load_points: true })?))
        .collect()
}

fn points(scene: &Keyframe) -> &[saqa::scene::LidarPoint] {
    scene.lidar.points.as_deref().unwrap_or(&[])
}

/// CenterNet's focal loss of heatmap logits against Gaussian targets, over
/// the number of centres; and the L1 box loss over the masked cells.
fn loss(
    enc: &BevEncoder,
    input: &Tensor,
    heat: &Tensor,
    boxes: &Tensor,
    mask: &Tensor,
) -> CResult<Tensor> {
    let out = enc.forward(input)?;
    let p = candle_nn::ops::sigmoid(&out.heat_logits)?.clamp(1e-4, 1.0 - 1e-4)?;
    let pos = heat.ge(0.9999)?.to_dtype(DType::F32)?;
    let neg_w = (heat.affine(-1.0, 1.0)?.powf(4.0)? * pos.affine(-1.0, 1.0)?)?;
    let n_pos = pos.sum_all()?.to_scalar::<f32>()?.max(1.0);
    let l_pos = (p.affine(-1.0, 1.0)?.sqr()? * p.log()?)?
        .mul(&pos)?
        .sum_all()?;
    let l_neg = (p.sqr()? * p.affine(-1.0, 1.0)?.log()?)?
        .mul(&neg_w)?
        .sum_all()?;
    let l_heat = ((l_pos + l_neg)? / f64::from(-n_pos))?;
    // CenterPoint's: the L1 summed over the box channels, over the boxed cells, times 1/4.
    let n_box = mask.sum_all()?.to_scalar::<f32>()?.max(1.0);
    let l_box =
        ((out.boxes - boxes)?.abs()?.broadcast_mul(mask)?.sum_all()? / f64::from(4.0 * n_box))?;
    l_heat + l_box
}

/// The encoder of `vm`'s parameters, initialised from `seed` (the heatmap
/// bias at -2.19, CenterNet's prior of 0.1).
pub fn encoder(vm: &VarMap, seed: u64) -> CResult<BevEncoder> {
    let enc = BevEncoder::new(VarBuilder::from_varmap(vm, DType::F32, &Device::Cpu))?;
    reinit(vm, seed)?;
    if let Some(bias) = vm
        .data()
        .lock()
        .ok()
        .and_then(|d| d.get("heat.bias").cloned())
    {
        bias.set(&Tensor::full(-2.19f32, HEAT_CHANNELS, &Device::Cpu)?)?;
    }
    Ok(enc)
}

/// An untrained encoder initialised from `seed` (for tests and inference
/// of a model whose encoder is given later).
pub fn untrained(seed: u64) -> CResult<BevEncoder> {
    encoder(&VarMap::new(), seed)
}

/// Train an encoder on `train` with `cfg`.
pub fn pretrain(
    train: &[Keyframe],
    cfg: &EncoderConfig,
    progress: &dyn Fn(&str),
) -> Result<(VarMap, BevEncoder, Vec<f64>)> {
    let dev = Device::Cpu;
    let examples: Vec<Example> = train
        .par_iter()
        .map(|scene| {
            let boxes = frame_boxes(scene);
            let [(h0, b0, m0), (h1, b1, m1)] = [false, true].map(|f| targets(&boxes, f));
            Example {
                input: [false, true].map(|f| bev_input(points(scene), f)),
                heat: [h0, h1],
                boxes: [b0, b1],
                mask: [m0, m1],
            }
        })
        .collect();
    let vm = VarMap::new();
    let enc = encoder(&vm, cfg.seed)?;
    let mut opt = candle_nn::AdamW::new(
        sorted_vars(&vm, |_| true),
        candle_nn::ParamsAdamW {
            lr: cfg.lr,
            weight_decay: 1e-4,
            ..Default::default()
        },
    )?;
    let n = BEV_INPUT_CELLS;
    let mut curve = Vec::with_capacity(cfg.epochs);
    for epoch in 0..cfg.epochs {
        let draw = saqa::seed::hash64(&[&cfg.seed.to_string(), &epoch.to_string(), "encoder"]);
        let mut order: Vec<usize> = (0..examples.len()).collect();
        let mut rng = <rand_pcg::Pcg64 as rand::SeedableRng>::seed_from_u64(draw);
        rand::seq::SliceRandom::shuffle(order.as_mut_slice(), &mut rng);
        let mut total = 0.0;
        let t_epoch = std::time::Instant::now();
        for &i in &order {
            // Every other visit of a frame is its mirror image.
            let f = usize::from(saqa::seed::hash64(&[&draw.to_string(), &i.to_string()]) & 1 == 1);
            let e = &examples[i];
            let input = Tensor::from_slice(&e.input[f], (1, BEV_INPUT_CHANNELS, n, n), &dev)?;
            let heat =
                Tensor::from_slice(&e.heat[f], (1, HEAT_CHANNELS, BEV_CELLS, BEV_CELLS), &dev)?;
            let boxes =
                Tensor::from_slice(&e.boxes[f], (1, BOX_CHANNELS, BEV_CELLS, BEV_CELLS), &dev)?;
            let mask = Tensor::from_slice(&e.mask[f], (1, 1, BEV_CELLS, BEV_CELLS), &dev)?;
            let l = loss(&enc, &input, &heat, &boxes, &mask)?;
            total += f64::from(l.to_scalar::<f32>()?);
            opt.backward_step(&l)?;
        }
        curve.push(total / examples.len().max(1) as f64);
        progress(&format!(
            "encoder epoch {epoch}: loss {:.4} ({:.0} s)",
            curve[epoch],
            t_epoch.elapsed().as_secs_f64()
        ));
    }
    Ok((vm, enc, curve))
}

/// The encoder's output for a frame's sweep.
pub fn bev_map(enc: &BevEncoder, scene: &Keyframe) -> CResult<BevMap> {
    let n = BEV_INPUT_CELLS;
    let input = Tensor::from_vec(
        bev_input(points(scene), false),
        (1, BEV_INPUT_CHANNELS, n, n),
        &Device::Cpu,
    )?;
    BevMap::from_outputs(&enc.forward(&input)?, 0)
}

/// nuScenes' AP (`calc_ap`, minimum recall and precision 0.1) of one class's
/// detections `(score, frame, x, y)` against its boxes `(frame, x, y)`:
/// detections by score, each matched to the nearest unmatched box of its
/// frame within [`AP_DISTANCE_M`]; precision interpolated at 101 recalls.
pub fn average_precision(dets: &[(f32, usize, f64, f64)], gts: &[(usize, f64, f64)]) -> f64 {
    matched(dets, gts).0
}

/// The AP of [`average_precision`] and the centre distances of its true detections.
fn matched(dets: &[(f32, usize, f64, f64)], gts: &[(usize, f64, f64)]) -> (f64, Vec<f64>) {
    let mut hits = Vec::new();
    if gts.is_empty() {
        return (0.0, hits);
    }
    let mut order: Vec<usize> = (0..dets.len()).collect();
    order.sort_by(|a, b| dets[*b].0.total_cmp(&dets[*a].0).then(a.cmp(b)));
    let mut taken = vec![false; gts.len()];
    let (mut tp, mut fp) = (0f64, 0f64);
    let (mut prec, mut rec) = (Vec::new(), Vec::new());
    for i in order {
        let (_, frame, x, y) = dets[i];
        let best = gts
            .iter()
            .enumerate()
            .filter(|(j, g)| !taken[*j] && g.0 == frame)
            .map(|(j, g)| (j, ((g.1 - x).powi(2) + (g.2 - y).powi(2)).sqrt()))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((j, d)) if d < AP_DISTANCE_M => {
                taken[j] = true;
                tp += 1.0;
                hits.push(d);
            }
            _ => fp += 1.0,
        }
        prec.push(tp / (tp + fp));
        rec.push(tp / gts.len() as f64);
    }
    if rec.is_empty() {
        return (0.0, hits);
    }
    // np.interp(linspace(0, 1, 101), rec, prec, right=0), as numpy computes it:
    // between the last recall at or below r and the next.
    let interp = |r: f64| -> f64 {
        let n = rec.len();
        if r < rec[0] {
            return prec[0];
        }
        if r > rec[n - 1] {
            return 0.0;
        }
        if r == rec[n - 1] {
            return prec[n - 1];
        }
        let j = rec.partition_point(|v| *v <= r) - 1;
        prec[j] + (prec[j + 1] - prec[j]) / (rec[j + 1] - rec[j]) * (r - rec[j])
    };
    let kept: Vec<f64> = (11..=100)
        .map(|i| (interp(if i == 100 { 1.0 } else { i as f64 * 0.01 }) - 0.1).max(0.0))
        .collect();
    (kept.iter().sum::<f64>() / kept.len() as f64 / 0.9, hits)
}

/// Held-out AP per class (classes with held-out boxes), its mean, and the
/// mean centre distance of the true detections (nuScenes' ATE over all classes).
fn detection_ap(
    enc: &BevEncoder,
    heldout: &[Keyframe],
) -> Result<(BTreeMap<String, f64>, f64, f64)> {
    let mut dets: Vec<Vec<(f32, usize, f64, f64)>> = vec![Vec::new(); HEAT_CHANNELS];
    let mut gts: Vec<Vec<(usize, f64, f64)>> = vec![Vec::new(); HEAT_CHANNELS];
    for (frame, scene) in heldout.iter().enumerate() {
        for (k, c, ..) in frame_boxes(scene) {
            gts[k].push((frame, c[0], c[1]));
        }
        for (s, k, b) in bev_map(enc, scene)?.detections(DETECTION_THRESHOLD) {
            dets[k].push((s, frame, b.center[0], b.center[1]));
        }
    }
    let mut hits = Vec::new();
    let ap: BTreeMap<String, f64> = (0..HEAT_CHANNELS)
        .filter(|k| !gts[*k].is_empty())
        .map(|k| {
            let (ap, d) = matched(&dets[k], &gts[k]);
            hits.extend(d);
            (DetectionClass::ALL[k].name().to_string(), ap)
        })
        .collect();
    let map = ap.values().sum::<f64>() / ap.len().max(1) as f64;
    let ate = hits.iter().sum::<f64>() / hits.len().max(1) as f64;
    Ok((ap, map, ate))
}

/// The encoder for `train_samples`: loaded from `out` when `out` holds one
/// made with `cfg` from the same frames, else pretrained there (and scored
/// on `heldout_samples`).
pub fn load_or_pretrain(
    db: &NuScenes,
    train_samples: &[String],
    heldout_samples: &[String],
    cfg: &EncoderConfig,
    out: &Path,
    progress: &dyn Fn(&str),
) -> Result<(BevEncoder, EncoderReport)> {
    let key = format!(
        "{:016x}",
        saqa::seed::hash64(&[
            &serde_json::to_string(cfg)?,
            &train_samples.join(","),
            &frames_digest(db, train_samples)?,
            "bev-encoder-3",
        ])
    );
    let (json, weights) = (out.join("encoder.json"), out.join("encoder.safetensors"));
    if let Ok(text) = std::fs::read_to_string(&json)
        && let Ok(report) = serde_json::from_str::<EncoderReport>(&text)
        && report.key == key
        && weights.is_file()
    {
        let mut vm = VarMap::new();
        let enc = encoder(&vm, cfg.seed)?;
        vm.load(&weights)?;
        progress(&format!(
            "the LiDAR encoder of {} (held-out AP at 2 m {:.3})",
            weights.display(),
            report.heldout_map
        ));
        return Ok((enc, report));
    }
    let t0 = std::time::Instant::now();
    let train = keyframes(db, train_samples)?;
    progress(&format!(
        "pretraining the LiDAR encoder on {} frames",
        train.len()
    ));
    let (vm, enc, loss_curve) = pretrain(&train, cfg, progress)?;
    drop(train);
    let heldout = keyframes(db, heldout_samples)?;
    let (heldout_ap, heldout_map, heldout_ate_m) = detection_ap(&enc, &heldout)?;
    let report = EncoderReport {
        config: cfg.clone(),
        key,
        train_frames: train_samples.len(),
        loss_curve,
        heldout_ap,
        heldout_map,
        heldout_ate_m,
        heldout_frames: heldout.len(),
        seconds: t0.elapsed().as_secs_f64(),
    };
    std::fs::create_dir_all(out).map_err(|source| TrainError::Folder {
        path: out.to_path_buf(),
        source,
    })?;
    // The weights first: a report is only ever beside its own weights.
    let tmp = out.join(".encoder.safetensors.tmp");
    vm.save(&tmp)?;
    std::fs::rename(&tmp, &weights).map_err(|source| TrainError::Folder {
        path: weights.clone(),
        source,
    })?;
    saqa::output::write_json(&json, &report)?;
    progress(&format!(
        "LiDAR encoder: held-out AP at 2 m {:.3}, centre error of its hits {:.2} m ({})",
        report.heldout_map,
        report.heldout_ate_m,
        report
            .heldout_ap
            .iter()
            .map(|(k, v)| format!("{k} {v:.3}"))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    Ok((enc, report))
}
