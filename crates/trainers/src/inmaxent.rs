//! InMaxEnt-IRL (thesis 3.3, Appendix B; DECISIONS §13-§15): the per-transition objective
//! `L_t = r_t - log Z_t`, `Z_t = E_{r ~ TN(r_t, sigma0^2, [lo, hi])} [exp(r)]`, maximised.
//!
//! Two estimators of `log Z_t` and of `dL_t/dr_t` are provided:
//! - [`InMaxEnt::monte_carlo`]: `o1` samples of the truncated normal (inverse-CDF sampling)
//!   and the log-derivative gradient of eq. 3.7–3.8, with eq. 3.9 in its corrected form
//!   `d/dmu log p(r) = (r - mu)/sigma0^2 + (phi(b) - phi(a)) / (sigma0 (Phi(b) - Phi(a)))`
//!   (the thesis's `sqrt(2 pi sigma0)` denominator is a typo);
//! - [`InMaxEnt::closed_form`]: the exact
//!   `log Z = mu + sigma0^2/2 + log(Phi(b - sigma0) - Phi(a - sigma0)) - log(Phi(b) - Phi(a))`
//!   and its exact derivative.
//!
//! With infinite bounds (an untruncated normal) `L_t` is the constant `-sigma0^2/2`
//! (Appendix B.1.1, eq. B.7): the objective only teaches because the score is bounded.
//!
//! The network never sees this module's internals: a trainer computes `dL/dr_t` here (in
//! `f64`) and back-propagates it through the score with a surrogate `sum_t c_t r_t`.

use crate::error::{Error, Result};
use rand::Rng;

/// `1/sqrt(2 pi)`.
const INV_SQRT_2PI: f64 = 0.398_942_280_401_432_7;

/// Standard normal pdf.
pub fn std_normal_pdf(x: f64) -> f64 {
    if x.is_infinite() {
        0.0
    } else {
        INV_SQRT_2PI * (-0.5 * x * x).exp()
    }
}

/// Standard normal cdf, accurate in both tails (via `erfc`).
pub fn std_normal_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

/// `Phi(b) - Phi(a)` for `a <= b`, computed on the side of the tail where it does not cancel.
pub fn normal_mass(a: f64, b: f64) -> f64 {
    if a > 0.0 {
        // Both in the upper tail: Q(a) - Q(b), Q = 1 - Phi.
        std_normal_cdf(-a) - std_normal_cdf(-b)
    } else {
        std_normal_cdf(b) - std_normal_cdf(a)
    }
}

/// Inverse standard normal cdf for `p` in `(0, 1)`: Acklam's rational approximation refined
/// by one Halley step (relative error below 1e-13). Returns `+-inf` at `p = 1` / `p = 0`.
pub fn std_normal_quantile(p: f64) -> f64 {
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let p_low = 0.024_25;
    let x = if p < p_low {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - p_low {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    // One Halley step on Phi(x) - p.
    let e = std_normal_cdf(x) - p;
    let u = e / std_normal_pdf(x);
    if u.is_finite() {
        x - u / (1.0 + 0.5 * x * u)
    } else {
        x
    }
}

/// Maps the demonstrator's confidence level `alpha` (Ch. 3/7, default 0.9) to the human
/// factor `sigma0`: `alpha` is the probability that an alternative action's score lies within
/// [`CONFIDENCE_HALF_WIDTH`] of the observed one under the (untruncated) normal, i.e.
/// `sigma0 = w / Phi^-1((1 + alpha)/2)`. `w` is chosen so that the thesis's two defaults
/// agree: `alpha = 0.9` gives `sigma0 = 0.55` (Ch. 5). Higher confidence, smaller `sigma0`.
pub fn sigma0_from_confidence(alpha: f64) -> Result<f64> {
    if !(alpha.is_finite() && alpha > 0.0 && alpha < 1.0) {
        return Err(Error::OutOfRange {
            field: "alpha",
            value: alpha,
            expected: "(0, 1)",
        });
    }
    Ok(CONFIDENCE_HALF_WIDTH / std_normal_quantile(0.5 * (1.0 + alpha)))
}

/// Half-width `w` of the confidence interval in [`sigma0_from_confidence`]:
/// `0.55 * Phi^-1(0.95)`.
pub const CONFIDENCE_HALF_WIDTH: f64 = 0.55 * 1.644_853_626_951_472_2;

/// How `Z_t` is estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PartitionEstimator {
    /// Monte Carlo with this many samples per transition (the thesis's `o1`).
    MonteCarlo {
        /// Samples per transition.
        samples: usize,
    },
    /// The exact closed form.
    ClosedForm,
}

/// The InMaxEnt-IRL objective for one score range. Defaults: `sigma0 = 0.55`, bounds
/// `[-1, 1]` (the VGS-IL score's range).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InMaxEnt {
    sigma0: f64,
    lower: f64,
    upper: f64,
}

