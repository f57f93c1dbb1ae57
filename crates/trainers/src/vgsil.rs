//! VGS-IL (thesis 5.4.4–5.4.5, SPEC 5): the weighted-error score, RSW and GCR as tensor
//! terms, and the training loop (Adam, seeded shuffling, gradient clipping, checkpoints,
//! `--resume`, early stopping, non-finite-loss handling, curves).
//!
//! Per transition `o_t -> o_{t+1}` of a demo:
//! - `err_t = beta * sum_j g_j ||E_j(t)||` (weights on the error *norms*);
//! - `r_t = 2 / (1 + exp(err_{t+1} - err_t)) - 1 = tanh((err_t - err_{t+1}) / 2)`, high when
//!   the weighted error falls (eq. 5.15 with its sign corrected);
//! - InMaxEnt-IRL: `L_t = r_t - log Z_t`, maximised; `dL/dr_t` comes from
//!   [`crate::InMaxEnt`] (Monte Carlo or closed form) and is back-propagated through `r_t` with
//!   the surrogate `-(dL/dr_t) r_t` (so the network's gradient is exactly `-dL/dtheta`);
//! - RSW: `lambda * (RSW_t + RSW_{t+1}) / 2`, `RSW = 1 - sum_{top-p} g_j`;
//! - GCR: `alpha_gcr * mean_{(j, j')} (b_j(t) - b_j'(t+1))^2` over corresponding instances
//!   ([`crate::corresponding_instances`]; instances without a correspondence get no term —
//!   the mean rather than the sum keeps the term's scale independent of the match count).
//!
//! The minimised loss of a step is the mean of those terms over a window of `batch`
//! consecutive transitions (each frame's forward pass is shared by its two transitions).

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use burn::grad_clipping::GradientClippingConfig;
use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::tensor::activation::{log_softmax, softmax};
use burn::tensor::{Device, Int, Tensor, TensorData};
use geotask_taskfn::burn;
use geotask_taskfn::{
    DeviceChoice, GraphStep, PreparedFrame, Tape, TaskFnConfig, TaskFnModel, load_weights, prepare,
    save_model, save_weights, to_vec, write_atomic,
};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::data::{Correspondence, Demo, corresponding_instances};
use crate::error::{Error, Result, io_err};
use crate::inmaxent::{InMaxEnt, PartitionEstimator};

/// How a transition's score compares the two frames' errors.
///
/// `Thesis` is eq. 5.15-5.17 as SPEC corrects it: each frame's softmax-weighted error over
/// *its own* instances, `r_t = tanh((err_t - err_{t+1}) / 2)`. Its gradient with respect to
/// an instance's `b` carries that instance's error *level* at t and at t+1 (`g_j (E_j(t) -
/// err_t)` and `-g_j (E_j(t+1) - err_{t+1})`), which cancel to the error's *change* only if the
/// network scores the same constraint identically in both frames and both frames have the
/// same candidates; on rendered demos the level (~0.5 normalised) is ~100x the per-frame
/// change (~0.003), so the small mismatches between frames drown the signal (measured:
/// docs/LEARNING.md). `Matched` scores the change of the *same* constraints directly, over the
/// instances that correspond between the two frames (the GCR correspondences), weighted by
/// the softmax of their mean `b`; transitions without any correspondence get no score term.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ScoreForm {
    /// Each frame's own weighted error (eq. 5.17).
    Thesis,
    /// The error change of corresponding instances.
    Matched,
    /// The *expected* objective of one selected constraint: each corresponding instance `k`
    /// earns its own `L_k = r_k - log Z(r_k)`, `r_k = tanh(beta/2 (E_k(t) - E_k'(t+1)))`,
    /// and the transition earns `sum_k g~_k L_k` (`g~` as for `Matched`). Linear in the
    /// weights, so a mixture never earns more than its best member: the optimum is one
    /// constraint, not a hedge over many whose mean error falls more smoothly than any one's.
    Expected,
    /// [`ScoreForm::Expected`] with each instance of frame `t` followed into frame `t + 1` by
    /// optical flow (the features' KLT tracks, `FrameMatches::flow_points`) instead of by
    /// matching detections: every instance whose points were tracked gets a score, whether
    /// or not its keypoints are detected again, so a small part that descriptor matching
    /// loses (the corners of a peg, a hole's corners near the goal) still counts. Weights
    /// `g = softmax(b_t)` over the tracked instances. The default since session 4 (with the
    /// log error and `alpha_gcr = 1`: the only setting measured to select the task's pair on
    /// the simulator's demos at all, docs/LEARNING.md).
    #[default]
    Tracked,
    /// [`ScoreForm::Tracked`] with the next frame replaced by the demo's *last* frame, where
    /// the demonstrator has reached the goal: temporal order holds between any frame and the
    /// goal, and over that span the task's constraint is the one whose error closes (to about
    /// zero), whereas a pair that merely shares the hand's motion for a while does not. Each
    /// instance of frame `t` is carried to the last frame `T` by chained optical flow
    /// ([`crate::data::carry`]); its score is `r = tanh(beta/2 (e(t) - e(t -> T)) / (T -
    /// t))` (the mean fall per frame, so `beta` keeps its per-frame meaning), and the
    /// transition earns `sum_j g_j L(r_j)` over all of frame `t`'s instances.
    ToGoal,
    /// A diagnostic, not a learning method: each frame's weights supervised by the
    /// simulator's ground truth (`Demo::truth`), the loss `-ln sum_{j correct} g_j` in place
    /// of the score (RSW and GCR as for the others). What the network can learn from a demo's
    /// appearance when told the answer: an upper bound for the temporal-order forms on the
    /// same demo, architecture and features (docs/LEARNING.md). Refuses demos without ground
    /// truth.
    Oracle,
}

impl std::str::FromStr for ScoreForm {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "thesis" => Ok(Self::Thesis),
            "matched" => Ok(Self::Matched),
            "expected" => Ok(Self::Expected),
            "tracked" => Ok(Self::Tracked),
            "oracle" => Ok(Self::Oracle),
            "to-goal" => Ok(Self::ToGoal),
            other => Err(Error::Invalid {
                what: "score form",
                detail: format!(
                    "{other:?}: expected thesis, matched, expected, tracked, to-goal or oracle"
                ),
            }),
        }
    }
}

/// Which error the score compares between frames.
///
/// `Linear` is the thesis's: the error norm `||E_j||`. `Log` compares `ln(||E_j|| + floor)`:
/// a fixed selection's linear score sums (in its linear range) to the error's total fall
/// `E(0) - E(T)`, which every pair whose one point moves with the hand towards a static point
/// *beyond* the goal matches almost as well as the task's own pair (both close at the hand's
/// speed); the log score sums to `ln(E(0) / E(T))`, which is largest for the pair whose
/// error reaches zero at the goal — what a visual-servoing task's constraint does. The floor
/// (default 0.005 normalised, ~1.6 px at 640 wide) keeps keypoint jitter at a coincident pair
/// from dominating.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ErrorScale {
    /// `||E_j||` (thesis).
    Linear,
    /// `ln(||E_j|| + floor)` (default).
    #[default]
    Log,
}

impl std::str::FromStr for ErrorScale {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "linear" => Ok(Self::Linear),
            "log" => Ok(Self::Log),
            other => Err(Error::Invalid {
                what: "error scale",
                detail: format!("{other:?}: expected linear or log"),
            }),
        }
    }
}

impl ErrorScale {
    /// The compared error of a norm.
    pub fn apply(self, norm: f64, floor: f64) -> f64 {
        match self {
            Self::Linear => norm,
            Self::Log => (norm + floor).ln(),
        }
    }
}

fn default_span() -> usize {
    1
}

fn default_log_floor() -> f64 {
    0.005
}

/// VGS-IL hyper-parameters. Defaults (sessions 4 and 5, measured in docs/LEARNING.md): the
/// tracked score on the log error with `beta = 100` (a 1.5% fall of a constraint's error moves
/// its score by ~0.6), `alpha_gcr = 1`, the log-sum-exp tilt 0.05, flow correspondences;
/// a keypoint warm-up of 40 keypoints for 10 epochs (session 6);
/// `lambda = 0.1` (thesis), `sigma0 = 0.55` (thesis), Monte Carlo with 64 samples, Adam with
/// learning rate 1e-3, batches of 4 transitions, per-parameter gradient-norm clipping at
/// 1.0, 30 epochs, early stopping after 8 epochs without an objective gain of 1e-4, a
/// checkpoint every epoch.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VgsIlParams {
    /// Error scale `beta` of the score.
    pub beta: f64,
    /// How a transition's score compares the two frames (default tracked).
    #[serde(default)]
    pub score: ScoreForm,
    /// Which error the score compares (default log; linear is the thesis's).
    #[serde(default)]
    pub error: ErrorScale,
    /// Floor added to a norm before the log of [`ErrorScale::Log`] (normalised units).
    #[serde(default = "default_log_floor")]
    pub log_floor: f64,
    /// RSW weight `lambda`.
    pub rsw_lambda: f64,
    /// Weight `gamma` of the goal term (0: off, the thesis's loss): every step also adds
    /// `gamma * sum_j g_j ||E_j|| / mean_j ||E_j||` on one frame drawn from the last
    /// `goal_share` of a demo, where the demonstrator has reached the goal — a visual-servoing
    /// task's constraints are the ones whose error is zero there. See docs/LEARNING.md.
    #[serde(default)]
    pub goal_weight: f64,
    /// Share of a demo's last frames that count as "at the goal" (default 0.05).
    #[serde(default = "default_goal_share")]
    pub goal_share: f64,
    /// GCR weight.
    pub gcr_alpha: f64,
    /// Training-time augmentation of the deep encoder's patches: each step maps all of its
    /// frames' patches by one element of the square's dihedral group (rotations by 90
    /// degrees, mirrors), drawn per step from the seed, so the network learns a task part's
    /// appearance in every orientation (default off; docs/LEARNING.md).
    #[serde(default)]
    pub augment: bool,
    /// Temperature `tau` of the log-sum-exp surrogate of the expected forms (`Expected`,
    /// `Tracked`, `ToGoal`): 0 maximises `sum_j g_j L_j` itself; `tau > 0` maximises `tau ln
    /// sum_j g_j exp(L_j / tau)`, whose optimum is the same single constraint but whose
    /// gradient does not vanish while the weights are spread. Default 0.05 (session 5: the
    /// insertion demo's Acc 3-10% -> 55-61%, docs/LEARNING.md); a params file without the
    /// field means 0.
    #[serde(default)]
    pub tilt: f64,
    /// Keypoint warm-up of the expected forms (`Expected`, `Tracked`, `ToGoal`): in the first
    /// `warmup_epochs` epochs only the instances among each frame's first `warmup_keypoints`
    /// keypoints (the spread selection lists them best of every grid cell first, so these are
    /// exactly the candidates of `max_keypoints = warmup_keypoints`) are scored; then all.
    /// Default 40 keypoints for 10 epochs (session 6: insertion at 60 keypoints, human-video
    /// Acc 0% -> 41-45%, docs/LEARNING.md); a no-op at `max_keypoints <= 40`. A params file
    /// without the fields means off.
    #[serde(default)]
    pub warmup_keypoints: usize,
    /// Epochs of the keypoint warm-up (0: off).
    #[serde(default)]
    pub warmup_epochs: usize,
    /// Share of each demo's frames, counted back from its end, whose transitions are trained
    /// on (default 1: all).
    #[serde(default = "one")]
    pub tail_share: f64,
    /// How consecutive frames' features correspond (GCR, the matched and expected scores).
    /// Default flow; a params file without the field means matching (what it was trained
    /// with).
    #[serde(default = "matching")]
    pub correspondence: Correspondence,
    /// The InMaxEnt objective (human factor, score range).
    pub inmaxent: InMaxEnt,
    /// How `Z_t` is estimated.
    pub estimator: PartitionEstimator,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Transitions per step.
    pub batch: usize,
    /// Longest gap, in frames, of a scored transition (default 1: consecutive frames, the
    /// thesis's). With `span > 1` each epoch walks a demo by gaps drawn from `[1, span]`, so
    /// a transition compares frames up to `span` apart — temporal order holds for any two
    /// frames of a demonstration, and over a longer gap the task's error falls by more than
    /// frame-to-frame jitter. The matched score and GCR need correspondences, which exist
    /// between consecutive frames only: a longer transition gets neither.
    #[serde(default = "default_span")]
    pub span: usize,
    /// Gradient-norm clip (per parameter tensor).
    pub grad_clip_norm: f32,
    /// Maximum epochs.
    pub epochs: usize,
    /// Early stopping: epochs without improvement before stopping (0 disables).
    pub patience: usize,
    /// Early stopping: the least objective gain that counts as improvement.
    pub min_delta: f64,
    /// Epochs between checkpoints.
    pub checkpoint_every: usize,
    /// Seed of the weights, the shuffling and the Monte-Carlo draws.
    pub seed: u64,
}

