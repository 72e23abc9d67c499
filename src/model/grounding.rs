//! The grounding model of `saqa train`: the SP-02 question (a camera and a
//! 2D box) answered directly with a 3D box.
//!
//! - **Prompt queries.** Each prompt gives [`DEPTHS_M`].len() queries whose
//!   reference points lie on the camera ray through the box centre at those
//!   depths (so every one projects to the box centre). Their content is an
//!   MLP of the prompt (the box, normalised, its log size, the mean colour
//!   and contrast inside it, the camera) plus a learned embedding per depth.
//!   They enter the Gradual Fusion Q-Former as its externally given
//!   ("propagated") queries, unchanged block for block.
//! - **Image features.** A fixed multi-scale feature map of the prompt's
//!   camera: on a 32 x 18 grid, each cell's mean colour, luminance contrast
//!   and mean horizontal and vertical gradient, and the mean colour and
//!   contrast of the 16 x 9 cell around it (10 numbers), projected by a
//!   learned linear layer; keys carry the PETR frustum embedding. A prompt
//!   attends to the [`WINDOW`] of cells around its box centre (moved inside
//!   the grid at its edges), which holds the box and its surroundings and
//!   costs a sixth of the whole map. Fixed
//!   rather than a CNN trained jointly: it is computed once per frame, so a
//!   training step costs only the Q-Former, which is what fits 2 CPU cores,
//!   and the world's objects are flat-shaded solids whose colour and edges
//!   such a map keeps.
//! - **Masked prompts.** With [`PromptImage::Masked`] the image path reads
//!   each prompt's camera image with the prompt's box filled grey as SP-04
//!   fills it: the window's features are computed per prompt from the filled
//!   image, and the colour inside the box is the fill's. What is left to the
//!   image path is the box's place and shape and the scene around it.
//! - **Point features.** The LIDAR_TOP points inside the prompt's box frustum
//!   (projected into the box, in front of the camera): the
//!   [`POINTS_PER_PROMPT`] nearest the box centre in box sizes (the object
//!   fills the middle of its box; repeated when fewer), each its ego position
//!   (x and y in tens of metres, z in metres / 2), intensity, depth (tens of
//!   metres), position in the box (in box sizes) and offset from the box's
//!   central ray (metres) (8 numbers), projected by a learned linear layer;
//!   keys carry the 3D point embedding of the normalised position.
//!   A box with no return gets copies of one empty point at the far end of
//!   its ray.
//! - **Heads.** Per query: a score (is the object at my depth?), the class,
//!   the centre (relative to the query's reference point), the size and the
//!   yaw as (sin 2y, cos 2y) (a box's footprint is the same turned half a
//!   turn, and nothing in the images or sweep tells front from back). The
//!   answer is the best-scored query's box.
//! - **Fusion.** The points reach the queries through the Q-Former's own
//!   gated cross-attention ([`Fusion::Gated`]), or through a second Q-Former
//!   of their own whose tokens are added, projected, to the image
//!   Q-Former's ([`Fusion::TwoQFormers`]).
//!
//! The loss: cross-entropy of the scores against the depth bin nearest the
//! object's depth, and on that bin's query the class cross-entropy and L1 on
//! the centre (metres / 2), log size and yaw.

use std::collections::BTreeMap;

use candle_core::{D, DType, Device, Result as CResult, Tensor};
use candle_nn::{Linear, Module, VarBuilder, linear};
use image::RgbImage;
use nalgebra::{Point3, Vector3};

use super::pe::{PC_RANGE, denormalise, frustum_points, normalise};
use super::{Detections, GateMode, QFormer, QFormerConfig, QFormerInputs};
use crate::bench::grounding::GroundingTarget;
use crate::geometry::Rect;
use crate::render::{MASK_RGB, PixelRect, pixel_rect};
use crate::scene::{CameraChannel, CameraView, DetectionClass, Keyframe};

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
/// LiDAR points sampled in each prompt's box frustum.
pub const POINTS_PER_PROMPT: usize = 32;
/// Features per LiDAR point: ego position, intensity, depth, offset from the
/// box centre in box sizes, offset from the box's central ray in metres.
pub const POINT_FEATS: usize = 8;

/// The pixels a prompt's image path reads: the camera image, with the
/// prompt's box filled [`MASK_RGB`] when it is masked.
struct Pixels<'a> {
    rgb: &'a RgbImage,
    mask: Option<PixelRect>,
}

