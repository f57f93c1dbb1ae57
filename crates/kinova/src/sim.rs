//! A deterministic joint-velocity-controlled simulated arm with the real arm's interface:
//! a velocity command is held for one control period (the camera's 1/30 s by default) and
//! integrated in 1 kHz substeps (the Gen3's low-level rate), clamped to the speed limits
//! and stopped at the position limits, with every clamping reported. A held tool is an
//! `effector_from_tool` grasp offset that can change per trial.
//!
//! Integration is explicit Euler on joint positions, exact for a piecewise-constant
//! velocity; with an acceleration limit the velocity ramps towards the command by at most
//! `a * dt` per substep. No dynamics, no gravity: the real arm's velocity controller is
//! assumed to track the (limited) command.

use nalgebra::Isometry3;

use crate::chain::{Chain, check_joint_vector, isometry_is_finite};
use crate::error::{Error, Result};

/// How a command above a joint's speed limit is limited.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SpeedLimitMode {
    /// Scale the whole command by one factor so every joint is within its limit: keeps the
    /// direction of motion in joint space (the default; what a servoing controller expects).
    #[default]
    ScaleUniformly,
    /// Clamp each joint to its own limit independently.
    ClampPerJoint,
}

/// Parameters of the simulated arm; [`SimArmConfig::default`] documents the defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimArmConfig {
    /// How long one [`SimArm::step`] holds its command, s (default 1/30: one camera frame).
    pub control_period_secs: f64,
    /// Integration substep, s (default 0.001: the Gen3's 1 kHz low-level loop).
    pub substep_secs: f64,
    /// How over-limit speeds are limited (default [`SpeedLimitMode::ScaleUniformly`]).
    pub speed_limit_mode: SpeedLimitMode,
    /// Joint acceleration limit, rad/s² (default `None`: the velocity follows the command
    /// at once; the published figures give no acceleration limit).
    pub acceleration_limit: Option<f64>,
}

impl Default for SimArmConfig {
    fn default() -> Self {
        Self {
            control_period_secs: 1.0 / 30.0,
            substep_secs: 0.001,
            speed_limit_mode: SpeedLimitMode::ScaleUniformly,
            acceleration_limit: None,
        }
    }
}

impl SimArmConfig {
    /// Checks every parameter's range.
    ///
    /// # Errors
    /// [`Error::Parameter`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        check_duration("control_period_secs", self.control_period_secs)?;
        check_duration("substep_secs", self.substep_secs)?;
        if let Some(a) = self.acceleration_limit
            && !(a.is_finite() && a > 0.0)
        {
            return Err(Error::Parameter {
                field: "acceleration_limit",
                value: a,
                expected: "positive and finite",
            });
        }
        Ok(())
    }
}

fn check_duration(field: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 && value <= 60.0 {
        Ok(())
    } else {
        Err(Error::Parameter {
            field,
            value,
            expected: "in (0, 60] seconds",
        })
    }
}

/// What one step did, so a controller (and its safety checks) can see every clamping.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    /// The command as given, rad/s.
    pub commanded: Vec<f64>,
    /// The command after the speed limits, rad/s (what the arm tried to follow).
    pub limited: Vec<f64>,
    /// The factor applied to the whole command in [`SpeedLimitMode::ScaleUniformly`]
    /// (1 when nothing was over the limit).
    pub speed_scale: f64,
    /// Per joint: the command exceeded the joint's speed limit.
    pub speed_clamped: Vec<bool>,
    /// Per joint: the joint reached a position limit during the step and was stopped there.
    pub position_clamped: Vec<bool>,
    /// Simulated time advanced, s.
    pub duration_secs: f64,
    /// Substeps integrated.
    pub substeps: usize,
}

impl StepReport {
    /// Whether any speed or position clamping happened.
    pub fn clamped(&self) -> bool {
        self.speed_clamped
            .iter()
            .chain(&self.position_clamped)
            .any(|&c| c)
    }
}

/// The simulated arm: joint state, velocity commands, limits, and a held tool.
///
/// ```
/// use geotask_kinova::{SimArm, SimArmConfig, gen3};
/// let start = [0.0, 0.4, 0.0, 1.5, 0.0, 0.9, 0.0];
/// let mut arm = SimArm::new(gen3()?, &start, SimArmConfig::default())?;
/// let report = arm.step(&[2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])?; // joint 1 at 2 rad/s
/// assert!(report.speed_clamped[0]); // the limit is 0.8727 rad/s
/// assert!((arm.q()[0] - 0.8727 / 30.0).abs() < 1e-12);
/// assert!(arm.step(&[f64::NAN; 7]).is_err()); // refused, and the arm does not move
/// # Ok::<(), geotask_kinova::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct SimArm {
    chain: Chain,
    config: SimArmConfig,
    q: Vec<f64>,
    qd: Vec<f64>,
    time_secs: f64,
    effector_from_tool: Isometry3<f64>,
}

