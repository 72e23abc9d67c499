//! The whole Q-Former: learnable carrier and instance queries, the blocks,
//! a detection head on the instance tokens and a projection of the carrier
//! tokens to the language model's width.

use candle_core::{DType, Device, Result, Tensor};
use candle_nn::{Linear, Module, VarBuilder, linear};

use super::attention::GateMode;
use super::block::{BlockContext, GatedFusionBlock};
use super::config::QFormerConfig;
use super::pe::PositionEmbedding;

/// Additive mask value: exp underflows to exactly 0.
const MASKED: f64 = -1e9;

/// What the model looks at. `B` is the batch.
pub struct QFormerInputs<'a> {
    /// Image features `[B, Ni, d]` and each cell's frustum coordinates `[B, Ni, depth_bins * 3]`.
    pub image_feats: &'a Tensor,
    /// Each image cell's frustum coordinates (see above).
    pub image_frustum: &'a Tensor,
    /// Point features `[B, Np, d]` and normalised positions `[B, Np, 3]`; `None` runs image only.
    pub points: Option<(&'a Tensor, &'a Tensor)>,
    /// Memory tokens `[B, Nm, d]` and normalised reference points `[B, Nm, 3]`.
    pub memory: Option<(&'a Tensor, &'a Tensor)>,
    /// Queries propagated from the memory bank, `[B, Npq, d]` and `[B, Npq, 3]`.
    pub propagated: Option<(&'a Tensor, &'a Tensor)>,
}

/// What the Q-Former gives. `B` is the batch.
pub struct QFormerOutputs {
    /// Instance (and propagated) tokens, `[B, Ni + Npq, d]`.
    pub instances: Tensor,
    /// Carrier tokens, `[B, Nc, d]`.
    pub carrier: Tensor,
    /// Carrier tokens projected for the language model, `[B, Nc, llm_dim]`.
    pub llm_tokens: Tensor,
    /// `[B, Ni + Npq, n_classes]`.
    pub class_logits: Tensor,
    /// Normalised box centres `[B, Ni + Npq, 3]`.
    pub centers: Tensor,
    /// Box sizes (metres, l w h) `[B, Ni + Npq, 3]`.
    pub sizes: Tensor,
    /// (sin, cos) of the yaw, `[B, Ni + Npq, 2]`.
    pub yaw_sin_cos: Tensor,
    /// The reference point of each instance query, normalised, `[B, Ni + Npq, 3]`.
    pub reference_points: Tensor,
}

/// The detection heads' outputs for `N` instance tokens. `B` is the batch.
pub struct Detections {
    /// `[B, N, n_classes]`.
    pub class_logits: Tensor,
    /// Normalised box centres `[B, N, 3]`.
    pub centers: Tensor,
    /// Box sizes (metres, l w h) `[B, N, 3]`.
    pub sizes: Tensor,
    /// (sin, cos) of the yaw, `[B, N, 2]`.
    pub yaw_sin_cos: Tensor,
}

fn sigmoid(x: &Tensor) -> Result<Tensor> {
    (x.neg()?.exp()? + 1.0)?.recip()
}

/// The Gradual Fusion Q-Former: carrier and instance queries through gated
/// fusion blocks, with class, box and language-model heads.
pub struct QFormer {
    /// Its sizes.
    pub cfg: QFormerConfig,
    carrier: Tensor,
    instance: Tensor,
    /// Logits of the learnable reference points, `[Ni, 3]`.
    instance_ref: Tensor,
    query_pe: PositionEmbedding,
    point_pe: PositionEmbedding,
    image_pe1: Linear,
    image_pe2: Linear,
    /// The layers, first to last.
    pub blocks: Vec<GatedFusionBlock>,
    cls: Linear,
    boxes: Linear,
    carrier_proj: Linear,
}

impl QFormer {
    /// A Q-Former of `cfg` with one gate per head.
    pub fn new(cfg: QFormerConfig, vb: VarBuilder) -> Result<Self> {
        Self::with_gate(cfg, GateMode::PerHead, vb)
    }

    /// The Q-Former with its cross-attention gates of `gate`'s kind.
    pub fn with_gate(cfg: QFormerConfig, gate: GateMode, vb: VarBuilder) -> Result<Self> {
        cfg.check().map_err(candle_core::Error::msg)?;
        let d = cfg.d_model;
        let init = candle_nn::Init::Randn {
            mean: 0.0,
            stdev: 0.02,
        };
        Ok(QFormer {
            carrier: vb.get_with_hints((cfg.n_carrier, d), "carrier", init)?,
            instance: vb.get_with_hints((cfg.n_instance, d), "instance", init)?,
            instance_ref: vb.get_with_hints(
                (cfg.n_instance, 3),
                "instance_ref",
                candle_nn::Init::Uniform { lo: -2.0, up: 2.0 },
            )?,
            query_pe: PositionEmbedding::new(cfg.pe_freqs, d, vb.pp("query_pe"))?,
            point_pe: PositionEmbedding::new(cfg.pe_freqs, d, vb.pp("point_pe"))?,
            image_pe1: linear(cfg.depth_bins * 3, d, vb.pp("image_pe1"))?,
            image_pe2: linear(d, d, vb.pp("image_pe2"))?,
            blocks: (0..cfg.n_layers)
                .map(|i| {
                    GatedFusionBlock::with_gate(
                        d,
                        cfg.n_heads,
                        cfg.ffn_dim,
                        gate,
                        vb.pp(format!("block{i}")),
                    )
                })
                .collect::<Result<_>>()?,
            cls: linear(d, cfg.n_classes, vb.pp("cls"))?,
            boxes: linear(d, 8, vb.pp("boxes"))?,
            carrier_proj: linear(d, cfg.llm_dim, vb.pp("carrier_proj"))?,
            cfg,
        })
    }

