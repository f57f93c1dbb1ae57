//! Criterion benchmarks of the features crate on a 640x480 image: FAST-9 alone, ORB
//! detect+describe (500 features), the KLT tracker and the segment detector.
//!
//! Run: `cargo bench -p geotask-features --bench orb -- --warm-up-time 1 --measurement-time 3`.
//! With `GEOTASK_BENCH_IMAGE=path.png` the ORB and FAST benches also run on that image
//! (e.g. one written by `shared/bench/orb_opencv.py --write-images`).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use geotask_features::{Orb, OrbParams, fast9, synthetic};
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

criterion_group!(benches, bench_orb);
criterion_main!(benches);