fn one() -> f64 {
    1.0
}

fn matching() -> Correspondence {
    Correspondence::Matching
}

fn default_goal_share() -> f64 {
    0.05
}

impl Default for VgsIlParams {
    fn default() -> Self {
        Self {
            beta: 100.0,
            score: ScoreForm::Tracked,
            error: ErrorScale::Log,
            log_floor: default_log_floor(),
            rsw_lambda: 0.1,
            goal_weight: 0.0,
            goal_share: default_goal_share(),
            gcr_alpha: 1.0,
            augment: false,
            tail_share: 1.0,
            tilt: 0.05,
            warmup_keypoints: 40,
            warmup_epochs: 10,
            correspondence: Correspondence::Flow,
            inmaxent: InMaxEnt::default(),
            estimator: PartitionEstimator::MonteCarlo { samples: 64 },
            learning_rate: 1e-3,
            batch: 4,
            span: default_span(),
            grad_clip_norm: 1.0,
            epochs: 30,
            patience: 8,
            min_delta: 1e-4,
            checkpoint_every: 1,
            seed: 0,
        }
    }
}

impl VgsIlParams {
    /// Rejects non-finite or out-of-range values.
    pub fn validate(&self) -> Result<()> {
        let check = |field: &'static str, v: f64, ok: bool, expected: &'static str| {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err(Error::OutOfRange {
                    field,
                    value: v,
                    expected,
                })
            }
        };
        check("beta", self.beta, self.beta > 0.0, "> 0")?;
        check(
            "rsw_lambda",
            self.rsw_lambda,
            self.rsw_lambda >= 0.0,
            ">= 0",
        )?;
        check("log_floor", self.log_floor, self.log_floor > 0.0, "> 0")?;
        check("tilt", self.tilt, self.tilt >= 0.0, ">= 0")?;
        check(
            "tail_share",
            self.tail_share,
            self.tail_share > 0.0 && self.tail_share <= 1.0,
            "(0, 1]",
        )?;
        check("gcr_alpha", self.gcr_alpha, self.gcr_alpha >= 0.0, ">= 0")?;
        check(
            "goal_weight",
            self.goal_weight,
            self.goal_weight >= 0.0,
            ">= 0",
        )?;
        check(
            "goal_share",
            self.goal_share,
            self.goal_share > 0.0 && self.goal_share <= 1.0,
            "(0, 1]",
        )?;
        check(
            "learning_rate",
            self.learning_rate,
            self.learning_rate > 0.0 && self.learning_rate < 1.0,
            "(0, 1)",
        )?;
        check("batch", self.batch as f64, self.batch >= 1, ">= 1")?;
        check("span", self.span as f64, self.span >= 1, ">= 1")?;
        check(
            "grad_clip_norm",
            f64::from(self.grad_clip_norm),
            self.grad_clip_norm > 0.0,
            "> 0",
        )?;
        check("epochs", self.epochs as f64, self.epochs >= 1, ">= 1")?;
        check("min_delta", self.min_delta, self.min_delta >= 0.0, ">= 0")?;
        check(
            "checkpoint_every",
            self.checkpoint_every as f64,
            self.checkpoint_every >= 1,
            ">= 1",
        )?;
        if let PartitionEstimator::MonteCarlo { samples } = self.estimator {
            check("samples", samples as f64, samples >= 1, ">= 1")?;
        }
        Ok(())
    }
}

/// What a *given* selection earns under the VGS-IL objective: `weights[t]` are frame `t`'s
/// weights over its instances (summing to 1, e.g. one-hot on the instances ground truth calls
/// correct), `norms[t]` the instances' error norms `||E_j(t)||`. Each transition `t -> t+1`
/// whose two frames both have weights scores `r_t = tanh(beta (err_t - err_{t+1}) / 2)` and
/// earns `r_t - log Z_t` (exact closed form); returns `(mean objective, mean score,
/// transitions)`, `None` if no transition counts. A diagnostic: if the correct selection does
/// not out-earn the uniform one on a demo, no amount of training will find it there.
pub fn selection_objective(
    inmaxent: &InMaxEnt,
    beta: f64,
    norms: &[Vec<f64>],
    weights: &[Vec<f64>],
) -> Result<Option<(f64, f64, usize)>> {
    let err = |t: usize| -> Option<f64> {
        let (w, n) = (weights.get(t)?, norms.get(t)?);
        (!w.is_empty() && w.len() == n.len())
            .then(|| beta * w.iter().zip(n).map(|(w, n)| w * n).sum::<f64>())
    };
    let scores = (0..norms.len().saturating_sub(1))
        .filter_map(|t| Some((t, ((err(t)? - err(t + 1)?) / 2.0).tanh())));
    summarise(inmaxent, scores)
}

/// `(mean objective, mean score, count)` of `(transition, r_t)` scores (closed-form `Z_t`);
/// `None` if there are none, a typed error at the first non-finite score.
fn summarise(
    inmaxent: &InMaxEnt,
    scores: impl Iterator<Item = (usize, f64)>,
) -> Result<Option<(f64, f64, usize)>> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (mut value, mut score_sum, mut n) = (0.0, 0.0, 0usize);
    for (t, r) in scores {
        if !r.is_finite() {
            return Err(Error::Invalid {
                what: "selection",
                detail: format!("non-finite score at transition {t}"),
            });
        }
        let obj =
            inmaxent.evaluate(r.clamp(-1.0, 1.0), PartitionEstimator::ClosedForm, &mut rng)?;
        value += obj.value;
        score_sum += r;
        n += 1;
    }
    Ok((n > 0).then(|| (value / n as f64, score_sum / n as f64, n)))
}

/// [`selection_objective`] for [`ScoreForm::Matched`]: transition `t` has the corresponding
/// instances `pairs[t]` (`(j in t, j' in t+1)`) and `weights[t]` over them (empty: the
/// transition does not count); `r_t = tanh(beta/2 sum_k w_k (||E_j(t)|| - ||E_j'(t+1)||))`.
pub fn matched_selection_objective(
    inmaxent: &InMaxEnt,
    beta: f64,
    norms: &[Vec<f64>],
    pairs: &[Vec<(usize, usize)>],
    weights: &[Vec<f64>],
) -> Result<Option<(f64, f64, usize)>> {
    let scores = pairs
        .iter()
        .zip(weights)
        .enumerate()
        .filter_map(|(t, (p, w))| {
            let (a, b) = (norms.get(t)?, norms.get(t + 1)?);
            if w.is_empty() || w.len() != p.len() {
                return None;
            }
            let fall: f64 = p
                .iter()
                .zip(w)
                .map(|(&(i, j), w)| {
                    w * (a.get(i).copied().unwrap_or(0.0) - b.get(j).copied().unwrap_or(0.0))
                })
                .sum();
            Some((t, (beta * fall / 2.0).tanh()))
        });
    summarise(inmaxent, scores)
}

/// One selection's objective under both score forms: `(mean objective, mean score,
/// transitions)` each (see [`selection_objective`]).
pub type Objectives = (Option<(f64, f64, usize)>, Option<(f64, f64, usize)>);

/// What VGS-IL's objective pays a selection (`weights[t]` over frame `t`'s instances) on a
/// video, under the thesis score form and the matched one, at `params`' beta and error scale. For the matched form a
/// corresponding pair `(j in t, j' in t+1)` weighs `weights[t][j] * weights[t+1][j']`,
/// normalised per transition (a transition whose selections do not correspond is skipped).
pub fn demo_objectives(
    kind: geotask_geometry::ConstraintKind,
    demo: &Demo,
    admissible: &geotask_geometry::AdmissibleParams,
    params: &VgsIlParams,
    weights: &[Vec<f64>],
) -> Result<Objectives> {
    let beta = params.beta;
    use geotask_geometry::AdmissibleSpace;
    let spaces: Vec<AdmissibleSpace> = demo
        .frames
        .iter()
        .map(|f| AdmissibleSpace::build(kind, f.points.len(), f.segments.len(), admissible))
        .collect();
    let mut norms = Vec::with_capacity(spaces.len());
    for (space, f) in spaces.iter().zip(&demo.frames) {
        let mut n = vec![0.0; space.len()];
        space.error_norms(&f.points, &f.segments, &mut n)?;
        for e in &mut n {
            *e = params.error.apply(*e, params.log_floor);
        }
        norms.push(n);
    }
    let mut pairs = Vec::new();
    let mut matched = Vec::new();
    for t in 0..spaces.len().saturating_sub(1) {
        let p = corresponding_instances(&spaces[t], &spaces[t + 1], &demo.matches[t]);
        let w: Vec<f64> = p
            .iter()
            .map(|&(i, j)| {
                weights[t].get(i).copied().unwrap_or(0.0)
                    * weights
                        .get(t + 1)
                        .and_then(|w| w.get(j))
                        .copied()
                        .unwrap_or(0.0)
            })
            .collect();
        let total: f64 = w.iter().sum();
        matched.push(if total > 0.0 {
            w.iter().map(|x| x / total).collect()
        } else {
            Vec::new()
        });
        pairs.push(p);
    }
    let im = InMaxEnt::default();
    Ok((
        selection_objective(&im, beta, &norms, weights)?,
        matched_selection_objective(&im, beta, &norms, &pairs, &matched)?,
    ))
}

