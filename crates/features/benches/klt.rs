//! Criterion benchmark of the KLT tracker in the shape of OpenCV's `calcOpticalFlowPyrLK`
//! call: both pyramids built in the call, 21x21 window, 3 levels, forward only, on the
//! frame pairs `bench/reference/klt_opencv.py --write-pairs DIR` writes (100
//! `goodFeaturesToTrack` corners each), or on a synthetic pair when `GEOTASK_KLT_PAIRS` is
//! unset.
//!
//! Run: `GEOTASK_KLT_PAIRS=/tmp/klt-pairs cargo bench -p geotask-features --bench klt
//! --profile test -- --warm-up-time 1 --measurement-time 3`.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

mod klt_pairs;

use criterion::{Criterion, criterion_group, criterion_main};
use geotask_features::KltTracker;
use std::hint::black_box;

fn bench_klt(c: &mut Criterion) {
    let tracker = KltTracker::new(klt_pairs::opencv_params()).unwrap();
    for pair in klt_pairs::pairs_from_env() {
        c.bench_function(
            &format!("klt_call_{}_{}pts", pair.name, pair.points.len()),
            |b| {
                b.iter(|| {
                    tracker
                        .track_frames(black_box(&pair.a), black_box(&pair.b), &pair.points)
                        .unwrap()
                })
            },
        );
    }
    let pair = klt_pairs::synthetic_pair();
    c.bench_function("klt_pyramid_640x480", |b| {
        b.iter(|| tracker.pyramid(black_box(&pair.a)).unwrap())
    });
}

criterion_group!(benches, bench_klt);
criterion_main!(benches);
