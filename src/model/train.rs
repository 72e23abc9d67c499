//! `saqa train`: the training demo. The CPU-demo Q-Former learns to detect the
//! example world's objects from the loader's items (image features from the
//! camera images, point features from the LiDAR sweep, instance queries
//! supervised with every observable object's ego-frame box), twice from one
//! seed: image only, and image pre-trained then LiDAR injected through the
//! zero-initialised gates. Its boxes are then written as SP-02 answers for the
//! held-out grounding benchmark (`DIR/<run>.grounding.jsonl`, a predictions
//! file `saqa eval grounding` reads) and scored by that evaluator.
//!
//! Deliberately small so it runs on 2 CPU cores: no image backbone (each
//! camera is pooled to a 22 x 8 grid of colour and gradient cells, projected by
//! a learned linear layer), 512 lidar points a frame, a static greedy matching
//! of GT objects to the nearest instance reference points, and no memory bank
//! (the frames are trained independently).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use candle_core::{D, DType, Device, Result as CResult, Tensor};
use candle_nn::{Linear, Module, Optimizer, VarBuilder, VarMap, linear};
use serde::Serialize;

use super::pe::{PC_RANGE, frustum_points, normalise};
use super::{QFormer, QFormerConfig, QFormerInputs};
use crate::bench::grounding::{GroundingRecord, frame_records};
use crate::eval::grounding::RangeScore;
use crate::loader::{Item, LoaderConfig, SaQaDataset};
use crate::nuscenes::{NuScenes, SceneOptions};
use crate::scene::DetectionClass;
use crate::tasks::{TaskConfig, TaskId, Templates};

const GRID_W: usize = 22;
const GRID_H: usize = 8;
const IMAGE_FEATS: usize = 11;
const POINTS: usize = 512;
const BACKGROUND: u32 = 10;

#[derive(Debug, Clone)]
pub struct TrainConfig {
    pub seed: u64,
    pub epochs: usize,
    pub lr: f64,
    pub out: PathBuf,
}

/// Per-frame model inputs, computed once.
struct Frame {
    image: Tensor,
    frustum: Tensor,
    points: Tensor,
    xyz: Tensor,
    objects: Vec<crate::tasks::ObjectTarget>,
}

struct DemoModel {
    img: Linear,
    pts: Linear,
    qf: QFormer,
}

impl DemoModel {
    fn new(cfg: QFormerConfig, vb: VarBuilder) -> CResult<Self> {
        Ok(DemoModel {
            img: linear(IMAGE_FEATS, cfg.d_model, vb.pp("image_proj"))?,
            pts: linear(4, cfg.d_model, vb.pp("point_proj"))?,
            qf: QFormer::new(cfg, vb.pp("qformer"))?,
        })
    }

    fn forward(&self, f: &Frame, with_points: bool) -> CResult<super::QFormerOutputs> {
        let image = self.img.forward(&f.image)?;
        let points = self.pts.forward(&f.points)?;
        self.qf.forward(&QFormerInputs {
            image_feats: &image,
            image_frustum: &f.frustum,
            points: with_points.then_some((&points, &f.xyz)),
            memory: None,
            propagated: None,
        })
    }
}

