//! The learned task functions of the closed loop (thesis 7.2; docs/UVS.md "The learned
//! provider"): one trained run per servoed constraint, the live frame's candidates detected
//! exactly as the run's training detected them, and each instance's image points.
//!
//! A run is refused when its saved feature settings are not the ones its network was trained
//! on (the hash recorded in the model's config), when its constraint type matches no
//! constraint of the task left to cover, or when two runs would cover the same constraint.

use std::path::{Path, PathBuf};

use geotask_features::{Descriptor, FeatureExtractor, FrameFeatures, PatchColour, to_gray};
use geotask_geometry::ConstraintKind;
use geotask_sim::raster::RgbFrame;
use geotask_sim::task::ConstraintSpec;
use geotask_taskfn::{DeviceChoice, FrameInput, Ranking, TaskFunction};
use geotask_trainers::cache::{FeatureSettings, frame_input, select_features};
use geotask_trainers::run::RunDir;
use image::{GrayImage, RgbImage};

use crate::error::{Error, Result};

/// One trained run, ready to rank live frames.
pub struct LearnedConstraint {
    /// The run directory it was loaded from.
    pub run: PathBuf,
    /// Index of the task constraint it covers (in the task's constraint order).
    pub constraint: usize,
    /// The constraint type.
    pub kind: ConstraintKind,
    /// The run's candidate settings (what training detected).
    pub settings: FeatureSettings,
    /// The trained task function (fused inference path).
    pub function: TaskFunction,
    extractor: FeatureExtractor,
}

/// The runs of a task, in the task's constraint order.
pub struct LearnedModels {
    /// One entry per covered constraint, ascending by `constraint`.
    pub constraints: Vec<LearnedConstraint>,
}

/// A frame's candidates for one run: the selected features and the network's input.
pub struct Detection {
    /// The candidates, in the order the instances index them.
    pub features: FrameFeatures,
    /// The task function's input.
    pub input: FrameInput,
}

/// One image point of an instance, with what re-finds it: the BRIEF descriptor of the
/// keypoint or segment endpoint it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InstancePoint {
    /// Pixel position.
    pub px: [f64; 2],
    /// Its descriptor, when the detector gave one.
    pub descriptor: Option<Descriptor>,
}

impl LearnedConstraint {
    /// Loads a run and checks that its features are the ones its network was trained on.
    pub fn load(run: &Path, constraint: usize) -> Result<Self> {
        let dir = RunDir::new(run);
        let config = dir.load_config().map_err(|source| Error::Run {
            path: run.to_path_buf(),
            source,
        })?;
        let hash = config.features.hash().map_err(|source| Error::Run {
            path: run.to_path_buf(),
            source,
        })?;
        if hash != config.model.feature_settings || config.features.encoder != config.model.encoder
        {
            return Err(Error::RunSettings {
                path: run.to_path_buf(),
                reason: format!(
                    "run.json's feature settings (hash {hash:016x}, encoder {:?}) are not the \
                     ones the network was trained on (hash {:016x}, encoder {:?})",
                    config.features.encoder, config.model.feature_settings, config.model.encoder
                ),
            });
        }
        let function = dir
            .load_function(DeviceChoice::Ndarray)
            .map_err(|source| Error::Run {
                path: run.to_path_buf(),
                source,
            })?;
        let extractor =
            FeatureExtractor::new(config.features.orb.clone(), config.features.lines.clone())?
                .with_patch_side(config.features.patch_side_px)?;
        Ok(Self {
            run: run.to_path_buf(),
            constraint,
            kind: config.model.constraint,
            settings: config.features,
            function,
            extractor,
        })
    }

    /// Detects a frame's candidates exactly as training did (the frame in grey by
    /// [`frame_gray`]; the patches from `colour` for a run trained on colour patches):
    /// ORB + segments + patches, the run's keypoint selection and caps.
    ///
    /// # Errors
    /// [`Error::RunSettings`] when the run needs colour and `colour` is `None`.
    pub fn detect(&self, gray: &GrayImage, colour: Option<&RgbImage>) -> Result<Detection> {
        let colour = match self.settings.patch_colour {
            PatchColour::Grey => None,
            PatchColour::Rgb => Some(colour.ok_or_else(|| Error::RunSettings {
                path: self.run.clone(),
                reason:
                    "the run was trained on colour patches and was given a grey frame".to_owned(),
            })?),
        };
        let all = self.extractor.extract_with(gray, colour)?;
        let features = select_features(&all, &self.settings);
        let input = frame_input(&features, &self.settings).map_err(|source| Error::Run {
            path: self.run.clone(),
            source,
        })?;
        Ok(Detection { features, input })
    }

