//! Inverse kinematics: damped least squares (Levenberg–Marquardt) on the effector's position
//! and, optionally, orientation, with joint limits and seeded random restarts.
//!
//! Each iteration solves `dq = J^T (J J^T + lambda^2 I)^-1 e` (Wampler 1986; Buss,
//! "Introduction to inverse kinematics with Jacobian transpose, pseudoinverse and damped
//! least squares methods", 2004, eq. 11), where `e = [p* - p; log(R* R^T)]` is the
//! base-frame pose error (position rows only for a position target). A step that does not
//! reduce the error is rejected and `lambda` doubled; an accepted one halves it. The step is
//! capped, and bounded joints are clamped into their limits after every step; continuous
//! joints are wrapped into `(-pi, pi]` in the result. The solver never runs more than
//! `(1 + restarts) * max_iterations` iterations.

use nalgebra::{Isometry3, Matrix3, Matrix6, Matrix6xX, Point3, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::chain::{Chain, isometry_is_finite};
use crate::error::{Error, Result};

/// What the effector must reach, in the base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum IkTarget {
    /// The effector origin at this point (any orientation).
    Position(Point3<f64>),
    /// The effector frame at this pose (`base_from_effector`).
    Pose(Isometry3<f64>),
}

/// Solver parameters; [`IkConfig::default`] documents the defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkConfig {
    /// Iterations per attempt (default 200).
    pub max_iterations: usize,
    /// Random restarts after the first attempt (default 16).
    pub restarts: usize,
    /// Initial damping `lambda` (default 0.05; in metres/radians of error).
    pub damping: f64,
    /// Convergence bound on the position error, m (default 1e-5).
    pub position_tolerance_m: f64,
    /// Convergence bound on the rotation error, rad (default 1e-4; ignored for a position
    /// target).
    pub rotation_tolerance_rad: f64,
    /// Largest change of any joint in one iteration, rad or m (default 0.3).
    pub max_step: f64,
    /// Seed of the restarts' random configurations (default 0).
    pub seed: u64,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            restarts: 16,
            damping: 0.05,
            position_tolerance_m: 1e-5,
            rotation_tolerance_rad: 1e-4,
            max_step: 0.3,
            seed: 0,
        }
    }
}

impl IkConfig {
    /// Checks every parameter's range.
    ///
    /// # Errors
    /// [`Error::Parameter`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        let positive = |field: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(Error::Parameter {
                    field,
                    value,
                    expected: "positive and finite",
                })
            }
        };
        if self.max_iterations == 0 {
            return Err(Error::Parameter {
                field: "max_iterations",
                value: 0.0,
                expected: "at least 1",
            });
        }
        positive("damping", self.damping)?;
        positive("position_tolerance_m", self.position_tolerance_m)?;
        positive("rotation_tolerance_rad", self.rotation_tolerance_rad)?;
        positive("max_step", self.max_step)
    }

    /// The same configuration with another restart seed.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
}

/// The solver's answer: the best configuration found and how good it is.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// The configuration (within limits; continuous joints in `(-pi, pi]`).
    pub q: Vec<f64>,
    /// Whether both errors are within the tolerances.
    pub converged: bool,
    /// Distance of the effector origin from the target, m.
    pub position_error_m: f64,
    /// Angle between the effector's and the target's orientation, rad (0 for a position
    /// target).
    pub rotation_error_rad: f64,
    /// Iterations run over all attempts.
    pub iterations: usize,
    /// Attempts started (the seed attempt counts as one).
    pub attempts: usize,
}