impl Pixels<'_> {
    fn get(&self, x: usize, y: usize) -> [u8; 3] {
        let (x, y) = (x as u32, y as u32);
        match self.mask {
            Some(m) if x >= m.x0 && x < m.x1 && y >= m.y0 && y < m.y1 => MASK_RGB,
            _ => self.rgb.get_pixel(x, y).0,
        }
    }

    fn lum(&self, x: usize, y: usize) -> f32 {
        let p = self.get(x, y);
        (0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2])) / 255.0
    }
}

/// Mean colour (3), luminance contrast, mean |dx|, |dy| of cell `(gx, gy)`
/// of a `gw x gh` grid.
fn cell_stat(
    px: &Pixels,
    (gw, gh): (usize, usize),
    (gx, gy): (usize, usize),
    with_gradients: bool,
) -> [f32; 6] {
    let (w, h) = (px.rgb.width() as usize, px.rgb.height() as usize);
    let (y0, y1) = (gy * h / gh, ((gy + 1) * h / gh).max(gy * h / gh + 1).min(h));
    let (x0, x1) = (gx * w / gw, ((gx + 1) * w / gw).max(gx * w / gw + 1).min(w));
    let (mut s, mut l, mut l2, mut dx, mut dy) = ([0f32; 3], 0f32, 0f32, 0f32, 0f32);
    for y in y0..y1 {
        for x in x0..x1 {
            let p = px.get(x, y);
            for k in 0..3 {
                s[k] += f32::from(p[k]) / 255.0;
            }
            let v = px.lum(x, y);
            l += v;
            l2 += v * v;
            if with_gradients {
                dx += (px.lum((x + 1).min(w - 1), y) - px.lum(x.saturating_sub(1), y)).abs();
                dy += (px.lum(x, (y + 1).min(h - 1)) - px.lum(x, y.saturating_sub(1))).abs();
            }
        }
    }
    let n = ((y1 - y0) * (x1 - x0)) as f32;
    let mean = l / n;
    [
        s[0] / n,
        s[1] / n,
        s[2] / n,
        (l2 / n - mean * mean).max(0.0).sqrt(),
        dx / n,
        dy / n,
    ]
}

/// The [`IMAGE_FEATS`] of a grid cell: its statistics `f` and four of the
/// coarser cell `c` around it.
fn cell_features(f: [f32; 6], c: [f32; 6]) -> [f32; IMAGE_FEATS] {
    [f[0], f[1], f[2], f[3], f[4], f[5], c[0], c[1], c[2], c[3]]
}

/// The features of the [`WINDOW`] cells from `(c0, r0)` on, row-major, of a
/// prompt whose box is filled `mask` (only these cells are computed).
fn window_features(rgb: &RgbImage, mask: PixelRect, (c0, r0): (usize, usize)) -> Vec<f32> {
    let (gw, gh) = GRID;
    let px = Pixels {
        rgb,
        mask: Some(mask),
    };
    let mut coarse = BTreeMap::new();
    let mut feats = Vec::with_capacity(WINDOW.0 * WINDOW.1 * IMAGE_FEATS);
    for gy in r0..r0 + WINDOW.1 {
        for gx in c0..c0 + WINDOW.0 {
            let c = *coarse
                .entry((gx / 2, gy / 2))
                .or_insert_with(|| cell_stat(&px, (gw / 2, gh / 2), (gx / 2, gy / 2), false));
            feats.extend(cell_features(cell_stat(&px, GRID, (gx, gy), true), c));
        }
    }
    feats
}

/// A camera's fixed feature map: `[cells][IMAGE_FEATS]` flattened, and its
/// frustum `[cells][depth_bins * 3]` flattened.
pub fn camera_features(
    rgb: &RgbImage,
    cam: &CameraView,
    depth_bins: usize,
) -> (Vec<f32>, Vec<f32>) {
    let (gw, gh) = GRID;
    let px = Pixels { rgb, mask: None };
    let coarse: Vec<[f32; 6]> = (0..gh / 2)
        .flat_map(|gy| (0..gw / 2).map(move |gx| (gx, gy)))
        .map(|cell| cell_stat(&px, (gw / 2, gh / 2), cell, false))
        .collect();
    let mut feats = Vec::with_capacity(gw * gh * IMAGE_FEATS);
    for gy in 0..gh {
        for gx in 0..gw {
            let c = coarse[(gy / 2) * (gw / 2) + gx / 2];
            feats.extend(cell_features(cell_stat(&px, GRID, (gx, gy), true), c));
        }
    }
    let ego_from_camera = cam.camera_from_ego.inverse();
    let frustum = frustum_points(
        &cam.pinhole.intrinsic,
        &ego_from_camera,
        (rgb.width(), rgb.height()),
        (gw, gh),
        depth_bins,
    )
    .concat();
    (feats, frustum)
}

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

