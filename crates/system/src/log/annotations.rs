//! One frame's `foxglove.ImageAnnotations` (JSON): what the provider saw and the constraint it
//! chose, for Foxglove's Image panel.
//!
//! - candidate keypoints: a `POINTS` annotation, amber; candidate segments: a `LINE_LIST`,
//!   light blue (both empty for the oracle);
//! - the constraint's lines, one `LINE_LIST` with a colour per segment: PP tool point to
//!   target point; PL the target line and the tool point to the line's middle; LL both lines;
//! - a circle on every constraint point (filled: a tool point), and the per-segment colours,
//!   green when its points were tracked in the frame, red when lost
//!   ([`Annotations::tracked`](crate::provider::Annotations); a point without an entry counts
//!   as lost);
//! - texts: each constraint's kind and index at its first point, and a status line (trial,
//!   step, `reranked`, `features lost`).
//!
//! Coordinates: the simulator's pixels have the origin at the centre of the top-left pixel,
//! Foxglove's at its top-left corner, so every point is shifted by half a pixel.
//!
//! The schema is Foxglove's published JSON schema, embedded verbatim
//! ([`IMAGE_ANNOTATIONS_JSONSCHEMA`]).

use crate::error::{Error, Result};
use crate::servo::StepView;
use geotask_dataset::Time;
use geotask_geometry::ConstraintKind;
use serde_json::{Value, json};

/// Topic of the per-frame image annotations.
pub const ANNOTATIONS_TOPIC: &str = "/camera/annotations";
/// Schema name by which Foxglove recognises image annotations.
pub const ANNOTATIONS_SCHEMA: &str = "foxglove.ImageAnnotations";
/// Foxglove's published JSON schema of `foxglove.ImageAnnotations`, byte for byte (from
/// `github.com/foxglove/schemas`, `schemas/jsonschema/ImageAnnotations.json`; commit and blob
/// ids in `crates/system/schemas/foxglove/README.md`).
pub const IMAGE_ANNOTATIONS_JSONSCHEMA: &str =
    include_str!("../../schemas/foxglove/ImageAnnotations.json");

/// `PointsAnnotationType` values of the schema.
const POINTS: u8 = 1;
const LINE_LIST: u8 = 4;

const TRACKED: [f64; 4] = [0.1, 0.85, 0.2, 1.0];
const LOST: [f64; 4] = [0.95, 0.15, 0.1, 1.0];
const CANDIDATE: [f64; 4] = [1.0, 0.75, 0.1, 0.9];
const CANDIDATE_SEGMENT: [f64; 4] = [0.3, 0.75, 1.0, 0.7];
const TEXT: [f64; 4] = [1.0, 1.0, 1.0, 1.0];
const TEXT_BACKGROUND: [f64; 4] = [0.0, 0.0, 0.0, 0.5];

/// The annotation timestamp of a log time: the image header's stamp, `{sec, nsec}`.
pub fn stamp(time_nanos: u64) -> Result<Time> {
    Time::from_nanos(time_nanos).ok_or_else(|| Error::InvalidParam {
        field: "log time",
        reason: format!("{time_nanos} ns does not fit a ROS time (int32 seconds)"),
    })
}

fn time(t: Time) -> Value {
    json!({"sec": t.sec, "nsec": t.nanosec})
}

fn colour([r, g, b, a]: [f64; 4]) -> Value {
    json!({"r": r, "g": g, "b": b, "a": a})
}

/// A simulator pixel as a Foxglove `Point2` (half a pixel to the top-left-corner origin).
fn point([x, y]: [f64; 2]) -> Value {
    json!({"x": x + 0.5, "y": y + 0.5})
}

fn state(ok: bool) -> [f64; 4] {
    if ok { TRACKED } else { LOST }
}

/// How a constraint is drawn: its point count, its segments, its tool points (indices into
/// the task's points).
struct Geometry {
    n: usize,
    segments: Vec<(Endpoint, Endpoint)>,
    tools: Vec<usize>,
}

/// The drawing of a constraint of `kind` whose points start at index `k` (the constraint order
/// of [`truth_points`](crate::provider::truth_points)).
fn geometry(kind: ConstraintKind, k: usize) -> Geometry {
    use Endpoint::{Mid, Pt};
    let (n, segments, tools) = match kind {
        ConstraintKind::PointToPoint => (2, vec![(Pt(k), Pt(k + 1))], vec![k]),
        ConstraintKind::PointToLine => (
            3,
            vec![(Pt(k + 1), Pt(k + 2)), (Pt(k), Mid(k + 1, k + 2))],
            vec![k],
        ),
        ConstraintKind::LineToLine => (
            4,
            vec![(Pt(k), Pt(k + 1)), (Pt(k + 2), Pt(k + 3))],
            vec![k, k + 1],
        ),
    };
    Geometry { n, segments, tools }
}

