//! The learned provider's per-trial state: the task functions' selection followed by the
//! long/short-term tracker (LSTT, thesis 7.2.3 "Long-short-term tracker", Fig. 7.4; design in
//! docs/UVS.md "The learned provider").
//!
//! Per frame:
//! 1. **Short term**: every selected point is followed from the previous frame by the
//!    pyramidal KLT tracker with its forward-backward check; a point it loses keeps its last
//!    position as the prediction (the controller holds still while a feature is lost, so the
//!    prediction stays valid) and counts its lost frames.
//! 2. **Long term**, every `rerank_period_frames` frames and on every frame with a lost point:
//!    the frame's candidates are detected as in training and ranked by each constraint's task
//!    function. The tracked instance is looked for among the `anchor_top_n` best: an instance
//!    whose points (in their best ordering) all lie within `anchor_gate_px` of the tracked
//!    points (a lost point: of its prediction, within `refind_radius_px`) re-anchors the
//!    selection on the detections (drift corrected, lost points re-found, no jump). Failing
//!    that, each lost point is re-found by BRIEF matching among the candidates around its
//!    prediction. A point lost for `reselect_after_frames` frames hands the constraint back to
//!    the task function: its top-1 instance, ordered to agree with the previous points.
//! 3. The points are reported only when every point is tracked or re-found in this frame;
//!    otherwise the frame's features count as lost (the controller sends zero velocity).
//!
//! Without the tracker (`enabled = false`, Table 7.5's "w/o LSTT") every frame is ranked and
//! the top-1 instance is used, ordered to agree with the previous selection (nearest first,
//! the sign rule of the constraint errors).
//!
//! **The motion probe.** Trained on human videos, the task function ranks a robot frame's
//! instances less well (Table 5.1's robot column): the gripper and the arm add candidates the
//! human videos never had, and a pair of static points on the target can rank first. Before
//! the first selection the arm therefore moves each controlled joint out and back
//! (`probe_steps_per_joint` steps at `probe_speed_rad_per_sec`, a fraction of a second), while
//! every candidate of the first frame is followed by KLT. With the camera fixed, a candidate
//! that moved is on what the arm holds (or on the arm), one that did not is on the scene; a
//! constraint's instance must have its tool nodes moving and its target nodes static (PP: one
//! of each; PL: the point moving, the line static; LL: one line moving, the other static).
//! The best-ranked instance that qualifies is selected, tool first — which is also the order
//! the constraint's error is defined in. This uses no camera or robot model: only that the
//! camera does not move with the arm (eye-to-hand, the thesis's setup).
//!
//! KLT loses the tool's most telling candidates: a corner on the tool's silhouette (the peg's
//! tip) has a window half tool, half background, and its forward-backward check fails as soon
//! as the tool moves (measured: on 8 of 20 insertion probes every peg-tip candidate was lost).
//! A lost candidate therefore counts as moving when the image around its first position
//! changed during the probe (`probe_changed_grey`); since the probe ends where it started,
//! its first position is where it is. Only KLT-followed candidates support a tool point (a
//! lost one that changed may be background the arm passed over).
//!
//! **Support.** A tool point's own KLT window mixes the tool with the background behind it,
//! and as the tool nears its target the background's texture can hold the window back. The
//! probe's moving candidates within `support_radius_px` of a tool point are followed too;
//! their median displacement predicts the tool point, and a track that leaves the prediction
//! by more than `support_drift_px` (or is lost) takes the prediction. A static point that is
//! lost keeps its last position, which stays right while the tool hides it.
//!
//! **Point order.** The first selection takes the instance's own order; every later one is
//! ordered to agree with the points it replaces. The sign of each error row is therefore
//! constant over a trial, and the exploratory Jacobian absorbs whichever sign it is.

use geotask_features::{Descriptor, KltParams, KltPyramid, KltTracker};
use geotask_geometry::ConstraintKind;
use geotask_sim::raster::RgbFrame;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::learned::{
    Detection, InstancePoint, LearnedModels, candidate_points, frame_colour, frame_gray,
    instance_points,
};
use crate::provider::Annotations;

mod probe;

use probe::ProbeDetection;

