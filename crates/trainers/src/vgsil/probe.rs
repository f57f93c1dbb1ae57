//! The probe (`train --probe`): a diagnostic, never trained on. Given the simulator's ground
//! truth of a demo's frames, it logs per epoch what the tracked objective (thesis 5.4.4 with
//! the tracked form, docs/LEARNING.md) pays the correct instances and the current top-1, and
//! how the weights treat them. Precondition: `ids`, `falls` and `b` describe the same
//! tracked instances of one frame.

use super::VgsIlParams;
use crate::error::Result;

/// One tracked transition against ground truth.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct ProbeTransition {
    /// Mean objective `L` of the tracked correct instances.
    pub(super) l_truth: f64,
    /// `L` of the tracked top-1 by `b`.
    pub(super) l_top1: f64,
    /// The correct instances' softmax weight `g`.
    pub(super) truth_g: f64,
    /// Their tilted posterior weight `w` (`g exp(L / tau)`, normalised).
    pub(super) truth_w: f64,
    /// 1 if the top-1 is correct.
    pub(super) top1_is_truth: f64,
    /// 1 if a correct instance earns the most.
    pub(super) truth_is_best: f64,
    /// The correct instances' tilted weight under uniform `g`.
    pub(super) uniform_w: f64,
    /// Their share of the tracked instances.
    pub(super) truth_share: f64,
    /// Tracked instances scored.
    pub(super) scored: f64,
    /// The top-1's error norm.
    pub(super) norm_top1: f64,
    /// The correct instances' mean error norm.
    pub(super) norm_truth: f64,
    /// The top-1's detected correspondence, if it has one.
    pub(super) top1: Corresponded,
    /// The correct instances' detected correspondences (means over those that have one).
    pub(super) truth: Corresponded,
}

/// Instances with a detected correspondence as well as a track: both objectives.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Corresponded {
    /// 1 if any instance has one (0: the others are 0).
    pub(super) present: f64,
    /// Their mean objective when tracked.
    pub(super) tracked_l: f64,
    /// Their mean objective when followed by the detected correspondence.
    pub(super) detected_l: f64,
}

/// The probe's sums over an epoch's transitions.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct ProbeSums {
    /// Transitions probed.
    transitions: f64,
    /// Field by field sums of [`ProbeTransition`].
    sum: ProbeTransition,
}

impl ProbeSums {
    /// Adds one transition.
    pub(super) fn add(&mut self, x: &ProbeTransition) {
        let s = &mut self.sum;
        self.transitions += 1.0;
        s.l_truth += x.l_truth;
        s.l_top1 += x.l_top1;
        s.truth_g += x.truth_g;
        s.truth_w += x.truth_w;
        s.top1_is_truth += x.top1_is_truth;
        s.truth_is_best += x.truth_is_best;
        s.uniform_w += x.uniform_w;
        s.truth_share += x.truth_share;
        s.scored += x.scored;
        s.norm_top1 += x.norm_top1;
        s.norm_truth += x.norm_truth;
        for (s, x) in [(&mut s.top1, &x.top1), (&mut s.truth, &x.truth)] {
            s.present += x.present;
            s.tracked_l += x.tracked_l;
            s.detected_l += x.detected_l;
        }
    }

    /// The epoch's log line; `None` if no transition was probed.
    pub(super) fn line(&self, epoch: usize) -> Option<String> {
        if self.transitions <= 0.0 {
            return None;
        }
        let (n, s) = (self.transitions, &self.sum);
        let (top1, truth) = (&s.top1, &s.truth);
        Some(format!(
            "probe epoch {epoch}: {} transitions, N {:.0}; L truth {:.4} top1 {:.4}; truth g {:.4} w {:.4}; top1 is truth {:.3}; truth is best {:.3}; uniform w {:.4} share {:.4}; norm top1 {:.4} truth {:.4}; corresponded: top1 {:.0} tracked L {:.4} detected L {:.4}, truth {:.0} tracked L {:.4} detected L {:.4}",
            n,
            s.scored / n,
            s.l_truth / n,
            s.l_top1 / n,
            s.truth_g / n,
            s.truth_w / n,
            s.top1_is_truth / n,
            s.truth_is_best / n,
            s.uniform_w / n,
            s.truth_share / n,
            s.norm_top1 / n,
            s.norm_truth / n,
            top1.present,
            top1.tracked_l / top1.present.max(1.0),
            top1.detected_l / top1.present.max(1.0),
            truth.present,
            truth.tracked_l / truth.present.max(1.0),
            truth.detected_l / truth.present.max(1.0)
        ))
    }
}

