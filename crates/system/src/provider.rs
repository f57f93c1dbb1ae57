//! Feature providers of the closed loop: where the image points of the task's constraints come
//! from each frame (DECISIONS §4, §27; issue "uvs"): the simulator's ground truth (`oracle`), the
//! oracle's clicks on visible alternatives at the first frame followed by the KLT tracker
//! (`tracked-oracle`, the thesis's hand-tracking baseline, [`crate::track`]), the oracle plus the true Jacobian (`calibrated-ibvs`), or trained
//! task functions with the long/short-term tracker (`learned`, [`crate::lstt`]). The baselines
//! `replay` and `bc` are named here too but are policies ([`crate::baseline`]).

use crate::error::{Error, Result};
use crate::learned::LearnedModels;
use crate::lstt::{LearnedTracker, LsttParams};
use crate::track::{TrackParams, TrackedOracle};
use geotask_features::rgb_to_gray;
use geotask_geometry::{Constraint, ImageSize, Point, Task};
use geotask_sim::raster::RgbFrame;
use geotask_sim::task::ConstraintSpec;
use geotask_sim::truth::FrameTruth;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Which feature provider drives the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ProviderKind {
    /// Ground-truth projections of the task-relevant parts (with optional noise and dropouts).
    #[cfg_attr(feature = "clap", value(name = "oracle"))]
    Oracle,
    /// Oracle clicks on visible alternatives at the first frame, then followed by KLT and
    /// moving edges: the thesis's hand-tracking baseline (also `hand-tracking`).
    #[cfg_attr(
        feature = "clap",
        value(name = "tracked-oracle", alias = "hand-tracking")
    )]
    TrackedOracle,
    /// Oracle points with the calibrated IBVS reference controller (true Jacobian).
    #[cfg_attr(feature = "clap", value(name = "calibrated-ibvs"))]
    CalibratedIbvs,
    /// Trained task functions (one run per servoed constraint) ranking the live frame's
    /// candidates, with the long/short-term tracker ([`crate::lstt`]).
    #[cfg_attr(feature = "clap", value(name = "learned"))]
    Learned,
    /// The Chapter 3 pixel-level task function (one trained `inmaxent-pixel` run): the
    /// relevance of each transition, maximised by adaptive UVS (Algorithm 2, [`crate::pixel`]).
    #[cfg_attr(feature = "clap", value(name = "pixel"))]
    Pixel,
    /// Adaptive UVS on the ground truth's relevance (each error row's fall): Algorithm 2's
    /// controller with a perfect task function, a diagnostic bound ([`crate::pixel`]).
    #[cfg_attr(feature = "clap", value(name = "pixel-oracle"))]
    PixelOracle,
    /// Baseline (thesis 7.3): a kinesthetic demo's joint trajectory replayed open loop from
    /// the trial's start (`--data DEMO`; a policy, not a provider: [`crate::baseline`]).
    #[cfg_attr(feature = "clap", value(name = "replay"))]
    Replay,
    /// Baseline (thesis 7.3): behaviour cloning, a trained image -> joint regressor (`--model
    /// RUN` of `train --algo bc`) commanding the arm each frame ([`crate::baseline`]).
    #[cfg_attr(feature = "clap", value(name = "bc"))]
    Bc,
}

impl ProviderKind {
    /// The name on the command line and in files.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Oracle => "oracle",
            Self::TrackedOracle => "tracked-oracle",
            Self::CalibratedIbvs => "calibrated-ibvs",
            Self::Learned => "learned",
            Self::Pixel => "pixel",
            Self::PixelOracle => "pixel-oracle",
            Self::Replay => "replay",
            Self::Bc => "bc",
        }
    }

    /// Whether this is a baseline policy ([`crate::baseline`]): joint velocities straight
    /// from the frame and the joints, no UVS controller.
    pub fn is_policy(self) -> bool {
        matches!(self, Self::Replay | Self::Bc)
    }

    /// Whether the provider gives a relevance vector (Chapter 3) rather than points.
    pub fn is_relevance(self) -> bool {
        matches!(self, Self::Pixel | Self::PixelOracle)
    }

    /// Whether the provider loads trained runs (`--model`).
    pub fn needs_models(self) -> bool {
        matches!(self, Self::Learned | Self::Pixel | Self::Bc)
    }
}

