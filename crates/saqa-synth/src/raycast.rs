//! Ray casting against the example world (ground plane and boxes), shared by
//! the camera renderer and the lidar simulator.

use nalgebra::{Isometry3, Matrix3, Vector3};

use super::world::{LANE_WIDTH_M, Road};
use saqa::geometry::Box3;

/// A box prepared for rays given in some sensor frame.
pub struct RayBox {
    /// `box_from_sensor` rotation and translation.
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
    half: [f64; 3],
    /// The box's axes in the sensor frame (for shading normals).
    axes_in_sensor: Matrix3<f64>,
}

impl RayBox {
    pub fn new(box_in_sensor: &Box3) -> Self {
        let sensor_from_box =
            Isometry3::from_parts(box_in_sensor.center.coords.into(), box_in_sensor.rotation);
        let box_from_sensor = sensor_from_box.inverse();
        let [l, w, h] = box_in_sensor.size_lwh;
        RayBox {
            rotation: box_from_sensor.rotation.to_rotation_matrix().into_inner(),
            translation: box_from_sensor.translation.vector,
            half: [l / 2.0, w / 2.0, h / 2.0],
            axes_in_sensor: sensor_from_box.rotation.to_rotation_matrix().into_inner(),
        }
    }

    /// Entry distance and outward normal (sensor frame) of a ray from the
    /// sensor origin along `dir`, or `None` when it misses (or starts inside).
    pub fn hit(&self, dir: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
        let o = self.translation;
        let d = self.rotation * dir;
        let mut t_near = f64::NEG_INFINITY;
        let mut t_far = f64::INFINITY;
        let mut axis = 0;
        for k in 0..3 {
            if d[k].abs() < 1e-12 {
                if o[k].abs() > self.half[k] {
                    return None;
                }
                continue;
            }
            let t1 = (-self.half[k] - o[k]) / d[k];
            let t2 = (self.half[k] - o[k]) / d[k];
            let (lo, hi) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
            if lo > t_near {
                t_near = lo;
                axis = k;
            }
            t_far = t_far.min(hi);
        }
        if t_near > t_far || t_near <= 0.0 {
            return None;
        }
        let sign = if d[axis] > 0.0 { -1.0 } else { 1.0 };
        Some((t_near, self.axes_in_sensor.column(axis) * sign))
    }
}

/// What the ground is at a point, by its position relative to the road.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    Asphalt,
    YellowLine,
    WhiteLine,
    Curb,
    Sidewalk,
    Grass,
}

pub fn surface_at(road: &Road, x: f64, y: f64) -> Surface {
    let (s, d) = road.to_sd(x, y);
    if s < -30.0 || s > road.length_m + 30.0 {
        return Surface::Grass;
    }
    let a = d.abs();
    let lanes_edge = road.lanes_half_width();
    // Dashed dividers between lanes of one direction.
    let divider =
        (1..road.lanes_per_direction).any(|j| (a - f64::from(j) * LANE_WIDTH_M).abs() <= 0.075);
    if a <= road.road_half_width() {
        if (0.1..=0.25).contains(&a) {
            Surface::YellowLine
        } else if (divider && s.rem_euclid(9.0) < 3.0)
            || (lanes_edge - 0.1..=lanes_edge + 0.05).contains(&a)
        {
            // Dashed lane divider, solid edge line.
            Surface::WhiteLine
        } else {
            Surface::Asphalt
        }
    } else if a <= road.road_half_width() + 0.2 {
        Surface::Curb
    } else if a <= road.sidewalk_outer() {
        Surface::Sidewalk
    } else {
        Surface::Grass
    }
}

impl Surface {
    pub fn rgb(self) -> [f64; 3] {
        match self {
            Surface::Asphalt => [78.0, 79.0, 84.0],
            Surface::YellowLine => [220.0, 190.0, 60.0],
            Surface::WhiteLine => [225.0, 225.0, 225.0],
            Surface::Curb => [190.0, 190.0, 185.0],
            Surface::Sidewalk => [160.0, 155.0, 145.0],
            Surface::Grass => [72.0, 112.0, 58.0],
        }
    }
    pub fn intensity(self) -> f32 {
        match self {
            Surface::Asphalt => 8.0,
            Surface::YellowLine | Surface::WhiteLine => 90.0,
            Surface::Curb => 30.0,
            Surface::Sidewalk => 20.0,
            Surface::Grass => 4.0,
        }
    }
}
