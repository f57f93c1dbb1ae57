//! The motion probe (module docs of [`crate::lstt`], "The motion probe"): every candidate
//! of the probe's first frame followed through the probe, classified as moving with the arm
//! or static, and the selection made from the classes.

use geotask_geometry::ConstraintKind;
use geotask_sim::raster::RgbFrame;

use super::{Followed, LearnedTracker, dist, orderings};
use crate::error::Result;
use crate::learned::{
    Detection, InstancePoint, LearnedModels, candidate_points, frame_colour, frame_gray,
    instance_nodes,
};
use crate::provider::Annotations;

/// One detection followed through the motion probe.
pub(super) struct ProbeDetection {
    hash: u64,
    detection: Detection,
    /// Every candidate's current position (KLT-carried; a lost one at its first position),
    /// numbered as `instance_nodes`.
    now: Vec<InstancePoint>,
    start: Vec<[f64; 2]>,
    /// Largest displacement from the start so far; `None` once the track is lost.
    moved_px: Vec<Option<f64>>,
    /// The first frame, grey.
    first: image::GrayImage,
    /// Per candidate: the largest change of the image around its first position so far
    /// (mean absolute grey difference from the first frame).
    changed: Vec<f64>,
}

/// What the motion probe found out about a candidate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Motion {
    /// It moved with the arm: on the arm or on what it holds.
    Moving,
    /// It stayed still: on the static scene.
    Static,
    /// Neither clearly.
    Unknown,
}

impl ProbeDetection {
    /// Candidate `i`'s motion: tracked and moved at least `moving` px, or lost with the
    /// image around it changed by at least `changed` grey levels (a corner of the tool on
    /// its silhouette, whose KLT window mixes the tool with the background); tracked within
    /// `still` px with the image around it unchanged: static.
    fn motion(&self, i: usize, moving: f64, still: f64, changed: f64) -> Motion {
        let change = self.changed.get(i).copied().unwrap_or(0.0);
        classify(
            self.moved_px.get(i).copied().flatten(),
            change,
            moving,
            still,
            changed,
        )
    }
}

/// The motion class of a candidate tracked `moved` px at most (`None`: lost) whose window
/// changed by `change` grey levels at most ([`ProbeDetection::motion`]).
fn classify(moved: Option<f64>, change: f64, moving: f64, still: f64, changed: f64) -> Motion {
    match moved {
        Some(m) if m >= moving => Motion::Moving,
        Some(m) if m <= still && change < changed => Motion::Static,
        None if change >= changed => Motion::Moving,
        _ => Motion::Unknown,
    }
}

/// Mean absolute grey difference between `a` and `b` in the square of half side `r`
/// around `px` (clipped to the image; 0 when nothing is inside).
fn window_change(a: &image::GrayImage, b: &image::GrayImage, px: [f64; 2], r: i64) -> f64 {
    let (w, h) = (
        i64::from(a.width().min(b.width())),
        i64::from(a.height().min(b.height())),
    );
    let (cx, cy) = (px[0].round() as i64, px[1].round() as i64);
    let (mut sum, mut n) = (0.0, 0usize);
    for y in (cy - r).max(0)..=(cy + r).min(h - 1) {
        for x in (cx - r).max(0)..=(cx + r).min(w - 1) {
            let (xu, yu) = (x as u32, y as u32);
            sum +=
                (f64::from(a.get_pixel(xu, yu).0[0]) - f64::from(b.get_pixel(xu, yu).0[0])).abs();
            n += 1;
        }
    }
    if n == 0 { 0.0 } else { sum / n as f64 }
}

impl LearnedTracker {
    /// One frame of the motion probe (the arm moving each controlled joint out and back):
    /// the first frame's candidates are detected, then every one is followed by KLT.
    pub fn probe(&mut self, models: &LearnedModels, frame: &RgbFrame) -> Result<Annotations> {
        let gray = frame_gray(frame)?;
        let pyramid = self.klt.pyramid(&gray)?;
        let mut annotations = Annotations::default();
        match &self.previous {
            Some(previous) if !self.probe.is_empty() => {
                let r = i64::from(self.params.probe_window_radius_px);
                for pd in &mut self.probe {
                    for (i, start) in pd.start.iter().enumerate() {
                        let c = window_change(&pd.first, &gray, *start, r);
                        pd.changed[i] = pd.changed[i].max(c);
                    }
                    let alive: Vec<usize> = (0..pd.now.len())
                        .filter(|&i| pd.moved_px[i].is_some())
                        .collect();
                    let starts: Vec<[f32; 2]> = alive
                        .iter()
                        .map(|&i| [pd.now[i].px[0] as f32, pd.now[i].px[1] as f32])
                        .collect();
                    let tracks = self.klt.track(previous, &pyramid, &starts)?;
                    for (&i, t) in alive.iter().zip(&tracks) {
                        if t.is_tracked() {
                            let px = [f64::from(t.x), f64::from(t.y)];
                            pd.now[i].px = px;
                            let d = dist(px, pd.start[i]);
                            pd.moved_px[i] = pd.moved_px[i].map(|m| m.max(d));
                        } else {
                            // The probe ends where it started: a lost candidate is taken at
                            // its first position.
                            pd.moved_px[i] = None;
                            pd.now[i].px = pd.start[i];
                        }
                    }
                }
            }
            _ => {
                self.probe.clear();
                let colour = frame_colour(frame, &models.constraints);
                for model in &models.constraints {
                    let hash = model.function.config().feature_settings;
                    if self.probe.iter().any(|p| p.hash == hash) {
                        continue;
                    }
                    let detection = model.detect(&gray, colour.as_ref())?;
                    let now = candidate_points(&detection.features);
                    self.probe.push(ProbeDetection {
                        hash,
                        start: now.iter().map(|p| p.px).collect(),
                        moved_px: vec![Some(0.0); now.len()],
                        changed: vec![0.0; now.len()],
                        first: gray.clone(),
                        now,
                        detection,
                    });
                }
            }
        }
        if let Some(pd) = self.probe.first() {
            annotations.candidates_px = pd.now.iter().map(|p| p.px).collect();
        }
        self.previous = Some(pyramid);
        Ok(annotations)
    }