impl SimArm {
    /// An arm at rest at `q` (within limits), holding no tool (identity grasp offset).
    ///
    /// # Errors
    /// [`Error::Parameter`] for a bad config; [`Error::Length`], [`Error::NonFinite`] or
    /// [`Error::OutOfLimits`] for a bad `q`.
    pub fn new(chain: Chain, q: &[f64], config: SimArmConfig) -> Result<Self> {
        config.validate()?;
        chain.check_within_limits(q)?;
        let dof = chain.dof();
        Ok(Self {
            chain,
            config,
            q: q.to_vec(),
            qd: vec![0.0; dof],
            time_secs: 0.0,
            effector_from_tool: Isometry3::identity(),
        })
    }

    /// The kinematic chain.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// The configuration.
    pub fn config(&self) -> &SimArmConfig {
        &self.config
    }

    /// Joint positions, rad.
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// Joint velocities at the end of the last substep, rad/s.
    pub fn qd(&self) -> &[f64] {
        &self.qd
    }

    /// Simulated time since construction, s.
    pub fn time_secs(&self) -> f64 {
        self.time_secs
    }

    /// Puts the arm at rest at `q` (a start pose for a trial).
    ///
    /// # Errors
    /// As [`SimArm::new`]; on error the state is unchanged.
    pub fn set_configuration(&mut self, q: &[f64]) -> Result<()> {
        self.chain.check_within_limits(q)?;
        self.q.copy_from_slice(q);
        self.qd.fill(0.0);
        Ok(())
    }

    /// Grasps a tool at `effector_from_tool` (the per-trial grasp offset).
    ///
    /// # Errors
    /// [`Error::NonFinitePose`]; on error the grasp is unchanged.
    pub fn set_grasp(&mut self, effector_from_tool: Isometry3<f64>) -> Result<()> {
        if !isometry_is_finite(&effector_from_tool) {
            return Err(Error::NonFinitePose {
                what: "grasp offset effector_from_tool",
            });
        }
        self.effector_from_tool = effector_from_tool;
        Ok(())
    }

    /// The grasp offset of the held tool.
    pub fn effector_from_tool(&self) -> Isometry3<f64> {
        self.effector_from_tool
    }

    /// Every link frame's pose in the base frame ([`Chain::forward`]).
    ///
    /// # Errors
    /// None for a state reached through this type's methods (always finite, within limits).
    pub fn link_poses(&self) -> Result<Vec<Isometry3<f64>>> {
        self.chain.forward(&self.q)
    }

    /// The effector's pose in the base frame.
    ///
    /// # Errors
    /// As [`SimArm::link_poses`].
    pub fn base_from_effector(&self) -> Result<Isometry3<f64>> {
        self.chain.base_from_effector(&self.q)
    }

    /// The held tool's pose in the base frame: `base_from_effector * effector_from_tool`.
    ///
    /// # Errors
    /// As [`SimArm::link_poses`].
    pub fn base_from_tool(&self) -> Result<Isometry3<f64>> {
        Ok(self.base_from_effector()? * self.effector_from_tool)
    }

    /// Zero velocity at once (the safety stop); the position is kept.
    pub fn stop(&mut self) {
        self.qd.fill(0.0);
    }

    /// Holds the joint-velocity command `qd_command` (rad/s) for one control period.
    ///
    /// # Errors
    /// [`Error::Length`] or [`Error::NonFinite`] naming the joint: the command is refused
    /// and the arm does not move (nor does time advance).
    pub fn step(&mut self, qd_command: &[f64]) -> Result<StepReport> {
        self.step_for(qd_command, self.config.control_period_secs)
    }

