//! The UVS controller (thesis 3.4.2, 7.2.4; DECISIONS §27-§28): exploratory Jacobian (eq. 7.6),
//! damped pseudo-inverse control (eq. 7.5 / 3.10), Broyden updates (eq. 7.7), re-estimation
//! (Algorithm 2) and the safety layer.
//!
//! The controller knows nothing of the camera or the robot model: it sees the measured joint
//! positions and the stacked observation (a task error, or a relevance change), and returns a
//! joint-velocity command for the whole arm. One call of [`UvsController::step`] per control
//! period: the returned command is applied for `dt_secs`, then the next observation arrives.

use crate::error::{Error, Result, check_finite, check_len};
use crate::linalg::{broyden_update, condition_number, damped_pinv};
use crate::params::{ArmLimits, Objective, UvsParams};
use crate::settle::SettleWindow;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// One observation, taken at the start of a control period.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// Measured joint positions of the whole arm (rad).
    pub q_rad: &'a [f64],
    /// The stacked task error (or relevance change), or `None` when the features are lost.
    pub value: Option<&'a [f64]>,
}

/// The controller's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Estimating the Jacobian by exploratory motions.
    Exploring,
    /// Servoing with the current Jacobian.
    Servoing,
    /// Stopped for good; every further command is zero.
    Stopped(StopReason),
}

/// Why the controller stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The error norm grew past `divergence_ratio` times its first value.
    Diverged,
    /// More than `max_reestimations` re-estimations.
    ReestimationLimit,
    /// A non-finite value reached the controller.
    NonFinite,
    /// Every error row stayed within `converged_error` for `converged_frames` steps while
    /// the error norm fell by less than `converged_fall` of itself; or, under noise, the
    /// mean of every row over the last `converged_frames` steps is within `converged_error`
    /// and its norm no longer falls (settled within the noise: `settle.rs`).
    Converged,
    /// A command would have taken a controlled joint farther than `max_excursion_rad` from
    /// where the controller started (the safety envelope: the arm stops instead of running
    /// away towards another zero of the error).
    Excursion,
    /// The error norm reached no new best (by [`PROGRESS_FALL`]) in `stall_frames` servo
    /// steps: the arm rests instead of hunting until a timeout.
    NoProgress,
}

/// The fall below the best error norm so far that counts as progress for
/// [`StopReason::NoProgress`]: 1%, above the frame-to-frame jitter of a converging error.
pub const PROGRESS_FALL: f64 = 0.01;

/// Why the Jacobian is estimated again (Algorithm 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReestimationReason {
    /// Condition number above the bound.
    Conditioning,
    /// The error norm grew for `growth_steps` steps.
    ErrorGrowth,
    /// A controlled joint is near a position limit and the command pushes towards it.
    JointLimit,
    /// The pseudo-inverse could not be formed.
    Unusable,
    /// Every relevance entry at or below the threshold (Chapter 3 mode).
    LowRelevance,
}

/// Something that happened during a step, for telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    /// An exploratory motion of one joint (eq. 7.6).
    Explore {
        /// The joint moved.
        joint: usize,
    },
    /// The exploratory estimate is complete.
    JacobianEstimated,
    /// A Broyden update was applied.
    BroydenUpdate,
    /// Re-estimation started.
    Reestimation {
        /// Why.
        reason: ReestimationReason,
    },
    /// No features this step: zero velocity.
    FeaturesLost,
    /// The command was scaled down to respect the speed limits.
    SpeedClamped {
        /// The factor applied to the whole command (direction kept).
        scale: f64,
    },
    /// A joint's velocity was reduced so it does not cross its position limit.
    PositionLimited {
        /// The joint.
        joint: usize,
    },
    /// The controller stopped.
    Stopped {
        /// Why.
        reason: StopReason,
    },
}

/// Per-step telemetry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    /// Step counter (from 0).
    pub step: usize,
    /// Mode after the step.
    pub mode: Mode,
    /// The observation (empty when lost).
    pub value: Vec<f64>,
    /// Its norm, when present.
    pub value_norm: Option<f64>,
    /// The command before the safety layer (rad/s, whole arm).
    pub commanded_rad_per_sec: Vec<f64>,
    /// The command actually sent (rad/s, whole arm).
    pub applied_rad_per_sec: Vec<f64>,
    /// Condition number of the Jacobian used, when servoing.
    pub condition_number: Option<f64>,
    /// What happened.
    pub events: Vec<Event>,
}

/// The result of one control step.
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    /// Joint velocities for the whole arm (rad/s), finite and within the limits.
    pub q_dot_rad_per_sec: Vec<f64>,
    /// What happened.
    pub telemetry: Telemetry,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Probe {
    /// About to move the joint.
    Start,
    /// Moved by `+step` (or `-step`); the next observation measures it.
    Out { sign: f64 },
    /// Moved back; the next observation measures the return.
    Back { sign: f64 },
    /// The outward move lost the features for [`PROBE_LOST_FRAMES`]: moved back without a
    /// measurement; the next observation starts the probe again in the other direction.
    Returned,
}

#[derive(Debug, Clone)]
struct Exploration {
    /// Index into `params.joints`.
    k: usize,
    probe: Probe,
    /// Observation and joint position at the start of the current probe move.
    from_value: DVector<f64>,
    from_q: f64,
    /// Column estimate from the outward move, if measurable.
    out_column: Option<DVector<f64>>,
    jacobian: DMatrix<f64>,
    /// Frames waited for the current probe move to show in the joint positions.
    waited: usize,
    /// Consecutive frames without features since the outward move.
    lost: usize,
    /// The current joint's probe goes the other way (its first direction lost the features).
    flipped: bool,
}

/// How many frames a probe waits for its move to reach the joints before measuring anyway
/// (an arm whose commands take effect a few periods late, or a stalled stream): 10 frames,
/// a third of a second at 30 Hz. Without the wait, a two-period lag made every probe measure
/// no motion and every column zero (the fault campaign's `arm-lag`, docs/UVS.md "Faults").
pub const PROBE_WAIT_FRAMES: usize = 10;

/// How many frames in a row without features after a probe's outward move send it back (and
/// then out the other way): 10 frames, a third of a second. A probe that took a part out of
/// the image used to wait for features that never came back, the arm held still until the
/// budget (hammers C and D, docs/UVS.md "Every hammer").
pub const PROBE_LOST_FRAMES: usize = 10;

/// A probe's joint speed (rad/s): `exploration_step_rad` in one period, within the joint's
/// speed limit.
fn probe_speed(params: &UvsParams, limits: &ArmLimits, joint: usize) -> f64 {
    (params.exploration_step_rad / params.dt_secs).min(limits.speed(joint))
}

/// The uncalibrated visual-servoing controller. See the module documentation.
#[derive(Debug, Clone)]
pub struct UvsController {
    params: UvsParams,
    limits: ArmLimits,
    mode: Mode,
    rows: Option<usize>,
    jacobian: Option<DMatrix<f64>>,
    exploration: Option<Exploration>,
    /// Previous servoing observation and controlled-joint positions (for Broyden).
    previous: Option<(DVector<f64>, DVector<f64>)>,
    first_norm: Option<f64>,
    previous_norm: Option<f64>,
    growth: usize,
    /// Consecutive servo steps with every error row within `converged_error`, and the error
    /// norm when they began.
    converged: Option<(usize, f64)>,
    /// The last `converged_frames` servoed errors (the settled-within-the-noise test).
    settle: SettleWindow,
    reestimations: usize,
    step: usize,
    /// The smoothed servoing error (`UvsParams::error_smoothing`), restarted by exploration.
    smoothed: Option<(DVector<f64>, DVector<f64>)>,
    /// The relevance objective's step scale in `(0, 1]` (`Objective::Relevance`).
    step_scale: f64,
    /// The controlled joints' positions at the first step: the centre of the excursion
    /// envelope (`UvsParams::max_excursion_rad`).
    start_q: Option<Vec<f64>>,
    /// The best servoed error norm so far and the servo steps since it was reached
    /// (`UvsParams::stall_frames`).
    progress: Option<(f64, usize)>,
}

