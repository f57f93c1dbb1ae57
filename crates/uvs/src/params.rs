//! Controller parameters and arm limits: validated at construction, defaults documented.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// The gain `lambda` of eq. 7.5 as a function of the error norm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Gain {
    /// The same gain everywhere.
    Constant {
        /// `lambda` (1/s).
        lambda: f64,
    },
    /// Large far from the goal, small near it:
    /// `lambda(e) = near + (far - near) (1 - exp(-|e| / scale))`.
    Adaptive {
        /// Gain at zero error (1/s).
        near: f64,
        /// Gain for large errors (1/s).
        far: f64,
        /// Error norm (normalised image units) over which the gain rises.
        scale: f64,
    },
}

impl Gain {
    /// The gain at error norm `norm`.
    pub fn at(&self, norm: f64) -> f64 {
        match *self {
            Self::Constant { lambda } => lambda,
            Self::Adaptive { near, far, scale } => {
                near + (far - near) * (1.0 - (-norm / scale).exp())
            }
        }
    }

    fn validate(&self) -> Result<()> {
        let positive = |field, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidParam {
                    field,
                    value: v,
                    expected: "finite and > 0",
                })
            }
        };
        match *self {
            Self::Constant { lambda } => positive("gain.lambda", lambda),
            Self::Adaptive { near, far, scale } => {
                positive("gain.near", near)?;
                positive("gain.far", far)?;
                positive("gain.scale", scale)
            }
        }
    }
}

/// What the observation vector means.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Objective {
    /// A signed task error to drive to zero: `q_dot = -lambda J^+ E` (eq. 7.5).
    Error,
    /// A task-relevance change vector `dz` of the last transition, to maximise:
    /// `q_dot = lambda J^+ r_max` with `r_max = [1, ..., 1]` (eq. 3.10, Algorithm 2).
    /// Re-estimation when every entry of `dz` is at or below `threshold`.
    Relevance {
        /// `r_thres` of Algorithm 2 (per entry).
        threshold: f64,
        /// The step's scale (`q_dot = s lambda J^+ r_max`, `s` in `(0, 1]`) halves after a
        /// transition whose mean relevance is negative and grows by a quarter after one whose
        /// mean is positive; once it falls below this the controller stops, converged: no
        /// step along the Jacobian's best direction advances the task any more (the
        /// relevance's maximum, where `J^+ r_max` overshoots from either side). Algorithm 2
        /// has no stop of its own (a person judged the trial); docs/UVS.md "Chapter 3".
        /// Default 1/32 (five halvings).
        #[serde(default = "default_min_step_scale")]
        min_step_scale: f64,
    },
}

