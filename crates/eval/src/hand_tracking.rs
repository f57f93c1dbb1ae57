//! The hand-tracking baseline of Table 5.1 (thesis 5.5, "Baselines (1)"): a person picks N
//! pairs of geometric features representing the task on the first frame and starts a
//! tracker on each; the baseline succeeds on a video when at least one pair is tracked, and
//! still correct, through every frame, and its ConAcc is then taken as 1 (the thesis gives
//! it no other value).
//!
//! In the simulator's terms:
//! - **The person's choice** is the ground truth's: the correct instances of the row's
//!   constraint among frame 0's candidates, by [`judge`] (the rule Acc uses), at most
//!   [`HandTrackingOptions::pairs`] of them (default [`DEFAULT_PAIRS`]). For PP the pairs
//!   that coincide at the goal ([`coincident_pp`]) come first; then instances sharing no
//!   feature with one already taken, so the N trackers are as redundant as the candidates
//!   allow; then the rest, in the admissible space's order.
//! - **The trackers** are the thesis's two (5.5.1: "a KLT point tracker and a moving edge
//!   tracker from the ViSP toolkit"): the project's pyramidal KLT ([`KltTracker`],
//!   forward-backward checked) on every distinct keypoint of the chosen pairs, and for PL /
//!   LL each segment followed as an edge by the moving-edge tracker ([`track_line`], ViSP's
//!   `vpMeLine`): its direction and its position across itself from the edge's sites, its
//!   motion along itself from its two endpoints' KLT tracks (an endpoint KLT lost keeps its
//!   last position on the line). [`HandTrackingOptions::edges`] `None` tracks the segment
//!   endpoints as points instead (the baseline before the moving-edge tracker existed).
//! - **Per frame**, a pair counts as correct when all its features are still tracked and
//!   the tracked positions, put into a frame of features of their own, are correct by
//!   [`judge`] against that frame's ground truth (the sim crate's [`Tolerances`], as for
//!   Acc). A lost keypoint stays lost ([`KltTracker::update`]), as does a segment whose edge
//!   the moving-edge tracker no longer finds, so its pair is wrong from then on.
//!
//! Per video: `acc`, the share of frames in which at least one pair is correct; `success`,
//! whether one is in every frame; `con_acc` 1 on success, else `None` (undefined, as in the
//! thesis). Nothing here trains, ranks or formats text for people.

use std::path::{Path, PathBuf};

use geotask_dataset::{Video, VideoOptions};
use geotask_features::{KltParams, KltTracker, MovingEdgeParams, Track, TrackStatus, track_line};
use geotask_geometry::{AdmissibleParams, AdmissibleSpace, ConstraintKind, ImageSize, Point};
use geotask_sim::truth::{FrameTruth, Tolerances};
use geotask_taskfn::{FrameInput, NodeRows};
use geotask_trainers::cache::FeatureSettings;
use geotask_trainers::video::video_sources;
use image::GrayImage;

use crate::error::{Error, Result};
use crate::judge::{coincident_pp, judge};
use crate::run::JudgedVideo;

/// The default number of tracked pairs N (the thesis leaves N to the person; five gives
/// each task's part corners or edges a few redundant trackers).
pub const DEFAULT_PAIRS: usize = 5;

/// How the baseline runs.
#[derive(Debug, Clone, PartialEq)]
pub struct HandTrackingOptions {
    /// The constraint type of the row.
    pub kind: ConstraintKind,
    /// N: the most pairs chosen on frame 0 (0 counts as 1).
    pub pairs: usize,
    /// The KLT tracker's settings (default: the features crate's, forward-backward 1 px).
    pub klt: KltParams,
    /// The moving-edge tracker of the segments (default [`MovingEdgeParams::default`]);
    /// `None`: each segment's endpoints tracked as KLT points.
    pub edges: Option<MovingEdgeParams>,
}

impl HandTrackingOptions {
    /// The defaults for constraint type `kind`: [`DEFAULT_PAIRS`] pairs, default KLT.
    pub fn new(kind: ConstraintKind) -> Self {
        Self {
            kind,
            pairs: DEFAULT_PAIRS,
            klt: KltParams::default(),
            edges: Some(MovingEdgeParams::default()),
        }
    }
}

/// One tracked pair over a video.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct TrackedPairReport {
    /// The instance in frame 0's candidates (`[keypoint, keypoint]`, `[keypoint, segment]`
    /// or `[segment, segment]`, as the admissible space).
    pub pair: [u16; 2],
    /// Frames in which it is correct.
    pub correct_frames: usize,
    /// Frames before its first lost point (all frames if none is lost).
    pub tracked_frames: usize,
}

