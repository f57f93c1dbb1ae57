//! One transition's score term, one function per [`ScoreForm`] (thesis 5.4.4 and the forms
//! of docs/LEARNING.md): the tensor that the step minimises, with the objective and score
//! values the epoch reports. Precondition: the [`Transition`]'s frames come from the same
//! prepared demo, `t < t_next`.

use std::borrow::Cow;

use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Int, Tensor};
use geotask_taskfn::burn;
use rand_chacha::ChaCha8Rng;

use super::prepare::Prepared;
use super::terms::{expected_term, float_tensor, log_sum_exp, matched_score, score, warm_restrict};
use super::{ScoreForm, VgsIlParams};
use crate::error::{Error, Result};

/// One scored transition `t -> t_next` of a step's window.
pub(super) struct Transition<'a> {
    /// The prepared demo.
    pub(super) demo: &'a Prepared,
    /// The earlier frame.
    pub(super) t: usize,
    /// The later frame.
    pub(super) t_next: usize,
    /// Frame `t`'s logits `b`.
    pub(super) b_t: &'a Tensor<1>,
    /// Frame `t_next`'s logits.
    pub(super) b_next: &'a Tensor<1>,
    /// The frames' weighted errors (the thesis form only).
    pub(super) err_t: Option<&'a Tensor<1>>,
    /// See `err_t`.
    pub(super) err_next: Option<&'a Tensor<1>>,
    /// Corresponding instances `(ia in t, ib in t_next)` (consecutive frames only).
    pub(super) corr: Option<&'a (Tensor<1, Int>, Tensor<1, Int>)>,
    /// The epoch (for the keypoint warm-up).
    pub(super) epoch: usize,
}

/// A transition's score term.
pub(super) struct ScoreTerm {
    /// The minimised term.
    pub(super) term: Tensor<1>,
    /// The InMaxEnt objective it reports.
    pub(super) objective: f64,
    /// The score `r` it reports.
    pub(super) score: f64,
}

impl ScoreTerm {
    /// No score for this transition (no instances to score).
    fn none(device: &Device) -> Self {
        Self {
            term: Tensor::<1>::zeros([1], device),
            objective: 0.0,
            score: 0.0,
        }
    }
}

/// The transition's term under `params.score`. Any error is a non-finite score or objective
/// (the caller names the step).
pub(super) fn score_term(
    params: &VgsIlParams,
    tr: &Transition<'_>,
    mc_rng: &mut ChaCha8Rng,
    device: &Device,
) -> Result<ScoreTerm> {
    match params.score {
        ScoreForm::Expected => expected_form_term(params, tr, expected(tr), device),
        ScoreForm::Tracked => expected_form_term(params, tr, tracked(tr), device),
        ScoreForm::ToGoal | ScoreForm::Horizons => {
            expected_form_term(params, tr, to_goal(tr), device)
        }
        ScoreForm::Oracle => Ok(oracle(tr, device)),
        ScoreForm::Thesis => inmaxent_term(params, thesis(tr, device), mc_rng),
        ScoreForm::Matched => inmaxent_term(params, matched(params, tr, device), mc_rng),
    }
}

/// Instance falls and their logits: what an expected form scores.
type Scored<'a> = Option<(Cow<'a, [f64]>, Tensor<1>)>;

/// [`ScoreForm::Expected`]: each corresponding instance's fall, logits the mean of the two
/// frames'.
fn expected<'a>(tr: &Transition<'a>) -> Scored<'a> {
    let p = tr.demo;
    tr.corr.map(|(ia, ib)| {
        (
            p.pairs[tr.t]
                .iter()
                .map(|&(i, j)| p.errors[tr.t][i] - p.errors[tr.t_next][j])
                .collect(),
            (tr.b_t.clone().select(0, ia.clone()) + tr.b_next.clone().select(0, ib.clone())) * 0.5,
        )
    })
}

/// [`ScoreForm::Tracked`]: each instance carried by flow into the next frame (consecutive
/// frames only).
fn tracked<'a>(tr: &Transition<'a>) -> Scored<'a> {
    let p = tr.demo;
    if tr.t_next != tr.t + 1 {
        return None;
    }
    p.flowed[tr.t].as_ref().map(|(f, idx)| {
        (
            f.iter().map(|&(j, e)| p.errors[tr.t][j] - e).collect(),
            tr.b_t.clone().select(0, idx.clone()),
        )
    })
}

