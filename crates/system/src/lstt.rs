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
//! **Point order.** The first selection takes the instance's own order; every later one is
//! ordered to agree with the points it replaces. The sign of each error row is therefore
//! constant over a trial, and the exploratory Jacobian absorbs whichever sign it is.

use geotask_features::{Descriptor, KltParams, KltPyramid, KltTracker, to_gray};
use geotask_geometry::ConstraintKind;
use geotask_sim::raster::RgbFrame;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::learned::{Detection, InstancePoint, LearnedModels, instance_points};
use crate::provider::Annotations;

/// Settings of the learned provider and its tracker. Pixel distances are given for a
/// 640-pixel-wide image and scaled with the rendered width.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LsttParams {
    /// Use the long/short-term tracker (default true; false is Table 7.5's "w/o LSTT":
    /// rank every frame).
    pub enabled: bool,
    /// Re-rank every this many frames while everything is tracked (default 10, a third of a
    /// second at 30 Hz: the thesis's `k` is not given; drift of the KLT tracker over 10
    /// frames stays under a pixel on the simulator's textures).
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
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("{v} must be finite and > 0"));
            }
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
#[derive(Debug, Clone, Copy, PartialEq)]
struct Followed {
    px: [f64; 2],
    descriptor: Option<Descriptor>,
    /// Consecutive frames without a track or re-find (0 = good this frame).
    lost_frames: usize,
}

impl Followed {
    fn new(p: InstancePoint) -> Self {
        Self {
            px: p.px,
            descriptor: p.descriptor,
            lost_frames: 0,
        }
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
}

/// What the tracker reports for a frame.
pub struct TrackerOutput {
    /// The covered constraints' points, concatenated in constraint order, when every point
    /// is good this frame.
    pub points_px: Option<Vec<[f64; 2]>>,
    /// Candidates and tracked state.
    pub annotations: Annotations,
}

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
fn align(kind: ConstraintKind, new: &[InstancePoint], old: &[Followed]) -> (Vec<InstancePoint>, f64) {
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
        })
    }

    /// Processes one camera frame.
    pub fn step(&mut self, models: &LearnedModels, frame: &RgbFrame) -> Result<TrackerOutput> {
        let gray = to_gray(&image::DynamicImage::ImageRgb8(frame.to_image()))?;
        let pyramid = self.klt.pyramid(&gray)?;
        if self.params.enabled {
            self.follow(&pyramid)?;
        }
        self.since_rank += 1;
        let any_lost = self
            .selections
            .iter()
            .any(|s| s.as_ref().is_none_or(|s| s.iter().any(|p| p.lost_frames > 0)));
        let rank = !self.params.enabled
            || any_lost
            || self.since_rank >= self.params.rerank_period_frames;
        let mut annotations = Annotations::default();
        if rank {
            self.since_rank = 0;
            annotations.reranked = true;
            let mut detections: Vec<(u64, Detection)> = Vec::new();
            for (c, model) in models.constraints.iter().enumerate() {
                let hash = model.function.config().feature_settings;
                if !detections.iter().any(|(h, _)| *h == hash) {
                    detections.push((hash, model.detect(frame)?));
                }
                let detection = detections
                    .iter()
                    .find(|(h, _)| *h == hash)
                    .map(|(_, d)| d)
                    .ok_or(Error::InvalidParam {
                        field: "detection",
                        reason: "missing".into(),
                    })?;
                self.select(c, model.kind, model, detection)?;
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
                        all_good &= p.lost_frames == 0;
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
        let starts: Vec<[f32; 2]> = self
            .selections
            .iter()
            .flatten()
            .flatten()
            .map(|p| [p.px[0] as f32, p.px[1] as f32])
            .collect();
        if starts.is_empty() {
            return Ok(());
        }
        let tracks = self.klt.track(previous, pyramid, &starts)?;
        let mut it = tracks.iter();
        for p in self.selections.iter_mut().flatten().flatten() {
            match it.next() {
                Some(t) if t.is_tracked() => {
                    p.px = [f64::from(t.x), f64::from(t.y)];
                    p.lost_frames = 0;
                }
                _ => p.lost_frames += 1,
            }
        }
        Ok(())
    }

    /// Long term: re-anchors, re-finds or re-selects constraint `c` on a ranked frame.
    fn select(
        &mut self,
        c: usize,
        kind: ConstraintKind,
        model: &crate::learned::LearnedConstraint,
        detection: &Detection,
    ) -> Result<()> {
        let ranking = model.rank(detection)?;
        let Some(top) = ranking.instances.first() else {
            // No candidate at all: nothing is re-found this frame.
            return Ok(());
        };
        let top = instance_points(kind, top.pair, &detection.features)?;
        let scale = self.scale;
        let Some(current) = self.selections[c].clone() else {
            self.selections[c] = Some(top.into_iter().map(Followed::new).collect());
            return Ok(());
        };
        if !self.params.enabled {
            let (aligned, _) = align(kind, &top, &current);
            self.selections[c] = Some(aligned.into_iter().map(Followed::new).collect());
            return Ok(());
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
            if aligned
                .iter()
                .zip(&current)
                .all(|(n, o)| dist(n.px, o.px) <= gate(o))
            {
                self.selections[c] = Some(aligned.into_iter().map(Followed::new).collect());
                return Ok(());
            }
        }
        // Re-find lost points by descriptor around their prediction.
        let mut next = current;
        for p in next.iter_mut().filter(|p| p.lost_frames > 0) {
            if let Some(found) = self.refind(p, detection) {
                *p = found;
            }
        }
        if next
            .iter()
            .any(|p| p.lost_frames >= self.params.reselect_after_frames)
        {
            let (aligned, _) = align(kind, &top, &next);
            next = aligned.into_iter().map(Followed::new).collect();
        }
        self.selections[c] = Some(next);
        Ok(())
    }

    /// The candidate point (keypoint or segment endpoint) nearest in descriptor to `p`
    /// within the re-find radius of its prediction.
    fn refind(&self, p: &Followed, detection: &Detection) -> Option<Followed> {
        let want = p.descriptor?;
        let radius = self.scale * self.params.refind_radius_px;
        let keypoints = detection.features.keypoints.iter().map(|k| InstancePoint {
            px: [f64::from(k.keypoint.x), f64::from(k.keypoint.y)],
            descriptor: Some(k.descriptor),
        });
        let ends = detection.features.segments.iter().flat_map(|s| {
            let d = s.descriptors;
            let g = s.segment;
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
        keypoints
            .chain(ends)
            .filter(|c| dist(c.px, p.px) <= radius)
            .filter_map(|c| c.descriptor.map(|d| (want.hamming(&d), c)))
            .filter(|(h, _)| *h <= self.params.refind_max_hamming)
            .min_by_key(|(h, _)| *h)
            .map(|(_, c)| Followed::new(c))
    }
}