impl Chain {
    /// Solves the inverse kinematics of the effector (see the module docs).
    ///
    /// `initial` is the first attempt's start (e.g. the arm's current configuration; it must
    /// be within limits); without one, every attempt starts from a seeded random
    /// configuration. An unreachable target is not an error: the best attempt comes back
    /// with `converged == false`.
    ///
    /// ```
    /// use geotask_kinova::{IkConfig, IkTarget, gen3};
    /// let chain = gen3()?;
    /// let q_true = [0.3, 0.6, -0.2, 1.4, 0.1, 0.9, -0.4];
    /// let target = IkTarget::Pose(chain.base_from_effector(&q_true)?);
    /// let solution = chain.inverse(&target, None, &IkConfig::default())?;
    /// assert!(solution.converged);
    /// assert!(solution.position_error_m < 1e-4);
    /// # Ok::<(), geotask_kinova::Error>(())
    /// ```
    ///
    /// # Errors
    /// [`Error::Parameter`] for a bad config, [`Error::NonFinitePose`] for a non-finite
    /// target, [`Error::Length`] / [`Error::NonFinite`] / [`Error::OutOfLimits`] for a bad
    /// `initial`.
    pub fn inverse(
        &self,
        target: &IkTarget,
        initial: Option<&[f64]>,
        config: &IkConfig,
    ) -> Result<IkSolution> {
        config.validate()?;
        let finite = match target {
            IkTarget::Position(p) => p.iter().all(|v| v.is_finite()),
            IkTarget::Pose(pose) => isometry_is_finite(pose),
        };
        if !finite {
            return Err(Error::NonFinitePose { what: "IK target" });
        }
        if let Some(q) = initial {
            self.check_within_limits(q)?;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let mut best: Option<Attempt> = None;
        let mut iterations = 0;
        let mut attempts = 0;
        for attempt in 0..=config.restarts {
            let start = match (attempt, initial) {
                (0, Some(q)) => q.to_vec(),
                _ => self.random_configuration(&mut rng),
            };
            attempts += 1;
            let result = self.solve_from(start, target, config)?;
            iterations += result.iterations;
            let done = result.converged;
            if best.as_ref().is_none_or(|b| result.cost < b.cost) || done {
                best = Some(result);
            }
            if done {
                break;
            }
        }
        let Some(best) = best else {
            // restarts + 1 >= 1 attempts always run; this is unreachable in practice.
            return Err(Error::Parameter {
                field: "restarts",
                value: config.restarts as f64,
                expected: "at least one attempt",
            });
        };
        let mut q = best.q;
        for (value, joint) in q.iter_mut().zip(self.joints()) {
            if !joint.is_bounded() {
                *value = wrap_angle(*value);
            }
        }
        Ok(IkSolution {
            q,
            converged: best.converged,
            position_error_m: best.position_error_m,
            rotation_error_rad: best.rotation_error_rad,
            iterations,
            attempts,
        })
    }

    /// A uniformly random configuration within the limits (continuous joints in `[-pi, pi]`).
    pub fn random_configuration(&self, rng: &mut impl Rng) -> Vec<f64> {
        self.joints()
            .iter()
            .map(|j| {
                let lo = j.lower.max(-std::f64::consts::PI);
                let hi = j.upper.min(std::f64::consts::PI);
                if lo < hi {
                    rng.random_range(lo..=hi)
                } else {
                    lo
                }
            })
            .collect()
    }

    /// One damped-least-squares descent from `q`.
    fn solve_from(&self, mut q: Vec<f64>, target: &IkTarget, config: &IkConfig) -> Result<Attempt> {
        let mut jacobian = Matrix6xX::zeros(self.dof());
        let mut poses = vec![Isometry3::identity(); self.frames().len()];
        let effector = self.effector_index();
        let mut lambda = config.damping;
        let lambda_min = config.damping * 1e-3;
        let lambda_max = 1e3;
        self.forward_and_jacobian_into(&q, &mut poses, &mut jacobian)?;
        let mut error = pose_error(poses.get(effector), target);
        let mut iterations = 0;
        while iterations < config.max_iterations && !error.converged(config) {
            iterations += 1;
            let step = dls_step(&jacobian, &error, target, lambda, config.max_step);
            let candidate: Vec<f64> = q
                .iter()
                .zip(step.iter())
                .zip(self.joints())
                .map(|((value, delta), joint)| joint.clamp(value + delta))
                .collect();
            self.forward_into(&candidate, &mut poses)?;
            let candidate_error = pose_error(poses.get(effector), target);
            if candidate_error.cost() < error.cost() {
                q = candidate;
                error = candidate_error;
                lambda = (lambda * 0.5).max(lambda_min);
                self.jacobian_from_poses(&poses, effector, &mut jacobian)?;
            } else {
                lambda *= 2.0;
                if lambda > lambda_max {
                    break; // stuck (e.g. against a limit); let a restart try elsewhere
                }
            }
        }
        Ok(Attempt {
            converged: error.converged(config),
            cost: error.cost(),
            position_error_m: error.position.norm(),
            rotation_error_rad: error.rotation.norm(),
            q,
            iterations,
        })
    }
}

/// The outcome of one descent.
struct Attempt {
    q: Vec<f64>,
    converged: bool,
    cost: f64,
    position_error_m: f64,
    rotation_error_rad: f64,
    iterations: usize,
}

/// The base-frame error of the effector against the target.
struct PoseError {
    position: Vector3<f64>,
    rotation: Vector3<f64>,
}

impl PoseError {
    fn cost(&self) -> f64 {
        self.position.norm_squared() + self.rotation.norm_squared()
    }

