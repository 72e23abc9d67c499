//! Multi-head attention (none ships with candle-nn): the self-attention with
//! memory tokens and a mask, and the gated dual cross-attention.

use candle_core::{D, Result, Tensor};
use candle_nn::{Linear, Module, VarBuilder, linear};

/// `[B, N, d]` -> `[B, H, N, d / H]`.
fn split_heads(x: &Tensor, heads: usize) -> Result<Tensor> {
    let (b, n, d) = x.dims3()?;
    x.reshape((b, n, heads, d / heads))?
        .transpose(1, 2)?
        .contiguous()
}

/// `[B, H, N, dh]` -> `[B, N, H * dh]`.
pub fn merge_heads(x: &Tensor) -> Result<Tensor> {
    let (b, h, n, dh) = x.dims4()?;
    x.transpose(1, 2)?.contiguous()?.reshape((b, n, h * dh))
}

/// Scaled dot-product attention per head with the composed softmax (it has a backward pass).
/// `q`: `[B, H, Nq, dh]`, `k`, `v`: `[B, H, Nk, dh]`, `mask`: additive `[Nq, Nk]`.
fn attend(q: &Tensor, k: &Tensor, v: &Tensor, mask: Option<&Tensor>) -> Result<Tensor> {
    let dh = q.dim(D::Minus1)? as f64;
    let mut scores = (q.matmul(&k.transpose(2, 3)?.contiguous()?)? / dh.sqrt())?;
    if let Some(m) = mask {
        scores = scores.broadcast_add(m)?;
    }
    candle_nn::ops::softmax(&scores, D::Minus1)?.matmul(v)
}

/// The q, k, v and o projections of one attention layer.
#[derive(Debug, Clone)]
struct Projections {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
}

impl Projections {
    fn new(d: usize, vb: &VarBuilder) -> Result<Self> {
        Ok(Projections {
            q: linear(d, d, vb.pp("q"))?,
            k: linear(d, d, vb.pp("k"))?,
            v: linear(d, d, vb.pp("v"))?,
            o: linear(d, d, vb.pp("o"))?,
        })
    }
}

/// Multi-head self-attention: queries L, keys and values [L; M].
#[derive(Debug, Clone)]
pub struct SelfAttention {
    p: Projections,
    heads: usize,
}

impl SelfAttention {
    /// Width `d`, `heads` heads, weights under `vb`.
    pub fn new(d: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Ok(SelfAttention {
            p: Projections::new(d, &vb)?,
            heads,
        })
    }

    /// `x`, `x_pe`: `[B, Nq, d]`; `kv`, `kv_pe`: `[B, Nk, d]`; `mask`: additive `[Nq, Nk]`.
    pub fn forward(
        &self,
        x: &Tensor,
        x_pe: &Tensor,
        kv: &Tensor,
        kv_pe: &Tensor,
        mask: Option<&Tensor>,
    ) -> Result<Tensor> {
        let q = split_heads(&self.p.q.forward(&(x + x_pe)?)?, self.heads)?;
        let k = split_heads(&self.p.k.forward(&(kv + kv_pe)?)?, self.heads)?;
        let v = split_heads(&self.p.v.forward(kv)?, self.heads)?;
        self.p.o.forward(&merge_heads(&attend(&q, &k, &v, mask)?)?)
    }
}

/// Per-head `S_I V_I + tanh(g) S_P V_P` with separate softmaxes.
/// `q`: `[B, H, Nq, dh]`; image and point keys/values `[B, H, N, dh]`; `gate`: `[H]`.
pub fn separate_softmax_heads(
    q: &Tensor,
    k_i: &Tensor,
    v_i: &Tensor,
    points: Option<(&Tensor, &Tensor)>,
    gate: &Tensor,
) -> Result<Tensor> {
    let image = attend(q, k_i, v_i, None)?;
    let Some((k_p, v_p)) = points else {
        return Ok(image);
    };
    let point = attend(q, k_p, v_p, None)?;
    let h = gate.dim(0)?;
    // One gate (`[1]`) scales every head alike.
    let g = gate.tanh()?.reshape((1, h, 1, 1))?;
    image + point.broadcast_mul(&g)?
}

/// How the point branch of the cross-attention is scaled: the paper's
/// per-head gate, and the two ablations of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GateMode {
    /// One zero-initialised learned gate per head (the paper's).
    #[default]
    PerHead,
    /// One zero-initialised learned gate shared by all heads.
    Single,
    /// No gate: the points are added at full strength (`tanh(g) = 1`, not learned).
    Open,
}

/// The constant gate logit of [`GateMode::Open`]: `tanh` of it is exactly 1 in f32 and f64.
const OPEN_GATE: f64 = 40.0;

/// The gated dual cross-attention: shared projections over image and point
/// features, one zero-initialised gate per head.
#[derive(Debug, Clone)]
pub struct GatedCrossAttention {
    p: Projections,
    /// `[H]` (`[1]` for [`GateMode::Single`]), zero at initialisation; a
    /// constant (not a variable) for [`GateMode::Open`].
    pub gate: Tensor,
    heads: usize,
}

impl GatedCrossAttention {
    /// With one gate per head.
    pub fn new(d: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Self::with_gate(d, heads, GateMode::PerHead, vb)
    }

    /// Width `d`, `heads` heads, the gate of `mode`, weights under `vb`.
    pub fn with_gate(d: usize, heads: usize, mode: GateMode, vb: VarBuilder) -> Result<Self> {
        let gate = match mode {
            GateMode::PerHead => vb.get_with_hints(heads, "gate", candle_nn::Init::Const(0.0))?,
            GateMode::Single => vb.get_with_hints(1, "gate", candle_nn::Init::Const(0.0))?,
            GateMode::Open => Tensor::full(OPEN_GATE, heads, vb.device())?.to_dtype(vb.dtype())?,
        };
        Ok(GatedCrossAttention {
            p: Projections::new(d, &vb)?,
            gate,
            heads,
        })
    }

    /// The per-head outputs before the heads are merged: `[B, H, Nq, dh]`.
    /// `points`: point features and their positional embedding, `[B, Np, d]`.
    pub fn heads(
        &self,
        x: &Tensor,
        x_pe: &Tensor,
        image: (&Tensor, &Tensor),
        points: Option<(&Tensor, &Tensor)>,
    ) -> Result<Tensor> {
        let q = split_heads(&self.p.q.forward(&(x + x_pe)?)?, self.heads)?;
        let k_i = split_heads(&self.p.k.forward(&(image.0 + image.1)?)?, self.heads)?;
        let v_i = split_heads(&self.p.v.forward(image.0)?, self.heads)?;
        let pts = match points {
            Some((f, pe)) => Some((
                split_heads(&self.p.k.forward(&(f + pe)?)?, self.heads)?,
                split_heads(&self.p.v.forward(f)?, self.heads)?,
            )),
            None => None,
        };
        separate_softmax_heads(
            &q,
            &k_i,
            &v_i,
            pts.as_ref().map(|(k, v)| (k, v)),
            &self.gate,
        )
    }

    /// `O = W_o(merge(S_I V_I + tanh(g) S_P V_P))`: `[B, Nq, d]`.
    pub fn forward(
        &self,
        x: &Tensor,
        x_pe: &Tensor,
        image: (&Tensor, &Tensor),
        points: Option<(&Tensor, &Tensor)>,
    ) -> Result<Tensor> {
        self.p
            .o
            .forward(&merge_heads(&self.heads(x, x_pe, image, points)?)?)
    }
}
