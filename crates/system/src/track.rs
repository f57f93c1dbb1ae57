//! The tracked-oracle provider (the thesis's hand-tracking baseline: a person clicks the
//! features on the first frame, trackers follow them; design in docs/UVS.md, "Tracked
//! oracle").
//!
//! **The clicks.** On the first frame where every constraint can be clicked, each task part is
//! clicked where a person would click it: on a *visible* alternative (the ground truth lists
//! every alternative of a part with a visibility flag, [`FrameTruth`]):
//! - PP whose tool and target parts have as many alternatives (more than one): the first
//!   index whose alternatives are visible on both (a block corner `i` onto marker corner `i`);
//! - otherwise a point part is clicked on its primary alternative when that is visible, else
//!   on two visible alternatives whose image midpoint is the primary's projection within
//!   `midpoint_tolerance_px` (the hammer's face looks away from the camera: its centre is the
//!   midpoint of two opposite corners of the face), reported as their midpoint; failing both,
//!   on the hidden primary (the old behaviour);
//! - an edge part of an LL is clicked on the same index as its partner when both have as many
//!   alternatives (more than one) and that index is visible on both, else on its visible
//!   alternative with the largest visible fraction, then the longest in the image (an LL
//!   measures only the angle, and every alternative of an edge part is parallel to the
//!   primary); a PL's line keeps its primary.
//!
//! Every other visible alternative of the tool's parts is clicked too: the tool is one rigid
//! body, so its points move together.
//!
//! **Following**, per frame: every clicked point is followed from the previous frame by the
//! pyramidal KLT tracker with its forward-backward check. The tool's points are one rigid
//! group ([`follow_rigid`]): a 2D motion model (affine with four or more tracked points,
//! similarity with two or three, translation with one) is fitted to their tracks, tracks
//! further than `drift_px` from it are dropped one by one (worst first), and a point whose
//! own track is lost or dropped takes the model's prediction (its KLT window mixes the tool
//! with the background behind the silhouette, whose texture drags the window). A track that
//! stayed put while the group's median track moved is held by the static background and
//! does not enter the fit: a held cluster and a moving one are fitted by an affine motion
//! nearly as well as one rigid group (a shear about the held points), and on hammering the
//! head's top corners were held at the image's top while its face moved 100 px. The tool's
//! edges of line constraints are then followed as edges by the moving-edge tracker
//! ([`geotask_features::track_line`], ViSP's `vpMeLine`, which the thesis's hand-tracking
//! baseline runs beside its KLT): the edge's direction and its position across itself come
//! from every visible site of the edge, its motion along itself from the group's endpoints,
//! so an endpoint hidden or held no longer turns the line. The target is
//! static (the camera does not move with the arm, eye-to-hand): a target point's track is
//! used while it stays within `static_gate_px` of its click, else (the tool passes in front
//! of it and drags the window) the click is kept. A frame with no tracked tool point has no
//! features (the controller holds still); after `max_lost_frames` such frames in a row the
//! features are lost for good.
//!
//! Tried and left out (docs/UVS.md): FAST corners near the tool admitted to the rigid group
//! once they moved with it (the learned provider's *support*; the hammer's head has few, and
//! those it had were soon lost: 35% against 45%), and points clicked along the tool's edges;
//! with the edges and the held rule (docs/journal/hand-tracking.md): every visible tool edge
//! followed as an edge and its endpoints kept on it, a face's centre clicked as the midpoint
//! of two corners even when visible, and Lucas-Kanade weighted by the pixels that changed.

