//! A serial kinematic chain precomputed into a flat array: forward kinematics of every link
//! frame, the geometric Jacobian, and its time-free helpers (manipulability, condition number).
//!
//! Conventions (URDF, ROS REP 103): a link frame is the frame of the joint that moves it; the
//! transform from a parent link to its child at joint value `q` is
//! `parent_from_child = parent_from_joint_origin * motion(axis, q)`, where `motion` is a
//! rotation by `q` rad about the joint axis (revolute, continuous) or a translation by `q` m
//! along it (prismatic). All poses are expressed in the chain's base frame.

use nalgebra::{
    Isometry3, Matrix3, Matrix6xX, Point3, Quaternion, Translation3, Unit, UnitQuaternion, Vector3,
};

use crate::error::{Error, Result};

/// How an actuated joint moves its child link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, bounded by position limits (rad).
    Revolute,
    /// Rotation about the axis without position limits (the limits are `±inf`).
    Continuous,
    /// Translation along the axis, bounded by position limits (m).
    Prismatic,
}

impl JointKind {
    /// The URDF type name.
    pub fn urdf_name(self) -> &'static str {
        match self {
            Self::Revolute => "revolute",
            Self::Continuous => "continuous",
            Self::Prismatic => "prismatic",
        }
    }
}

/// One actuated joint of the chain, with its limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// The URDF joint name (e.g. `"Actuator1"`).
    pub name: String,
    /// How the joint moves.
    pub kind: JointKind,
    /// The unit axis in the joint's (= the child link's) frame.
    pub axis: Unit<Vector3<f64>>,
    /// Lower position limit: rad (revolute), m (prismatic), `-inf` for continuous joints.
    pub lower: f64,
    /// Upper position limit: rad (revolute), m (prismatic), `+inf` for continuous joints.
    pub upper: f64,
    /// Speed limit, rad/s (revolute, continuous) or m/s (prismatic); positive and finite.
    pub velocity_limit: f64,
    /// Effort limit as written in the URDF, N·m or N (informative; not enforced).
    pub effort_limit: f64,
    /// Index into [`Chain::frames`] of the link this joint moves.
    pub frame: usize,
}

impl Joint {
    /// Whether the joint has finite position limits.
    pub fn is_bounded(&self) -> bool {
        self.lower.is_finite() && self.upper.is_finite()
    }

    /// Whether `value` lies within the position limits (always true for continuous joints,
    /// false for non-finite values).
    pub fn within_limits(&self, value: f64) -> bool {
        value.is_finite() && value >= self.lower && value <= self.upper
    }

    /// `value` clamped into the position limits (unchanged for continuous joints).
    pub fn clamp(&self, value: f64) -> f64 {
        value.clamp(self.lower, self.upper)
    }
}

/// The mass properties of a link (URDF `<inertial>`), in the link's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Inertial {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Pose of the centre-of-mass frame in the link frame.
    pub link_from_com: Isometry3<f64>,
    /// Inertia tensor about the centre of mass, in the centre-of-mass frame, kg·m².
    pub inertia_kg_m2: Matrix3<f64>,
}

/// One link frame along the chain, from the base (index 0) to the tip (last).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The link's name (e.g. `"Shoulder_Link"`), or the tool frame's name.
    pub name: String,
    /// The URDF joint that attaches this link to the previous frame (`None` for the base).
    pub joint_name: Option<String>,
    /// Index into [`Chain::joints`] of the actuated joint that moves this frame, if any
    /// (`None` for the base, fixed joints and the tool frame).
    pub joint: Option<usize>,
    /// The fixed transform from the previous frame to this frame at joint value 0
    /// (the URDF joint `<origin>`; identity for the base).
    pub parent_from_origin: Isometry3<f64>,
    /// The link's mass properties, where the URDF gives them.
    pub inertial: Option<Inertial>,
}

/// How one segment of the flat hot-loop array moves.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    Fixed,
    Rotate {
        joint: usize,
        axis: Unit<Vector3<f64>>,
    },
    /// A rotation about the joint frame's +z axis (every Gen3 joint): half the flops.
    RotateZ {
        joint: usize,
    },
    Translate {
        joint: usize,
        axis: Unit<Vector3<f64>>,
    },
}

