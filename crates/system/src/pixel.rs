//! The Chapter 3 provider: a task-relevance vector `dz` per observed transition, the
//! observation of the adaptive UVS of Algorithm 2 (thesis 3.4.2; docs/UVS.md "Chapter 3").
//!
//! Where the other providers give image points whose stacked error the controller drives to
//! zero, this one gives, for the transition from the last observed frame to this one, how
//! much it advanced the task: `dz in [-1, 1]^d`, and the controller moves along
//! `q_dot = J^+ r_max` ([`geotask_uvs::Objective::Relevance`]). Two sources:
//! - `pixel`: a learned pixel-level task function ([`RelevanceModel`]: thesis 3.4.1, the
//!   modular difference of the two frames through a CNN);
//! - `pixel-oracle`: the ground truth's fall of the true task error's norm,
//!   `dz = tanh(k (||e(t)|| - ||e(t+1)||))`: what Algorithm 2 does when the relevance is
//!   right, the bound of the controller alone (a diagnostic, not a method).

use crate::error::{Error, Result};
use geotask_features::rgb_to_gray;
use geotask_sim::raster::RgbFrame;
use image::GrayImage;

/// A learned relevance function of two consecutive frames.
pub trait RelevanceModel: Send {
    /// `d`, the length of `dz` (the task's controlled degrees of freedom).
    fn dof(&self) -> usize;
    /// `dz` of the transition `prev -> next`: `d` finite entries in `[-1, 1]`.
    ///
    /// # Errors
    /// When the frames do not suit the model (sizes), or inference fails.
    fn relevance(&mut self, prev: &GrayImage, next: &GrayImage) -> Result<Vec<f64>>;
}

/// The default gain `k` of the oracle relevance (per normalised image unit): a probe's
/// 0.04 rad moves a PP row by about 0.02 at the simulator's 0.6 m, `tanh(40 * 0.02) = 0.66`,
/// inside tanh's near-linear range, so the probe's finite differences estimate a usable
/// Jacobian; a servo step's 1-3 mm moves it by 0.002-0.005 (0.08-0.2).
pub const ORACLE_RELEVANCE_GAIN: f64 = 40.0;

/// Where the relevance comes from.
pub enum RelevanceSource {
    /// A learned pixel-level task function.
    Learned(Box<dyn RelevanceModel>),
    /// The ground truth's fall of the error's norm, with gain `k` (one entry).
    Oracle {
        /// `k` of `tanh(k (|e_i(t)| - |e_i(t+1)|))`.
        gain: f64,
    },
}

/// The stateful relevance provider of one trial.
///
/// A control step spans several camera frames ([`crate::servo::RELEVANCE_STEP_FRAMES`]).
/// The learned source scores every one-frame transition in it, the transitions it was
/// trained on (a demo's consecutive frames), and the step's `dz` is their mean: scored on
/// the step's first and last frame alone, the difference image shows a motion six times a
/// demo frame's. The oracle scores the step's first and last frame.
pub struct RelevanceProvider {
    source: RelevanceSource,
    /// The last observed frame, grey (learned source).
    last_gray: Option<GrayImage>,
    /// The sum of the step's one-frame `dz` and how many (learned source).
    sum: Vec<f64>,
    count: usize,
    /// The true error at the last control frame (oracle source).
    last_error: Option<Vec<f64>>,
}

impl RelevanceProvider {
    /// A provider over `source`, with no frame observed yet.
    ///
    /// # Errors
    /// [`Error::InvalidParam`] for an oracle gain that is not finite and positive.
    pub fn new(source: RelevanceSource) -> Result<Self> {
        if let RelevanceSource::Oracle { gain } = source
            && !(gain.is_finite() && gain > 0.0)
        {
            return Err(Error::InvalidParam {
                field: "relevance gain",
                reason: format!("{gain} is not finite and positive"),
            });
        }
        Ok(Self {
            source,
            last_gray: None,
            sum: Vec::new(),
            count: 0,
            last_error: None,
        })
    }

    /// The length of `dz`: the model's `d`, or 1 for the oracle.
    pub fn dof(&self) -> usize {
        match &self.source {
            RelevanceSource::Learned(m) => m.dof(),
            RelevanceSource::Oracle { .. } => 1,
        }
    }

