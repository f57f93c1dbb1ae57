//! Loading a [`Chain`] from a URDF with `urdf-rs`: validates the link/joint graph (declared
//! links, one parent per link, no cycles), extracts the serial chain between two named links,
//! and converts origins, axes, limits and inertials.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::chain::{Chain, Frame, Inertial, Joint, JointKind};
use crate::error::{Error, Result};

/// Which chain to extract from a URDF: the base and tip links by name and, optionally, the
/// number of actuated joints the chain must have.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChainSpec {
    /// The chain's base link (frame 0; all poses are expressed in it).
    pub base_link: String,
    /// The chain's tip link (the effector unless a tool frame is appended).
    pub tip_link: String,
    /// The number of actuated (non-fixed) joints required, if any.
    pub joint_count: Option<usize>,
}

impl ChainSpec {
    /// A chain from `base_link` to `tip_link` with any number of joints.
    pub fn new(base_link: &str, tip_link: &str) -> Self {
        Self {
            base_link: base_link.to_owned(),
            tip_link: tip_link.to_owned(),
            joint_count: None,
        }
    }

    /// Requires exactly `count` actuated joints.
    pub fn with_joint_count(mut self, count: usize) -> Self {
        self.joint_count = Some(count);
        self
    }

    /// The Kinova Gen3 chain: `base_link` -> `EndEffector_Link`, 7 joints.
    pub fn gen3() -> Self {
        Self::new(crate::gen3::GEN3_BASE_LINK, crate::gen3::GEN3_TIP_LINK)
            .with_joint_count(crate::gen3::GEN3_DOF)
    }
}

impl Chain {
    /// Parses URDF text and extracts the chain `spec.base_link -> spec.tip_link`.
    ///
    /// Joint types: `revolute`, `continuous`, `prismatic` (actuated) and `fixed` (folded into
    /// the chain as a frame without a joint). Revolute and prismatic joints need finite
    /// ordered `<limit lower upper>`; every actuated joint needs a positive `velocity`.
    ///
    /// # Errors
    /// [`Error::Urdf`] (not parseable), [`Error::UnknownJointType`],
    /// [`Error::UnsupportedJointType`], [`Error::DuplicateName`], [`Error::MissingLink`],
    /// [`Error::MultipleParents`], [`Error::Cycle`], [`Error::NotConnected`],
    /// [`Error::JointCount`], [`Error::InvalidAxis`], [`Error::InvalidOrigin`],
    /// [`Error::InvalidLimits`], [`Error::InvalidVelocityLimit`]; each names the joint or link.
    ///
    /// ```
    /// use geotask_kinova::{Chain, ChainSpec};
    /// let urdf = r#"<robot name="two">
    ///   <link name="a"/><link name="b"/>
    ///   <joint name="j" type="continuous">
    ///     <origin xyz="0 0 1" rpy="0 0 0"/><parent link="a"/><child link="b"/>
    ///     <axis xyz="0 0 1"/><limit effort="1" velocity="1"/>
    ///   </joint>
    /// </robot>"#;
    /// let chain = Chain::from_urdf_str(urdf, &ChainSpec::new("a", "b"))?;
    /// assert_eq!(chain.dof(), 1);
    /// let err = Chain::from_urdf_str(urdf, &ChainSpec::new("a", "c")).unwrap_err();
    /// assert!(err.to_string().contains("\"c\""));
    /// # Ok::<(), geotask_kinova::Error>(())
    /// ```
    pub fn from_urdf_str(urdf: &str, spec: &ChainSpec) -> Result<Self> {
        load(urdf, spec, "URDF text")
    }

    /// Reads and loads a URDF file ([`Chain::from_urdf_str`]); errors name the file.
    ///
    /// # Errors
    /// [`Error::Urdf`] when the file cannot be read, and everything
    /// [`Chain::from_urdf_str`] returns.
    pub fn from_urdf_file(path: &Path, spec: &ChainSpec) -> Result<Self> {
        let source_name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|err| Error::Urdf {
            source_name: source_name.clone(),
            message: format!("cannot read the file: {err}"),
        })?;
        load(&text, spec, &source_name)
    }
}