/// The hot-loop record of frame `k + 1`: the fixed transform from frame `k` and the motion.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    parent_from_origin: Isometry3<f64>,
    motion: Motion,
}

/// A serial chain of link frames from a base link to a tip link, with its actuated joints.
///
/// Built from a URDF by [`Chain::from_urdf_str`] (or [`crate::gen3`] for the embedded Kinova
/// Gen3 fixture). Frame 0 is the base link (identity pose); the last frame is the *effector*
/// (the tip link, or the tool frame appended by [`Chain::with_tool`]).
///
/// ```
/// let chain = geotask_kinova::gen3()?;
/// let q = [0.0; 7];
/// let base_from_effector = chain.base_from_effector(&q)?;
/// let p = base_from_effector.translation.vector;
/// assert!((p.z - 1.1874).abs() < 1e-3);
/// let poses = chain.forward(&q)?; // one pose per frame, base first
/// assert_eq!(poses.len(), chain.frames().len());
/// # Ok::<(), geotask_kinova::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    frames: Vec<Frame>,
    joints: Vec<Joint>,
    segments: Vec<Segment>,
}

impl Chain {
    /// Assembles a chain from its frames and joints (used by the URDF loader).
    ///
    /// Preconditions (checked by the loader): frame 0 has no joint; each joint's `frame`
    /// names the frame whose `joint` is that joint's index, in increasing order.
    pub(crate) fn from_parts(frames: Vec<Frame>, joints: Vec<Joint>) -> Self {
        let segments = frames
            .iter()
            .skip(1)
            .map(|frame| Segment {
                parent_from_origin: frame.parent_from_origin,
                motion: match frame
                    .joint
                    .and_then(|j| joints.get(j).map(|joint| (j, joint)))
                {
                    None => Motion::Fixed,
                    Some((j, joint)) => match joint.kind {
                        JointKind::Revolute | JointKind::Continuous
                            if joint.axis.into_inner() == Vector3::z() =>
                        {
                            Motion::RotateZ { joint: j }
                        }
                        JointKind::Revolute | JointKind::Continuous => Motion::Rotate {
                            joint: j,
                            axis: joint.axis,
                        },
                        JointKind::Prismatic => Motion::Translate {
                            joint: j,
                            axis: joint.axis,
                        },
                    },
                },
            })
            .collect();
        Self {
            frames,
            joints,
            segments,
        }
    }

    /// Appends a tool frame at the effector: the new frame (named `name`) is fixed at
    /// `effector_from_tool` from the current effector and becomes the chain's effector, so
    /// [`Chain::base_from_effector`], [`Chain::jacobian`] and the IK refer to it.
    ///
    /// # Errors
    /// [`Error::NonFinitePose`] if the offset has a non-finite component.
    pub fn with_tool(mut self, name: &str, effector_from_tool: Isometry3<f64>) -> Result<Self> {
        if !isometry_is_finite(&effector_from_tool) {
            return Err(Error::NonFinitePose {
                what: "tool offset effector_from_tool",
            });
        }
        self.frames.push(Frame {
            name: name.to_owned(),
            joint_name: None,
            joint: None,
            parent_from_origin: effector_from_tool,
            inertial: None,
        });
        self.segments.push(Segment {
            parent_from_origin: effector_from_tool,
            motion: Motion::Fixed,
        });
        Ok(self)
    }