use geotask_features::{KltParams, KltPyramid, KltTracker, MovingEdgeParams, track_line};
use geotask_geometry::ImageSize;
use geotask_sim::task::{Body, ConstraintSpec};
use geotask_sim::truth::{FrameTruth, PointTruth, SegmentTruth};
use image::GrayImage;
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Settings of the tracked-oracle provider. Pixel distances are given for a 640-pixel-wide
/// image and scaled with the rendered width.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackParams {
    /// The short-term tracker (default: an 11x11 window and one pyramid level above full
    /// resolution, otherwise [`KltParams::default`], forward-backward 1 px). The tool's
    /// points are silhouette corners of a head some 18 px wide at the default 320-px render:
    /// OpenCV's 21x21 window and 3 levels are dominated by the background behind them
    /// (docs/UVS.md: 20% of 20 trials on hammering against 45%).
    pub klt: KltParams,
    /// A tool point whose track leaves the rigid group's motion model by more than this
    /// takes the model's prediction (default 1 px: KLT on a textured window is good to a
    /// tenth of a pixel, and a silhouette corner dragged by the background drifts 2-4 px a
    /// frame).
    pub drift_px: f64,
    /// A target point's track further than this from its click is taken as dragged by
    /// something passing in front of it, and the click is kept (default 3 px).
    pub static_gate_px: f64,
    /// Largest distance between a hidden primary's projection and the midpoint of the two
    /// visible alternatives clicked in its place (default 2 px).
    pub midpoint_tolerance_px: f64,
    /// Frames in a row without a tracked tool point before the features are lost for good
    /// (default 30: 1 s at 30 Hz).
    pub max_lost_frames: usize,
    /// The tool's edges of line constraints followed by the moving-edge tracker
    /// ([`geotask_features::track_line`], ViSP's `vpMeLine`, which the thesis's
    /// hand-tracking baseline uses), their endpoints' motion along the edge from the rigid
    /// group; `None`: the endpoints as points only. Default on ([`MovingEdgeParams::default`]).
    pub edges: Option<MovingEdgeParams>,
}

impl Default for TrackParams {
    fn default() -> Self {
        Self {
            klt: KltParams {
                window_radius_px: 5,
                max_level: 1,
                ..KltParams::default()
            },
            drift_px: 1.0,
            static_gate_px: 3.0,
            midpoint_tolerance_px: 2.0,
            max_lost_frames: 30,
            edges: Some(MovingEdgeParams::default()),
        }
    }
}

impl TrackParams {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        for (field, v) in [
            ("drift_px", self.drift_px),
            ("static_gate_px", self.static_gate_px),
            ("midpoint_tolerance_px", self.midpoint_tolerance_px),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::InvalidParam {
                    field,
                    reason: format!("{v} must be finite and > 0"),
                });
            }
        }
        self.klt.validate()?;
        if let Some(e) = &self.edges {
            e.validate()?;
        }
        Ok(())
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// A point's position before and after a frame, pixels.
type Pair = ([f64; 2], [f64; 2]);

/// A 2D motion `p -> A p + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Motion2 {
    a: Matrix2<f64>,
    t: Vector2<f64>,
}

impl Motion2 {
    fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let q = self.a * Vector2::new(p[0], p[1]) + self.t;
        [q.x, q.y]
    }

    /// Least-squares fit to `(before, after)` pairs (non-empty): affine with four or more
    /// when `affine`, similarity with two or more (or collinear points), translation with one.
    fn fit(pairs: &[Pair], affine: bool) -> Self {
        let n = pairs.len().max(1) as f64;
        let mean = |f: fn(&Pair) -> [f64; 2]| {
            let s = pairs
                .iter()
                .map(f)
                .fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
            Vector2::new(s[0] / n, s[1] / n)
        };
        let (m0, m1) = (mean(|p| p.0), mean(|p| p.1));
        let centred: Vec<(Vector2<f64>, Vector2<f64>)> = pairs
            .iter()
            .map(|(b, a)| (Vector2::new(b[0], b[1]) - m0, Vector2::new(a[0], a[1]) - m1))
            .collect();
        let from = |a: Matrix2<f64>| Self { a, t: m1 - a * m0 };
        if affine && pairs.len() >= 4 {
            let (mut sxx, mut sxu) = (Matrix2::zeros(), Matrix2::zeros());
            for (x, u) in &centred {
                sxx += x * x.transpose();
                sxu += u * x.transpose();
            }
            // Well conditioned only when the points span the plane.
            let spread = sxx.trace();
            if spread > 0.0
                && sxx.determinant() > 1e-6 * spread * spread
                && let Some(inv) = sxx.try_inverse()
            {
                return from(sxu * inv);
            }
        }
        let (mut c, mut s, mut r2) = (0.0, 0.0, 0.0);
        for (x, u) in &centred {
            c += x.dot(u);
            s += x.x * u.y - x.y * u.x;
            r2 += x.norm_squared();
        }
        if pairs.len() >= 2 && r2 > 1e-9 {
            let (a, b) = (c / r2, s / r2);
            from(Matrix2::new(a, -b, b, a))
        } else {
            from(Matrix2::identity())
        }
    }
}