    /// The self-attention mask `[Nq, Nq + Nm]`: instance and propagated
    /// queries (rows from `n_carrier` on) cannot see carrier tokens.
    pub fn mask(
        n_carrier: usize,
        n_queries: usize,
        n_memory: usize,
        dtype: DType,
        device: &Device,
    ) -> Result<Tensor> {
        let nk = n_queries + n_memory;
        let mut m = vec![0f32; n_queries * nk];
        for r in n_carrier..n_queries {
            for c in 0..n_carrier {
                m[r * nk + c] = MASKED as f32;
            }
        }
        Tensor::from_vec(m, (n_queries, nk), device)?.to_dtype(dtype)
    }

    /// Run every block on `x`.
    pub fn forward(&self, x: &QFormerInputs) -> Result<QFormerOutputs> {
        let (b, _, d) = x.image_feats.dims3()?;
        let (dtype, dev) = (x.image_feats.dtype(), x.image_feats.device());
        let nc = self.cfg.n_carrier;
        let carrier = self
            .carrier
            .unsqueeze(0)?
            .broadcast_as((b, nc, d))?
            .contiguous()?;
        let mut queries = vec![
            carrier,
            self.instance
                .unsqueeze(0)?
                .broadcast_as((b, self.cfg.n_instance, d))?
                .contiguous()?,
        ];
        let inst_ref = sigmoid(&self.instance_ref)?
            .unsqueeze(0)?
            .broadcast_as((b, self.cfg.n_instance, 3))?
            .contiguous()?;
        let mut refs = vec![inst_ref];
        if let Some((q, r)) = x.propagated {
            queries.push(q.clone());
            refs.push(r.clone());
        }
        let l = Tensor::cat(&queries, 1)?;
        let refs = Tensor::cat(&refs, 1)?;
        let l_pe = Tensor::cat(
            &[
                Tensor::zeros((b, nc, d), dtype, dev)?,
                self.query_pe.forward(&refs)?,
            ],
            1,
        )?;
        let memory = match x.memory {
            Some((m, r)) => Some((m.clone(), self.query_pe.forward(r)?)),
            None => None,
        };
        let nq = l.dim(1)?;
        let nm = memory.as_ref().map_or(Ok(0), |(m, _)| m.dim(1))?;
        let mask = Self::mask(nc, nq, nm, dtype, dev)?;
        let image_pe = self
            .image_pe2
            .forward(&self.image_pe1.forward(x.image_frustum)?.relu()?)?;
        let point_pe = match x.points {
            Some((_, xyz)) => Some(self.point_pe.forward(xyz)?),
            None => None,
        };
        let ctx = BlockContext {
            memory: memory.as_ref().map(|(m, pe)| (m, pe)),
            mask: Some(&mask),
            image: (x.image_feats, &image_pe),
            points: match (x.points, &point_pe) {
                (Some((f, _)), Some(pe)) => Some((f, pe)),
                _ => None,
            },
        };
        let mut h = l;
        for block in &self.blocks {
            h = block.forward(&h, &l_pe, &ctx)?;
        }
        let carrier = h.narrow(1, 0, nc)?;
        let instances = h.narrow(1, nc, nq - nc)?;
        let det = self.heads(&instances, &refs)?;
        Ok(QFormerOutputs {
            llm_tokens: self.carrier_proj.forward(&carrier)?,
            class_logits: det.class_logits,
            centers: det.centers,
            sizes: det.sizes,
            yaw_sin_cos: det.yaw_sin_cos,
            reference_points: refs,
            instances,
            carrier,
        })
    }

    /// The class and box heads on instance tokens `[B, N, d]` whose
    /// normalised reference points are `refs` `[B, N, 3]` (the centre is an
    /// offset from the reference point in logit space).
    pub fn heads(&self, instances: &Tensor, refs: &Tensor) -> Result<Detections> {
        let raw = self.boxes.forward(instances)?;
        let logit_ref = (refs.clamp(1e-4, 1.0 - 1e-4)?.log()?
            - (refs.affine(-1.0, 1.0)?.clamp(1e-4, 1.0)?).log()?)?;
        Ok(Detections {
            class_logits: self.cls.forward(instances)?,
            centers: sigmoid(&(logit_ref + raw.narrow(2, 0, 3)?)?)?,
            sizes: raw.narrow(2, 3, 3)?.clamp(-5.0, 5.0)?.exp()?,
            yaw_sin_cos: raw.narrow(2, 6, 2)?,
        })
    }

    /// The per-layer per-head `tanh(g)` (one value a layer for a single gate).
    pub fn gates(&self) -> Result<Vec<Vec<f32>>> {
        self.blocks
            .iter()
            .map(|b| {
                b.cross_attn
                    .gate
                    .tanh()?
                    .to_dtype(DType::F32)?
                    .to_vec1::<f32>()
            })
            .collect()
    }
}