/// The image points (pixels) of every constraint of a task, in constraint order and, within a
/// constraint, in [`Constraint::points`] order (PP: tool, target; PL: tool point, target line
/// ends; LL: tool line ends, target line ends). `None` when a point is outside the image or
/// behind the camera.
///
/// The oracle reports the *primary* alternative of each part (the one the simulator's errors
/// and success use) whenever it projects into the image, also when the part's own body hides
/// it (a hammer's face points away from the camera): it is the ground truth of where the part
/// is, not a detector. Losing features is modelled by dropouts and by the tracked provider.
pub fn truth_points(
    specs: &[ConstraintSpec],
    truth: &FrameTruth,
    size: ImageSize,
) -> Result<Option<Vec<[f64; 2]>>> {
    let inside = |u: f64, v: f64| {
        u.is_finite()
            && v.is_finite()
            && u >= 0.0
            && v >= 0.0
            && u < f64::from(size.width())
            && v < f64::from(size.height())
    };
    let point = |part: &str| -> Result<Option<[f64; 2]>> {
        let p = truth
            .points
            .iter()
            .find(|p| p.part == part && p.index == 0)
            .ok_or_else(|| Error::MissingPart { part: part.into() })?;
        Ok((p.depth_m > 0.0 && inside(p.u_px, p.v_px)).then_some([p.u_px, p.v_px]))
    };
    let segment = |part: &str| -> Result<Option<[[f64; 2]; 2]>> {
        let s = truth
            .segments
            .iter()
            .find(|s| s.part == part && s.index == 0)
            .ok_or_else(|| Error::MissingPart { part: part.into() })?;
        let [a, b] = s.endpoints_px;
        Ok((inside(a[0], a[1]) && inside(b[0], b[1])).then_some(s.endpoints_px))
    };
    let mut out = Vec::new();
    for spec in specs {
        match spec {
            ConstraintSpec::PointToPoint { tool, target } => {
                let (Some(a), Some(b)) = (point(tool)?, point(target)?) else {
                    return Ok(None);
                };
                out.extend([a, b]);
            }
            ConstraintSpec::PointToLine { tool, target } => {
                let (Some(a), Some(l)) = (point(tool)?, segment(target)?) else {
                    return Ok(None);
                };
                out.extend([a, l[0], l[1]]);
            }
            ConstraintSpec::LineToLine { tool, target } => {
                let (Some(a), Some(b)) = (segment(tool)?, segment(target)?) else {
                    return Ok(None);
                };
                out.extend([a[0], a[1], b[0], b[1]]);
            }
        }
    }
    Ok(Some(out))
}

/// Builds the task (normalised coordinates, eq. 7.1) from pixel points in [`truth_points`] order.
pub fn task_from_points(
    specs: &[ConstraintSpec],
    points_px: &[[f64; 2]],
    size: ImageSize,
) -> Result<Task> {
    let mut it = points_px.iter();
    let mut next = || -> Result<Point> {
        let p = it.next().ok_or(Error::InvalidParam {
            field: "points",
            reason: "too few points for the task".into(),
        })?;
        Ok(size.normalise(p[0], p[1])?)
    };
    let mut constraints = Vec::with_capacity(specs.len());
    for spec in specs {
        constraints.push(match spec {
            ConstraintSpec::PointToPoint { .. } => Constraint::Pp {
                a: next()?,
                b: next()?,
            },
            ConstraintSpec::PointToLine { .. } => Constraint::Pl {
                point: next()?,
                line: [next()?, next()?],
                form: Default::default(),
            },
            ConstraintSpec::LineToLine { .. } => Constraint::Ll {
                first: [next()?, next()?],
                second: [next()?, next()?],
            },
        });
    }
    Ok(Task::new(constraints))
}