/// Loads a chain from URDF text; `source_name` labels parse errors.
pub(crate) fn load(urdf: &str, spec: &ChainSpec, source_name: &str) -> Result<Chain> {
    let robot = urdf_rs::read_from_string(urdf).map_err(|err| {
        // urdf-rs reports an unknown joint type as a serde message without the joint's name:
        // find the joint ourselves so the error names it.
        match find_unknown_joint_type(urdf) {
            Some((joint, kind)) => Error::UnknownJointType {
                source_name: source_name.to_owned(),
                joint,
                kind,
            },
            None => Error::Urdf {
                source_name: source_name.to_owned(),
                message: err.to_string(),
            },
        }
    })?;
    from_robot(&robot, spec)
}

/// Builds the chain from a parsed robot.
fn from_robot(robot: &urdf_rs::Robot, spec: &ChainSpec) -> Result<Chain> {
    let mut links: HashMap<&str, &urdf_rs::Link> = HashMap::new();
    for link in &robot.links {
        if links.insert(link.name.as_str(), link).is_some() {
            return Err(Error::DuplicateName {
                what: "link",
                name: link.name.clone(),
            });
        }
    }
    let mut joint_names = HashSet::new();
    // child link -> the joint whose child it is
    let mut parent_joint: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    for joint in &robot.joints {
        if !joint_names.insert(joint.name.as_str()) {
            return Err(Error::DuplicateName {
                what: "joint",
                name: joint.name.clone(),
            });
        }
        for (link, role) in [(&joint.parent.link, "parent"), (&joint.child.link, "child")] {
            if !links.contains_key(link.as_str()) {
                return Err(Error::MissingLink {
                    link: link.clone(),
                    referenced_by: format!("joint {:?} ({role})", joint.name),
                });
            }
        }
        if let Some(first) = parent_joint.insert(joint.child.link.as_str(), joint) {
            return Err(Error::MultipleParents {
                link: joint.child.link.clone(),
                first: first.name.clone(),
                second: joint.name.clone(),
            });
        }
    }
    for (link, role) in [
        (&spec.base_link, "the chain's base"),
        (&spec.tip_link, "the chain's tip"),
    ] {
        if !links.contains_key(link.as_str()) {
            return Err(Error::MissingLink {
                link: link.clone(),
                referenced_by: role.to_owned(),
            });
        }
    }
    check_acyclic(robot, &parent_joint)?;

    // Walk up from the tip to the base.
    let mut path: Vec<&urdf_rs::Joint> = Vec::new();
    let mut current = spec.tip_link.as_str();
    while current != spec.base_link {
        match parent_joint.get(current) {
            Some(joint) => {
                path.push(joint);
                current = joint.parent.link.as_str();
            }
            None => {
                return Err(Error::NotConnected {
                    base: spec.base_link.clone(),
                    tip: spec.tip_link.clone(),
                    root: current.to_owned(),
                });
            }
        }
    }
    path.reverse();

    let mut frames = vec![Frame {
        name: spec.base_link.clone(),
        joint_name: None,
        joint: None,
        parent_from_origin: Isometry3::identity(),
        inertial: links.get(spec.base_link.as_str()).and_then(|l| inertial(l)),
    }];
    let mut joints = Vec::new();
    for urdf_joint in path {
        let frame_index = frames.len();
        let parent_from_origin = origin(urdf_joint)?;
        let kind = match urdf_joint.joint_type {
            urdf_rs::JointType::Revolute => Some(JointKind::Revolute),
            urdf_rs::JointType::Continuous => Some(JointKind::Continuous),
            urdf_rs::JointType::Prismatic => Some(JointKind::Prismatic),
            urdf_rs::JointType::Fixed => None,
            urdf_rs::JointType::Floating => return Err(unsupported(urdf_joint, "floating")),
            urdf_rs::JointType::Planar => return Err(unsupported(urdf_joint, "planar")),
            urdf_rs::JointType::Spherical => return Err(unsupported(urdf_joint, "spherical")),
        };
        let joint_index = match kind {
            None => None,
            Some(kind) => {
                joints.push(actuated(urdf_joint, kind, frame_index)?);
                Some(joints.len() - 1)
            }
        };
        frames.push(Frame {
            name: urdf_joint.child.link.clone(),
            joint_name: Some(urdf_joint.name.clone()),
            joint: joint_index,
            parent_from_origin,
            inertial: links
                .get(urdf_joint.child.link.as_str())
                .and_then(|l| inertial(l)),
        });
    }
    if let Some(expected) = spec.joint_count
        && expected != joints.len()
    {
        return Err(Error::JointCount {
            base: spec.base_link.clone(),
            tip: spec.tip_link.clone(),
            expected,
            found: joints.len(),
        });
    }
    Ok(Chain::from_parts(frames, joints))
}