/// The baseline on one video.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct HandTrackingVideo {
    /// The video file, as given.
    pub file: String,
    /// Frames judged.
    pub frames: usize,
    /// The share of frames in which at least one tracked pair is correct.
    pub acc: f64,
    /// Whether at least one tracked pair is correct in every frame (the thesis's success).
    pub success: bool,
    /// 1 on success; `None` otherwise (the thesis defines no value).
    pub con_acc: Option<f64>,
    /// Correct instances among frame 0's candidates (the chosen pairs are the first N).
    pub correct_at_start: usize,
    /// The chosen pairs, in the order chosen.
    pub pairs: Vec<TrackedPairReport>,
}

/// The baseline over every video of a row.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct HandTrackingReport {
    /// `pp`, `pl` or `ll`.
    pub constraint: &'static str,
    /// N, the most pairs chosen per video.
    pub pairs: usize,
    /// Mean per-video `acc`.
    pub acc: Option<f64>,
    /// The share of videos on which the baseline succeeds.
    pub success: Option<f64>,
    /// 1 when it succeeds on every video; `None` otherwise (or without videos).
    pub con_acc: Option<f64>,
    /// Per video, in the order given (a directory's videos sorted).
    pub videos: Vec<HandTrackingVideo>,
}

/// The keypoint and segment indices of `pair` for constraint type `kind`.
fn features_of(kind: ConstraintKind, pair: [u16; 2]) -> (Vec<u16>, Vec<u16>) {
    match kind {
        ConstraintKind::PointToPoint => (pair.to_vec(), Vec::new()),
        ConstraintKind::PointToLine => (vec![pair[0]], vec![pair[1]]),
        ConstraintKind::LineToLine => (Vec::new(), pair.to_vec()),
    }
}

/// The person's choice on frame 0 (see the module's documentation) and how many correct
/// instances there were.
fn choose_pairs(
    kind: ConstraintKind,
    first: &FrameInput,
    truth: &FrameTruth,
    size: ImageSize,
    tol: &Tolerances,
    n: usize,
) -> Result<(Vec<[u16; 2]>, usize)> {
    let (m, s) = (first.points.len(), first.segments.len());
    let caps = AdmissibleParams::new(m.clamp(1, usize::from(u16::MAX)), s.clamp(1, 65535))?;
    let space = AdmissibleSpace::build(kind, m, s, &caps);
    let correct: Vec<[u16; 2]> = space
        .pairs()
        .iter()
        .copied()
        .filter(|&p| judge(kind, first, truth, size, tol, p))
        .collect();
    let mut ordered: Vec<[u16; 2]> = Vec::with_capacity(correct.len());
    if kind == ConstraintKind::PointToPoint {
        ordered.extend(
            correct
                .iter()
                .copied()
                .filter(|&p| coincident_pp(first, truth, size, tol, p)),
        );
    }
    let rest: Vec<[u16; 2]> = correct
        .iter()
        .copied()
        .filter(|p| !ordered.contains(p))
        .collect();
    ordered.extend(rest);
    // Redundant trackers: first the instances sharing no feature with one already taken.
    let mut chosen: Vec<[u16; 2]> = Vec::with_capacity(n);
    let (mut used_points, mut used_segments) = (Vec::new(), Vec::new());
    for &p in &ordered {
        if chosen.len() == n {
            break;
        }
        let (kp, sg) = features_of(kind, p);
        if kp.iter().any(|k| used_points.contains(k))
            || sg.iter().any(|k| used_segments.contains(k))
        {
            continue;
        }
        used_points.extend(kp);
        used_segments.extend(sg);
        chosen.push(p);
    }
    for &p in &ordered {
        if chosen.len() == n {
            break;
        }
        if !chosen.contains(&p) {
            chosen.push(p);
        }
    }
    Ok((chosen, correct.len()))
}