/// Settings of the learned provider and its tracker. Pixel distances are given for a
/// 640-pixel-wide image and scaled with the rendered width.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LsttParams {
    /// Use the long/short-term tracker (default true; false is Table 7.5's "w/o LSTT":
    /// rank every frame).
    pub enabled: bool,
    /// Re-rank every this many frames while everything is tracked (default 10, a third of a
    /// second at 30 Hz: the thesis's `k` is not given; on insertion-PP without the probe, 20
    /// trials, 10 gave 4/20 and no periodic re-ranking 2/20: `docs/journal/learned-loop.md`).
    pub rerank_period_frames: usize,
    /// Largest distance of a re-anchoring detection from its tracked point (default 12 px).
    pub anchor_gate_px: f64,
    /// How many of the best-ranked instances are searched for the tracked one (default 30).
    pub anchor_top_n: usize,
    /// Search radius around a lost point's prediction (default 24 px).
    pub refind_radius_px: f64,
    /// Largest BRIEF Hamming distance of a re-found point (default 64 of 256 bits, ORB's
    /// usual acceptance).
    pub refind_max_hamming: u32,
    /// Frames a point may stay lost before the constraint is re-selected by the task
    /// function's top-1 (default 45: 1.5 s, longer than the occlusion variation's crossing of
    /// a feature).
    pub reselect_after_frames: usize,
    /// The short-term tracker (default [`KltParams::default`]: OpenCV's 21x21 window, 3
    /// levels, forward-backward 1 px).
    pub klt: KltParams,
    /// Identify what the arm holds before the first selection (default true; module docs,
    /// "The motion probe").
    pub probe: bool,
    /// Steps each controlled joint moves out, then back, during the probe (default 2).
    pub probe_steps_per_joint: usize,
    /// Joint speed of the probe (default 0.6 rad/s: 0.04 rad out and back per joint at
    /// 30 Hz, the controller's own exploration step).
    pub probe_speed_rad_per_sec: f64,
    /// A candidate that moved at least this far during the probe moves with the arm
    /// (default 2 px).
    pub probe_moving_px: f64,
    /// A candidate that moved at most this far is static (default 0.75 px: KLT's noise).
    pub probe_static_px: f64,
    /// A candidate whose KLT track was lost during the probe moved with the arm when the
    /// image around its first position changed by at least this much: the largest, over
    /// the probe's frames, mean absolute grey difference (0-255) from the first frame in a
    /// `(2 probe_window_radius_px + 1)`-pixel square (default 8; measured on insertion's
    /// probes: 1-2 on static candidates, 22-105 on the peg's candidates, KLT-lost or not;
    /// docs/journal/learned-selection.md). A tracked candidate is static only when its
    /// window changed by less. Module docs, "The motion probe".
    pub probe_changed_grey: f64,
    /// Half side of that square (default 3 px: a 7x7 window, smaller than the tool's
    /// features, so that a static point next to the tool is not changed by it).
    pub probe_window_radius_px: u32,
    /// Moving candidates within this distance of a tool point support it (default 80 px).
    pub support_radius_px: f64,
    /// A tool point whose own track leaves its support's prediction by more than this has
    /// drifted and takes the prediction (default 3 px).
    pub support_drift_px: f64,
}

impl Default for LsttParams {
    fn default() -> Self {
        Self {
            enabled: true,
            rerank_period_frames: 10,
            anchor_gate_px: 12.0,
            anchor_top_n: 30,
            refind_radius_px: 24.0,
            refind_max_hamming: 64,
            reselect_after_frames: 45,
            klt: KltParams::default(),
            probe: true,
            probe_steps_per_joint: 2,
            probe_speed_rad_per_sec: 0.6,
            probe_moving_px: 2.0,
            probe_static_px: 0.75,
            probe_changed_grey: 8.0,
            probe_window_radius_px: 3,
            support_radius_px: 80.0,
            support_drift_px: 3.0,
        }
    }
}