/// Rejects any cycle in the joint graph (each link has at most one parent by now, so a cycle
/// is an upward walk that returns to a link).
fn check_acyclic(
    robot: &urdf_rs::Robot,
    parent_joint: &HashMap<&str, &urdf_rs::Joint>,
) -> Result<()> {
    let mut acyclic: HashSet<&str> = HashSet::new();
    for link in &robot.links {
        let mut on_walk: HashSet<&str> = HashSet::new();
        let mut current = link.name.as_str();
        loop {
            if acyclic.contains(current) {
                break;
            }
            on_walk.insert(current);
            let Some(joint) = parent_joint.get(current) else {
                break;
            };
            let parent = joint.parent.link.as_str();
            if on_walk.contains(parent) {
                return Err(Error::Cycle {
                    link: parent.to_owned(),
                    joint: joint.name.clone(),
                });
            }
            current = parent;
        }
        acyclic.extend(on_walk);
    }
    Ok(())
}

fn unsupported(joint: &urdf_rs::Joint, kind: &'static str) -> Error {
    Error::UnsupportedJointType {
        joint: joint.name.clone(),
        kind,
    }
}

/// The joint's `<origin>` as `parent_from_joint_origin` (URDF rpy: `R = Rz(y) Ry(p) Rx(r)`).
fn origin(joint: &urdf_rs::Joint) -> Result<Isometry3<f64>> {
    let xyz = joint.origin.xyz.0;
    let rpy = joint.origin.rpy.0;
    if !xyz.iter().chain(rpy.iter()).all(|v| v.is_finite()) {
        return Err(Error::InvalidOrigin {
            joint: joint.name.clone(),
            xyz,
            rpy,
        });
    }
    Ok(pose_from_xyz_rpy(xyz, rpy))
}

/// `Isometry3` from URDF `xyz` (m) and `rpy` (rad, fixed-axis roll, pitch, yaw).
pub(crate) fn pose_from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// Converts an actuated joint, validating axis and limits.
fn actuated(joint: &urdf_rs::Joint, kind: JointKind, frame: usize) -> Result<Joint> {
    let raw = joint.axis.xyz.0;
    let axis_vector = Vector3::new(raw[0], raw[1], raw[2]);
    let norm = axis_vector.norm();
    if !norm.is_finite() || norm < 1e-12 {
        return Err(Error::InvalidAxis {
            joint: joint.name.clone(),
            axis: raw,
        });
    }
    let axis = Unit::new_normalize(axis_vector);
    let limit = &joint.limit;
    let (lower, upper) = match kind {
        JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
        JointKind::Revolute | JointKind::Prismatic => {
            if !(limit.lower.is_finite() && limit.upper.is_finite() && limit.lower <= limit.upper) {
                return Err(Error::InvalidLimits {
                    joint: joint.name.clone(),
                    lower: limit.lower,
                    upper: limit.upper,
                });
            }
            (limit.lower, limit.upper)
        }
    };
    if !(limit.velocity.is_finite() && limit.velocity > 0.0) {
        return Err(Error::InvalidVelocityLimit {
            joint: joint.name.clone(),
            value: limit.velocity,
        });
    }
    Ok(Joint {
        name: joint.name.clone(),
        kind,
        axis,
        lower,
        upper,
        velocity_limit: limit.velocity,
        effort_limit: limit.effort,
        frame,
    })
}