/// The hand-tracking baseline on one video given as its frame-0 candidates `first`, its
/// grey frames in order (`images`, frame 0 first) and its per-frame ground truth
/// (`truths[t]` for frame `t`); `size` is the image the normalised coordinates refer to.
///
/// # Errors
/// [`Error::MissingTruth`] when a frame lacks ground truth or the images and the truths
/// differ in number; the features crate's when an image cannot be tracked (size limits, a
/// frame of another size).
pub fn hand_track(
    file: &str,
    first: &FrameInput,
    images: impl IntoIterator<Item = Result<GrayImage>>,
    truths: &[Option<FrameTruth>],
    size: ImageSize,
    tol: &Tolerances,
    options: &HandTrackingOptions,
) -> Result<HandTrackingVideo> {
    let kind = options.kind;
    let missing = |detail: &'static str| Error::MissingTruth {
        path: PathBuf::from(file),
        detail,
    };
    let Some(Some(truth0)) = truths.first() else {
        return Err(missing("hand tracking needs the ground truth of frame 0"));
    };
    let (pairs, correct_at_start) =
        choose_pairs(kind, first, truth0, size, tol, options.pairs.max(1))?;
    // Every distinct feature of the chosen pairs: keypoints, then segments (two endpoints).
    let (mut keypoints, mut segments): (Vec<u16>, Vec<u16>) = (Vec::new(), Vec::new());
    for &p in &pairs {
        let (kp, sg) = features_of(kind, p);
        for k in kp {
            if !keypoints.contains(&k) {
                keypoints.push(k);
            }
        }
        for k in sg {
            if !segments.contains(&k) {
                segments.push(k);
            }
        }
    }
    let px = |p: Point| {
        let (u, v) = size.to_pixels(p);
        [u as f32, v as f32]
    };
    let mut start: Vec<[f32; 2]> = Vec::with_capacity(keypoints.len() + 2 * segments.len());
    for &k in &keypoints {
        start.extend(first.points.get(usize::from(k)).map(|&p| px(p)));
    }
    for &k in &segments {
        if let Some(s) = first.segments.get(usize::from(k)) {
            start.push(px(s[0]));
            start.push(px(s[1]));
        }
    }
    // The chosen pairs re-indexed into the tracked frame: keypoint `k` of frame 0 is point
    // `keypoints.position(k)`, segment `k` is segment `segments.position(k)`.
    let position = |list: &[u16], k: u16| list.iter().position(|&x| x == k).map(|i| i as u16);
    let tracked_pairs: Vec<[u16; 2]> = pairs
        .iter()
        .map(|&p| match kind {
            ConstraintKind::PointToPoint => p.map(|k| position(&keypoints, k).unwrap_or(u16::MAX)),
            ConstraintKind::PointToLine => [
                position(&keypoints, p[0]).unwrap_or(u16::MAX),
                position(&segments, p[1]).unwrap_or(u16::MAX),
            ],
            ConstraintKind::LineToLine => p.map(|k| position(&segments, k).unwrap_or(u16::MAX)),
        })
        .collect();
    let n_points = keypoints.len();
    // Which tracked points (indices into `start`) a pair needs.
    let needs = |pair: [u16; 2]| -> Vec<usize> {
        let seg = |s: u16| {
            [
                n_points + 2 * usize::from(s),
                n_points + 2 * usize::from(s) + 1,
            ]
        };
        match kind {
            ConstraintKind::PointToPoint => pair.iter().map(|&k| usize::from(k)).collect(),
            ConstraintKind::PointToLine => {
                let mut v = vec![usize::from(pair[0])];
                v.extend(seg(pair[1]));
                v
            }
            ConstraintKind::LineToLine => seg(pair[0]).into_iter().chain(seg(pair[1])).collect(),
        }
    };
    let mut tracker = KltTracker::new(options.klt.clone())?;
    let mut reports: Vec<TrackedPairReport> = pairs
        .iter()
        .map(|&pair| TrackedPairReport {
            pair,
            correct_frames: 0,
            tracked_frames: 0,
        })
        .collect();
    let mut lost = vec![false; pairs.len()];
    let (mut frames, mut hits) = (0usize, 0usize);
    // The moving-edge state: the previous frame, each segment's endpoints (pixels) in it,
    // and whether its edge is still found.
    let mut previous: Option<GrayImage> = None;
    let mut ends: Vec<[[f64; 2]; 2]> = (0..segments.len())
        .map(|k| {
            let at = |i: usize| start.get(i).map_or([0.0; 2], |p| p.map(f64::from));
            [at(n_points + 2 * k), at(n_points + 2 * k + 1)]
        })
        .collect();
    let mut edge_found = vec![true; segments.len()];
    for (t, image) in images.into_iter().enumerate() {
        let image = image?;
        let truth = truths
            .get(t)
            .and_then(Option::as_ref)
            .ok_or_else(|| missing("hand tracking needs the ground truth of every frame"))?;
        let mut tracks: Vec<Track> = if t == 0 {
            tracker.start(&image, &start)?;
            tracker.tracks().to_vec()
        } else {
            tracker.update(&image)?.to_vec()
        };
        if let (Some(me), Some(prev)) = (&options.edges, &previous) {
            for (k, (seg, found)) in ends.iter_mut().zip(&mut edge_found).enumerate() {
                if !*found {
                    continue;
                }
                // The guess along the edge: each endpoint's KLT track, else where it was.
                let mut guess = *seg;
                for (e, g) in guess.iter_mut().enumerate() {
                    if let Some(tr) = tracks
                        .get(n_points + 2 * k + e)
                        .filter(|tr| tr.is_tracked())
                    {
                        *g = [f64::from(tr.x), f64::from(tr.y)];
                    }
                }
                let followed = track_line(prev, &image, *seg, guess, me)?;
                *found = followed.found;
                *seg = followed.endpoints_px;
            }
        }
        if options.edges.is_some() {
            // The segments' endpoints and status are the moving edges' (the judge reads the
            // positions; `needs` reads the status).
            for (k, (seg, &found)) in ends.iter().zip(&edge_found).enumerate() {
                for (e, p) in seg.iter().enumerate() {
                    if let Some(tr) = tracks.get_mut(n_points + 2 * k + e) {
                        *tr = Track {
                            x: p[0] as f32,
                            y: p[1] as f32,
                            status: if found {
                                TrackStatus::Tracked
                            } else {
                                TrackStatus::LowTexture
                            },
                            ..*tr
                        };
                    }
                }
            }
            previous = Some(image);
        }
        // The tracked positions as a frame of features of their own (the judge reads only
        // the points and segments): the keypoints, then the segments' endpoint pairs.
        let positions = tracks
            .iter()
            .map(|tr| size.normalise(f64::from(tr.x), f64::from(tr.y)))
            .collect::<std::result::Result<Vec<Point>, _>>()?;
        let (points, ends) = positions.split_at(n_points.min(positions.len()));
        let (points, segs) = (
            points.to_vec(),
            ends.chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
        );
        let tracked_frame = FrameInput {
            feature_settings: first.feature_settings,
            points,
            segments: segs,
            rows: NodeRows {
                dim: 0,
                values: Vec::new(),
            },
        };
        let mut any = false;
        for ((report, &pair), lost) in reports.iter_mut().zip(&tracked_pairs).zip(&mut lost) {
            *lost |= !needs(pair)
                .iter()
                .all(|&i| tracks.get(i).is_some_and(Track::is_tracked));
            if *lost {
                continue;
            }
            report.tracked_frames += 1;
            if judge(kind, &tracked_frame, truth, size, tol, pair) {
                report.correct_frames += 1;
                any = true;
            }
        }
        frames += 1;
        hits += usize::from(any);
    }
    if frames != truths.len() {
        return Err(missing(
            "the video's frames and its ground truth differ in number",
        ));
    }
    let success = frames > 0 && hits == frames;
    Ok(HandTrackingVideo {
        file: file.to_owned(),
        frames,
        acc: hits as f64 / frames.max(1) as f64,
        success,
        con_acc: success.then_some(1.0),
        correct_at_start,
        pairs: reports,
    })
}