/// Parameters of [`crate::UvsController`]. Build with [`UvsParams::new`] and adjust the public
/// fields; the controller validates them (and the arm limits) at construction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UvsParams {
    /// The joints the controller moves (indices into the arm's joints). The thesis used 4
    /// for hammering. No default: chosen per task.
    pub joints: Vec<usize>,
    /// Control period (s). Default 1/30 (the camera rate).
    pub dt_secs: f64,
    /// Gain. Default adaptive: 0.8 1/s near the goal, 2.0 1/s far from it, scale 0.1.
    pub gain: Gain,
    /// Broyden step `alpha` of eq. 7.7, in (0, 1]. Default 0.3.
    pub broyden_alpha: f64,
    /// Damping `mu` of the pseudo-inverse (normalised units per rad). Default 0.01.
    pub damping: f64,
    /// Exploratory joint motion per probe (rad), eq. 7.6. Default 0.04.
    pub exploration_step_rad: f64,
    /// Re-estimate when the Jacobian's condition number exceeds this. Default 200.
    pub condition_bound: f64,
    /// Re-estimate when the error norm grew this many consecutive steps. Default 8.
    pub growth_steps: usize,
    /// Stop (diverged) when the error norm exceeds this multiple of the first servoing error
    /// norm (or of 0.1, whichever is larger). Default 3.
    pub divergence_ratio: f64,
    /// Re-estimate when a controlled joint comes within this of a position limit and the
    /// command pushes towards it (rad). Default 0.05.
    pub joint_limit_margin_rad: f64,
    /// Broyden updates are skipped for joint motions smaller than this (rad): below it the
    /// observed error change is mostly image noise. Default 2e-3 (about 1 mm at the tool).
    pub min_update_step_rad: f64,
    /// Stop after this many re-estimations. Default 10.
    pub max_reestimations: usize,
    /// What the observation means. Default [`Objective::Error`].
    pub objective: Objective,
    /// Exponential smoothing of the servoed error, `e_f <- a e_f + (1 - a) e`, in [0, 1)
    /// (0: none). The command and the Broyden update both see `e_f`; exploration sees the raw
    /// error, and the filter restarts after each. The estimate is predicted from the Jacobian
    /// and the joints' motion before it is corrected, so the filter adds no lag for Broyden to
    /// mistake for a Jacobian error. Default 0.8: hammering's LL row on the short hammer-head
    /// edge under 1 px noise went from 30% to 85% of 20 trials (seed 99: 100%); without noise
    /// hammering, insertion, sorting and screwing stay at 20/20 (the fault campaign's `none`
    /// cells, docs/UVS.md "Faults"); 0.9 gave 90% with slower convergence.
    #[serde(default = "default_error_smoothing")]
    pub error_smoothing: f64,
    /// The controller stops, converged, once every row of the servoed error has stayed
    /// within this (normalised units: 0.02 is 5.8 px at 580x580, or about 1.1 degrees for an
    /// LL sine) for [`converged_frames`](Self::converged_frames) consecutive servo steps in
    /// which the error norm fell by less than [`converged_fall`](Self::converged_fall) of
    /// itself: the image error is small and the controller no longer reduces it, so the arm
    /// rests instead of hunting noise until a timeout. A noise-free approach keeps falling
    /// (geometrically, by two thirds every 45 steps at the near gain) and is not stopped.
    /// Default 0.02, below the success bound (20 px, 0.069). The same bound, window and fall
    /// are also applied to the window's *mean* error (settled within the noise, `settle.rs`:
    /// under 2 px noise single rows keep leaving the bound at rest; docs/UVS.md "Faults").
    #[serde(default = "default_converged_error")]
    pub converged_error: f64,
    /// See [`converged_error`](Self::converged_error). Default 45 (1.5 s at 30 Hz): with 15,
    /// 2 px noise stopped 5 of 20 sorting trials (3 of screwing) that were still closing in
    /// on the goal; with 45 all 20 succeed (`cargo xtask servo --task sorting --noise-px 2
    /// --converged-frames N`).
    #[serde(default = "default_converged_frames")]
    pub converged_frames: usize,
    /// See [`converged_error`](Self::converged_error), in [0, 1). Default 0.1.
    #[serde(default = "default_converged_fall")]
    pub converged_fall: f64,
    /// The safety envelope (rad): the controller stops ([`StopReason::Excursion`]) rather
    /// than command a controlled joint farther than this from where it started. Model-free
    /// (joint readings only); a real cell sets it from its workspace. Default 1.0 rad: see
    /// [`DEFAULT_MAX_EXCURSION_RAD`].
    ///
    /// [`StopReason::Excursion`]: crate::controller::StopReason::Excursion
    #[serde(default = "default_max_excursion_rad")]
    pub max_excursion_rad: f64,
    /// The controller stops ([`StopReason::NoProgress`]) after this many servo steps without
    /// a new best error norm (1% below the best so far). Default 150 (5 s at 30 Hz): the
    /// oracle's successful trials reach the goal in a median of 67-114.5 steps per fault cell
    /// (`cargo xtask faults`), their norm falling all the way; a loop hunting a wrong or lost pair then rests instead of wandering until
    /// the step budget (docs/UVS.md "Faults").
    ///
    /// [`StopReason::NoProgress`]: crate::controller::StopReason::NoProgress
    #[serde(default = "default_stall_frames")]
    pub stall_frames: usize,
}

/// The default of [`Objective::Relevance`]'s `min_step_scale`.
pub fn default_min_step_scale() -> f64 {
    1.0 / 32.0
}

/// The default of [`UvsParams::max_excursion_rad`] (also for settings saved before it
/// existed): the oracle's successful trials move a controlled joint at most 0.51 rad from its
/// start without noise and 0.82 rad under 2 px noise (every robot task, both start
/// protocols, 20 trials each; docs/UVS.md "Faults"), the starts at most 0.45 rad a joint.
pub const DEFAULT_MAX_EXCURSION_RAD: f64 = 1.0;