impl Default for InMaxEnt {
    fn default() -> Self {
        Self {
            sigma0: 0.55,
            lower: -1.0,
            upper: 1.0,
        }
    }
}

/// The objective's value and derivative for one transition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Objective {
    /// `log Z_t`.
    pub log_z: f64,
    /// `L_t = r_t - log Z_t` (to be maximised).
    pub value: f64,
    /// `dL_t / dr_t = 1 - d log Z_t / dr_t`.
    pub grad: f64,
}

impl InMaxEnt {
    /// `sigma0` in `(0, 10]`; `lower < upper`, either may be infinite (an untruncated side).
    pub fn new(sigma0: f64, lower: f64, upper: f64) -> Result<Self> {
        if !(sigma0.is_finite() && sigma0 > 0.0 && sigma0 <= 10.0) {
            return Err(Error::OutOfRange {
                field: "sigma0",
                value: sigma0,
                expected: "(0, 10]",
            });
        }
        if lower.is_nan() || upper.is_nan() || lower >= upper {
            return Err(Error::OutOfRange {
                field: "lower",
                value: lower,
                expected: "lower < upper",
            });
        }
        Ok(Self {
            sigma0,
            lower,
            upper,
        })
    }

    /// The objective with `sigma0` from a confidence level (see [`sigma0_from_confidence`]).
    pub fn from_confidence(alpha: f64) -> Result<Self> {
        Self::new(sigma0_from_confidence(alpha)?, -1.0, 1.0)
    }

    /// The human factor.
    pub fn sigma0(&self) -> f64 {
        self.sigma0
    }

    /// Standardised bounds `(a, b)` for mean `mu`.
    fn bounds(&self, mu: f64) -> (f64, f64) {
        (
            (self.lower - mu) / self.sigma0,
            (self.upper - mu) / self.sigma0,
        )
    }

    fn check_mu(&self, mu: f64) -> Result<()> {
        if !mu.is_finite() || mu < self.lower || mu > self.upper {
            return Err(Error::OutOfRange {
                field: "r_t",
                value: mu,
                expected: "finite, within the score bounds",
            });
        }
        Ok(())
    }

    /// The corrected eq. 3.9: `d/dmu log p(r | mu)` for the truncated normal.
    pub fn score_of_sample(&self, r: f64, mu: f64) -> f64 {
        let s = self.sigma0;
        let (a, b) = self.bounds(mu);
        (r - mu) / (s * s) + (std_normal_pdf(b) - std_normal_pdf(a)) / (s * normal_mass(a, b))
    }

    /// Exact `log Z`, `L` and `dL/dmu` (the closed form of DECISIONS §14).
    pub fn closed_form(&self, mu: f64) -> Result<Objective> {
        self.check_mu(mu)?;
        let s = self.sigma0;
        let (a, b) = self.bounds(mu);
        let mass = normal_mass(a, b);
        let mass_shift = normal_mass(a - s, b - s);
        // L = mu - log Z = -s^2/2 - log(mass_shift) + log(mass); written this way, the
        // untruncated case is exactly the constant -s^2/2.
        let value = -0.5 * s * s - mass_shift.ln() + mass.ln();
        let log_z = mu - value;
        // d/dmu log(Phi(b') - Phi(a')) = (phi(a') - phi(b')) / (s * mass'), since da/dmu = -1/s.
        let dlog_shift = (std_normal_pdf(a - s) - std_normal_pdf(b - s)) / (s * mass_shift);
        let dlog_mass = (std_normal_pdf(a) - std_normal_pdf(b)) / (s * mass);
        let grad = -dlog_shift + dlog_mass;
        finite(Objective { log_z, value, grad })
    }

