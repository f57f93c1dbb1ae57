//! The Kinova Gen3 7-DoF arm: the embedded URDF fixture, its named links and limits, the
//! approximate link radii of its visual model, and a one-call constructor.

use nalgebra::Isometry3;

use crate::chain::Chain;
use crate::error::Result;
use crate::urdf::{ChainSpec, load};
use crate::visual::VisualModel;

/// The project's Gen3 URDF (`fixtures/kinova_gen3.urdf`), embedded at compile time.
pub const GEN3_URDF: &str = include_str!("../../../fixtures/kinova_gen3.urdf");

/// The Gen3's base link.
pub const GEN3_BASE_LINK: &str = "base_link";

/// The Gen3's tool flange (the chain's tip).
pub const GEN3_TIP_LINK: &str = "EndEffector_Link";

/// The Gen3's number of actuated joints.
pub const GEN3_DOF: usize = 7;

/// Every Gen3 joint's speed limit in the fixture, rad/s (50 deg/s).
pub const GEN3_SPEED_LIMIT_RAD_PER_SEC: f64 = 0.8727;

/// The published position of the `EndEffector_Link` origin at the zero configuration, m,
/// in `base_link` (shared reference README; "about", to 0.1 mm).
pub const GEN3_ZERO_EFFECTOR_POSITION_M: [f64; 3] = [0.0, -0.0249, 1.1874];

/// Capsule radius of each drawn link, m: the large actuators (joints 1-4) are about 92 mm
/// across and the small ones (5-7) about 72 mm, the base about 100 mm (approximations of the
/// manufacturer's drawings; the end-effector flange is drawn as part of the bracelet).
pub const GEN3_LINK_RADII_M: [(&str, f64); 8] = [
    ("base_link", 0.050),
    ("Shoulder_Link", 0.046),
    ("HalfArm1_Link", 0.046),
    ("HalfArm2_Link", 0.046),
    ("ForeArm_Link", 0.046),
    ("SphericalWrist1_Link", 0.036),
    ("SphericalWrist2_Link", 0.036),
    ("Bracelet_Link", 0.036),
];

/// The Gen3 chain `base_link -> EndEffector_Link` from the embedded fixture.
///
/// ```
/// let chain = geotask_kinova::gen3()?;
/// assert_eq!(chain.dof(), 7);
/// assert_eq!(chain.joints()[1].name, "Actuator2");
/// assert!(chain.joints()[0].lower.is_infinite()); // joint 1 is continuous
/// # Ok::<(), geotask_kinova::Error>(())
/// ```
///
/// # Errors
/// None in practice (the fixture is tested); the loader's errors are passed on.
pub fn gen3() -> Result<Chain> {
    load(GEN3_URDF, &ChainSpec::gen3(), "embedded Gen3 fixture")
}

/// The Gen3's visual model for `chain` (a Gen3 chain, possibly with a tool frame, which is
/// not drawn): one capsule per link with the radii of [`GEN3_LINK_RADII_M`].
///
/// # Errors
/// [`crate::Error::VisualModel`] if `chain` lacks one of the Gen3's links.
pub fn gen3_visual_model(chain: &Chain) -> Result<VisualModel> {
    VisualModel::from_chain(chain, &GEN3_LINK_RADII_M)
}

/// The Gen3 chain and its visual model together.
#[derive(Debug, Clone, PartialEq)]
pub struct Gen3 {
    /// The kinematic chain (with the tool frame, if one was appended).
    pub chain: Chain,
    /// Capsules per link, in link frames, indexed by the chain's frames.
    pub visual: VisualModel,
}

impl Gen3 {
    /// The bare arm: effector = `EndEffector_Link`.
    ///
    /// # Errors
    /// As [`gen3`].
    pub fn new() -> Result<Self> {
        let chain = gen3()?;
        let visual = gen3_visual_model(&chain)?;
        Ok(Self { chain, visual })
    }

    /// The arm with a tool frame `name` at `effector_from_tool`, which becomes the effector.
    ///
    /// # Errors
    /// As [`Chain::with_tool`].
    pub fn with_tool(name: &str, effector_from_tool: Isometry3<f64>) -> Result<Self> {
        let chain = gen3()?.with_tool(name, effector_from_tool)?;
        let visual = gen3_visual_model(&chain)?;
        Ok(Self { chain, visual })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn fixture_loads_with_the_published_figures() {
        let chain = gen3().unwrap();
        assert_eq!(chain.dof(), 7);
        let names: Vec<_> = chain.frames().iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "base_link",
                "Shoulder_Link",
                "HalfArm1_Link",
                "HalfArm2_Link",
                "ForeArm_Link",
                "SphericalWrist1_Link",
                "SphericalWrist2_Link",
                "Bracelet_Link",
                "EndEffector_Link"
            ]
        );
        for (i, joint) in chain.joints().iter().enumerate() {
            assert_eq!(joint.name, format!("Actuator{}", i + 1));
            assert_eq!(joint.velocity_limit, GEN3_SPEED_LIMIT_RAD_PER_SEC);
            assert_eq!(joint.is_bounded(), i % 2 == 1, "{}", joint.name);
        }
        let limits_deg: Vec<f64> = [1, 3, 5]
            .iter()
            .map(|&i| chain.joints()[i].upper.to_degrees())
            .collect();
        for (got, want) in limits_deg.iter().zip([128.9, 147.8, 120.3]) {
            assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        }
        let mass: f64 = chain
            .frames()
            .iter()
            .filter_map(|f| f.inertial.as_ref().map(|i| i.mass_kg))
            .sum();
        assert!((mass - 8.1885).abs() < 1e-9, "{mass}");
    }

    #[test]
    fn zero_configuration_effector_matches_the_published_position() {
        let chain = gen3().unwrap();
        let p = chain
            .base_from_effector(&[0.0; 7])
            .unwrap()
            .translation
            .vector;
        let want = Vector3::from(GEN3_ZERO_EFFECTOR_POSITION_M);
        assert!((p - want).norm() < 1e-4, "{p:?}");
        // Effector z axis points up at zero (flange faces the ceiling).
        let r = chain.base_from_effector(&[0.0; 7]).unwrap().rotation;
        assert!((r * Vector3::z() - Vector3::z()).norm() < 1e-9);
    }

    #[test]
    fn tool_frame_is_the_new_effector() {
        let offset = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.12),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
        );
        let arm = Gen3::with_tool("hammer", offset).unwrap();
        let q = [0.2, -0.4, 0.1, 1.0, -0.3, 0.7, 0.5];
        let bare = gen3().unwrap();
        let want = bare.base_from_effector(&q).unwrap() * offset;
        let got = arm.chain.base_from_effector(&q).unwrap();
        assert!((got.translation.vector - want.translation.vector).norm() < 1e-12);
        assert!(got.rotation.angle_to(&want.rotation) < 1e-12);
        assert_eq!(arm.chain.frames().last().unwrap().name, "hammer");
        // The tool is not drawn by the arm's model; the eight arm links are.
        assert_eq!(arm.visual.links.len(), 8);
    }
}
