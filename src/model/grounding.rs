//! The grounding model `saqa train` trains: the SP-02 question (a camera and
//! a 2D box) answered directly with a 3D box. The layers are here; the
//! inputs it is fed (the image feature map, the point tokens), its loss and
//! its training are the `saqa train` application's (`crates/saqa-cli/src/train/`).
//!
//! - **Prompt queries.** Each prompt gives [`DEPTHS_M`].len() queries whose
//!   reference points lie on the camera ray through the box centre at those
//!   depths ([`ray_reference_points`], so every one projects to the box
//!   centre). Their content is an MLP of the prompt's [`PROMPT_FEATS`] plus a
//!   learned embedding per depth. They enter the Gradual Fusion Q-Former as
//!   its externally given ("propagated") queries, unchanged block for block.
//! - **Image keys.** [`IMAGE_FEATS`] numbers per cell of the [`WINDOW`]
//!   around the prompt's box in its camera's [`GRID`], projected by a learned
//!   linear layer; keys carry the PETR frustum embedding.
//! - **Point keys.** [`POINTS_PER_PROMPT`] tokens of the LiDAR encoder
//!   ([`super::lidar`]): [`POINT_FEATS`] numbers each, projected by a learned
//!   linear layer; keys carry the 3D embedding of each token's box centre.
//! - **Heads.** Per query: a score (is the object at my depth?), the class,
//!   the centre (relative to the query's reference point), the size and the
//!   yaw as (sin 2y, cos 2y) (a box's footprint is the same turned half a
//!   turn, and nothing in the images or sweep tells front from back). The
//!   answer is the best-scored query's box.
//! - **Pointer.** With points, each query also reads a box from its point
//!   tokens (an attention of its own over them averaging their boxes) and
//!   its box moves towards that one by a zero-initialised gate.
//! - **Fusion.** The points reach the queries through the Q-Former's own
//!   gated cross-attention ([`Fusion::Gated`]), or through a second Q-Former
//!   of their own whose tokens are added, projected, to the image
//!   Q-Former's ([`Fusion::TwoQFormers`]).

use candle_core::{D, Result as CResult, Tensor};
use candle_nn::{Linear, Module, VarBuilder, linear};
use nalgebra::{Point3, Vector3};

use super::lidar::{BEV_FEATS, HEAT_CHANNELS};
use super::{Detections, GateMode, QFormer, QFormerConfig, QFormerInputs};
use crate::scene::{CameraView, DetectionClass};

/// Depths (along the camera's optical axis, metres) of a prompt's queries.
pub const DEPTHS_M: [f64; 8] = [4.0, 7.0, 11.0, 16.0, 22.0, 30.0, 40.0, 54.0];
/// The image feature grid of every camera.
pub const GRID: (usize, usize) = (32, 18);
/// The cells of the grid a prompt attends to, around its box centre.
pub const WINDOW: (usize, usize) = (12, 8);
/// Features per image grid cell: its six statistics (mean colour, contrast,
/// mean gradients) and four of the coarser cell around it.
pub const IMAGE_FEATS: usize = 10;
/// Features of a prompt: its box (corners, log size), colour and contrast
/// inside it, and its camera one-hot.
pub const PROMPT_FEATS: usize = 16;
/// Point tokens of each prompt: the LiDAR encoder's cells whose box centre
/// falls in the prompt's box, best first.
pub const POINTS_PER_PROMPT: usize = 32;
/// Features per point token: the encoder's features and class scores at the
/// cell, then its box (centre x, y in tens of metres, z in metres / 2, log
/// size, sin 2y, cos 2y), the centre's depth from the prompt's camera (tens
/// of metres), its place in the prompt's box (in box sizes) and the IoU of
/// the box's image with the prompt's box.
pub const POINT_FEATS: usize = BEV_FEATS + HEAT_CHANNELS + 12;