/// The motion of a rigid group of points over one frame, fitted to the tracks of those in
/// `use_ids` (`before`: positions in the previous frame, `tracked`: KLT tracks into this frame,
/// `None` when lost): tracks further than `drift_px` from the fitted motion are dropped worst
/// first while more than one is left. Returns the motion and the kept ids, or `None` when none
/// of them was tracked.
fn fit_rigid(
    before: &[[f64; 2]],
    tracked: &[Option<[f64; 2]>],
    use_ids: &[usize],
    drift_px: f64,
) -> Option<(Motion2, Vec<usize>)> {
    let pair = |i: usize| {
        tracked
            .get(i)
            .copied()
            .flatten()
            .zip(before.get(i).copied())
            .map(|(t, b)| (b, t))
    };
    let mut inliers: Vec<usize> = use_ids
        .iter()
        .copied()
        .filter(|&i| pair(i).is_some())
        .collect();
    if inliers.is_empty() {
        return None;
    }
    // Outliers are found under the affine motion itself (finding them under the similarity
    // first measured worse on hammering: 25% and 15% of 20 trials, seeds 0 and 99, against
    // 45% and 10%).
    let kept = |inliers: &[usize], affine| {
        let pairs: Vec<_> = inliers.iter().filter_map(|&i| pair(i)).collect();
        Motion2::fit(&pairs, affine)
    };
    loop {
        let model = kept(&inliers, true);
        let worst = inliers
            .iter()
            .enumerate()
            .filter_map(|(k, &i)| pair(i).map(|(b, t)| (k, dist(model.apply(b), t))))
            .max_by(|x, y| x.1.total_cmp(&y.1));
        match worst {
            Some((k, r)) if r > drift_px && inliers.len() > 1 => {
                inliers.remove(k);
            }
            _ => return Some((kept(&inliers, true), inliers)),
        }
    }
}

/// A track that moved less than this fraction of the drift gate while the group's median
/// track moved more than the gate is held by the background ([`follow_rigid`]).
const HELD_FRACTION: f64 = 0.25;