    /// Ends the probe: each constraint takes the best-ranked instance of the probe's first
    /// frame whose tool nodes moved with the arm and whose target nodes stayed still, at the
    /// nodes' tracked positions, tool first; the top-1 when no instance qualifies.
    pub(super) fn finish_probe(&mut self, models: &LearnedModels) -> Result<()> {
        let probe = std::mem::take(&mut self.probe);
        let (moving, still) = (
            self.scale * self.params.probe_moving_px,
            self.scale * self.params.probe_static_px,
        );
        let changed = self.params.probe_changed_grey;
        for (c, model) in models.constraints.iter().enumerate() {
            let hash = model.function.config().feature_settings;
            let Some(pd) = probe.iter().find(|p| p.hash == hash) else {
                continue;
            };
            let ranking = model.rank(&pd.detection)?;
            let keypoints = pd.detection.features.keypoints.len();
            let tool_slots = match model.kind {
                ConstraintKind::LineToLine => 2,
                _ => 1,
            };
            let mut chosen = None;
            'instances: for inst in &ranking.instances {
                let nodes = instance_nodes(model.kind, inst.pair, keypoints);
                for order in orderings(model.kind) {
                    let ok = order.iter().enumerate().all(|(slot, &i)| {
                        let motion = pd.motion(nodes[i], moving, still, changed);
                        if slot < tool_slots {
                            motion == Motion::Moving
                        } else {
                            motion == Motion::Static
                        }
                    });
                    if ok {
                        chosen = Some(order.iter().map(|&i| pd.now[nodes[i]]).collect::<Vec<_>>());
                        break 'instances;
                    }
                }
            }
            let selection: Vec<Followed> = match chosen {
                Some(points) => points
                    .into_iter()
                    .enumerate()
                    .map(|(slot, p)| Followed {
                        tool: Some(slot < tool_slots),
                        ..Followed::new(p)
                    })
                    .collect(),
                None => match ranking.instances.first() {
                    Some(top) => instance_nodes(model.kind, top.pair, keypoints)
                        .into_iter()
                        .map(|n| Followed::new(pd.now[n]))
                        .collect(),
                    None => continue,
                },
            };
            let radius = self.scale * self.params.support_radius_px;
            for tool in selection.iter().filter(|p| p.tool == Some(true)) {
                // Only motion KLT saw: a lost candidate that changed may be background the
                // arm passed over.
                let tracked_moving = (0..pd.now.len())
                    .filter(|&i| pd.moved_px[i].is_some_and(|m| m >= moving))
                    .map(|i| pd.now[i].px);
                for p in tracked_moving.collect::<Vec<_>>() {
                    if dist(p, tool.px) <= radius && !self.support.contains(&Some(p)) {
                        self.support.push(Some(p));
                    }
                }
            }
            self.selections[c] = Some(selection);
            self.reanchor(c);
        }
        self.since_rank = 0;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lost_candidate_moved_when_its_window_changed() {
        let moved = [Some(5.0), Some(0.2), Some(0.2), None, None, Some(1.0)];
        let change = [40.0, 1.0, 30.0, 40.0, 1.0, 1.0];
        let m = |i: usize| classify(moved[i], change[i], 2.0, 0.75, 8.0);
        assert_eq!(m(0), Motion::Moving);
        assert_eq!(m(1), Motion::Static);
        // Tracked still, but the image around it changed: not trusted as static.
        assert_eq!(m(2), Motion::Unknown);
        assert_eq!(m(3), Motion::Moving);
        assert_eq!(m(4), Motion::Unknown);
        assert_eq!(m(5), Motion::Unknown);
    }

    #[test]
    fn window_change_is_the_mean_absolute_difference_clipped_to_the_image() {
        let a = image::GrayImage::new(10, 10);
        let mut b = a.clone();
        b.put_pixel(0, 0, image::Luma([90]));
        // The 2x2 corner window (r = 1 around (0, 0), clipped): one pixel of four changed.
        assert!((window_change(&a, &b, [0.0, 0.0], 1) - 22.5).abs() < 1e-9);
        assert_eq!(window_change(&a, &b, [5.0, 5.0], 1), 0.0);
        assert_eq!(window_change(&a, &b, [-50.0, -50.0], 1), 0.0);
    }
}
