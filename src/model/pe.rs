//! 3D positional embeddings: a sine encoding of normalised 3D points through
//! an MLP, for the queries' reference points, the memory tokens and the
//! lidar points; and the PETR-style frustum of each image feature cell
//! (points at several depths back-projected into the ego frame), whose
//! flattened coordinates an MLP turns into the image key embedding.

use candle_core::{D, Result, Tensor};
use candle_nn::{Linear, Module, VarBuilder, linear};
use nalgebra::{Isometry3, Matrix3, Point3};

/// The ego-frame box positions are normalised into: x, y in +-61.2 m, z in -10..10 m.
pub const PC_RANGE: [f64; 6] = [-61.2, -61.2, -10.0, 61.2, 61.2, 10.0];

/// Normalise an ego-frame point into [0, 1]^3 over [`PC_RANGE`].
pub fn normalise(p: [f64; 3]) -> [f32; 3] {
    std::array::from_fn(|k| ((p[k] - PC_RANGE[k]) / (PC_RANGE[k + 3] - PC_RANGE[k])) as f32)
}

/// The ego-frame point of a normalised one (the inverse of [`normalise`]).
pub fn denormalise(n: [f32; 3]) -> [f64; 3] {
    std::array::from_fn(|k| PC_RANGE[k] + f64::from(n[k]) * (PC_RANGE[k + 3] - PC_RANGE[k]))
}

/// `[.., 3]` in [0, 1] -> `[.., 3 * 2 * freqs]`: per coordinate sin and cos at
/// `2 pi x / 10000^(i / freqs)`, i < freqs (PETR's `pos2posemb3d`, grouped by function).
pub fn sine_encode(points: &Tensor, freqs: usize) -> Result<Tensor> {
    let inv: Vec<f32> = (0..freqs)
        .map(|i| (std::f64::consts::TAU / 10000f64.powf(i as f64 / freqs as f64)) as f32)
        .collect();
    let inv = Tensor::new(inv.as_slice(), points.device())?.to_dtype(points.dtype())?;
    let x = points.unsqueeze(D::Minus1)?.broadcast_mul(&inv)?; // [.., 3, F]
    let enc = Tensor::cat(&[x.sin()?, x.cos()?], D::Minus1)?; // [.., 3, 2F]
    let dims = enc.dims().to_vec();
    let lead: Vec<usize> = dims[..dims.len() - 2].to_vec();
    let mut shape = lead;
    shape.push(3 * 2 * freqs);
    enc.reshape(shape)
}

/// Sine encoding -> Linear -> ReLU -> Linear.
#[derive(Debug, Clone)]
pub struct PositionEmbedding {
    l1: Linear,
    l2: Linear,
    freqs: usize,
}

impl PositionEmbedding {
    /// `freqs` sine frequencies per coordinate, projected to width `d`.
    pub fn new(freqs: usize, d: usize, vb: VarBuilder) -> Result<Self> {
        Ok(PositionEmbedding {
            l1: linear(6 * freqs, d, vb.pp("l1"))?,
            l2: linear(d, d, vb.pp("l2"))?,
            freqs,
        })
    }

    /// Normalised points `[.., 3]` -> `[.., d]`.
    pub fn forward(&self, points: &Tensor) -> Result<Tensor> {
        self.l2
            .forward(&self.l1.forward(&sine_encode(points, self.freqs)?)?.relu()?)
    }
}

/// The frustum of each cell of a `feat_w x feat_h` feature map of an image of
/// `width x height` pixels: `depth_bins` points per cell at depths spaced
/// linearly over 1..60 m, back-projected with the inverse intrinsic and moved
/// by `ego_from_camera`, normalised. Row-major cells; `[cells][depth_bins * 3]`.
pub fn frustum_points(
    intrinsic: &Matrix3<f64>,
    ego_from_camera: &Isometry3<f64>,
    (width, height): (u32, u32),
    (feat_w, feat_h): (usize, usize),
    depth_bins: usize,
) -> Vec<Vec<f32>> {
    let k_inv = intrinsic.try_inverse().unwrap_or_else(Matrix3::identity);
    let mut out = Vec::with_capacity(feat_w * feat_h);
    for row in 0..feat_h {
        for col in 0..feat_w {
            let u = (col as f64 + 0.5) * f64::from(width) / feat_w as f64;
            let v = (row as f64 + 0.5) * f64::from(height) / feat_h as f64;
            let ray = k_inv * nalgebra::Vector3::new(u, v, 1.0);
            let mut cell = Vec::with_capacity(depth_bins * 3);
            for b in 0..depth_bins {
                let depth = 1.0 + 59.0 * (b as f64 + 0.5) / depth_bins as f64;
                let p = ego_from_camera * Point3::from(ray * depth);
                cell.extend(normalise([p.x, p.y, p.z]));
            }
            out.push(cell);
        }
    }
    out
}