/// One frame of a rigid group of points: `before` their positions in the previous frame,
/// `tracked` their KLT tracks into this frame (`None`: lost). Returns each point's position
/// in this frame and whether it is its own track (`false`: the group's prediction), or `None`
/// when no point was tracked. Tracks further than `drift_px` from the group's fitted motion
/// are dropped worst first, while more than one track is left (module docs).
pub fn follow_rigid(
    before: &[[f64; 2]],
    tracked: &[Option<[f64; 2]>],
    drift_px: f64,
) -> Option<Vec<([f64; 2], bool)>> {
    // A track that stayed put while the group moved is held by the static background (the
    // camera is fixed): it never enters the fit. Two clusters of points, one held and one
    // moving, are fitted exactly by an affine or similarity motion (a scaling about the held
    // cluster), so the fit alone cannot reject them (docs/UVS.md, "Tracked oracle").
    let moved: Vec<(usize, f64)> = (0..before.len())
        .filter_map(|i| {
            tracked
                .get(i)
                .copied()
                .flatten()
                .map(|t| (i, dist(t, before[i])))
        })
        .collect();
    let mut shifts: Vec<f64> = moved.iter().map(|m| m.1).collect();
    shifts.sort_by(f64::total_cmp);
    let median = shifts.get(shifts.len() / 2).copied().unwrap_or(0.0);
    let held = drift_px * HELD_FRACTION;
    let all: Vec<usize> = if median > drift_px {
        moved.iter().filter(|m| m.1 > held).map(|m| m.0).collect()
    } else {
        (0..before.len()).collect()
    };
    let (model, inliers) = fit_rigid(before, tracked, &all, drift_px)?;
    Some(
        before
            .iter()
            .enumerate()
            .map(|(i, &b)| {
                let predicted = model.apply(b);
                match tracked.get(i).copied().flatten() {
                    Some(t) if inliers.contains(&i) && dist(predicted, t) <= drift_px => (t, true),
                    _ => (predicted, false),
                }
            })
            .collect(),
    )
}

/// One clicked point.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Clicked {
    /// Where it was clicked.
    click: [f64; 2],
    /// Where it is now.
    px: [f64; 2],
    /// On the tool (moves with the arm) or the static target.
    tool: bool,
    /// Followed in this frame (`false`: a prediction or the held click).
    tracked: bool,
}

/// The clicks of a trial: the clicked points, and per output point (in
/// [`crate::provider::truth_points`] order) the clicked points it averages (one, or the two
/// standing in for a hidden primary).
#[derive(Debug, Clone, PartialEq)]
struct Plan {
    points: Vec<Clicked>,
    outputs: Vec<Vec<usize>>,
    /// The tool's edges of line constraints (their two endpoints' indices in `points`),
    /// followed as edges ([`geotask_features::track_line`]).
    lines: Vec<[usize; 2]>,
}

impl Plan {
    /// The index of a clicked point at `px` (an existing one within half a pixel).
    fn add(&mut self, px: [f64; 2], tool: bool) -> usize {
        if let Some(i) = self
            .points
            .iter()
            .position(|p| p.tool == tool && dist(p.click, px) < 0.5)
        {
            return i;
        }
        self.points.push(Clicked {
            click: px,
            px,
            tool,
            tracked: true,
        });
        self.points.len() - 1
    }

    fn output(&mut self, pixels: &[[f64; 2]], tool: bool) -> Vec<usize> {
        let ids: Vec<usize> = pixels.iter().map(|&p| self.add(p, tool)).collect();
        self.outputs.push(ids.clone());
        ids
    }
}

/// Where a person would click, from the first frame's ground truth (module docs).
struct Clicker<'a> {
    truth: &'a FrameTruth,
    size: ImageSize,
    midpoint_tolerance_px: f64,
}