    /// Monte-Carlo `log Z` with `samples` draws of `TN(mu, sigma0^2, [lo, hi])` and the
    /// self-normalised log-derivative gradient
    /// `d log Z/dmu ~= sum_j exp(r_j) s(r_j) / sum_j exp(r_j)` (eq. 3.7–3.8, corrected 3.9).
    pub fn monte_carlo<R: Rng>(&self, mu: f64, samples: usize, rng: &mut R) -> Result<Objective> {
        self.check_mu(mu)?;
        if samples == 0 {
            return Err(Error::OutOfRange {
                field: "samples",
                value: 0.0,
                expected: ">= 1",
            });
        }
        let s = self.sigma0;
        let (a, b) = self.bounds(mu);
        let (pa, pb) = (std_normal_cdf(a), std_normal_cdf(b));
        // Draw in the tail where the cdf keeps precision.
        let upper_tail = a > 0.0;
        let (qa, qb) = (std_normal_cdf(-a), std_normal_cdf(-b));
        // exp(r) is bounded by exp(upper) on bounded ranges; shift by mu for stability.
        let mut sum_w = 0.0;
        let mut sum_ws = 0.0;
        for _ in 0..samples {
            let u: f64 = rng.random();
            let x = if upper_tail {
                -std_normal_quantile(qb + u * (qa - qb))
            } else {
                std_normal_quantile(pa + u * (pb - pa))
            };
            let x = x.clamp(a, b);
            let r = mu + s * x;
            let w = (r - mu).exp();
            sum_w += w;
            sum_ws += w * self.score_of_sample(r, mu);
        }
        let log_z = mu + (sum_w / samples as f64).ln();
        let dlog_z = sum_ws / sum_w;
        finite(Objective {
            log_z,
            value: mu - log_z,
            grad: 1.0 - dlog_z,
        })
    }

    /// Either estimator.
    pub fn evaluate<R: Rng>(
        &self,
        mu: f64,
        estimator: PartitionEstimator,
        rng: &mut R,
    ) -> Result<Objective> {
        match estimator {
            PartitionEstimator::MonteCarlo { samples } => self.monte_carlo(mu, samples, rng),
            PartitionEstimator::ClosedForm => self.closed_form(mu),
        }
    }
}

