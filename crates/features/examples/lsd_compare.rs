//! The project's side of `bench/reference/lsd_opencv.py`: on each image of a folder, times
//! [`LineDetector::detect`] (default settings but no cap on the count, one thread) as the
//! fastest and the median of N calls, and, where the script wrote OpenCV's segments
//! (`NAME.lsd.json`), the recall of OpenCV's long segments: the share of them that one of
//! ours covers (both endpoints within 3 px of our segment's line, direction within 5
//! degrees, overlapping along it by at least 80 %), and the same the other way round; where
//! the folder holds the script's synthetic scenes (`NAME.truth.json`), the recall of the
//! true edges of at least MIN_LENGTH px by ours and by OpenCV's segments, scored alike (an
//! edge is found when segments lying on it cover 80 % of it), with a total line. One
//! JSON line per image, with a fingerprint of every output bit (to check that a speed-up
//! leaves the segments unchanged).
//!
//! Run: `cargo run -p geotask-features --profile test --example lsd_compare -- IMAGE_DIR
//! [SEGMENT_DIR] [CALLS] [MIN_LENGTH]`.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use geotask_features::{LineDetector, LsdParams, load_gray};
use std::path::Path;
use std::time::Instant;

type Seg = [f64; 4];

fn length(s: &Seg) -> f64 {
    (s[2] - s[0]).hypot(s[3] - s[1])
}

/// Whether `b` covers `a`: `a`'s endpoints near `b`'s line, parallel, and `a` overlapping
/// `b` along it by at least 80 % of `a`'s length.
fn covers(b: &Seg, a: &Seg) -> bool {
    let lb = length(b);
    let la = length(a);
    if lb < 1e-9 || la < 1e-9 {
        return false;
    }
    let (ux, uy) = ((b[2] - b[0]) / lb, (b[3] - b[1]) / lb);
    let (vx, vy) = ((a[2] - a[0]) / la, (a[3] - a[1]) / la);
    if (ux * vx + uy * vy).abs() < 5f64.to_radians().cos() {
        return false;
    }
    let dist = |x: f64, y: f64| ((x - b[0]) * uy - (y - b[1]) * ux).abs();
    if dist(a[0], a[1]) > 3.0 || dist(a[2], a[3]) > 3.0 {
        return false;
    }
    let along = |x: f64, y: f64| (x - b[0]) * ux + (y - b[1]) * uy;
    let (t0, t1) = (along(a[0], a[1]), along(a[2], a[3]));
    let (lo, hi) = (t0.min(t1), t0.max(t1));
    let overlap = hi.min(lb) - lo.max(0.0);
    overlap >= 0.8 * la
}

/// The share of the true edge `e` that segments lying on it cover (union of their
/// projections; a segment lies on it when both its endpoints are within 2 px of the edge's
/// line and its direction is within 5 degrees of the edge's).
fn coverage(e: &Seg, by: &[Seg]) -> f64 {
    let le = length(e);
    let (ux, uy) = ((e[2] - e[0]) / le, (e[3] - e[1]) / le);
    let mut spans: Vec<(f64, f64)> = by
        .iter()
        .filter(|b| {
            let lb = length(b);
            let (vx, vy) = ((b[2] - b[0]) / lb, (b[3] - b[1]) / lb);
            let dist = |x: f64, y: f64| ((x - e[0]) * uy - (y - e[1]) * ux).abs();
            lb > 1e-9
                && (ux * vx + uy * vy).abs() >= 5f64.to_radians().cos()
                && dist(b[0], b[1]) <= 2.0
                && dist(b[2], b[3]) <= 2.0
        })
        .map(|b| {
            let along = |x: f64, y: f64| (x - e[0]) * ux + (y - e[1]) * uy;
            let (t0, t1) = (along(b[0], b[1]), along(b[2], b[3]));
            (t0.min(t1).max(0.0), t0.max(t1).min(le))
        })
        .filter(|(a, b)| b > a)
        .collect();
    spans.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut covered, mut end) = (0.0, f64::NEG_INFINITY);
    for (a, b) in spans {
        if b > end {
            covered += b - a.max(end);
            end = b;
        }
    }
    covered / le
}