/// The VGS-IL score `r = tanh((err_t - err_{t+1}) / 2)` of two frames' weighted errors
/// (already scaled by `beta`): positive when the error falls.
pub fn score(err_t: Tensor<1>, err_next: Tensor<1>) -> Tensor<1> {
    ((err_t - err_next) * 0.5).tanh()
}

/// The matched-instance score of one transition (`ScoreForm::Matched`): over the instances
/// of frame `t` that correspond to instances of frame `t+1` (`ia[k] <-> ib[k]`), weights
/// `g~ = softmax((b_t[ia] + b_next[ib]) / 2)` and `r = tanh(beta/2 sum_k g~_k (||E||_t[ia_k] -
/// ||E||_next[ib_k]))`: how much the error of the *same* constraints falls.
pub fn matched_score(
    b_t: Tensor<1>,
    b_next: Tensor<1>,
    norms_t: Tensor<1>,
    norms_next: Tensor<1>,
    ia: Tensor<1, Int>,
    ib: Tensor<1, Int>,
    beta: f64,
) -> Tensor<1> {
    let b = (b_t.select(0, ia.clone()) + b_next.select(0, ib.clone())) * 0.5;
    let g = softmax(b, 0);
    let fall = norms_t.select(0, ia) - norms_next.select(0, ib);
    ((g * fall).sum() * (beta * 0.5)).tanh()
}

/// `beta * sum_j g_j ||E_j||` for one frame.
pub fn weighted_error(g: Tensor<1>, norms: Tensor<1>, beta: f64) -> Tensor<1> {
    (g * norms).sum() * beta
}

/// `RSW = 1 - sum_{j in top} g_j` (`top`: the top-p instances by `b`).
pub fn rsw(g: Tensor<1>, top: Tensor<1, Int>) -> Tensor<1> {
    g.select(0, top).sum().neg() + 1.0
}

/// `mean (b_t[ia] - b_next[ib])^2` over corresponding instances; `None` if there are none.
pub fn gcr(b_t: Tensor<1>, b_next: Tensor<1>, ia: Tensor<1, Int>, ib: Tensor<1, Int>) -> Tensor<1> {
    let d = b_t.select(0, ia) - b_next.select(0, ib);
    (d.clone() * d).mean()
}

/// Indices of the `p` largest values (ties by index).
pub fn top_indices(values: &[f32], p: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..values.len()).collect();
    idx.sort_by(|&a, &b| values[b].total_cmp(&values[a]).then(a.cmp(&b)));
    idx.truncate(p.min(values.len()));
    idx
}

fn int_tensor(v: &[usize], device: &Device) -> Tensor<1, Int> {
    let data: Vec<i64> = v.iter().map(|&x| x as i64).collect();
    Tensor::<1, Int>::from_data(TensorData::new(data, [v.len()]), device)
}

fn float_tensor(v: &[f64], device: &Device) -> Tensor<1> {
    let data: Vec<f32> = v.iter().map(|&x| x as f32).collect();
    Tensor::<1>::from_data(TensorData::new(data, [v.len()]), device)
}

/// Per-epoch training statistics (one CSV row).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpochStats {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Mean InMaxEnt objective `L_t = r_t - log Z_t` (maximised).
    pub objective: f64,
    /// Mean minimised loss (surrogate + regularisers).
    pub loss: f64,
    /// Mean score `r_t`.
    pub score: f64,
    /// Mean residual sum of weights outside the top-p.
    pub rsw: f64,
    /// Mean top-1 softmax weight.
    pub top1_weight: f64,
    /// Mean GCR term (before its weight).
    pub gcr: f64,
}

/// Where a run writes and how it reports.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Run directory: `config.json` + `model.bpk` (final), `checkpoint-N/`, `latest`,
    /// `curves.csv`, `curves.png`, `train.json`.
    pub out: PathBuf,
    /// Continue from the last checkpoint in `out`.
    pub resume: bool,
    /// Start from the weights of a trained model (a run directory with `model.bpk`) instead
    /// of the seed's initialisation; the optimiser starts afresh. The network's sizes must
    /// match (the keypoint and segment caps need not: a model trained at 40 keypoints can
    /// start a 60-keypoint run, docs/LEARNING.md "Session 6"). A resumed run ignores it.
    pub init: Option<PathBuf>,
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// Backend.
    pub device: DeviceChoice,
}

/// What a finished run reports.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainReport {
    /// Epochs completed (including any before a resume).
    pub epochs: usize,
    /// Optimiser steps taken.
    pub steps: usize,
    /// Whether early stopping ended the run.
    pub stopped_early: bool,
    /// Epoch the run resumed after, if it did.
    pub resumed_after: Option<usize>,
    /// Per-epoch statistics.
    pub history: Vec<EpochStats>,
    /// Wall time of this invocation, seconds.
    pub wall_secs: f64,
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct CheckpointState {
    epochs_done: usize,
    steps: usize,
    best_objective: f64,
    since_best: usize,
    history: Vec<EpochStats>,
    params: VgsIlParams,
    config: TaskFnConfig,
}

const LATEST: &str = "latest";

/// Instances of a frame carried by flow into the next: `(instance, compared error there)`,
/// and the instances' index tensor.
type Flowed = (Vec<(usize, f64)>, Tensor<1, Int>);

struct Prepared {
    frames: Vec<PreparedFrame>,
    /// The compared errors (after the error scale) per frame.
    errors: Vec<Vec<f64>>,
    /// Per transition t: the corresponding instances `(j in t, j' in t+1)`.
    pairs: Vec<Vec<(usize, usize)>>,
    /// Per transition t: instances of frame t carried by optical flow into t+1, with their
    /// compared error there, and the index tensor of those instances.
    flowed: Vec<Option<Flowed>>,
    /// Per transition t: (ia, ib) index tensors of corresponding instances, if any.
    gcr: Vec<Option<(Tensor<1, Int>, Tensor<1, Int>)>>,
    /// Per frame: the instances ground truth calls correct (oracle only), if any.
    truth: Vec<Option<Tensor<1, Int>>>,
    /// Per frame: the same instances as indices (empty: unknown); the probe's only.
    truth_ids: Vec<Vec<usize>>,
    /// Per frame t before the last (to-goal only): every instance's mean fall per frame of
    /// the compared error from t to the last frame, if the demo carries flow.
    to_goal: Vec<Option<Vec<f64>>>,
}

fn prepare_demos(
    config: &TaskFnConfig,
    params: &VgsIlParams,
    demos: &[Demo],
    device: &Device,
) -> Result<Vec<Prepared>> {
    demos
        .iter()
        .map(|demo| {
            demo.validate()?;
            // GCR's and the matched/expected scores' correspondences (the flow is the same
            // whichever is chosen).
            let matches = demo.correspondences(params.correspondence);
            let frames = demo
                .frames
                .iter()
                .map(|f| prepare(config, f, device))
                .collect::<std::result::Result<Vec<_>, _>>()?;
            if let Some(t) = frames.iter().position(|f| f.space.is_empty()) {
                return Err(Error::Invalid {
                    what: "demo frame",
                    detail: format!(
                        "{} frame {t}: no instances of the constraint type",
                        demo.name
                    ),
                });
            }
            let errors: Vec<Vec<f64>> = frames
                .iter()
                .map(|f| {
                    f.norms
                        .iter()
                        .map(|&n| params.error.apply(n, params.log_floor))
                        .collect()
                })
                .collect();
            let pairs: Vec<Vec<(usize, usize)>> = (0..frames.len() - 1)
                .map(|t| {
                    corresponding_instances(&frames[t].space, &frames[t + 1].space, &matches[t])
                })
                .collect();
            let gcr = pairs
                .iter()
                .map(|p| {
                    (!p.is_empty()).then(|| {
                        let (a, b): (Vec<usize>, Vec<usize>) = p.iter().copied().unzip();
                        (int_tensor(&a, device), int_tensor(&b, device))
                    })
                })
                .collect();
            let flowed = (0..frames.len() - 1)
                .map(|t| {
                    let f = crate::data::flowed_errors(
                        &frames[t].space,
                        &demo.frames[t],
                        &demo.matches[t],
                    )?;
                    let f: Vec<(usize, f64)> = f
                        .into_iter()
                        .map(|(j, n)| (j, params.error.apply(n, params.log_floor)))
                        .collect();
                    let idx: Vec<usize> = f.iter().map(|x| x.0).collect();
                    Ok((!f.is_empty()).then(|| (f, int_tensor(&idx, device))))
                })
                .collect::<Result<Vec<_>>>()?;
            if params.score == ScoreForm::Oracle && demo.truth.iter().all(Vec::is_empty) {
                return Err(Error::Invalid {
                    what: "demo",
                    detail: format!(
                        "{}: the oracle score needs the simulator's ground truth",
                        demo.name
                    ),
                });
            }
            let truth = (0..frames.len())
                .map(|t| {
                    demo.truth
                        .get(t)
                        .filter(|j| !j.is_empty())
                        .map(|j| int_tensor(j, device))
                })
                .collect();
            let last = frames.len() - 1;
            let to_goal = (0..frames.len())
                .map(|t| {
                    if params.score != ScoreForm::ToGoal || t == last {
                        return Ok(None);
                    }
                    crate::data::goal_falls(demo, t, &frames[t].space, |n| {
                        params.error.apply(n, params.log_floor)
                    })
                })
                .collect::<Result<Vec<_>>>()?;
            let truth_ids = (0..frames.len())
                .map(|t| demo.truth.get(t).cloned().unwrap_or_default())
                .collect();
            Ok(Prepared {
                to_goal,
                truth,
                truth_ids,
                frames,
                errors,
                pairs,
                flowed,
                gcr,
            })
        })
        .collect()
}