fn finite(o: Objective) -> Result<Objective> {
    for (field, v) in [("log_z", o.log_z), ("value", o.value), ("grad", o.grad)] {
        if !v.is_finite() {
            return Err(Error::NonFinite { what: field });
        }
    }
    Ok(o)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn quantile_inverts_cdf() {
        for &p in &[1e-10, 1e-4, 0.01, 0.2, 0.5, 0.77, 0.99, 1.0 - 1e-9] {
            let x = std_normal_quantile(p);
            assert!((std_normal_cdf(x) - p).abs() < 1e-12 * p.max(1e-3), "{p}");
        }
        assert!((std_normal_quantile(0.95) - 1.644_853_626_951_472).abs() < 1e-12);
    }

    #[test]
    fn untruncated_loss_is_minus_half_sigma_squared() {
        for &s in &[0.1, 0.55, 1.0, 2.5] {
            let f = InMaxEnt::new(s, f64::NEG_INFINITY, f64::INFINITY).unwrap();
            for &mu in &[-3.0, -0.2, 0.0, 0.7, 5.0] {
                let o = f.closed_form(mu).unwrap();
                assert!((o.value + 0.5 * s * s).abs() < 1e-14, "{s} {mu}");
                assert!(o.grad.abs() < 1e-14);
                // Monte Carlo agrees within its standard error.
                let mut rng = ChaCha8Rng::seed_from_u64(7);
                let mc = f.monte_carlo(mu, 200_000, &mut rng).unwrap();
                assert!(
                    (mc.value + 0.5 * s * s).abs() < 0.02 * (1.0 + s * s),
                    "{s} {mu}"
                );
            }
        }
    }

    #[test]
    fn closed_form_gradient_matches_finite_differences() {
        let f = InMaxEnt::default();
        for &mu in &[-0.95, -0.5, 0.0, 0.3, 0.9] {
            let h = 1e-6;
            let fd = (f.closed_form(mu + h).unwrap().value - f.closed_form(mu - h).unwrap().value)
                / (2.0 * h);
            let g = f.closed_form(mu).unwrap().grad;
            assert!((fd - g).abs() < 1e-7, "{mu}: fd {fd} vs {g}");
        }
    }

    #[test]
    fn monte_carlo_agrees_with_closed_form_and_finite_differences() {
        let f = InMaxEnt::default();
        for &mu in &[-0.8, -0.3, 0.0, 0.4, 0.85] {
            let exact = f.closed_form(mu).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(11);
            let mc = f.monte_carlo(mu, 400_000, &mut rng).unwrap();
            assert!((mc.log_z - exact.log_z).abs() < 2e-3, "{mu}");
            assert!(
                (mc.grad - exact.grad).abs() < 5e-3,
                "{mu}: {} vs {}",
                mc.grad,
                exact.grad
            );
            // Finite differences of the MC estimate with common random numbers.
            let h = 1e-4;
            let mut r1 = ChaCha8Rng::seed_from_u64(3);
            let mut r2 = ChaCha8Rng::seed_from_u64(3);
            let up = f.monte_carlo(mu + h, 400_000, &mut r1).unwrap().value;
            let down = f.monte_carlo(mu - h, 400_000, &mut r2).unwrap().value;
            let fd = (up - down) / (2.0 * h);
            assert!(
                (fd - exact.grad).abs() < 2e-2,
                "{mu}: fd {fd} vs {}",
                exact.grad
            );
        }
    }

    #[test]
    fn thesis_typo_gradient_differs() {
        // The printed eq. 3.9 (denominator sqrt(2 pi sigma0)) is not the derivative: the
        // corrected correction term integrates the log-density's derivative to zero.
        let f = InMaxEnt::default();
        let mu = 0.6;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 200_000;
        let (a, b) = f.bounds(mu);
        let (pa, pb) = (std_normal_cdf(a), std_normal_cdf(b));
        let mut mean = 0.0;
        for _ in 0..n {
            let u: f64 = rng.random();
            let r = mu + f.sigma0 * std_normal_quantile(pa + u * (pb - pa));
            mean += f.score_of_sample(r, mu);
        }
        mean /= n as f64;
        // Standard error ~ 1 / (sigma0 sqrt(n)) = 0.004.
        assert!(mean.abs() < 0.015, "E[d log p] = {mean}");
        // The printed form's correction term is off by sqrt(sigma0): its mean is far from 0.
        let term = (std_normal_pdf(b) - std_normal_pdf(a)) / normal_mass(a, b);
        let typo_bias = term / f.sigma0.sqrt() - term / f.sigma0;
        assert!(typo_bias.abs() > 0.1, "{typo_bias}");
    }

    #[test]
    fn confidence_mapping() {
        assert!((sigma0_from_confidence(0.9).unwrap() - 0.55).abs() < 1e-12);
        assert!(sigma0_from_confidence(0.99).unwrap() < 0.55);
        assert!(sigma0_from_confidence(0.5).unwrap() > 0.55);
        assert!(sigma0_from_confidence(1.0).is_err());
        assert!(InMaxEnt::new(0.0, -1.0, 1.0).is_err());
        assert!(InMaxEnt::new(0.5, 1.0, 1.0).is_err());
        assert!(InMaxEnt::default().closed_form(f64::NAN).is_err());
        assert!(InMaxEnt::default().closed_form(1.5).is_err());
    }

    proptest! {
        #[test]
        fn gradient_is_positive_and_finite(mu in -1.0f64..=1.0, s in 0.05f64..3.0) {
            // Raising the observed score always raises L on a bounded range.
            let f = InMaxEnt::new(s, -1.0, 1.0).unwrap();
            let o = f.closed_form(mu).unwrap();
            prop_assert!(o.grad > 0.0 && o.grad.is_finite());
            prop_assert!(o.value.is_finite());
        }
    }
}
