//! Rigid transforms from the two rotation encodings the datasets use:
//! nuScenes `[w, x, y, z]` quaternions and OpenLane-V2 3x3 matrices.

use nalgebra::{Isometry3, Matrix3, Quaternion, Translation3, UnitQuaternion};

/// Why a stored rotation is not one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RotationError {
    /// A quaternion that is not 4 numbers (how many there were).
    #[error("expected 4 numbers [w, x, y, z], found {0}")]
    QuaternionLength(usize),
    /// A quaternion with a NaN or infinite component.
    #[error("quaternion has a non-finite component")]
    QuaternionNotFinite,
    /// A quaternion too short to normalise (its norm).
    #[error("quaternion has norm {0:e}, too close to 0 to be a rotation")]
    QuaternionZero(f64),
    /// A rotation matrix that is not 3x3 (the shape found).
    #[error("expected a 3x3 matrix, found {0}")]
    MatrixShape(String),
    /// A 3x3 matrix that is not orthonormal with determinant 1.
    #[error("matrix is not a rotation (|R^T R - I| = {orthogonality:e}, det = {det})")]
    MatrixNotRotation {
        /// |R^T R - I|.
        orthogonality: f64,
        /// The determinant.
        det: f64,
    },
    /// A translation that is not 3 finite numbers (the numbers found).
    #[error("translation must be 3 finite numbers, found {0:?}")]
    Translation(Vec<f64>),
}

/// The transform `parent_from_child` described by a child pose in its parent
/// frame, with the rotation stored as a nuScenes `[w, x, y, z]` quaternion.
///
/// The quaternion is normalised, as pyquaternion does before rotating.
pub fn isometry_from_wxyz(
    translation: &[f64],
    rotation_wxyz: &[f64],
) -> Result<Isometry3<f64>, RotationError> {
    let t = translation3(translation)?;
    let [w, x, y, z] = match rotation_wxyz {
        [w, x, y, z] => [*w, *x, *y, *z],
        other => return Err(RotationError::QuaternionLength(other.len())),
    };
    if ![w, x, y, z].iter().all(|v| v.is_finite()) {
        return Err(RotationError::QuaternionNotFinite);
    }
    let q = Quaternion::new(w, x, y, z);
    let norm = q.norm();
    if norm < 1e-6 {
        return Err(RotationError::QuaternionZero(norm));
    }
    Ok(Isometry3::from_parts(t, UnitQuaternion::from_quaternion(q)))
}

/// The transform `parent_from_child` from a row-major 3x3 rotation matrix and
/// a translation (OpenLane-V2 `{"rotation", "translation"}`).
///
/// The matrix must be a proper rotation to 1e-4 (they are stored rounded).
pub fn isometry_from_matrix(
    translation: &[f64],
    rotation_rows: &[Vec<f64>],
) -> Result<Isometry3<f64>, RotationError> {
    let t = translation3(translation)?;
    if rotation_rows.len() != 3 || rotation_rows.iter().any(|r| r.len() != 3) {
        let shape: Vec<usize> = rotation_rows.iter().map(Vec::len).collect();
        return Err(RotationError::MatrixShape(format!(
            "rows of lengths {shape:?}"
        )));
    }
    let m = Matrix3::from_fn(|r, c| rotation_rows[r][c]);
    if !m.iter().all(|v| v.is_finite()) {
        return Err(RotationError::MatrixShape("non-finite entries".into()));
    }
    let orthogonality = (m.transpose() * m - Matrix3::identity()).abs().max();
    let det = m.determinant();
    if orthogonality > 1e-4 || (det - 1.0).abs() > 1e-4 {
        return Err(RotationError::MatrixNotRotation { orthogonality, det });
    }
    let rotation = UnitQuaternion::from_matrix_eps(&m, 1e-12, 100, UnitQuaternion::identity());
    Ok(Isometry3::from_parts(t, rotation))
}

fn translation3(v: &[f64]) -> Result<Translation3<f64>, RotationError> {
    match v {
        [x, y, z] if x.is_finite() && y.is_finite() && z.is_finite() => {
            Ok(Translation3::new(*x, *y, *z))
        }
        other => Err(RotationError::Translation(other.to_vec())),
    }
}

/// Heading of a rotation about its frame's z axis, radians in (-pi, pi].
///
/// This is pyquaternion's `yaw_pitch_roll[0]`, which mmdetection3d and most
/// nuScenes pipelines store as the box yaw. For a rotation about z alone it
/// is the angle of the rotated +x axis; for a tilted one (a box seen from a
/// pitched ego or sensor) it differs from devkit's `quaternion_yaw` (the
/// heading of the rotated +x axis) by up to ~1e-3 rad, and matching the
/// stored values of those pipelines to 1e-6 needs this formula, sign quirk
/// of the `x * y` term included.
pub fn yaw_of(rotation: &UnitQuaternion<f64>) -> f64 {
    let q = rotation.quaternion();
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let yaw = (2.0 * (w * z - x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    if yaw == -std::f64::consts::PI {
        std::f64::consts::PI
    } else {
        yaw
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn quaternion_is_wxyz() {
        // 90 degrees about z: (w, z) = (cos 45, sin 45).
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let t = isometry_from_wxyz(&[1.0, 2.0, 3.0], &[s, 0.0, 0.0, s]).unwrap();
        let p = t * Point3::new(1.0, 0.0, 0.0);
        assert!((p - Point3::new(1.0, 3.0, 3.0)).norm() < 1e-12);
        assert!((yaw_of(&t.rotation) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn bad_quaternions_are_errors() {
        let t = [0.0; 3];
        assert_eq!(
            isometry_from_wxyz(&t, &[1.0, 0.0, 0.0]),
            Err(RotationError::QuaternionLength(3))
        );
        assert_eq!(
            isometry_from_wxyz(&t, &[0.0; 4]),
            Err(RotationError::QuaternionZero(0.0))
        );
        assert_eq!(
            isometry_from_wxyz(&t, &[f64::NAN, 0.0, 0.0, 1.0]),
            Err(RotationError::QuaternionNotFinite)
        );
    }

    #[test]
    fn matrix_round_trip() {
        let q = UnitQuaternion::from_euler_angles(0.01, -0.02, 2.5);
        let m = q.to_rotation_matrix().into_inner();
        let rows: Vec<Vec<f64>> = (0..3)
            .map(|r| (0..3).map(|c| m[(r, c)]).collect())
            .collect();
        let t = isometry_from_matrix(&[1.0, 0.0, 0.0], &rows).unwrap();
        assert!(t.rotation.angle_to(&q) < 1e-12);
        let scaled: Vec<Vec<f64>> = rows
            .iter()
            .map(|r| r.iter().map(|v| v * 2.0).collect())
            .collect();
        assert!(matches!(
            isometry_from_matrix(&[0.0; 3], &scaled),
            Err(RotationError::MatrixNotRotation { .. })
        ));
    }
}