/// The probe of one tracked transition: `falls[k]` of the tracked instance `ids[k]`, `b` the
/// frame's logits, `truth` its correct instances, `norms` their error norms; `pairs` the
/// detected correspondences with the compared errors `err_t`, `err_next` of both frames.
/// `None` if no correct instance is tracked.
pub(super) fn probe_transition(
    params: &VgsIlParams,
    falls: &[f64],
    ids: &[usize],
    b: &[f32],
    truth: &[usize],
    norms: &[f64],
    (pairs, err_t, err_next): (&[(usize, usize)], &[f64], &[f64]),
) -> Result<Option<ProbeTransition>> {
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
    let mut top1 = Corresponded::default();
    if let Some(f) = detected(top) {
        top1 = Corresponded {
            present: 1.0,
            tracked_l: objs[top],
            detected_l: l_of(f)?,
        };
    }
    let mut with_truth = Corresponded::default();
    for k in (0..ids.len()).filter(|&k| is_truth[k]) {
        if let Some(f) = detected(k) {
            with_truth.present += 1.0;
            with_truth.tracked_l += objs[k];
            with_truth.detected_l += l_of(f)?;
        }
    }
    if with_truth.present > 0.0 {
        with_truth.tracked_l /= with_truth.present;
        with_truth.detected_l /= with_truth.present;
        with_truth.present = 1.0;
    }
    Ok(Some(ProbeTransition {
        l_truth,
        l_top1: objs[top],
        truth_g: mass(&g),
        truth_w: mass(&w),
        top1_is_truth: f64::from(u8::from(is_truth[top])),
        truth_is_best: f64::from(u8::from(is_truth[best])),
        uniform_w: mass(&wu),
        truth_share: n_truth as f64 / ids.len() as f64,
        scored: ids.len() as f64,
        norm_top1: norms[ids[top]],
        norm_truth: ids
            .iter()
            .zip(&is_truth)
            .filter(|x| *x.1)
            .map(|x| norms[*x.0])
            .sum::<f64>()
            / n_truth as f64,
        top1,
        truth: with_truth,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_probe_sees_a_correct_top1_that_earns_the_most() {
        let params = VgsIlParams::default();
        // Three tracked instances (0, 2, 5); 2 is correct, falls most and has the top logit.
        let (ids, falls) = ([0usize, 2, 5], [0.0, 0.01, -0.01]);
        let b = [0.0f32, 0.0, 3.0, 0.0, 0.0, 1.0];
        let norms = [0.5, 0.0, 0.2, 0.0, 0.0, 0.4];
        let pairs = [(2usize, 2usize)];
        let (err_t, err_next) = ([0.0, 0.0, 0.3, 0.0, 0.0, 0.0], [0.0, 0.0, 0.1]);
        let p = probe_transition(
            &params,
            &falls,
            &ids,
            &b,
            &[2],
            &norms,
            (&pairs, &err_t, &err_next),
        )
        .unwrap()
        .unwrap();
        assert_eq!(
            (p.top1_is_truth, p.truth_is_best, p.scored),
            (1.0, 1.0, 3.0)
        );
        assert!((p.truth_share - 1.0 / 3.0).abs() < 1e-12);
        assert!(p.truth_g > 0.5 && p.truth_w > p.truth_g);
        assert_eq!((p.norm_top1, p.norm_truth), (0.2, 0.2));
        assert_eq!((p.top1.present, p.truth.present), (1.0, 1.0));
        assert!(
            p.truth.detected_l > p.truth.tracked_l,
            "a fall of 0.2 vs 0.01"
        );
        let mut sums = ProbeSums::default();
        assert!(sums.line(0).is_none());
        sums.add(&p);
        sums.add(&p);
        let line = sums.line(3).unwrap();
        assert!(
            line.starts_with("probe epoch 3: 2 transitions, N 3;"),
            "{line}"
        );
        // No correct instance among the tracked ones: no probe.
        assert!(
            probe_transition(
                &params,
                &falls,
                &ids,
                &b,
                &[1],
                &norms,
                (&pairs, &err_t, &err_next)
            )
            .unwrap()
            .is_none()
        );
    }
}
