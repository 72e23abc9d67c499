//! A LIDAR_TOP sweep of the example world: 32 rings from -30 to +10 degrees,
//! one return per ray (the nearest of ground and boxes) within 70 m.

use nalgebra::{Isometry3, Vector3};

use super::raycast::{RayBox, surface_at};
use super::world::Road;
use saqa::geometry::Box3;
use saqa::nuscenes::RawPoint;

pub const RINGS: usize = 32;
pub const AZIMUTH_STEPS: usize = 220;
pub const MAX_RANGE_M: f64 = 70.0;

/// Points in the lidar frame, ring by ring, azimuth by azimuth.
pub fn sweep(
    road: &Road,
    global_from_lidar: &Isometry3<f64>,
    boxes: &[(Box3, f32)],
) -> Vec<RawPoint> {
    let lidar_from_global = global_from_lidar.inverse();
    let prepared: Vec<RayBox> = boxes
        .iter()
        .map(|(b, _)| RayBox::new(&b.transformed(&lidar_from_global)))
        .collect();
    let origin = global_from_lidar.translation.vector;
    let r_gl = global_from_lidar.rotation;
    let mut out = Vec::new();
    for ring in 0..RINGS {
        let elevation = (-30.0 + 40.0 * ring as f64 / (RINGS - 1) as f64).to_radians();
        for step in 0..AZIMUTH_STEPS {
            let azimuth = std::f64::consts::TAU * step as f64 / AZIMUTH_STEPS as f64;
            // Lidar frame: x right, y forward; azimuth 0 looks forward.
            let dir = Vector3::new(
                elevation.cos() * azimuth.sin(),
                elevation.cos() * azimuth.cos(),
                elevation.sin(),
            );
            let dir_g = r_gl * dir;
            let mut best: Option<(f64, f32)> = None;
            if dir_g.z < -1e-9 {
                let t = -origin.z / dir_g.z;
                let p = origin + dir_g * t;
                best = Some((t, surface_at(road, p.x, p.y).intensity()));
            }
            for (rb, (_, intensity)) in prepared.iter().zip(boxes) {
                if let Some((t, _)) = rb.hit(&dir)
                    && best.is_none_or(|(tb, _)| t < tb)
                {
                    best = Some((t, *intensity));
                }
            }
            if let Some((t, intensity)) = best
                && t <= MAX_RANGE_M
            {
                let p = dir * t;
                out.push([p.x as f32, p.y as f32, p.z as f32, intensity, ring as f32]);
            }
        }
    }
    out
}