/// The ego-frame points at [`DEPTHS_M`] on the ray through the centre of
/// `box_2d` (`[x1, y1, x2, y2]` pixels).
pub fn ray_reference_points(cam: &CameraView, box_2d: [f64; 4]) -> Vec<[f64; 3]> {
    let (u, v) = ((box_2d[0] + box_2d[2]) / 2.0, (box_2d[1] + box_2d[3]) / 2.0);
    let k_inv = cam
        .pinhole
        .intrinsic
        .try_inverse()
        .unwrap_or_else(nalgebra::Matrix3::identity);
    let ray = k_inv * Vector3::new(u, v, 1.0);
    let ego_from_camera = cam.camera_from_ego.inverse();
    DEPTHS_M
        .iter()
        .map(|z| {
            let p = ego_from_camera * Point3::from(ray * (z / ray.z));
            [p.x, p.y, p.z]
        })
        .collect()
}

/// One frame's model inputs for a batch of prompts: `image` `[B, cells,
/// IMAGE_FEATS]`, `frustum` `[B, cells, depth_bins * 3]`, `prompt` `[B,
/// PROMPT_FEATS]`, `refs` `[B, K, 3]` normalised, `points` `[B, P,
/// POINT_FEATS]`, `xyz` `[B, P, 3]` normalised and `point_boxes` `[B, P, 8]`
/// (each token's box: normalised centre, size in metres, sin 2y, cos 2y).
pub struct GroundingInputs {
    image: Tensor,
    frustum: Tensor,
    prompt: Tensor,
    refs: Tensor,
    points: Tensor,
    xyz: Tensor,
    point_boxes: Tensor,
}

impl GroundingInputs {
    /// The inputs of the given tensors, in the order above.
    pub fn new([image, frustum, prompt, refs, points, xyz, point_boxes]: [Tensor; 7]) -> Self {
        GroundingInputs {
            image,
            frustum,
            prompt,
            refs,
            points,
            xyz,
            point_boxes,
        }
    }

    /// The tensors, in [`GroundingInputs::new`]'s order.
    pub fn tensors(&self) -> [&Tensor; 7] {
        [
            &self.image,
            &self.frustum,
            &self.prompt,
            &self.refs,
            &self.points,
            &self.xyz,
            &self.point_boxes,
        ]
    }

    /// Prompts in the batch.
    pub fn len(&self) -> usize {
        self.prompt.dims().first().copied().unwrap_or(0)
    }

    /// Whether the batch has no prompt.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Per prompt and query: `[B, K]` scores, `[B, K, 10]` class logits,
/// `[B, K, 3]` normalised centres, `[B, K, 3]` sizes, `[B, K, 2]` (sin 2y, cos 2y).
pub struct GroundingOutputs {
    /// Which query holds the object (logits).
    pub scores: Tensor,
    /// Class logits per query.
    pub class_logits: Tensor,
    /// Box centres, normalised.
    pub centers: Tensor,
    /// Box sizes, metres (l, w, h).
    pub sizes: Tensor,
    /// (sin 2 yaw, cos 2 yaw).
    pub yaw2: Tensor,
    /// With points: the box the pointer reads from the point tokens
    /// (normalised centres, sizes, (sin 2y, cos 2y)), before its gate.
    pub pointer: Option<[Tensor; 3]>,
    /// With points through the pointer's gate: what the answer blends.
    pub blend: Option<PointerBlend>,
}

/// The two sides of a gated answer: the heads' own box moves towards the
/// pointer's read by `gate`.
pub struct PointerBlend {
    /// The heads' own box (normalised centres, sizes, (sin 2y, cos 2y)).
    pub heads: [Tensor; 3],
    /// The pointer's gate, `tanh(g)`, shape `[1]`.
    pub gate: Tensor,
}

/// How the model's LiDAR points reach its queries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fusion {
    /// Through the Gradual Fusion Q-Former's own gated cross-attention.
    Gated(GateMode),
    /// Through a second Q-Former (`qformer_points`) that attends to the
    /// points only (its keys the point features, each key's frustum its
    /// position repeated per depth bin), run on the same prompt queries.
    /// Each query's token from it is projected (`point_tokens`) and added to
    /// that query's token from the image Q-Former before the heads. Without
    /// points the model is the image Q-Former alone.
    TwoQFormers,
}

