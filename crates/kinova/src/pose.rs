//! Conversions between poses and the plain arrays of the command line and JSON documents:
//! row-major rotation matrices, URDF roll-pitch-yaw, and quaternions.

use nalgebra::{Isometry3, Matrix3, Quaternion, Rotation3, UnitQuaternion};

use crate::error::{Error, Result};

/// Tolerance on `|R R^T - I|` (Frobenius) and `|det R - 1|` for a matrix given as a rotation.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// The rotation part of a pose as a row-major 3x3 matrix (`rows[r][c]`).
pub fn rotation_rows(pose: &Isometry3<f64>) -> [[f64; 3]; 3] {
    let m = pose.rotation.to_rotation_matrix().into_inner();
    [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ]
}

/// A rotation from 3, 4 or 9 numbers: URDF roll, pitch, yaw (rad, `R = Rz(y) Ry(p) Rx(r)`),
/// a quaternion `w, x, y, z` (normalised; must not be zero), or a row-major 3x3 matrix
/// (orthonormal with determinant +1 within [`ROTATION_TOLERANCE`], then re-orthonormalised).
///
/// ```
/// use geotask_kinova::rotation_from_values;
/// let r = rotation_from_values(&[0.0, 0.0, std::f64::consts::FRAC_PI_2], "rotation")?;
/// assert!((r.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
/// assert!(rotation_from_values(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 2.0], "rotation").is_err());
/// # Ok::<(), geotask_kinova::Error>(())
/// ```
///
/// # Errors
/// [`Error::Length`] for another count, [`Error::NonFinitePose`] for a non-finite value,
/// [`Error::NotARotation`] for a matrix that is not a rotation or a zero quaternion.
pub fn rotation_from_values(values: &[f64], what: &'static str) -> Result<UnitQuaternion<f64>> {
    if !values.iter().all(|v| v.is_finite()) {
        return Err(Error::NonFinitePose { what });
    }
    match *values {
        [roll, pitch, yaw] => Ok(UnitQuaternion::from_euler_angles(roll, pitch, yaw)),
        [w, x, y, z] => {
            let q = Quaternion::new(w, x, y, z);
            if q.norm() < 1e-12 {
                return Err(Error::NotARotation {
                    what,
                    deviation: 1.0,
                    determinant: 0.0,
                });
            }
            Ok(UnitQuaternion::from_quaternion(q))
        }
        [a, b, c, d, e, f, g, h, i] => {
            let m = Matrix3::new(a, b, c, d, e, f, g, h, i);
            let deviation = (m * m.transpose() - Matrix3::identity()).norm();
            let determinant = m.determinant();
            if deviation > ROTATION_TOLERANCE || (determinant - 1.0).abs() > ROTATION_TOLERANCE {
                return Err(Error::NotARotation {
                    what,
                    deviation,
                    determinant,
                });
            }
            Ok(UnitQuaternion::from_rotation_matrix(
                &Rotation3::from_matrix_unchecked(m),
            ))
        }
        _ => Err(Error::Length {
            what,
            expected: 9,
            found: values.len(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_three_forms_agree() {
        let r = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let pose = Isometry3::from_parts(nalgebra::Translation3::new(0.0, 0.0, 0.0), r);
        let rows = rotation_rows(&pose);
        let flat: Vec<f64> = rows.iter().flatten().copied().collect();
        let from_matrix = rotation_from_values(&flat, "m").unwrap();
        let from_rpy = rotation_from_values(&[0.3, -0.2, 1.1], "rpy").unwrap();
        let q = r.quaternion();
        let from_quat = rotation_from_values(&[q.w, q.i, q.j, q.k], "q").unwrap();
        assert!(from_matrix.angle_to(&r) < 1e-12);
        assert!(from_rpy.angle_to(&r) < 1e-12);
        assert!(from_quat.angle_to(&r) < 1e-12);
        // rows are rows: R * x goes to the first column.
        let x = r * nalgebra::Vector3::x();
        assert!((x.x - rows[0][0]).abs() < 1e-12 && (x.y - rows[1][0]).abs() < 1e-12);
    }

    #[test]
    fn bad_rotations_are_refused() {
        let mirror = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0];
        assert!(matches!(
            rotation_from_values(&mirror, "rotation"),
            Err(Error::NotARotation { determinant, .. }) if (determinant + 1.0).abs() < 1e-12
        ));
        assert!(rotation_from_values(&[0.0; 4], "rotation").is_err());
        assert!(rotation_from_values(&[0.0; 5], "rotation").is_err());
        assert!(rotation_from_values(&[f64::NAN, 0.0, 0.0], "rotation").is_err());
    }
}
