//! Tracked-keypoint diagnostics (PP, thesis 5.4.5's correspondences judged by ground
//! truth): tracks chained from consecutive-frame matches, how well the matches keep the
//! task's parts, and how the objective ranks every pair of tracks as a fixed selection.
//!
//! Correctness is [`coincident_pp`]'s; the objective is InMaxEnt's closed form
//! (`geotask_trainers::inmaxent`). Nothing here trains or selects.

use std::collections::HashMap;

use geotask_geometry::ImageSize;
use geotask_sim::truth::{FrameTruth, PointTruth, Tolerances};
use geotask_taskfn::FrameInput;
use geotask_trainers::data::Demo;

use crate::error::Result;
use crate::judge::coincident_pp;

/// Track ids: `ids[t][i]` for keypoint `i` of frame `t`, chaining the consecutive-frame
/// matches (a keypoint matched from frame `t - 1` inherits its track, others start one).
pub fn track_ids(demo: &Demo) -> Vec<Vec<usize>> {
    let mut next = 0usize;
    let mut ids: Vec<Vec<usize>> = Vec::with_capacity(demo.frames.len());
    for (t, f) in demo.frames.iter().enumerate() {
        let mut row = vec![usize::MAX; f.points.len()];
        if t > 0
            && let (Some(prev), Some(m)) = (ids.get(t - 1), demo.matches.get(t - 1))
        {
            for (i, j) in m.keypoints.iter().enumerate() {
                if let (Some(j), Some(&id)) = (j, prev.get(i))
                    && let Some(slot) = row.get_mut(usize::from(*j))
                {
                    *slot = id;
                }
            }
        }
        for slot in &mut row {
            if *slot == usize::MAX {
                *slot = next;
                next += 1;
            }
        }
        ids.push(row);
    }
    ids
}

/// How well consecutive frames' matches cover the task's parts (counts over a video).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct MatchingStats {
    /// Keypoints of frame `t` near a task truth point (over every transition).
    pub near_t: usize,
    /// Of those, how many have a keypoint near the same truth point in `t + 1`.
    pub near_both: usize,
    /// Of those, how many are matched to a keypoint near it.
    pub near_matched: usize,
    /// Keypoints (every frame with a match table).
    pub keypoints: usize,
    /// Keypoints matched to the next frame.
    pub keypoints_matched: usize,
    /// Coincident-correct PP instances ([`coincident_pp`]).
    pub coincident_instances: usize,
    /// Of those, how many have both ends matched to the next frame.
    pub coincident_matched: usize,
}

/// Counts [`MatchingStats`] over a demo and its per-frame truths (`truths[t]` for frame `t`).
pub fn matching_stats(
    demo: &Demo,
    truths: &[Option<FrameTruth>],
    size: ImageSize,
    tol: &Tolerances,
) -> MatchingStats {
    let (mut correct_inst, mut correct_matched, mut kp, mut kp_matched) =
        (0usize, 0usize, 0usize, 0usize);
    for ((f, m), truth) in demo.frames.iter().zip(&demo.matches).zip(truths) {
        kp += f.points.len();
        kp_matched += m.keypoints.iter().filter(|x| x.is_some()).count();
        let Some(truth) = truth.as_ref() else {
            continue;
        };
        for i in 0..f.points.len() {
            for j in i + 1..f.points.len() {
                if coincident_pp(f, truth, size, tol, [i as u16, j as u16]) {
                    correct_inst += 1;
                    let ok = |k: usize| m.keypoints.get(k).copied().flatten().is_some();
                    correct_matched += usize::from(ok(i) && ok(j));
                }
            }
        }
    }
    // Persistence of the task parts' keypoints: a keypoint near truth point (part, index) in
    // frame t; is there one near the same truth point in t+1, and is it the match?
    let (mut near_t, mut near_both, mut near_matched) = (0usize, 0usize, 0usize);
    for t in 0..demo.frames.len().saturating_sub(1) {
        let (Some(Some(ta)), Some(Some(tb))) = (truths.get(t), truths.get(t + 1)) else {
            continue;
        };
        let find = |frame: &FrameInput, tp: &PointTruth| {
            frame.points.iter().position(|&p| {
                let (u, v) = size.to_pixels(p);
                tp.visible && (tp.u_px - u).hypot(tp.v_px - v) <= tol.keypoint_radius_px
            })
        };
        for pa in &ta.points {
            let Some(i) = find(&demo.frames[t], pa) else {
                continue;
            };
            near_t += 1;
            let Some(pb) = tb
                .points
                .iter()
                .find(|p| p.part == pa.part && p.index == pa.index)
            else {
                continue;
            };
            if find(&demo.frames[t + 1], pb).is_some() {
                near_both += 1;
                let matched = demo
                    .matches
                    .get(t)
                    .and_then(|m| m.keypoints.get(i).copied().flatten())
                    .and_then(|m| demo.frames[t + 1].points.get(usize::from(m)));
                if let Some(&q) = matched {
                    let (u, v) = size.to_pixels(q);
                    near_matched +=
                        usize::from((pb.u_px - u).hypot(pb.v_px - v) <= tol.keypoint_radius_px);
                }
            }
        }
    }
    MatchingStats {
        near_t,
        near_both,
        near_matched,
        keypoints: kp,
        keypoints_matched: kp_matched,
        coincident_instances: correct_inst,
        coincident_matched: correct_matched,
    }
}