impl UvsController {
    /// A controller for an arm with `limits`; the parameters are validated here.
    pub fn new(params: UvsParams, limits: ArmLimits) -> Result<Self> {
        params.validate(limits.joints())?;
        Ok(Self {
            params,
            limits,
            mode: Mode::Exploring,
            rows: None,
            jacobian: None,
            exploration: None,
            previous: None,
            first_norm: None,
            previous_norm: None,
            growth: 0,
            converged: None,
            settle: SettleWindow::default(),
            reestimations: 0,
            step: 0,
            smoothed: None,
            step_scale: 1.0,
            start_q: None,
            progress: None,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &UvsParams {
        &self.params
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The current Jacobian estimate (rows = observation, columns = controlled joints).
    pub fn jacobian(&self) -> Option<&DMatrix<f64>> {
        self.jacobian.as_ref()
    }

    /// Re-estimations so far.
    pub fn reestimations(&self) -> usize {
        self.reestimations
    }

    /// Starts from a known Jacobian instead of exploring (e.g. a calibrated reference).
    pub fn set_jacobian(&mut self, jacobian: DMatrix<f64>) -> Result<()> {
        check_len(
            "jacobian columns",
            self.params.joints.len(),
            jacobian.ncols(),
        )?;
        check_finite("jacobian", jacobian.as_slice())?;
        self.rows = Some(jacobian.nrows());
        self.jacobian = Some(jacobian);
        self.exploration = None;
        if !matches!(self.mode, Mode::Stopped(_)) {
            self.mode = Mode::Servoing;
        }
        Ok(())
    }

    /// The features behind the observation were re-selected (another instance, or a lost
    /// point re-found elsewhere): the error may jump between this period and the last. The
    /// filter (`error_smoothing`), the Broyden history and the convergence windows restart,
    /// so the jump is neither blended into the filtered error nor read as the Jacobian's
    /// response to the last motion. The Jacobian, the progress record, the envelope and the
    /// re-estimation count are kept: a loop that keeps switching pairs still stops.
    pub fn restart_observation(&mut self) {
        self.forget_error_history();
        self.previous_norm = None;
    }

    /// Drops what the last observations left behind (Broyden's previous step, the filter,
    /// the growth count, the convergence windows): a re-estimation and a jump of the
    /// features both start them afresh.
    fn forget_error_history(&mut self) {
        self.previous = None;
        self.smoothed = None;
        self.growth = 0;
        self.converged = None;
        self.settle.clear();
    }

    /// One control period. On `Err` the controller is stopped and the caller must send zero
    /// velocity; on `Ok` the command is finite, within the speed limits, and keeps every
    /// joint inside its position limits over the next `dt_secs`.
    pub fn step(&mut self, obs: Observation<'_>) -> Result<Command> {
        let n = self.limits.joints();
        let result = self.step_inner(obs, n);
        self.step += 1;
        if result.is_err() {
            self.mode = Mode::Stopped(StopReason::NonFinite);
        }
        result
    }

    /// One period of the calibrated reference: `q_dot = -lambda J^+ E` with a `jacobian`
    /// supplied by the caller (e.g. [`crate::ibvs::task_jacobian`] from the true camera and
    /// robot models). No exploration, no Broyden update, no re-estimation; the same gain,
    /// damping and safety layer as UVS, so the two are compared like for like.
    pub fn step_calibrated(
        &mut self,
        obs: Observation<'_>,
        jacobian: &DMatrix<f64>,
    ) -> Result<Command> {
        let n = self.limits.joints();
        let result = self.calibrated_inner(obs, jacobian, n);
        self.step += 1;
        if result.is_err() {
            self.mode = Mode::Stopped(StopReason::NonFinite);
        }
        result
    }

    fn calibrated_inner(
        &mut self,
        obs: Observation<'_>,
        jacobian: &DMatrix<f64>,
        n: usize,
    ) -> Result<Command> {
        check_len("q_rad", n, obs.q_rad.len())?;
        check_finite("q_rad", obs.q_rad)?;
        check_len(
            "jacobian columns",
            self.params.joints.len(),
            jacobian.ncols(),
        )?;
        check_finite("jacobian", jacobian.as_slice())?;
        let mut events = Vec::new();
        let mut commanded = vec![0.0; n];
        let mut condition = None;
        if let (Mode::Stopped(_), _) | (_, None) = (self.mode, obs.value) {
            if obs.value.is_none() {
                events.push(Event::FeaturesLost);
            }
        } else if let Some(v) = obs.value {
            check_finite("observation", v)?;
            check_len("observation", jacobian.nrows(), v.len())?;
            self.mode = Mode::Servoing;
            let e = DVector::from_column_slice(v);
            condition = Some(condition_number(jacobian));
            let pinv = damped_pinv(jacobian, self.params.damping)?;
            let cmd = -(pinv * &e) * self.params.gain.at(e.norm());
            for (&j, &qd) in self.params.joints.iter().zip(cmd.iter()) {
                commanded[j] = qd;
            }
            self.jacobian = Some(jacobian.clone());
        }
        self.finish(obs, commanded, condition, events)
    }

    fn step_inner(&mut self, obs: Observation<'_>, n: usize) -> Result<Command> {
        check_len("q_rad", n, obs.q_rad.len())?;
        check_finite("q_rad", obs.q_rad)?;
        if let Some(v) = obs.value {
            check_finite("observation", v)?;
            if v.is_empty() {
                return Err(Error::Dimension {
                    field: "observation",
                    expected: 1,
                    actual: 0,
                });
            }
            match self.rows {
                Some(r) => check_len("observation", r, v.len())?,
                None => self.rows = Some(v.len()),
            }
        }
        let mut events = Vec::new();
        let mut condition = None;
        let sub_q = DVector::from_iterator(
            self.params.joints.len(),
            self.params.joints.iter().map(|&j| obs.q_rad[j]),
        );
        let value = obs.value.map(DVector::from_column_slice);
        let mut commanded = vec![0.0; n];

        match (self.mode, &value) {
            (Mode::Stopped(_), _) => {}
            (mode, None) => {
                events.push(Event::FeaturesLost);
                if mode == Mode::Exploring {
                    self.probe_lost(&mut commanded, &mut events);
                }
                // A probe interrupted by a lost frame keeps its state: the move already
                // sent is measured on the next frame that arrives (the arm holds still
                // meanwhile). Restarting the probe sent another outward move without its
                // return, so under 30% dropped frames a joint walked outward probe after
                // probe until the features left the view (the fault campaign's hammering
                // drop-30 runaway, docs/UVS.md "Faults").
            }
            (Mode::Exploring, Some(v)) => {
                // A re-estimation is no progress either: its frames count towards
                // `stall_frames` once servoing has begun (the first exploration does not).
                let stalled = self.progress.as_mut().is_some_and(|(_, since)| {
                    *since += 1;
                    *since >= self.params.stall_frames
                });
                if stalled {
                    self.stop(StopReason::NoProgress, &mut events);
                } else {
                    self.explore(v, obs.q_rad, &mut commanded, &mut events);
                }
            }
            (Mode::Servoing, Some(v)) => {
                // A relevance vector is already a change (of one transition), which the
                // filter's model (an error moved by `J dq`) does not describe: not smoothed.
                let a = match self.params.objective {
                    Objective::Error => self.params.error_smoothing,
                    Objective::Relevance { .. } => 0.0,
                };
                let v = match (self.smoothed.take(), &self.jacobian) {
                    // Predicted from the last estimate and the joints' motion since (the
                    // Jacobian's model of the error), then corrected by the measurement: no
                    // lag for Broyden to mistake for a Jacobian error. Plain smoothing
                    // (`a e_f + (1 - a) e`) biased Broyden's estimate (on a linear plant it
                    // no longer stayed exact) though it measured 95% against this one's 85%
                    // on hammering under 1 px noise (20 trials each, docs/UVS.md "Faults").
                    (Some((f, q0)), Some(j)) if a > 0.0 && f.len() == v.len() => {
                        (f + j * (&sub_q - q0)) * a + v * (1.0 - a)
                    }
                    _ => v.clone(),
                };
                self.smoothed = Some((v.clone(), sub_q.clone()));
                condition = self.servo(&v, &sub_q, obs.q_rad, &mut commanded, &mut events)?;
            }
        }
        self.finish(obs, commanded, condition, events)
    }

    /// A frame without features while exploring: after [`PROBE_LOST_FRAMES`] in a row since
    /// an outward probe move, the move is undone (the probe then goes the other way).
    fn probe_lost(&mut self, commanded: &mut [f64], events: &mut Vec<Event>) {
        let Some(ex) = self.exploration.as_mut() else {
            return;
        };
        let Probe::Out { sign } = ex.probe else {
            return;
        };
        let Some(&joint) = self.params.joints.get(ex.k) else {
            return;
        };
        ex.lost += 1;
        if ex.lost < PROBE_LOST_FRAMES {
            return;
        }
        commanded[joint] = -sign * probe_speed(&self.params, &self.limits, joint);
        ex.lost = 0;
        ex.waited = 0;
        ex.probe = Probe::Returned;
        events.push(Event::Explore { joint });
    }

    /// The excursion envelope: an applied command (after the speed and position limits) that
    /// would take a controlled joint farther than `max_excursion_rad` from its start stops
    /// the controller (zero command). Model-free: it
    /// needs only the joint readings. A joint already outside (an arm that lagged past the
    /// envelope) may still be commanded back inwards.
    fn guard_excursion(&mut self, q: &[f64], commanded: &mut [f64], events: &mut Vec<Event>) {
        let start = self
            .start_q
            .get_or_insert_with(|| self.params.joints.iter().map(|&j| q[j]).collect());
        if matches!(self.mode, Mode::Stopped(_)) {
            return;
        }
        let dt = self.params.dt_secs;
        let bound = self.params.max_excursion_rad;
        let outside = self
            .params
            .joints
            .iter()
            .zip(start.iter())
            .any(|(&j, &q0)| {
                let next = (q[j] + commanded[j] * dt - q0).abs();
                next > bound && next > (q[j] - q0).abs()
            });
        if outside {
            commanded.iter_mut().for_each(|x| *x = 0.0);
            self.stop(StopReason::Excursion, events);
        }
    }

    /// The end of every step: the finite checks, the safety layer, and the telemetry.
    fn finish(
        &mut self,
        obs: Observation<'_>,
        commanded: Vec<f64>,
        condition: Option<f64>,
        mut events: Vec<Event>,
    ) -> Result<Command> {
        check_finite("command", &commanded)?;
        let mut applied = self.safety(obs.q_rad, &commanded, &mut events);
        self.guard_excursion(obs.q_rad, &mut applied, &mut events);
        check_finite("applied command", &applied)?;
        Ok(Command {
            q_dot_rad_per_sec: applied.clone(),
            telemetry: Telemetry {
                step: self.step,
                mode: self.mode,
                value: obs.value.map(<[f64]>::to_vec).unwrap_or_default(),
                value_norm: obs
                    .value
                    .map(|v| v.iter().map(|x| x * x).sum::<f64>().sqrt()),
                commanded_rad_per_sec: commanded,
                applied_rad_per_sec: applied,
                condition_number: condition,
                events,
            },
        })
    }

    fn begin_exploration(
        &mut self,
        rows: usize,
        reason: Option<ReestimationReason>,
        events: &mut Vec<Event>,
    ) {
        if let Some(reason) = reason {
            self.reestimations += 1;
            events.push(Event::Reestimation { reason });
            if self.reestimations > self.params.max_reestimations {
                self.stop(StopReason::ReestimationLimit, events);
                return;
            }
        }
        self.mode = Mode::Exploring;
        self.forget_error_history();
        self.exploration = Some(Exploration {
            k: 0,
            probe: Probe::Start,
            from_value: DVector::zeros(rows),
            from_q: 0.0,
            out_column: None,
            jacobian: DMatrix::zeros(rows, self.params.joints.len()),
            waited: 0,
            lost: 0,
            flipped: false,
        });
    }

    fn stop(&mut self, reason: StopReason, events: &mut Vec<Event>) {
        self.mode = Mode::Stopped(reason);
        events.push(Event::Stopped { reason });
    }

    /// Eq. 7.6, one joint at a time: move out by `step`, measure, move back, measure; the
    /// column is the mean of the two finite-difference estimates (or the one that moved).
    fn explore(
        &mut self,
        v: &DVector<f64>,
        q: &[f64],
        commanded: &mut [f64],
        events: &mut Vec<Event>,
    ) {
        if self.exploration.is_none() {
            self.begin_exploration(v.len(), None, events);
        }
        let relevance = matches!(self.params.objective, Objective::Relevance { .. });
        let step = self.params.exploration_step_rad;
        let min_dq = self.params.min_update_step_rad;
        let Some(ex) = self.exploration.as_mut() else {
            return;
        };
        loop {
            let Some(&joint) = self.params.joints.get(ex.k) else {
                let jacobian = ex.jacobian.clone();
                self.exploration = None;
                self.jacobian = Some(jacobian);
                self.mode = Mode::Servoing;
                events.push(Event::JacobianEstimated);
                return;
            };
            // Change of the observation over the last probe move: for an error, the
            // difference of two observations; for a relevance vector, the observation itself.
            let change = |from: &DVector<f64>| if relevance { v.clone() } else { v - from };
            match ex.probe {
                Probe::Start => {
                    let speed = probe_speed(&self.params, &self.limits, joint);
                    // Move away from a near position limit.
                    let sign = match self.limits.position(joint) {
                        Some([_, hi]) if q[joint] + 2.0 * step > hi => -1.0,
                        _ => 1.0,
                    };
                    let sign = if ex.flipped { -sign } else { sign };
                    ex.lost = 0;
                    commanded[joint] = sign * speed;
                    ex.from_value = v.clone();
                    ex.from_q = q[joint];
                    ex.out_column = None;
                    ex.probe = Probe::Out { sign };
                    events.push(Event::Explore { joint });
                    return;
                }
                Probe::Out { sign } => {
                    let dq = q[joint] - ex.from_q;
                    if dq.abs() < min_dq && ex.waited < PROBE_WAIT_FRAMES {
                        ex.waited += 1;
                        return;
                    }
                    ex.waited = 0;
                    if dq.abs() >= min_dq {
                        ex.out_column = Some(change(&ex.from_value) / dq);
                    }
                    commanded[joint] = -sign * probe_speed(&self.params, &self.limits, joint);
                    ex.from_value = v.clone();
                    ex.from_q = q[joint];
                    ex.probe = Probe::Back { sign };
                    events.push(Event::Explore { joint });
                    return;
                }
                Probe::Back { .. } => {
                    let dq = q[joint] - ex.from_q;
                    if dq.abs() < min_dq && ex.waited < PROBE_WAIT_FRAMES {
                        ex.waited += 1;
                        return;
                    }
                    ex.waited = 0;
                    let back = (dq.abs() >= min_dq).then(|| change(&ex.from_value) / dq);
                    let column = match (ex.out_column.take(), back) {
                        (Some(a), Some(b)) => (a + b) * 0.5,
                        (Some(a), None) | (None, Some(a)) => a,
                        (None, None) => DVector::zeros(v.len()),
                    };
                    ex.jacobian.set_column(ex.k, &column);
                    ex.k += 1;
                    ex.flipped = false;
                    ex.probe = Probe::Start;
                    // Fall through: start the next joint's probe in this same step.
                }
                Probe::Returned if !ex.flipped => {
                    // Back where the probe began: out the other way, in this same step.
                    ex.flipped = true;
                    ex.probe = Probe::Start;
                }
                Probe::Returned => {
                    // Both directions lost the features: no column from this joint.
                    ex.jacobian.set_column(ex.k, &DVector::zeros(v.len()));
                    ex.k += 1;
                    ex.flipped = false;
                    ex.probe = Probe::Start;
                }
            }
        }
    }

    /// Eq. 7.5 (or 3.10) with Broyden updates and the re-estimation rules of Algorithm 2.
    fn servo(
        &mut self,
        v: &DVector<f64>,
        sub_q: &DVector<f64>,
        q: &[f64],
        commanded: &mut [f64],
        events: &mut Vec<Event>,
    ) -> Result<Option<f64>> {
        let relevance = match self.params.objective {
            Objective::Relevance {
                threshold,
                min_step_scale,
            } => Some((threshold, min_step_scale)),
            Objective::Error => None,
        };
        let Some(mut jacobian) = self.jacobian.take() else {
            self.begin_exploration(v.len(), Some(ReestimationReason::Unusable), events);
            self.explore(v, q, commanded, events);
            return Ok(None);
        };
        if let Some((prev_v, prev_q)) = &self.previous {
            let dq = sub_q - prev_q;
            let de = if relevance.is_some() {
                v.clone()
            } else {
                v - prev_v
            };
            if broyden_update(
                &mut jacobian,
                &de,
                &dq,
                self.params.broyden_alpha,
                self.params.min_update_step_rad,
            ) {
                events.push(Event::BroydenUpdate);
            }
        }
        self.jacobian = Some(jacobian.clone());
        let norm = v.norm();

        // Re-estimation and stopping rules.
        let mut reason = None;
        if let Some((threshold, min_step_scale)) = relevance {
            if self.previous.is_some() {
                if v.iter().all(|&x| x <= threshold) {
                    reason = Some(ReestimationReason::LowRelevance);
                }
                // The step's scale: back off after a transition that lost relevance (an
                // overshoot of the maximum, or a step too long for the linear model), grow
                // after one that gained it (Objective::Relevance).
                let mean = v.mean();
                self.step_scale = if mean < 0.0 {
                    self.step_scale * 0.5
                } else {
                    (self.step_scale * 1.25).min(1.0)
                };
                if self.step_scale < min_step_scale {
                    self.stop(StopReason::Converged, events);
                    return Ok(None);
                }
            }
        } else {
            let first = *self.first_norm.get_or_insert(norm);
            if norm > self.params.divergence_ratio * first.max(0.1) {
                self.stop(StopReason::Diverged, events);
                return Ok(None);
            }
            // No progress: no new best norm for `stall_frames` servo steps (over
            // re-estimations too: a loop that keeps re-exploring without getting closer stops).
            let (best, since) = self.progress.get_or_insert((norm, 0));
            if norm < *best * (1.0 - PROGRESS_FALL) {
                *best = norm;
                *since = 0;
            } else {
                *since += 1;
                if *since >= self.params.stall_frames {
                    self.stop(StopReason::NoProgress, events);
                    return Ok(None);
                }
            }
            // Converged: small, and no longer falling (a noise-free approach keeps falling
            // geometrically and is left to finish; a noisy or a wrongly paired one stalls).
            if v.amax() <= self.params.converged_error {
                let (steps, from) = self.converged.get_or_insert((0, norm));
                *steps += 1;
                if *steps >= self.params.converged_frames {
                    if norm >= (1.0 - self.params.converged_fall) * *from {
                        self.stop(StopReason::Converged, events);
                        return Ok(None);
                    }
                    self.converged = Some((0, norm));
                }
            } else {
                self.converged = None;
            }
            // Settled within the noise: the window's mean error is small and no longer falls.
            if self.settle.push_and_test(
                v,
                self.params.converged_frames,
                self.params.converged_error,
                self.params.converged_fall,
            ) {
                self.stop(StopReason::Converged, events);
                return Ok(None);
            }
            match self.previous_norm {
                Some(p) if norm > p * (1.0 + 1e-3) => self.growth += 1,
                _ => self.growth = 0,
            }
            if self.growth >= self.params.growth_steps {
                reason = Some(ReestimationReason::ErrorGrowth);
            }
        }
        self.previous_norm = Some(norm);
        let cond = condition_number(&jacobian);
        // The relevance rows are parts of one score and may be collinear (a rank-one
        // Jacobian): the damped pseudo-inverse then steps along the score's gradient, which
        // is Algorithm 2's intent, so conditioning does not re-estimate in that mode.
        if reason.is_none() && relevance.is_none() && cond > self.params.condition_bound {
            reason = Some(ReestimationReason::Conditioning);
        }
        let pinv = match damped_pinv(&jacobian, self.params.damping) {
            Ok(p) => Some(p),
            Err(_) => {
                reason = Some(ReestimationReason::Unusable);
                None
            }
        };
        let sub_cmd = pinv.map(|p| {
            let lambda = self.params.gain.at(norm);
            match relevance {
                Some(_) => {
                    // The step stays inside the range the probes measured the Jacobian over
                    // (`exploration_step_rad` per joint and period): a relevance the arm's
                    // motion barely changes gives a tiny Jacobian whose `J^+ r_max` would
                    // otherwise fling the arm at its speed limits (pixel, stack-blocks:
                    // tools 0.4-1.4 m from the goal, out of view).
                    let cmd = p * DVector::from_element(v.len(), 1.0) * (lambda * self.step_scale);
                    let reach =
                        self.params.exploration_step_rad * self.step_scale / self.params.dt_secs;
                    let peak = cmd.amax();
                    if peak > reach {
                        cmd * (reach / peak)
                    } else {
                        cmd
                    }
                }
                None => -(p * v) * lambda,
            }
        });
        if let (None, Some(cmd)) = (reason, &sub_cmd) {
            let margin = self.params.joint_limit_margin_rad;
            let near = self.params.joints.iter().zip(cmd.iter()).any(|(&j, &qd)| {
                self.limits.position(j).is_some_and(|[lo, hi]| {
                    (qd > 0.0 && q[j] + margin >= hi) || (qd < 0.0 && q[j] - margin <= lo)
                })
            });
            if near {
                reason = Some(ReestimationReason::JointLimit);
            }
        }

        if let Some(reason) = reason {
            self.begin_exploration(v.len(), Some(reason), events);
            if !matches!(self.mode, Mode::Stopped(_)) {
                self.explore(v, q, commanded, events);
            }
            return Ok(Some(cond));
        }
        if let Some(cmd) = sub_cmd {
            for (&j, &qd) in self.params.joints.iter().zip(cmd.iter()) {
                commanded[j] = qd;
            }
        }
        self.previous = Some((v.clone(), sub_q.clone()));
        Ok(Some(cond))
    }

    /// The safety layer ([`limit_command`]); zero while stopped.
    fn safety(&self, q: &[f64], commanded: &[f64], events: &mut Vec<Event>) -> Vec<f64> {
        if matches!(self.mode, Mode::Stopped(_)) {
            return vec![0.0; commanded.len()];
        }
        limit_command(&self.limits, self.params.dt_secs, q, commanded, events)
    }
}

/// The safety layer of every command the controller sends, for any joint-velocity command
/// (the closed loop's baseline policies use it too): scale the whole command into the speed
/// limits (direction kept), then reduce any joint that would cross its position limit within
/// `dt_secs`; each intervention is pushed onto `events`. The caller checks that `q` and
/// `commanded` are finite and as long as `limits` (the controller does before it gets here).
pub fn limit_command(
    limits: &ArmLimits,
    dt_secs: f64,
    q: &[f64],
    commanded: &[f64],
    events: &mut Vec<Event>,
) -> Vec<f64> {
    let mut out = commanded.to_vec();
    let scale = out
        .iter()
        .enumerate()
        .map(|(j, x)| {
            let limit = limits.speed(j);
            if x.abs() > limit {
                limit / x.abs()
            } else {
                1.0
            }
        })
        .fold(1.0, f64::min);
    if scale < 1.0 {
        out.iter_mut().for_each(|x| *x *= scale);
        events.push(Event::SpeedClamped { scale });
    }
    let dt = dt_secs;
    for (j, x) in out.iter_mut().enumerate() {
        if let Some([lo, hi]) = limits.position(j) {
            let max = ((hi - q[j]) / dt).max(0.0);
            let min = ((lo - q[j]) / dt).min(0.0);
            if *x > max || *x < min {
                *x = x.clamp(min, max);
                events.push(Event::PositionLimited { joint: j });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Gain;

    /// A synthetic plant: `e = A (q_sub - goal) + curvature * |q_sub - goal|^2`, integrated
    /// exactly over each control period.
    struct Plant {
        a: DMatrix<f64>,
        goal: Vec<f64>,
        curvature: f64,
        joints: Vec<usize>,
    }

    impl Plant {
        fn error(&self, q: &[f64]) -> Vec<f64> {
            let d = DVector::from_iterator(
                self.joints.len(),
                self.joints.iter().zip(&self.goal).map(|(&j, g)| q[j] - g),
            );
            let lin = &self.a * &d;
            lin.iter()
                .map(|x| x + self.curvature * d.norm_squared())
                .collect()
        }
    }

    fn limits7() -> ArmLimits {
        let lim = |d: f64| Some([-d.to_radians(), d.to_radians()]);
        ArmLimits::new(
            vec![None, lim(128.9), None, lim(147.8), None, lim(120.3), None],
            vec![0.8727; 7],
        )
        .unwrap()
    }

    /// Steps the controller `steps` times on the observation `observe(step, q)` gives
    /// (`None`: features lost), integrating each command over one period.
    fn drive(
        ctl: &mut UvsController,
        q: &mut [f64],
        steps: usize,
        mut observe: impl FnMut(usize, &[f64]) -> Option<Vec<f64>>,
    ) {
        let dt = ctl.params().dt_secs;
        for step in 0..steps {
            let e = observe(step, q);
            let cmd = ctl
                .step(Observation {
                    q_rad: q,
                    value: e.as_deref(),
                })
                .unwrap();
            for (qj, v) in q.iter_mut().zip(&cmd.q_dot_rad_per_sec) {
                *qj += v * dt;
            }
        }
    }

    fn run(ctl: &mut UvsController, plant: &Plant, q: &mut [f64], steps: usize) -> Vec<Telemetry> {
        let dt = ctl.params().dt_secs;
        let mut out = Vec::new();
        for _ in 0..steps {
            let e = plant.error(q);
            let cmd = ctl
                .step(Observation {
                    q_rad: q,
                    value: Some(&e),
                })
                .unwrap();
            for (qj, v) in q.iter_mut().zip(&cmd.q_dot_rad_per_sec) {
                *qj += v * dt;
            }
            out.push(cmd.telemetry);
        }
        out
    }

    fn plant3x4(curvature: f64) -> Plant {
        Plant {
            a: DMatrix::from_row_slice(
                3,
                4,
                &[
                    0.9, -0.3, 0.2, 0.0, 0.1, 0.7, -0.4, 0.3, -0.2, 0.1, 0.5, 0.8,
                ],
            ),
            goal: vec![0.1, 0.4, -0.3, 0.2],
            curvature,
            joints: vec![0, 1, 3, 5],
        }
    }

    #[test]
    fn converges_on_a_linear_plant() {
        let plant = plant3x4(0.0);
        let mut ctl = UvsController::new(UvsParams::new(plant.joints.clone()), limits7()).unwrap();
        let mut q = vec![0.0; 7];
        let tel = run(&mut ctl, &plant, &mut q, 300);
        assert!(
            tel.iter()
                .any(|t| t.events.contains(&Event::JacobianEstimated))
        );
        let e = plant.error(&q);
        assert!(
            DVector::from_vec(e).norm() < 1e-3,
            "final error {:?}",
            tel.last().map(|t| t.value_norm)
        );
        // The exploratory estimate of a linear plant is exact.
        let j = ctl.jacobian().unwrap();
        assert!((j - &plant.a).norm() < 1e-6);
    }

    #[test]
    fn a_stalled_small_error_stops_converged_and_a_falling_one_does_not() {
        // Falling geometrically to zero: never stopped.
        let plant = plant3x4(0.0);
        let mut ctl = UvsController::new(UvsParams::new(plant.joints.clone()), limits7()).unwrap();
        let mut q = vec![0.0; 7];
        run(&mut ctl, &plant, &mut q, 300);
        assert_eq!(ctl.mode(), Mode::Servoing);
        // Three rows, two joints, one row the joints cannot move, offset by 0.01: the rest
        // goes to zero, the error stalls at 0.01 (within `converged_error`), and the
        // controller stops and rests.
        let plant = Plant {
            a: DMatrix::from_row_slice(3, 2, &[0.9, -0.3, 0.1, 0.7, 0.0, 0.0]),
            goal: vec![0.1, 0.4],
            curvature: 0.0,
            joints: vec![0, 1],
        };
        let mut ctl = UvsController::new(UvsParams::new(plant.joints.clone()), limits7()).unwrap();
        let mut q = vec![0.0; 7];
        let mut stopped_at = None;
        for step in 0..400 {
            let mut e = plant.error(&q);
            e[2] += 0.01;
            let cmd = ctl
                .step(Observation {
                    q_rad: &q,
                    value: Some(&e),
                })
                .unwrap();
            for (qj, v) in q.iter_mut().zip(&cmd.q_dot_rad_per_sec) {
                *qj += v * ctl.params().dt_secs;
            }
            if stopped_at.is_none() && ctl.mode() == Mode::Stopped(StopReason::Converged) {
                stopped_at = Some(step);
            }
            if stopped_at.is_some() {
                assert!(cmd.q_dot_rad_per_sec.iter().all(|&v| v == 0.0));
            }
        }
        assert!(stopped_at.is_some(), "mode {:?}", ctl.mode());
    }

    #[test]
    fn an_error_resting_within_the_noise_stops_converged() {
        // As above, the unreachable row offset by 0.012, plus noise of +-0.025 on it: every
        // other frame the row is 0.037, outside `converged_error`, so the per-frame test
        // never holds; the window's mean (0.012) does, and the controller rests.
        let plant = Plant {
            a: DMatrix::from_row_slice(3, 2, &[0.9, -0.3, 0.1, 0.7, 0.0, 0.0]),
            goal: vec![0.1, 0.4],
            curvature: 0.0,
            joints: vec![0, 1],
        };
        let mut ctl = UvsController::new(UvsParams::new(plant.joints.clone()), limits7()).unwrap();
        let mut q = vec![0.0; 7];
        drive(&mut ctl, &mut q, 400, |step, q| {
            let mut e = plant.error(q);
            e[2] += 0.012 + if step % 2 == 0 { 0.025 } else { -0.025 };
            Some(e)
        });
        assert_eq!(ctl.mode(), Mode::Stopped(StopReason::Converged));
        assert!(DVector::from_vec(plant.error(&q)).norm() < 0.02);
    }

    #[test]
    fn a_restarted_observation_keeps_its_jump_out_of_the_jacobian() {
        // The exact Jacobian of a linear plant, then the error jumps by a constant (another
        // pair selected). Without a restart Broyden reads the jump as the response to the
        // last motion and corrupts the estimate; with one the estimate stays exact.
        let plant = plant3x4(0.0);
        let jacobian_after_jump = |restart: bool| {
            let mut ctl =
                UvsController::new(UvsParams::new(plant.joints.clone()), limits7()).unwrap();
            ctl.set_jacobian(plant.a.clone()).unwrap();
            let (mut q, dt) = (vec![0.0; 7], ctl.params().dt_secs);
            for k in 0..6 {
                let mut e = plant.error(&q);
                if k >= 3 {
                    e.iter_mut().for_each(|x| *x += 0.2);
                }
                if k == 3 && restart {
                    ctl.restart_observation();
                }
                let cmd = ctl
                    .step(Observation {
                        q_rad: &q,
                        value: Some(&e),
                    })
                    .unwrap();
                for (qj, v) in q.iter_mut().zip(&cmd.q_dot_rad_per_sec) {
                    *qj += v * dt;
                }
            }
            (ctl.jacobian().unwrap() - &plant.a).norm()
        };
        assert!(jacobian_after_jump(true) < 1e-9);
        assert!(jacobian_after_jump(false) > 1e-3);
    }

    #[test]
    fn a_probe_that_loses_the_features_returns_and_probes_the_other_way() {
        // The features leave the image once joint 0 passes +0.01 rad: its first (+) probe
        // loses them. The probe returns after PROBE_LOST_FRAMES, probes the other way, and
        // the loop converges on a goal on that side.
        let plant = Plant {
            a: DMatrix::from_row_slice(2, 2, &[0.9, -0.3, 0.1, 0.7]),
            goal: vec![-0.15, 0.1],
            curvature: 0.0,
            joints: vec![0, 1],
        };
        let mut ctl = UvsController::new(UvsParams::new(plant.joints.clone()), limits7()).unwrap();
        let mut q = vec![0.0; 7];
        let mut lost = 0;
        drive(&mut ctl, &mut q, 400, |_, q| {
            let visible = q[0] <= 0.01;
            lost += usize::from(!visible);
            visible.then(|| plant.error(q))
        });
        assert!(
            lost >= PROBE_LOST_FRAMES,
            "the first probe lost the features ({lost})"
        );
        assert!(
            DVector::from_vec(plant.error(&q)).norm() < 1e-3,
            "mode {:?}, q {q:?}",
            ctl.mode()
        );
    }

    #[test]
    fn explores_and_converges_when_commands_arrive_two_periods_late() {
        let plant = plant3x4(0.0);
        let mut ctl = UvsController::new(UvsParams::new(plant.joints.clone()), limits7()).unwrap();
        let (mut q, dt) = (vec![0.0; 7], ctl.params().dt_secs);
        let mut queue: std::collections::VecDeque<Vec<f64>> = vec![vec![0.0; 7]; 2].into();
        for _ in 0..600 {
            let e = plant.error(&q);
            let cmd = ctl
                .step(Observation {
                    q_rad: &q,
                    value: Some(&e),
                })
                .unwrap();
            queue.push_back(cmd.q_dot_rad_per_sec);
            let applied = queue.pop_front().unwrap();
            for (qj, v) in q.iter_mut().zip(&applied) {
                *qj += v * dt;
            }
        }
        // Each probe waited for its move: the exploratory estimate is exact again.
        let j = ctl.jacobian().unwrap();
        assert!((j - &plant.a).norm() < 1e-6, "{j}");
        assert!(DVector::from_vec(plant.error(&q)).norm() < 1e-3);
    }

    #[test]
    fn smoothing_keeps_convergence_and_quiets_noise() {
        use rand::{Rng, SeedableRng};
        let plant = plant3x4(0.0);
        let final_jitter = |a: f64| {
            let mut p = UvsParams::new(plant.joints.clone());
            p.error_smoothing = a;
            let mut ctl = UvsController::new(p, limits7()).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
            let (mut q, dt) = (vec![0.0; 7], ctl.params().dt_secs);
            let mut tail = 0.0;
            for k in 0..900 {
                let mut e = plant.error(&q);
                e.iter_mut()
                    .for_each(|x| *x += rng.random_range(-0.01..0.01));
                let cmd = ctl
                    .step(Observation {
                        q_rad: &q,
                        value: Some(&e),
                    })
                    .unwrap();
                for (qj, v) in q.iter_mut().zip(&cmd.q_dot_rad_per_sec) {
                    *qj += v * dt;
                }
                if k >= 600 {
                    tail += DVector::from_vec(plant.error(&q)).norm();
                }
            }
            tail / 300.0
        };
        let (raw, smoothed) = (final_jitter(0.0), final_jitter(0.8));
        assert!(smoothed < 0.01, "smoothed mean error {smoothed}");
        assert!(smoothed < raw, "smoothing {smoothed} vs none {raw}");
        let mut bad = UvsParams::new(plant.joints.clone());
        bad.error_smoothing = 1.0;
        assert!(bad.validate(7).is_err());
    }

    #[test]
    fn converges_on_a_curved_plant_with_broyden() {
        let plant = plant3x4(0.4);
        let mut ctl = UvsController::new(UvsParams::new(plant.joints.clone()), limits7()).unwrap();
        let mut q = vec![0.0; 7];
        let tel = run(&mut ctl, &plant, &mut q, 400);
        assert!(tel.iter().any(|t| t.events.contains(&Event::BroydenUpdate)));
        assert!(DVector::from_vec(plant.error(&q)).norm() < 1e-3);
    }

    #[test]
    fn speed_limit_is_never_exceeded() {
        let plant = plant3x4(0.0);
        let mut p = UvsParams::new(plant.joints.clone());
        p.gain = Gain::Constant { lambda: 50.0 };
        let mut ctl = UvsController::new(p, limits7()).unwrap();
        let mut q = vec![0.0; 7];
        let tel = run(&mut ctl, &plant, &mut q, 100);
        assert!(tel.iter().any(|t| {
            t.events
                .iter()
                .any(|e| matches!(e, Event::SpeedClamped { .. }))
        }));
        for t in &tel {
            assert!(
                t.applied_rad_per_sec
                    .iter()
                    .all(|v| v.abs() <= 0.8727 + 1e-12)
            );
        }
    }

    #[test]
    fn position_limit_is_never_crossed() {
        // The goal lies beyond joint 1's upper limit: the arm must stop at the limit.
        let limits = ArmLimits::new(vec![None, Some([-0.5, 0.5])], vec![0.8727; 2]).unwrap();
        let plant = Plant {
            a: DMatrix::identity(2, 2),
            goal: vec![0.2, 1.5],
            curvature: 0.0,
            joints: vec![0, 1],
        };
        let mut ctl = UvsController::new(UvsParams::new(vec![0, 1]), limits).unwrap();
        let mut q = vec![0.0, 0.0];
        let mut limited = false;
        for _ in 0..300 {
            let e = plant.error(&q);
            let Ok(cmd) = ctl.step(Observation {
                q_rad: &q,
                value: Some(&e),
            }) else {
                break;
            };
            limited |= cmd.telemetry.events.iter().any(|e| {
                matches!(
                    e,
                    Event::PositionLimited { joint: 1 }
                        | Event::Reestimation {
                            reason: ReestimationReason::JointLimit
                        }
                )
            });
            for (qj, v) in q.iter_mut().zip(&cmd.q_dot_rad_per_sec) {
                *qj += v / 30.0;
            }
            assert!(q[1] <= 0.5 + 1e-12, "joint 1 crossed its limit: {}", q[1]);
        }
        assert!(limited);
    }

    #[test]
    fn dropped_frames_during_exploration_do_not_walk_a_joint_away() {
        let plant = plant3x4(0.0);
        let params = UvsParams::new(plant.joints.clone());
        let step = params.exploration_step_rad;
        let dt = params.dt_secs;
        let mut ctl = UvsController::new(params, limits7()).unwrap();
        let mut q = vec![0.0; 7];
        let start = q.clone();
        let mut max_excursion: f64 = 0.0;
        // Every second and every third frame lost while the controller explores.
        for i in 0..400 {
            if ctl.mode() != Mode::Exploring {
                break;
            }
            let e = plant.error(&q);
            let lost = i % 2 == 1 || i % 3 == 2;
            let cmd = ctl
                .step(Observation {
                    q_rad: &q,
                    value: (!lost).then_some(&e[..]),
                })
                .unwrap();
            for (qj, v) in q.iter_mut().zip(&cmd.q_dot_rad_per_sec) {
                *qj += v * dt;
            }
            for (a, b) in q.iter().zip(&start) {
                max_excursion = max_excursion.max((a - b).abs());
            }
        }
        assert_eq!(ctl.mode(), Mode::Servoing, "exploration finished");
        assert!(
            max_excursion <= step + 1e-9,
            "a probe moved a joint {max_excursion} rad from the start (step {step})"
        );
        // And the estimate is the plant's.
        let j = ctl.jacobian().unwrap();
        assert!((j - &plant.a).norm() < 1e-9, "{j}");
    }

    #[test]
    fn the_excursion_envelope_stops_the_arm_before_a_far_zero() {
        // The error's only zero is 1.5 rad from the start on joint 0: outside the default
        // 1.0 rad envelope. The controller must stop there instead of driving on.
        let mut plant = plant3x4(0.0);
        plant.goal = vec![1.5, 0.0, 0.0, 0.0];
        let params = UvsParams::new(plant.joints.clone());
        let bound = params.max_excursion_rad;
        let mut ctl = UvsController::new(params, limits7()).unwrap();
        let mut q = vec![0.0; 7];
        let t = run(&mut ctl, &plant, &mut q, 600);
        assert_eq!(ctl.mode(), Mode::Stopped(StopReason::Excursion));
        assert!(q.iter().all(|x| x.abs() <= bound + 1e-9), "{q:?}");
        let last = t.last().unwrap();
        assert!(last.applied_rad_per_sec.iter().all(|&v| v == 0.0));
        // Inside the envelope the same plant converges.
        plant.goal = vec![0.6, 0.0, 0.0, 0.0];
        let mut ctl = UvsController::new(UvsParams::new(plant.joints.clone()), limits7()).unwrap();
        let mut q = vec![0.0; 7];
        run(&mut ctl, &plant, &mut q, 600);
        assert!(DVector::from_vec(plant.error(&q)).norm() < 1e-3);
        assert!(!matches!(ctl.mode(), Mode::Stopped(StopReason::Excursion)));
        // The envelope judges the command the arm gets (after the speed limit), not the raw
        // one: a poor Jacobian asks for 100 rad/s, the arm gets 0.87 rad/s, no stop.
        let mut ctl = UvsController::new(UvsParams::new(plant.joints.clone()), limits7()).unwrap();
        ctl.set_jacobian(&plant.a * 1e-3).unwrap();
        let q = vec![0.0; 7];
        let cmd = ctl
            .step(Observation {
                q_rad: &q,
                value: Some(&[5.0, 5.0, 5.0]),
            })
            .unwrap();
        assert_eq!(ctl.mode(), Mode::Servoing);
        assert!(cmd.q_dot_rad_per_sec.iter().any(|&v| v != 0.0));
    }

    #[test]
    fn a_servo_that_stops_getting_closer_stops() {
        // One error row with a floor of 0.3 (a wrong pair whose zero the arm cannot reach):
        // the controller descends to the floor and, no longer improving, stops.
        let error = |q: &[f64]| vec![0.3 + (q[1] - 0.2).powi(2) + (q[3] + 0.1).powi(2)];
        let params = UvsParams::new(vec![1, 3]);
        let (dt, stall) = (params.dt_secs, params.stall_frames);
        let mut ctl = UvsController::new(params, limits7()).unwrap();
        let mut q = vec![0.0; 7];
        let mut steps = 0;
        while !matches!(ctl.mode(), Mode::Stopped(_)) && steps < 2000 {
            let e = error(&q);
            let cmd = ctl
                .step(Observation {
                    q_rad: &q,
                    value: Some(&e),
                })
                .unwrap();
            for (qj, v) in q.iter_mut().zip(&cmd.q_dot_rad_per_sec) {
                *qj += v * dt;
            }
            steps += 1;
        }
        assert_eq!(
            ctl.mode(),
            Mode::Stopped(StopReason::NoProgress),
            "after {steps}"
        );
        assert!(
            error(&q)[0] < 0.32,
            "stopped near the floor (0.35 at the start): {q:?}"
        );
        assert!(steps > stall, "not before its window: {steps}");
    }

    #[test]
    fn lost_features_give_zero_velocity() {
        let plant = plant3x4(0.0);
        let mut ctl = UvsController::new(UvsParams::new(plant.joints.clone()), limits7()).unwrap();
        let mut q = vec![0.0; 7];
        run(&mut ctl, &plant, &mut q, 20);
        let cmd = ctl
            .step(Observation {
                q_rad: &q,
                value: None,
            })
            .unwrap();
        assert!(cmd.q_dot_rad_per_sec.iter().all(|&v| v == 0.0));
        assert!(cmd.telemetry.events.contains(&Event::FeaturesLost));
        // And it carries on afterwards.
        run(&mut ctl, &plant, &mut q, 300);
        assert!(DVector::from_vec(plant.error(&q)).norm() < 1e-3);
    }

    #[test]
    fn non_finite_input_is_refused_and_stops() {
        let mut ctl = UvsController::new(UvsParams::new(vec![0, 1]), limits7()).unwrap();
        let q = vec![0.0; 7];
        let r = ctl.step(Observation {
            q_rad: &q,
            value: Some(&[f64::NAN, 0.0]),
        });
        assert!(matches!(
            r,
            Err(Error::NonFinite {
                field: "observation",
                index: 0,
                ..
            })
        ));
        assert_eq!(ctl.mode(), Mode::Stopped(StopReason::NonFinite));
        let cmd = ctl
            .step(Observation {
                q_rad: &q,
                value: Some(&[0.1, 0.0]),
            })
            .unwrap();
        assert!(cmd.q_dot_rad_per_sec.iter().all(|&v| v == 0.0));
        let mut ctl = UvsController::new(UvsParams::new(vec![0]), limits7()).unwrap();
        let bad_q = [0.0, f64::INFINITY, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert!(
            ctl.step(Observation {
                q_rad: &bad_q,
                value: Some(&[0.1])
            })
            .is_err()
        );
        let mut ctl = UvsController::new(UvsParams::new(vec![0]), limits7()).unwrap();
        assert!(matches!(
            ctl.step(Observation {
                q_rad: &q[..3],
                value: Some(&[0.1])
            }),
            Err(Error::Dimension { .. })
        ));
    }

    #[test]
    fn divergence_stops_the_arm() {
        // After exploration the plant flips sign: servoing pushes the error up until it stops
        // (re-estimation may intervene first; either way it never runs away).
        let plant = plant3x4(0.0);
        let mut p = UvsParams::new(plant.joints.clone());
        p.growth_steps = 1000;
        p.condition_bound = 1e12;
        p.broyden_alpha = 1e-3;
        // The divergence rule alone (the excursion envelope would stop it first).
        p.max_excursion_rad = 100.0;
        let mut ctl = UvsController::new(p, limits7()).unwrap();
        let mut q = vec![0.0; 7];
        run(&mut ctl, &plant, &mut q, 9);
        assert_eq!(ctl.mode(), Mode::Servoing);
        let flipped = Plant {
            a: -plant.a.clone(),
            ..plant3x4(0.0)
        };
        let mut stopped = false;
        for _ in 0..400 {
            let e = flipped.error(&q);
            let cmd = ctl
                .step(Observation {
                    q_rad: &q,
                    value: Some(&e),
                })
                .unwrap();
            for (qj, v) in q.iter_mut().zip(&cmd.q_dot_rad_per_sec) {
                *qj += v / 30.0;
            }
            if ctl.mode() == Mode::Stopped(StopReason::Diverged) {
                stopped = true;
                assert!(cmd.q_dot_rad_per_sec.iter().all(|&v| v == 0.0));
                break;
            }
        }
        // Broyden with a tiny alpha cannot follow the sign flip before the error triples.
        assert!(stopped, "mode {:?}", ctl.mode());
    }

    #[test]
    fn error_growth_triggers_reestimation() {
        let plant = plant3x4(0.0);
        let mut p = UvsParams::new(plant.joints.clone());
        p.growth_steps = 3;
        p.broyden_alpha = 0.01;
        let mut ctl = UvsController::new(p, limits7()).unwrap();
        let mut q = vec![0.0; 7];
        run(&mut ctl, &plant, &mut q, 9);
        let flipped = Plant {
            a: -plant.a.clone(),
            ..plant3x4(0.0)
        };
        let tel = run(&mut ctl, &flipped, &mut q, 400);
        assert!(tel.iter().any(|t| t.events.contains(&Event::Reestimation {
            reason: ReestimationReason::ErrorGrowth
        })));
        assert!(ctl.reestimations() >= 1);
        assert!(
            DVector::from_vec(flipped.error(&q)).norm() < 1e-3,
            "re-estimated and converged"
        );
    }

    #[test]
    fn calibrated_step_converges_with_the_true_jacobian() {
        let plant = plant3x4(0.0);
        let mut ctl = UvsController::new(UvsParams::new(plant.joints.clone()), limits7()).unwrap();
        let mut q = vec![0.0; 7];
        for _ in 0..200 {
            let e = plant.error(&q);
            let cmd = ctl
                .step_calibrated(
                    Observation {
                        q_rad: &q,
                        value: Some(&e),
                    },
                    &plant.a,
                )
                .unwrap();
            assert!(
                !cmd.telemetry
                    .events
                    .iter()
                    .any(|e| matches!(e, Event::Explore { .. } | Event::BroydenUpdate))
            );
            for (qj, v) in q.iter_mut().zip(&cmd.q_dot_rad_per_sec) {
                *qj += v / 30.0;
            }
        }
        assert!(DVector::from_vec(plant.error(&q)).norm() < 1e-3);
        let bad = DMatrix::from_element(3, 4, f64::NAN);
        assert!(
            ctl.step_calibrated(
                Observation {
                    q_rad: &q,
                    value: Some(&[0.0; 3])
                },
                &bad
            )
            .is_err()
        );
    }

    #[test]
    fn relevance_mode_reaches_the_maximum_and_stops_there() {
        // Algorithm 2 on a synthetic plant: the relevance of a step is the fall of the error
        // norm, `tanh(k (|e(q)| - |e(q + dq)|))`, with `e = A (q - goal)`. The back-off
        // brings the arm to the maximum (the goal) and stops it there, converged.
        let a = DMatrix::from_row_slice(2, 2, &[0.6, 0.1, -0.2, 0.5]);
        let goal = DVector::from_vec(vec![0.3, -0.2]);
        let error = |q: &DVector<f64>| (&a * (q - &goal)).norm();
        let mut p = UvsParams::new(vec![1, 3]);
        p.dt_secs = 0.2;
        p.gain = Gain::Constant { lambda: 5.0 };
        p.objective = Objective::Relevance {
            threshold: -0.2,
            min_step_scale: crate::params::default_min_step_scale(),
        };
        let mut ctl = UvsController::new(p, limits7()).unwrap();
        let mut q = vec![0.0; 7];
        let mut value: Option<Vec<f64>> = None;
        let mut steps = 0;
        while !matches!(ctl.mode(), Mode::Stopped(_)) && steps < 400 {
            let before = DVector::from_vec(vec![q[1], q[3]]);
            let cmd = ctl
                .step(Observation {
                    q_rad: &q,
                    value: value.as_deref(),
                })
                .unwrap();
            q[1] += cmd.q_dot_rad_per_sec[1] * 0.2;
            q[3] += cmd.q_dot_rad_per_sec[3] * 0.2;
            let after = DVector::from_vec(vec![q[1], q[3]]);
            value = Some(vec![(40.0 * (error(&before) - error(&after))).tanh()]);
            steps += 1;
        }
        assert_eq!(
            ctl.mode(),
            Mode::Stopped(StopReason::Converged),
            "{steps} steps"
        );
        let end = DVector::from_vec(vec![q[1], q[3]]);
        // Each step asks for a fall of about 1/k (0.025): the arm stops within that of the
        // maximum, inside the image success bound (0.069, 20 px at 580).
        let start = error(&DVector::zeros(2));
        assert!(
            error(&end) < 0.04 && start > 0.15,
            "from {start} to {}",
            error(&end)
        );
    }

    #[test]
    fn relevance_mode_follows_r_max() {
        // Chapter 3 mode: dz = B dq; the command should move along B^+ [1, 1].
        let b = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.5, 0.0, 2.0, 0.0]);
        let mut p = UvsParams::new(vec![0, 2, 4]);
        p.objective = Objective::Relevance {
            threshold: -1.0,
            min_step_scale: crate::params::default_min_step_scale(),
        };
        p.gain = Gain::Constant { lambda: 0.1 };
        let mut ctl = UvsController::new(p, limits7()).unwrap();
        let mut q = vec![0.0; 7];
        let mut last_dq = DVector::zeros(3);
        let mut dz = DVector::zeros(2);
        for _ in 0..20 {
            let cmd = ctl
                .step(Observation {
                    q_rad: &q,
                    value: Some(dz.as_slice()),
                })
                .unwrap();
            let dq = DVector::from_vec(vec![
                cmd.q_dot_rad_per_sec[0] / 30.0,
                cmd.q_dot_rad_per_sec[2] / 30.0,
                cmd.q_dot_rad_per_sec[4] / 30.0,
            ]);
            for (k, &j) in [0, 2, 4].iter().enumerate() {
                q[j] += dq[k];
            }
            dz = &b * &dq;
            last_dq = dq;
        }
        assert_eq!(ctl.mode(), Mode::Servoing);
        let want = damped_pinv(&b, 0.0).unwrap() * DVector::from_element(2, 1.0);
        let cos = last_dq.dot(&want) / (last_dq.norm() * want.norm());
        assert!(cos > 0.999, "direction cosine {cos}");
    }
}