    /// Whether the run's patches are cut from the colour frame.
    pub fn needs_colour(&self) -> bool {
        self.settings.patch_colour == PatchColour::Rgb
    }

    /// Ranks a detection's instances, best first.
    pub fn rank(&self, detection: &Detection) -> Result<Ranking> {
        self.function
            .rank(&detection.input)
            .map_err(|source| Error::Rank {
                path: self.run.clone(),
                source,
            })
    }
}

/// A camera frame in grey by the conversion training used on the demos' RGB frames.
pub fn frame_gray(frame: &RgbFrame) -> Result<GrayImage> {
    Ok(to_gray(&image::DynamicImage::ImageRgb8(frame.to_image()))?)
}

/// The colour image of a camera frame when one of `models` cuts colour patches (`None`
/// otherwise: grey runs never pay for the copy).
pub fn frame_colour(frame: &RgbFrame, models: &[LearnedConstraint]) -> Option<RgbImage> {
    models
        .iter()
        .any(LearnedConstraint::needs_colour)
        .then(|| frame.to_image())
}

/// The image points of instance `pair` of `kind` in [`crate::provider::truth_points`]
/// order within the constraint (PP: two points; PL: point, line ends; LL: four line ends).
pub fn instance_points(
    kind: ConstraintKind,
    pair: [u16; 2],
    features: &FrameFeatures,
) -> Result<Vec<InstancePoint>> {
    let (m, n) = (features.keypoints.len(), features.segments.len());
    let [a, b] = pair.map(usize::from);
    let fits = match kind {
        ConstraintKind::PointToPoint => a < m && b < m,
        ConstraintKind::PointToLine => a < m && b < n,
        ConstraintKind::LineToLine => a < n && b < n,
    };
    if !fits {
        return Err(Error::InvalidParam {
            field: "instance",
            reason: format!(
                "{kind:?} instance {pair:?} of a frame with {m} keypoints and {n} segments"
            ),
        });
    }
    let candidates = candidate_points(features);
    instance_nodes(kind, pair, m)
        .into_iter()
        .map(|node| {
            candidates.get(node).copied().ok_or(Error::InvalidParam {
                field: "instance",
                reason: format!("{kind:?} instance {pair:?}: node {node} missing"),
            })
        })
        .collect()
}

/// The candidate indices of instance `pair`'s nodes, with a frame's candidates numbered
/// keypoints first (`0..keypoints`), then segment endpoints (`keypoints + 2 s + e`), in the
/// order of [`instance_points`].
pub fn instance_nodes(kind: ConstraintKind, pair: [u16; 2], keypoints: usize) -> Vec<usize> {
    let (a, b) = (usize::from(pair[0]), usize::from(pair[1]));
    let end = |s: usize, e: usize| keypoints + 2 * s + e;
    match kind {
        ConstraintKind::PointToPoint => vec![a, b],
        ConstraintKind::PointToLine => vec![a, end(b, 0), end(b, 1)],
        ConstraintKind::LineToLine => vec![end(a, 0), end(a, 1), end(b, 0), end(b, 1)],
    }
}

/// Every candidate point of a detection, numbered as in [`instance_nodes`].
pub fn candidate_points(features: &FrameFeatures) -> Vec<InstancePoint> {
    let keypoints = features.keypoints.iter().map(|k| InstancePoint {
        px: [f64::from(k.keypoint.x), f64::from(k.keypoint.y)],
        descriptor: Some(k.descriptor),
    });
    let ends = features.segments.iter().flat_map(|s| {
        let (d, g) = (s.descriptors, s.segment);
        [
            InstancePoint {
                px: [f64::from(g.x0), f64::from(g.y0)],
                descriptor: d.map(|d| d[0]),
            },
            InstancePoint {
                px: [f64::from(g.x1), f64::from(g.y1)],
                descriptor: d.map(|d| d[1]),
            },
        ]
    });
    keypoints.chain(ends).collect()
}