/// True edges of at least `min_len` px, and how many of them `by` covers by 80 % or more.
fn truth_recall(edges: &[Seg], by: &[Seg], min_len: f64) -> (usize, usize) {
    let long: Vec<&Seg> = edges.iter().filter(|e| length(e) >= min_len).collect();
    let hit = long.iter().filter(|e| coverage(e, by) >= 0.8).count();
    (hit, long.len())
}

fn read_segments(file: &Path, key: &str) -> Option<Vec<Seg>> {
    let text = std::fs::read_to_string(file).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    Some(
        v[key]
            .as_array()?
            .iter()
            .map(|s| {
                let f = |i: usize| s[i].as_f64().unwrap_or(f64::NAN);
                [f(0), f(1), f(2), f(3)]
            })
            .collect(),
    )
}

fn recall(of: &[Seg], by: &[Seg], min_len: f64) -> (usize, usize) {
    let long: Vec<&Seg> = of.iter().filter(|s| length(s) >= min_len).collect();
    let hit = long
        .iter()
        .filter(|a| by.iter().any(|b| covers(b, a)))
        .count();
    (hit, long.len())
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dir = Path::new(
        args.first()
            .expect("usage: lsd_compare IMAGE_DIR [SEGMENT_DIR] [CALLS] [MIN_LENGTH]"),
    );
    let seg_dir = args.get(1).map(Path::new);
    let calls: usize = args.get(2).map_or(30, |c| c.parse().unwrap());
    let min_len: f64 = args.get(3).map_or(40.0, |c| c.parse().unwrap());
    let det = LineDetector::new(LsdParams {
        max_segments: usize::MAX,
        ..LsdParams::default()
    })
    .unwrap();
    let mut names: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    names.sort();
    // True long edges, found by ours, found by OpenCV (scenes with a truth file only).
    let mut totals = [0usize; 3];
    for path in names {
        let img = load_gray(&path).unwrap();
        let stem = path.file_stem().unwrap().to_string_lossy().to_string();
        let mut times = Vec::with_capacity(calls);
        let mut segs = Vec::new();
        for _ in 0..calls {
            let start = Instant::now();
            segs = det.detect(&img).unwrap();
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
        times.sort_by(f64::total_cmp);
        let ours: Vec<Seg> = segs
            .iter()
            .map(|s| {
                [
                    f64::from(s.x0),
                    f64::from(s.y0),
                    f64::from(s.x1),
                    f64::from(s.y1),
                ]
            })
            .collect();
        // FNV-1a over every field's bits: equal fingerprints mean bit-identical output.
        let mut fingerprint = 0xcbf2_9ce4_8422_2325u64;
        for s in &segs {
            for v in [s.x0, s.y0, s.x1, s.y1, s.width_px, s.significance] {
                fingerprint = (fingerprint ^ u64::from(v.to_bits())).wrapping_mul(0x100_0000_01b3);
            }
        }
        let mut line = serde_json::json!({
            "image": stem,
            "fingerprint": format!("{fingerprint:016x}"),
            "segments": ours.len(),
            "long": ours.iter().filter(|s| length(s) >= min_len).count(),
            "min_ms": times[0],
            "median_ms": times[calls / 2],
        });
        if let Some(sd) = seg_dir {
            let cv = read_segments(&sd.join(format!("{stem}.lsd.json")), "segments");
            if let Some(cv) = &cv {
                let (hit, n) = recall(cv, &ours, min_len);
                let (back, m) = recall(&ours, cv, min_len);
                line["opencv_long"] = n.into();
                line["opencv_long_found_by_ours"] = hit.into();
                line["ours_long_found_by_opencv"] = back.into();
                line["ours_long"] = m.into();
            }
            if let Some(edges) = read_segments(&sd.join(format!("{stem}.truth.json")), "edges") {
                let (hit, n) = truth_recall(&edges, &ours, min_len);
                line["true_long"] = n.into();
                line["true_long_found_by_ours"] = hit.into();
                totals[0] += n;
                totals[1] += hit;
                if let Some(cv) = &cv {
                    let (hit, _) = truth_recall(&edges, cv, min_len);
                    line["true_long_found_by_opencv"] = hit.into();
                    totals[2] += hit;
                }
            }
        }
        println!("{line}");
    }
    if totals[0] > 0 {
        let line = serde_json::json!({
            "total_true_long": totals[0],
            "found_by_ours": totals[1],
            "found_by_opencv": totals[2],
        });
        println!("{line}");
    }
}