impl LsttParams {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| Err(Error::InvalidParam { field, reason });
        if self.rerank_period_frames == 0 {
            return bad("rerank_period_frames", "must be at least 1".into());
        }
        for (field, v) in [
            ("anchor_gate_px", self.anchor_gate_px),
            ("refind_radius_px", self.refind_radius_px),
            ("probe_speed_rad_per_sec", self.probe_speed_rad_per_sec),
            ("probe_moving_px", self.probe_moving_px),
            ("probe_static_px", self.probe_static_px),
            ("probe_changed_grey", self.probe_changed_grey),
            ("support_radius_px", self.support_radius_px),
            ("support_drift_px", self.support_drift_px),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("{v} must be finite and > 0"));
            }
        }
        if self.probe_static_px >= self.probe_moving_px {
            return bad(
                "probe_static_px",
                format!("{} must be below probe_moving_px", self.probe_static_px),
            );
        }
        if self.probe && self.probe_steps_per_joint == 0 {
            return bad("probe_steps_per_joint", "must be at least 1".into());
        }
        if self.probe_window_radius_px == 0 || self.probe_window_radius_px > 15 {
            return bad("probe_window_radius_px", "must be in 1..=15".into());
        }
        if self.anchor_top_n == 0 {
            return bad("anchor_top_n", "must be at least 1".into());
        }
        if self.refind_max_hamming > 256 {
            return bad("refind_max_hamming", "at most 256 bits".into());
        }
        self.klt.validate()?;
        Ok(())
    }
}

/// One followed point.
#[derive(Debug, Clone, PartialEq)]
struct Followed {
    px: [f64; 2],
    descriptor: Option<Descriptor>,
    /// Consecutive frames without a track or re-find (0 = good this frame).
    lost_frames: usize,
    /// Its role, when the motion probe decided it: `Some(true)` on what the arm holds,
    /// `Some(false)` on the static scene.
    tool: Option<bool>,
    /// A tool point's attachment to its support (module docs, "Support").
    anchor: Option<Anchor>,
}

/// Where a tool point and its support were when it was last anchored (selected, re-anchored
/// or re-found): the support's motion since then, fitted as a similarity, carries the point.
#[derive(Debug, Clone, PartialEq)]
struct Anchor {
    px: [f64; 2],
    /// Per support point (the tracker's indexing): its position then, if it was followed
    /// and within the support radius.
    support: Vec<Option<[f64; 2]>>,
}

/// The 2D similarity (rotation, scale, translation) that best maps `from` onto `to` in the
/// least-squares sense (Umeyama), applied to `p`. Needs two distinct points.
fn similarity_apply(pairs: &[([f64; 2], [f64; 2])], p: [f64; 2]) -> Option<[f64; 2]> {
    let n = pairs.len() as f64;
    if pairs.len() < 2 {
        return None;
    }
    let sum = |pick: usize| {
        let s = pairs
            .iter()
            .map(|x| if pick == 0 { x.0 } else { x.1 })
            .fold([0.0, 0.0], |a, b| [a[0] + b[0], a[1] + b[1]]);
        [s[0] / n, s[1] / n]
    };
    let (ma, mb) = (sum(0), sum(1));
    let (mut sxx, mut sxy, mut var) = (0.0, 0.0, 0.0);
    for (a, b) in pairs {
        let (ax, ay, bx, by) = (a[0] - ma[0], a[1] - ma[1], b[0] - mb[0], b[1] - mb[1]);
        sxx += ax * bx + ay * by;
        sxy += ax * by - ay * bx;
        var += ax * ax + ay * ay;
    }
    if var.is_nan() || var <= 1e-9 {
        return None;
    }
    let (c, s) = (sxx / var, sxy / var);
    let (dx, dy) = (p[0] - ma[0], p[1] - ma[1]);
    let q = [mb[0] + c * dx - s * dy, mb[1] + s * dx + c * dy];
    (q[0].is_finite() && q[1].is_finite()).then_some(q)
}

impl Followed {
    fn new(p: InstancePoint) -> Self {
        Self {
            px: p.px,
            descriptor: p.descriptor,
            lost_frames: 0,
            tool: None,
            anchor: None,
        }
    }

    /// Whether the point can be handed to the controller: followed this frame, or a static
    /// scene point, whose last position stays right while something hides it.
    fn usable(&self) -> bool {
        self.lost_frames == 0 || self.tool == Some(false)
    }

    /// A new detection of the same point keeps its role.
    fn replaced_by(&self, p: InstancePoint) -> Self {
        Self {
            tool: self.tool,
            ..Self::new(p)
        }
    }

