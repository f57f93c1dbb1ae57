//! The environmental variations of the thesis's Tables 3.2 and 5.2 (Appendix A Fig. A.2):
//! their names and the fixed magnitudes of Table 3.2's settings. What each adds to a world
//! for the whole trial (a moved target, a messy background, an extra object, cards over a
//! face of the tool or the target, a second light) is built in [`scene`]; the run-time
//! events (the crossing occluder, the spotlight switching on, the tool leaving the view) are
//! planned by `video` and `RobotScene`. docs/SIM.md has the table with the thesis's wording.

use serde::{Deserialize, Serialize};

pub mod scene;

/// The environmental variations (Tables 3.2, 5.2; Appendix A Fig. A.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Variation {
    /// The target is placed at a random pose.
    #[cfg_attr(feature = "clap", value(name = "random-target"))]
    RandomTarget,
    /// The camera is moved (translated and turned) at random.
    #[cfg_attr(feature = "clap", value(name = "move-camera"))]
    MoveCamera,
    /// An object passes between the camera and the target.
    #[cfg_attr(feature = "clap", value(name = "occlusion"))]
    Occlusion,
    /// The tool leaves the field of view and comes back.
    #[cfg_attr(feature = "clap", value(name = "out-of-view"))]
    OutOfView,
    /// A spotlight switches on and the light colour changes.
    #[cfg_attr(feature = "clap", value(name = "illumination"))]
    Illumination,
    /// Table 3.2 (1): the target translated 45 mm on the table (seeded direction) and
    /// turned 20 degrees about the vertical (seeded sense) from its nominal pose.
    #[cfg_attr(feature = "clap", value(name = "change-target-1"))]
    #[serde(rename = "change-target-1")]
    ChangeTarget1,
    /// Table 3.2 (2): the target translated 75 mm and turned 40 degrees.
    #[cfg_attr(feature = "clap", value(name = "change-target-2"))]
    #[serde(rename = "change-target-2")]
    ChangeTarget2,
    /// Table 3.2 (3): a cluttered, high-contrast, many-coloured table and wall.
    #[cfg_attr(feature = "clap", value(name = "background-messy"))]
    BackgroundMessy,
    /// Table 3.2 (4): an extra object (a box or a mug) on the table beside the target.
    #[cfg_attr(feature = "clap", value(name = "extra-object"))]
    ExtraObject,
    /// Table 3.2 (5): a card stuck on one face of the tool, moving with it.
    #[cfg_attr(feature = "clap", value(name = "tool-occlusion"))]
    ToolOcclusion,
    /// Table 3.2 (6): a static card in front of one face of the target (its task points
    /// stay in sight).
    #[cfg_attr(feature = "clap", value(name = "target-occlusion"))]
    TargetOcclusion,
    /// Table 3.2 (7): a second light, opposite the main one, on for the whole trial.
    #[cfg_attr(feature = "clap", value(name = "opposite-light"))]
    OppositeLight,
}

/// Table 3.2 (1): how far `change-target-1` moves the target, metres.
pub const CHANGE_TARGET_1_M: f64 = 0.045;
/// Table 3.2 (1): how far `change-target-1` turns the target about the vertical, degrees.
pub const CHANGE_TARGET_1_DEG: f64 = 20.0;
/// Table 3.2 (2): how far `change-target-2` moves the target, metres.
pub const CHANGE_TARGET_2_M: f64 = 0.075;
/// Table 3.2 (2): how far `change-target-2` turns the target about the vertical, degrees.
pub const CHANGE_TARGET_2_DEG: f64 = 40.0;

impl Variation {
    /// All variations.
    pub const ALL: [Variation; 12] = [
        Self::RandomTarget,
        Self::MoveCamera,
        Self::Occlusion,
        Self::OutOfView,
        Self::Illumination,
        Self::ChangeTarget1,
        Self::ChangeTarget2,
        Self::BackgroundMessy,
        Self::ExtraObject,
        Self::ToolOcclusion,
        Self::TargetOcclusion,
        Self::OppositeLight,
    ];

    /// The seven settings of the thesis's Table 3.2, in its order.
    pub const TABLE_3_2: [Variation; 7] = [
        Self::ChangeTarget1,
        Self::ChangeTarget2,
        Self::BackgroundMessy,
        Self::ExtraObject,
        Self::ToolOcclusion,
        Self::TargetOcclusion,
        Self::OppositeLight,
    ];

    /// The command-line name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::RandomTarget => "random-target",
            Self::MoveCamera => "move-camera",
            Self::Occlusion => "occlusion",
            Self::OutOfView => "out-of-view",
            Self::Illumination => "illumination",
            Self::ChangeTarget1 => "change-target-1",
            Self::ChangeTarget2 => "change-target-2",
            Self::BackgroundMessy => "background-messy",
            Self::ExtraObject => "extra-object",
            Self::ToolOcclusion => "tool-occlusion",
            Self::TargetOcclusion => "target-occlusion",
            Self::OppositeLight => "opposite-light",
        }
    }

    /// The fixed change of the target's pose (distance in metres, turn in radians) of
    /// `change-target-1` / `-2`; `None` for the other variations.
    pub fn target_change(self) -> Option<(f64, f64)> {
        match self {
            Self::ChangeTarget1 => Some((CHANGE_TARGET_1_M, CHANGE_TARGET_1_DEG.to_radians())),
            Self::ChangeTarget2 => Some((CHANGE_TARGET_2_M, CHANGE_TARGET_2_DEG.to_radians())),
            _ => None,
        }
    }
}

impl std::fmt::Display for Variation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_through_serde_and_clap() {
        for v in Variation::ALL {
            assert_eq!(serde_json::to_value(v).unwrap(), v.as_str());
            let back: Variation = serde_json::from_value(v.as_str().into()).unwrap();
            assert_eq!(back, v);
            #[cfg(feature = "clap")]
            assert_eq!(
                <Variation as clap::ValueEnum>::from_str(v.as_str(), false).unwrap(),
                v
            );
        }
        for v in Variation::TABLE_3_2 {
            assert!(Variation::ALL.contains(&v));
        }
    }
}
