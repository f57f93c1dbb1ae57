//! `table7`'s layout: its rows (methods, each with its provider and the thesis's figures)
//! and columns (skill transfer, objects 1-4).

use geotask_sim::task::ObjectVariant;
use geotask_system::provider::ProviderKind;

/// The provider the `hand-tracking` row runs. The thesis's hand-tracking baseline (features
/// picked on the first frame by a person, then only tracked) has no provider of its own yet:
/// `tracked-oracle` (the ground truth's visible alternatives clicked on the first frame,
/// followed by KLT) stands in. The one place to change when a `hand-tracking` provider exists.
pub const HAND_TRACKING_PROVIDER: ProviderKind = ProviderKind::TrackedOracle;

/// The hammers the generalisation models are trained on (thesis 7.3.4: 10 demos each of
/// hammers A, B and C; D is unseen).
pub const GENERALISATION_OBJECTS: [ObjectVariant; 3] =
    [ObjectVariant::A, ObjectVariant::B, ObjectVariant::C];

/// A row of the table: a method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Row {
    /// Reference: the ground truth's points, UVS (not in the thesis's table).
    Oracle,
    /// Reference: the ground truth's points, calibrated IBVS (not in the thesis's table).
    CalibratedIbvs,
    /// Trajectory replay of one kinesthetic demo per object (thesis 7.3).
    Replay,
    /// Behaviour cloning trained on kinesthetic demos (thesis 7.3).
    Bc,
    /// Hand-tracking (thesis 5.5, 7.3): features picked on frame 0, then only tracked (runs
    /// the `tracked-oracle` provider, `servo --features hand-tracking`: `HAND_TRACKING_PROVIDER`).
    HandTracking,
    /// The learned system: trained hammering PP and LL runs with the tracker (`--model-dir`).
    Learned,
}

impl Row {
    /// Every row, in the table's order.
    pub const ALL: [Row; 6] = [
        Row::Oracle,
        Row::CalibratedIbvs,
        Row::Replay,
        Row::Bc,
        Row::HandTracking,
        Row::Learned,
    ];

    /// The name on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Row::Oracle => "oracle",
            Row::CalibratedIbvs => "calibrated-ibvs",
            Row::Replay => "replay",
            Row::Bc => "bc",
            Row::HandTracking => "hand-tracking",
            Row::Learned => "learned",
        }
    }

    /// The `servo --features` provider the row runs.
    pub fn provider(self) -> ProviderKind {
        match self {
            Row::Oracle => ProviderKind::Oracle,
            Row::CalibratedIbvs => ProviderKind::CalibratedIbvs,
            Row::Replay => ProviderKind::Replay,
            Row::Bc => ProviderKind::Bc,
            Row::HandTracking => HAND_TRACKING_PROVIDER,
            Row::Learned => ProviderKind::Learned,
        }
    }

    /// Whether the row's skill column runs other models than its object-1 column.
    pub(super) fn trains(self) -> bool {
        matches!(self, Row::Bc | Row::Learned)
    }

    /// The thesis's Table 7.4 figures: skill transfer, objects 1-4 (`None`: not in it).
    /// Read left to right from the thesis's table; behaviour cloning's row reads
    /// "60% F 20% 20% F" in the text the table survives as.
    pub(super) fn thesis(self) -> Option<[Thesis; 5]> {
        use Thesis::{Failed, Rate};
        match self {
            Row::Replay => Some([Rate(10); 5]),
            Row::Bc => Some([Rate(60), Failed, Rate(20), Rate(20), Failed]),
            Row::Learned => Some([Rate(100), Rate(100), Rate(90), Rate(100), Rate(70)]),
            Row::Oracle | Row::CalibratedIbvs | Row::HandTracking => None,
        }
    }
}

/// A figure of the thesis's table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Thesis {
    /// A success rate, percent.
    Rate(u32),
    /// "F": the method failed (did not train or never succeeded).
    Failed,
}

impl std::fmt::Display for Thesis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Thesis::Rate(p) => write!(f, "{p}%"),
            Thesis::Failed => write!(f, "F"),
        }
    }
}

/// A column of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Column {
    /// Skill transfer: hammer A, models trained on hammer A.
    Skill,
    /// Object 1-4: hammer A-D, models trained on [`GENERALISATION_OBJECTS`].
    Object(ObjectVariant),
}

impl Column {
    /// The name in files and in `--model-dir`: `skill`, `A` ... `D`.
    pub(super) fn name(self) -> String {
        match self {
            Column::Skill => "skill".to_owned(),
            Column::Object(o) => letter(o).to_owned(),
        }
    }

    /// The column's header.
    pub(super) fn header(self) -> String {
        match self {
            Column::Skill => "skill transfer (A)".to_owned(),
            Column::Object(o) => format!("object {} ({})", index(o), letter(o)),
        }
    }

    /// The hammer the trials hold.
    pub(super) fn object(self) -> ObjectVariant {
        match self {
            Column::Skill => ObjectVariant::A,
            Column::Object(o) => o,
        }
    }

    /// Index into [`Row::thesis`].
    pub(super) fn thesis_index(self) -> usize {
        match self {
            Column::Skill => 0,
            Column::Object(o) => index(o),
        }
    }
}

pub(super) fn letter(o: ObjectVariant) -> &'static str {
    match o {
        ObjectVariant::A => "A",
        ObjectVariant::B => "B",
        ObjectVariant::C => "C",
        ObjectVariant::D => "D",
    }
}

/// The thesis's object number of a hammer (A-D are objects 1-4).
pub(super) fn index(o: ObjectVariant) -> usize {
    match o {
        ObjectVariant::A => 1,
        ObjectVariant::B => 2,
        ObjectVariant::C => 3,
        ObjectVariant::D => 4,
    }
}