/// What a provider saw in one frame, for run logs and overlays (pixels of the rendered image).
/// The oracle fills only `tracked` (every point `true`); image-based providers fill the rest.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Annotations {
    /// Candidate keypoints detected in the frame.
    pub candidates_px: Vec<[f64; 2]>,
    /// Candidate segments detected in the frame (endpoint pairs).
    pub candidate_segments_px: Vec<[[f64; 2]; 2]>,
    /// Per point of the provider's output (in [`truth_points`] order): whether the point was
    /// followed or re-found in this frame (`false`: lost, the point is a prediction).
    pub tracked: Vec<bool>,
    /// Whether the constraint's instance was (re-)selected by ranking in this frame.
    pub reranked: bool,
    /// Whether a point jumped in this frame (another instance selected, or a lost point
    /// re-found elsewhere): the error may be discontinuous, and the servo loop restarts the
    /// controller's filter and Broyden history (`UvsController::restart_observation`).
    pub reselected: bool,
}

pub use crate::faults::Faults;
use crate::faults::normal;

/// A stateful provider for one trial.
pub enum Provider {
    /// Ground truth each frame.
    Oracle,
    /// The oracle's clicks on visible alternatives at the first frame, then followed by KLT
    /// ([`crate::track`]).
    Tracked(Box<TrackedOracle>),
    /// Trained task functions with the long/short-term tracker.
    Learned(Box<LearnedTracker>),
}

/// What a provider gives for one frame.
pub struct ProvidedPoints {
    /// The constraint points (pixels), or `None` when the features are lost.
    pub points_px: Option<Vec<[f64; 2]>>,
    /// What the provider saw.
    pub annotations: Annotations,
}

impl Provider {
    /// A provider of the given kind (calibrated IBVS uses the oracle's points; the learned
    /// provider needs its loaded runs).
    pub fn new(
        kind: ProviderKind,
        models: Option<&LearnedModels>,
        lstt: &LsttParams,
        width_px: u32,
    ) -> Result<Self> {
        Ok(match kind {
            // The relevance providers give no points: the loop observes their relevance
            // (crate::pixel); the oracle's points serve only the per-step diagnostics.
            ProviderKind::Oracle
            | ProviderKind::CalibratedIbvs
            | ProviderKind::Pixel
            | ProviderKind::PixelOracle => Self::Oracle,
            ProviderKind::TrackedOracle => Self::Tracked(Box::new(TrackedOracle::new(
                TrackParams::default(),
                width_px,
            )?)),
            ProviderKind::Learned => {
                let models = models.ok_or(Error::InvalidParam {
                    field: "models",
                    reason: "the learned provider needs trained runs (--model RUN)".into(),
                })?;
                Self::Learned(Box::new(LearnedTracker::new(
                    lstt.clone(),
                    models,
                    width_px,
                )?))
            }
            ProviderKind::Replay | ProviderKind::Bc => {
                return Err(Error::InvalidParam {
                    field: "provider",
                    reason: format!(
                        "{} is a policy (crate::baseline), not a feature provider",
                        kind.as_str()
                    ),
                });
            }
        })
    }

    /// Whether the provider wants the motion probe before servoing ([`crate::lstt`]).
    pub fn wants_probe(&self, lstt: &LsttParams) -> bool {
        matches!(self, Self::Learned(_)) && lstt.enabled && lstt.probe
    }

    /// One frame of the motion probe (learned provider only; others ignore it).
    pub fn probe(
        &mut self,
        frame: &RgbFrame,
        models: Option<&LearnedModels>,
    ) -> Result<Annotations> {
        match (self, models) {
            (Self::Learned(tracker), Some(models)) => tracker.probe(models, frame),
            _ => Ok(Annotations::default()),
        }
    }