fn default_stall_frames() -> usize {
    150
}

fn default_max_excursion_rad() -> f64 {
    DEFAULT_MAX_EXCURSION_RAD
}

fn default_converged_fall() -> f64 {
    0.1
}

fn default_converged_error() -> f64 {
    0.02
}

fn default_converged_frames() -> usize {
    45
}

/// The default of [`UvsParams::error_smoothing`] (also for settings saved before it existed).
fn default_error_smoothing() -> f64 {
    0.8
}

impl UvsParams {
    /// Defaults (documented on each field) for the given controlled joints.
    pub fn new(joints: Vec<usize>) -> Self {
        Self {
            joints,
            dt_secs: 1.0 / 30.0,
            gain: Gain::Adaptive {
                near: 0.8,
                far: 2.0,
                scale: 0.1,
            },
            broyden_alpha: 0.3,
            damping: 0.01,
            exploration_step_rad: 0.04,
            condition_bound: 200.0,
            growth_steps: 8,
            divergence_ratio: 3.0,
            joint_limit_margin_rad: 0.05,
            min_update_step_rad: 2e-3,
            max_reestimations: 10,
            objective: Objective::Error,
            error_smoothing: 0.8,
            converged_error: default_converged_error(),
            converged_frames: default_converged_frames(),
            converged_fall: default_converged_fall(),
            max_excursion_rad: DEFAULT_MAX_EXCURSION_RAD,
            stall_frames: default_stall_frames(),
        }
    }

    /// Checks every field against `joints_on_arm`.
    pub fn validate(&self, joints_on_arm: usize) -> Result<()> {
        if self.joints.is_empty() {
            return Err(Error::InvalidParam {
                field: "joints",
                value: 0.0,
                expected: "at least one joint",
            });
        }
        for (k, &j) in self.joints.iter().enumerate() {
            if j >= joints_on_arm {
                return Err(Error::UnknownJoint {
                    joint: j,
                    joints: joints_on_arm,
                });
            }
            if self.joints[..k].contains(&j) {
                return Err(Error::InvalidParam {
                    field: "joints",
                    value: j as f64,
                    expected: "each joint once",
                });
            }
        }
        let check = |field, v: f64, ok: bool, expected| {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err(Error::InvalidParam {
                    field,
                    value: v,
                    expected,
                })
            }
        };
        check("dt_secs", self.dt_secs, self.dt_secs > 0.0, "> 0")?;
        check(
            "error_smoothing",
            self.error_smoothing,
            (0.0..1.0).contains(&self.error_smoothing),
            "in [0, 1)",
        )?;
        self.gain.validate()?;
        check(
            "broyden_alpha",
            self.broyden_alpha,
            self.broyden_alpha > 0.0 && self.broyden_alpha <= 1.0,
            "in (0, 1]",
        )?;
        check("damping", self.damping, self.damping >= 0.0, ">= 0")?;
        check(
            "exploration_step_rad",
            self.exploration_step_rad,
            self.exploration_step_rad > 0.0,
            "> 0",
        )?;
        check(
            "condition_bound",
            self.condition_bound,
            self.condition_bound > 1.0,
            "> 1",
        )?;
        check(
            "growth_steps",
            self.growth_steps as f64,
            self.growth_steps >= 1,
            ">= 1",
        )?;
        check(
            "divergence_ratio",
            self.divergence_ratio,
            self.divergence_ratio > 1.0,
            "> 1",
        )?;
        check(
            "joint_limit_margin_rad",
            self.joint_limit_margin_rad,
            self.joint_limit_margin_rad >= 0.0,
            ">= 0",
        )?;
        check(
            "min_update_step_rad",
            self.min_update_step_rad,
            self.min_update_step_rad > 0.0,
            "> 0",
        )?;
        check(
            "converged_error",
            self.converged_error,
            self.converged_error >= 0.0,
            ">= 0",
        )?;
        check(
            "converged_fall",
            self.converged_fall,
            (0.0..1.0).contains(&self.converged_fall),
            "in [0, 1)",
        )?;
        check(
            "converged_frames",
            self.converged_frames as f64,
            self.converged_frames >= 1,
            ">= 1",
        )?;
        check(
            "max_excursion_rad",
            self.max_excursion_rad,
            self.max_excursion_rad > self.exploration_step_rad,
            "> exploration_step_rad (a probe must fit inside the envelope)",
        )?;
        check(
            "stall_frames",
            self.stall_frames as f64,
            self.stall_frames >= 1,
            ">= 1",
        )?;
        if let Objective::Relevance {
            threshold,
            min_step_scale,
        } = self.objective
        {
            if !(min_step_scale > 0.0 && min_step_scale < 1.0) {
                return Err(Error::InvalidParam {
                    field: "objective.min_step_scale",
                    value: min_step_scale,
                    expected: "in (0, 1)",
                });
            }
            check("objective.threshold", threshold, true, "finite")?;
        }
        Ok(())
    }
}