impl Fusion {
    /// Whether the pointer's box reaches the answer through a gate (the
    /// Q-Former's gated rows but the open one); else the answer is the
    /// pointer's read.
    pub fn has_pointer_gate(self) -> bool {
        !matches!(self, Fusion::Gated(GateMode::Open) | Fusion::TwoQFormers)
    }
}

/// The model: feature projections, the prompt MLP, the depth embeddings,
/// the Gradual Fusion Q-Former and a score head (and for
/// [`Fusion::TwoQFormers`] the points' Q-Former and its token projection).
pub struct GroundingNet {
    img: Linear,
    pts: Linear,
    prompt1: Linear,
    prompt2: Linear,
    depth_embed: Tensor,
    score: Linear,
    /// The Gradual Fusion Q-Former.
    pub qf: QFormer,
    points_qf: Option<(QFormer, Linear)>,
    pointer: Pointer,
}

/// The box read from the point tokens: each query's attention over its
/// prompt's tokens (one head, its own projections) averages their boxes
/// (normalised centre, log size, (sin 2y, cos 2y)), and the query's box moves
/// towards that average by `tanh(g)`, `g` zero-initialised (so at injection
/// the answers are the image-only ones, bitwise), or all the way for the
/// ungated rows.
struct Pointer {
    query: Linear,
    key: Linear,
    gate: Option<Tensor>,
}

/// The Q-Former configuration of the grounding model.
pub fn config() -> QFormerConfig {
    QFormerConfig {
        d_model: 48,
        n_heads: 4,
        n_layers: 2,
        n_carrier: 1,
        n_instance: 1,
        n_propagated: DEPTHS_M.len(),
        n_memory: 0,
        ffn_dim: 96,
        n_classes: DetectionClass::ALL.len(),
        llm_dim: 8,
        pe_freqs: 4,
        depth_bins: 4,
    }
}

impl GroundingNet {
    /// The model with Q-Former `cfg` gated by `gate`, weights under `vb`.
    pub fn new(cfg: QFormerConfig, gate: GateMode, vb: VarBuilder) -> CResult<Self> {
        Self::with_fusion(cfg, Fusion::Gated(gate), vb)
    }

    /// The model with Q-Former `cfg` whose points reach it by `fusion`.
    pub fn with_fusion(cfg: QFormerConfig, fusion: Fusion, vb: VarBuilder) -> CResult<Self> {
        let d = cfg.d_model;
        let gate = match fusion {
            Fusion::Gated(gate) => gate,
            // The image Q-Former never gets points: its gates stay shut.
            Fusion::TwoQFormers => GateMode::PerHead,
        };
        let points_qf = match fusion {
            Fusion::Gated(_) => None,
            Fusion::TwoQFormers => Some((
                QFormer::with_gate(cfg, GateMode::PerHead, vb.pp("qformer_points"))?,
                linear(d, d, vb.pp("point_tokens"))?,
            )),
        };
        let pointer = Pointer {
            query: linear(d, d, vb.pp("pointer.query"))?,
            key: linear(POINT_FEATS, d, vb.pp("pointer.key"))?,
            gate: if fusion.has_pointer_gate() {
                Some(vb.get_with_hints(1, "pointer.gate", candle_nn::Init::Const(0.0))?)
            } else {
                None
            },
        };
        Ok(GroundingNet {
            pointer,
            points_qf,
            img: linear(IMAGE_FEATS, d, vb.pp("image_proj"))?,
            pts: linear(POINT_FEATS, d, vb.pp("point_proj"))?,
            prompt1: linear(PROMPT_FEATS, d, vb.pp("prompt1"))?,
            prompt2: linear(d, d, vb.pp("prompt2"))?,
            depth_embed: vb.get_with_hints(
                (DEPTHS_M.len(), d),
                "depth_embed",
                candle_nn::Init::Randn {
                    mean: 0.0,
                    stdev: 0.02,
                },
            )?,
            score: linear(d, 1, vb.pp("score"))?,
            qf: QFormer::with_gate(cfg, gate, vb.pp("qformer"))?,
        })
    }

    /// `tanh(g)` of the pointer's gate (`None` for the ungated rows, whose
    /// answer is the pointer's read).
    pub fn pointer_gate(&self) -> CResult<Option<f32>> {
        self.pointer
            .gate
            .as_ref()
            .map(|g| {
                g.tanh()?
                    .to_dtype(candle_core::DType::F32)?
                    .to_vec1::<f32>()
                    .map(|v| v[0])
            })
            .transpose()
    }

