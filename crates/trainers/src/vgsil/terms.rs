//! The loss terms of VGS-IL as tensors (thesis 5.4.4-5.4.5): the score of two weighted
//! errors, the matched-instance score, RSW, GCR, the expected objective's term with its
//! log-sum-exp tilt, and the keypoint warm-up's cut. Preconditions: index tensors address
//! the given logits (`ia`, `ib`, `top` in range).

use std::borrow::Cow;

use burn::tensor::activation::{log_softmax, softmax};
use burn::tensor::{Device, Int, Tensor, TensorData};
use geotask_taskfn::{burn, to_vec};

use super::{ExpectedFit, VgsIlParams};
use crate::error::{Error, Result};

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

pub(super) fn int_tensor(v: &[usize], device: &Device) -> Tensor<1, Int> {
    let data: Vec<i64> = v.iter().map(|&x| x as i64).collect();
    Tensor::<1, Int>::from_data(TensorData::new(data, [v.len()]), device)
}

pub(super) fn float_tensor(v: &[f64], device: &Device) -> Tensor<1> {
    let data: Vec<f32> = v.iter().map(|&x| x as f32).collect();
    Tensor::<1>::from_data(TensorData::new(data, [v.len()]), device)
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
pub(super) fn expected_term(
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
    // `L / tau`: the posterior's and the tilted surrogate's exponent (unused at tilt 0).
    let scaled = || {
        let v: Vec<f64> = objs.iter().map(|o| o / params.tilt).collect();
        float_tensor(&v, device)
    };
    let term = match params.fit {
        // The objective's own tilted posterior, a constant target.
        ExpectedFit::Posterior => {
            let w = log_softmax(scaled(), 0).exp().detach();
            (log_softmax(b, 0) * w).sum().neg()
        }
        // The frame's highest-earning instances as the set to cover.
        ExpectedFit::TopSet => {
            let objs32: Vec<f32> = objs.iter().map(|&o| o as f32).collect();
            let set = top_indices(&objs32, params.fit_top);
            log_sum_exp(log_softmax(b, 0).select(0, int_tensor(&set, device))).neg()
        }
        ExpectedFit::Expectation if params.tilt > 0.0 => {
            log_sum_exp(log_softmax(b, 0) + scaled()).neg() * params.tilt
        }
        ExpectedFit::Expectation => (g * float_tensor(&objs, device)).sum().neg(),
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
pub(super) fn warm_restrict<'a>(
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

/// `ln sum_i exp(a_i)` of a `[n]` tensor as `[1]`, shifted by its (detached) maximum.
pub(super) fn log_sum_exp(a: Tensor<1>) -> Tensor<1> {
    let m = a.clone().max().detach();
    (a - m.clone()).exp().sum().log() + m
}
