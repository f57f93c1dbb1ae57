//! Linear algebra of UVS: the SVD-damped pseudo-inverse, condition number, Broyden update (eq. 7.7).

use crate::error::{Error, Result};
use nalgebra::{DMatrix, DVector};

/// Singular values below this are treated as zero.
const SINGULAR_EPS: f64 = 1e-12;

/// Damped pseudo-inverse `V diag(s / (s^2 + mu^2)) U^T` of `j` by SVD.
///
/// With `damping = mu = 0` it is the Moore–Penrose pseudo-inverse (singular values below
/// 1e-12 dropped); with `mu > 0` it stays bounded by `1 / (2 mu)` on singular matrices. The
/// result is always finite for finite input.
pub fn damped_pinv(j: &DMatrix<f64>, damping: f64) -> Result<DMatrix<f64>> {
    if j.is_empty() {
        return Err(Error::Pseudoinverse {
            reason: "empty matrix",
        });
    }
    if j.iter().any(|x| !x.is_finite()) {
        return Err(Error::Pseudoinverse {
            reason: "non-finite entry",
        });
    }
    let svd = j
        .clone()
        .try_svd(true, true, f64::EPSILON, 200)
        .ok_or(Error::Pseudoinverse {
            reason: "SVD did not converge",
        })?;
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(Error::Pseudoinverse {
            reason: "SVD returned no singular vectors",
        });
    };
    let mu2 = damping * damping;
    let inv: DVector<f64> = svd.singular_values.map(|s| {
        if s <= SINGULAR_EPS && mu2 == 0.0 {
            0.0
        } else {
            s / (s * s + mu2)
        }
    });
    // V diag(inv) U^T
    let mut vs = v_t.transpose();
    for (c, mut col) in vs.column_iter_mut().enumerate() {
        col *= inv[c];
    }
    Ok(vs * u.transpose())
}

/// Condition number `s_max / s_min` (infinite for a rank-deficient matrix).
pub fn condition_number(j: &DMatrix<f64>) -> f64 {
    if j.is_empty() {
        return f64::INFINITY;
    }
    let s = j.singular_values();
    let max = s.max();
    let min = s.min();
    if min <= SINGULAR_EPS * max.max(1.0) {
        f64::INFINITY
    } else {
        max / min
    }
}

/// Broyden's rank-one update (eq. 7.7): `J += alpha (de - J dq) dq^T / (dq^T dq)`.
///
/// Returns `false` (and leaves `j` unchanged) when `dq` is too small to carry information
/// (`|dq| < min_step`) or the update would make `j` non-finite.
pub fn broyden_update(
    j: &mut DMatrix<f64>,
    de: &DVector<f64>,
    dq: &DVector<f64>,
    alpha: f64,
    min_step: f64,
) -> bool {
    let nq = dq.norm_squared();
    if nq < min_step * min_step || !nq.is_finite() {
        return false;
    }
    let residual = de - &*j * dq;
    let update = residual * dq.transpose() * (alpha / nq);
    if update.iter().any(|x| !x.is_finite()) {
        return false;
    }
    *j += update;
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn pinv_of_full_rank_is_inverse() {
        let j = DMatrix::from_row_slice(2, 3, &[1.0, 2.0, 0.5, -1.0, 0.3, 2.0]);
        let p = damped_pinv(&j, 0.0).unwrap();
        let id = &j * &p;
        assert!((id - DMatrix::identity(2, 2)).norm() < 1e-12);
    }

    #[test]
    fn pinv_is_finite_on_singular_matrices() {
        for j in [
            DMatrix::zeros(3, 4),
            DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 4.0]),
        ] {
            for mu in [0.0, 1e-3, 0.1] {
                let p = damped_pinv(&j, mu).unwrap();
                assert!(p.iter().all(|x| x.is_finite()));
                if mu > 0.0 {
                    assert!(p.norm() <= 1.0 / (2.0 * mu) * 2.0 + 1e-9);
                }
            }
        }
        assert!(
            condition_number(&DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 4.0])).is_infinite()
        );
        assert!(damped_pinv(&DMatrix::from_row_slice(1, 1, &[f64::NAN]), 0.1).is_err());
    }

    #[test]
    fn broyden_recovers_a_known_linear_map() {
        // A true map seen only through random steps; Broyden with alpha = 1 converges to it.
        use rand::{Rng, SeedableRng};
        let truth = DMatrix::from_row_slice(
            3,
            4,
            &[
                0.5, -1.0, 0.2, 0.0, 0.1, 0.3, -0.7, 1.2, -0.4, 0.0, 0.9, 0.6,
            ],
        );
        let mut j = DMatrix::zeros(3, 4);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..200 {
            let dq = DVector::from_fn(4, |_, _| rng.random_range(-0.1..0.1));
            let de = &truth * &dq;
            broyden_update(&mut j, &de, &dq, 1.0, 1e-9);
        }
        assert!((j - truth).norm() < 1e-6);
    }

    proptest! {
        #[test]
        fn broyden_satisfies_secant_condition(vals in proptest::collection::vec(-2.0f64..2.0, 6), dq in proptest::collection::vec(-1.0f64..1.0, 3), de in proptest::collection::vec(-1.0f64..1.0, 2)) {
            let mut j = DMatrix::from_row_slice(2, 3, &vals);
            let dq = DVector::from_vec(dq);
            prop_assume!(dq.norm() > 1e-3);
            let de = DVector::from_vec(de);
            prop_assert!(broyden_update(&mut j, &de, &dq, 1.0, 1e-9));
            prop_assert!((&j * &dq - de).norm() < 1e-9);
        }
    }
}