impl Clicker<'_> {
    fn inside(&self, p: [f64; 2]) -> bool {
        p.iter().all(|v| v.is_finite())
            && p[0] >= 0.0
            && p[1] >= 0.0
            && p[0] < f64::from(self.size.width())
            && p[1] < f64::from(self.size.height())
    }

    fn point_ok(&self, p: &PointTruth) -> bool {
        p.depth_m > 0.0 && self.inside([p.u_px, p.v_px])
    }

    fn segment_ok(&self, s: &SegmentTruth) -> bool {
        self.inside(s.endpoints_px[0]) && self.inside(s.endpoints_px[1])
    }

    /// A point part's alternatives, by index.
    fn points(&self, part: &str) -> Result<Vec<&PointTruth>> {
        let mut v: Vec<&PointTruth> = self
            .truth
            .points
            .iter()
            .filter(|p| p.part == part)
            .collect();
        v.sort_by_key(|p| p.index);
        if v.first().is_none_or(|p| p.index != 0) {
            return Err(Error::MissingPart { part: part.into() });
        }
        Ok(v)
    }

    /// An edge part's alternatives, by index.
    fn segments(&self, part: &str) -> Result<Vec<&SegmentTruth>> {
        let mut v: Vec<&SegmentTruth> = self
            .truth
            .segments
            .iter()
            .filter(|s| s.part == part)
            .collect();
        v.sort_by_key(|s| s.index);
        if v.first().is_none_or(|s| s.index != 0) {
            return Err(Error::MissingPart { part: part.into() });
        }
        Ok(v)
    }

    /// The clicks of one point part on its own: the primary if visible, else two visible
    /// alternatives whose midpoint is the primary, else the hidden primary.
    fn point(&self, alts: &[&PointTruth]) -> Option<Vec<[f64; 2]>> {
        let primary = alts.first()?;
        let px = |p: &PointTruth| [p.u_px, p.v_px];
        if !self.point_ok(primary) {
            return None;
        }
        if primary.visible {
            return Some(vec![px(primary)]);
        }
        let visible: Vec<&&PointTruth> = alts.iter().skip(1).filter(|p| p.visible).collect();
        let mut best: Option<(f64, [f64; 2], [f64; 2])> = None;
        for (k, a) in visible.iter().enumerate() {
            for b in &visible[k + 1..] {
                let m = [(a.u_px + b.u_px) / 2.0, (a.v_px + b.v_px) / 2.0];
                let d = dist(m, px(primary));
                if d <= self.midpoint_tolerance_px && best.is_none_or(|(e, _, _)| d < e) {
                    best = Some((d, px(a), px(b)));
                }
            }
        }
        Some(match best {
            Some((_, a, b)) => vec![a, b],
            None => vec![px(primary)],
        })
    }

    /// The first index visible on both parts, when they pair (as many alternatives, > 1).
    fn paired<T>(a: &[&T], b: &[&T], visible: impl Fn(&T) -> bool) -> Option<usize> {
        (a.len() == b.len() && a.len() > 1)
            .then(|| (0..a.len()).find(|&i| visible(a[i]) && visible(b[i])))
            .flatten()
    }

    /// The click of one edge part of an LL on its own (module docs).
    fn segment(&self, alts: &[&SegmentTruth]) -> Option<[[f64; 2]; 2]> {
        let len = |s: &SegmentTruth| dist(s.endpoints_px[0], s.endpoints_px[1]);
        alts.iter()
            .filter(|s| s.visible && self.segment_ok(s))
            .max_by(|a, b| {
                a.visible_fraction
                    .total_cmp(&b.visible_fraction)
                    .then(len(a).total_cmp(&len(b)))
            })
            .or_else(|| alts.first().filter(|s| self.segment_ok(s)))
            .map(|s| s.endpoints_px)
    }

    /// The plan of a frame, or `None` when some constraint cannot be clicked in it.
    fn plan(&self, specs: &[ConstraintSpec]) -> Result<Option<Plan>> {
        let mut plan = Plan {
            points: Vec::new(),
            outputs: Vec::new(),
            lines: Vec::new(),
        };
        let pv = |p: &PointTruth| p.visible && self.point_ok(p);
        let sv = |s: &SegmentTruth| s.visible && self.segment_ok(s);
        let tool_of = |body: Body| body == Body::Tool;
        for spec in specs {
            match spec {
                ConstraintSpec::PointToPoint { tool, target } => {
                    let (a, b) = (self.points(tool)?, self.points(target)?);
                    let (pa, pb) = match Self::paired(&a, &b, pv) {
                        Some(i) => (vec![[a[i].u_px, a[i].v_px]], vec![[b[i].u_px, b[i].v_px]]),
                        None => match (self.point(&a), self.point(&b)) {
                            (Some(pa), Some(pb)) => (pa, pb),
                            _ => return Ok(None),
                        },
                    };
                    plan.output(&pa, tool_of(a[0].body));
                    plan.output(&pb, tool_of(b[0].body));
                }
                ConstraintSpec::PointToLine { tool, target } => {
                    let (a, l) = (self.points(tool)?, self.segments(target)?);
                    let (Some(pa), true) = (self.point(&a), self.segment_ok(l[0])) else {
                        return Ok(None);
                    };
                    plan.output(&pa, tool_of(a[0].body));
                    let t = tool_of(l[0].body);
                    plan.output(&[l[0].endpoints_px[0]], t);
                    plan.output(&[l[0].endpoints_px[1]], t);
                }
                ConstraintSpec::LineToLine { tool, target } => {
                    let (a, b) = (self.segments(tool)?, self.segments(target)?);
                    let (sa, sb) = match Self::paired(&a, &b, sv) {
                        Some(i) => (a[i].endpoints_px, b[i].endpoints_px),
                        None => match (self.segment(&a), self.segment(&b)) {
                            (Some(sa), Some(sb)) => (sa, sb),
                            _ => return Ok(None),
                        },
                    };
                    for (s, body) in [(sa, a[0].body), (sb, b[0].body)] {
                        let tool = tool_of(body);
                        let i = plan.output(&[s[0]], tool);
                        let j = plan.output(&[s[1]], tool);
                        if tool {
                            plan.lines.push([i[0], j[0]]);
                        }
                    }
                }
            }
        }
        // Support: every other visible alternative of the tool's parts.
        let tool_parts: Vec<&str> = specs
            .iter()
            .flat_map(|s| match s {
                ConstraintSpec::PointToPoint { tool, target }
                | ConstraintSpec::PointToLine { tool, target }
                | ConstraintSpec::LineToLine { tool, target } => [tool.as_str(), target.as_str()],
            })
            .collect();
        for p in &self.truth.points {
            if p.body == Body::Tool && tool_parts.contains(&p.part.as_str()) && pv(p) {
                plan.add([p.u_px, p.v_px], true);
            }
        }
        for s in &self.truth.segments {
            if s.body == Body::Tool && tool_parts.contains(&s.part.as_str()) && sv(s) {
                plan.add(s.endpoints_px[0], true);
                plan.add(s.endpoints_px[1], true);
            }
        }
        Ok(Some(plan))
    }
}

