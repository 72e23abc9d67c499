//! The pinhole camera model of nuScenes (`view_points` with `normalize=True`).

use nalgebra::{Matrix3, Point3};

/// A 3x3 intrinsic matrix and the image size it belongs to.
///
/// # Units
/// Pixels; `(0, 0)` is the top-left corner of the top-left pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    /// The camera matrix K: `[fx 0 cx; 0 fy cy; 0 0 1]`.
    pub intrinsic: Matrix3<f64>,
    /// Image width.
    pub width_px: u32,
    /// Image height.
    pub height_px: u32,
}

impl Pinhole {
    /// Pixel coordinates of a point in the camera frame (x right, y down,
    /// z forward), divided by depth exactly as the devkit does. Points at or
    /// behind the camera plane give meaningless numbers; check `z > 0` first.
    pub fn project(&self, p_camera: &Point3<f64>) -> [f64; 2] {
        let v = self.intrinsic * p_camera.coords;
        [v.x / v.z, v.y / v.z]
    }
}
