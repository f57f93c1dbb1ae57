//! The objective diagnostics: what VGS-IL's objective pays a *given* selection on a demo
//! (thesis 5.4.4 with the closed-form partition function, Appendix B.1), to tell whether a
//! demo can teach a selection at all. No training here.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::VgsIlParams;
use crate::data::{Demo, corresponding_instances};
use crate::error::{Error, Result};
use crate::inmaxent::{InMaxEnt, PartitionEstimator};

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