    /// Forgets the frames seen: the next observation starts a new transition (after a frame
    /// that was not observed, e.g. a stalled camera's repeat).
    pub fn reset(&mut self) {
        self.last_gray = None;
        self.sum.clear();
        self.count = 0;
        self.last_error = None;
    }

    /// Observes `frame` (every fresh camera frame); on a `control` frame returns the `dz` of
    /// the step that ends there, or `None` when there is none yet (the first step) or, for
    /// the oracle, when either end has no true error (a part out of view). `true_error` is
    /// the frame's stacked true task error (normalised units), read by the oracle only.
    ///
    /// # Errors
    /// The model's errors; [`Error::InvalidParam`] when it returns the wrong length or a
    /// non-finite entry (never passed to the controller).
    pub fn observe(
        &mut self,
        frame: &RgbFrame,
        true_error: Option<&[f64]>,
        control: bool,
    ) -> Result<Option<Vec<f64>>> {
        match &mut self.source {
            RelevanceSource::Learned(model) => {
                let gray = rgb_to_gray(&frame.to_image());
                if let Some(prev) = &self.last_gray {
                    let dz = model.relevance(prev, &gray)?;
                    if dz.len() != model.dof() || dz.iter().any(|x| !x.is_finite()) {
                        return Err(Error::InvalidParam {
                            field: "relevance",
                            reason: format!(
                                "the model gave {} entries ({} expected) or a non-finite one",
                                dz.len(),
                                model.dof()
                            ),
                        });
                    }
                    if self.sum.len() != dz.len() {
                        self.sum = vec![0.0; dz.len()];
                    }
                    self.sum.iter_mut().zip(&dz).for_each(|(s, x)| *s += x);
                    self.count += 1;
                }
                self.last_gray = Some(gray);
                if !control || self.count == 0 {
                    return Ok(None);
                }
                let n = self.count as f64;
                let dz = self.sum.iter().map(|s| s / n).collect();
                self.sum.iter_mut().for_each(|s| *s = 0.0);
                self.count = 0;
                Ok(Some(dz))
            }
            RelevanceSource::Oracle { gain } => {
                if !control {
                    return Ok(None);
                }
                let error = true_error.map(<[f64]>::to_vec);
                let dz = match (&self.last_error, &error) {
                    (Some(a), Some(b)) if a.len() == b.len() => Some(oracle_relevance(a, b, *gain)),
                    _ => None,
                };
                self.last_error = error;
                Ok(dz)
            }
        }
    }
}

/// The relevance provider of a servo run's settings: `None` for the point providers, the
/// oracle for `pixel-oracle`, and for `pixel` the run `config.models[0]` loaded.
///
/// # Errors
/// The run's loading errors ([`load_model`]).
pub fn provider_for(config: &crate::servo::ServoConfig) -> Result<Option<RelevanceProvider>> {
    use crate::provider::ProviderKind;
    let source = match config.provider {
        ProviderKind::PixelOracle => RelevanceSource::Oracle {
            gain: ORACLE_RELEVANCE_GAIN,
        },
        ProviderKind::Pixel => {
            let path = config.models.first().ok_or(Error::InvalidParam {
                field: "models",
                reason: "the pixel provider needs a trained run (--model RUN)".into(),
            })?;
            RelevanceSource::Learned(load_model(path)?)
        }
        _ => return Ok(None),
    };
    RelevanceProvider::new(source).map(Some)
}