    /// The link frames, base first, effector last.
    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }

    /// The actuated joints in chain order (the order of a configuration vector).
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// The number of actuated joints (the length of a configuration vector).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The index of the effector frame (the last one).
    pub fn effector_index(&self) -> usize {
        self.frames.len().saturating_sub(1)
    }

    /// The index of the frame called `name`, if there is one.
    pub fn frame_index(&self, name: &str) -> Option<usize> {
        self.frames.iter().position(|f| f.name == name)
    }

    /// Lower position limits, one per joint (`-inf` for continuous joints).
    pub fn lower_limits(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.lower).collect()
    }

    /// Upper position limits, one per joint (`+inf` for continuous joints).
    pub fn upper_limits(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.upper).collect()
    }

    /// Speed limits, rad/s (or m/s), one per joint.
    pub fn velocity_limits(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.velocity_limit).collect()
    }

    /// Checks that `q` has one finite value per joint.
    ///
    /// # Errors
    /// [`Error::Length`] or [`Error::NonFinite`] naming the joint.
    pub fn check_configuration(&self, q: &[f64]) -> Result<()> {
        check_joint_vector(&self.joints, q, "configuration")
    }

    /// Checks [`Chain::check_configuration`] and that every bounded joint is within its limits.
    ///
    /// # Errors
    /// As [`Chain::check_configuration`], and [`Error::OutOfLimits`] naming the joint.
    pub fn check_within_limits(&self, q: &[f64]) -> Result<()> {
        self.check_configuration(q)?;
        for (joint, &value) in self.joints.iter().zip(q) {
            if !joint.within_limits(value) {
                return Err(Error::OutOfLimits {
                    joint: joint.name.clone(),
                    value,
                    lower: joint.lower,
                    upper: joint.upper,
                });
            }
        }
        Ok(())
    }

    /// Forward kinematics of every frame: `poses[k]` is `base_from_frame_k` (so `poses[0]` is
    /// the identity and the last pose is `base_from_effector`).
    ///
    /// # Errors
    /// [`Error::Length`] or [`Error::NonFinite`] for a bad configuration.
    pub fn forward(&self, q: &[f64]) -> Result<Vec<Isometry3<f64>>> {
        let mut poses = vec![Isometry3::identity(); self.frames.len()];
        self.forward_into(q, &mut poses)?;
        Ok(poses)
    }

    /// [`Chain::forward`] into a caller-owned buffer (no allocation); `poses` must have
    /// exactly one slot per frame.
    ///
    /// # Errors
    /// As [`Chain::forward`], and [`Error::Length`] when `poses` has the wrong length.
    pub fn forward_into(&self, q: &[f64], poses: &mut [Isometry3<f64>]) -> Result<()> {
        self.check_configuration(q)?;
        if poses.len() != self.frames.len() {
            return Err(Error::Length {
                what: "pose buffer (one per frame)",
                expected: self.frames.len(),
                found: poses.len(),
            });
        }
        let mut pose = Isometry3::identity();
        if let Some(first) = poses.first_mut() {
            *first = pose;
        }
        for (segment, slot) in self.segments.iter().zip(poses.iter_mut().skip(1)) {
            pose = advance(pose, segment, q);
            *slot = pose;
        }
        Ok(())
    }

    /// The pose of one frame in the base frame, `base_from_frame`.
    ///
    /// # Errors
    /// As [`Chain::forward`], and [`Error::FrameIndex`].
    pub fn base_from_frame(&self, frame: usize, q: &[f64]) -> Result<Isometry3<f64>> {
        self.check_configuration(q)?;
        if frame >= self.frames.len() {
            return Err(Error::FrameIndex {
                index: frame,
                count: self.frames.len(),
            });
        }
        Ok(self
            .segments
            .iter()
            .take(frame)
            .fold(Isometry3::identity(), |pose, segment| {
                advance(pose, segment, q)
            }))
    }

    /// The effector's pose in the base frame (the tip link, or the tool frame if one was
    /// appended), without allocating.
    ///
    /// # Errors
    /// As [`Chain::forward`].
    pub fn base_from_effector(&self, q: &[f64]) -> Result<Isometry3<f64>> {
        self.base_from_frame(self.effector_index(), q)
    }

    /// The geometric Jacobian of the effector (6 x dof, base frame, linear rows first:
    /// vx, vy, vz, wx, wy, wz), reference point = the effector frame's origin:
    /// `[v; w] = J q_dot`.
    ///
    /// # Errors
    /// As [`Chain::forward`].
    pub fn jacobian(&self, q: &[f64]) -> Result<Matrix6xX<f64>> {
        self.jacobian_of_frame(self.effector_index(), q)
    }

    /// The geometric Jacobian of any frame (reference point = that frame's origin); columns
    /// of joints after the frame are zero.
    ///
    /// # Errors
    /// As [`Chain::forward`], and [`Error::FrameIndex`].
    pub fn jacobian_of_frame(&self, frame: usize, q: &[f64]) -> Result<Matrix6xX<f64>> {
        let poses = self.forward(q)?;
        let mut jacobian = Matrix6xX::zeros(self.dof());
        self.jacobian_from_poses(&poses, frame, &mut jacobian)?;
        Ok(jacobian)
    }

    /// Forward kinematics and the effector Jacobian in one pass into caller-owned buffers
    /// (no allocation): the hot path for controllers and the benchmark.
    ///
    /// # Errors
    /// As [`Chain::forward_into`], and [`Error::Length`] when `jacobian` is not 6 x dof.
    pub fn forward_and_jacobian_into(
        &self,
        q: &[f64],
        poses: &mut [Isometry3<f64>],
        jacobian: &mut Matrix6xX<f64>,
    ) -> Result<()> {
        self.forward_into(q, poses)?;
        self.jacobian_from_poses(poses, self.effector_index(), jacobian)
    }

    /// The geometric Jacobian of `frame` from already computed frame poses (the output of
    /// [`Chain::forward_into`]).
    ///
    /// Column `i` of a revolute joint with axis `z_i` and origin `p_i` (both in the base
    /// frame) is `[z_i x (p_frame - p_i); z_i]`; of a prismatic joint `[z_i; 0]` (Siciliano
    /// et al., *Robotics*, eq. 3.30).
    ///
    /// # Errors
    /// [`Error::Length`] for buffers of the wrong size, [`Error::FrameIndex`].
    pub fn jacobian_from_poses(
        &self,
        poses: &[Isometry3<f64>],
        frame: usize,
        jacobian: &mut Matrix6xX<f64>,
    ) -> Result<()> {
        if poses.len() != self.frames.len() {
            return Err(Error::Length {
                what: "pose buffer (one per frame)",
                expected: self.frames.len(),
                found: poses.len(),
            });
        }
        if jacobian.ncols() != self.dof() {
            return Err(Error::Length {
                what: "Jacobian buffer columns",
                expected: self.dof(),
                found: jacobian.ncols(),
            });
        }
        let Some(reference) = poses.get(frame) else {
            return Err(Error::FrameIndex {
                index: frame,
                count: self.frames.len(),
            });
        };
        let p_ref = reference.translation.vector;
        for (i, joint) in self.joints.iter().enumerate() {
            let mut column = jacobian.column_mut(i);
            match poses.get(joint.frame) {
                Some(joint_pose) if joint.frame <= frame => {
                    let z = joint_pose.rotation * joint.axis.into_inner();
                    match joint.kind {
                        JointKind::Revolute | JointKind::Continuous => {
                            let v = z.cross(&(p_ref - joint_pose.translation.vector));
                            column.fixed_rows_mut::<3>(0).copy_from(&v);
                            column.fixed_rows_mut::<3>(3).copy_from(&z);
                        }
                        JointKind::Prismatic => {
                            column.fixed_rows_mut::<3>(0).copy_from(&z);
                            column.fixed_rows_mut::<3>(3).fill(0.0);
                        }
                    }
                }
                _ => column.fill(0.0),
            }
        }
        Ok(())
    }

    /// The origin of every frame in the base frame, base first (handy for drawing a skeleton).
    ///
    /// # Errors
    /// As [`Chain::forward`].
    pub fn frame_origins(&self, q: &[f64]) -> Result<Vec<Point3<f64>>> {
        Ok(self
            .forward(q)?
            .iter()
            .map(|pose| Point3::from(pose.translation.vector))
            .collect())
    }
}