    /// The support's similarity since the anchor applied to the anchored position: the
    /// prediction of a tool point, from at least 3 support points followed since then (those
    /// more than `outlier` px off the fit are dropped worst first: points on an arm link,
    /// which moves otherwise than the tool).
    fn rigid_prediction(&self, support: &[Option<[f64; 2]>], outlier: f64) -> Option<[f64; 2]> {
        let anchor = self.anchor.as_ref()?;
        let pairs: Vec<([f64; 2], [f64; 2])> = anchor
            .support
            .iter()
            .zip(support)
            .filter_map(|(a, b)| Some(((*a)?, (*b)?)))
            .collect();
        if pairs.len() < 3 {
            return None;
        }
        // Worst first: drop the support point farthest from the fit while it is more than
        // `outlier` off and more than 3 remain.
        let mut kept = pairs;
        while kept.len() > 3 {
            let worst = kept
                .iter()
                .enumerate()
                .filter_map(|(i, (a, b))| similarity_apply(&kept, *a).map(|q| (i, dist(q, *b))))
                .max_by(|x, y| x.1.total_cmp(&y.1));
            match worst {
                Some((i, r)) if r > outlier => {
                    kept.swap_remove(i);
                }
                _ => break,
            }
        }
        similarity_apply(&kept, anchor.px)
    }
}

/// The learned provider's state for one trial.
pub struct LearnedTracker {
    params: LsttParams,
    klt: KltTracker,
    /// Pixels per 640-wide pixel of the rendered image.
    scale: f64,
    previous: Option<KltPyramid>,
    /// Per covered constraint (the models' order): the selected points, once selected.
    selections: Vec<Option<Vec<Followed>>>,
    since_rank: usize,
    probe: Vec<ProbeDetection>,
    /// Candidates that moved with the arm during the probe, near a tool point: their
    /// common motion predicts the tool points (module docs, "Support"); `None` once lost.
    support: Vec<Option<[f64; 2]>>,
}

/// What the tracker reports for a frame.
pub struct TrackerOutput {
    /// The covered constraints' points, concatenated in constraint order, when every point
    /// is good this frame.
    pub points_px: Option<Vec<[f64; 2]>>,
    /// Candidates and tracked state.
    pub annotations: Annotations,
}

/// Two points of one selection closer than this (pixels at 640x480) are one image feature.
const MIN_POINT_SEPARATION_PX: f64 = 2.0;

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The point orders of a constraint that leave its error's magnitude unchanged.
fn orderings(kind: ConstraintKind) -> &'static [&'static [usize]] {
    match kind {
        ConstraintKind::PointToPoint => &[&[0, 1], &[1, 0]],
        ConstraintKind::PointToLine => &[&[0, 1, 2], &[0, 2, 1]],
        ConstraintKind::LineToLine => &[
            &[0, 1, 2, 3],
            &[1, 0, 2, 3],
            &[0, 1, 3, 2],
            &[1, 0, 3, 2],
            &[2, 3, 0, 1],
            &[3, 2, 0, 1],
            &[2, 3, 1, 0],
            &[3, 2, 1, 0],
        ],
    }
}

/// `new` reordered to agree with `old` (smallest summed distance), with that ordering's
/// largest point distance.
fn align(
    kind: ConstraintKind,
    new: &[InstancePoint],
    old: &[Followed],
) -> (Vec<InstancePoint>, f64) {
    let mut best: Option<(f64, f64, &[usize])> = None;
    for order in orderings(kind) {
        let (mut sum, mut max) = (0.0, 0.0f64);
        for (slot, &i) in order.iter().enumerate() {
            let d = dist(new[i].px, old[slot].px);
            sum += d;
            max = max.max(d);
        }
        if best.is_none_or(|(s, _, _)| sum < s) {
            best = Some((sum, max, order));
        }
    }
    match best {
        Some((_, max, order)) => (order.iter().map(|&i| new[i]).collect(), max),
        None => (new.to_vec(), 0.0),
    }
}

impl LearnedTracker {
    /// A fresh state for a trial rendered `width_px` wide.
    pub fn new(params: LsttParams, models: &LearnedModels, width_px: u32) -> Result<Self> {
        params.validate()?;
        Ok(Self {
            klt: KltTracker::new(params.klt.clone())?,
            params,
            scale: f64::from(width_px) / 640.0,
            previous: None,
            selections: vec![None; models.constraints.len()],
            since_rank: 0,
            probe: Vec::new(),
            support: Vec::new(),
        })
    }