    /// Holds `qd_command` for `duration_secs`, integrated in substeps of
    /// [`SimArmConfig::substep_secs`] (the last one shorter if the duration is not a
    /// multiple).
    ///
    /// # Errors
    /// As [`SimArm::step`], and [`Error::Parameter`] for a duration outside (0, 60] s.
    pub fn step_for(&mut self, qd_command: &[f64], duration_secs: f64) -> Result<StepReport> {
        check_joint_vector(self.chain.joints(), qd_command, "velocity command")?;
        check_duration("duration_secs", duration_secs)?;
        let joints = self.chain.joints();
        let over: Vec<bool> = joints
            .iter()
            .zip(qd_command)
            .map(|(j, &v)| v.abs() > j.velocity_limit)
            .collect();
        let (limited, speed_scale): (Vec<f64>, f64) = match self.config.speed_limit_mode {
            SpeedLimitMode::ScaleUniformly => {
                let scale = joints
                    .iter()
                    .zip(qd_command)
                    .map(|(j, &v)| {
                        if v.abs() > j.velocity_limit {
                            j.velocity_limit / v.abs()
                        } else {
                            1.0
                        }
                    })
                    .fold(1.0_f64, f64::min);
                (qd_command.iter().map(|v| v * scale).collect(), scale)
            }
            SpeedLimitMode::ClampPerJoint => (
                joints
                    .iter()
                    .zip(qd_command)
                    .map(|(j, &v)| v.clamp(-j.velocity_limit, j.velocity_limit))
                    .collect(),
                1.0,
            ),
        };
        let dt = self.config.substep_secs;
        let ratio = duration_secs / dt;
        // Tolerate the rounding of e.g. (1/30) / 0.001 so a whole number of substeps is not
        // followed by a vanishing partial one.
        let full = (ratio + 1e-9).floor();
        let remainder = duration_secs - full * dt;
        let mut steps: Vec<f64> = vec![dt; full as usize];
        if remainder > dt * 1e-6 {
            steps.push(remainder);
        }
        let mut position_clamped = vec![false; joints.len()];
        for &h in &steps {
            for (i, joint) in joints.iter().enumerate() {
                let target_velocity = limited[i];
                let mut v = match self.config.acceleration_limit {
                    None => target_velocity,
                    Some(a) => {
                        let dv = (target_velocity - self.qd[i]).clamp(-a * h, a * h);
                        self.qd[i] + dv
                    }
                };
                let mut next = self.q[i] + v * h;
                if next > joint.upper {
                    next = joint.upper;
                    v = 0.0;
                    position_clamped[i] = true;
                } else if next < joint.lower {
                    next = joint.lower;
                    v = 0.0;
                    position_clamped[i] = true;
                }
                self.q[i] = next;
                self.qd[i] = v;
            }
        }
        self.time_secs += duration_secs;
        Ok(StepReport {
            commanded: qd_command.to_vec(),
            limited,
            speed_scale,
            speed_clamped: over,
            position_clamped,
            duration_secs,
            substeps: steps.len(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gen3::{GEN3_SPEED_LIMIT_RAD_PER_SEC, gen3};
    use nalgebra::{Translation3, UnitQuaternion};

    const START: [f64; 7] = [0.0, 0.4, 0.0, 1.5, 0.0, 0.9, 0.0];

    fn arm() -> SimArm {
        SimArm::new(gen3().unwrap(), &START, SimArmConfig::default()).unwrap()
    }

    #[test]
    fn a_command_within_limits_is_followed_exactly() {
        let mut arm = arm();
        let cmd = [0.1, -0.2, 0.3, -0.1, 0.2, -0.3, 0.5];
        let report = arm.step(&cmd).unwrap();
        assert!(!report.clamped());
        assert_eq!(report.substeps, 34); // 33 full 1 ms substeps + one of 1/3 ms
        for i in 0..7 {
            assert!((arm.q()[i] - (START[i] + cmd[i] / 30.0)).abs() < 1e-12);
        }
        assert!((arm.time_secs() - 1.0 / 30.0).abs() < 1e-15);
    }

    #[test]
    fn over_speed_commands_are_scaled_and_flagged() {
        let mut arm = arm();
        let cmd = [0.0, 0.0, 0.0, 1.7454, 0.5, 0.0, 0.0]; // joint 4 at twice the limit
        let report = arm.step(&cmd).unwrap();
        assert!(report.speed_clamped[3] && !report.speed_clamped[4]);
        assert!((report.speed_scale - 0.5).abs() < 1e-12);
        assert!((report.limited[3] - GEN3_SPEED_LIMIT_RAD_PER_SEC).abs() < 1e-12);
        assert!((report.limited[4] - 0.25).abs() < 1e-12, "direction kept");
        for &v in report.limited.iter() {
            assert!(v.abs() <= GEN3_SPEED_LIMIT_RAD_PER_SEC + 1e-15);
        }

        let config = SimArmConfig {
            speed_limit_mode: SpeedLimitMode::ClampPerJoint,
            ..SimArmConfig::default()
        };
        let mut per_joint = SimArm::new(gen3().unwrap(), &START, config).unwrap();
        let report = per_joint
            .step(&[-5.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
            .unwrap();
        assert_eq!(report.limited[0], -GEN3_SPEED_LIMIT_RAD_PER_SEC);
        assert_eq!(report.limited[4], 0.5);
        assert!(report.speed_clamped[0] && report.clamped());
    }

    #[test]
    fn a_joint_never_passes_its_position_limit() {
        let mut arm = arm();
        let upper = arm.chain().joints()[1].upper;
        let mut hit = false;
        for _ in 0..200 {
            // 200 * 1/30 s at 0.87 rad/s would carry joint 2 far past 2.25 rad.
            let report = arm.step(&[0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
            assert!(arm.q()[1] <= upper);
            hit |= report.position_clamped[1];
        }
        assert!(hit);
        assert_eq!(arm.q()[1], upper);
        assert_eq!(arm.qd()[1], 0.0);
        // Moving back off the limit works and is not flagged.
        let report = arm.step(&[0.0, -0.5, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
        assert!(!report.position_clamped[1]);
        assert!(arm.q()[1] < upper);
    }

    #[test]
    fn non_finite_commands_are_refused_without_motion() {
        let mut arm = arm();
        arm.step(&[0.1; 7]).unwrap();
        let before = arm.clone();
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut cmd = [0.2; 7];
            cmd[5] = bad;
            match arm.step(&cmd).unwrap_err() {
                Error::NonFinite { joint, .. } => assert_eq!(joint, "Actuator6"),
                other => panic!("{other:?}"),
            }
            assert_eq!(arm, before, "state, velocity and time unchanged");
        }
        assert!(matches!(
            arm.step(&[0.0; 6]),
            Err(Error::Length { found: 6, .. })
        ));
        assert!(matches!(
            arm.step_for(&[0.0; 7], f64::NAN),
            Err(Error::Parameter {
                field: "duration_secs",
                ..
            })
        ));
        assert_eq!(arm, before);
    }

    #[test]
    fn acceleration_limit_ramps_the_velocity() {
        let config = SimArmConfig {
            acceleration_limit: Some(2.0),
            ..SimArmConfig::default()
        };
        let mut arm = SimArm::new(gen3().unwrap(), &START, config).unwrap();
        arm.step_for(&[0.8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.1)
            .unwrap();
        assert!((arm.qd()[0] - 0.2).abs() < 1e-9, "{}", arm.qd()[0]);
        // Ramp: q = 1/2 a t^2 (discretised: a dt^2 n(n+1)/2 with n = 100).
        assert!((arm.q()[0] - 2.0 * 1e-6 * 5050.0).abs() < 1e-12);
    }

    #[test]
    fn the_grasp_offset_moves_the_tool_with_the_effector() {
        let mut arm = arm();
        let offset = Isometry3::from_parts(
            Translation3::new(0.01, -0.02, 0.15),
            UnitQuaternion::from_euler_angles(0.1, 0.0, 0.0),
        );
        arm.set_grasp(offset).unwrap();
        arm.step(&[0.3; 7]).unwrap();
        let want = arm.base_from_effector().unwrap() * offset;
        assert_eq!(arm.base_from_tool().unwrap(), want);
        let mut bad = offset;
        bad.translation.vector.x = f64::NAN;
        assert!(arm.set_grasp(bad).is_err());
        assert_eq!(arm.effector_from_tool(), offset);
    }

    #[test]
    fn same_commands_same_trajectory() {
        let run = || {
            let mut arm = arm();
            for k in 0..30 {
                let t = k as f64 * 0.1;
                arm.step(&[t.sin(), t.cos(), 0.3, -0.2, 1.5 * t.sin(), 0.1, -0.4])
                    .unwrap();
            }
            arm.q().to_vec()
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn bad_configs_and_states_are_refused() {
        let bad = SimArmConfig {
            substep_secs: 0.0,
            ..SimArmConfig::default()
        };
        assert!(matches!(
            SimArm::new(gen3().unwrap(), &START, bad),
            Err(Error::Parameter {
                field: "substep_secs",
                ..
            })
        ));
        let mut outside = START;
        outside[5] = 2.5; // joint 6 bounded at 2.10 rad
        assert!(matches!(
            SimArm::new(gen3().unwrap(), &outside, SimArmConfig::default()),
            Err(Error::OutOfLimits { joint, .. }) if joint == "Actuator6"
        ));
        let mut arm = arm();
        assert!(arm.set_configuration(&outside).is_err());
        assert_eq!(arm.q(), &START);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(48))]
        #[test]
        fn any_finite_command_sequence_keeps_limits(
            commands in proptest::collection::vec(proptest::collection::vec(-5.0f64..5.0, 7), 1..12)
        ) {
            let mut arm = arm();
            for cmd in &commands {
                let report = arm.step(cmd).unwrap();
                for (i, joint) in arm.chain().joints().iter().enumerate() {
                    proptest::prop_assert!(joint.within_limits(arm.q()[i]));
                    proptest::prop_assert!(report.limited[i].abs() <= joint.velocity_limit * (1.0 + 1e-12));
                    proptest::prop_assert!(arm.qd()[i].abs() <= joint.velocity_limit * (1.0 + 1e-12));
                }
            }
        }
    }
}
