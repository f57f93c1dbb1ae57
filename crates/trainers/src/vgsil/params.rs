//! VGS-IL's parameters (thesis 5.4.4-5.4.5): the score form, the compared error, and
//! [`VgsIlParams`] with its defaults (the one home of the training defaults) and validation.

use crate::data::Correspondence;
use crate::error::{Error, Result};
use crate::inmaxent::{InMaxEnt, PartitionEstimator};

/// How a transition's score compares the two frames' errors.
///
/// `Thesis` is eq. 5.15-5.17 with its sign corrected (docs/DECISIONS.md): each frame's softmax-weighted error over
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
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ScoreForm {
    /// Each frame's own weighted error (eq. 5.17).
    #[cfg_attr(feature = "clap", value(name = "thesis"))]
    Thesis,
    /// The error change of corresponding instances.
    #[cfg_attr(feature = "clap", value(name = "matched"))]
    Matched,
    /// The *expected* objective of one selected constraint: each corresponding instance `k`
    /// earns its own `L_k = r_k - log Z(r_k)`, `r_k = tanh(beta/2 (E_k(t) - E_k'(t+1)))`,
    /// and the transition earns `sum_k g~_k L_k` (`g~` as for `Matched`). Linear in the
    /// weights, so a mixture never earns more than its best member: the optimum is one
    /// constraint, not a hedge over many whose mean error falls more smoothly than any one's.
    #[cfg_attr(feature = "clap", value(name = "expected"))]
    Expected,
    /// [`ScoreForm::Expected`] with each instance of frame `t` followed into frame `t + 1` by
    /// optical flow (the features' KLT tracks, `FrameMatches::flow_points`) instead of by
    /// matching detections: every instance whose points were tracked gets a score, whether
    /// or not its keypoints are detected again, so a small part that descriptor matching
    /// loses (the corners of a peg, a hole's corners near the goal) still counts. Weights
    /// `g = softmax(b_t)` over the tracked instances. The default (with the log error and
    /// `alpha_gcr = 1`: the only setting measured to select the task's pair on the
    /// simulator's demos at all; docs/LEARNING.md, "Defaults and why").
    #[cfg_attr(feature = "clap", value(name = "tracked"))]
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
    #[cfg_attr(feature = "clap", value(name = "to-goal"))]
    ToGoal,
    /// [`ScoreForm::ToGoal`] over several spans: each instance's mean fall per frame averaged
    /// over the horizons an eighth, a quarter, a half and all of the way to the last frame
    /// ([`crate::data::horizon_falls`]), all carried by chained flow. The task's error falls
    /// over every horizon; a pair whose carried points meet only at the goal (two points of
    /// the peg stopped at the hole's rim) or that merely shares the hand's motion for a while
    /// earns over some horizons only.
    #[cfg_attr(feature = "clap", value(name = "horizons"))]
    Horizons,
    /// A diagnostic, not a learning method: each frame's weights supervised by the
    /// simulator's ground truth (`Demo::truth`), the loss `-ln sum_{j correct} g_j` in place
    /// of the score (RSW and GCR as for the others). What the network can learn from a demo's
    /// appearance when told the answer: an upper bound for the temporal-order forms on the
    /// same demo, architecture and features (docs/LEARNING.md). Refuses demos without ground
    /// truth.
    #[cfg_attr(feature = "clap", value(name = "oracle"))]
    Oracle,
}

