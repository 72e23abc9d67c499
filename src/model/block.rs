//! One post-norm Gradual Fusion Q-Former block.

use candle_core::{Result, Tensor};
use candle_nn::{Linear, Module, VarBuilder, linear};

use super::attention::{GateMode, GatedCrossAttention, SelfAttention};
use super::norm::LayerNorm;

/// One Q-Former layer: self-attention over the queries (and memory), gated
/// cross-attention to the image and points, and a feed-forward network, each
/// with a residual and a layer norm.
#[derive(Debug, Clone)]
pub struct GatedFusionBlock {
    /// Self-attention over the queries and memory tokens.
    pub self_attn: SelfAttention,
    /// Cross-attention to the image, plus the gated LiDAR branch.
    pub cross_attn: GatedCrossAttention,
    ffn1: Linear,
    ffn2: Linear,
    norm1: LayerNorm,
    norm2: LayerNorm,
    norm3: LayerNorm,
}

/// What a block attends to besides its queries.
pub struct BlockContext<'a> {
    /// Memory tokens and their positional embedding, `[B, Nm, d]`.
    pub memory: Option<(&'a Tensor, &'a Tensor)>,
    /// Additive self-attention mask `[Nq, Nq + Nm]`.
    pub mask: Option<&'a Tensor>,
    /// Image features and key positional embedding, `[B, Ni, d]`.
    pub image: (&'a Tensor, &'a Tensor),
    /// Point features and key positional embedding, `[B, Np, d]`; `None` for image only.
    pub points: Option<(&'a Tensor, &'a Tensor)>,
}

impl GatedFusionBlock {
    /// A block with one gate per head.
    pub fn new(d: usize, heads: usize, ffn_dim: usize, vb: VarBuilder) -> Result<Self> {
        Self::with_gate(d, heads, ffn_dim, GateMode::PerHead, vb)
    }

    /// A block of width `d`, `heads` heads, a feed-forward of `ffn_dim`, gated by `gate`.
    pub fn with_gate(
        d: usize,
        heads: usize,
        ffn_dim: usize,
        gate: GateMode,
        vb: VarBuilder,
    ) -> Result<Self> {
        Ok(GatedFusionBlock {
            self_attn: SelfAttention::new(d, heads, vb.pp("self_attn"))?,
            cross_attn: GatedCrossAttention::with_gate(d, heads, gate, vb.pp("cross_attn"))?,
            ffn1: linear(d, ffn_dim, vb.pp("ffn1"))?,
            ffn2: linear(ffn_dim, d, vb.pp("ffn2"))?,
            norm1: LayerNorm::new(d, vb.pp("norm1"))?,
            norm2: LayerNorm::new(d, vb.pp("norm2"))?,
            norm3: LayerNorm::new(d, vb.pp("norm3"))?,
        })
    }

    /// `l`, `l_pe`: queries and their positional embedding, `[B, Nq, d]` -> `[B, Nq, d]`.
    pub fn forward(&self, l: &Tensor, l_pe: &Tensor, ctx: &BlockContext) -> Result<Tensor> {
        let (kv, kv_pe) = match ctx.memory {
            Some((m, m_pe)) => (Tensor::cat(&[l, m], 1)?, Tensor::cat(&[l_pe, m_pe], 1)?),
            None => (l.clone(), l_pe.clone()),
        };
        let x = self
            .norm1
            .forward(&(l + self.self_attn.forward(l, l_pe, &kv, &kv_pe, ctx.mask)?)?)?;
        let x = self
            .norm2
            .forward(&(&x + self.cross_attn.forward(&x, l_pe, ctx.image, ctx.points)?)?)?;
        let ffn = self.ffn2.forward(&self.ffn1.forward(&x)?.relu()?)?;
        self.norm3.forward(&(&x + ffn)?)
    }
}