    /// Answer every prompt of `f`, with the frustum's LiDAR points when `with_points`.
    pub fn forward(&self, f: &GroundingInputs, with_points: bool) -> CResult<GroundingOutputs> {
        let k = DEPTHS_M.len();
        let b = f.len();
        let image = self.img.forward(&f.image)?;
        let points = self.pts.forward(&f.points)?;
        let content = self
            .prompt2
            .forward(&self.prompt1.forward(&f.prompt)?.relu()?)?
            .unsqueeze(1)?
            .broadcast_add(&self.depth_embed.unsqueeze(0)?)?
            .contiguous()?;
        let gated = self.points_qf.is_none();
        let out = self.qf.forward(&QFormerInputs {
            image_feats: &image,
            image_frustum: &f.frustum,
            points: (with_points && gated).then_some((&points, &f.xyz)),
            memory: None,
            propagated: Some((&content, &f.refs)),
        })?;
        let n = self.qf.cfg.n_instance;
        let (instances, det) = match &self.points_qf {
            Some((qf, proj)) if with_points => {
                let bins = self.qf.cfg.depth_bins;
                let frustum = Tensor::cat(&vec![&f.xyz; bins], 2)?;
                let from_points = qf.forward(&QFormerInputs {
                    image_feats: &points,
                    image_frustum: &frustum,
                    points: None,
                    memory: None,
                    propagated: Some((&content, &f.refs)),
                })?;
                let fused = (&out.instances + proj.forward(&from_points.instances)?)?;
                let det = self.qf.heads(&fused, &out.reference_points)?;
                (fused, det)
            }
            _ => (
                out.instances.clone(),
                Detections {
                    class_logits: out.class_logits,
                    centers: out.centers,
                    sizes: out.sizes,
                    yaw_sin_cos: out.yaw_sin_cos,
                },
            ),
        };
        let tokens = instances.narrow(1, n, k)?;
        let scores = self.score.forward(&tokens)?.reshape((b, k))?;
        let (mut centers, mut sizes, mut yaw2) = (
            det.centers.narrow(1, n, k)?,
            det.sizes.narrow(1, n, k)?,
            det.yaw_sin_cos.narrow(1, n, k)?,
        );
        let (mut pointer, mut blend) = (None, None);
        if with_points {
            let d = self.qf.cfg.d_model as f64;
            let q = self.pointer.query.forward(&tokens)?;
            let keys = self.pointer.key.forward(&f.points)?;
            let w = candle_nn::ops::softmax(
                &(q.matmul(&keys.transpose(1, 2)?.contiguous()?)? / d.sqrt())?,
                D::Minus1,
            )?; // [B, K, P]
            let boxes = &f.point_boxes;
            let pc = w.matmul(&boxes.narrow(2, 0, 3)?.contiguous()?)?;
            let ps = w
                .matmul(&boxes.narrow(2, 3, 3)?.log()?.contiguous()?)?
                .exp()?;
            let py = w.matmul(&boxes.narrow(2, 6, 2)?.contiguous()?)?;
            let toward = |own: &Tensor, read: &Tensor| -> CResult<Tensor> {
                match &self.pointer.gate {
                    Some(g) => own + (read - own)?.broadcast_mul(&g.tanh()?)?,
                    None => Ok(read.clone()),
                }
            };
            let (c, s, y) = (
                toward(&centers, &pc)?,
                toward(&sizes, &ps)?,
                toward(&yaw2, &py)?,
            );
            if let Some(g) = &self.pointer.gate {
                blend = Some(PointerBlend {
                    heads: [centers, sizes, yaw2],
                    gate: g.tanh()?,
                });
            }
            (centers, sizes, yaw2) = (c, s, y);
            pointer = Some([pc, ps, py]);
        }
        Ok(GroundingOutputs {
            scores,
            class_logits: det.class_logits.narrow(1, n, k)?,
            centers,
            sizes,
            yaw2,
            pointer,
            blend,
        })
    }
}
