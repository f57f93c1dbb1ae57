//! The "settled within the noise" convergence test: the mean of the servoed error over a
//! window of servo steps (docs/UVS.md "Stopping rules").
//!
//! The per-frame test of [`StopReason::Converged`](crate::controller::StopReason::Converged)
//! asks every row to stay within `converged_error` in every frame of the window. Under pixel
//! noise (2 px on four points) a loop resting at a zero keeps single rows outside that bound
//! although the error no longer falls, so it hunted until the step budget (the fault
//! campaign's learned runaways, docs/journal/runaways.md). Averaging `n` frames divides the
//! noise by `sqrt(n)`: this test asks the *window's mean* of every row to be within the bound
//! and the mean norm of the window's second half to have fallen by less than `fall` of the
//! first half's. A noise-free approach falls geometrically (by two thirds every 45 steps at
//! the near gain) and is not stopped; a noisy one resting within the bound is.

use std::collections::VecDeque;

use nalgebra::DVector;

/// The last `len` servoed errors (all of one row count).
#[derive(Debug, Clone, Default)]
pub(crate) struct SettleWindow {
    errors: VecDeque<DVector<f64>>,
}

impl SettleWindow {
    /// Forgets every error (exploration, a re-selected feature).
    pub(crate) fn clear(&mut self) {
        self.errors.clear();
    }

    /// Adds the step's error, keeping the last `len`; returns whether the window is full
    /// (`len` >= 2), every row of its mean is within `bound`, and the mean norm of its second
    /// half is at least `1 - fall` times its first half's.
    ///
    /// Precondition: every error pushed since the last [`clear`](Self::clear) has the same
    /// length (the controller checks the row count on every observation).
    pub(crate) fn push_and_test(
        &mut self,
        error: &DVector<f64>,
        len: usize,
        bound: f64,
        fall: f64,
    ) -> bool {
        if self.errors.front().is_some_and(|e| e.len() != error.len()) {
            self.errors.clear();
        }
        self.errors.push_back(error.clone());
        while self.errors.len() > len {
            self.errors.pop_front();
        }
        if len < 2 || self.errors.len() < len {
            return false;
        }
        let mean = mean(self.errors.iter());
        if mean.amax() > bound {
            return false;
        }
        let half = len / 2;
        let first = mean_norm(self.errors.iter().take(half));
        let second = mean_norm(self.errors.iter().skip(len - half));
        second >= (1.0 - fall) * first
    }
}

fn mean<'a>(errors: impl ExactSizeIterator<Item = &'a DVector<f64>>) -> DVector<f64> {
    let n = errors.len().max(1) as f64;
    let mut sum: Option<DVector<f64>> = None;
    for e in errors {
        match &mut sum {
            Some(s) => *s += e,
            None => sum = Some(e.clone()),
        }
    }
    sum.map(|s| s / n).unwrap_or_else(|| DVector::zeros(0))
}

fn mean_norm<'a>(errors: impl Iterator<Item = &'a DVector<f64>>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for e in errors {
        sum += e.norm();
        n += 1;
    }
    if n == 0 { 0.0 } else { sum / n as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: &[f64]) -> DVector<f64> {
        DVector::from_column_slice(x)
    }

    #[test]
    fn noise_around_a_small_error_settles() {
        let mut w = SettleWindow::default();
        // Rows jump to +-0.03 (outside 0.02 in every other frame) around a mean of 0.005.
        let mut settled = false;
        for k in 0..45 {
            let s = if k % 2 == 0 { 1.0 } else { -1.0 };
            settled = w.push_and_test(&v(&[0.005 + 0.03 * s, -0.005 - 0.03 * s]), 45, 0.02, 0.1);
        }
        assert!(settled);
    }

    #[test]
    fn a_falling_error_or_a_large_one_does_not_settle() {
        let mut w = SettleWindow::default();
        let mut settled = false;
        for k in 0..45 {
            // Geometric fall by two thirds over the window: still converging.
            let e = 0.019 * (1.0f64 / 3.0).powf(f64::from(k) / 45.0);
            settled |= w.push_and_test(&v(&[e, 0.0]), 45, 0.02, 0.1);
        }
        assert!(!settled);
        let mut w = SettleWindow::default();
        for _ in 0..60 {
            settled |= w.push_and_test(&v(&[0.03, 0.0]), 45, 0.02, 0.1);
        }
        assert!(!settled);
    }

    #[test]
    fn not_before_the_window_is_full_and_clear_restarts_it() {
        let mut w = SettleWindow::default();
        for _ in 0..44 {
            assert!(!w.push_and_test(&v(&[0.0]), 45, 0.02, 0.1));
        }
        w.clear();
        for _ in 0..44 {
            assert!(!w.push_and_test(&v(&[0.0]), 45, 0.02, 0.1));
        }
        assert!(w.push_and_test(&v(&[0.0]), 45, 0.02, 0.1));
    }
}
