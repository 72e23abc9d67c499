//! Camera images of the example world: per-pixel ray casting against the
//! ground (road, lane lines, sidewalk, grass) and the annotated boxes as
//! shaded solids, with distance haze. Also counts, per box, the pixels it
//! covers and the pixels where it is in front, for the visibility levels.

use nalgebra::{Isometry3, Matrix3, Vector3};
use rayon::prelude::*;

use super::raycast::{RayBox, surface_at};
use super::world::Road;
use saqa::geometry::Box3;

pub struct RenderedImage {
    pub rgb: Vec<u8>,
    /// Per box: (pixels the box covers, pixels where it is the nearest surface).
    pub coverage: Vec<(u64, u64)>,
}

const SKY_HORIZON: [f64; 3] = [170.0, 195.0, 225.0];
const SKY_TOP: [f64; 3] = [85.0, 135.0, 205.0];
const HAZE: [f64; 3] = [180.0, 190.0, 200.0];

/// Render one camera. `global_from_camera` is the camera pose; boxes are in
/// the global frame with their colours.
pub fn render(
    road: &Road,
    global_from_camera: &Isometry3<f64>,
    intrinsic: &Matrix3<f64>,
    width: u32,
    height: u32,
    boxes: &[(Box3, [u8; 3])],
) -> RenderedImage {
    let camera_from_global = global_from_camera.inverse();
    let r_gc = global_from_camera
        .rotation
        .to_rotation_matrix()
        .into_inner();
    let origin = global_from_camera.translation.vector;
    let light_in_camera = camera_from_global.rotation * Vector3::new(0.35, 0.25, 0.9).normalize();
    let (fx, fy, cx, cy) = (
        intrinsic[(0, 0)],
        intrinsic[(1, 1)],
        intrinsic[(0, 2)],
        intrinsic[(1, 2)],
    );

    // Each box in the camera frame, with the pixel rectangle it can cover.
    let prepared: Vec<(RayBox, [i64; 4])> = boxes
        .iter()
        .map(|(b, _)| {
            let in_camera = b.transformed(&camera_from_global);
            let corners = in_camera.corners();
            let rect = if corners.iter().all(|c| c.z <= 0.0) {
                [1, 0, 0, 0] // empty
            } else if corners.iter().any(|c| c.z < 0.2) {
                [0, 0, i64::from(width) - 1, i64::from(height) - 1]
            } else {
                let us = corners.iter().map(|c| fx * c.x / c.z + cx);
                let vs = corners.iter().map(|c| fy * c.y / c.z + cy);
                let (u0, u1) = us.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), u| {
                    (a.min(u), b.max(u))
                });
                let (v0, v1) = vs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(v), b.max(v))
                });
                let clamp = |v: f64, hi: u32| (v.floor() as i64).clamp(-1, i64::from(hi));
                [
                    clamp(u0 - 1.0, width),
                    clamp(v0 - 1.0, height),
                    clamp(u1 + 1.0, width),
                    clamp(v1 + 1.0, height),
                ]
            };
            (RayBox::new(&in_camera), rect)
        })
        .collect();

    let row_len = width as usize * 3;
    let mut rgb = vec![0u8; row_len * height as usize];
    let coverage = rgb
        .par_chunks_mut(row_len)
        .enumerate()
        .map(|(v, row)| {
            let mut cov = vec![(0u64, 0u64); boxes.len()];
            let vi = v as i64;
            let active: Vec<usize> = (0..prepared.len())
                .filter(|&i| prepared[i].1[1] <= vi && vi <= prepared[i].1[3])
                .collect();
            for u in 0..width as usize {
                let dir = Vector3::new((u as f64 + 0.5 - cx) / fx, (v as f64 + 0.5 - cy) / fy, 1.0);
                let dir_g = r_gc * dir;
                // Ground or sky.
                let (mut t_best, mut colour) = if dir_g.z < -1e-9 {
                    let t = -origin.z / dir_g.z;
                    let p = origin + dir_g * t;
                    (t * dir.norm(), surface_at(road, p.x, p.y).rgb())
                } else {
                    let k = (dir_g.z / dir_g.norm()).clamp(0.0, 1.0).sqrt();
                    (f64::INFINITY, lerp(SKY_HORIZON, SKY_TOP, k))
                };
                let mut front: Option<usize> = None;
                let ui = u as i64;
                for &i in &active {
                    let (rb, rect) = &prepared[i];
                    if ui < rect[0] || ui > rect[2] {
                        continue;
                    }
                    if let Some((t, normal)) = rb.hit(&dir) {
                        cov[i].0 += 1;
                        let dist = t * dir.norm();
                        if dist < t_best {
                            t_best = dist;
                            front = Some(i);
                            let shade = 0.45 + 0.55 * normal.dot(&light_in_camera).max(0.0);
                            let base = boxes[i].1;
                            colour = [
                                base[0] as f64 * shade,
                                base[1] as f64 * shade,
                                base[2] as f64 * shade,
                            ];
                        }
                    }
                }
                if let Some(i) = front {
                    cov[i].1 += 1;
                }
                if t_best.is_finite() {
                    colour = lerp(colour, HAZE, 1.0 - (-t_best / 220.0).exp());
                }
                let px = &mut row[3 * u..3 * u + 3];
                for k in 0..3 {
                    px[k] = colour[k].round().clamp(0.0, 255.0) as u8;
                }
            }
            cov
        })
        .reduce(
            || vec![(0, 0); boxes.len()],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    x.0 += y.0;
                    x.1 += y.1;
                }
                a
            },
        );
    RenderedImage { rgb, coverage }
}

fn lerp(a: [f64; 3], b: [f64; 3], k: f64) -> [f64; 3] {
    [
        a[0] + (b[0] - a[0]) * k,
        a[1] + (b[1] - a[1]) * k,
        a[2] + (b[2] - a[2]) * k,
    ]
}