/// What the model is told of the object it must find.
#[derive(Debug, Clone)]
pub struct Prompt {
    /// Index of the camera in the frame's camera list.
    pub camera: usize,
    /// Its 2D box `[x1, y1, x2, y2]` in that camera's pixels.
    pub box_2d: [f64; 4],
}

/// The truth of a training prompt.
#[derive(Debug, Clone, Copy)]
pub struct Truth {
    /// The object's class.
    pub class: DetectionClass,
    /// Box centre in the ego frame, metres.
    pub center: [f64; 3],
    /// Length, width, height, metres.
    pub size_lwh: [f64; 3],
    /// Heading in the ego frame, radians counter-clockwise from +x.
    pub yaw_rad: f64,
    /// Depth of the centre along the prompt camera's optical axis.
    pub depth_m: f64,
}

/// The first cell (column, row) of the window around pixel `(u, v)` of an
/// image `w x h`, moved inside the grid.
pub fn window_origin(u: f64, v: f64, w: f64, h: f64) -> (usize, usize) {
    let (gw, gh) = GRID;
    let (ww, wh) = WINDOW;
    let cx = ((u / w * gw as f64).floor().max(0.0) as usize).min(gw - 1);
    let cy = ((v / h * gh as f64).floor().max(0.0) as usize).min(gh - 1);
    (
        cx.saturating_sub(ww / 2).min(gw - ww),
        cy.saturating_sub(wh / 2).min(gh - wh),
    )
}

/// One frame's model inputs for a batch of prompts (all of them at once).
pub struct FrameBatch {
    /// `[B, window cells, IMAGE_FEATS]` and `[B, window cells, depth_bins * 3]`.
    image: Tensor,
    frustum: Tensor,
    /// `[B, PROMPT_FEATS]`, `[B, K, 3]` normalised, `[B, P, POINT_FEATS]`, `[B, P, 3]` normalised.
    prompt: Tensor,
    refs: Tensor,
    points: Tensor,
    xyz: Tensor,
    /// The prompts, one per batch row.
    pub prompts: Vec<Prompt>,
    /// Their truths (empty for held-out frames).
    pub truths: Vec<Truth>,
}

impl FrameBatch {
    /// A batch of the given tensors (`image` `[B, cells, IMAGE_FEATS]`, `frustum`
    /// `[B, cells, depth_bins * 3]`, `prompt` `[B, PROMPT_FEATS]`, `refs` `[B, K, 3]`,
    /// `points` `[B, P, POINT_FEATS]`, `xyz` `[B, P, 3]`) and B prompts without truths:
    /// for checking another implementation of the model on fixed inputs.
    pub fn from_tensors(
        [image, frustum, prompt, refs, points, xyz]: [Tensor; 6],
        prompts: Vec<Prompt>,
    ) -> FrameBatch {
        FrameBatch {
            image,
            frustum,
            prompt,
            refs,
            points,
            xyz,
            prompts,
            truths: Vec::new(),
        }
    }

    /// The batch's tensors, in [`FrameBatch::from_tensors`]' order.
    pub fn tensors(&self) -> [&Tensor; 6] {
        [
            &self.image,
            &self.frustum,
            &self.prompt,
            &self.refs,
            &self.points,
            &self.xyz,
        ]
    }

    /// Prompts in the batch.
    pub fn len(&self) -> usize {
        self.prompts.len()
    }

    /// Whether the batch has no prompt.
    pub fn is_empty(&self) -> bool {
        self.prompts.is_empty()
    }
}

/// What the image path sees of a prompt's object.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PromptImage {
    /// The camera image as it is: the box tells where, the pixels what.
    #[default]
    Plain,
    /// The prompt's box filled [`MASK_RGB`] as SP-04 fills it (the pixels
    /// [`pixel_rect`] covers), so the object's appearance is hidden from the
    /// image path (the window features and the colour inside the box); its
    /// class, size and heading must come from the box's place and shape and
    /// from the LiDAR points.
    Masked,
}

/// A sweep point as a camera sees it: pixel (u, v), depth, ego position, intensity.
type SeenPoint = (f64, f64, f64, Point3<f64>, f32);