/// What the tracked oracle gives for one frame.
pub struct TrackedPoints {
    /// The constraint points (pixels, [`crate::provider::truth_points`] order), or `None`
    /// when the features are lost in this frame.
    pub points_px: Option<Vec<[f64; 2]>>,
    /// Per output point: followed in this frame (`false`: a prediction or a held click).
    pub tracked: Vec<bool>,
}

/// The tracked oracle's state for one trial (module docs).
pub struct TrackedOracle {
    params: TrackParams,
    klt: KltTracker,
    /// Pixels per 640-wide pixel of the rendered image.
    scale: f64,
    previous: Option<KltPyramid>,
    /// The previous frame itself (the moving-edge tracker compares the two frames).
    previous_gray: Option<GrayImage>,
    plan: Option<Plan>,
    lost_frames: usize,
}

impl TrackedOracle {
    /// A fresh state for a trial rendered `width_px` wide.
    pub fn new(params: TrackParams, width_px: u32) -> Result<Self> {
        params.validate()?;
        if width_px == 0 {
            return Err(Error::InvalidParam {
                field: "width_px",
                reason: "must be positive".into(),
            });
        }
        Ok(Self {
            klt: KltTracker::new(params.klt.clone())?,
            params,
            scale: f64::from(width_px) / 640.0,
            previous: None,
            previous_gray: None,
            plan: None,
            lost_frames: 0,
        })
    }

    /// Whether the features are lost for good.
    pub fn is_lost(&self) -> bool {
        self.lost_frames > self.params.max_lost_frames
    }