/// Pose of the next frame from the current one (hot loop; no checks).
#[inline]
fn advance(pose: Isometry3<f64>, segment: &Segment, q: &[f64]) -> Isometry3<f64> {
    let origin = pose * segment.parent_from_origin;
    match segment.motion {
        Motion::Fixed => origin,
        Motion::Rotate { joint, axis } => {
            let angle = q.get(joint).copied().unwrap_or(0.0);
            Isometry3::from_parts(
                origin.translation,
                origin.rotation * UnitQuaternion::from_axis_angle(&axis, angle),
            )
        }
        Motion::RotateZ { joint } => {
            let angle: f64 = q.get(joint).copied().unwrap_or(0.0);
            let (s, c) = (0.5 * angle).sin_cos();
            // origin.rotation * (c, 0, 0, s), expanded: w, i, j, k of the product.
            let r = origin.rotation.into_inner();
            let product = Quaternion::new(
                r.w * c - r.k * s,
                r.i * c + r.j * s,
                r.j * c - r.i * s,
                r.k * c + r.w * s,
            );
            Isometry3::from_parts(origin.translation, UnitQuaternion::new_unchecked(product))
        }
        Motion::Translate { joint, axis } => {
            let distance = q.get(joint).copied().unwrap_or(0.0);
            let shift = origin.rotation * (axis.into_inner() * distance);
            Isometry3::from_parts(
                Translation3::from(origin.translation.vector + shift),
                origin.rotation,
            )
        }
    }
}

