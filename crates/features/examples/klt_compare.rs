//! The project's side of `bench/reference/klt_opencv.py`: on each frame pair that script
//! writes, times [`KltTracker::track_frames`] (both pyramids built in the call, 21x21
//! window, 3 levels, forward only, one thread) as the fastest and the median of N calls,
//! and reports the kept count, the share of OpenCV's kept points also kept, and the error
//! of the kept points against the known motion. One JSON line per pair.
//!
//! Run: `cargo run -p geotask-features --profile test --example klt_compare -- DIR [CALLS]`
//! (without DIR: the synthetic pair).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

#[path = "../benches/klt_pairs.rs"]
mod klt_pairs;

use geotask_features::KltTracker;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let pairs = match args.first() {
        Some(dir) => klt_pairs::read_pairs(std::path::Path::new(dir)).unwrap(),
        None => vec![klt_pairs::synthetic_pair()],
    };
    let calls: usize = args.get(1).map_or(200, |c| c.parse().unwrap());
    // GEOTASK_KLT_DUMP=1: also one line per point whose error passes 0.5 px or that is lost.
    let dump = std::env::var("GEOTASK_KLT_DUMP").is_ok();
    let tracker = KltTracker::new(klt_pairs::opencv_params()).unwrap();
    for pair in &pairs {
        let mut times = Vec::with_capacity(calls);
        let mut tracks = Vec::new();
        for _ in 0..calls {
            let start = Instant::now();
            tracks = tracker
                .track_frames(&pair.a, &pair.b, &pair.points)
                .unwrap();
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
        times.sort_by(f64::total_cmp);
        let mut errors: Vec<f64> = pair
            .points
            .iter()
            .zip(&tracks)
            .filter(|(_, t)| t.is_tracked())
            .map(|(p, t)| {
                let q = pair.truth(*p);
                (f64::from(t.x) - q[0]).hypot(f64::from(t.y) - q[1])
            })
            .collect();
        errors.sort_by(f64::total_cmp);
        if dump {
            for (i, (p, t)) in pair.points.iter().zip(&tracks).enumerate() {
                let q = pair.truth(*p);
                let e = (f64::from(t.x) - q[0]).hypot(f64::from(t.y) - q[1]);
                if !t.is_tracked() || e > 0.5 {
                    eprintln!(
                        "{} #{i} at ({}, {}) truth ({:.2}, {:.2}) ours ({:.2}, {:.2}) {:?} error {e:.2}",
                        pair.name, p[0], p[1], q[0], q[1], t.x, t.y, t.status
                    );
                }
            }
        }
        let kept = errors.len();
        let (kept_of_opencv, opencv_kept) = match &pair.opencv_status {
            Some(s) => {
                let cv: Vec<usize> = (0..s.len()).filter(|&i| s[i] == 1).collect();
                let both = cv.iter().filter(|&&i| tracks[i].is_tracked()).count();
                (Some(both), Some(cv.len()))
            }
            None => (None, None),
        };
        let mut lost = std::collections::BTreeMap::new();
        for t in tracks.iter().filter(|t| !t.is_tracked()) {
            *lost.entry(format!("{:?}", t.status)).or_insert(0usize) += 1;
        }
        let line = serde_json::json!({
            "lost": lost,
            "image": pair.name,
            "points": pair.points.len(),
            "kept": kept,
            "opencv_kept": opencv_kept,
            "kept_of_opencv_kept": kept_of_opencv,
            "median_error_px": errors.get(kept / 2),
            "mean_error_px": if kept > 0 { Some(errors.iter().sum::<f64>() / kept as f64) } else { None },
            "within_0_5px": errors.iter().filter(|&&e| e < 0.5).count(),
            "min_ms": times[0],
            "median_ms": times[calls / 2],
        });
        println!("{line}");
    }
}