/// The epoch's steps: `(demo, frames)` windows of `batch` transitions between the listed
/// frames (increasing). With `span == 1` the frames are consecutive: windows of `batch`
/// transitions starting at a random phase in `[0, batch)` per demo (the first window of a demo
/// may be shorter), covering every transition exactly once. With `span > 1` the demo is walked
/// from a random first frame in `[0, span)` by gaps drawn uniformly from `[1, span]`, and the
/// walk is cut into windows of `batch` transitions; walks repeat until the epoch holds as many
/// transitions as the demo.
fn windows(
    data: &[Prepared],
    batch: usize,
    span: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<(usize, Vec<usize>)> {
    use rand::Rng;
    let mut out = Vec::new();
    for (d, p) in data.iter().enumerate() {
        let n = p.frames.len() - 1;
        if span <= 1 {
            let phase = rng.random_range(0..batch);
            let mut start = 0;
            if phase > 0 {
                out.push((d, (0..=phase.min(n)).collect()));
                start = phase.min(n);
            }
            while start < n {
                let len = batch.min(n - start);
                out.push((d, (start..=start + len).collect()));
                start += len;
            }
        } else {
            // Walks until the epoch holds as many transitions as the demo has.
            let mut transitions = 0;
            while transitions < n {
                // From a first frame in [0, span) to the last by gaps in [1, span] (the last
                // gap shortened to land on the demo's end), so every walk makes progress.
                let mut walk = vec![rng.random_range(0..span.min(n))];
                while let Some(&t) = walk.last().filter(|&&t| t < n) {
                    walk.push(t + rng.random_range(1..=span.min(n - t)));
                }
                let mut start = 0;
                while start + 1 < walk.len() {
                    let end = (start + batch).min(walk.len() - 1);
                    out.push((d, walk[start..=end].to_vec()));
                    transitions += end - start;
                    start = end;
                }
            }
        }
    }
    out
}

fn epoch_rng(seed: u64, epoch: usize, salt: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(
        seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ salt.wrapping_mul(0xD1B5_4A32_D192_ED03),
    )
}

/// Trains a task function on `demos` by VGS-IL; writes the run into `options.out`.
///
/// Deterministic: the same demos, config, params and seed give the same model, and a run
/// interrupted after a checkpoint and resumed gives the same model as an uninterrupted one
/// (shuffling and Monte-Carlo draws are seeded per epoch, the optimiser state is saved).
/// On a non-finite loss the run stops before the update, keeps the last good checkpoint and
/// returns [`Error::NonFiniteLoss`] naming the step.
pub fn train(
    demos: &[Demo],
    config: TaskFnConfig,
    params: &VgsIlParams,
    options: &RunOptions,
) -> Result<TrainReport> {
    let started = std::time::Instant::now();
    params.validate()?;
    config.validate()?;
    if demos.is_empty() {
        return Err(Error::Invalid {
            what: "demos",
            detail: "no demonstrations given".to_owned(),
        });
    }
    let device = options.device.autodiff();
    let out = &options.out;
    std::fs::create_dir_all(out).map_err(|e| io_err(out, e))?;
    let data = prepare_demos(&config, params, demos, &device)?;

    let mut optim: ModuleOptimizer = AdamConfig::new()
        .with_grad_clipping(Some(GradientClippingConfig::Norm(params.grad_clip_norm)))
        .init();
    let mut model = match &options.init {
        Some(dir) => load_weights(&config, &dir.join("model.bpk"), &device)?,
        None => TaskFnModel::new(&config, params.seed, &device),
    };
    let mut state = CheckpointState {
        epochs_done: 0,
        steps: 0,
        best_objective: f64::NEG_INFINITY,
        since_best: 0,
        history: Vec::new(),
        params: params.clone(),
        config: config.clone(),
    };
    let mut resumed_after = None;
    if options.resume {
        if let Some(dir) = latest_checkpoint(out)? {
            let (m, o, s) = load_checkpoint(&dir, &config, params, &device, optim)?;
            model = m;
            optim = o;
            resumed_after = Some(s.epochs_done);
            state = s;
        } else {
            optim = AdamConfig::new()
                .with_grad_clipping(Some(GradientClippingConfig::Norm(params.grad_clip_norm)))
                .init();
        }
    }
    write_atomic(
        &out.join("train.json"),
        &serde_json::to_vec_pretty(
            &serde_json::json!({ "params": params, "config": &config, "init": &options.init }),
        )
        .map_err(|e| io_err(out, e))?,
    )?;

    let bar = progress_bar(options.progress, params.epochs, state.epochs_done);
    // One tape per frame of a step (the window and the goal frame), reused.
    let mut tapes: Vec<Tape> = Vec::new();
    let mut stopped_early = false;
    let lambda = params.rsw_lambda;
    let top_p = config.top_p;

    for epoch in state.epochs_done..params.epochs {
        // A step is a window of `batch` consecutive transitions, so each frame's forward
        // pass serves both transitions it belongs to (batch + 1 forwards instead of
        // 2 x batch). The windows' phase is drawn per epoch and their order shuffled, both
        // seeded.
        let mut order_rng = epoch_rng(params.seed, epoch, 1);
        let mut order = windows(&data, params.batch, params.span, &mut order_rng);
        if params.tail_share < 1.0 {
            // Only the windows within each demo's last `tail_share` of frames.
            order.retain(|(d, frames)| {
                let n = data[*d].frames.len();
                let first = ((n as f64) * (1.0 - params.tail_share)).floor() as usize;
                frames.first().is_some_and(|&t| t >= first)
            });
        }
        order.shuffle(&mut order_rng);
        let steps_per_epoch = order.len();
        let mut mc_rng = epoch_rng(params.seed, epoch, 2);
        let mut goal_rng = epoch_rng(params.seed, epoch, 3);
        let mut aug_rng = epoch_rng(params.seed, epoch, 4);
        let mut sums = [0.0f64; 6];
        let mut probe = [0.0f64; PROBE];
        let mut count = 0usize;
        for (step, (d, frames)) in order.iter().enumerate() {
            // The graph encoder and selector run on plain matrices with a tape and a
            // hand-written backward (`GraphStep`: the same network and gradients as burn's
            // forward, ~2.4x faster); the node encoder and the loss stay in burn.
            let mut graph = GraphStep::new(&model)?;
            if tapes.len() < frames.len() + 1 {
                tapes.resize_with(frames.len() + 1, Tape::default);
            }
            let p = &data[*d];
            let len = frames.len() - 1;
            let global_step = state.steps;
            let non_finite = || Error::NonFiniteLoss {
                epoch,
                step,
                global_step,
            };
            // A non-finite code, logit or gradient in the network is this step's failure too.
            let taped = |e: geotask_taskfn::Error| match e {
                geotask_taskfn::Error::NonFinite { .. } => non_finite(),
                other => Error::TaskFn(other),
            };
            // The window's frames: outputs, softmax weights, weighted errors, top-p.
            let mut outs = Vec::with_capacity(len + 1);
            // One dihedral element for the whole window, drawn every step (augmentation).
            let turn = if params.augment {
                use rand::Rng;
                aug_rng.random_range(0..8usize)
            } else {
                0
            };
            for (&t, tape) in frames.iter().zip(tapes.iter_mut()) {
                let frame = &p.frames[t];
                let b = if turn == 0 {
                    graph
                        .forward(&frame.tensors, &frame.positions, tape)
                        .map_err(taped)?
                } else {
                    let turned = frame.tensors.dihedral(turn);
                    graph
                        .forward(&turned, &frame.positions, tape)
                        .map_err(taped)?
                };
                let g = softmax(b.clone(), 0);
                // The frame's weighted error (the thesis form only).
                let e = (params.score == ScoreForm::Thesis).then(|| {
                    weighted_error(g.clone(), float_tensor(&p.errors[t], &device), params.beta)
                });
                let b_val = to_vec(b.clone().detach()).map_err(|_| non_finite())?;
                let top = int_tensor(&top_indices(&b_val, top_p), &device);
                let rsw_t = rsw(g.clone(), top);
                outs.push((b, g, e, rsw_t, b_val));
            }
            let mut terms: Vec<Tensor<1>> = Vec::with_capacity(len);
            let zero = Tensor::<1>::zeros([1], &device);
            for k in 0..len {
                let (t, t_next) = (frames[k], frames[k + 1]);
                let (oa, ga, ea, rsw_a, ba) = &outs[k];
                let (ob, _, eb, rsw_b, _) = &outs[k + 1];
                // Correspondences (matched score, GCR) are known between consecutive frames.
                let corr = if t_next == t + 1 { &p.gcr[t] } else { &None };
                // The transition's score term, with its objective and score values.
                let (mut term, obj_val, r_val) = match params.score {
                    ScoreForm::Expected | ScoreForm::Tracked | ScoreForm::ToGoal => {
                        // (instance falls, weights' logits) of the transition, if any.
                        let scored: Option<(Cow<[f64]>, Tensor<1>)> = match params.score {
                            ScoreForm::ToGoal => p.to_goal[t]
                                .as_ref()
                                .map(|f| (Cow::Borrowed(f.as_slice()), oa.clone())),
                            ScoreForm::Tracked if t_next == t + 1 => {
                                p.flowed[t].as_ref().map(|(f, idx)| {
                                    (
                                        f.iter().map(|&(j, e)| p.errors[t][j] - e).collect(),
                                        oa.clone().select(0, idx.clone()),
                                    )
                                })
                            }
                            ScoreForm::Expected => corr.as_ref().map(|(ia, ib)| {
                                (
                                    p.pairs[t]
                                        .iter()
                                        .map(|&(i, j)| p.errors[t][i] - p.errors[t_next][j])
                                        .collect(),
                                    (oa.clone().select(0, ia.clone())
                                        + ob.clone().select(0, ib.clone()))
                                        * 0.5,
                                )
                            }),
                            _ => None,
                        };
                        // The keypoint warm-up: only the instances of the frame's first
                        // `warmup_keypoints` keypoints are scored in the first epochs.
                        let scored = match scored {
                            Some((falls, b)) if epoch < params.warmup_epochs => {
                                let ids: Vec<usize> = match params.score {
                                    ScoreForm::Tracked => p.flowed[t]
                                        .as_ref()
                                        .map(|(f, _)| f.iter().map(|x| x.0).collect())
                                        .unwrap_or_default(),
                                    ScoreForm::Expected => p.pairs[t].iter().map(|x| x.0).collect(),
                                    _ => (0..falls.len()).collect(),
                                };
                                warm_restrict(
                                    &p.frames[t].space,
                                    params.warmup_keypoints,
                                    &ids,
                                    &falls,
                                    b,
                                    &device,
                                )
                            }
                            other => other,
                        };
                        match scored {
                            Some((falls, b)) => expected_term(params, &falls, b, &device)
                                .map_err(|_| non_finite())?,
                            None => (zero.clone(), 0.0, 0.0),
                        }
                    }
                    ScoreForm::Oracle => match &p.truth[t] {
                        Some(idx) => {
                            // -ln sum_{j correct} g_j, as a log-sum-exp of log-softmax rows.
                            let ln_share =
                                log_sum_exp(log_softmax(oa.clone(), 0).select(0, idx.clone()));
                            let v = f64::from(ln_share.clone().into_scalar::<f32>());
                            (ln_share.neg(), v, v.exp())
                        }
                        None => (zero.clone(), 0.0, 0.0),
                    },
                    ScoreForm::Thesis | ScoreForm::Matched => {
                        let r = match (params.score, corr) {
                            (ScoreForm::Matched, Some((ia, ib))) => matched_score(
                                oa.clone(),
                                ob.clone(),
                                float_tensor(&p.errors[t], &device),
                                float_tensor(&p.errors[t_next], &device),
                                ia.clone(),
                                ib.clone(),
                                params.beta,
                            ),
                            // No corresponding instances: no score for this transition.
                            (ScoreForm::Matched, None) => zero.clone(),
                            (_, _) => match (ea, eb) {
                                (Some(ea), Some(eb)) => score(ea.clone(), eb.clone()),
                                _ => zero.clone(),
                            },
                        };
                        let r_val = f64::from(r.clone().into_scalar::<f32>());
                        if !r_val.is_finite() {
                            return Err(non_finite());
                        }
                        let obj = params
                            .inmaxent
                            .evaluate(r_val.clamp(-1.0, 1.0), params.estimator, &mut mc_rng)
                            .map_err(|_| non_finite())?;
                        (r * (-obj.grad), obj.value, r_val)
                    }
                };
                // The probe (ground truth given, never trained on): what the tracked
                // objective pays the correct instances and the current top-1.
                if !p.truth_ids[t].is_empty()
                    && t_next == t + 1
                    && params.score != ScoreForm::Oracle
                    && let Some((f, _)) = &p.flowed[t]
                {
                    let falls: Vec<f64> = f.iter().map(|&(j, e)| p.errors[t][j] - e).collect();
                    let ids: Vec<usize> = f.iter().map(|x| x.0).collect();
                    if let Some(v) = probe_transition(
                        params,
                        &falls,
                        &ids,
                        ba,
                        &p.truth_ids[t],
                        &p.frames[t].norms,
                        (&p.pairs[t], &p.errors[t], &p.errors[t + 1]),
                    )? {
                        for (s, x) in probe.iter_mut().zip(v) {
                            *s += x;
                        }
                    }
                }
                let rsw_t = (rsw_a.clone() + rsw_b.clone()) * 0.5;
                let rsw_val = f64::from(rsw_t.clone().into_scalar::<f32>());
                term = term + rsw_t * lambda;
                let mut gcr_val = 0.0;
                if let Some((ia, ib)) = corr {
                    let g = gcr(oa.clone(), ob.clone(), ia.clone(), ib.clone());
                    gcr_val = f64::from(g.clone().into_scalar::<f32>());
                    term = term + g * params.gcr_alpha;
                }
                let top1 = to_vec(ga.clone().max())?.first().copied().unwrap_or(0.0);
                sums[0] += obj_val;
                sums[2] += r_val;
                sums[3] += rsw_val;
                sums[4] += f64::from(top1);
                sums[5] += gcr_val;
                count += 1;
                terms.push(term);
            }
            let mut loss = Tensor::cat(terms, 0).mean();
            if params.goal_weight > 0.0 {
                // One frame at the goal (the demo's last `goal_share`), drawn per step.
                use rand::Rng;
                let n = p.frames.len();
                let tail = ((n as f64 * params.goal_share).ceil() as usize).clamp(1, n);
                let tg = n - 1 - goal_rng.random_range(0..tail);
                let frame = &p.frames[tg];
                let tape = &mut tapes[frames.len()];
                let b = graph
                    .forward(&frame.tensors, &frame.positions, tape)
                    .map_err(taped)?;
                let g = softmax(b, 0);
                // The goal term weighs the plain error norms whatever the score compares.
                let norms = float_tensor(&p.frames[tg].norms, &device);
                let scale = 1.0 / f64::from(norms.clone().mean().into_scalar::<f32>()).max(1e-9);
                loss = loss + (g * norms).sum() * (params.goal_weight * scale);
            }
            let loss_val = f64::from(loss.clone().into_scalar::<f32>());
            if !loss_val.is_finite() {
                return Err(Error::NonFiniteLoss {
                    epoch,
                    step,
                    global_step: state.steps,
                });
            }
            sums[1] += loss_val * len as f64;
            let used = frames.len() + usize::from(params.goal_weight > 0.0);
            let grads = graph
                .backward(&model, &loss.backward(), &tapes[..used])
                .map_err(taped)?;
            model = optim.step(params.learning_rate, model, grads);
            state.steps += 1;
            if let Some(bar) = &bar {
                bar.set_message(format!(
                    "step {}/{steps_per_epoch} loss {loss_val:.4}",
                    step + 1
                ));
            }
        }
        let n = count.max(1) as f64;
        let stats = EpochStats {
            epoch,
            objective: sums[0] / n,
            loss: sums[1] / n,
            score: sums[2] / n,
            rsw: sums[3] / n,
            top1_weight: sums[4] / n,
            gcr: sums[5] / n,
        };
        if probe[0] > 0.0 {
            let n = probe[0];
            let line = format!(
                "probe epoch {epoch}: {} transitions, N {:.0}; L truth {:.4} top1 {:.4}; truth g {:.4} w {:.4}; top1 is truth {:.3}; truth is best {:.3}; uniform w {:.4} share {:.4}; norm top1 {:.4} truth {:.4}; corresponded: top1 {:.0} tracked L {:.4} detected L {:.4}, truth {:.0} tracked L {:.4} detected L {:.4}",
                n,
                probe[9] / n,
                probe[1] / n,
                probe[2] / n,
                probe[3] / n,
                probe[4] / n,
                probe[5] / n,
                probe[6] / n,
                probe[7] / n,
                probe[8] / n,
                probe[10] / n,
                probe[11] / n,
                probe[12],
                probe[13] / probe[12].max(1.0),
                probe[14] / probe[12].max(1.0),
                probe[15],
                probe[16] / probe[15].max(1.0),
                probe[17] / probe[15].max(1.0)
            );
            // On stderr, above the progress bar when there is one.
            match &bar {
                Some(bar) => bar.println(line),
                None => eprintln!("{line}"),
            }
        }
        if stats.objective > state.best_objective + params.min_delta {
            state.best_objective = stats.objective;
            state.since_best = 0;
        } else {
            state.since_best += 1;
        }
        state.history.push(stats.clone());
        state.epochs_done = epoch + 1;
        if let Some(bar) = &bar {
            bar.inc(1);
            bar.set_message(format!(
                "objective {:.4} rsw {:.4} top1 {:.3}",
                stats.objective, stats.rsw, stats.top1_weight
            ));
        }
        let stop = params.patience > 0 && state.since_best >= params.patience;
        if state.epochs_done.is_multiple_of(params.checkpoint_every)
            || stop
            || state.epochs_done == params.epochs
        {
            save_checkpoint(out, &model, &optim, &state)?;
        }
        crate::curves::write_curves(out, &state.history)?;
        if stop {
            stopped_early = true;
            break;
        }
    }
    if let Some(bar) = bar {
        bar.finish();
    }
    save_model(&config, &model.valid(), out)?;
    Ok(TrainReport {
        epochs: state.epochs_done,
        steps: state.steps,
        stopped_early,
        resumed_after,
        history: state.history,
        wall_secs: started.elapsed().as_secs_f64(),
    })
}

/// The expected objective's term of one transition (`ScoreForm::Expected` / `Tracked` /
/// `ToGoal`): each scored instance `k` earns the constant `L_k = r_k - log Z(r_k)`, `r_k =
/// tanh(beta fall_k / 2)` (closed form), and with `g = softmax(b)` over the scored instances
/// the term is `-sum_k g_k L_k`, or with `tilt = tau > 0` the log-sum-exp surrogate `-tau ln
/// sum_k g_k exp(L_k / tau)`. Both are maximised by all weight on the best instance; the
/// surrogate's gradient `-(w_k - g_k)` (`w` proportional to `g exp(L / tau)`) does not vanish
/// with `g_k` as the linear one's `-g_k (L_k - mean_g L)` does while the weights are spread
/// over hundreds of instances. Returns `(term, sum_k g_k L_k, sum_k g_k r_k)`; an error at
/// a non-finite score.
fn expected_term(
    params: &VgsIlParams,
    falls: &[f64],
    b: Tensor<1>,
    device: &Device,
) -> Result<(Tensor<1>, f64, f64)> {
    let mut objs = Vec::with_capacity(falls.len());
    let mut rs = Vec::with_capacity(falls.len());
    for &fall in falls {
        let r = (params.beta * fall / 2.0).tanh();
        if !r.is_finite() {
            return Err(Error::OutOfRange {
                field: "score",
                value: r,
                expected: "finite",
            });
        }
        objs.push(params.inmaxent.closed_form(r.clamp(-1.0, 1.0))?.value);
        rs.push(r);
    }
    let g = softmax(b.clone(), 0);
    let gv = to_vec(g.clone().detach())?;
    let obj = gv.iter().zip(&objs).map(|(g, o)| f64::from(*g) * o).sum();
    let r = gv.iter().zip(&rs).map(|(g, r)| f64::from(*g) * r).sum();
    let term = if params.tilt > 0.0 {
        let tau = params.tilt;
        let scaled: Vec<f64> = objs.iter().map(|o| o / tau).collect();
        log_sum_exp(log_softmax(b, 0) + float_tensor(&scaled, device)).neg() * tau
    } else {
        (g * float_tensor(&objs, device)).sum().neg()
    };
    Ok((term, obj, r))
}

/// Whether instance `j` of `space` joins only keypoints among the frame's first
/// `keypoints` (segments always count): the instances the keypoint warm-up scores.
pub fn warm_admits(space: &geotask_geometry::AdmissibleSpace, j: usize, keypoints: usize) -> bool {
    let Some(&[a, b]) = space.pairs().get(j) else {
        return false;
    };
    match space.kind() {
        geotask_geometry::ConstraintKind::PointToPoint => {
            usize::from(a) < keypoints && usize::from(b) < keypoints
        }
        geotask_geometry::ConstraintKind::PointToLine => usize::from(a) < keypoints,
        geotask_geometry::ConstraintKind::LineToLine => true,
    }
}

/// The scored instances `ids` (with their `falls` and logits `b`) cut to those
/// [`warm_admits`] keeps; `None` if none is left.
fn warm_restrict<'a>(
    space: &geotask_geometry::AdmissibleSpace,
    keypoints: usize,
    ids: &[usize],
    falls: &[f64],
    b: Tensor<1>,
    device: &Device,
) -> Option<(Cow<'a, [f64]>, Tensor<1>)> {
    let keep: Vec<usize> = (0..ids.len().min(falls.len()))
        .filter(|&k| warm_admits(space, ids[k], keypoints))
        .collect();
    if keep.is_empty() {
        return None;
    }
    if keep.len() == falls.len() {
        return Some((Cow::Owned(falls.to_vec()), b));
    }
    let kept_falls: Vec<f64> = keep.iter().map(|&k| falls[k]).collect();
    Some((
        Cow::Owned(kept_falls),
        b.select(0, int_tensor(&keep, device)),
    ))
}