    /// Processes one camera frame.
    pub fn step(&mut self, models: &LearnedModels, frame: &RgbFrame) -> Result<TrackerOutput> {
        if !self.probe.is_empty() {
            self.finish_probe(models)?;
        }
        let gray = frame_gray(frame)?;
        let pyramid = self.klt.pyramid(&gray)?;
        if self.params.enabled {
            self.follow(&pyramid)?;
        }
        self.since_rank += 1;
        let any_lost = self.selections.iter().any(|s| {
            s.as_ref()
                .is_none_or(|s| s.iter().any(|p| p.lost_frames > 0))
        });
        let rank =
            !self.params.enabled || any_lost || self.since_rank >= self.params.rerank_period_frames;
        let mut annotations = Annotations::default();
        if rank {
            // Only a re-ranked frame needs its colour copy (a colour run's patches).
            let colour = frame_colour(frame, &models.constraints);
            self.since_rank = 0;
            annotations.reranked = true;
            let mut detections: Vec<(u64, Detection)> = Vec::new();
            for (c, model) in models.constraints.iter().enumerate() {
                let hash = model.function.config().feature_settings;
                if !detections.iter().any(|(h, _)| *h == hash) {
                    detections.push((hash, model.detect(&gray, colour.as_ref())?));
                }
                let detection = detections
                    .iter()
                    .find(|(h, _)| *h == hash)
                    .map(|(_, d)| d)
                    .ok_or(Error::InvalidParam {
                        field: "detection",
                        reason: "missing".into(),
                    })?;
                annotations.reselected |= self.select(c, model.kind, model, detection)?;
            }
            if let Some((_, d)) = detections.first() {
                annotations.candidates_px = d
                    .features
                    .keypoints
                    .iter()
                    .map(|k| [f64::from(k.keypoint.x), f64::from(k.keypoint.y)])
                    .collect();
                annotations.candidate_segments_px = d
                    .features
                    .segments
                    .iter()
                    .map(|s| {
                        let s = s.segment;
                        [
                            [f64::from(s.x0), f64::from(s.y0)],
                            [f64::from(s.x1), f64::from(s.y1)],
                        ]
                    })
                    .collect();
            }
        }
        self.previous = Some(pyramid);
        let mut points = Vec::new();
        let mut all_good = true;
        for s in &self.selections {
            match s {
                Some(s) => {
                    for p in s {
                        annotations.tracked.push(p.lost_frames == 0);
                        all_good &= p.usable();
                        points.push(p.px);
                    }
                }
                None => all_good = false,
            }
        }
        Ok(TrackerOutput {
            points_px: all_good.then_some(points),
            annotations,
        })
    }

    /// Short term: KLT of every selected point from the previous frame.
    fn follow(&mut self, pyramid: &KltPyramid) -> Result<()> {
        let Some(previous) = &self.previous else {
            return Ok(());
        };
        let mut starts: Vec<[f32; 2]> = self
            .selections
            .iter()
            .flatten()
            .flatten()
            .map(|p| [p.px[0] as f32, p.px[1] as f32])
            .collect();
        let selected = starts.len();
        let alive: Vec<usize> = (0..self.support.len())
            .filter(|&i| self.support[i].is_some())
            .collect();
        starts.extend(
            alive
                .iter()
                .filter_map(|&i| self.support[i])
                .map(|p| [p[0] as f32, p[1] as f32]),
        );
        if starts.is_empty() {
            return Ok(());
        }
        let tracks = self.klt.track(previous, pyramid, &starts)?;
        let (own, support) = tracks.split_at(selected);
        for (&i, t) in alive.iter().zip(support) {
            self.support[i] = t.is_tracked().then(|| [f64::from(t.x), f64::from(t.y)]);
        }
        let drift = self.scale * self.params.support_drift_px;
        let mut it = own.iter();
        for p in self.selections.iter_mut().flatten().flatten() {
            let t = it.next().filter(|t| t.is_tracked());
            let tracked = t.map(|t| [f64::from(t.x), f64::from(t.y)]);
            let predicted = if p.tool == Some(true) {
                p.rigid_prediction(&self.support, drift)
            } else {
                None
            };
            match (tracked, predicted) {
                (Some(own), Some(pred)) if dist(own, pred) > drift => {
                    p.px = pred;
                    p.lost_frames = 0;
                }
                (Some(own), _) => {
                    p.px = own;
                    p.lost_frames = 0;
                }
                (None, Some(pred)) => {
                    p.px = pred;
                    p.lost_frames = 0;
                }
                (None, None) => p.lost_frames += 1,
            }
        }
        Ok(())
    }