/// The arm's limits, per joint: position `[lower, upper]` (rad; `None` for a continuous
/// joint) and speed (rad/s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmLimits {
    position_rad: Vec<Option<[f64; 2]>>,
    speed_rad_per_sec: Vec<f64>,
}

impl ArmLimits {
    /// Checked limits: equal lengths, finite, `lower < upper`, speeds `> 0`.
    pub fn new(position_rad: Vec<Option<[f64; 2]>>, speed_rad_per_sec: Vec<f64>) -> Result<Self> {
        if position_rad.len() != speed_rad_per_sec.len() || position_rad.is_empty() {
            return Err(Error::Dimension {
                field: "speed limits",
                expected: position_rad.len(),
                actual: speed_rad_per_sec.len(),
            });
        }
        for (j, s) in speed_rad_per_sec.iter().enumerate() {
            if !(s.is_finite() && *s > 0.0) {
                return Err(Error::InvalidParam {
                    field: "speed limit",
                    value: *s,
                    expected: "finite and > 0",
                });
            }
            if let Some([lo, hi]) = position_rad[j]
                && !(lo.is_finite() && hi.is_finite() && lo < hi)
            {
                return Err(Error::InvalidParam {
                    field: "position limit",
                    value: lo,
                    expected: "finite lower < upper",
                });
            }
        }
        Ok(Self {
            position_rad,
            speed_rad_per_sec,
        })
    }

    /// Number of joints.
    pub fn joints(&self) -> usize {
        self.speed_rad_per_sec.len()
    }

    /// Position limits of joint `j`.
    pub fn position(&self, j: usize) -> Option<[f64; 2]> {
        self.position_rad.get(j).copied().flatten()
    }

    /// Speed limit of joint `j` (rad/s).
    pub fn speed(&self, j: usize) -> f64 {
        self.speed_rad_per_sec.get(j).copied().unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_bad_values_are_rejected() {
        assert!(UvsParams::new(vec![0, 1, 3]).validate(7).is_ok());
        assert!(matches!(
            UvsParams::new(vec![0, 9]).validate(7),
            Err(Error::UnknownJoint { joint: 9, .. })
        ));
        assert!(UvsParams::new(vec![]).validate(7).is_err());
        assert!(UvsParams::new(vec![1, 1]).validate(7).is_err());
        let mut p = UvsParams::new(vec![0]);
        p.broyden_alpha = 1.5;
        assert!(matches!(
            p.validate(7),
            Err(Error::InvalidParam {
                field: "broyden_alpha",
                ..
            })
        ));
        let mut p = UvsParams::new(vec![0]);
        p.gain = Gain::Constant { lambda: f64::NAN };
        assert!(p.validate(7).is_err());
        let mut p = UvsParams::new(vec![0]);
        p.dt_secs = 0.0;
        assert!(p.validate(7).is_err());
    }

    #[test]
    fn adaptive_gain_is_large_far_small_near() {
        let g = Gain::Adaptive {
            near: 0.2,
            far: 1.0,
            scale: 0.1,
        };
        assert!((g.at(0.0) - 0.2).abs() < 1e-12);
        assert!(g.at(1.0) > 0.99);
        assert!(g.at(0.05) < g.at(0.2));
    }

    #[test]
    fn limits_are_checked() {
        assert!(ArmLimits::new(vec![None, Some([-1.0, 1.0])], vec![0.8, 0.8]).is_ok());
        assert!(ArmLimits::new(vec![None], vec![0.8, 0.8]).is_err());
        assert!(ArmLimits::new(vec![Some([1.0, -1.0])], vec![0.8]).is_err());
        assert!(ArmLimits::new(vec![None], vec![0.0]).is_err());
    }
}