/// The hand-tracking baseline on every video of `data` (directories, every `.mcap` inside,
/// or files), whose frame-0 candidates are extracted with `settings` (through the features
/// cache: `cache`, or `.features-cache` inside each data directory, as [`crate::evaluate_run`]).
///
/// # Errors
/// When a video cannot be read or lacks ground truth in a frame, or a frame cannot be
/// tracked.
pub fn hand_track_videos(
    data: &[PathBuf],
    settings: &FeatureSettings,
    cache: Option<&Path>,
    options: &HandTrackingOptions,
) -> Result<HandTrackingReport> {
    let mut videos = Vec::new();
    for (path, cache_dir) in video_sources(data, cache)? {
        let JudgedVideo {
            video: v,
            size,
            tol,
            truths,
        } = JudgedVideo::load(&path, settings, &cache_dir)?;
        let Some(first) = v.demo.frames.first() else {
            return Err(Error::MissingTruth {
                path,
                detail: "the video has no frames",
            });
        };
        let video = Video::open(&path, &VideoOptions::default())?;
        let images = video.frames()?.map(|frame| {
            let frame = frame?;
            Ok(geotask_features::to_gray(&frame.image)?)
        });
        let file = path.display().to_string();
        videos.push(hand_track(
            &file, first, images, &truths, size, &tol, options,
        )?);
    }
    let n = videos.len();
    let mean = |f: &dyn Fn(&HandTrackingVideo) -> f64| {
        (n > 0).then(|| videos.iter().map(f).sum::<f64>() / n as f64)
    };
    let acc = mean(&|v| v.acc);
    let success = mean(&|v| f64::from(u8::from(v.success)));
    Ok(HandTrackingReport {
        constraint: options.kind.short_name(),
        pairs: options.pairs.max(1),
        acc,
        success,
        con_acc: (n > 0 && videos.iter().all(|v| v.success)).then_some(1.0),
        videos,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture::{frame, ll, pp, size, truth};

    /// A smooth field of crossing waves (texture everywhere, so every window tracks),
    /// translated by `(tx, ty)` pixels.
    fn field(tx: f64, ty: f64) -> GrayImage {
        let waves = [
            (0.21, 0.07, 0.3, 30.0),
            (-0.09, 0.23, 1.1, 28.0),
            (0.13, -0.17, 2.0, 25.0),
            (0.31, 0.27, 0.7, 15.0),
        ];
        GrayImage::from_fn(640, 480, |x, y| {
            let (x, y) = (f64::from(x) - tx, f64::from(y) - ty);
            let v: f64 = waves
                .iter()
                .map(|&(kx, ky, phase, amp)| amp * (kx * x + ky * y + phase).sin())
                .sum();
            image::Luma([(128.0 + v).round().clamp(0.0, 255.0) as u8])
        })
    }

    /// The fixture's truth with every point and segment moved by `(dx, dy)` pixels.
    fn moved(mut t: FrameTruth, dx: f64, dy: f64) -> FrameTruth {
        for p in &mut t.points {
            p.u_px += dx;
            p.v_px += dy;
        }
        for s in &mut t.segments {
            for e in &mut s.endpoints_px {
                e[0] += dx;
                e[1] += dy;
            }
        }
        t
    }

    fn run(
        kind: ConstraintKind,
        images: Vec<GrayImage>,
        truths: &[Option<FrameTruth>],
    ) -> HandTrackingVideo {
        run_with(&HandTrackingOptions::new(kind), images, truths)
    }

    fn run_with(
        options: &HandTrackingOptions,
        images: Vec<GrayImage>,
        truths: &[Option<FrameTruth>],
    ) -> HandTrackingVideo {
        let tol = Tolerances::default();
        hand_track(
            "v",
            &frame(),
            images.into_iter().map(Ok),
            truths,
            size(),
            &tol,
            options,
        )
        .unwrap()
    }

    #[test]
    fn the_choice_puts_coincident_then_disjoint_pairs_first() {
        let (f, t, tol) = (frame(), truth(vec![pp()]), Tolerances::default());
        let kind = ConstraintKind::PointToPoint;
        let (chosen, correct) = choose_pairs(kind, &f, &t, size(), &tol, 5).unwrap();
        assert_eq!(correct, 4);
        assert_eq!(chosen, [[0, 1], [3, 4], [0, 4], [1, 3]]);
        let (one, _) = choose_pairs(kind, &f, &t, size(), &tol, 1).unwrap();
        assert_eq!(one, [[0, 1]]);
    }

    #[test]
    fn a_slowly_moving_scene_is_tracked_throughout() {
        // The whole scene slides 1 px right and 0.5 px down per frame: 15 px in all, more
        // than the keypoint radius, so a tracker that stood still would fail.
        let n = 16;
        let images = (0..n).map(|t| field(t as f64, 0.5 * t as f64)).collect();
        let truths: Vec<_> = (0..n)
            .map(|t| Some(moved(truth(vec![pp()]), t as f64, 0.5 * t as f64)))
            .collect();
        let v = run(ConstraintKind::PointToPoint, images, &truths);
        assert_eq!(v.frames, n);
        assert!(v.acc > 0.99, "{v:?}");
        assert!(v.success && v.con_acc == Some(1.0), "{v:?}");
        assert_eq!(v.pairs.len(), 4);
        assert!(v.pairs.iter().all(|p| p.correct_frames == n), "{v:?}");
    }

    #[test]
    fn segments_sliding_with_the_scene_are_tracked() {
        let n = 8;
        let images = (0..n).map(|t| field(t as f64, 0.0)).collect();
        let truths: Vec<_> = (0..n)
            .map(|t| Some(moved(truth(vec![ll()]), t as f64, 0.0)))
            .collect();
        let v = run(ConstraintKind::LineToLine, images, &truths);
        assert_eq!(v.pairs.len(), 1, "segments 0 and 1, in either order once");
        assert_eq!(v.pairs[0].pair, [0, 1]);
        assert!(v.success && v.acc > 0.99, "{v:?}");
    }

    /// The wave field with the fixture's segments 0 and 1 as the top edges of two bright
    /// bars, everything moved by `dx` pixels; `occluded`: a flat square over segment 0's
    /// right end.
    fn bars(dx: f64, occluded: bool) -> GrayImage {
        let mut img = field(dx, 0.0);
        let tops = [
            ([105.0, 302.0], [195.0, 301.0]),
            ([310.0, 349.0], [440.0, 352.0]),
        ];
        for (x, y, px) in img.enumerate_pixels_mut() {
            let (x, y) = (f64::from(x), f64::from(y));
            for (a, b) in tops {
                let (a0, b0) = (a[0] + dx, b[0] + dx);
                let top = a[1] + (b[1] - a[1]) * (x - a0) / (b0 - a0);
                if (a0..=b0).contains(&x) && y >= top && y <= top + 18.0 {
                    px.0[0] = 235;
                }
            }
            if occluded && (170.0..=230.0).contains(&(x - dx)) && (280.0..=330.0).contains(&y) {
                px.0[0] = 128;
            }
        }
        img
    }

    #[test]
    fn a_segment_whose_end_is_hidden_is_still_followed_as_an_edge() {
        // The bars move 1 px a frame for four frames, then stand while a flat square hides
        // segment 0's right end: its KLT endpoint is lost, its edge is not.
        let n = 8;
        let shift = |t: usize| t.min(3) as f64;
        let images: Vec<GrayImage> = (0..n).map(|t| bars(shift(t), t >= 4)).collect();
        let truths: Vec<_> = (0..n)
            .map(|t| Some(moved(truth(vec![ll()]), shift(t), 0.0)))
            .collect();
        let v = run(ConstraintKind::LineToLine, images.clone(), &truths);
        assert!(v.success && v.acc > 0.99, "{v:?}");
        // The same pair with the endpoints tracked as points is lost with the hidden end.
        let options = HandTrackingOptions {
            edges: None,
            ..HandTrackingOptions::new(ConstraintKind::LineToLine)
        };
        let points = run_with(&options, images, &truths);
        assert!(!points.success && points.acc < 0.6, "{points:?}");
    }

    #[test]
    fn a_pair_whose_points_are_lost_is_not_correct() {
        // A still scene whose texture vanishes at frame 4: every point is lost there (too
        // little texture) and stays at its last position, which is still on the truth; the
        // pairs must count as wrong from then on.
        let n = 8;
        let images = (0..n)
            .map(|t| {
                if t < 4 {
                    field(0.0, 0.0)
                } else {
                    GrayImage::from_pixel(640, 480, image::Luma([128]))
                }
            })
            .collect();
        let truths: Vec<_> = (0..n).map(|_| Some(truth(vec![pp()]))).collect();
        let v = run(ConstraintKind::PointToPoint, images, &truths);
        assert_eq!(v.acc, 0.5, "{v:?}");
        assert!(!v.success && v.con_acc.is_none());
        assert!(
            v.pairs
                .iter()
                .all(|p| p.tracked_frames == 4 && p.correct_frames == 4)
        );
    }

    #[test]
    fn no_correct_instance_on_frame_0_fails_and_missing_truth_is_an_error() {
        let n = 3;
        let images: Vec<GrayImage> = (0..n).map(|_| field(0.0, 0.0)).collect();
        // A truth whose tool corners are far from every keypoint.
        let far = moved(truth(vec![pp()]), 200.0, 200.0);
        let truths: Vec<_> = (0..n).map(|_| Some(far.clone())).collect();
        let v = run(ConstraintKind::PointToPoint, images.clone(), &truths);
        assert!(v.pairs.is_empty() && v.acc == 0.0 && !v.success);
        let options = HandTrackingOptions::new(ConstraintKind::PointToPoint);
        let tol = Tolerances::default();
        let truths = [Some(truth(vec![pp()])), None, None];
        let err = hand_track(
            "v",
            &frame(),
            images.into_iter().map(Ok),
            &truths,
            size(),
            &tol,
            &options,
        );
        assert!(matches!(err, Err(Error::MissingTruth { .. })));
    }
}