    /// An anchor at `px`: the support points followed now within the support radius.
    fn anchor_at(&self, px: [f64; 2]) -> Anchor {
        let radius = self.scale * self.params.support_radius_px;
        Anchor {
            px,
            support: self
                .support
                .iter()
                .map(|s| s.filter(|q| dist(*q, px) <= radius))
                .collect(),
        }
    }

    /// Re-anchors every tool point of constraint `c` where it is now.
    fn reanchor(&mut self, c: usize) {
        let Some(points) = self.selections[c].take() else {
            return;
        };
        let points = points
            .into_iter()
            .map(|mut p| {
                if p.tool == Some(true) {
                    p.anchor = Some(self.anchor_at(p.px));
                }
                p
            })
            .collect();
        self.selections[c] = Some(points);
    }

    /// Long term: re-anchors, re-finds or re-selects constraint `c` on a ranked frame.
    /// Returns whether a point of the selection jumped (re-found elsewhere, or another
    /// instance selected): the error may be discontinuous here ([`Annotations::reselected`]).
    fn select(
        &mut self,
        c: usize,
        kind: ConstraintKind,
        model: &crate::learned::LearnedConstraint,
        detection: &Detection,
    ) -> Result<bool> {
        let ranking = model.rank(detection)?;
        let Some(top) = ranking.instances.first() else {
            // No candidate at all: nothing is re-found this frame.
            return Ok(false);
        };
        let top = instance_points(kind, top.pair, &detection.features)?;
        let scale = self.scale;
        let Some(current) = self.selections[c].clone() else {
            self.selections[c] = Some(top.into_iter().map(Followed::new).collect());
            return Ok(true);
        };
        if !self.params.enabled {
            let (aligned, _) = align(kind, &top, &current);
            let gate = scale * self.params.anchor_gate_px;
            let jumped = aligned
                .iter()
                .zip(&current)
                .any(|(n, o)| dist(n.px, o.px) > gate);
            self.selections[c] = Some(aligned.into_iter().map(Followed::new).collect());
            return Ok(jumped);
        }
        // Re-anchor on the tracked instance among the best-ranked ones.
        let gate = |p: &Followed| {
            scale
                * if p.lost_frames > 0 {
                    self.params.refind_radius_px
                } else {
                    self.params.anchor_gate_px
                }
        };
        for inst in ranking.instances.iter().take(self.params.anchor_top_n) {
            let pts = instance_points(kind, inst.pair, &detection.features)?;
            let (aligned, _) = align(kind, &pts, &current);
            let alike = |n: &InstancePoint, o: &Followed| match (n.descriptor, o.descriptor) {
                (Some(a), Some(b)) => a.hamming(&b) <= self.params.refind_max_hamming,
                _ => true,
            };
            if aligned
                .iter()
                .zip(&current)
                .all(|(n, o)| dist(n.px, o.px) <= gate(o) && alike(n, o))
            {
                let next = aligned
                    .into_iter()
                    .zip(&current)
                    .map(|(n, o)| o.replaced_by(n));
                self.selections[c] = Some(next.collect());
                self.reanchor(c);
                return Ok(false);
            }
        }
        // Re-find lost points by descriptor around their prediction.
        let mut next = current;
        let mut jumped = false;
        for k in 0..next.len() {
            if next[k].lost_frames == 0 {
                continue;
            }
            let others: Vec<[f64; 2]> = (0..next.len())
                .filter(|&i| i != k)
                .map(|i| next[i].px)
                .collect();
            let p = &mut next[k];
            if let Some(found) = self.refind(p, &others, detection) {
                jumped = true;
                let anchor = (p.tool == Some(true)).then(|| self.anchor_at(found.px));
                *p = Followed {
                    tool: p.tool,
                    anchor,
                    ..found
                };
            }
        }
        if next
            .iter()
            .any(|p| p.lost_frames >= self.params.reselect_after_frames)
        {
            let (aligned, _) = align(kind, &top, &next);
            next = aligned.into_iter().map(Followed::new).collect();
            jumped = true;
        }
        self.selections[c] = Some(next);
        Ok(jumped)
    }

