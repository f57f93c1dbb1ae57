//! `table6`'s layout: its tables (6.2-6.5: which videos, which models), rows (the hammering
//! constraints PP and LL, per hammer), columns (methods) and the thesis's figures, read from
//! Tables 6.2-6.5 of the thesis (Acc and ConAcc, mean +/- sd over five evaluation videos).

use geotask_geometry::ConstraintKind;
use geotask_sim::task::ObjectVariant;
use geotask_sim::video::VideoKind;

/// The hammers the category models are trained on (thesis 6.5.3: A, B and C; D is unseen).
pub const CATEGORY: [ObjectVariant; 3] = [ObjectVariant::A, ObjectVariant::B, ObjectVariant::C];

/// One of the thesis's tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
pub enum TableId {
    /// Table 6.2: human evaluation videos (a person moving the hammer at random), models
    /// trained on the hammer's own human demos.
    #[value(name = "6.2")]
    #[serde(rename = "6.2")]
    T62,
    /// Table 6.3: human to robot, the same models on robot videos.
    #[value(name = "6.3")]
    #[serde(rename = "6.3")]
    T63,
    /// Table 6.4: interpolation, one model trained on hammers A, B, C, robot videos of each.
    #[value(name = "6.4")]
    #[serde(rename = "6.4")]
    T64,
    /// Table 6.5: extrapolation, the same model on robot videos of hammer D (unseen).
    #[value(name = "6.5")]
    #[serde(rename = "6.5")]
    T65,
}

impl TableId {
    /// Every table, in order.
    pub const ALL: [TableId; 4] = [TableId::T62, TableId::T63, TableId::T64, TableId::T65];

    /// The name on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            TableId::T62 => "6.2",
            TableId::T63 => "6.3",
            TableId::T64 => "6.4",
            TableId::T65 => "6.5",
        }
    }

    /// What the table shows.
    pub fn title(self) -> &'static str {
        match self {
            TableId::T62 => "human evaluation videos, models trained on the hammer's human demos",
            TableId::T63 => "human -> robot: the same models on robot videos",
            TableId::T64 => "interpolation: one model trained on hammers A, B, C; robot videos",
            TableId::T65 => "extrapolation: the A, B, C model on robot videos of hammer D",
        }
    }

    /// The evaluation videos' kind.
    pub fn videos(self) -> VideoKind {
        match self {
            TableId::T62 => VideoKind::HumanRandom,
            _ => VideoKind::RobotRandom,
        }
    }

    /// Whether the hammer is one of the table's rows.
    pub fn holds(self, o: ObjectVariant) -> bool {
        match self {
            TableId::T62 | TableId::T63 => true,
            TableId::T64 => CATEGORY.contains(&o),
            TableId::T65 => !CATEGORY.contains(&o),
        }
    }

    /// Whether the VGS-IL column's model is the hammer's own (6.2, 6.3) rather than the one
    /// on the pooled category (6.4, 6.5: the ablation of CoVGS-IL's similarity phase).
    pub fn single(self) -> bool {
        matches!(self, TableId::T62 | TableId::T63)
    }
}

/// A row's constraint: hammering PP (face onto the nail head) or LL (head parallel to it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Row {
    /// Hammering-PP.
    Pp,
    /// Hammering-LL.
    Ll,
}

impl Row {
    /// The name on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Row::Pp => "pp",
            Row::Ll => "ll",
        }
    }

    /// The constraint.
    pub fn constraint(self) -> ConstraintKind {
        match self {
            Row::Pp => ConstraintKind::PointToPoint,
            Row::Ll => ConstraintKind::LineToLine,
        }
    }
}

/// A column: a method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// CoVGS-IL trained on hammers A, B, C (the thesis's "Ours").
    CovgsIl,
    /// VGS-IL on the same data: the hammer's own demos (6.2, 6.3) or the pooled A, B, C
    /// demos (6.4, 6.5).
    VgsIl,
    /// The hand-tracking baseline (thesis 5.5.1: pairs picked on frame 0, then tracked).
    HandTracking,
}

impl Method {
    /// Every column, in order.
    pub const ALL: [Method; 3] = [Method::CovgsIl, Method::VgsIl, Method::HandTracking];

    /// The name in files.
    pub fn name(self) -> &'static str {
        match self {
            Method::CovgsIl => "covgs-il",
            Method::VgsIl => "vgs-il",
            Method::HandTracking => "hand-tracking",
        }
    }
}