/// The link's inertial, when it has a positive mass and finite figures.
fn inertial(link: &urdf_rs::Link) -> Option<Inertial> {
    let i = &link.inertial;
    let figures = [
        i.mass.value,
        i.inertia.ixx,
        i.inertia.ixy,
        i.inertia.ixz,
        i.inertia.iyy,
        i.inertia.iyz,
        i.inertia.izz,
    ];
    let origin_ok = i
        .origin
        .xyz
        .iter()
        .chain(i.origin.rpy.iter())
        .all(|v| v.is_finite());
    if !(i.mass.value > 0.0 && origin_ok && figures.iter().all(|v| v.is_finite())) {
        return None;
    }
    let t = &i.inertia;
    Some(Inertial {
        mass_kg: i.mass.value,
        link_from_com: pose_from_xyz_rpy(i.origin.xyz.0, i.origin.rpy.0),
        inertia_kg_m2: Matrix3::new(
            t.ixx, t.ixy, t.ixz, //
            t.ixy, t.iyy, t.iyz, //
            t.ixz, t.iyz, t.izz,
        ),
    })
}

/// The URDF joint types.
const JOINT_TYPES: [&str; 7] = [
    "revolute",
    "continuous",
    "prismatic",
    "fixed",
    "floating",
    "planar",
    "spherical",
];

/// Scans the raw text for a `<joint ... type="...">` whose type URDF does not define, and
/// returns the joint's name and the type. Only used to name the joint in an error after
/// urdf-rs has already rejected the text.
fn find_unknown_joint_type(urdf: &str) -> Option<(String, String)> {
    let mut rest = urdf;
    while let Some(start) = rest.find("<joint") {
        let after = &rest[start + "<joint".len()..];
        let end = after.find('>')?;
        let tag = &after[..end];
        rest = &after[end..];
        if !tag.starts_with(|c: char| c.is_whitespace()) {
            continue;
        }
        let Some(kind) = attribute(tag, "type") else {
            continue;
        };
        if !JOINT_TYPES.contains(&kind.as_str()) {
            let name = attribute(tag, "name").unwrap_or_else(|| "<unnamed>".to_owned());
            return Some((name, kind));
        }
    }
    None
}