    fn converged(&self, config: &IkConfig) -> bool {
        self.position.norm() <= config.position_tolerance_m
            && self.rotation.norm() <= config.rotation_tolerance_rad
    }
}

/// `e = [p* - p; log(R* R^T)]` (rotation part zero for a position target).
fn pose_error(base_from_effector: Option<&Isometry3<f64>>, target: &IkTarget) -> PoseError {
    let current = base_from_effector
        .copied()
        .unwrap_or_else(Isometry3::identity);
    let p = current.translation.vector;
    match target {
        IkTarget::Position(goal) => PoseError {
            position: goal.coords - p,
            rotation: Vector3::zeros(),
        },
        IkTarget::Pose(goal) => PoseError {
            position: goal.translation.vector - p,
            rotation: (goal.rotation * current.rotation.inverse()).scaled_axis(),
        },
    }
}

/// The damped-least-squares step, capped to `max_step` per joint.
fn dls_step(
    jacobian: &Matrix6xX<f64>,
    error: &PoseError,
    target: &IkTarget,
    lambda: f64,
    max_step: f64,
) -> Vec<f64> {
    let damping = lambda * lambda;
    let step: Vec<f64> = match target {
        IkTarget::Position(_) => {
            let linear = jacobian.fixed_rows::<3>(0);
            let a: Matrix3<f64> = linear * linear.transpose() + Matrix3::identity() * damping;
            let y = a
                .cholesky()
                .map_or_else(Vector3::zeros, |c| c.solve(&error.position));
            (linear.transpose() * y).iter().copied().collect()
        }
        IkTarget::Pose(_) => {
            let a: Matrix6<f64> = jacobian * jacobian.transpose() + Matrix6::identity() * damping;
            let e = Vector6::new(
                error.position.x,
                error.position.y,
                error.position.z,
                error.rotation.x,
                error.rotation.y,
                error.rotation.z,
            );
            let y = a.cholesky().map_or_else(Vector6::zeros, |c| c.solve(&e));
            (jacobian.transpose() * y).iter().copied().collect()
        }
    };
    let largest = step.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let scale = if largest > max_step {
        max_step / largest
    } else {
        1.0
    };
    step.into_iter().map(|v| v * scale).collect()
}

/// `angle` wrapped into `(-pi, pi]`.
pub(crate) fn wrap_angle(angle: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let wrapped = angle - two_pi * ((angle + std::f64::consts::PI) / two_pi).floor();
    if wrapped <= -std::f64::consts::PI {
        wrapped + two_pi
    } else {
        wrapped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gen3::gen3;

    #[test]
    fn round_trip_from_random_reachable_poses() {
        let chain = gen3().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(44);
        let config = IkConfig::default();
        for trial in 0..25 {
            let q_true = chain.random_configuration(&mut rng);
            let goal = chain.base_from_effector(&q_true).unwrap();
            let solution = chain
                .inverse(&IkTarget::Pose(goal), None, &config.with_seed(trial))
                .unwrap();
            assert!(solution.converged, "trial {trial}: {solution:?}");
            chain.check_within_limits(&solution.q).unwrap();
            let reached = chain.base_from_effector(&solution.q).unwrap();
            let dp = (reached.translation.vector - goal.translation.vector).norm();
            let dr = reached.rotation.angle_to(&goal.rotation);
            assert!(dp < 1e-4 && dr < 1e-3, "trial {trial}: {dp} m, {dr} rad");
            assert!((dp - solution.position_error_m).abs() < 1e-12);
        }
    }

    #[test]
    fn position_only_target_and_warm_start() {
        let chain = gen3().unwrap();
        let goal = Point3::new(0.45, 0.1, 0.35);
        let start = [0.0, 0.4, 0.0, 1.5, 0.0, 0.9, 0.0];
        let solution = chain
            .inverse(
                &IkTarget::Position(goal),
                Some(&start),
                &IkConfig::default(),
            )
            .unwrap();
        assert!(solution.converged, "{solution:?}");
        assert_eq!(solution.attempts, 1, "a close warm start needs no restart");
        let p = chain
            .base_from_effector(&solution.q)
            .unwrap()
            .translation
            .vector;
        assert!((p - goal.coords).norm() < 1e-4);
        assert_eq!(solution.rotation_error_rad, 0.0);
    }

    #[test]
    fn unreachable_target_reports_no_convergence_within_the_budget() {
        let chain = gen3().unwrap();
        let config = IkConfig {
            restarts: 3,
            max_iterations: 50,
            ..IkConfig::default()
        };
        let far = IkTarget::Position(Point3::new(3.0, 0.0, 0.5));
        let solution = chain.inverse(&far, None, &config).unwrap();
        assert!(!solution.converged);
        assert_eq!(solution.attempts, 4);
        assert!(solution.iterations <= 4 * 50);
        assert!(solution.position_error_m > 1.5);
        chain.check_within_limits(&solution.q).unwrap();
    }

    #[test]
    fn same_seed_same_answer() {
        let chain = gen3().unwrap();
        let goal = IkTarget::Position(Point3::new(0.3, -0.3, 0.6));
        let a = chain
            .inverse(&goal, None, &IkConfig::default().with_seed(9))
            .unwrap();
        let b = chain
            .inverse(&goal, None, &IkConfig::default().with_seed(9))
            .unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let chain = gen3().unwrap();
        let goal = IkTarget::Position(Point3::new(0.3, 0.0, 0.5));
        let nan = IkTarget::Position(Point3::new(f64::NAN, 0.0, 0.5));
        assert_eq!(
            chain.inverse(&nan, None, &IkConfig::default()).unwrap_err(),
            Error::NonFinitePose { what: "IK target" }
        );
        let bad = IkConfig {
            damping: -1.0,
            ..IkConfig::default()
        };
        assert!(matches!(
            chain.inverse(&goal, None, &bad).unwrap_err(),
            Error::Parameter {
                field: "damping",
                ..
            }
        ));
        assert!(matches!(
            chain
                .inverse(&goal, Some(&[0.0; 3]), &IkConfig::default())
                .unwrap_err(),
            Error::Length { .. }
        ));
        let outside = [0.0, 2.5, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert!(matches!(
            chain.inverse(&goal, Some(&outside), &IkConfig::default()).unwrap_err(),
            Error::OutOfLimits { joint, .. } if joint == "Actuator2"
        ));
    }

    #[test]
    fn wrap_angle_lands_in_the_half_open_interval() {
        use std::f64::consts::PI;
        for (angle, want) in [
            (0.0, 0.0),
            (PI, PI),
            (-PI, PI),
            (3.0 * PI, PI),
            (7.0, 7.0 - 2.0 * PI),
        ] {
            assert!((wrap_angle(angle) - want).abs() < 1e-12, "{angle}");
        }
    }
}