fn frame_of(item: &Item, depth_bins: usize) -> CResult<Frame> {
    let dev = Device::Cpu;
    let mut image = Vec::new();
    let mut frustum = Vec::new();
    for (ci, cam) in item.images.iter().enumerate() {
        let small = image::imageops::resize(
            &cam.rgb,
            GRID_W as u32,
            GRID_H as u32,
            image::imageops::FilterType::Triangle,
        );
        let lum = |x: u32, y: u32| {
            let p = small
                .get_pixel(x.min(GRID_W as u32 - 1), y.min(GRID_H as u32 - 1))
                .0;
            (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32) / 255.0
        };
        for y in 0..GRID_H as u32 {
            for x in 0..GRID_W as u32 {
                let p = small.get_pixel(x, y).0;
                image.extend([
                    p[0] as f32 / 255.0,
                    p[1] as f32 / 255.0,
                    p[2] as f32 / 255.0,
                ]);
                image.extend([
                    lum(x + 1, y) - lum(x.saturating_sub(1), y),
                    lum(x, y + 1) - lum(x, y.saturating_sub(1)),
                ]);
                image.extend((0..6).map(|k| if k == ci { 1.0 } else { 0.0 }));
            }
        }
        let ego_from_camera = cam.camera_from_ego.inverse();
        for cell in frustum_points(
            &cam.intrinsic,
            &ego_from_camera,
            (cam.rgb.width(), cam.rgb.height()),
            (GRID_W, GRID_H),
            depth_bins,
        ) {
            frustum.extend(cell);
        }
    }
    let ni = item.images.len() * GRID_W * GRID_H;
    let inside: Vec<&crate::scene::LidarPoint> = item
        .points
        .iter()
        .flatten()
        .filter(|p| {
            (0..3).all(|k| {
                f64::from(p.xyz_in_ego[k]) > PC_RANGE[k]
                    && f64::from(p.xyz_in_ego[k]) < PC_RANGE[k + 3]
            })
        })
        .collect();
    let (mut feats, mut xyz) = (
        Vec::with_capacity(POINTS * 4),
        Vec::with_capacity(POINTS * 3),
    );
    for i in 0..POINTS {
        // A fixed stride over the sweep (repeating when it has fewer points).
        let p = if inside.is_empty() {
            None
        } else {
            Some(inside[i * inside.len() / POINTS % inside.len()])
        };
        let (n, intensity) = p.map_or(([0.5f32; 3], 0.0), |p| {
            (
                normalise([
                    f64::from(p.xyz_in_ego[0]),
                    f64::from(p.xyz_in_ego[1]),
                    f64::from(p.xyz_in_ego[2]),
                ]),
                p.intensity / 255.0,
            )
        });
        feats.extend([n[0], n[1], n[2], intensity]);
        xyz.extend(n);
    }
    Ok(Frame {
        image: Tensor::from_vec(image, (1, ni, IMAGE_FEATS), &dev)?,
        frustum: Tensor::from_vec(frustum, (1, ni, depth_bins * 3), &dev)?,
        points: Tensor::from_vec(feats, (1, POINTS, 4), &dev)?,
        xyz: Tensor::from_vec(xyz, (1, POINTS, 3), &dev)?,
        objects: item.objects.clone(),
    })
}

/// Overwrite every parameter from a seeded generator (candle's CPU RNG cannot
/// be seeded): linear weights uniform in +-1/sqrt(fan_in), biases 0, norms 1/0,
/// gates 0, queries N(0, 0.02), reference points uniform in logit space.
fn reinit(vm: &VarMap, seed: u64) -> CResult<()> {
    let data = vm
        .data()
        .lock()
        .map_err(|_| candle_core::Error::Msg("poisoned var map".into()))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let dims = var.dims().to_vec();
        let n: usize = dims.iter().product();
        let mut x = crate::seed::hash64(&[&seed.to_string(), name]) | 1;
        let mut uniform = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let values: Vec<f32> =
            if name.ends_with("gate") || name.ends_with(".bias") && !name.contains("norm") {
                vec![0.0; n]
            } else if name.contains("norm") {
                vec![if name.ends_with("weight") { 1.0 } else { 0.0 }; n]
            } else if name.ends_with("instance_ref") {
                (0..n).map(|_| (2.0 * uniform()) as f32).collect()
            } else if name.ends_with("carrier") || name.ends_with("instance") {
                (0..n)
                    .map(|_| (0.02 * 1.7320508 * uniform()) as f32)
                    .collect()
            } else {
                let fan_in = *dims.last().unwrap_or(&1) as f64;
                (0..n).map(|_| (uniform() / fan_in.sqrt()) as f32).collect()
            };
        var.set(&Tensor::from_vec(values, dims, &Device::Cpu)?)?;
    }
    Ok(())
}