/// The value of `key="..."` (or `key='...'`) in the text of an opening tag.
fn attribute(tag: &str, key: &str) -> Option<String> {
    let mut rest = tag;
    while let Some(pos) = rest.find(key) {
        let before_ok = rest[..pos]
            .chars()
            .next_back()
            .is_none_or(|c| c.is_whitespace());
        let after = rest[pos + key.len()..].trim_start();
        rest = &rest[pos + key.len()..];
        if !before_ok {
            continue;
        }
        let Some(after_eq) = after.strip_prefix('=') else {
            continue;
        };
        let after_eq = after_eq.trim_start();
        let quote = after_eq.chars().next()?;
        if quote != '"' && quote != '\'' {
            continue;
        }
        let value = &after_eq[1..];
        let close = value.find(quote)?;
        return Some(value[..close].to_owned());
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gen3::GEN3_URDF;

    const TWO_LINKS: &str = r#"<robot name="t">
      <link name="a"/><link name="b"/><link name="c"/>
      <joint name="j1" type="revolute">
        <origin xyz="0 0 1" rpy="0 0 0"/><parent link="a"/><child link="b"/>
        <axis xyz="0 0 2"/><limit lower="-1" upper="1" effort="1" velocity="0.5"/>
      </joint>
      <joint name="j2" type="prismatic">
        <origin xyz="1 0 0" rpy="0 0 0"/><parent link="b"/><child link="c"/>
        <axis xyz="1 0 0"/><limit lower="0" upper="0.3" effort="1" velocity="0.1"/>
      </joint>
    </robot>"#;

    fn spec(base: &str, tip: &str) -> ChainSpec {
        ChainSpec::new(base, tip)
    }

    #[test]
    fn loads_revolute_and_prismatic_joints() {
        let chain = Chain::from_urdf_str(TWO_LINKS, &spec("a", "c")).unwrap();
        assert_eq!(chain.dof(), 2);
        assert_eq!(chain.joints()[0].axis.into_inner(), Vector3::z()); // normalised
        let p = chain
            .base_from_effector(&[std::f64::consts::FRAC_PI_2, 0.2])
            .unwrap();
        // j1 turns the x-offset of 1.2 m onto +y.
        assert!((p.translation.vector - Vector3::new(0.0, 1.2, 1.0)).norm() < 1e-12);
        let jacobian = chain.jacobian(&[0.0, 0.1]).unwrap();
        assert!(
            (jacobian.column(1) - nalgebra::Vector6::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0)).norm()
                < 1e-12
        );
        // A sub-chain is extracted by name.
        assert_eq!(
            Chain::from_urdf_str(TWO_LINKS, &spec("b", "c"))
                .unwrap()
                .dof(),
            1
        );
    }

    #[test]
    fn missing_link_is_named() {
        let urdf = GEN3_URDF.replace(r#"<link name="ForeArm_Link">"#, r#"<link name="Forearm">"#);
        match Chain::from_urdf_str(&urdf, &ChainSpec::gen3()).unwrap_err() {
            Error::MissingLink {
                link,
                referenced_by,
            } => {
                assert_eq!(link, "ForeArm_Link");
                assert!(referenced_by.contains("Actuator4"), "{referenced_by}");
            }
            other => panic!("{other:?}"),
        }
        match Chain::from_urdf_str(GEN3_URDF, &spec("base_link", "Gripper")).unwrap_err() {
            Error::MissingLink {
                link,
                referenced_by,
            } => {
                assert_eq!(link, "Gripper");
                assert_eq!(referenced_by, "the chain's tip");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn cycle_is_rejected() {
        let urdf = TWO_LINKS.replace(
            "</robot>",
            r#"<joint name="back" type="fixed"><parent link="c"/><child link="a"/></joint></robot>"#,
        );
        match Chain::from_urdf_str(&urdf, &spec("a", "c")).unwrap_err() {
            Error::Cycle { link, joint } => {
                assert!(["a", "b", "c"].contains(&link.as_str()));
                assert!(["j1", "j2", "back"].contains(&joint.as_str()));
            }
            other => panic!("{other:?}"),
        }
        // A second parent for a link is also not a tree.
        let urdf = TWO_LINKS.replace(
            "</robot>",
            r#"<joint name="extra" type="fixed"><parent link="a"/><child link="c"/></joint></robot>"#,
        );
        assert!(matches!(
            Chain::from_urdf_str(&urdf, &spec("a", "c")).unwrap_err(),
            Error::MultipleParents { link, .. } if link == "c"
        ));
    }

    #[test]
    fn unknown_joint_type_names_the_joint() {
        let urdf = GEN3_URDF.replace(
            r#"<joint name="Actuator3" type="continuous">"#,
            r#"<joint name="Actuator3" type="rotary">"#,
        );
        match Chain::from_urdf_str(&urdf, &ChainSpec::gen3()).unwrap_err() {
            Error::UnknownJointType { joint, kind, .. } => {
                assert_eq!(joint, "Actuator3");
                assert_eq!(kind, "rotary");
            }
            other => panic!("{other:?}"),
        }
        let urdf = GEN3_URDF.replace(
            r#"<joint name="Actuator3" type="continuous">"#,
            r#"<joint name="Actuator3" type="floating">"#,
        );
        assert_eq!(
            Chain::from_urdf_str(&urdf, &ChainSpec::gen3()).unwrap_err(),
            Error::UnsupportedJointType {
                joint: "Actuator3".into(),
                kind: "floating"
            }
        );
    }

    #[test]
    fn wrong_joint_count_is_rejected() {
        let err = Chain::from_urdf_str(
            GEN3_URDF,
            &spec("base_link", "EndEffector_Link").with_joint_count(6),
        )
        .unwrap_err();
        assert!(
            matches!(
                err,
                Error::JointCount {
                    expected: 6,
                    found: 7,
                    ..
                }
            ),
            "{err:?}"
        );
        // Turning one actuator into a fixed joint leaves six: the Gen3 spec refuses it.
        let urdf = GEN3_URDF.replace(
            r#"<joint name="Actuator5" type="continuous">"#,
            r#"<joint name="Actuator5" type="fixed">"#,
        );
        assert!(matches!(
            Chain::from_urdf_str(&urdf, &ChainSpec::gen3()).unwrap_err(),
            Error::JointCount {
                expected: 7,
                found: 6,
                ..
            }
        ));
    }

    #[test]
    fn disconnected_and_malformed_inputs_are_typed_errors() {
        let err = Chain::from_urdf_str(TWO_LINKS, &spec("c", "a")).unwrap_err();
        assert!(
            matches!(err, Error::NotConnected { ref root, .. } if root == "a"),
            "{err:?}"
        );
        let err =
            Chain::from_urdf_str("<robot name='x'><link name='a'", &spec("a", "a")).unwrap_err();
        assert!(matches!(err, Error::Urdf { .. }), "{err:?}");
        let urdf = TWO_LINKS.replace(r#"lower="-1" upper="1""#, r#"lower="1" upper="-1""#);
        assert!(matches!(
            Chain::from_urdf_str(&urdf, &spec("a", "c")).unwrap_err(),
            Error::InvalidLimits { joint, .. } if joint == "j1"
        ));
        let urdf = TWO_LINKS.replace(r#"<axis xyz="0 0 2"/>"#, r#"<axis xyz="0 0 0"/>"#);
        assert!(matches!(
            Chain::from_urdf_str(&urdf, &spec("a", "c")).unwrap_err(),
            Error::InvalidAxis { joint, .. } if joint == "j1"
        ));
        let urdf = TWO_LINKS.replace(r#"velocity="0.5""#, r#"velocity="0""#);
        assert!(matches!(
            Chain::from_urdf_str(&urdf, &spec("a", "c")).unwrap_err(),
            Error::InvalidVelocityLimit { joint, .. } if joint == "j1"
        ));
        let urdf = TWO_LINKS.replace(r#"<link name="c"/>"#, r#"<link name="c"/><link name="c"/>"#);
        assert!(matches!(
            Chain::from_urdf_str(&urdf, &spec("a", "c")).unwrap_err(),
            Error::DuplicateName { what: "link", .. }
        ));
        let err =
            Chain::from_urdf_file(Path::new("/nonexistent/arm.urdf"), &spec("a", "c")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/arm.urdf"), "{err}");
    }

    #[test]
    fn attribute_scanner_reads_either_quote() {
        assert_eq!(
            attribute(r#" name="x" type='y'"#, "type").as_deref(),
            Some("y")
        );
        assert_eq!(
            attribute(r#" subtype="x" type="z""#, "type").as_deref(),
            Some("z")
        );
        assert_eq!(attribute(r#" name="x""#, "type"), None);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        /// The fuzz target's entry point (crates/kinova/fuzz): a damaged fixture URDF (bytes
        /// overwritten, or cut) is a typed error or a chain, never a panic.
        #[test]
        fn damaged_urdf_text_never_panics(
            cut in 0usize..20_000,
            edits in proptest::collection::vec((0usize..20_000, 0u8..128), 0..8),
        ) {
            let mut bytes = crate::gen3::GEN3_URDF.as_bytes().to_vec();
            for (at, b) in edits {
                let n = bytes.len();
                bytes[at % n] = b;
            }
            bytes.truncate(cut.min(bytes.len()));
            if let Ok(text) = std::str::from_utf8(&bytes)
                && let Ok(chain) = Chain::from_urdf_str(text, &ChainSpec::gen3())
            {
                let q = vec![0.0; chain.dof()];
                let _ = chain.base_from_effector(&q);
                let _ = chain.jacobian(&q);
            }
        }
    }
}