/// The frame's inputs for `prompts` (with `truths`, empty at inference).
/// `images` are the scene's cameras' images in `scene.cameras` order; `view`
/// says whether each prompt's box is masked in what its image path reads.
pub fn frame_batch(
    scene: &Keyframe,
    images: &[RgbImage],
    prompts: Vec<Prompt>,
    truths: Vec<Truth>,
    depth_bins: usize,
    view: PromptImage,
) -> CResult<FrameBatch> {
    let dev = Device::Cpu;
    let cells = WINDOW.0 * WINDOW.1;
    let mut per_camera: Vec<Option<(Vec<f32>, Vec<f32>)>> = vec![None; scene.cameras.len()];
    // Each camera's view of the sweep, made once: the points at least 0.5 m in front of it.
    let mut sweep_in: Vec<Option<Vec<SeenPoint>>> = vec![None; scene.cameras.len()];
    let (mut image, mut frustum) = (Vec::new(), Vec::new());
    let points: &[crate::scene::LidarPoint] = scene.lidar.points.as_deref().unwrap_or(&[]);
    let (mut prompt, mut refs, mut pts, mut xyz) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for p in &prompts {
        let cam = &scene.cameras[p.camera];
        let rgb = &images[p.camera];
        let (w, h) = (f64::from(rgb.width()), f64::from(rgb.height()));
        let [x1, y1, x2, y2] = p.box_2d;
        let mask = (view == PromptImage::Masked)
            .then(|| pixel_rect(&Rect { x1, y1, x2, y2 }, rgb.width(), rgb.height()));
        let (feats, fr) =
            per_camera[p.camera].get_or_insert_with(|| camera_features(rgb, cam, depth_bins));
        let (c0, r0) = window_origin((x1 + x2) / 2.0, (y1 + y2) / 2.0, w, h);
        let fd = depth_bins * 3;
        let masked = mask.map(|m| window_features(rgb, m, (c0, r0)));
        for (i, r) in (r0..r0 + WINDOW.1).enumerate() {
            for (j, c) in (c0..c0 + WINDOW.0).enumerate() {
                let cell = r * GRID.0 + c;
                match &masked {
                    Some(m) => {
                        let k = i * WINDOW.0 + j;
                        image.extend_from_slice(&m[k * IMAGE_FEATS..(k + 1) * IMAGE_FEATS]);
                    }
                    None => image
                        .extend_from_slice(&feats[cell * IMAGE_FEATS..(cell + 1) * IMAGE_FEATS]),
                }
                frustum.extend_from_slice(&fr[cell * fd..(cell + 1) * fd]);
            }
        }
        let px = Pixels { rgb, mask };
        let (bw, bh) = ((x2 - x1).max(1.0), (y2 - y1).max(1.0));
        // Colour and contrast inside the box.
        let (mut s, mut l, mut l2, mut n) = ([0f64; 3], 0f64, 0f64, 0f64);
        let (xa, xb) = (
            x1.max(0.0) as u32,
            (x2.ceil().min(w) as u32).max(x1.max(0.0) as u32 + 1),
        );
        let (ya, yb) = (
            y1.max(0.0) as u32,
            (y2.ceil().min(h) as u32).max(y1.max(0.0) as u32 + 1),
        );
        let step = ((xb - xa).max(yb - ya) / 32).max(1);
        for y in (ya..yb.min(rgb.height())).step_by(step as usize) {
            for x in (xa..xb.min(rgb.width())).step_by(step as usize) {
                let q = px.get(x as usize, y as usize);
                let v =
                    (0.299 * f64::from(q[0]) + 0.587 * f64::from(q[1]) + 0.114 * f64::from(q[2]))
                        / 255.0;
                for k in 0..3 {
                    s[k] += f64::from(q[k]) / 255.0;
                }
                l += v;
                l2 += v * v;
                n += 1.0;
            }
        }
        let n = n.max(1.0);
        let mut f = vec![
            (x1 / w) as f32,
            (y1 / h) as f32,
            (x2 / w) as f32,
            (y2 / h) as f32,
            (bw / w).ln() as f32 / 4.0,
            (bh / h).ln() as f32 / 4.0,
            (s[0] / n) as f32,
            (s[1] / n) as f32,
            (s[2] / n) as f32,
            ((l2 / n - (l / n).powi(2)).max(0.0).sqrt()) as f32,
        ];
        f.extend((0..6).map(|k| {
            if CameraChannel::ALL.get(k) == Some(&cam.channel) {
                1.0
            } else {
                0.0
            }
        }));
        prompt.extend(f);
        let ray = ray_reference_points(cam, p.box_2d);
        for r in &ray {
            refs.extend(normalise(*r));
        }
        // The sweep's points in the box frustum.
        let (cx, cy) = ((x1 + x2) / 2.0, (y1 + y2) / 2.0);
        let fx = cam.pinhole.intrinsic[(0, 0)].max(1e-6);
        let seen = sweep_in[p.camera].get_or_insert_with(|| {
            points
                .iter()
                .filter_map(|q| {
                    let e = Point3::new(
                        f64::from(q.xyz_in_ego[0]),
                        f64::from(q.xyz_in_ego[1]),
                        f64::from(q.xyz_in_ego[2]),
                    );
                    let c = cam.camera_from_ego * e;
                    (c.z >= 0.5).then(|| {
                        let [u, v] = cam.pinhole.project(&c);
                        (u, v, c.z, e, q.intensity)
                    })
                })
                .collect()
        });
        let mut inside: Vec<([f32; POINT_FEATS], [f32; 3])> = seen
            .iter()
            .filter(|(u, v, ..)| *u >= x1 && *u <= x2 && *v >= y1 && *v <= y2)
            .map(|&(u, v, depth, e, intensity)| {
                let n = normalise([e.x, e.y, e.z]);
                (
                    [
                        (e.x / 10.0) as f32,
                        (e.y / 10.0) as f32,
                        (e.z / 2.0) as f32,
                        intensity / 255.0,
                        (depth / 10.0) as f32,
                        ((u - cx) / bw) as f32,
                        ((v - cy) / bh) as f32,
                        ((u - cx) * depth / fx) as f32,
                    ],
                    n,
                )
            })
            .collect();
        // The points nearest the box centre (in box sizes) first: the object
        // fills the middle of its box, the ground and what is behind it the edges.
        let off = |f: &[f32; POINT_FEATS]| f[5] * f[5] + f[6] * f[6];
        inside.sort_by(|a, b| off(&a.0).total_cmp(&off(&b.0)));
        for i in 0..POINTS_PER_PROMPT {
            let (f, n) = if inside.is_empty() {
                let far = normalise(ray[ray.len() - 1]);
                ([0.0; POINT_FEATS], far)
            } else {
                inside[i % inside.len()]
            };
            pts.extend(f);
            xyz.extend(n);
        }
    }
    let b = prompts.len();
    let k = DEPTHS_M.len();
    Ok(FrameBatch {
        image: Tensor::from_vec(image, (b, cells, IMAGE_FEATS), &dev)?,
        frustum: Tensor::from_vec(frustum, (b, cells, depth_bins * 3), &dev)?,
        prompt: Tensor::from_vec(prompt, (b, PROMPT_FEATS), &dev)?,
        refs: Tensor::from_vec(refs, (b, k, 3), &dev)?,
        points: Tensor::from_vec(pts, (b, POINTS_PER_PROMPT, POINT_FEATS), &dev)?,
        xyz: Tensor::from_vec(xyz, (b, POINTS_PER_PROMPT, 3), &dev)?,
        prompts,
        truths,
    })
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
        Ok(GroundingNet {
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

    /// Answer every prompt of `f`, with the frustum's LiDAR points when `with_points`.
    pub fn forward(&self, f: &FrameBatch, with_points: bool) -> CResult<GroundingOutputs> {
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
        Ok(GroundingOutputs {
            scores,
            class_logits: det.class_logits.narrow(1, n, k)?,
            centers: det.centers.narrow(1, n, k)?,
            sizes: det.sizes.narrow(1, n, k)?,
            yaw2: det.yaw_sin_cos.narrow(1, n, k)?,
        })
    }
}

/// The depth bin nearest `depth_m` (in log depth).
pub fn depth_bin(depth_m: f64) -> usize {
    let l = depth_m.max(0.1).ln();
    (0..DEPTHS_M.len())
        .min_by(|a, b| {
            (DEPTHS_M[*a].ln() - l)
                .abs()
                .total_cmp(&(DEPTHS_M[*b].ln() - l).abs())
        })
        .unwrap_or(0)
}

/// The training loss of a batch (its truths must be given).
pub fn loss(net: &GroundingNet, f: &FrameBatch, with_points: bool) -> CResult<Tensor> {
    let dev = Device::Cpu;
    let out = net.forward(f, with_points)?;
    let (b, k) = (f.len(), DEPTHS_M.len());
    let bins: Vec<u32> = f
        .truths
        .iter()
        .map(|t| depth_bin(t.depth_m) as u32)
        .collect();
    let l_score =
        candle_nn::loss::cross_entropy(&out.scores, &Tensor::new(bins.as_slice(), &dev)?)?;
    let rows: Vec<u32> = bins
        .iter()
        .enumerate()
        .map(|(i, bin)| (i * k) as u32 + bin)
        .collect();
    let rows = Tensor::new(rows.as_slice(), &dev)?;
    let pick = |t: &Tensor| -> CResult<Tensor> {
        let last = t.dim(D::Minus1)?;
        t.reshape((b * k, last))?.index_select(&rows, 0)
    };
    let classes: Vec<u32> = f
        .truths
        .iter()
        .map(|t| {
            DetectionClass::ALL
                .iter()
                .position(|c| *c == t.class)
                .unwrap_or(0) as u32
        })
        .collect();
    let l_class = candle_nn::loss::cross_entropy(
        &pick(&out.class_logits)?,
        &Tensor::new(classes.as_slice(), &dev)?,
    )?;
    let (mut c, mut s, mut y) = (Vec::new(), Vec::new(), Vec::new());
    for t in &f.truths {
        c.extend(normalise(t.center));
        s.extend(t.size_lwh.map(|v| v.max(0.05).ln() as f32));
        y.extend([
            (2.0 * t.yaw_rad).sin() as f32,
            (2.0 * t.yaw_rad).cos() as f32,
        ]);
    }
    let c = Tensor::from_vec(c, (b, 3), &dev)?;
    let s = Tensor::from_vec(s, (b, 3), &dev)?;
    let y = Tensor::from_vec(y, (b, 2), &dev)?;
    // Normalised centre units are 122.4 m (x, y) and 20 m (z); weigh them in metres / 2.
    let scale = Tensor::new(
        &[
            ((PC_RANGE[3] - PC_RANGE[0]) / 2.0) as f32,
            ((PC_RANGE[4] - PC_RANGE[1]) / 2.0) as f32,
            ((PC_RANGE[5] - PC_RANGE[2]) / 2.0) as f32,
        ],
        &dev,
    )?;
    let l_center = (pick(&out.centers)? - c)?
        .abs()?
        .broadcast_mul(&scale)?
        .mean_all()?;
    let l_size = (pick(&out.sizes)?.log()? - s)?.abs()?.mean_all()?;
    let l_yaw = (pick(&out.yaw2)? - y)?.abs()?.mean_all()?;
    let total = ((l_score + l_class)? + l_center)?;
    (total + l_size)? + (l_yaw * 0.5)?
}

/// The model's box for each prompt of the batch (the best-scored query's).
pub fn answers(
    net: &GroundingNet,
    f: &FrameBatch,
    with_points: bool,
) -> CResult<Vec<GroundingTarget>> {
    let out = net.forward(f, with_points)?;
    let scores: Vec<Vec<f32>> = out.scores.to_vec2()?;
    let logits: Vec<Vec<Vec<f32>>> = out.class_logits.to_dtype(DType::F32)?.to_vec3()?;
    let centers: Vec<Vec<Vec<f32>>> = out.centers.to_vec3()?;
    let sizes: Vec<Vec<Vec<f32>>> = out.sizes.to_vec3()?;
    let yaw2: Vec<Vec<Vec<f32>>> = out.yaw2.to_vec3()?;
    let mut answers = Vec::with_capacity(f.len());
    for i in 0..f.len() {
        let q = (0..DEPTHS_M.len())
            .max_by(|a, b| scores[i][*a].total_cmp(&scores[i][*b]).then(b.cmp(a)))
            .unwrap_or(0);
        let class = (0..DetectionClass::ALL.len())
            .max_by(|a, b| logits[i][q][*a].total_cmp(&logits[i][q][*b]).then(b.cmp(a)))
            .map_or(DetectionClass::Car, |c| DetectionClass::ALL[c]);
        let yaw = f64::from(yaw2[i][q][0]).atan2(f64::from(yaw2[i][q][1])) / 2.0;
        answers.push(GroundingTarget {
            class,
            center: denormalise([centers[i][q][0], centers[i][q][1], centers[i][q][2]]),
            size_lwh: std::array::from_fn(|k| f64::from(sizes[i][q][k])),
            yaw_deg: yaw.to_degrees(),
        });
    }
    Ok(answers)
}
