//! What `saqa train`'s grounding model ([`saqa::model::grounding`]) is fed,
//! its loss and its answers.
//!
//! - **Prompt features.** The box (normalised corners, log size), the mean
//!   colour and contrast inside it, and the camera one-hot.
//! - **Image features.** A fixed multi-scale feature map of the prompt's
//!   camera: on a 32 x 18 grid, each cell's mean colour, luminance contrast
//!   and mean horizontal and vertical gradient, and the mean colour and
//!   contrast of the 16 x 9 cell around it (10 numbers). A prompt attends to
//!   the window of cells around its box centre (moved inside the grid at its
//!   edges), which holds the box and its surroundings and costs a sixth of
//!   the whole map. Fixed rather than a CNN trained jointly: it is computed
//!   once per frame, so a training step costs only the Q-Former, which is
//!   what fits 2 CPU cores, and the world's objects are flat-shaded solids
//!   whose colour and edges such a map keeps.
//! - **Masked prompts.** With [`PromptImage::Masked`] the image path reads
//!   each prompt's camera image with the prompt's box filled grey as SP-04
//!   fills it: the window's features are computed per prompt from the filled
//!   image, and the colour inside the box is the fill's. What is left to the
//!   image path is the box's place and shape and the scene around it.
//! - **Point tokens.** The LiDAR encoder's cells whose decoded box centre
//!   projects into the prompt's box (in front of its camera), best class
//!   score first, up to [`POINTS_PER_PROMPT`] (repeated when fewer): each the
//!   encoder's features and class scores at the cell and its box, the box
//!   centre's depth and place in the prompt's box, and the IoU of the box's
//!   image with the prompt's box. A box with no token gets copies of one
//!   empty token at the far end of its ray.
//!
//! The loss: cross-entropy of the scores against the depth bin nearest the
//! object's depth, and on that bin's query the class cross-entropy and L1 on
//! the centre (metres / 2), log size and yaw; with points, the same box L1
//! of the pointer's read box.

use std::collections::BTreeMap;

use candle_core::{D, DType, Device, Result as CResult, Tensor};
use image::RgbImage;
use nalgebra::{Point3, Vector3};

use saqa::bench::grounding::GroundingTarget;
use saqa::geometry::Rect;
use saqa::model::grounding::{
    DEPTHS_M, GRID, GroundingInputs, GroundingNet, IMAGE_FEATS, POINT_FEATS, POINTS_PER_PROMPT,
    PROMPT_FEATS, WINDOW, ray_reference_points,
};
use saqa::model::lidar::{BEV_CELLS, BEV_FEATS, BevMap, HEAT_CHANNELS};
use saqa::model::{PC_RANGE, denormalise, frustum_points, normalise};
use saqa::render::{MASK_RGB, PixelRect, pixel_rect};
use saqa::scene::{CameraChannel, CameraView, DetectionClass, Keyframe};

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

/// One frame's batch: the model's inputs and, per row, its prompt and (in
/// training) its truth.
pub struct FrameBatch {
    /// The model's inputs.
    pub inputs: GroundingInputs,
    /// The prompts, one per batch row.
    pub prompts: Vec<Prompt>,
    /// Their truths (empty for held-out frames).
    pub truths: Vec<Truth>,
}