    /// The constraint points (pixels) of this frame, in [`truth_points`] order over `specs`
    /// (for the learned provider: the constraints its runs cover), or `None` when the
    /// features are lost. A dropped frame never reaches the provider's state.
    #[allow(clippy::too_many_arguments)]
    pub fn points(
        &mut self,
        specs: &[ConstraintSpec],
        frame: &RgbFrame,
        truth: Option<&FrameTruth>,
        size: ImageSize,
        faults: Faults,
        models: Option<&LearnedModels>,
        rng: &mut impl Rng,
    ) -> Result<ProvidedPoints> {
        let needs_truth = || {
            truth.ok_or(Error::InvalidParam {
                field: "camera",
                reason: "the oracle and tracked-oracle providers read the simulator's ground \
                         truth, which this camera does not give"
                    .into(),
            })
        };
        // Draw the fault randomness every frame so the sequence does not depend on outcomes.
        let dropped = rng.random::<f64>() < faults.drop_rate;
        let noise: Vec<[f64; 2]> = (0..16).map(|_| [normal(rng), normal(rng)]).collect();
        if dropped {
            return Ok(ProvidedPoints {
                points_px: None,
                annotations: Annotations::default(),
            });
        }
        let mut annotations = Annotations::default();
        let raw = match self {
            Self::Oracle => truth_points(specs, needs_truth()?, size)?,
            Self::Tracked(tracker) => {
                let gray = rgb_to_gray(&frame.to_image());
                let out = tracker.step(specs, &gray, needs_truth()?, size)?;
                annotations.tracked = out.tracked;
                out.points_px
            }
            Self::Learned(tracker) => {
                let models = models.ok_or(Error::InvalidParam {
                    field: "models",
                    reason: "the learned provider needs trained runs".into(),
                })?;
                let out = tracker.step(models, frame)?;
                annotations = out.annotations;
                out.points_px
            }
        };
        if matches!(self, Self::Oracle) {
            annotations.tracked = vec![raw.is_some(); raw.as_ref().map_or(0, Vec::len)];
        }
        let points_px = raw.map(|mut points| {
            if faults.noise_px > 0.0 {
                let sigma = faults.noise_px * f64::from(size.width()) / 640.0;
                for (p, n) in points.iter_mut().zip(noise.iter().cycle()) {
                    p[0] += sigma * n[0];
                    p[1] += sigma * n[1];
                }
            }
            points
        });
        Ok(ProvidedPoints {
            points_px,
            annotations,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn provider_names_and_faults() {
        #[cfg(feature = "clap")]
        {
            use clap::ValueEnum;
            assert_eq!(
                ProviderKind::from_str("tracked-oracle", false),
                Ok(ProviderKind::TrackedOracle)
            );
            assert!(ProviderKind::from_str("nope", false).is_err());
        }
    }

    #[test]
    fn task_from_points_follows_spec_order() {
        let specs = vec![
            ConstraintSpec::PointToPoint {
                tool: "a".into(),
                target: "b".into(),
            },
            ConstraintSpec::LineToLine {
                tool: "c".into(),
                target: "d".into(),
            },
        ];
        let size = ImageSize::new(640, 480).unwrap();
        let pts = [
            [320.0, 240.0],
            [352.0, 240.0],
            [0.0, 0.0],
            [100.0, 0.0],
            [0.0, 0.0],
            [0.0, 100.0],
        ];
        let task = task_from_points(&specs, &pts, size).unwrap();
        let e = task.error().unwrap();
        assert_eq!(e.len(), 3);
        assert!((e[0] - 0.1).abs() < 1e-12 && e[1].abs() < 1e-12);
        assert!((e[2].abs() - 1.0).abs() < 1e-9);
        assert!(task_from_points(&specs, &pts[..5], size).is_err());
    }
}