    /// The candidate point (keypoint or segment endpoint) nearest in descriptor to `p`
    /// within the re-find radius of its prediction, and not on another point of the
    /// selection (`others`): a lost tool point re-found on the target's own keypoint made a
    /// pair of one point, an error of exactly zero (the fault campaign's drop-30 runaway,
    /// docs/journal/runaways.md).
    fn refind(&self, p: &Followed, others: &[[f64; 2]], detection: &Detection) -> Option<Followed> {
        let want = p.descriptor?;
        let radius = self.scale * self.params.refind_radius_px;
        let apart = self.scale * MIN_POINT_SEPARATION_PX;
        candidate_points(&detection.features)
            .into_iter()
            .filter(|c| dist(c.px, p.px) <= radius)
            .filter(|c| others.iter().all(|&o| dist(c.px, o) > apart))
            .filter_map(|c| c.descriptor.map(|d| (want.hamming(&d), c)))
            .filter(|(h, _)| *h <= self.params.refind_max_hamming)
            .min_by_key(|(h, _)| *h)
            .map(|(_, c)| Followed::new(c))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::learned::tests::fixture_run;

    /// A 640x480 frame of smooth texture and bright blocks (corners to detect); `hide`
    /// paints a flat 60x60 grey square centred on a pixel.
    pub(crate) fn textured_frame(hide: Option<[f64; 2]>) -> RgbFrame {
        let (w, h) = (640u32, 480u32);
        let mut rgb = Vec::with_capacity((w * h * 3) as usize);
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (f64::from(x), f64::from(y));
                let mut v = 120.0
                    + 25.0 * (0.011 * fx + 0.007 * fy).sin()
                    + 20.0 * (0.005 * fx - 0.013 * fy + 1.0).sin();
                // Aperiodic blocks: each 40 px cell has its own brightness and size.
                let cell = (x / 40).wrapping_mul(73_856_093) ^ (y / 40).wrapping_mul(19_349_663);
                let hash = cell.wrapping_mul(2_654_435_761);
                let side = 12 + (hash >> 8) % 20;
                if hash % 3 == 0 && x % 40 < side && y % 40 < side {
                    v = 60.0 + f64::from((hash >> 16) % 190);
                }
                if let Some(c) = hide
                    && (fx - c[0]).abs() <= 30.0
                    && (fy - c[1]).abs() <= 30.0
                {
                    v = 128.0;
                }
                let v = v.clamp(0.0, 255.0) as u8;
                rgb.extend([v, v, v.saturating_sub(10)]);
            }
        }
        RgbFrame {
            width: w,
            height: h,
            rgb,
        }
    }

    #[test]
    fn a_hidden_feature_is_lost_then_re_found() {
        let task = geotask_sim::task::TaskScene::new(
            geotask_sim::task::TaskName::Insertion,
            geotask_sim::task::ObjectVariant::A,
            0,
        )
        .unwrap();
        let models = LearnedModels::load(&[fixture_run()], &task.constraints).unwrap();
        let params = LsttParams {
            probe: false,
            ..LsttParams::default()
        };
        let mut tracker = LearnedTracker::new(params, &models, 640).unwrap();
        let clear = textured_frame(None);
        let first = tracker.step(&models, &clear).unwrap();
        assert!(first.annotations.reranked);
        let selected = first.points_px.unwrap();
        assert_eq!(selected.len(), 2);
        for _ in 0..3 {
            let out = tracker.step(&models, &clear).unwrap();
            let p = out.points_px.unwrap();
            assert!(dist(p[0], selected[0]) < 0.5 && dist(p[1], selected[1]) < 0.5);
            assert_eq!(out.annotations.tracked, vec![true, true]);
        }
        // The first point is hidden: it is lost (the frame's features with it) and every
        // frame is re-ranked to find it again.
        let hidden = textured_frame(Some(selected[0]));
        for _ in 0..5 {
            let out = tracker.step(&models, &hidden).unwrap();
            assert!(
                out.points_px.is_none(),
                "{:?} {:?} {selected:?}",
                out.points_px,
                out.annotations.tracked
            );
            assert_eq!(out.annotations.tracked, vec![false, true]);
            assert!(out.annotations.reranked);
        }
        // Unhidden, it is re-found where it was.
        let out = tracker.step(&models, &clear).unwrap();
        let p = out.points_px.unwrap();
        assert!(dist(p[0], selected[0]) < 1.0, "{p:?} {selected:?}");
        assert!(dist(p[1], selected[1]) < 1.0, "{p:?} {selected:?}");
    }

    #[test]
    fn a_lost_point_is_not_re_found_on_another_selected_point() {
        let task = geotask_sim::task::TaskScene::new(
            geotask_sim::task::TaskName::Insertion,
            geotask_sim::task::ObjectVariant::A,
            0,
        )
        .unwrap();
        let models = LearnedModels::load(&[fixture_run()], &task.constraints).unwrap();
        let tracker = LearnedTracker::new(LsttParams::default(), &models, 640).unwrap();
        let gray = frame_gray(&textured_frame(None)).unwrap();
        let detection = models.constraints[0].detect(&gray, None).unwrap();
        let candidate = candidate_points(&detection.features)
            .into_iter()
            .find(|c| c.descriptor.is_some())
            .unwrap();
        let lost = Followed {
            lost_frames: 1,
            ..Followed::new(candidate)
        };
        // Alone, it is re-found on its own candidate (distance and Hamming distance 0) ...
        let found = tracker.refind(&lost, &[], &detection).unwrap();
        assert!(dist(found.px, candidate.px) < 1e-9);
        // ... but not where the pair's other point is: that would be a pair of one point.
        let apart = tracker.refind(&lost, &[candidate.px], &detection);
        assert!(apart.is_none_or(|f| dist(f.px, candidate.px) > MIN_POINT_SEPARATION_PX));
    }

    #[test]
    fn the_support_similarity_carries_a_point_rigidly() {
        // 20 degrees, scale 1.1, shift (5, -3): the fitted similarity maps the anchor exactly.
        let (c, s) = (
            1.1 * 20f64.to_radians().cos(),
            1.1 * 20f64.to_radians().sin(),
        );
        let t = |p: [f64; 2]| [c * p[0] - s * p[1] + 5.0, s * p[0] + c * p[1] - 3.0];
        let from = [[0.0, 0.0], [30.0, 5.0], [12.0, 40.0], [-20.0, 18.0]];
        let pairs: Vec<_> = from.iter().map(|&p| (p, t(p))).collect();
        let q = similarity_apply(&pairs, [7.0, 9.0]).unwrap();
        assert!(dist(q, t([7.0, 9.0])) < 1e-9, "{q:?}");
        assert!(similarity_apply(&pairs[..1], [0.0, 0.0]).is_none());
        // An anchored tool point follows its support; an outlier support point is dropped.
        let mut support: Vec<Option<[f64; 2]>> = from.iter().map(|&p| Some(t(p))).collect();
        support.push(Some([500.0, 500.0]));
        let mut anchored: Vec<Option<[f64; 2]>> = from.iter().map(|&p| Some(p)).collect();
        anchored.push(Some([0.0, 30.0]));
        let p = Followed {
            tool: Some(true),
            anchor: Some(Anchor {
                px: [7.0, 9.0],
                support: anchored,
            }),
            ..Followed::new(InstancePoint {
                px: [7.0, 9.0],
                descriptor: None,
            })
        };
        let q = p.rigid_prediction(&support, 3.0).unwrap();
        assert!(dist(q, t([7.0, 9.0])) < 1e-6, "{q:?}");
    }

    #[test]
    fn orderings_keep_the_closest_assignment() {
        let old: Vec<Followed> = [[0.0, 0.0], [10.0, 0.0]]
            .into_iter()
            .map(|px| {
                Followed::new(InstancePoint {
                    px,
                    descriptor: None,
                })
            })
            .collect();
        let new = [[10.5, 0.0], [0.5, 0.0]].map(|px| InstancePoint {
            px,
            descriptor: None,
        });
        let (aligned, max) = align(ConstraintKind::PointToPoint, &new, &old);
        assert_eq!(aligned[0].px, [0.5, 0.0]);
        assert!((max - 0.5).abs() < 1e-12);
        assert_eq!(orderings(ConstraintKind::LineToLine).len(), 8);
        assert!(
            LsttParams {
                probe_static_px: 5.0,
                ..LsttParams::default()
            }
            .validate()
            .is_err()
        );
    }
}