/// How the expected forms (`Expected`, `Tracked`, `ToGoal`) train the weights on a
/// transition's per-instance objectives `L_k`.
///
/// `Expectation` maximises the network's own expected objective `sum_k g_k L_k` (or its
/// tilted surrogate `tau ln sum_k g_k exp(L_k / tau)`), whose gradient `-(w_k - g_k)` has `w`
/// proportional to `g exp(L / tau)`: the network's current weights are the target's prior, so
/// whichever appearance its first steps favour keeps winning (measured chaotic over seeds:
/// docs/LEARNING.md, "The fit of the expected forms"). `Posterior` drops that prior: each frame's target is
/// the objective's own tilted posterior `w = softmax(L / tau)` over the scored instances, a
/// constant, and the weights are fitted to it by cross-entropy `-sum_k w_k ln g_k` — the
/// network learns which appearance earns the objective across the demo's frames instead of
/// reinforcing its own guess. Both have the same optimum when one instance out-earns the rest
/// in every frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ExpectedFit {
    /// Maximise the network's expected (tilted) objective (thesis 5.4.4's reading).
    #[cfg_attr(feature = "clap", value(name = "expectation"))]
    #[default]
    Expectation,
    /// Cross-entropy to each frame's tilted posterior of the objective (needs `tilt > 0`).
    #[cfg_attr(feature = "clap", value(name = "posterior"))]
    Posterior,
    /// Multiple-instance fit: each frame's `fit_top` highest-earning instances form a set
    /// the weights must cover, `-ln sum_{k in set} g_k` (the oracle's loss with the
    /// objective's set in place of the truth's). A frame's set need not be all correct, only
    /// hold a correct instance: the network concentrates on what its frames' sets share.
    #[cfg_attr(feature = "clap", value(name = "top-set"))]
    TopSet,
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
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ErrorScale {
    /// `||E_j||` (thesis).
    #[cfg_attr(feature = "clap", value(name = "linear"))]
    Linear,
    /// `ln(||E_j|| + floor)` (default).
    #[cfg_attr(feature = "clap", value(name = "log"))]
    #[default]
    Log,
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

/// VGS-IL hyper-parameters. Defaults (docs/LEARNING.md, "Defaults and why"): the
/// tracked score on the log error with `beta = 100` (a 1.5% fall of a constraint's error moves
/// its score by ~0.6), `alpha_gcr = 1`, the log-sum-exp tilt 0.05, flow correspondences;
/// a keypoint warm-up of 40 keypoints for 10 epochs;
/// `lambda = 0.1` (thesis), `sigma0 = 0.55` (thesis), Monte Carlo with 64 samples, Adam with
/// learning rate 3e-3, batches of 4 transitions, per-parameter gradient-norm clipping at
/// 1.0, 20 epochs without early stopping (the seventh run's protocol, docs/LEARNING.md), a
/// checkpoint every epoch. These are the one home of the training defaults: the command line
/// and the presets of [`crate::run`] start from them.
///
/// Every field is required in a file; what a field's absence meant in the run files written
/// before `run.json` is the migration of [`crate::run`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VgsIlParams {
    /// Error scale `beta` of the score.
    pub beta: f64,
    /// How a transition's score compares the two frames (default tracked).
    pub score: ScoreForm,
    /// Which error the score compares (default log; linear is the thesis's).
    pub error: ErrorScale,
    /// Floor added to a norm before the log of [`ErrorScale::Log`] (normalised units).
    pub log_floor: f64,
    /// RSW weight `lambda`.
    pub rsw_lambda: f64,
    /// Weight `gamma` of the goal term (0: off, the thesis's loss): every step also adds
    /// `gamma * sum_j g_j ||E_j|| / mean_j ||E_j||` on one frame drawn from the last
    /// `goal_share` of a demo, where the demonstrator has reached the goal — a visual-servoing
    /// task's constraints are the ones whose error is zero there. See docs/LEARNING.md.
    pub goal_weight: f64,
    /// Share of a demo's last frames that count as "at the goal" (default 0.05).
    pub goal_share: f64,
    /// GCR weight.
    pub gcr_alpha: f64,
    /// Training-time augmentation of the deep encoder's patches: each step maps all of its
    /// frames' patches by one element of the square's dihedral group (rotations by 90
    /// degrees, mirrors), drawn per step from the seed, so the network learns a task part's
    /// appearance in every orientation (default off; docs/LEARNING.md).
    pub augment: bool,
    /// Temperature `tau` of the log-sum-exp surrogate of the expected forms (`Expected`,
    /// `Tracked`, `ToGoal`): 0 maximises `sum_j g_j L_j` itself; `tau > 0` maximises `tau ln
    /// sum_j g_j exp(L_j / tau)`, whose optimum is the same single constraint but whose
    /// gradient does not vanish while the weights are spread. Default 0.05 (the insertion demo's
    /// Acc 3-10% -> 55-61%; docs/LEARNING.md, "Defaults and why").
    pub tilt: f64,
    /// How the expected forms fit the weights (default expectation). A run file without the
    /// field was trained before it existed, with the expectation.
    #[serde(default)]
    pub fit: ExpectedFit,
    /// The set size of [`ExpectedFit::TopSet`] (default 5).
    #[serde(default = "five")]
    pub fit_top: usize,
    /// Keypoint warm-up of the expected forms (`Expected`, `Tracked`, `ToGoal`): in the first
    /// `warmup_epochs` epochs only the instances among each frame's first `warmup_keypoints`
    /// keypoints (the spread selection lists them best of every grid cell first, so these are
    /// exactly the candidates of `max_keypoints = warmup_keypoints`) are scored; then all.
    /// Default 40 keypoints for 10 epochs (insertion at 60 keypoints, human-video Acc 0% ->
    /// 41-45%; docs/LEARNING.md, "Defaults and why"); a no-op at `max_keypoints <= 40`.
    pub warmup_keypoints: usize,
    /// Epochs of the keypoint warm-up (0: off).
    pub warmup_epochs: usize,
    /// Share of each demo's frames, counted back from its end, whose transitions are trained
    /// on (default 1: all).
    pub tail_share: f64,
    /// Share of each demo's frames, counted from its start, whose transitions are trained on
    /// (default 1: all). With `tail_share` both bound the window. A run file without the field
    /// was trained on every frame.
    #[serde(default = "one")]
    pub head_share: f64,
    /// How consecutive frames' features correspond (GCR, the matched and expected scores).
    /// Default flow.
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

/// The serde default of [`VgsIlParams::fit_top`].
fn five() -> usize {
    5
}

/// The serde default of [`VgsIlParams::head_share`].
fn one() -> f64 {
    1.0
}

impl Default for VgsIlParams {
    fn default() -> Self {
        Self {
            beta: 100.0,
            score: ScoreForm::Tracked,
            error: ErrorScale::Log,
            log_floor: 0.005,
            rsw_lambda: 0.1,
            goal_weight: 0.0,
            goal_share: 0.05,
            gcr_alpha: 1.0,
            augment: false,
            tail_share: 1.0,
            head_share: 1.0,
            tilt: 0.05,
            fit: ExpectedFit::Expectation,
            fit_top: 5,
            warmup_keypoints: 40,
            warmup_epochs: 10,
            correspondence: Correspondence::Flow,
            inmaxent: InMaxEnt::default(),
            estimator: PartitionEstimator::MonteCarlo { samples: 64 },
            learning_rate: 3e-3,
            batch: 4,
            span: 1,
            grad_clip_norm: 1.0,
            epochs: 20,
            patience: 0,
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
        if self.fit == ExpectedFit::Posterior {
            check(
                "tilt",
                self.tilt,
                self.tilt > 0.0,
                "> 0 with the posterior fit",
            )?;
        }
        check(
            "tail_share",
            self.tail_share,
            self.tail_share > 0.0 && self.tail_share <= 1.0,
            "(0, 1]",
        )?;
        check(
            "head_share",
            self.head_share,
            self.head_share > 0.0 && self.head_share <= 1.0,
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
        check("fit_top", self.fit_top as f64, self.fit_top >= 1, ">= 1")?;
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