/// Greedy matching of GT objects to instance queries by BEV distance of the reference points.
fn assign(refs: &[Vec<f32>], objects: &[crate::tasks::ObjectTarget]) -> Vec<(usize, usize)> {
    let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
    for (oi, o) in objects.iter().enumerate() {
        let n = normalise(o.center);
        for (qi, r) in refs.iter().enumerate() {
            pairs.push(((r[0] - n[0]).powi(2) + (r[1] - n[1]).powi(2), qi, oi));
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let (mut used_q, mut used_o) = (vec![false; refs.len()], vec![false; objects.len()]);
    let mut out = Vec::new();
    for (_, q, o) in pairs {
        if !used_q[q] && !used_o[o] {
            used_q[q] = true;
            used_o[o] = true;
            out.push((q, o));
        }
    }
    out
}

fn loss_of(model: &DemoModel, f: &Frame, with_points: bool) -> CResult<Tensor> {
    let out = model.forward(f, with_points)?;
    let nq = out.class_logits.dim(1)?;
    let refs: Vec<Vec<f32>> = out.reference_points.squeeze(0)?.to_vec2()?;
    let objects: Vec<_> = f
        .objects
        .iter()
        .filter(|o| (0..3).all(|k| o.center[k] > PC_RANGE[k] && o.center[k] < PC_RANGE[k + 3]))
        .cloned()
        .collect();
    let matches = assign(&refs, &objects);
    let mut cls = vec![BACKGROUND; nq];
    for (q, o) in &matches {
        cls[*q] = DetectionClass::ALL
            .iter()
            .position(|c| *c == objects[*o].class)
            .unwrap_or(0) as u32;
    }
    let logits = out.class_logits.squeeze(0)?;
    let mut loss =
        candle_nn::loss::cross_entropy(&logits, &Tensor::new(cls.as_slice(), &Device::Cpu)?)?;
    if !matches.is_empty() {
        let idx = Tensor::new(
            matches
                .iter()
                .map(|m| m.0 as u32)
                .collect::<Vec<_>>()
                .as_slice(),
            &Device::Cpu,
        )?;
        let pick = |t: &Tensor| t.squeeze(0)?.contiguous()?.index_select(&idx, 0);
        let mut c = Vec::new();
        let mut s = Vec::new();
        let mut y = Vec::new();
        for (_, o) in &matches {
            let o = &objects[*o];
            c.extend(normalise(o.center));
            s.extend(o.size_lwh.map(|v| v.max(0.05).ln() as f32));
            let yaw = o.yaw_deg.to_radians();
            y.extend([yaw.sin() as f32, yaw.cos() as f32]);
        }
        let m = matches.len();
        let c = Tensor::from_vec(c, (m, 3), &Device::Cpu)?;
        let s = Tensor::from_vec(s, (m, 3), &Device::Cpu)?;
        let y = Tensor::from_vec(y, (m, 2), &Device::Cpu)?;
        let l_center = (pick(&out.centers)? - c)?.abs()?.mean_all()?;
        let l_size = (pick(&out.sizes)?.log()? - s)?.abs()?.mean_all()?;
        let l_yaw = (pick(&out.yaw_sin_cos)? - y)?.abs()?.mean_all()?;
        loss = (loss + (l_center * 10.0)? + l_size + (l_yaw * 0.5)?)?;
    }
    Ok(loss)
}

/// The bundled templates, which wrote the held-out benchmark's sentences.
fn bundled_templates() -> CResult<&'static Templates> {
    static TEMPLATES: std::sync::OnceLock<Templates> = std::sync::OnceLock::new();
    if let Some(t) = TEMPLATES.get() {
        return Ok(t);
    }
    let t = Templates::bundled().map_err(|e| candle_core::Error::Msg(e.to_string()))?;
    Ok(TEMPLATES.get_or_init(|| t))
}

/// The model's answer for a grounding record: the most confident non-background
/// prediction whose centre projects into the record's 2D box (else the one
/// projecting nearest its centre), written as the SP-02 sentence.
fn answer(
    model: &DemoModel,
    f: &Frame,
    with_points: bool,
    rec: &GroundingRecord,
    camera: &crate::scene::CameraView,
) -> CResult<String> {
    let out = model.forward(f, with_points)?;
    let probs =
        candle_nn::ops::softmax(&out.class_logits.squeeze(0)?, D::Minus1)?.to_vec2::<f32>()?;
    let centers: Vec<Vec<f32>> = out.centers.squeeze(0)?.to_vec2()?;
    let sizes: Vec<Vec<f32>> = out.sizes.squeeze(0)?.to_vec2()?;
    let yaw: Vec<Vec<f32>> = out.yaw_sin_cos.squeeze(0)?.to_vec2()?;
    let [x1, y1, x2, y2] = rec.box_2d;
    let (cx, cy) = ((x1 + x2) / 2.0, (y1 + y2) / 2.0);
    let mut best: Option<(bool, f64, usize)> = None;
    for q in 0..centers.len() {
        let ego: [f64; 3] = std::array::from_fn(|k| {
            PC_RANGE[k] + f64::from(centers[q][k]) * (PC_RANGE[k + 3] - PC_RANGE[k])
        });
        let Some(px) = camera.project(&nalgebra::Point3::from(ego)) else {
            continue;
        };
        let inside = px[0] >= x1 && px[0] <= x2 && px[1] >= y1 && px[1] <= y2;
        let score = probs[q][..10].iter().cloned().fold(0.0f32, f32::max) as f64;
        let key = if inside {
            score
        } else {
            -((px[0] - cx).hypot(px[1] - cy))
        };
        if best.is_none_or(|(bi, bk, _)| (inside, key) > (bi, bk)) {
            best = Some((inside, key, q));
        }
    }
    let Some((_, _, q)) = best else {
        return Ok("I cannot find the object.".into());
    };
    let ego: [f64; 3] = std::array::from_fn(|k| {
        PC_RANGE[k] + f64::from(centers[q][k]) * (PC_RANGE[k + 3] - PC_RANGE[k])
    });
    let class = (0..10)
        .max_by(|a, b| probs[q][*a].total_cmp(&probs[q][*b]))
        .map_or(DetectionClass::Car, |i| DetectionClass::ALL[i]);
    let yaw_deg = f64::from(yaw[q][0])
        .atan2(f64::from(yaw[q][1]))
        .to_degrees();
    let size = |k: usize| f64::from(sizes[q][k]);
    Ok(crate::tasks::sp02_answer(
        bundled_templates()?,
        &rec.camera,
        class,
        ego,
        [size(0), size(1), size(2)],
        yaw_deg,
    ))
}

#[derive(Debug, Serialize)]
pub struct RunReport {
    pub heldout_miou: f64,
    pub heldout_ranges: BTreeMap<String, RangeScore>,
    pub heldout_records: usize,
    /// Mean training loss per epoch.
    pub loss_curve: Vec<f64>,
    /// Per epoch, per layer, per head `tanh(g)`.
    pub gates: Vec<Vec<Vec<f32>>>,
    /// Epoch from which the LiDAR points were fed (None: never).
    pub lidar_from_epoch: Option<usize>,
}

#[derive(Debug, Serialize)]
pub struct TrainReport {
    pub seed: u64,
    pub epochs: usize,
    pub train_scenes: Vec<String>,
    pub heldout_scenes: Vec<String>,
    pub train_frames: usize,
    pub image_only: RunReport,
    pub lidar_injected: RunReport,
    pub seconds: f64,
}

fn run(
    cfg: QFormerConfig,
    train: &[Frame],
    heldout: &[(Frame, Vec<(GroundingRecord, crate::scene::CameraView)>)],
    tc: &TrainConfig,
    lidar_from: Option<usize>,
    weights: &Path,
    progress: &dyn Fn(&str),
) -> CResult<RunReport> {
    let vm = VarMap::new();
    let model = DemoModel::new(cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))?;
    reinit(&vm, tc.seed)?;
    let mut opt = candle_nn::AdamW::new(
        vm.all_vars_sorted(),
        candle_nn::ParamsAdamW {
            lr: tc.lr,
            weight_decay: 1e-4,
            ..Default::default()
        },
    )?;
    let mut curve = Vec::new();
    let mut gates = Vec::new();
    for epoch in 0..tc.epochs {
        let with_points = lidar_from.is_some_and(|e| epoch >= e);
        let mut total = 0.0;
        // A seeded order per epoch.
        let mut order: Vec<usize> = (0..train.len()).collect();
        rand::seq::SliceRandom::shuffle(
            order.as_mut_slice(),
            &mut <rand_pcg::Pcg64 as rand::SeedableRng>::seed_from_u64(crate::seed::hash64(&[
                &tc.seed.to_string(),
                &epoch.to_string(),
            ])),
        );
        for i in order {
            let loss = loss_of(&model, &train[i], with_points)?;
            total += f64::from(loss.to_scalar::<f32>()?);
            opt.backward_step(&loss)?;
        }
        curve.push(total / train.len() as f64);
        gates.push(model.qf.gates()?);
        progress(&format!(
            "epoch {epoch}: loss {:.4}{}",
            curve[epoch],
            if with_points { " (with LiDAR)" } else { "" }
        ));
    }
    // The held-out answers, as a predictions file for the grounding evaluator.
    let with_points = lidar_from.is_some();
    let msg = |e: &dyn std::fmt::Display| candle_core::Error::Msg(e.to_string());
    let preds_path = weights.with_extension("grounding.jsonl");
    let mut lines = String::new();
    let mut values = Vec::new();
    for (frame, recs) in heldout {
        for (rec, cam) in recs {
            let mut v = serde_json::to_value(rec).map_err(|e| msg(&e))?;
            v["prediction"] = answer(&model, frame, with_points, rec, cam)?.into();
            lines.push_str(&v.to_string());
            lines.push('\n');
            values.push(v);
        }
    }
    // Written for others to check; evaluated from memory, as the file would be.
    crate::output::write_atomic(&preds_path, lines.as_bytes()).map_err(|e| msg(&e))?;
    let preds =
        crate::eval::input::JsonLines::from_values(&preds_path.display().to_string(), values)
            .map_err(|e| msg(&e))?;
    let report = crate::eval::grounding::evaluate_lines(&preds, None);
    vm.save(weights)?;
    Ok(RunReport {
        heldout_miou: report.miou,
        heldout_ranges: report.ranges,
        heldout_records: report.n,
        loss_curve: curve,
        gates,
        lidar_from_epoch: lidar_from,
    })
}