    /// One frame: the clicks on the first frame that allows them, then the tracker.
    pub fn step(
        &mut self,
        specs: &[ConstraintSpec],
        gray: &GrayImage,
        truth: &FrameTruth,
        size: ImageSize,
    ) -> Result<TrackedPoints> {
        let none = TrackedPoints {
            points_px: None,
            tracked: Vec::new(),
        };
        if self.is_lost() {
            return Ok(none);
        }
        let pyramid = self.klt.pyramid(gray)?;
        let (Some(plan), Some(previous)) = (self.plan.as_mut(), self.previous.as_ref()) else {
            let clicker = Clicker {
                truth,
                size,
                midpoint_tolerance_px: self.scale * self.params.midpoint_tolerance_px,
            };
            self.plan = clicker.plan(specs)?;
            if self.plan.is_some() {
                self.previous = Some(pyramid);
                self.previous_gray = Some(gray.clone());
            }
            return Ok(self.plan.as_ref().map_or(none, |p| output(p, size)));
        };
        let before: Vec<[f64; 2]> = plan.points.iter().map(|p| p.px).collect();
        let starts: Vec<[f32; 2]> = before.iter().map(|p| [p[0] as f32, p[1] as f32]).collect();
        let tracks = self.klt.track(previous, &pyramid, &starts)?;
        self.previous = Some(pyramid);
        let own: Vec<Option<[f64; 2]>> = tracks
            .iter()
            .map(|t| t.is_tracked().then(|| [f64::from(t.x), f64::from(t.y)]))
            .collect();
        let tool: Vec<usize> = (0..plan.points.len())
            .filter(|&i| plan.points[i].tool)
            .collect();
        let prev_gray = self.previous_gray.replace(gray.clone());
        if !tool.is_empty() {
            let tool_before: Vec<[f64; 2]> = tool.iter().map(|&i| before[i]).collect();
            let tool_tracks: Vec<Option<[f64; 2]>> = tool.iter().map(|&i| own[i]).collect();
            let drift = self.scale * self.params.drift_px;
            let Some(followed) = follow_rigid(&tool_before, &tool_tracks, drift) else {
                self.lost_frames += 1;
                return Ok(none);
            };
            for (&i, (px, ok)) in tool.iter().zip(followed) {
                plan.points[i].px = px;
                plan.points[i].tracked = ok;
            }
            // The tool's edges: the moving-edge tracker fixes each one's direction and its
            // position across itself from the whole visible edge; the rigid group's
            // endpoints give its motion along itself.
            if let (Some(me), Some(prev_gray)) = (&self.params.edges, &prev_gray) {
                for &[i, j] in &plan.lines {
                    let guess = [plan.points[i].px, plan.points[j].px];
                    let t = track_line(prev_gray, gray, [before[i], before[j]], guess, me)?;
                    if t.found {
                        for (k, p) in [i, j].into_iter().zip(t.endpoints_px) {
                            plan.points[k].px = p;
                            plan.points[k].tracked = true;
                        }
                    }
                }
            }
        }
        self.lost_frames = 0;
        let gate = self.scale * self.params.static_gate_px;
        for (p, t) in plan.points.iter_mut().zip(&own) {
            if !p.tool {
                (p.px, p.tracked) = match t {
                    Some(t) if dist(*t, p.click) <= gate => (*t, true),
                    _ => (p.click, false),
                };
            }
        }
        Ok(output(plan, size))
    }
}

