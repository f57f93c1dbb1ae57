//! CoVGS-IL's own parameters (thesis 6.4.5, Algorithm 4): the alternation `N1` / `N2`, the
//! momentum `beta`, the similarity phase's step size and batch, with their defaults and
//! validation. VGS-IL's parameters ([`crate::VgsIlParams`]) drive the `N1` steps unchanged.

use crate::error::{Error, Result};

/// CoVGS-IL hyper-parameters (docs/DECISIONS.md §21, docs/LEARNING.md "CoVGS-IL").
///
/// The thesis gives none of these values (Algorithm 4 names `N1`, `N2` and `beta in (0, 1)`
/// only). Defaults: `n1 = 10` VGS-IL steps per round (about one demo of 40 transitions at
/// batch 4 between two similarity phases), `n2 = 2` similarity steps, `momentum = 0.8` (each
/// round moves `theta` a fifth of the way to `theta_sim`), `sim_weight = 1` (the similarity
/// phase's Adam learning rate is `sim_weight` times VGS-IL's) and `sim_batch = 4` phase-paired
/// frame pairs per similarity step. Measured only on the synthetic category of the tests and
/// the simulator's hammers (docs/LEARNING.md).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CovgsParams {
    /// `N1`: VGS-IL optimiser steps (windows of transitions, as [`crate::train`]'s steps) per
    /// round, `1..=100000`.
    pub n1: usize,
    /// `N2`: similarity steps on `T_sim` per round, `0..=100000` (0: no similarity phase,
    /// VGS-IL on the pooled demos — the ablation).
    pub n2: usize,
    /// `beta` of the momentum update `theta <- beta theta + (1 - beta) theta_sim`, in `(0, 1)`.
    pub momentum: f64,
    /// The similarity loss's weight, as a step size: `T_sim`'s Adam runs at `sim_weight` times
    /// VGS-IL's learning rate (Adam is invariant to a constant factor on its loss, so a weight
    /// on `L_sim` acts only through the step), in `(0, 100]`.
    pub sim_weight: f64,
    /// Frame pairs (of two different objects at the same normalised task phase) per
    /// similarity step, `1..=256`.
    pub sim_batch: usize,
}

impl Default for CovgsParams {
    fn default() -> Self {
        Self {
            n1: 10,
            n2: 2,
            momentum: 0.8,
            sim_weight: 1.0,
            sim_batch: 4,
        }
    }
}

impl CovgsParams {
    /// Rejects values outside the documented ranges (non-finite included).
    pub fn validate(&self) -> Result<()> {
        let out = |field: &'static str, value: f64, expected: &'static str| {
            Err(Error::OutOfRange {
                field,
                value,
                expected,
            })
        };
        if !(1..=100_000).contains(&self.n1) {
            return out("n1", self.n1 as f64, "1..=100000");
        }
        if self.n2 > 100_000 {
            return out("n2", self.n2 as f64, "0..=100000");
        }
        if !(self.momentum.is_finite() && self.momentum > 0.0 && self.momentum < 1.0) {
            return out("momentum", self.momentum, "in (0, 1)");
        }
        if !(self.sim_weight.is_finite() && self.sim_weight > 0.0 && self.sim_weight <= 100.0) {
            return out("sim_weight", self.sim_weight, "in (0, 100]");
        }
        if !(1..=256).contains(&self.sim_batch) {
            return out("sim_batch", self.sim_batch as f64, "1..=256");
        }
        Ok(())
    }
}
