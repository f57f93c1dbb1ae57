//! Faults injected into the closed loop (docs/UVS.md "Faults"): what can go wrong between a
//! camera, a feature provider and an arm, each reproducible from the run's seed.
//!
//! [`Faults`] is part of a [`crate::servo::ServoConfig`]; [`FaultClass`] names the classes of
//! the fault campaign ([`crate::campaign`]) and sets them on a config. Where each acts:
//! - on the provider's points ([`perturb`]): Gaussian pixel noise, dropped frames, features
//!   lost for a window of steps, non-finite coordinates, and noise only while the controller
//!   explores (a bad initial Jacobian);
//! - on the camera ([`StalledCamera`]): the same frame, with the same stamp, repeated;
//! - on the arm ([`LaggingArm`]): every command applied a number of periods late;
//! - on the simulated world ([`crate::device::SimCamera::bump`]): the camera knocked by a
//!   small rotation and translation mid-run; and the scene variations (the moving occluder,
//!   the spotlight).

use std::collections::VecDeque;

use geotask_sim::world::Variation;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::device::{Arm, Camera, CameraFrame};
use crate::error::{Error, Result};
use crate::servo::ServoConfig;
use geotask_uvs::ArmLimits;

/// The faults of a servo run (all off by default).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Faults {
    /// Standard deviation of the Gaussian pixel noise on every point, in pixels of a 640x480
    /// image (scaled to the rendered size, so a figure means the same at any resolution;
    /// 0 = none).
    pub noise_px: f64,
    /// Probability that a frame's features are lost (0..1).
    pub drop_rate: f64,
    /// Features lost in the servo steps `[start, start + len)` (counted from the first step
    /// after the motion probe).
    #[serde(default)]
    pub lost_steps: Option<[usize; 2]>,
    /// Probability that a frame's points carry a non-finite coordinate (NaN or infinity).
    #[serde(default)]
    pub non_finite_rate: f64,
    /// Extra pixel noise (640x480 pixels) while the controller explores: its initial
    /// Jacobian is estimated from noisy differences.
    #[serde(default)]
    pub exploration_noise_px: f64,
    /// The camera repeats one frame (same image, same stamp) in the steps
    /// `[start, start + len)`.
    #[serde(default)]
    pub stall_steps: Option<[usize; 2]>,
    /// The arm applies every command this many control periods late.
    #[serde(default)]
    pub arm_lag_steps: usize,
    /// The camera is knocked (2 degrees about a random axis and 1 cm) at this step.
    #[serde(default)]
    pub camera_bump_step: Option<usize>,
}

impl Faults {
    /// Pixel noise and dropped frames only, checked.
    pub fn new(noise_px: f64, drop_rate: f64) -> Result<Self> {
        let f = Self {
            noise_px,
            drop_rate,
            ..Self::default()
        };
        f.validate()?;
        Ok(f)
    }

    /// Checks every field: noises finite and >= 0, rates in [0, 1), a lag of at most 30
    /// periods (one second).
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| Err(Error::InvalidParam { field, reason });
        for (field, v) in [
            ("noise_px", self.noise_px),
            ("exploration_noise_px", self.exploration_noise_px),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("{v} must be finite and >= 0"));
            }
        }
        for (field, v) in [
            ("drop_rate", self.drop_rate),
            ("non_finite_rate", self.non_finite_rate),
        ] {
            if !(0.0..1.0).contains(&v) {
                return bad(field, format!("{v} must be in [0, 1)"));
            }
        }
        if self.arm_lag_steps > 30 {
            return bad(
                "arm_lag_steps",
                format!("{} must be at most 30", self.arm_lag_steps),
            );
        }
        Ok(())
    }
}

/// A standard normal draw (Box-Muller), from a seeded generator.
pub(crate) fn normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The point faults of one servo step applied to the provider's points (pixels):
/// the lost window, a non-finite coordinate, exploration noise. The randomness is drawn every
/// step, so the sequence does not depend on outcomes. `width_px` scales the 640-pixel noise.
pub fn perturb(
    points: Option<Vec<[f64; 2]>>,
    faults: &Faults,
    servo_step: usize,
    exploring: bool,
    width_px: u32,
    rng: &mut impl Rng,
) -> Option<Vec<[f64; 2]>> {
    let non_finite = rng.random::<f64>() < faults.non_finite_rate;
    let which: usize = rng.random_range(0..64);
    let value = if rng.random::<bool>() {
        f64::NAN
    } else {
        f64::INFINITY
    };
    let noise: Vec<[f64; 2]> = (0..16).map(|_| [normal(rng), normal(rng)]).collect();
    if let Some([start, len]) = faults.lost_steps
        && (start..start + len).contains(&servo_step)
    {
        return None;
    }
    let mut points = points?;
    if exploring && faults.exploration_noise_px > 0.0 {
        let sigma = faults.exploration_noise_px * f64::from(width_px) / 640.0;
        for (p, n) in points.iter_mut().zip(noise.iter().cycle()) {
            p[0] += sigma * n[0];
            p[1] += sigma * n[1];
        }
    }
    if non_finite && !points.is_empty() {
        let k = which % (2 * points.len());
        points[k / 2][k % 2] = value;
    }
    Some(points)
}

