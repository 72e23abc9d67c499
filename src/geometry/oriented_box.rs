//! An oriented 3D box: centre, size and full rotation in some frame.

use nalgebra::{Isometry3, Point3, UnitQuaternion};

/// A 3D box in one frame (which frame is the owner's name for it, e.g.
/// `box_in_ego`). Moving it to another frame makes a new value.
///
/// # Units
/// Metres. `size_lwh` is length (along the box's +x), width (+y), height (+z):
/// note that nuScenes tables store `[w, l, h]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Box3 {
    /// The box centre.
    pub center: Point3<f64>,
    /// Length, width, height.
    pub size_lwh: [f64; 3],
    /// From the box's own axes to the frame's.
    pub rotation: UnitQuaternion<f64>,
}

impl Box3 {
    /// This box seen from another frame: `new_from_old * self`.
    pub fn transformed(&self, new_from_old: &Isometry3<f64>) -> Box3 {
        Box3 {
            center: new_from_old * self.center,
            size_lwh: self.size_lwh,
            rotation: new_from_old.rotation * self.rotation,
        }
    }

    /// Heading in this frame's xy plane, radians in (-pi, pi].
    pub fn yaw_rad(&self) -> f64 {
        super::yaw_of(&self.rotation)
    }

    /// The 8 corners in nuscenes-devkit's `Box.corners()` order: the first four
    /// face forwards (+x), the last four backwards; corners 0, 1, 4, 5 are on top.
    pub fn corners(&self) -> [Point3<f64>; 8] {
        const X: [f64; 8] = [1.0, 1.0, 1.0, 1.0, -1.0, -1.0, -1.0, -1.0];
        const Y: [f64; 8] = [1.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0, 1.0];
        const Z: [f64; 8] = [1.0, 1.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0];
        let [l, w, h] = self.size_lwh;
        let r = self.rotation.to_rotation_matrix();
        std::array::from_fn(|i| {
            let local = nalgebra::Vector3::new(l / 2.0 * X[i], w / 2.0 * Y[i], h / 2.0 * Z[i]);
            self.center + r * local
        })
    }

    /// A point-in-box test with nuscenes-devkit's `points_in_box` semantics:
    /// projections onto the three edges from corner 0, boundaries included.
    /// Build one per box and reuse it for a whole sweep.
    pub fn point_test(&self) -> PointInBox {
        let c = self.corners();
        let p1 = c[0].coords;
        let i = c[4].coords - p1;
        let j = c[1].coords - p1;
        let k = c[3].coords - p1;
        PointInBox {
            p1: p1.into(),
            axes: [i.into(), j.into(), k.into()],
            limits: [i.dot(&i), j.dot(&j), k.dot(&k)],
        }
    }
}

/// See [`Box3::point_test`].
#[derive(Debug, Clone, Copy)]
pub struct PointInBox {
    p1: [f64; 3],
    axes: [[f64; 3]; 3],
    limits: [f64; 3],
}

impl PointInBox {
    pub fn contains(&self, p: [f64; 3]) -> bool {
        let v = [p[0] - self.p1[0], p[1] - self.p1[1], p[2] - self.p1[2]];
        self.axes.iter().zip(self.limits).all(|(a, limit)| {
            let d = a[0] * v[0] + a[1] * v[1] + a[2] * v[2];
            (0.0..=limit).contains(&d)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box(yaw: f64) -> Box3 {
        Box3 {
            center: Point3::new(10.0, 5.0, 1.0),
            size_lwh: [4.0, 2.0, 1.5],
            rotation: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        }
    }

    #[test]
    fn corners_follow_devkit_order() {
        let c = unit_box(0.0).corners();
        assert_eq!(c[0], Point3::new(12.0, 6.0, 1.75));
        assert_eq!(c[1], Point3::new(12.0, 4.0, 1.75));
        assert_eq!(c[6], Point3::new(8.0, 4.0, 0.25));
    }

    #[test]
    fn point_test_is_inclusive_and_rotated() {
        let b = unit_box(std::f64::consts::FRAC_PI_2);
        let t = b.point_test();
        assert!(t.contains([10.0, 5.0, 1.0]));
        // Length now runs along y.
        assert!(t.contains([10.0, 6.9, 1.0]));
        assert!(!t.contains([11.5, 5.0, 1.0]));
        assert!(!t.contains([10.0, 5.0, 1.8]));
    }

    #[test]
    fn transformed_moves_centre_and_heading() {
        let b = unit_box(0.3);
        let t = Isometry3::new(
            nalgebra::Vector3::new(1.0, 0.0, 0.0),
            nalgebra::Vector3::z() * 0.2,
        );
        let moved = b.transformed(&t);
        assert!((moved.yaw_rad() - 0.5).abs() < 1e-12);
        assert!((moved.center - (t * b.center)).norm() < 1e-12);
    }
}