const PROBE: usize = 18;

/// Diagnostic of one tracked transition against ground truth (`truth`: the frame's correct
/// instances): `[1, mean L of the tracked correct instances, L of the tracked top-1 by b, the
/// correct instances' softmax weight g, their tilted posterior weight w, top-1 correct,
/// a correct instance earns the most, their tilted weight under uniform g, their uniform
/// share, instances scored]`; `None` if no correct instance is tracked.
fn probe_transition(
    params: &VgsIlParams,
    falls: &[f64],
    ids: &[usize],
    b: &[f32],
    truth: &[usize],
    norms: &[f64],
    (pairs, err_t, err_next): (&[(usize, usize)], &[f64], &[f64]),
) -> Result<Option<[f64; PROBE]>> {
    let is_truth: Vec<bool> = ids.iter().map(|j| truth.contains(j)).collect();
    let n_truth = is_truth.iter().filter(|&&x| x).count();
    if n_truth == 0 {
        return Ok(None);
    }
    let l_of = |fall: f64| -> Result<f64> {
        Ok(params
            .inmaxent
            .closed_form((params.beta * fall / 2.0).tanh().clamp(-1.0, 1.0))?
            .value)
    };
    let objs = falls
        .iter()
        .map(|&f| l_of(f))
        .collect::<Result<Vec<f64>>>()?;
    let bs: Vec<f64> = ids.iter().map(|&j| f64::from(b[j])).collect();
    let tau = if params.tilt > 0.0 { params.tilt } else { 0.05 };
    let softmax_of = |x: &[f64]| {
        let m = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> = x.iter().map(|v| (v - m).exp()).collect();
        let z: f64 = e.iter().sum();
        e.into_iter().map(|v| v / z).collect::<Vec<f64>>()
    };
    let g = softmax_of(&bs);
    let tilted: Vec<f64> = bs.iter().zip(&objs).map(|(b, o)| b + o / tau).collect();
    let w = softmax_of(&tilted);
    let u: Vec<f64> = objs.iter().map(|o| o / tau).collect();
    let wu = softmax_of(&u);
    let mass = |v: &[f64]| -> f64 { v.iter().zip(&is_truth).filter(|x| *x.1).map(|x| x.0).sum() };
    let top = (0..bs.len())
        .max_by(|&a, &c| bs[a].total_cmp(&bs[c]))
        .unwrap_or(0);
    let best = (0..objs.len())
        .max_by(|&a, &c| objs[a].total_cmp(&objs[c]))
        .unwrap_or(0);
    let l_truth = objs
        .iter()
        .zip(&is_truth)
        .filter(|x| *x.1)
        .map(|x| x.0)
        .sum::<f64>()
        / n_truth as f64;
    let detected = |k: usize| {
        pairs
            .iter()
            .find(|x| x.0 == ids[k])
            .map(|&(i, j)| err_t[i] - err_next[j])
    };
    let mut extra = [0.0; 6];
    if let Some(f) = detected(top) {
        extra[0] = 1.0;
        extra[1] = objs[top];
        extra[2] = l_of(f)?;
    }
    for k in (0..ids.len()).filter(|&k| is_truth[k]) {
        if let Some(f) = detected(k) {
            extra[3] += 1.0;
            extra[4] += objs[k];
            extra[5] += l_of(f)?;
        }
    }
    if extra[3] > 0.0 {
        extra[4] /= extra[3];
        extra[5] /= extra[3];
        extra[3] = 1.0;
    }
    Ok(Some([
        1.0,
        l_truth,
        objs[top],
        mass(&g),
        mass(&w),
        f64::from(u8::from(is_truth[top])),
        f64::from(u8::from(is_truth[best])),
        mass(&wu),
        n_truth as f64 / ids.len() as f64,
        ids.len() as f64,
        norms[ids[top]],
        ids.iter()
            .zip(&is_truth)
            .filter(|x| *x.1)
            .map(|x| norms[*x.0])
            .sum::<f64>()
            / n_truth as f64,
        extra[0],
        extra[1],
        extra[2],
        extra[3],
        extra[4],
        extra[5],
    ]))
}