impl FrameBatch {
    /// The inputs' tensors, in [`GroundingInputs::new`]'s order.
    pub fn tensors(&self) -> [&Tensor; 7] {
        self.inputs.tensors()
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

/// A point token: its features, its normalised position (the key's 3D
/// embedding) and its box for the pointer (normalised centre, size in
/// metres, (sin 2y, cos 2y)).
#[derive(Debug, Clone)]
struct PointToken {
    feats: [f32; POINT_FEATS],
    xyz: [f32; 3],
    boxed: [f32; 8],
}

/// The pointer box of an empty token at ego point `at`.
fn empty_box(at: [f64; 3]) -> [f32; 8] {
    let n = normalise(at);
    [n[0], n[1], n[2], 1.0, 1.0, 1.0, 0.0, 1.0]
}

/// Each feature cell's decoded box centre as one camera sees it: pixel (u,
/// v) and depth, for cells at least 0.5 m in front of it.
type CellView = Vec<Option<(f64, f64, f64)>>;

/// The encoder cells whose decoded box centre projects into `box_2d`, best
/// class score first, at most [`POINTS_PER_PROMPT`], as tokens.
fn point_tokens(
    bev: &BevMap,
    cam: &CameraView,
    view: &mut Option<CellView>,
    box_2d: [f64; 4],
) -> Vec<PointToken> {
    let view = view.get_or_insert_with(|| {
        bev.boxes
            .iter()
            .map(|b| {
                let c = cam.camera_from_ego * Point3::from(b.center);
                (c.z >= 0.5).then(|| {
                    let [u, v] = cam.pinhole.project(&c);
                    (u, v, c.z)
                })
            })
            .collect()
    });
    let [x1, y1, x2, y2] = box_2d;
    let (cx, cy) = ((x1 + x2) / 2.0, (y1 + y2) / 2.0);
    let (bw, bh) = ((x2 - x1).max(1.0), (y2 - y1).max(1.0));
    let mut inside: Vec<(f32, usize, (f64, f64, f64))> = view
        .iter()
        .enumerate()
        .filter_map(|(cell, v)| {
            let (u, vv, d) = (*v)?;
            (u >= x1 && u <= x2 && vv >= y1 && vv <= y2)
                .then(|| (bev.best_class(cell).0, cell, (u, vv, d)))
        })
        .collect();
    inside.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    inside.truncate(POINTS_PER_PROMPT);
    let cells = BEV_CELLS * BEV_CELLS;
    inside
        .into_iter()
        .map(|(_, cell, (u, v, depth))| {
            let b = &bev.boxes[cell];
            let yaw = b.yaw2[0].atan2(b.yaw2[1]) / 2.0;
            let in_image = cam.image_box(&saqa::geometry::Box3 {
                center: Point3::from(b.center),
                size_lwh: b.size_lwh,
                rotation: nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            });
            let iou = in_image.map_or(0.0, |r| rect_iou(r.to_array(), box_2d));
            let mut feats = [0f32; POINT_FEATS];
            for (k, f) in feats[..BEV_FEATS].iter_mut().enumerate() {
                *f = bev.features[k * cells + cell];
            }
            for (k, f) in feats[BEV_FEATS..BEV_FEATS + HEAT_CHANNELS]
                .iter_mut()
                .enumerate()
            {
                *f = bev.heat[k * cells + cell];
            }
            let rest = [
                b.center[0] / 10.0,
                b.center[1] / 10.0,
                b.center[2] / 2.0,
                b.size_lwh[0].ln(),
                b.size_lwh[1].ln(),
                b.size_lwh[2].ln(),
                b.yaw2[0],
                b.yaw2[1],
                depth / 10.0,
                (u - cx) / bw,
                (v - cy) / bh,
                iou,
            ];
            for (k, r) in rest.iter().enumerate() {
                feats[BEV_FEATS + HEAT_CHANNELS + k] = *r as f32;
            }
            let n = normalise(b.center);
            PointToken {
                feats,
                xyz: n,
                boxed: [
                    n[0],
                    n[1],
                    n[2],
                    b.size_lwh[0] as f32,
                    b.size_lwh[1] as f32,
                    b.size_lwh[2] as f32,
                    b.yaw2[0] as f32,
                    b.yaw2[1] as f32,
                ],
            }
        })
        .collect()
}

/// The intersection over union of two `[x1, y1, x2, y2]` boxes.
fn rect_iou(a: [f64; 4], b: [f64; 4]) -> f64 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// The frame's inputs for `prompts` (with `truths`, empty at inference).
/// `images` are the scene's cameras' images in `scene.cameras` order, `bev`
/// the LiDAR encoder's output for the frame's sweep; `view` says whether
/// each prompt's box is masked in what its image path reads.
pub fn frame_batch(
    scene: &Keyframe,
    images: &[RgbImage],
    bev: &BevMap,
    prompts: Vec<Prompt>,
    truths: Vec<Truth>,
    depth_bins: usize,
    view: PromptImage,
) -> CResult<FrameBatch> {
    let dev = Device::Cpu;
    let cells = WINDOW.0 * WINDOW.1;
    let mut per_camera: Vec<Option<(Vec<f32>, Vec<f32>)>> = vec![None; scene.cameras.len()];
    // Each camera's view of the encoder's cells, made once.
    let mut cell_views: Vec<Option<CellView>> = vec![None; scene.cameras.len()];
    let (mut image, mut frustum) = (Vec::new(), Vec::new());
    let (mut prompt, mut refs, mut pts, mut xyz, mut pboxes) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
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
        let tokens = point_tokens(bev, cam, &mut cell_views[p.camera], p.box_2d);
        for i in 0..POINTS_PER_PROMPT {
            match tokens.get(i % tokens.len().max(1)) {
                Some(t) => {
                    pts.extend_from_slice(&t.feats);
                    xyz.extend(t.xyz);
                    pboxes.extend(t.boxed);
                }
                None => {
                    // No cell's box in the prompt's box: one empty token at the far end of its ray.
                    pts.extend([0.0; POINT_FEATS]);
                    xyz.extend(normalise(ray[ray.len() - 1]));
                    pboxes.extend(empty_box(ray[ray.len() - 1]));
                }
            }
        }
    }
    let b = prompts.len();
    let k = DEPTHS_M.len();
    Ok(FrameBatch {
        inputs: GroundingInputs::new([
            Tensor::from_vec(image, (b, cells, IMAGE_FEATS), &dev)?,
            Tensor::from_vec(frustum, (b, cells, depth_bins * 3), &dev)?,
            Tensor::from_vec(prompt, (b, PROMPT_FEATS), &dev)?,
            Tensor::from_vec(refs, (b, k, 3), &dev)?,
            Tensor::from_vec(pts, (b, POINTS_PER_PROMPT, POINT_FEATS), &dev)?,
            Tensor::from_vec(xyz, (b, POINTS_PER_PROMPT, 3), &dev)?,
            Tensor::from_vec(pboxes, (b, POINTS_PER_PROMPT, 8), &dev)?,
        ]),
        prompts,
        truths,
    })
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

/// The distance (metres) at which [`Loss::gate`] counts a centre 63 % missed.
pub const MISS_SCALE_M: f64 = 1.0;

/// A batch's training loss: the answer's, with points the pointer's, and
/// through the pointer's gate the heads' own and the gate's.
pub struct Loss {
    /// The loss of the model's answers: the depth scores' cross-entropy, and on
    /// the true depth bin's query the class cross-entropy and the box's L1.
    pub answer: Tensor,
    /// With points: the L1 of the box the pointer reads (before its gate) on
    /// that query, so the pointer learns to read the tokens while its gate is
    /// still nearly shut.
    pub pointer: Option<Tensor>,
    /// With points through the pointer's gate: `answer` with the heads' own
    /// box in place of the blend.
    pub heads: Option<Tensor>,
    /// With points through the pointer's gate, what the gate alone descends:
    /// the soft miss rate of the box the model answers with (the
    /// best-scored query's, not the true depth bin's), the mean over the
    /// prompts of `1 - exp(-d / MISS_SCALE_M)`, `d` its centre's error in
    /// metres. The blend is taken of the two boxes detached, so this trains
    /// the gate and nothing else. Like the IoU it stands for, it counts a box
    /// metres off as a miss however far off it is, where the answer's L1
    /// (the true bin's query, outliers weighed in full) prefers a blend of
    /// the two boxes that is seldom right.
    pub gate: Option<Tensor>,
}

impl Loss {
    /// What training descends: the heads' loss (the answer's when nothing
    /// blends their box), the pointer's and the gate's. Heads trained on the
    /// blend would learn to correct the pointer on the frames they see,
    /// which does not carry to new scenes.
    pub fn total(&self) -> CResult<Tensor> {
        let mut total = self.heads.as_ref().unwrap_or(&self.answer).clone();
        for part in [&self.pointer, &self.gate].into_iter().flatten() {
            total = (total + part)?;
        }
        Ok(total)
    }
}

/// The training loss of a batch (its truths must be given).
pub fn loss(net: &GroundingNet, f: &FrameBatch, with_points: bool) -> CResult<Loss> {
    let dev = Device::Cpu;
    let out = net.forward(&f.inputs, with_points)?;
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
    let pick_in = |t: &Tensor, rows: &Tensor| -> CResult<Tensor> {
        let last = t.dim(D::Minus1)?;
        t.reshape((b * k, last))?.index_select(rows, 0)
    };
    let pick = |t: &Tensor| pick_in(t, &rows);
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
    let l_box = |centers: &Tensor, sizes: &Tensor, yaw2: &Tensor| -> CResult<Tensor> {
        let l_center = (pick(centers)? - &c)?
            .abs()?
            .broadcast_mul(&scale)?
            .mean_all()?;
        let l_size = (pick(sizes)?.log()? - &s)?.abs()?.mean_all()?;
        let l_yaw = (pick(yaw2)? - &y)?.abs()?.mean_all()?;
        (l_center + l_size)? + (l_yaw * 0.5)?
    };
    let rest = (l_score + l_class)?;
    let answer = (&rest + l_box(&out.centers, &out.sizes, &out.yaw2)?)?;
    let gate = match (&out.blend, &out.pointer) {
        (Some(b), Some([read, ..])) => {
            // The query the model answers with: the best-scored, per prompt.
            let best: Vec<u32> = out
                .scores
                .argmax(D::Minus1)?
                .to_vec1::<u32>()?
                .iter()
                .enumerate()
                .map(|(i, q)| (i * k) as u32 + q)
                .collect();
            let best = Tensor::new(best.as_slice(), &dev)?;
            let (own, read) = (b.heads[0].detach(), read.detach());
            let blend = (&own + (read - &own)?.broadcast_mul(&b.gate)?)?;
            let d_m = (pick_in(&blend, &best)? - &c)?
                .broadcast_mul(&(&scale * 2.0)?)?
                .sqr()?
                .sum(1)?
                .affine(1.0, 1e-6)?
                .sqrt()?;
            Some((1.0 - (d_m.neg()? / MISS_SCALE_M)?.exp()?.mean_all()?)?)
        }
        _ => None,
    };
    let pointer = match &out.pointer {
        Some([pc, ps, py]) => Some(l_box(pc, ps, py)?),
        None => None,
    };
    let heads = match &out.blend {
        Some(b) => Some((&rest + l_box(&b.heads[0], &b.heads[1], &b.heads[2])?)?),
        None => None,
    };
    Ok(Loss {
        answer,
        pointer,
        heads,
        gate,
    })
}

/// The model's box for each prompt of the batch (the best-scored query's).
pub fn answers(
    net: &GroundingNet,
    f: &FrameBatch,
    with_points: bool,
) -> CResult<Vec<GroundingTarget>> {
    let out = net.forward(&f.inputs, with_points)?;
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
