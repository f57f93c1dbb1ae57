//! The hardware boundary of the closed loop (docs/UVS.md "Arm and camera"): what the loop
//! needs from an arm and from a camera, and the simulator's implementations.
//!
//! The loop ([`crate::servo::run_trial`]) reads the arm's joint positions and limits, sends
//! joint velocities once per camera frame, and takes the next camera image. It never sees a
//! camera model or a robot model: a real driver (Kortex API, ROS 2 `ros2_control` velocity
//! controller, a `sensor_msgs/Image` subscriber) implements these two traits and nothing
//! else. The ground truth a simulated frame carries is for judging success, never for
//! control.

use geotask_kinova::SimArm;
use geotask_sim::raster::RgbFrame;
use geotask_sim::truth::FrameTruth;
use geotask_sim::video::RobotScene;
use geotask_uvs::ArmLimits;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::error::Result;

/// A joint-velocity-commanded arm.
///
/// A real driver must: report the measured joint positions (rad, the URDF's joint order);
/// give the position limits (rad; `None` for a continuous joint) and the speed limits
/// (rad/s) the controller's safety layer keeps; and apply a velocity command for one control
/// period (1/30 s, the camera's), refusing a non-finite one and never exceeding a limit.
pub trait Arm {
    /// Joint positions now, rad.
    fn joint_positions_rad(&self) -> &[f64];
    /// Position and speed limits.
    fn limits(&self) -> Result<ArmLimits>;
    /// Applies joint velocities (rad/s) for one control period; `true` when the arm had to
    /// clamp the command (a speed or position limit).
    fn send_joint_velocities(&mut self, q_dot_rad_per_sec: &[f64]) -> Result<bool>;
}

/// One camera image.
#[derive(Debug, Clone)]
pub struct CameraFrame {
    /// The image.
    pub image: RgbFrame,
    /// Capture time, nanoseconds since the run's start.
    pub stamp_nanos: u64,
    /// The simulator's ground truth of the frame (`None` from a real camera).
    pub truth: Option<FrameTruth>,
}

/// A camera fixed in the world (eye-to-hand, the thesis's setup).
///
/// A real driver must return the newest image no older than one control period, with its
/// stamp; `q_rad` (the arm's joint positions when the frame is asked for) is what the
/// simulator renders and a real camera ignores.
pub trait Camera {
    /// The next image.
    fn next_frame(&mut self, q_rad: &[f64]) -> Result<CameraFrame>;
}

impl Arm for SimArm {
    fn joint_positions_rad(&self) -> &[f64] {
        self.q()
    }

    fn limits(&self) -> Result<ArmLimits> {
        let c = self.chain();
        let (lo, hi, v) = (c.lower_limits(), c.upper_limits(), c.velocity_limits());
        let position = lo
            .iter()
            .zip(&hi)
            .map(|(&l, &h)| (l.is_finite() && h.is_finite()).then_some([l, h]))
            .collect();
        Ok(ArmLimits::new(position, v)?)
    }

    fn send_joint_velocities(&mut self, q_dot_rad_per_sec: &[f64]) -> Result<bool> {
        Ok(self.step(q_dot_rad_per_sec)?.clamped())
    }
}

/// The simulator's camera: renders the robot scene for the arm's joint positions, one
/// control step (1/30 s) per frame, with the run's events (the occlusion variation's
/// occluder) at their steps.
pub struct SimCamera {
    /// The scene rendered.
    pub scene: RobotScene,
    step: u32,
    bump: Option<(u32, Isometry3<f64>)>,
}

impl SimCamera {
    /// A camera at the run's first step.
    pub fn new(scene: RobotScene) -> Self {
        Self {
            scene,
            step: 0,
            bump: None,
        }
    }

    /// The camera is knocked at `step` (a fault, [`crate::faults`]): turned 2 degrees about
    /// a random axis and moved 1 cm in a random direction (both drawn from `seed`), and
    /// stays there.
    pub fn bump(mut self, step: Option<usize>, seed: u64) -> Self {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut unit = || {
            let v = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            v.try_normalize(1e-9).unwrap_or_else(Vector3::x)
        };
        let (axis, dir) = (unit(), unit());
        let delta = Isometry3::from_parts(
            Translation3::from(dir * 0.01),
            UnitQuaternion::from_scaled_axis(axis * 2f64.to_radians()),
        );
        self.bump = step.map(|s| (u32::try_from(s).unwrap_or(u32::MAX), delta));
        self
    }
}

impl Camera for SimCamera {
    fn next_frame(&mut self, q_rad: &[f64]) -> Result<CameraFrame> {
        if let Some((at, delta)) = self.bump
            && at == self.step
        {
            let camera = &mut self.scene.world.camera;
            camera.world_from_camera *= delta;
        }
        let (image, truth) = self.scene.render_step(q_rad, self.step)?;
        let stamp_nanos = u64::from(self.step) * 1_000_000_000 / 30;
        self.step = self.step.saturating_add(1);
        Ok(CameraFrame {
            image,
            stamp_nanos,
            truth: Some(truth),
        })
    }
}