/// `ln sum_i exp(a_i)` of a `[n]` tensor as `[1]`, shifted by its (detached) maximum.
fn log_sum_exp(a: Tensor<1>) -> Tensor<1> {
    let m = a.clone().max().detach();
    (a - m.clone()).exp().sum().log() + m
}

#[cfg(not(feature = "io"))]
struct NoBar;
#[cfg(not(feature = "io"))]
impl NoBar {
    fn set_message(&self, _: String) {}
    fn inc(&self, _: u64) {}
    fn finish(&self) {}
}

#[cfg(not(feature = "io"))]
fn progress_bar(_show: bool, _epochs: usize, _done: usize) -> Option<NoBar> {
    None
}

#[cfg(feature = "io")]
fn progress_bar(show: bool, epochs: usize, done: usize) -> Option<indicatif::ProgressBar> {
    show.then(|| {
        let bar = indicatif::ProgressBar::with_draw_target(
            Some(epochs as u64),
            indicatif::ProgressDrawTarget::stderr(),
        );
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "epoch {pos}/{len} [{elapsed_precise}] {bar:30} {msg}",
        ) {
            bar.set_style(style);
        }
        bar.set_position(done as u64);
        bar
    })
}

fn latest_checkpoint(out: &Path) -> Result<Option<PathBuf>> {
    let path = out.join(LATEST);
    match std::fs::read_to_string(&path) {
        Ok(name) => Ok(Some(out.join(name.trim()))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(io_err(&path, e)),
    }
}

fn save_checkpoint(
    out: &Path,
    model: &TaskFnModel,
    optim: &ModuleOptimizer,
    state: &CheckpointState,
) -> Result<()> {
    let name = format!("checkpoint-{}", state.epochs_done);
    let dir = out.join(&name);
    std::fs::create_dir_all(&dir).map_err(|e| io_err(&dir, e))?;
    save_weights(model, &dir.join("model.bpk"))?;
    let optim_path = dir.join("optim.bpk");
    let tmp = dir.join("optim.bpk.tmp");
    optim.save(&tmp).map_err(|e| io_err(&tmp, e))?;
    std::fs::rename(&tmp, &optim_path).map_err(|e| io_err(&optim_path, e))?;
    let json = serde_json::to_vec_pretty(state).map_err(|e| io_err(&dir, e))?;
    write_atomic(&dir.join("state.json"), &json)?;
    let previous = latest_checkpoint(out)?;
    // The pointer moves only once the checkpoint is complete.
    write_atomic(&out.join(LATEST), name.as_bytes())?;
    if let Some(prev) = previous
        && prev != dir
    {
        // Best effort: an old checkpoint left behind is harmless.
        let _ = std::fs::remove_dir_all(prev);
    }
    Ok(())
}

fn load_checkpoint(
    dir: &Path,
    config: &TaskFnConfig,
    params: &VgsIlParams,
    device: &Device,
    optim: ModuleOptimizer,
) -> Result<(TaskFnModel, ModuleOptimizer, CheckpointState)> {
    let state_path = dir.join("state.json");
    let text = std::fs::read_to_string(&state_path).map_err(|e| io_err(&state_path, e))?;
    let state: CheckpointState = serde_json::from_str(&text).map_err(|e| io_err(&state_path, e))?;
    if &state.config != config {
        return Err(Error::Invalid {
            what: "resume",
            detail: format!(
                "{}: the checkpoint's model config differs from this run's",
                dir.display()
            ),
        });
    }
    let mut same = state.params.clone();
    same.epochs = params.epochs;
    if &same != params {
        return Err(Error::Invalid {
            what: "resume",
            detail: format!(
                "{}: the checkpoint's training parameters differ from this run's (only --epochs may change)",
                dir.display()
            ),
        });
    }
    let model = load_weights(config, &dir.join("model.bpk"), device)?;
    let optim_path = dir.join("optim.bpk");
    let optim = optim
        .load(&optim_path)
        .map_err(|e| io_err(&optim_path, e))?;
    Ok((model, optim, state))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{SyntheticParams, approaching_pair};
    use geotask_geometry::{AdmissibleSpace, ConstraintKind};
    use geotask_taskfn::{EncoderKind, TaskFunction};

    fn dev() -> Device {
        DeviceChoice::Ndarray.autodiff()
    }

    /// The share of `frames` whose top-1 instance is the frame's true pair (Acc, with the
    /// truth known; a frame without instances counts as wrong).
    fn top1_accuracy(
        f: &TaskFunction,
        frames: &[geotask_taskfn::FrameInput],
        truth: &[[u16; 2]],
    ) -> f64 {
        let correct = frames
            .iter()
            .zip(truth)
            .filter(|(frame, pair)| {
                let ranking = f.rank(frame).unwrap();
                ranking.instances.first().is_some_and(|i| i.pair == **pair)
            })
            .count();
        correct as f64 / frames.len().max(1) as f64
    }

    fn t1(v: &[f32]) -> Tensor<1> {
        Tensor::<1>::from_data(TensorData::new(v.to_vec(), [v.len()]), &dev()).require_grad()
    }

    #[test]
    fn score_rises_when_the_weighted_error_falls() {
        let norms = t1(&[0.5, 0.1]).detach();
        let next = t1(&[0.3, 0.1]).detach();
        // Weight on instance 0, whose error falls from 0.5 to 0.3: positive score.
        let g = t1(&[0.9, 0.1]);
        let r = score(
            weighted_error(g.clone(), norms.clone(), 10.0),
            weighted_error(g.clone(), next.clone(), 10.0),
        );
        let rv = r.clone().into_scalar::<f32>();
        assert!(rv > 0.0);
        // d r / d g_0 > 0: more weight on the falling error raises the score.
        let grads = r.backward();
        let dg = to_vec(g.grad(&grads).unwrap()).unwrap();
        assert!(dg[0] > 0.0 && dg[1].abs() < 1e-6);
        // Eq. 5.15 form: 2 / (1 + exp(beta (err_{t+1} - err_t))) - 1.
        let (e0, e1) = (10.0 * (0.9 * 0.5 + 0.01), 10.0 * (0.9 * 0.3 + 0.01));
        let eq = 2.0 / (1.0 + f64::exp(e1 - e0)) - 1.0;
        assert!((f64::from(rv) - eq).abs() < 1e-5);
    }

    #[test]
    fn the_selection_objective_prefers_a_falling_error() {
        let im = InMaxEnt::default();
        // Instance 0 falls steadily, instance 1 is constant, instance 2 rises.
        let norms: Vec<Vec<f64>> = (0..10)
            .map(|t| vec![1.0 - 0.05 * t as f64, 0.5, 0.2 + 0.05 * t as f64])
            .collect();
        let pick = |j: usize| -> Vec<Vec<f64>> {
            (0..10)
                .map(|_| (0..3).map(|k| if k == j { 1.0 } else { 0.0 }).collect())
                .collect()
        };
        let obj = |j| {
            selection_objective(&im, 20.0, &norms, &pick(j))
                .unwrap()
                .unwrap()
        };
        let (falling, constant, rising) = (obj(0), obj(1), obj(2));
        assert_eq!(falling.2, 9);
        assert!(falling.1 > 0.0 && constant.1 == 0.0 && rising.1 < 0.0);
        assert!(falling.0 > constant.0 && constant.0 > rising.0);
        // Frames without weights are skipped; none at all gives None.
        let mut partial = pick(0);
        partial[5].clear();
        assert_eq!(
            selection_objective(&im, 20.0, &norms, &partial)
                .unwrap()
                .unwrap()
                .2,
            7
        );
        assert!(
            selection_objective(&im, 20.0, &norms, &vec![vec![]; 10])
                .unwrap()
                .is_none()
        );
    }

    #[test]
    fn the_approaching_pair_out_earns_the_uniform_selection_on_a_demo() {
        let sp = SyntheticParams::default();
        let (demo, truth) = approaching_pair(&sp).unwrap();
        let kind = geotask_geometry::ConstraintKind::PointToPoint;
        let admissible = geotask_geometry::AdmissibleParams::default();
        let spaces: Vec<_> = demo
            .frames
            .iter()
            .map(|f| {
                geotask_geometry::AdmissibleSpace::build(
                    kind,
                    f.points.len(),
                    f.segments.len(),
                    &admissible,
                )
            })
            .collect();
        let truth_w: Vec<Vec<f64>> = spaces
            .iter()
            .zip(&truth)
            .map(|(s, pair)| {
                s.pairs()
                    .iter()
                    .map(|p| f64::from(u8::from(p == pair)))
                    .collect()
            })
            .collect();
        let uniform: Vec<Vec<f64>> = spaces
            .iter()
            .map(|s| vec![1.0 / s.len() as f64; s.len()])
            .collect();
        let beta20 = VgsIlParams {
            beta: 20.0,
            ..VgsIlParams::default()
        };
        let (t_thesis, t_matched) =
            demo_objectives(kind, &demo, &admissible, &beta20, &truth_w).unwrap();
        let (u_thesis, u_matched) =
            demo_objectives(kind, &demo, &admissible, &beta20, &uniform).unwrap();
        let (t_thesis, u_thesis) = (t_thesis.unwrap(), u_thesis.unwrap());
        let (t_matched, u_matched) = (t_matched.unwrap(), u_matched.unwrap());
        assert!(t_thesis.0 > u_thesis.0, "{t_thesis:?} vs {u_thesis:?}");
        assert!(t_matched.0 > u_matched.0, "{t_matched:?} vs {u_matched:?}");
        // Every transition counts for the thesis form; the matched form needs the pair matched.
        assert_eq!(t_thesis.2, demo.frames.len() - 1);
        assert!(t_matched.2 >= 1 && t_matched.2 < demo.frames.len());
    }

    #[test]
    fn the_log_error_prefers_the_pair_that_closes() {
        // Two fixed selections over the same motion: a pair that closes from 0.5 to 0.01 and
        // one that falls by the same amount from 1.0 to 0.51 (a static point beyond the goal).
        // The linear error scores them equally; the log error prefers the one that closes.
        let steps = 40;
        let series = |from: f64, to: f64| -> Vec<Vec<f64>> {
            (0..=steps)
                .map(|t| vec![from + (to - from) * t as f64 / steps as f64])
                .collect()
        };
        let (closing, beyond) = (series(0.5, 0.01), series(1.0, 0.51));
        let one = vec![vec![1.0]; steps + 1];
        let im = InMaxEnt::default();
        let objective = |norms: &[Vec<f64>], error: ErrorScale, beta: f64| {
            let e: Vec<Vec<f64>> = norms
                .iter()
                .map(|n| n.iter().map(|&x| error.apply(x, 0.005)).collect())
                .collect();
            selection_objective(&im, beta, &e, &one).unwrap().unwrap().0
        };
        let lin = (
            objective(&closing, ErrorScale::Linear, 20.0),
            objective(&beyond, ErrorScale::Linear, 20.0),
        );
        assert!((lin.0 - lin.1).abs() < 1e-9, "{lin:?}");
        let log = (
            objective(&closing, ErrorScale::Log, 20.0),
            objective(&beyond, ErrorScale::Log, 20.0),
        );
        assert!(log.0 > log.1 + 0.05, "{log:?}");
        assert_eq!("log".parse::<ErrorScale>().unwrap(), ErrorScale::Log);
        assert!("cubic".parse::<ErrorScale>().is_err());
        assert!(
            VgsIlParams {
                log_floor: 0.0,
                ..VgsIlParams::default()
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn the_keypoint_warm_up_scores_the_first_keypoints_only() {
        let params = geotask_geometry::AdmissibleParams::new(60, 64).unwrap();
        let pp = AdmissibleSpace::build(ConstraintKind::PointToPoint, 4, 0, &params);
        // Pairs of 4 keypoints: [0,1] [0,2] [0,3] [1,2] [1,3] [2,3]; the first 3 keypoints
        // admit the three pairs without keypoint 3.
        let admitted: Vec<bool> = (0..pp.len()).map(|j| warm_admits(&pp, j, 3)).collect();
        assert_eq!(admitted, [true, true, false, true, false, false]);
        assert!((0..pp.len()).all(|j| warm_admits(&pp, j, 4)));
        assert!(
            !warm_admits(&pp, pp.len(), 4),
            "an instance outside the space"
        );
        let pl = AdmissibleSpace::build(ConstraintKind::PointToLine, 3, 2, &params);
        assert_eq!(
            (0..pl.len()).filter(|&j| warm_admits(&pl, j, 1)).count(),
            2,
            "keypoint 0 with either segment"
        );
        let ll = AdmissibleSpace::build(ConstraintKind::LineToLine, 0, 3, &params);
        assert!((0..ll.len()).all(|j| warm_admits(&ll, j, 0)));
        // The cut keeps each admitted instance's fall with its own logit.
        let ids = [5, 3, 0, 2];
        let falls = [0.5, 0.3, 0.0, 0.2];
        let (kept, b) =
            warm_restrict(&pp, 3, &ids, &falls, t1(&[5.0, 3.0, 0.0, 2.0]), &dev()).unwrap();
        assert_eq!(kept.as_ref(), &[0.3, 0.0]);
        assert_eq!(to_vec(b).unwrap(), vec![3.0, 0.0]);
        assert!(warm_restrict(&pp, 2, &[5, 4], &[0.1, 0.2], t1(&[0.0, 1.0]), &dev()).is_none());
    }

    #[test]
    fn rsw_and_gcr_have_the_intended_gradients() {
        let b = t1(&[2.0, 0.0, -1.0]);
        let g = softmax(b.clone(), 0);
        let top = int_tensor(
            &top_indices(&to_vec(b.clone().detach()).unwrap(), 1),
            &dev(),
        );
        assert_eq!(top_indices(&[2.0, 0.0, -1.0], 1), vec![0]);
        let grads = rsw(g, top).backward();
        let db = to_vec(b.grad(&grads).unwrap()).unwrap();
        // Raising the top instance's b lowers RSW; raising any other raises it.
        assert!(db[0] < 0.0 && db[1] > 0.0 && db[2] > 0.0);

        let bt = t1(&[1.0, 0.5, 3.0]);
        let bn = t1(&[0.0, 0.5]);
        // Instance 0 of t corresponds to 1 of t+1; instance 1 to 0; instance 2 has no match.
        let ia = int_tensor(&[0, 1], &dev());
        let ib = int_tensor(&[1, 0], &dev());
        let grads = gcr(bt.clone(), bn.clone(), ia, ib).backward();
        let dt = to_vec(bt.grad(&grads).unwrap()).unwrap();
        let dn = to_vec(bn.grad(&grads).unwrap()).unwrap();
        // mean of (1 - 0.5)^2 and (0.5 - 0)^2: d/db_t0 = (1 - 0.5) = 0.5, d/db_t1 = 0.5.
        assert!((dt[0] - 0.5).abs() < 1e-6 && (dt[1] - 0.5).abs() < 1e-6);
        assert!(
            dt[2].abs() < 1e-9,
            "unmatched instances get no GCR gradient"
        );
        assert!((dn[1] + 0.5).abs() < 1e-6 && (dn[0] + 0.5).abs() < 1e-6);
    }

    #[test]
    fn the_tilt_keeps_the_optimum_and_its_gradient_does_not_vanish() {
        // 200 instances with uniform weights; instance 7 falls most.
        let n = 200;
        let mut falls = vec![0.0; n];
        falls[7] = 0.01;
        falls[3] = 0.005;
        let grad_of = |tilt: f64, logits: &[f32]| {
            let params = VgsIlParams {
                tilt,
                ..VgsIlParams::default()
            };
            let b = t1(logits);
            let (term, obj, _) = expected_term(&params, &falls, b.clone(), &dev()).unwrap();
            let loss = f64::from(term.clone().into_scalar::<f32>());
            let db = to_vec(b.grad(&term.backward()).unwrap()).unwrap();
            (loss, obj, db)
        };
        let uniform = vec![0.0f32; n];
        let (_, _, linear) = grad_of(0.0, &uniform);
        let (_, _, tilted) = grad_of(0.05, &uniform);
        // Both push the best instance up (negative gradient of the minimised term) ...
        assert!(linear[7] < 0.0 && tilted[7] < 0.0);
        // ... the tilted one several times more while the weights are spread (measured: 8x here).
        assert!(
            tilted[7] < 4.0 * linear[7],
            "{} vs {}",
            tilted[7],
            linear[7]
        );
        // The same optimum: all weight on the best instance earns the most under both, and the
        // surrogate equals the objective there (up to the e^-20 weight left on the others).
        let mut best = vec![0.0f32; n];
        best[7] = 20.0;
        let mut second = vec![0.0f32; n];
        second[3] = 20.0;
        for tilt in [0.0, 0.05] {
            let (l_best, obj_best, _) = grad_of(tilt, &best);
            let (l_second, _, _) = grad_of(tilt, &second);
            let (l_uniform, _, _) = grad_of(tilt, &uniform);
            assert!(l_best < l_second && l_best < l_uniform, "tilt {tilt}");
            assert!(
                (-l_best - obj_best).abs() < 1e-3,
                "tilt {tilt}: {l_best} vs {obj_best}"
            );
        }
    }

    fn small_config(dim: usize) -> TaskFnConfig {
        TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Sift, dim, 0)
            .with_hidden(16)
            .with_layers(2)
    }

    /// The tests' parameters: session 3's defaults (matched score, linear error, beta 1000,
    /// alpha_gcr 0.1), which the tests were written against.
    fn small_params(epochs: usize) -> VgsIlParams {
        VgsIlParams {
            learning_rate: 1e-2,
            epochs,
            patience: 0,
            seed: 5,
            beta: 1000.0,
            score: ScoreForm::Matched,
            error: ErrorScale::Linear,
            gcr_alpha: 0.1,
            correspondence: Correspondence::Matching,
            tilt: 0.0,
            ..VgsIlParams::default()
        }
    }

    fn tmp(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("geotask-trainers-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn options(out: PathBuf, resume: bool) -> RunOptions {
        RunOptions {
            out,
            resume,
            init: None,
            progress: false,
            device: DeviceChoice::Ndarray,
        }
    }

    /// The ranking of the demo's first frame by the model saved in `out`.
    fn first_frame_ranking(
        out: &std::path::Path,
        demo: &Demo,
    ) -> Vec<geotask_taskfn::RankedInstance> {
        TaskFunction::load(out, DeviceChoice::Ndarray)
            .unwrap()
            .rank(&demo.frames[0])
            .unwrap()
            .instances
    }

    #[test]
    fn vgsil_learns_the_approaching_pair() {
        // Every score form must find it, and the goal term must not lose it.
        for (form, goal_weight) in [
            (ScoreForm::Matched, 0.0),
            (ScoreForm::Thesis, 0.0),
            (ScoreForm::Matched, 1.0),
            (ScoreForm::Expected, 0.0),
            (ScoreForm::Tracked, 0.0),
            // Marker for the library defaults (tracked, log error, beta 100, alpha_gcr 1, tilt
            // 0.05, flow correspondences), and the to-goal form on them.
            (ScoreForm::Tracked, -1.0),
            (ScoreForm::ToGoal, -1.0),
        ] {
            let sp = SyntheticParams::default();
            let (demo, _) = approaching_pair(&sp).unwrap();
            let (held_out, truth) = approaching_pair(&SyntheticParams {
                motion_seed: 99,
                frames: 60,
                ..sp.clone()
            })
            .unwrap();
            let out = tmp(&format!("learn-{form:?}-{goal_weight}"));
            let params = if goal_weight < 0.0 {
                VgsIlParams {
                    score: form,
                    learning_rate: 1e-2,
                    epochs: 12,
                    patience: 0,
                    seed: 5,
                    ..VgsIlParams::default()
                }
            } else {
                VgsIlParams {
                    score: form,
                    goal_weight,
                    ..small_params(12)
                }
            };
            let report = train(
                &[demo],
                small_config(sp.dim),
                &params,
                &options(out.clone(), false),
            )
            .unwrap();
            assert_eq!(report.epochs, 12);
            assert!(out.join("curves.csv").exists());
            #[cfg(feature = "io")]
            assert!(out.join("curves.png").exists());
            let f = TaskFunction::load(&out, DeviceChoice::Ndarray).unwrap();
            let acc = top1_accuracy(&f, &held_out.frames, &truth);
            assert!(
                acc >= 0.95,
                "{form:?}, goal {goal_weight}: held-out top-1 accuracy {acc}; history {:?}",
                report.history
            );
            std::fs::remove_dir_all(&out).unwrap();
        }
    }

    #[test]
    fn the_oracle_learns_the_truth_and_refuses_demos_without_it() {
        let sp = SyntheticParams::default();
        let (mut demo, truth) = approaching_pair(&sp).unwrap();
        let config = small_config(sp.dim);
        let params = VgsIlParams {
            score: ScoreForm::Oracle,
            ..small_params(6)
        };
        let out = tmp("oracle");
        let refused = train(
            &[demo.clone()],
            config.clone(),
            &params,
            &options(out.clone(), false),
        );
        assert!(
            matches!(&refused, Err(Error::Invalid { detail, .. }) if detail.contains("ground truth")),
            "{refused:?}"
        );
        let admissible =
            geotask_geometry::AdmissibleParams::new(config.max_keypoints, config.max_segments)
                .unwrap();
        demo.truth = demo
            .frames
            .iter()
            .zip(&truth)
            .map(|(f, pair)| {
                let space = AdmissibleSpace::build(
                    ConstraintKind::PointToPoint,
                    f.points.len(),
                    0,
                    &admissible,
                );
                space
                    .pairs()
                    .iter()
                    .position(|p| p == pair)
                    .into_iter()
                    .collect()
            })
            .collect();
        assert!(demo.truth.iter().all(|t| t.len() == 1));
        train(
            &[demo.clone()],
            config,
            &params,
            &options(out.clone(), false),
        )
        .unwrap();
        let f = TaskFunction::load(&out, DeviceChoice::Ndarray).unwrap();
        let acc = top1_accuracy(&f, &demo.frames, &truth);
        assert!(acc >= 0.95, "oracle top-1 accuracy on its own demo {acc}");
        // Ground truth of the wrong length is refused.
        demo.truth.pop();
        assert!(matches!(demo.validate(), Err(Error::Invalid { .. })));
        std::fs::remove_dir_all(&out).unwrap();
    }

    #[test]
    fn windows_cover_the_demo_with_bounded_gaps() {
        let (demo, _) =
            crate::synthetic::approaching_pair(&crate::synthetic::SyntheticParams::default())
                .unwrap();
        let config = small_config(demo.frames[0].rows.dim);
        let data = prepare_demos(&config, &VgsIlParams::default(), &[demo], &dev()).unwrap();
        let n = data[0].frames.len() - 1;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // span 1: consecutive frames, every transition exactly once.
        let w = windows(&data, 4, 1, &mut rng);
        let mut seen = vec![0usize; n];
        for (_, frames) in &w {
            assert!(frames.len() >= 2 && frames.len() <= 5);
            for pair in frames.windows(2) {
                assert_eq!(pair[1], pair[0] + 1);
                seen[pair[0]] += 1;
            }
        }
        assert!(seen.iter().all(|&c| c == 1), "{seen:?}");
        // span 7: increasing frames, gaps in [1, 7], at least n transitions, some gap > 1.
        let w = windows(&data, 4, 7, &mut rng);
        let mut total = 0;
        let mut long = 0;
        for (_, frames) in &w {
            for pair in frames.windows(2) {
                let gap = pair[1] - pair[0];
                assert!((1..=7).contains(&gap) && pair[1] <= n);
                long += usize::from(gap > 1);
                total += 1;
            }
        }
        assert!(
            total >= n && long > 0,
            "{total} transitions, {long} longer than 1"
        );
    }

    #[test]
    fn a_warm_up_over_every_keypoint_changes_nothing_and_a_smaller_one_does() {
        // What the session-6 default relies on: at `max_keypoints <= warmup_keypoints` (the
        // 40-keypoint protocol) the warm-up is bit-for-bit a no-op; below it, it is active.
        let sp = SyntheticParams {
            frames: 12,
            ..SyntheticParams::default()
        };
        let (demo, _) = approaching_pair(&sp).unwrap();
        let tracked = |warmup_keypoints: usize, warmup_epochs: usize| VgsIlParams {
            score: ScoreForm::Tracked,
            error: ErrorScale::Log,
            beta: 100.0,
            tilt: 0.05,
            warmup_keypoints,
            warmup_epochs,
            ..small_params(2)
        };
        let first_b = |name: &str, params: &VgsIlParams| {
            let out = tmp(name);
            train(
                std::slice::from_ref(&demo),
                small_config(sp.dim),
                params,
                &options(out.clone(), false),
            )
            .unwrap();
            let bits: Vec<u32> = first_frame_ranking(&out, &demo)
                .iter()
                .map(|i| i.b.to_bits())
                .collect();
            std::fs::remove_dir_all(&out).unwrap();
            bits
        };
        let off = first_b("warm-off", &tracked(0, 0));
        assert_eq!(off, first_b("warm-all", &tracked(sp.points, 2)));
        assert_ne!(off, first_b("warm-three", &tracked(3, 2)));
    }

    #[test]
    fn init_starts_from_the_given_weights() {
        let sp = SyntheticParams {
            frames: 12,
            ..SyntheticParams::default()
        };
        let (demo, _) = approaching_pair(&sp).unwrap();
        let a = tmp("init-a");
        let b = tmp("init-b");
        let c = tmp("init-c");
        train(
            std::slice::from_ref(&demo),
            small_config(sp.dim),
            &small_params(2),
            &options(a.clone(), false),
        )
        .unwrap();
        // A vanishing learning rate keeps the start: the run from `a` ends where `a` did, a
        // run from the seed does not.
        let still = VgsIlParams {
            learning_rate: 1e-12,
            ..small_params(1)
        };
        let from = |out: &PathBuf, init: Option<PathBuf>| {
            train(
                std::slice::from_ref(&demo),
                small_config(sp.dim),
                &still,
                &RunOptions {
                    init,
                    ..options(out.clone(), false)
                },
            )
            .unwrap();
            first_frame_ranking(out, &demo)
        };
        let ra = first_frame_ranking(&a, &demo);
        let rb = from(&b, Some(a.clone()));
        let rc = from(&c, None);
        let gap = |r: &[geotask_taskfn::RankedInstance]| {
            ra.iter()
                .zip(r)
                .map(|(x, y)| (x.b - y.b).abs())
                .fold(0.0f32, f32::max)
        };
        assert!(gap(&rb) < 1e-4, "{}", gap(&rb));
        assert!(gap(&rc) > 1e-3, "{}", gap(&rc));
        for d in [a, b, c] {
            std::fs::remove_dir_all(&d).unwrap();
        }
    }

    #[test]
    fn resumed_run_equals_uninterrupted_run() {
        let sp = SyntheticParams {
            frames: 12,
            ..SyntheticParams::default()
        };
        let (demo, _) = approaching_pair(&sp).unwrap();
        let a = tmp("resume-a");
        let b = tmp("resume-b");
        train(
            std::slice::from_ref(&demo),
            small_config(sp.dim),
            &small_params(3),
            &options(a.clone(), false),
        )
        .unwrap();
        train(
            std::slice::from_ref(&demo),
            small_config(sp.dim),
            &small_params(1),
            &options(b.clone(), false),
        )
        .unwrap();
        let r = train(
            std::slice::from_ref(&demo),
            small_config(sp.dim),
            &small_params(3),
            &options(b.clone(), true),
        )
        .unwrap();
        assert_eq!(r.resumed_after, Some(1));
        assert_eq!(r.epochs, 3);
        let fa = TaskFunction::load(&a, DeviceChoice::Ndarray).unwrap();
        let fb = TaskFunction::load(&b, DeviceChoice::Ndarray).unwrap();
        let ra = fa.rank(&demo.frames[0]).unwrap();
        let rb = fb.rank(&demo.frames[0]).unwrap();
        for (x, y) in ra.instances.iter().zip(&rb.instances) {
            assert_eq!(x.b.to_bits(), y.b.to_bits());
        }
        // Changing a training parameter on resume is refused.
        let mut other = small_params(4);
        other.beta = 3.0;
        assert!(
            train(
                std::slice::from_ref(&demo),
                small_config(sp.dim),
                &other,
                &options(b.clone(), true)
            )
            .is_err()
        );
        std::fs::remove_dir_all(&a).unwrap();
        std::fs::remove_dir_all(&b).unwrap();
    }

    #[test]
    fn non_finite_loss_stops_and_names_the_step() {
        let sp = SyntheticParams {
            frames: 6,
            ..SyntheticParams::default()
        };
        let (demo, _) = approaching_pair(&sp).unwrap();
        let out = tmp("nan");
        train(
            std::slice::from_ref(&demo),
            small_config(sp.dim),
            &small_params(1),
            &options(out.clone(), false),
        )
        .unwrap();
        // An absurd error scale overflows the thesis form's weighted errors to inf - inf.
        let mut params = small_params(2);
        params.beta = 1e39;
        params.score = ScoreForm::Thesis;
        let err = train(
            std::slice::from_ref(&demo),
            small_config(sp.dim),
            &params,
            &options(out.clone(), false),
        )
        .unwrap_err();
        assert!(
            matches!(
                err,
                Error::NonFiniteLoss {
                    epoch: 0,
                    step: 0,
                    ..
                }
            ),
            "{err}"
        );
        // The last good checkpoint is still there.
        assert!(
            latest_checkpoint(&out)
                .unwrap()
                .unwrap()
                .join("model.bpk")
                .exists()
        );
        // Descriptor rows that overflow the encoder's codes stop the step the same way.
        let mut huge = demo.clone();
        for frame in &mut huge.frames {
            for v in &mut frame.rows.values {
                *v = 3e38;
            }
        }
        let err = train(
            std::slice::from_ref(&huge),
            small_config(sp.dim),
            &small_params(1),
            &options(out.clone(), false),
        )
        .unwrap_err();
        assert!(
            matches!(
                err,
                Error::NonFiniteLoss {
                    epoch: 0,
                    step: 0,
                    ..
                }
            ),
            "{err}"
        );
        std::fs::remove_dir_all(&out).unwrap();
    }

    #[test]
    fn params_are_validated() {
        let mut p = VgsIlParams::default();
        assert!(p.validate().is_ok());
        p.beta = f64::NAN;
        assert!(p.validate().is_err());
        let p = VgsIlParams {
            batch: 0,
            ..VgsIlParams::default()
        };
        assert!(p.validate().is_err());
    }
}