/// Loads a trained `inmaxent-pixel` run (`train --algo inmaxent-pixel`) as a
/// [`RelevanceModel`].
///
/// # Errors
/// [`Error::Run`] for a directory that is not a pixel run (a graph run included: the
/// trainers' `RunAlgo`), or whose model does not load.
pub fn load_model(path: &std::path::Path) -> Result<Box<dyn RelevanceModel>> {
    let run = geotask_trainers::run::RunDir::new(path);
    let function = run.load_pixel_function().map_err(|source| Error::Run {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(Box::new(PixelRun {
        path: path.to_path_buf(),
        function,
    }))
}

/// A loaded pixel run, named by its directory in errors.
struct PixelRun {
    path: std::path::PathBuf,
    function: geotask_taskfn::pixel::PixelTaskFunction,
}

impl RelevanceModel for PixelRun {
    fn dof(&self) -> usize {
        self.function.dof()
    }

    fn relevance(&mut self, prev: &GrayImage, next: &GrayImage) -> Result<Vec<f64>> {
        self.function
            .relevance(prev, next)
            .map_err(|source| Error::Rank {
                path: self.path.clone(),
                source,
            })
    }
}

/// `dz = [tanh(k (||e(t)|| - ||e(t+1)||))]`: one entry, positive where the true error's norm
/// fell. One entry, not one per row: a row's magnitude has a kink at its zero, and a row that
/// crosses zero while the others still fall turned the Jacobian's row around faster than
/// Broyden follows (per-row oracle on stack-blocks: the error fell from 106 to 10 px, then
/// the crossing row diverged the estimate). The norm has its one kink at the goal, where the
/// step's back-off ([`geotask_uvs::Objective::Relevance`]) stops the arm.
pub fn oracle_relevance(before: &[f64], after: &[f64], gain: f64) -> Vec<f64> {
    let norm = |e: &[f64]| e.iter().map(|x| x * x).sum::<f64>().sqrt();
    vec![(gain * (norm(before) - norm(after))).tanh()]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> RgbFrame {
        RgbFrame {
            width: 8,
            height: 8,
            rgb: vec![90; 8 * 8 * 3],
        }
    }

    struct Fixed(Vec<f64>);
    impl RelevanceModel for Fixed {
        fn dof(&self) -> usize {
            3
        }
        fn relevance(&mut self, _: &GrayImage, _: &GrayImage) -> Result<Vec<f64>> {
            Ok(self.0.clone())
        }
    }

    #[test]
    fn the_oracle_scores_the_error_norms_fall() {
        let dz = oracle_relevance(&[0.3, 0.4], &[0.0, 0.4], 40.0);
        assert!((dz[0] - 4.0f64.tanh()).abs() < 1e-12 && dz.len() == 1);
        assert!(oracle_relevance(&[0.0, 0.1], &[0.0, -0.2], 40.0)[0] < -0.9);
        let mut p = RelevanceProvider::new(RelevanceSource::Oracle { gain: 40.0 }).unwrap();
        assert_eq!(p.dof(), 1);
        assert_eq!(p.observe(&frame(), Some(&[0.1, 0.0]), true).unwrap(), None);
        assert_eq!(p.observe(&frame(), Some(&[0.5, 0.0]), false).unwrap(), None);
        let dz = p
            .observe(&frame(), Some(&[0.09, 0.0]), true)
            .unwrap()
            .unwrap();
        assert!((dz[0] - 0.4f64.tanh()).abs() < 1e-12);
        assert_eq!(p.observe(&frame(), None, true).unwrap(), None);
        assert_eq!(p.observe(&frame(), Some(&[0.1, 0.1]), true).unwrap(), None);
        assert!(RelevanceProvider::new(RelevanceSource::Oracle { gain: f64::NAN }).is_err());
    }

    #[test]
    fn a_model_giving_a_wrong_or_non_finite_dz_is_an_error() {
        let mut ok = RelevanceProvider::new(RelevanceSource::Learned(Box::new(Fixed(vec![
            0.5, 0.0, -0.5,
        ]))))
        .unwrap();
        assert_eq!(ok.dof(), 3);
        assert_eq!(ok.observe(&frame(), None, true).unwrap(), None);
        // A step of three frames: the mean of its one-frame transitions.
        assert_eq!(ok.observe(&frame(), None, false).unwrap(), None);
        assert_eq!(ok.observe(&frame(), None, false).unwrap(), None);
        assert_eq!(
            ok.observe(&frame(), None, true).unwrap(),
            Some(vec![0.5, 0.0, -0.5])
        );
        for bad in [vec![0.5, 0.0], vec![0.5, f64::NAN, 0.0]] {
            let mut p =
                RelevanceProvider::new(RelevanceSource::Learned(Box::new(Fixed(bad)))).unwrap();
            p.observe(&frame(), None, true).unwrap();
            assert!(p.observe(&frame(), None, true).is_err());
        }
    }
}