trait SortedVars {
    fn all_vars_sorted(&self) -> Vec<candle_core::Var>;
}

impl SortedVars for VarMap {
    /// Vars in name order, so the optimizer's updates run in a fixed order.
    fn all_vars_sorted(&self) -> Vec<candle_core::Var> {
        let data = self.data().lock().map(|d| {
            let mut v: Vec<(String, candle_core::Var)> =
                d.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
            v.sort_by(|a, b| a.0.cmp(&b.0));
            v.into_iter().map(|(_, v)| v).collect()
        });
        data.unwrap_or_default()
    }
}

/// Train both runs on `train_scenes`, score on `heldout_scenes`, write `out/`.
pub fn train(
    db: NuScenes,
    openlane: Option<crate::openlane::SubsetIndex>,
    train_scenes: &[String],
    heldout_scenes: &[String],
    tc: &TrainConfig,
    progress: &dyn Fn(&str),
) -> anyhow::Result<TrainReport> {
    let t0 = std::time::Instant::now();
    let mut cfg = QFormerConfig::demo();
    cfg.n_classes = 11; // the 10 classes and background
    cfg.n_propagated = 0;
    cfg.n_memory = 0;
    let templates = Templates::bundled()?;
    // Heldout grounding records (before the database moves into the loader).
    let heldout_samples = crate::source::split_samples(&db, heldout_scenes, (0, 1)).samples;
    let mut heldout_recs = Vec::new();
    for t in &heldout_samples {
        let scene = db.build_scene(t, SceneOptions::default())?;
        let recs: Vec<(GroundingRecord, crate::scene::CameraView)> =
            frame_records(&scene, tc.seed, &templates, &TaskConfig::default())
                .into_iter()
                .filter_map(|r| {
                    scene
                        .cameras
                        .iter()
                        .find(|c| c.channel.name() == r.camera)
                        .cloned()
                        .map(|c| (r, c))
                })
                .collect();
        heldout_recs.push(recs);
    }
    let loader_cfg = LoaderConfig {
        seed: tc.seed,
        tasks: vec![TaskId::Sp02],
        prefetch: 8,
        load_points: true,
        ..LoaderConfig::default()
    };
    let all: Vec<String> = train_scenes.iter().chain(heldout_scenes).cloned().collect();
    let db_heldout = Arc::new(SaQaDataset::new(
        Arc::new(db),
        openlane.map(Arc::new),
        Arc::new(templates),
        &all,
        loader_cfg,
    ));
    // One pass of the loader gives every frame (SP-02 items carry the original images).
    let mut frames: BTreeMap<String, Frame> = BTreeMap::new();
    for item in db_heldout.epoch(0) {
        let item = item?;
        frames.insert(item.sample_token.clone(), frame_of(&item, cfg.depth_bins)?);
    }
    let heldout: Vec<(Frame, Vec<_>)> = heldout_samples
        .iter()
        .zip(heldout_recs)
        .filter_map(|(t, recs)| frames.remove(t).map(|f| (f, recs)))
        .collect();
    let train: Vec<Frame> = frames.into_values().collect();
    std::fs::create_dir_all(&tc.out)?;
    progress(&format!(
        "{} training frames, {} held-out frames",
        train.len(),
        heldout.len()
    ));
    progress("run 1: image only");
    let image_only = run(
        cfg,
        &train,
        &heldout,
        tc,
        None,
        &tc.out.join("image_only.safetensors"),
        progress,
    )?;
    progress("run 2: image pre-trained, LiDAR injected through the gates");
    let lidar_injected = run(
        cfg,
        &train,
        &heldout,
        tc,
        Some(tc.epochs / 2),
        &tc.out.join("lidar_injected.safetensors"),
        progress,
    )?;
    let report = TrainReport {
        seed: tc.seed,
        epochs: tc.epochs,
        train_scenes: train_scenes.to_vec(),
        heldout_scenes: heldout_scenes.to_vec(),
        train_frames: train.len(),
        image_only,
        lidar_injected,
        seconds: t0.elapsed().as_secs_f64(),
    };
    let mut bytes = serde_json::to_vec_pretty(&report)?;
    bytes.push(b'\n');
    crate::output::write_atomic(&tc.out.join("report.json"), &bytes)?;
    Ok(report)
}
