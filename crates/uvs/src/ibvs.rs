//! The calibrated IBVS reference: classical interaction matrices (Chaumette & Hutchinson,
//! "Visual servo control I", IEEE RAM 2006) and the exact task Jacobian they give.
//!
//! UVS estimates `dE/dq`; this module computes it from the true camera model and depths so the
//! estimate can be compared against it. Lines are represented by their two endpoints, as
//! everywhere in geotask, so a PL or LL row follows from the endpoint rows by the chain rule
//! `dE/dq = sum_k dE/dy_k  dy_k/dq`, exact for that parametrisation.

use crate::error::{Error, Result, check_finite};
use geotask_geometry::{Constraint, Task};
use nalgebra::{DMatrix, Matrix2x3, Matrix2x6};

fn check_point(x: f64, y: f64, depth_m: f64) -> Result<()> {
    check_finite("point", &[x, y, depth_m])?;
    if depth_m <= 0.0 {
        return Err(Error::InvalidParam {
            field: "depth_m",
            value: depth_m,
            expected: "> 0 (in front of the camera)",
        });
    }
    Ok(())
}

/// The interaction matrix `L` of an image point for a moving camera (eye-in-hand):
/// `d(x, y)/dt = L [v; w]`, `(x, y)` normalised camera coordinates (`X/Z`, `Y/Z`), depth `Z`.
pub fn point_interaction_matrix(x: f64, y: f64, depth_m: f64) -> Result<Matrix2x6<f64>> {
    check_point(x, y, depth_m)?;
    let iz = 1.0 / depth_m;
    Ok(Matrix2x6::new(
        -iz,
        0.0,
        x * iz,
        x * y,
        -(1.0 + x * x),
        y, //
        0.0,
        -iz,
        y * iz,
        1.0 + y * y,
        -x * y,
        -x,
    ))
}

/// For a fixed camera watching a moving point (eye-to-hand): `d(x, y)/dt = M v_c`, with `v_c`
/// the point's linear velocity in the camera frame (m/s). `M = (1/Z) [[1, 0, -x], [0, 1, -y]]`.
pub fn moving_point_jacobian(x: f64, y: f64, depth_m: f64) -> Result<Matrix2x3<f64>> {
    check_point(x, y, depth_m)?;
    let iz = 1.0 / depth_m;
    Ok(Matrix2x3::new(iz, 0.0, -x * iz, 0.0, iz, -y * iz))
}

/// Central-difference step for the error gradients (normalised image units).
const GRADIENT_STEP: f64 = 1e-6;

/// `dE/dq` of a task (rows = `task.dim()`), given `dy_k/dq` for every point of every
/// constraint in order (each `2 x n`, in the same image units as the task's points; a zero
/// matrix for a fixed target point).
pub fn task_jacobian(task: &Task, point_jacobians: &[DMatrix<f64>]) -> Result<DMatrix<f64>> {
    let total: usize = task
        .constraints
        .iter()
        .map(|c| c.kind().point_count())
        .sum();
    if point_jacobians.len() != total {
        return Err(Error::Dimension {
            field: "point jacobians",
            expected: total,
            actual: point_jacobians.len(),
        });
    }
    let n = point_jacobians.first().map_or(0, DMatrix::ncols);
    let mut out = DMatrix::zeros(task.dim(), n);
    let (mut row, mut k) = (0, 0);
    for c in &task.constraints {
        let grads = constraint_gradients(c)?;
        for (p, grad) in grads.iter().enumerate() {
            let jp = &point_jacobians[k + p];
            if jp.nrows() != 2 || jp.ncols() != n {
                return Err(Error::Dimension {
                    field: "point jacobian shape",
                    expected: 2 * n,
                    actual: jp.nrows() * jp.ncols(),
                });
            }
            check_finite("point jacobian", jp.as_slice())?;
            // rows of dE/dy_p (dim x 2) times dy_p/dq (2 x n)
            for r in 0..c.dim() {
                for col in 0..n {
                    out[(row + r, col)] += grad[r][0] * jp[(0, col)] + grad[r][1] * jp[(1, col)];
                }
            }
        }
        row += c.dim();
        k += grads.len();
    }
    Ok(out)
}

/// `dE_r/dy_p` for every point `p` of a constraint: `grads[p][r] = [dE_r/dx_p, dE_r/dy_p]`.
fn constraint_gradients(c: &Constraint) -> Result<Vec<[[f64; 2]; 2]>> {
    let points = c.points();
    let dim = c.dim();
    let err = |pts: &[geotask_geometry::Point]| -> Result<[f64; 2]> {
        let mut e = [0.0; 2];
        c.with_points(pts)
            .and_then(|cc| cc.error_into(&mut e[..dim]))
            .map_err(|_| Error::InvalidParam {
                field: "constraint",
                value: f64::NAN,
                expected: "a non-degenerate constraint",
            })?;
        Ok(e)
    };
    let mut grads = vec![[[0.0; 2]; 2]; points.len()];
    for p in 0..points.len() {
        for axis in 0..2 {
            let mut plus = points.clone();
            let mut minus = points.clone();
            if axis == 0 {
                plus[p].x += GRADIENT_STEP;
                minus[p].x -= GRADIENT_STEP;
            } else {
                plus[p].y += GRADIENT_STEP;
                minus[p].y -= GRADIENT_STEP;
            }
            let (ep, em) = (err(&plus)?, err(&minus)?);
            for (r, row) in grads[p].iter_mut().enumerate().take(dim) {
                row[axis] = (ep[r] - em[r]) / (2.0 * GRADIENT_STEP);
            }
        }
    }
    Ok(grads)
}

#[cfg(test)]
mod tests {
    use super::*;
    use geotask_geometry::Point;

    #[test]
    fn interaction_matrix_matches_projection_derivative() {
        // A point at (X, Y, Z) seen by a camera translating with v: the point moves by -v in
        // the camera frame, so L's translational block equals -M.
        let (x, y, z) = (0.2, -0.1, 1.5);
        let l = point_interaction_matrix(x, y, z).unwrap();
        let m = moving_point_jacobian(x, y, z).unwrap();
        assert!((l.fixed_view::<2, 3>(0, 0) + m).norm() < 1e-15);
        // Finite difference of the projection under a point velocity.
        let v = [0.1, -0.3, 0.2];
        let h = 1e-7;
        let (xx, yy, zz) = (x * z + v[0] * h, y * z + v[1] * h, z + v[2] * h);
        let num = [(xx / zz - x) / h, (yy / zz - y) / h];
        let ana = m * nalgebra::Vector3::from(v);
        assert!((num[0] - ana[0]).abs() < 1e-6 && (num[1] - ana[1]).abs() < 1e-6);
        assert!(point_interaction_matrix(0.0, 0.0, 0.0).is_err());
        assert!(moving_point_jacobian(f64::NAN, 0.0, 1.0).is_err());
    }

    #[test]
    fn task_jacobian_of_pp_is_difference_of_point_jacobians() {
        let task = Task::new(vec![Constraint::Pp {
            a: Point { x: 0.1, y: 0.2 },
            b: Point { x: -0.3, y: 0.0 },
        }]);
        let ja = DMatrix::from_row_slice(2, 3, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let jb = DMatrix::zeros(2, 3);
        let j = task_jacobian(&task, &[ja.clone(), jb]).unwrap();
        assert!((j + ja).norm() < 1e-6, "E = b - a, so dE/dq = -da/dq");
        assert!(task_jacobian(&task, &[DMatrix::zeros(2, 3)]).is_err());
    }
}