/// A segment end: a constraint point, or the middle of two.
#[derive(Debug, Clone, Copy)]
enum Endpoint {
    Pt(usize),
    Mid(usize, usize),
}

impl Endpoint {
    fn resolve(
        self,
        points: &[[f64; 2]],
        tracked: &dyn Fn(usize) -> bool,
    ) -> Option<([f64; 2], bool)> {
        match self {
            Self::Pt(i) => points.get(i).map(|&p| (p, tracked(i))),
            Self::Mid(i, j) => {
                let (a, b) = (points.get(i)?, points.get(j)?);
                Some((
                    [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0],
                    tracked(i) && tracked(j),
                ))
            }
        }
    }
}

fn label(kind: ConstraintKind) -> &'static str {
    match kind {
        ConstraintKind::PointToPoint => "PP",
        ConstraintKind::PointToLine => "PL",
        ConstraintKind::LineToLine => "LL",
    }
}

/// The `foxglove.ImageAnnotations` message of one step; `kinds` are the task's constraint
/// types in order, `stamp` the frame's header stamp (every annotation carries it).
pub fn image_annotations(view: &StepView<'_>, kinds: &[ConstraintKind], stamp: Time) -> Value {
    let ts = time(stamp);
    let width = f64::from(view.frame.width);
    let font_size = (width / 40.0).clamp(8.0, 16.0);
    let diameter = (width / 40.0).clamp(5.0, 14.0);
    let a = view.annotations;
    let tracked = |i: usize| a.tracked.get(i).copied().unwrap_or(false);
    let mut points = Vec::new();
    let mut circles = Vec::new();
    let mut texts = Vec::new();
    if !a.candidates_px.is_empty() {
        points.push(json!({
            "timestamp": ts,
            "type": POINTS,
            "points": a.candidates_px.iter().map(|&p| point(p)).collect::<Vec<_>>(),
            "outline_color": colour(CANDIDATE),
            "thickness": 3.0,
        }));
    }
    if !a.candidate_segments_px.is_empty() {
        points.push(json!({
            "timestamp": ts,
            "type": LINE_LIST,
            "points": a.candidate_segments_px.iter().flatten().map(|&p| point(p)).collect::<Vec<_>>(),
            "outline_color": colour(CANDIDATE_SEGMENT),
            "thickness": 1.0,
        }));
    }
    if let Some(px) = view.points_px {
        let mut line_points = Vec::new();
        let mut line_colours = Vec::new();
        let mut k = 0;
        for (c, &kind) in kinds.iter().enumerate() {
            let Geometry { n, segments, tools } = geometry(kind, k);
            for (from, to) in segments {
                if let (Some((p, s)), Some((q, t))) =
                    (from.resolve(px, &tracked), to.resolve(px, &tracked))
                {
                    line_points.extend([point(p), point(q)]);
                    line_colours.push(colour(state(s && t)));
                }
            }
            for (i, &p) in px.iter().enumerate().skip(k).take(n) {
                let fill = if tools.contains(&i) {
                    let [r, g, b, _] = state(tracked(i));
                    [r, g, b, 0.5]
                } else {
                    [0.0; 4]
                };
                circles.push(json!({
                    "timestamp": ts,
                    "position": point(p),
                    "diameter": diameter,
                    "thickness": 2.0,
                    "fill_color": colour(fill),
                    "outline_color": colour(state(tracked(i))),
                }));
            }
            if let Some(&p) = px.get(k) {
                texts.push(json!({
                    "timestamp": ts,
                    "position": point([p[0] + diameter, p[1] - diameter]),
                    "text": format!("{} {c}", label(kind)),
                    "font_size": font_size,
                    "text_color": colour(TEXT),
                    "background_color": colour(TEXT_BACKGROUND),
                }));
            }
            k += n;
        }
        if !line_points.is_empty() {
            points.push(json!({
                "timestamp": ts,
                "type": LINE_LIST,
                "points": line_points,
                "outline_color": colour(TRACKED),
                "outline_colors": line_colours,
                "thickness": 2.0,
            }));
        }
    }
    let mut status = format!("trial {} step {}", view.trial, view.record.telemetry.step);
    if a.reranked {
        status.push_str(" reranked");
    }
    if view.points_px.is_none() {
        status.push_str(" features lost");
    }
    texts.push(json!({
        "timestamp": ts,
        "position": {"x": 2.0, "y": font_size + 2.0},
        "text": status,
        "font_size": font_size,
        "text_color": colour(if view.points_px.is_some() { TEXT } else { LOST }),
        "background_color": colour(TEXT_BACKGROUND),
    }));
    json!({"circles": circles, "points": points, "texts": texts})
}