/// [`ScoreForm::ToGoal`]: every instance's mean fall per frame to the demo's last frame.
fn to_goal<'a>(tr: &Transition<'a>) -> Scored<'a> {
    tr.demo.to_goal[tr.t]
        .as_ref()
        .map(|f| (Cow::Borrowed(f.as_slice()), tr.b_t.clone()))
}

/// The expected forms' term, the keypoint warm-up applied in its epochs: only the instances
/// of the frame's first `warmup_keypoints` keypoints are scored.
fn expected_form_term(
    params: &VgsIlParams,
    tr: &Transition<'_>,
    scored: Scored<'_>,
    device: &Device,
) -> Result<ScoreTerm> {
    let p = tr.demo;
    let scored = match scored {
        Some((falls, b)) if tr.epoch < params.warmup_epochs => {
            let ids: Vec<usize> = match params.score {
                ScoreForm::Tracked => p.flowed[tr.t]
                    .as_ref()
                    .map(|(f, _)| f.iter().map(|x| x.0).collect())
                    .unwrap_or_default(),
                ScoreForm::Expected => p.pairs[tr.t].iter().map(|x| x.0).collect(),
                _ => (0..falls.len()).collect(),
            };
            warm_restrict(
                &p.frames[tr.t].space,
                params.warmup_keypoints,
                &ids,
                &falls,
                b,
                device,
            )
        }
        other => other,
    };
    match scored {
        Some((falls, b)) => {
            let (term, objective, score) = expected_term(params, &falls, b, device)?;
            Ok(ScoreTerm {
                term,
                objective,
                score,
            })
        }
        None => Ok(ScoreTerm::none(device)),
    }
}

/// [`ScoreForm::Oracle`]: `-ln sum_{j correct} g_j`, as a log-sum-exp of log-softmax rows.
fn oracle(tr: &Transition<'_>, device: &Device) -> ScoreTerm {
    match &tr.demo.truth[tr.t] {
        Some(idx) => {
            let ln_share = log_sum_exp(log_softmax(tr.b_t.clone(), 0).select(0, idx.clone()));
            let v = f64::from(ln_share.clone().into_scalar::<f32>());
            ScoreTerm {
                term: ln_share.neg(),
                objective: v,
                score: v.exp(),
            }
        }
        None => ScoreTerm::none(device),
    }
}

/// [`ScoreForm::Thesis`]: the score of the two frames' own weighted errors (eq. 5.17).
fn thesis(tr: &Transition<'_>, device: &Device) -> Tensor<1> {
    match (tr.err_t, tr.err_next) {
        (Some(a), Some(b)) => score(a.clone(), b.clone()),
        _ => Tensor::<1>::zeros([1], device),
    }
}

/// [`ScoreForm::Matched`]: the error change of corresponding instances (no correspondence:
/// no score).
fn matched(params: &VgsIlParams, tr: &Transition<'_>, device: &Device) -> Tensor<1> {
    let p = tr.demo;
    match tr.corr {
        Some((ia, ib)) => matched_score(
            tr.b_t.clone(),
            tr.b_next.clone(),
            float_tensor(&p.errors[tr.t], device),
            float_tensor(&p.errors[tr.t_next], device),
            ia.clone(),
            ib.clone(),
            params.beta,
        ),
        None => Tensor::<1>::zeros([1], device),
    }
}

/// The InMaxEnt term of a score tensor `r`: the surrogate `-(dL/dr) r`, so the network's
/// gradient is exactly `-dL/dtheta` (`Z_t` by `params.estimator`, drawing from `mc_rng`).
fn inmaxent_term(params: &VgsIlParams, r: Tensor<1>, mc_rng: &mut ChaCha8Rng) -> Result<ScoreTerm> {
    let r_val = f64::from(r.clone().into_scalar::<f32>());
    if !r_val.is_finite() {
        return Err(Error::NonFinite { what: "score" });
    }
    let obj = params
        .inmaxent
        .evaluate(r_val.clamp(-1.0, 1.0), params.estimator, mc_rng)?;
    Ok(ScoreTerm {
        term: r * (-obj.grad),
        objective: obj.value,
        score: r_val,
    })
}
