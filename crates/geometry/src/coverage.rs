//! Chapter 4 task-coverage statistics: Cohen's kappa and the one-tailed one-proportion z-test.
//!
//! The thesis (4.4.3) accepts two raters' responses when Cohen's kappa of their agreement
//! matrix exceeds 0.6, then asks for the largest coverage `tau` (on a 0.1% grid) that the
//! observed coverage rate exceeds significantly: H0 `p = tau` against H1 `p > tau`, with
//! `z = (rate - tau) / sqrt(tau (1 - tau) / n)` and p-value `1 - Phi(z)`.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Standard normal cumulative distribution function.
pub fn normal_cdf(z: f64) -> f64 {
    0.5 * libm::erfc(-z / std::f64::consts::SQRT_2)
}

/// A k x k agreement matrix: `counts[a * k + b]` items rated `a` by rater A and `b` by rater B.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct AgreementMatrix {
    k: usize,
    counts: Vec<u64>,
}

impl AgreementMatrix {
    /// A checked matrix: `counts.len() == k * k`, `k >= 2`, at least one item.
    pub fn new(k: usize, counts: Vec<u64>) -> Result<Self> {
        if k < 2 {
            return Err(Error::OutOfRange {
                field: "size",
                value: k as f64,
                expected: "at least 2 categories",
            });
        }
        if counts.len() != k * k {
            return Err(Error::LengthMismatch {
                what: "agreement matrix entries",
                expected: k * k,
                actual: counts.len(),
            });
        }
        if counts.iter().all(|&c| c == 0) {
            return Err(Error::OutOfRange {
                field: "total count",
                value: 0.0,
                expected: "at least one rated item",
            });
        }
        Ok(Self { k, counts })
    }

    /// Cohen's kappa `(p_o - p_e) / (1 - p_e)`. When both raters put every item in one and the
    /// same category, `p_e = 1` and kappa is undefined: an error, not a NaN.
    pub fn kappa(&self) -> Result<f64> {
        let k = self.k;
        let total: f64 = self.counts.iter().map(|&c| c as f64).sum();
        let p_o = (0..k).map(|i| self.counts[i * k + i] as f64).sum::<f64>() / total;
        let p_e = (0..k)
            .map(|i| {
                let row: f64 = (0..k).map(|j| self.counts[i * k + j] as f64).sum();
                let col: f64 = (0..k).map(|j| self.counts[j * k + i] as f64).sum();
                row * col
            })
            .sum::<f64>()
            / (total * total);
        if (1.0 - p_e).abs() < 1e-15 {
            return Err(Error::OutOfRange {
                field: "expected agreement",
                value: p_e,
                expected: "below 1 (kappa is undefined when both raters use a single category)",
            });
        }
        Ok((p_o - p_e) / (1.0 - p_e))
    }
}

/// The result of a one-tailed one-proportion z-test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ZTest {
    /// The z statistic.
    pub z: f64,
    /// The upper-tail p-value `1 - Phi(z)`.
    pub p_value: f64,
}

fn check_rate(rate: f64, n: u64) -> Result<()> {
    if !(0.0..=1.0).contains(&rate) {
        return Err(Error::OutOfRange {
            field: "rate",
            value: rate,
            expected: "a fraction in [0, 1]",
        });
    }
    if n == 0 {
        return Err(Error::OutOfRange {
            field: "n",
            value: 0.0,
            expected: "a sample size of at least 1",
        });
    }
    Ok(())
}

/// Tests H0 `p = tau` against H1 `p > tau` for an observed `rate` over `n` items.
/// Preconditions: `rate` in `[0, 1]`, `n >= 1`, `tau` strictly inside `(0, 1)`.
pub fn one_proportion_z_test(rate: f64, n: u64, tau: f64) -> Result<ZTest> {
    check_rate(rate, n)?;
    if !(tau > 0.0 && tau < 1.0) {
        return Err(Error::OutOfRange {
            field: "tau",
            value: tau,
            expected: "strictly between 0 and 1",
        });
    }
    let z = (rate - tau) / (tau * (1.0 - tau) / n as f64).sqrt();
    Ok(ZTest {
        z,
        p_value: 1.0 - normal_cdf(z),
    })
}

/// The coverage threshold: the largest `tau` on the 0.1% grid (0.001 ... 0.999) whose test has
/// p-value below `alpha`; `None` if no grid value qualifies.
pub fn coverage_threshold(rate: f64, n: u64, alpha: f64) -> Result<Option<f64>> {
    check_rate(rate, n)?;
    if !(alpha > 0.0 && alpha < 1.0) {
        return Err(Error::OutOfRange {
            field: "alpha",
            value: alpha,
            expected: "strictly between 0 and 1",
        });
    }
    let mut best = None;
    for step in 1..1000u32 {
        let tau = f64::from(step) / 1000.0;
        if one_proportion_z_test(rate, n, tau)?.p_value < alpha {
            best = Some(tau);
        }
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_kappas() {
        let t44 = AgreementMatrix::new(2, vec![299, 12, 32, 50]).unwrap();
        assert!(
            (t44.kappa().unwrap() - 0.628).abs() < 5e-4,
            "{}",
            t44.kappa().unwrap()
        );
        let t45 = AgreementMatrix::new(2, vec![297, 12, 34, 50]).unwrap();
        assert!(
            (t45.kappa().unwrap() - 0.615).abs() < 5e-4,
            "{}",
            t45.kappa().unwrap()
        );
    }

    #[test]
    fn kappa_edge_cases() {
        assert_eq!(
            AgreementMatrix::new(3, vec![5, 0, 0, 0, 7, 0, 0, 0, 9])
                .unwrap()
                .kappa()
                .unwrap(),
            1.0
        );
        assert!(
            AgreementMatrix::new(2, vec![5, 0, 0, 0])
                .unwrap()
                .kappa()
                .is_err()
        );
        assert!(AgreementMatrix::new(2, vec![1, 2, 3]).is_err());
        assert!(AgreementMatrix::new(2, vec![0; 4]).is_err());
        assert!(AgreementMatrix::new(1, vec![3]).is_err());
    }

    #[test]
    fn thesis_coverage_thresholds() {
        // The standard test gives 78.4% (the thesis prints 78.3%) for 81.9% of 393.
        assert_eq!(coverage_threshold(0.819, 393, 0.05).unwrap(), Some(0.784));
        // ... and 77.7% (the thesis prints 77.5%) for 81.2% of 393.
        assert_eq!(coverage_threshold(0.812, 393, 0.05).unwrap(), Some(0.777));
        assert_eq!(coverage_threshold(0.0, 393, 0.05).unwrap(), None);
    }

    #[test]
    fn z_test_values() {
        let t = one_proportion_z_test(0.5, 100, 0.5).unwrap();
        assert!(t.z.abs() < 1e-15 && (t.p_value - 0.5).abs() < 1e-15);
        assert!((normal_cdf(1.644_853_626_951_472_2) - 0.95).abs() < 1e-12);
        assert!(one_proportion_z_test(1.2, 10, 0.5).is_err());
        assert!(one_proportion_z_test(0.5, 0, 0.5).is_err());
        assert!(one_proportion_z_test(0.5, 10, 1.0).is_err());
        assert!(coverage_threshold(0.5, 10, 0.0).is_err());
    }
}