/// One pair of tracks as a fixed selection, summed over the transitions both continue.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TrackedPair {
    /// Sum of the objective under the difference score.
    pub difference: f64,
    /// Sum of the objective under the log-ratio score.
    pub log_ratio: f64,
    /// Transitions spanned.
    pub transitions: usize,
    /// Transitions whose first frame's instance is coincident-correct.
    pub correct_frames: usize,
}

impl TrackedPair {
    /// Correct in more than half of its transitions.
    pub fn mostly_correct(&self) -> bool {
        2 * self.correct_frames > self.transitions
    }
}

/// A pair's mean objective under one score, with its counts.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RankedPair {
    /// Mean objective per transition.
    pub mean_objective: f64,
    /// Transitions spanned.
    pub transitions: usize,
    /// Transitions whose first frame's instance is coincident-correct.
    pub correct_frames: usize,
}

impl RankedPair {
    /// Correct in more than half of its transitions.
    pub fn mostly_correct(&self) -> bool {
        2 * self.correct_frames > self.transitions
    }
}

/// The tracked pairs ranked by one score form.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ScoreRanking {
    /// `difference` or `log-ratio`.
    pub score: &'static str,
    /// Best first.
    pub ranked: Vec<RankedPair>,
    /// Position in `ranked` of the best mostly-correct pair.
    pub best_correct: Option<usize>,
}

/// What [`tracked_pairs`] finds on one video.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TrackedPairs {
    /// How the matches keep the task's parts.
    pub matching: MatchingStats,
    /// The least number of transitions a counted pair spans.
    pub min_transitions: usize,
    /// The pairs spanning at least `min_transitions` (in no particular order).
    pub pairs: Vec<TrackedPair>,
    /// The pairs ranked by the difference score, then by the log-ratio score.
    pub rankings: Vec<ScoreRanking>,
}