/// Checks a per-joint vector: right length, every value finite.
pub(crate) fn check_joint_vector(
    joints: &[Joint],
    values: &[f64],
    what: &'static str,
) -> Result<()> {
    if values.len() != joints.len() {
        return Err(Error::Length {
            what,
            expected: joints.len(),
            found: values.len(),
        });
    }
    for (joint, &value) in joints.iter().zip(values) {
        if !value.is_finite() {
            return Err(Error::NonFinite {
                what,
                joint: joint.name.clone(),
                value,
            });
        }
    }
    Ok(())
}

/// Whether every component of an isometry is finite.
pub(crate) fn isometry_is_finite(pose: &Isometry3<f64>) -> bool {
    pose.translation.vector.iter().all(|v| v.is_finite())
        && pose.rotation.coords.iter().all(|v| v.is_finite())
}

/// Yoshikawa's manipulability `w = sqrt(det(J J^T))`, computed as the product of the singular
/// values of `J` (for a chain with fewer than 6 joints, `sqrt(det(J^T J))`). Zero at a
/// singularity; units mix metres and radians, so compare it only between configurations of
/// the same chain.
pub fn manipulability(jacobian: &Matrix6xX<f64>) -> f64 {
    jacobian.clone().singular_values().iter().product()
}

/// The 2-norm condition number `sigma_max / sigma_min` of the Jacobian over its
/// `min(6, dof)` singular values; `+inf` at a singularity (or for an empty matrix).
pub fn condition_number(jacobian: &Matrix6xX<f64>) -> f64 {
    let sv = jacobian.clone().singular_values();
    let max = sv.iter().copied().fold(0.0_f64, f64::max);
    let min = sv.iter().copied().fold(f64::INFINITY, f64::min);
    if sv.is_empty() || min <= 0.0 || !min.is_finite() {
        f64::INFINITY
    } else {
        max / min
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gen3::gen3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A random configuration within limits (continuous joints in [-pi, pi]).
    fn random_q(chain: &Chain, rng: &mut ChaCha8Rng) -> Vec<f64> {
        chain
            .joints()
            .iter()
            .map(|j| {
                let lo = j.lower.max(-std::f64::consts::PI);
                let hi = j.upper.min(std::f64::consts::PI);
                rng.random_range(lo..=hi)
            })
            .collect()
    }

    #[test]
    fn jacobian_matches_central_differences() {
        let chain = gen3().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let h = 1e-6;
        for _ in 0..50 {
            let q = random_q(&chain, &mut rng);
            let jacobian = chain.jacobian(&q).unwrap();
            for i in 0..chain.dof() {
                let mut plus = q.clone();
                let mut minus = q.clone();
                plus[i] += h;
                minus[i] -= h;
                let a = chain.base_from_effector(&plus).unwrap();
                let b = chain.base_from_effector(&minus).unwrap();
                let v = (a.translation.vector - b.translation.vector) / (2.0 * h);
                let w = (a.rotation * b.rotation.inverse()).scaled_axis() / (2.0 * h);
                for r in 0..3 {
                    assert!((jacobian[(r, i)] - v[r]).abs() < 1e-7, "v {r},{i}: {q:?}");
                    assert!(
                        (jacobian[(r + 3, i)] - w[r]).abs() < 1e-7,
                        "w {r},{i}: {q:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn jacobian_of_an_inner_frame_has_zero_columns_after_it() {
        let chain = gen3().unwrap();
        let q = [0.3, 0.5, -0.2, 1.0, 0.4, -0.6, 0.9];
        let jacobian = chain.jacobian_of_frame(3, &q).unwrap(); // HalfArm2_Link
        for i in 3..7 {
            assert!(jacobian.column(i).iter().all(|&v| v == 0.0));
        }
        assert!(jacobian.column(0).norm() > 0.5);
        assert!(matches!(
            chain.jacobian_of_frame(99, &q),
            Err(Error::FrameIndex {
                index: 99,
                count: 9
            })
        ));
    }

    #[test]
    fn joint_1_turns_the_arm_about_the_base_vertical() {
        let chain = gen3().unwrap();
        let mut q = [0.0; 7];
        q[0] = std::f64::consts::FRAC_PI_2;
        let p = chain.base_from_effector(&q).unwrap().translation.vector;
        // Joint 1's axis is -z in the base (the shoulder frame is flipped), so +90 deg
        // takes (0, -0.0249) to (-0.0249, 0).
        assert!(
            (p - Vector3::new(-0.0249, 0.0, 1.1874)).norm() < 1e-4,
            "{p:?}"
        );
    }

    #[test]
    fn joint_2_at_90_degrees_lays_the_arm_horizontal() {
        let chain = gen3().unwrap();
        let mut q = [0.0; 7];
        q[1] = std::f64::consts::FRAC_PI_2;
        let p = chain.base_from_effector(&q).unwrap().translation.vector;
        // Joint 2 sits at (0, -0.005375, 0.28481) with axis +y; the 0.90259 m above it swing
        // to +x.
        let want = Vector3::new(0.90259, -0.0249, 0.28481);
        assert!((p - want).norm() < 1e-4, "{p:?}");
    }

    #[test]
    fn a_single_joint_rotates_everything_after_it_rigidly_about_its_axis() {
        let chain = gen3().unwrap();
        let zero = chain.forward(&[0.0; 7]).unwrap();
        for (i, joint) in chain.joints().iter().enumerate() {
            let mut q = [0.0; 7];
            q[i] = 0.7;
            let moved = chain.forward(&q).unwrap();
            let pivot = zero[joint.frame].translation.vector;
            let axis = Unit::new_normalize(zero[joint.frame].rotation * joint.axis.into_inner());
            let turn = UnitQuaternion::from_axis_angle(&axis, 0.7);
            for k in 0..zero.len() {
                let p0 = zero[k].translation.vector;
                let want = if k >= joint.frame {
                    pivot + turn * (p0 - pivot)
                } else {
                    p0
                };
                assert!(
                    (moved[k].translation.vector - want).norm() < 1e-12,
                    "joint {i} frame {k}"
                );
            }
        }
    }

    #[test]
    fn buffers_and_one_shot_calls_agree() {
        let chain = gen3().unwrap();
        let q = [0.1, 0.4, -0.3, 1.2, 0.5, 0.9, -0.7];
        let mut poses = vec![Isometry3::identity(); chain.frames().len()];
        let mut jacobian = Matrix6xX::zeros(7);
        chain
            .forward_and_jacobian_into(&q, &mut poses, &mut jacobian)
            .unwrap();
        assert_eq!(poses, chain.forward(&q).unwrap());
        assert_eq!(jacobian, chain.jacobian(&q).unwrap());
        assert_eq!(
            *poses.last().unwrap(),
            chain.base_from_effector(&q).unwrap()
        );
        assert!(matches!(
            chain.forward_into(&q, &mut poses[..3]),
            Err(Error::Length {
                expected: 9,
                found: 3,
                ..
            })
        ));
        let mut narrow = Matrix6xX::zeros(6);
        assert!(
            chain
                .forward_and_jacobian_into(&q, &mut poses, &mut narrow)
                .is_err()
        );
    }

    #[test]
    fn bad_configurations_are_typed_errors_naming_the_joint() {
        let chain = gen3().unwrap();
        assert_eq!(
            chain.forward(&[0.0; 6]).unwrap_err(),
            Error::Length {
                what: "configuration",
                expected: 7,
                found: 6
            }
        );
        assert!(chain.jacobian(&[0.0; 8]).is_err());
        let mut q = [0.0; 7];
        q[4] = f64::INFINITY;
        match chain.base_from_effector(&q).unwrap_err() {
            Error::NonFinite { joint, .. } => assert_eq!(joint, "Actuator5"),
            other => panic!("{other:?}"),
        }
        q[4] = 0.0;
        q[3] = 3.0; // joint 4 is bounded at 2.58 rad
        match chain.check_within_limits(&q).unwrap_err() {
            Error::OutOfLimits { joint, .. } => assert_eq!(joint, "Actuator4"),
            other => panic!("{other:?}"),
        }
        q[3] = 0.0;
        q[0] = 100.0; // continuous
        assert!(chain.check_within_limits(&q).is_ok());
    }

    #[test]
    fn manipulability_and_condition_number_flag_the_stretched_singularity() {
        let chain = gen3().unwrap();
        // Zero configuration: the arm is stretched straight up, a singularity.
        let straight = chain.jacobian(&[0.0; 7]).unwrap();
        assert!(manipulability(&straight) < 1e-9);
        assert!(condition_number(&straight) > 1e6);
        let bent = chain
            .jacobian(&[0.0, 0.5, 0.0, 1.5, 0.0, 1.0, 0.0])
            .unwrap();
        assert!(manipulability(&bent) > 1e-4);
        let kappa = condition_number(&bent);
        assert!((1.0..100.0).contains(&kappa), "{kappa}");
    }

    #[test]
    fn tilted_axes_use_the_general_rotation_and_match_finite_differences() {
        let urdf = r#"<robot name="tilted">
          <link name="a"/><link name="b"/><link name="c"/>
          <joint name="j1" type="continuous">
            <origin xyz="0 0 0.3" rpy="0.2 0 0"/><parent link="a"/><child link="b"/>
            <axis xyz="1 1 0"/><limit effort="1" velocity="1"/>
          </joint>
          <joint name="j2" type="revolute">
            <origin xyz="0.4 0 0" rpy="0 0.5 0"/><parent link="b"/><child link="c"/>
            <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/>
          </joint>
        </robot>"#;
        let chain = Chain::from_urdf_str(urdf, &crate::ChainSpec::new("a", "c")).unwrap();
        let angle = 0.9;
        let moved = chain.base_from_effector(&[angle, 0.0]).unwrap();
        // Rodrigues about the tilted axis through (0, 0, 0.3).
        let zero = chain.forward(&[0.0, 0.0]).unwrap();
        let axis = Unit::new_normalize(zero[1].rotation * Vector3::new(1.0, 1.0, 0.0));
        let pivot = zero[1].translation.vector;
        let want = pivot
            + UnitQuaternion::from_axis_angle(&axis, angle) * (zero[2].translation.vector - pivot);
        assert!((moved.translation.vector - want).norm() < 1e-12);
        let q = [0.4, -0.7];
        let jacobian = chain.jacobian(&q).unwrap();
        let h = 1e-6;
        for i in 0..2 {
            let mut plus = q;
            let mut minus = q;
            plus[i] += h;
            minus[i] -= h;
            let a = chain.base_from_effector(&plus).unwrap();
            let b = chain.base_from_effector(&minus).unwrap();
            let v = (a.translation.vector - b.translation.vector) / (2.0 * h);
            let w = (a.rotation * b.rotation.inverse()).scaled_axis() / (2.0 * h);
            assert!((jacobian.fixed_view::<3, 1>(0, i) - v).norm() < 1e-7);
            assert!((jacobian.fixed_view::<3, 1>(3, i) - w).norm() < 1e-7);
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        #[test]
        fn poses_are_rigid_and_axes_are_unit(q in proptest::collection::vec(-3.0f64..3.0, 7)) {
            let chain = gen3().unwrap();
            let poses = chain.forward(&q).unwrap();
            for pose in &poses {
                let r = pose.rotation.to_rotation_matrix().into_inner();
                proptest::prop_assert!((r * r.transpose() - Matrix3::identity()).norm() < 1e-12);
            }
            let jacobian = chain.jacobian(&q).unwrap();
            for i in 0..7 {
                let w = jacobian.fixed_view::<3, 1>(3, i).norm();
                proptest::prop_assert!((w - 1.0).abs() < 1e-12);
            }
        }
    }
}
