//! Criterion benchmarks of the features crate on a 640x480 image: FAST-9 alone, ORB
//! detect+describe (500 features), the KLT tracker and the segment detector.
//!
//! Run: `cargo bench -p geotask-features --bench orb -- --warm-up-time 1 --measurement-time 3`.
//! With `GEOTASK_BENCH_IMAGE=path.png` the ORB and FAST benches also run on that image
//! (e.g. one written by `bench/reference/orb_opencv.py --write-images`).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use geotask_features::{
    KltParams, KltTracker, LineDetector, LsdParams, Orb, OrbParams, fast9, synthetic,
};
use std::hint::black_box;

fn images() -> Vec<(String, image::GrayImage)> {
    let mut v = vec![("texture".to_string(), synthetic::texture(640, 480, 3))];
    if let Ok(p) = std::env::var("GEOTASK_BENCH_IMAGE") {
        v.push((
            "file".to_string(),
            geotask_features::load_gray(std::path::Path::new(&p)).unwrap(),
        ));
    }
    v
}

fn bench_orb(c: &mut Criterion) {
    let orb = Orb::new(OrbParams::default()).unwrap();
    for (name, img) in images() {
        c.bench_function(&format!("fast9_640x480_{name}"), |b| {
            b.iter(|| fast9(black_box(&img), 20, true).unwrap())
        });
        c.bench_function(&format!("orb_detect_describe_640x480_500_{name}"), |b| {
            b.iter(|| orb.detect_and_describe(black_box(&img)).unwrap())
        });
    }
}

fn bench_klt_lsd(c: &mut Criterion) {
    // Two 640x480 crops of one render, offset by (2, 1) px: a known translation.
    let big = synthetic::texture(660, 500, 3);
    let a = image::imageops::crop_imm(&big, 2, 1, 640, 480).to_image();
    let b = image::imageops::crop_imm(&big, 0, 0, 640, 480).to_image();
    let tracker = KltTracker::new(KltParams::default()).unwrap();
    let points: Vec<[f32; 2]> = (0..100)
        .map(|i| [40.0 + (i % 10) as f32 * 56.0, 40.0 + (i / 10) as f32 * 40.0])
        .collect();
    let (pa, pb) = (tracker.pyramid(&a).unwrap(), tracker.pyramid(&b).unwrap());
    c.bench_function("klt_pyramid_640x480", |bch| {
        bch.iter(|| tracker.pyramid(black_box(&a)).unwrap())
    });
    c.bench_function("klt_track_100_points_with_fb", |bch| {
        bch.iter(|| {
            tracker
                .track(black_box(&pa), black_box(&pb), &points)
                .unwrap()
        })
    });
    let lines = LineDetector::new(LsdParams::default()).unwrap();
    c.bench_function("lsd_640x480_texture", |bch| {
        bch.iter(|| lines.detect(black_box(&a)).unwrap())
    });
}

criterion_group!(benches, bench_orb, bench_klt_lsd);
criterion_main!(benches);