/// The plan's output points (averages of their clicked points); `None` when one is outside
/// the image.
fn output(plan: &Plan, size: ImageSize) -> TrackedPoints {
    let mut points = Vec::with_capacity(plan.outputs.len());
    let mut tracked = Vec::with_capacity(plan.outputs.len());
    for ids in &plan.outputs {
        let n = ids.len().max(1) as f64;
        let (mut u, mut v) = (0.0, 0.0);
        for &i in ids {
            u += plan.points[i].px[0] / n;
            v += plan.points[i].px[1] / n;
        }
        points.push([u, v]);
        tracked.push(ids.iter().all(|&i| plan.points[i].tracked));
    }
    let inside = points.iter().all(|p| {
        p[0] >= 0.0
            && p[1] >= 0.0
            && p[0] < f64::from(size.width())
            && p[1] < f64::from(size.height())
    });
    TrackedPoints {
        points_px: inside.then_some(points),
        tracked,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rigid_group_predicts_its_lost_and_dragged_points() {
        // A square moved by a small rotation and translation.
        let before = [
            [10.0, 10.0],
            [30.0, 10.0],
            [30.0, 30.0],
            [10.0, 30.0],
            [20.0, 20.0],
            [20.0, 10.0],
            [10.0, 20.0],
            [30.0, 20.0],
        ];
        let (c, s) = (0.02f64.cos(), 0.02f64.sin());
        let moved: Vec<[f64; 2]> = before
            .iter()
            .map(|p| [c * p[0] - s * p[1] + 1.5, s * p[0] + c * p[1] - 0.5])
            .collect();
        let mut tracks: Vec<Option<[f64; 2]>> = moved.iter().copied().map(Some).collect();
        tracks[1] = None; // lost
        tracks[2] = Some([moved[2][0] + 6.0, moved[2][1]]); // dragged by the background
        let out = follow_rigid(&before, &tracks, 1.0).unwrap();
        for (k, ((p, own), m)) in out.iter().zip(&moved).enumerate() {
            assert!(dist(*p, *m) < 1e-6, "point {k}: {p:?} vs {m:?}");
            assert_eq!(*own, k != 1 && k != 2, "point {k}");
        }
        assert!(follow_rigid(&before, &[None; 8], 1.0).is_none());
        // One track left: a translation.
        let one = follow_rigid(&before[..2], &[Some([12.0, 9.0]), None], 1.0).unwrap();
        assert_eq!(one[1], ([32.0, 9.0], false));
    }

    #[test]
    fn tracks_held_by_the_background_do_not_bend_the_group() {
        // Three points near the top are held where they were (their windows on the static
        // background) while four at the bottom move by (2, 1.5): an affine motion fits both
        // clusters exactly (a shear about the held ones), so only the held rule keeps the
        // held tracks out.
        let before = [
            [30.0, 12.0],
            [25.0, 13.0],
            [46.0, 14.0],
            [37.0, 67.0],
            [31.0, 67.0],
            [27.0, 66.0],
            [47.0, 68.0],
        ];
        let shift = [2.0, 1.5];
        let tracks: Vec<Option<[f64; 2]>> = before
            .iter()
            .enumerate()
            .map(|(i, p)| {
                Some(if i < 3 {
                    *p
                } else {
                    [p[0] + shift[0], p[1] + shift[1]]
                })
            })
            .collect();
        let out = follow_rigid(&before, &tracks, 0.5).unwrap();
        for (k, ((p, own), b)) in out.iter().zip(&before).enumerate() {
            let want = [b[0] + shift[0], b[1] + shift[1]];
            assert!(dist(*p, want) < 1e-6, "point {k}: {p:?} vs {want:?}");
            assert_eq!(*own, k >= 3, "point {k}");
        }
        // At rest nothing is held: every track is its own.
        let still: Vec<Option<[f64; 2]>> = before.iter().copied().map(Some).collect();
        let out = follow_rigid(&before, &still, 0.5).unwrap();
        assert!(out.iter().all(|(_, own)| *own));
    }

    #[test]
    fn params_are_checked() {
        assert!(TrackParams::default().validate().is_ok());
        let bad = TrackParams {
            drift_px: 0.0,
            ..TrackParams::default()
        };
        assert!(bad.validate().is_err());
        assert!(TrackedOracle::new(TrackParams::default(), 0).is_err());
    }
}