/// A camera that repeats one frame, image and stamp, in the steps `[start, start + len)`
/// (a driver whose stream stalled).
pub struct StalledCamera<C> {
    /// The camera underneath.
    pub inner: C,
    stall: Option<[usize; 2]>,
    step: usize,
    last: Option<CameraFrame>,
}

impl<C> StalledCamera<C> {
    /// `inner`, stalling in `stall` (none: a plain pass-through).
    pub fn new(inner: C, stall: Option<[usize; 2]>) -> Self {
        Self {
            inner,
            stall,
            step: 0,
            last: None,
        }
    }
}

impl<C: Camera> Camera for StalledCamera<C> {
    fn next_frame(&mut self, q_rad: &[f64]) -> Result<CameraFrame> {
        let step = self.step;
        self.step += 1;
        let stalled = self
            .stall
            .is_some_and(|[start, len]| (start..start + len).contains(&step));
        if stalled && let Some(last) = &self.last {
            // The world goes on (the simulator's events advance); the image does not.
            self.inner.next_frame(q_rad)?;
            return Ok(last.clone());
        }
        let frame = self.inner.next_frame(q_rad)?;
        if self.stall.is_some() {
            self.last = Some(frame.clone());
        }
        Ok(frame)
    }
}

/// An arm that applies every command `lag` control periods late (zero velocity until the
/// first command comes through).
pub struct LaggingArm<A> {
    /// The arm underneath.
    pub inner: A,
    lag: usize,
    queue: VecDeque<Vec<f64>>,
}

impl<A: Arm> LaggingArm<A> {
    /// `inner` with `lag` periods of delay (0: a plain pass-through).
    pub fn new(inner: A, lag: usize) -> Self {
        Self {
            inner,
            lag,
            queue: VecDeque::new(),
        }
    }
}

impl<A: Arm> Arm for LaggingArm<A> {
    fn joint_positions_rad(&self) -> &[f64] {
        self.inner.joint_positions_rad()
    }

    fn limits(&self) -> Result<ArmLimits> {
        self.inner.limits()
    }

    fn send_joint_velocities(&mut self, q_dot_rad_per_sec: &[f64]) -> Result<bool> {
        self.queue.push_back(q_dot_rad_per_sec.to_vec());
        let applied = if self.queue.len() > self.lag {
            self.queue.pop_front().unwrap_or_default()
        } else {
            vec![0.0; q_dot_rad_per_sec.len()]
        };
        self.inner.send_joint_velocities(&applied)
    }
}

/// The fault classes of the campaign ([`crate::campaign`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum FaultClass {
    /// No fault (the baseline of every cell).
    None,
    /// Gaussian pixel noise, sigma 0.5 px (640x480).
    #[cfg_attr(feature = "clap", value(name = "noise-0.5"))]
    #[serde(rename = "noise-0.5")]
    Noise05,
    /// Gaussian pixel noise, sigma 1 px.
    #[cfg_attr(feature = "clap", value(name = "noise-1"))]
    #[serde(rename = "noise-1")]
    Noise1,
    /// Gaussian pixel noise, sigma 2 px.
    #[cfg_attr(feature = "clap", value(name = "noise-2"))]
    #[serde(rename = "noise-2")]
    Noise2,
    /// 10% of the frames' features lost.
    #[cfg_attr(feature = "clap", value(name = "drop-10"))]
    #[serde(rename = "drop-10")]
    Drop10,
    /// 30% of the frames' features lost.
    #[cfg_attr(feature = "clap", value(name = "drop-30"))]
    #[serde(rename = "drop-30")]
    Drop30,
    /// The moving occluder crosses between the camera and the target.
    Occluder,
    /// Every feature lost for 0.5 s (15 frames) from the 30th servo step.
    #[cfg_attr(feature = "clap", value(name = "lost-0.5s"))]
    #[serde(rename = "lost-0.5s")]
    Lost,
    /// The camera knocked (2 degrees, 1 cm) at step 40.
    #[cfg_attr(feature = "clap", value(name = "camera-bump"))]
    CameraBump,
    /// The spotlight and the light colour change (the illumination variation).
    Illumination,
    /// The initial Jacobian explored under 3 px noise.
    #[cfg_attr(feature = "clap", value(name = "bad-jacobian"))]
    BadJacobian,
    /// A NaN or infinite coordinate in 5% of the frames.
    #[cfg_attr(feature = "clap", value(name = "non-finite"))]
    NonFinite,
    /// The camera repeats one frame for 0.5 s from step 40.
    #[cfg_attr(feature = "clap", value(name = "stalled-camera"))]
    StalledCamera,
    /// Every command applied two periods (67 ms) late.
    #[cfg_attr(feature = "clap", value(name = "arm-lag"))]
    ArmLag,
}