/// A figure of the thesis: Acc (%) and ConAcc, each mean +/- sd.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Thesis {
    /// Acc mean, percent.
    pub acc: f64,
    /// Acc sd, percent.
    pub acc_sd: f64,
    /// ConAcc mean.
    pub con_acc: f64,
    /// ConAcc sd.
    pub con_acc_sd: f64,
}

impl std::fmt::Display for Thesis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:.1}±{:.1}% {:.2}±{:.2}",
            self.acc, self.acc_sd, self.con_acc, self.con_acc_sd
        )
    }
}

const fn t(acc: f64, acc_sd: f64, con_acc: f64, con_acc_sd: f64) -> Thesis {
    Thesis {
        acc,
        acc_sd,
        con_acc,
        con_acc_sd,
    }
}

/// The thesis's figure of a cell: `(hand-tracking, ours)` of the table, row and hammer, as
/// printed in Tables 6.2-6.5 (6.2 and 6.3 name no hammer: their figures stand beside every
/// hammer's row). VGS-IL has no column in the thesis. Table 6.4's hammer C PP ConAcc reads
/// 0.60 +/- 0.28, as hammer B LL's does, in the text the table survives as.
pub fn thesis(table: TableId, row: Row, o: ObjectVariant) -> Option<(Thesis, Thesis)> {
    use ObjectVariant::{A, B, C, D};
    Some(match (table, row, o) {
        (TableId::T62, Row::Pp, _) => (t(100.0, 0.0, 1.0, 0.0), t(100.0, 0.0, 0.94, 0.05)),
        (TableId::T62, Row::Ll, _) => (t(100.0, 0.0, 1.0, 0.0), t(95.4, 3.1, 0.89, 0.05)),
        (TableId::T63, Row::Pp, _) => (t(100.0, 0.0, 1.0, 0.0), t(95.9, 6.3, 0.96, 0.06)),
        (TableId::T63, Row::Ll, _) => (t(97.4, 6.0, 0.97, 0.06), t(96.8, 6.1, 0.90, 0.09)),
        (TableId::T64, Row::Pp, A) => (t(100.0, 0.0, 1.0, 0.0), t(100.0, 0.0, 0.91, 0.05)),
        (TableId::T64, Row::Ll, A) => (t(100.0, 0.0, 1.0, 0.0), t(95.4, 3.1, 0.89, 0.09)),
        (TableId::T64, Row::Pp, B) => (t(89.4, 8.7, 0.89, 0.07), t(88.4, 7.1, 0.80, 0.11)),
        (TableId::T64, Row::Ll, B) => (t(81.4, 17.7, 0.49, 0.59), t(86.2, 7.2, 0.60, 0.28)),
        (TableId::T64, Row::Pp, C) => (t(100.0, 0.0, 1.0, 0.0), t(97.2, 3.5, 0.60, 0.28)),
        (TableId::T64, Row::Ll, C) => (t(96.0, 4.1, 0.88, 0.13), t(98.6, 2.3, 0.89, 0.08)),
        (TableId::T65, Row::Pp, D) => (t(88.3, 8.9, 0.71, 0.15), t(91.1, 4.7, 0.87, 0.08)),
        (TableId::T65, Row::Ll, D) => (t(84.0, 15.1, 0.61, 0.42), t(86.7, 7.0, 0.74, 0.21)),
        _ => return None,
    })
}

/// The thesis's figure beside a cell of `method`.
pub fn thesis_of(table: TableId, row: Row, o: ObjectVariant, method: Method) -> Option<Thesis> {
    let (hand, ours) = thesis(table, row, o)?;
    match method {
        Method::HandTracking => Some(hand),
        Method::CovgsIl => Some(ours),
        Method::VgsIl => None,
    }
}

/// The hammer's letter.
pub fn letter(o: ObjectVariant) -> &'static str {
    match o {
        ObjectVariant::A => "A",
        ObjectVariant::B => "B",
        ObjectVariant::C => "C",
        ObjectVariant::D => "D",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_cell_of_the_thesis_has_its_figure_and_no_other() {
        for table in TableId::ALL {
            for row in [Row::Pp, Row::Ll] {
                for o in [
                    ObjectVariant::A,
                    ObjectVariant::B,
                    ObjectVariant::C,
                    ObjectVariant::D,
                ] {
                    assert_eq!(
                        thesis(table, row, o).is_some(),
                        table.holds(o),
                        "{table:?} {o:?}"
                    );
                }
            }
        }
        let d = thesis(TableId::T65, Row::Ll, ObjectVariant::D).unwrap();
        assert_eq!(d.1.to_string(), "86.7±7.0% 0.74±0.21");
        assert!(thesis_of(TableId::T64, Row::Pp, ObjectVariant::B, Method::VgsIl).is_none());
    }
}