impl LearnedModels {
    /// Loads one run per path and assigns each to the first constraint of the task with its
    /// type not yet covered (so `--model PP_RUN LL_RUN` on hammering covers both).
    pub fn load(runs: &[PathBuf], specs: &[ConstraintSpec]) -> Result<Self> {
        if runs.is_empty() {
            return Err(Error::InvalidParam {
                field: "models",
                reason: "the learned provider needs at least one trained run (--model RUN)".into(),
            });
        }
        let mut covered = vec![false; specs.len()];
        let mut constraints = Vec::with_capacity(runs.len());
        for run in runs {
            let mut learned = LearnedConstraint::load(run, 0)?;
            let slot = specs
                .iter()
                .enumerate()
                .position(|(i, s)| !covered[i] && s.kind() == learned.kind)
                .ok_or_else(|| Error::RunSettings {
                    path: run.clone(),
                    reason: format!(
                        "a {:?} run, but the task has no {:?} constraint left to cover \
                         (its constraints: {:?})",
                        learned.kind,
                        learned.kind,
                        specs.iter().map(ConstraintSpec::kind).collect::<Vec<_>>()
                    ),
                })?;
            covered[slot] = true;
            learned.constraint = slot;
            constraints.push(learned);
        }
        constraints.sort_by_key(|c| c.constraint);
        Ok(Self { constraints })
    }

    /// The covered constraints' indices, ascending.
    pub fn covered(&self) -> Vec<usize> {
        self.constraints.iter().map(|c| c.constraint).collect()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use geotask_sim::task::{ObjectVariant, TaskName, TaskScene};

    /// The checked-in insertion-PP run (fixtures/runs/README.md says how it was trained).
    pub(crate) fn fixture_run() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/runs/insertion-pp-deep")
    }

    fn specs(task: TaskName) -> Vec<ConstraintSpec> {
        TaskScene::new(task, ObjectVariant::A, 0)
            .unwrap()
            .constraints
    }

    #[test]
    fn runs_are_assigned_to_constraints_of_their_type() {
        let models = LearnedModels::load(&[fixture_run()], &specs(TaskName::Insertion)).unwrap();
        assert_eq!(models.covered(), vec![0]);
        assert_eq!(models.constraints[0].kind, ConstraintKind::PointToPoint);
        // Sorting has one PP constraint: a second PP run has nothing to cover.
        let err = LearnedModels::load(&[fixture_run(), fixture_run()], &specs(TaskName::Sorting))
            .err()
            .unwrap();
        assert!(matches!(err, Error::RunSettings { .. }), "{err}");
        assert!(LearnedModels::load(&[], &specs(TaskName::Sorting)).is_err());
    }

    #[test]
    fn a_run_whose_features_are_not_its_networks_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        for f in ["run.json", "config.json", "model.bpk"] {
            std::fs::copy(fixture_run().join(f), dir.path().join(f)).unwrap();
        }
        let path = dir.path().join("run.json");
        let mut run: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        run["features"]["max_keypoints"] = 40.into();
        std::fs::write(&path, serde_json::to_vec(&run).unwrap()).unwrap();
        let err = LearnedConstraint::load(dir.path(), 0).err().unwrap();
        match &err {
            Error::RunSettings { path, reason } => {
                assert_eq!(path, dir.path());
                assert!(reason.contains("trained on"), "{reason}");
            }
            other => panic!("{other}"),
        }
        // A missing run names its directory.
        let missing = dir.path().join("nope");
        let err = LearnedConstraint::load(&missing, 0).err().unwrap();
        assert!(err.to_string().contains("nope"), "{err}");
    }

    #[test]
    fn instance_nodes_and_points_agree() {
        let run = LearnedConstraint::load(&fixture_run(), 0).unwrap();
        let frame = crate::lstt::tests::textured_frame(None);
        let detection = run.detect(&frame_gray(&frame).unwrap(), None).unwrap();
        let ranking = run.rank(&detection).unwrap();
        let top = ranking.instances.first().unwrap();
        let candidates = candidate_points(&detection.features);
        let nodes = instance_nodes(
            ConstraintKind::PointToPoint,
            top.pair,
            detection.features.keypoints.len(),
        );
        let points =
            instance_points(ConstraintKind::PointToPoint, top.pair, &detection.features).unwrap();
        for (n, p) in nodes.iter().zip(&points) {
            assert_eq!(candidates[*n], *p);
        }
        assert!(
            instance_points(
                ConstraintKind::PointToPoint,
                [999, 1000],
                &detection.features
            )
            .is_err()
        );
    }
}
