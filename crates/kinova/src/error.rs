//! The kinova crate's one error type: every variant names the joint, link, field or file at fault.

/// Everything that can go wrong when loading a chain, computing kinematics, solving IK or
/// driving the simulated arm.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The URDF text could not be parsed as a robot description.
    #[error("{source_name}: not a valid URDF: {message}")]
    Urdf {
        /// Where the text came from (a file path, or a label such as `"embedded Gen3 fixture"`).
        source_name: String,
        /// The parser's message.
        message: String,
    },
    /// A joint declares a `type` that URDF does not define.
    #[error("{source_name}: joint {joint:?} has unknown type {kind:?}")]
    UnknownJointType {
        /// Where the text came from.
        source_name: String,
        /// The joint's name.
        joint: String,
        /// The type string as written.
        kind: String,
    },
    /// A joint type URDF defines but a serial chain of 1-DoF joints cannot hold
    /// (`floating`, `planar`, `spherical`).
    #[error("joint {joint:?} has type {kind}, which a serial 1-DoF chain does not support")]
    UnsupportedJointType {
        /// The joint's name.
        joint: String,
        /// The URDF type name.
        kind: &'static str,
    },
    /// A link named by a joint or by the chain specification is not declared.
    #[error("link {link:?} (named by {referenced_by}) is not declared in the URDF")]
    MissingLink {
        /// The link's name.
        link: String,
        /// Who named it, e.g. `joint "Actuator3" (child)` or `the chain's tip`.
        referenced_by: String,
    },
    /// Two links or joints share a name.
    #[error("the URDF declares {what} {name:?} more than once")]
    DuplicateName {
        /// `"link"` or `"joint"`.
        what: &'static str,
        /// The repeated name.
        name: String,
    },
    /// A link is the child of more than one joint, so the joints do not form a tree.
    #[error("link {link:?} is the child of both joint {first:?} and joint {second:?}")]
    MultipleParents {
        /// The link.
        link: String,
        /// One parent joint.
        first: String,
        /// Another parent joint.
        second: String,
    },
    /// Walking from the tip towards the base came back to a link already visited.
    #[error("the joints form a cycle through link {link:?} (via joint {joint:?})")]
    Cycle {
        /// A link on the cycle.
        link: String,
        /// The joint that closed the cycle.
        joint: String,
    },
    /// The tip link is not a descendant of the base link.
    #[error(
        "link {tip:?} is not connected to base link {base:?} (the walk up from it ends at {root:?})"
    )]
    NotConnected {
        /// The chain's base link.
        base: String,
        /// The chain's tip link.
        tip: String,
        /// The root the upward walk from the tip ended at.
        root: String,
    },
    /// The chain has a different number of actuated joints than required.
    #[error("the chain {base:?} -> {tip:?} has {found} actuated joints, expected {expected}")]
    JointCount {
        /// The chain's base link.
        base: String,
        /// The chain's tip link.
        tip: String,
        /// The required number.
        expected: usize,
        /// The number found.
        found: usize,
    },
    /// A joint's axis is zero or not finite.
    #[error("joint {joint:?} has an unusable axis {axis:?} (zero or not finite)")]
    InvalidAxis {
        /// The joint's name.
        joint: String,
        /// The axis as written.
        axis: [f64; 3],
    },
    /// A joint's origin has a non-finite coordinate.
    #[error("joint {joint:?} has a non-finite origin (xyz {xyz:?}, rpy {rpy:?})")]
    InvalidOrigin {
        /// The joint's name.
        joint: String,
        /// Translation as written, metres.
        xyz: [f64; 3],
        /// Roll, pitch, yaw as written, radians.
        rpy: [f64; 3],
    },
    /// A bounded joint's position limits are not finite or not ordered.
    #[error("joint {joint:?} has invalid position limits [{lower}, {upper}]")]
    InvalidLimits {
        /// The joint's name.
        joint: String,
        /// Lower limit (rad or m).
        lower: f64,
        /// Upper limit (rad or m).
        upper: f64,
    },
    /// A joint's speed limit is not a positive finite number.
    #[error("joint {joint:?} has an invalid speed limit {value} (must be positive and finite)")]
    InvalidVelocityLimit {
        /// The joint's name.
        joint: String,
        /// The value as written.
        value: f64,
    },
    /// A configuration, velocity or command vector of the wrong length.
    #[error("{what} has {found} values, the chain has {expected} joints")]
    Length {
        /// Which vector (`"configuration"`, `"velocity command"`, ...).
        what: &'static str,
        /// The chain's joint count.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// A joint value (position, velocity command) that is NaN or infinite.
    #[error("{what} for joint {joint:?} is not finite ({value})")]
    NonFinite {
        /// Which vector (`"configuration"`, `"velocity command"`, ...).
        what: &'static str,
        /// The joint's name.
        joint: String,
        /// The offending value.
        value: f64,
    },
    /// A joint position outside the joint's limits where a valid state is required.
    #[error("joint {joint:?} position {value} is outside its limits [{lower}, {upper}]")]
    OutOfLimits {
        /// The joint's name.
        joint: String,
        /// The position given.
        value: f64,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
    /// A frame index past the end of the chain.
    #[error("frame index {index} is out of range: the chain has {count} frames")]
    FrameIndex {
        /// The index given.
        index: usize,
        /// The number of frames.
        count: usize,
    },
    /// A parameter outside its documented range.
    #[error("{field} = {value} is out of range: {expected}")]
    Parameter {
        /// The parameter's name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What was expected, in words.
        expected: &'static str,
    },
    /// A pose (target, tool or grasp offset) with a non-finite component.
    #[error("{what} has a non-finite component")]
    NonFinitePose {
        /// Which pose.
        what: &'static str,
    },
    /// A 3x3 matrix given as a rotation that is not orthonormal with determinant +1.
    #[error(
        "{what} is not a rotation matrix (|R R^T - I| = {deviation:.3e}, det = {determinant:.6})"
    )]
    NotARotation {
        /// Which input.
        what: &'static str,
        /// Frobenius norm of `R R^T - I`.
        deviation: f64,
        /// The determinant.
        determinant: f64,
    },
    /// A visual-model table that does not match the chain's frames.
    #[error("visual model: {what}")]
    VisualModel {
        /// What does not match.
        what: String,
    },
}

/// The kinova crate's result type.
pub type Result<T> = std::result::Result<T, Error>;