impl FaultClass {
    /// Every class, in the campaign's order.
    pub const ALL: [FaultClass; 14] = [
        Self::None,
        Self::Noise05,
        Self::Noise1,
        Self::Noise2,
        Self::Drop10,
        Self::Drop30,
        Self::Occluder,
        Self::Lost,
        Self::CameraBump,
        Self::Illumination,
        Self::BadJacobian,
        Self::NonFinite,
        Self::StalledCamera,
        Self::ArmLag,
    ];

    /// The name in files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Noise05 => "noise-0.5",
            Self::Noise1 => "noise-1",
            Self::Noise2 => "noise-2",
            Self::Drop10 => "drop-10",
            Self::Drop30 => "drop-30",
            Self::Occluder => "occluder",
            Self::Lost => "lost-0.5s",
            Self::CameraBump => "camera-bump",
            Self::Illumination => "illumination",
            Self::BadJacobian => "bad-jacobian",
            Self::NonFinite => "non-finite",
            Self::StalledCamera => "stalled-camera",
            Self::ArmLag => "arm-lag",
        }
    }

    /// Sets this class's faults (and scene variation) on `config`, replacing any others.
    pub fn configure(self, config: &mut ServoConfig) {
        let mut f = Faults::default();
        let mut variation = None;
        match self {
            Self::None => {}
            Self::Noise05 => f.noise_px = 0.5,
            Self::Noise1 => f.noise_px = 1.0,
            Self::Noise2 => f.noise_px = 2.0,
            Self::Drop10 => f.drop_rate = 0.1,
            Self::Drop30 => f.drop_rate = 0.3,
            Self::Occluder => variation = Some(Variation::Occlusion),
            Self::Lost => f.lost_steps = Some([30, 15]),
            Self::CameraBump => f.camera_bump_step = Some(40),
            Self::Illumination => variation = Some(Variation::Illumination),
            Self::BadJacobian => f.exploration_noise_px = 3.0,
            Self::NonFinite => f.non_finite_rate = 0.05,
            Self::StalledCamera => f.stall_steps = Some([40, 15]),
            Self::ArmLag => f.arm_lag_steps = 2,
        }
        config.faults = f;
        config.variation = variation;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn checked_faults() {
        assert!(Faults::new(-1.0, 0.0).is_err());
        assert!(Faults::new(0.0, 1.0).is_err());
        assert!(Faults::new(1.0, 0.1).is_ok());
        let f = Faults {
            arm_lag_steps: 31,
            ..Faults::default()
        };
        assert!(f.validate().is_err());
        let f = Faults {
            non_finite_rate: f64::NAN,
            ..Faults::default()
        };
        assert!(f.validate().is_err());
    }

    #[test]
    fn the_lost_window_and_non_finite_points() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let pts = Some(vec![[1.0, 2.0], [3.0, 4.0]]);
        let lost = Faults {
            lost_steps: Some([5, 3]),
            ..Faults::default()
        };
        for step in 0..10 {
            let out = perturb(pts.clone(), &lost, step, false, 640, &mut rng);
            assert_eq!(out.is_none(), (5..8).contains(&step), "step {step}");
        }
        let bad = Faults {
            non_finite_rate: 0.5,
            ..Faults::default()
        };
        let outs: Vec<_> = (0..200)
            .map(|s| perturb(pts.clone(), &bad, s, false, 640, &mut rng).unwrap())
            .collect();
        let hit = outs
            .iter()
            .filter(|p| p.iter().flatten().any(|v| !v.is_finite()))
            .count();
        assert!((60..140).contains(&hit), "{hit} of 200");
        // Exploration noise only while exploring.
        let ex = Faults {
            exploration_noise_px: 2.0,
            ..Faults::default()
        };
        assert_eq!(perturb(pts.clone(), &ex, 0, false, 640, &mut rng), pts);
        assert_ne!(perturb(pts.clone(), &ex, 0, true, 640, &mut rng), pts);
    }

    #[test]
    fn every_class_configures_a_valid_config() {
        use geotask_sim::task::TaskName;
        for class in FaultClass::ALL {
            let mut c =
                ServoConfig::new(TaskName::Hammering, crate::provider::ProviderKind::Oracle);
            class.configure(&mut c);
            c.validate().unwrap();
            let json = serde_json::to_string(&class).unwrap();
            assert_eq!(json, format!("\"{}\"", class.as_str()));
        }
    }
}