/// Ranks pairs of tracked keypoints by the mean objective a fixed selection of that pair
/// earns over the transitions where both tracks continue, under the difference score
/// `tanh(beta/2 (e_t - e_{t+1}))` and the log-ratio score `tanh(gamma/2 ln(e_t/e_{t+1}))`;
/// a pair counts if it spans at least `min_track` transitions (default a third of the
/// video's, at least 2). Precondition: `truths[t]` belongs to frame `t`.
///
/// # Errors
/// The objective's, for a score outside its domain.
pub fn tracked_pairs(
    demo: &Demo,
    truths: &[Option<FrameTruth>],
    size: ImageSize,
    tol: &Tolerances,
    beta: f64,
    gamma: f64,
    min_track: Option<usize>,
) -> Result<TrackedPairs> {
    let ids = track_ids(demo);
    let im = geotask_trainers::inmaxent::InMaxEnt::default();
    let objective = |r: f64| -> Result<f64> { Ok(im.closed_form(r.clamp(-1.0, 1.0))?.value) };
    // (track a, track b) -> sums
    let mut acc: HashMap<(usize, usize), TrackedPair> = HashMap::new();
    // `t` indexes frames, matches, track ids and truths alike.
    #[allow(clippy::needless_range_loop)]
    for t in 0..demo.frames.len().saturating_sub(1) {
        let (f, g) = (&demo.frames[t], &demo.frames[t + 1]);
        let Some(m) = demo.matches.get(t) else {
            continue;
        };
        let n = f.points.len();
        for i in 0..n {
            let Some(i2) = m.keypoints.get(i).copied().flatten() else {
                continue;
            };
            for j in i + 1..n {
                let Some(j2) = m.keypoints.get(j).copied().flatten() else {
                    continue;
                };
                let (pi, pj) = (f.points[i], f.points[j]);
                let (Some(qi), Some(qj)) =
                    (g.points.get(usize::from(i2)), g.points.get(usize::from(j2)))
                else {
                    continue;
                };
                let e0 = (pi.x - pj.x).hypot(pi.y - pj.y);
                let e1 = (qi.x - qj.x).hypot(qi.y - qj.y);
                let d = objective((beta * (e0 - e1) / 2.0).tanh())?;
                let l = objective((gamma * (e0.max(1e-6) / e1.max(1e-6)).ln() / 2.0).tanh())?;
                let (a, b) = (ids[t][i].min(ids[t][j]), ids[t][i].max(ids[t][j]));
                let correct = truths
                    .get(t)
                    .and_then(Option::as_ref)
                    .is_some_and(|truth| coincident_pp(f, truth, size, tol, [i as u16, j as u16]));
                let e = acc.entry((a, b)).or_insert(TrackedPair {
                    difference: 0.0,
                    log_ratio: 0.0,
                    transitions: 0,
                    correct_frames: 0,
                });
                e.difference += d;
                e.log_ratio += l;
                e.transitions += 1;
                e.correct_frames += usize::from(correct);
            }
        }
    }
    let min_len = min_track.unwrap_or((demo.frames.len() / 3).max(2));
    let pairs: Vec<TrackedPair> = acc
        .into_values()
        .filter(|v| v.transitions >= min_len)
        .collect();
    let rankings = [("difference", 0usize), ("log-ratio", 1)]
        .into_iter()
        .map(|(score, pick)| {
            let mut ranked: Vec<RankedPair> = pairs
                .iter()
                .map(|v| RankedPair {
                    mean_objective: if pick == 0 { v.difference } else { v.log_ratio }
                        / v.transitions as f64,
                    transitions: v.transitions,
                    correct_frames: v.correct_frames,
                })
                .collect();
            ranked.sort_by(|a, b| b.mean_objective.total_cmp(&a.mean_objective));
            let best_correct = ranked.iter().position(RankedPair::mostly_correct);
            ScoreRanking {
                score,
                ranked,
                best_correct,
            }
        })
        .collect();
    Ok(TrackedPairs {
        matching: matching_stats(demo, truths, size, tol),
        min_transitions: min_len,
        pairs,
        rankings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture::{frame, pp, size, truth};
    use geotask_trainers::FrameMatches;

    /// Three copies of the fixture frame; every keypoint matched to itself, except keypoint
    /// 2, lost after frame 0.
    fn demo() -> Demo {
        let matched = |lost: bool| FrameMatches {
            keypoints: (0..5u16)
                .map(|i| (!(lost && i == 2)).then_some(i))
                .collect(),
            segments: vec![None; 3],
            ..FrameMatches::default()
        };
        Demo {
            name: "fixture".into(),
            frames: vec![frame(), frame(), frame()],
            matches: vec![matched(true), matched(false)],
            truth: Vec::new(),
        }
    }

    #[test]
    fn tracks_follow_the_matches() {
        let ids = track_ids(&demo());
        assert_eq!(ids[0], [0, 1, 2, 3, 4]);
        assert_eq!(ids[1], [0, 1, 5, 3, 4], "keypoint 2 starts a new track");
        assert_eq!(ids[2], [0, 1, 5, 3, 4]);
    }

    #[test]
    fn matching_stats_count_the_kept_parts() {
        let t = Some(truth(vec![pp()]));
        let s = matching_stats(
            &demo(),
            &[t.clone(), t.clone(), t],
            size(),
            &Default::default(),
        );
        // Two frames with match tables, five keypoints each, one lost.
        assert_eq!((s.keypoints, s.keypoints_matched), (10, 9));
        // Coincident pairs [0, 1] and [3, 4] in each of the two frames, all matched.
        assert_eq!((s.coincident_instances, s.coincident_matched), (4, 4));
        // Four truth points, each near a keypoint in both frames of both transitions.
        assert_eq!((s.near_t, s.near_both, s.near_matched), (8, 8, 8));
    }

    #[test]
    fn a_still_pair_is_ranked_with_its_correctness() {
        let t = Some(truth(vec![pp()]));
        let truths = [t.clone(), t.clone(), t];
        let r = tracked_pairs(
            &demo(),
            &truths,
            size(),
            &Default::default(),
            100.0,
            20.0,
            None,
        )
        .unwrap();
        assert_eq!(r.min_transitions, 2);
        // Ten pairs of five tracks span both transitions, less the four with keypoint 2.
        assert_eq!(r.pairs.len(), 6);
        assert_eq!(r.pairs.iter().filter(|p| p.mostly_correct()).count(), 2);
        assert_eq!(r.rankings.len(), 2);
        for ranking in &r.rankings {
            // Nothing moves: every pair earns the objective of a zero score.
            let first = ranking.ranked[0].mean_objective;
            assert!(ranking.ranked.iter().all(|p| p.mean_objective == first));
            assert!(ranking.best_correct.is_some());
        }
    }
}
