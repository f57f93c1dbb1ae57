//! Criterion benchmark of the segment detector as `bench/reference/lsd_opencv.py` times
//! OpenCV's: `LineDetector::detect` with the default settings but no cap on the count, one
//! thread, on every PNG of `GEOTASK_LSD_IMAGES` (e.g. the photographs `orb_opencv.py
//! --write-images DIR` writes), or on a synthetic 640x480 texture when it is unset.
//!
//! Run: `GEOTASK_LSD_IMAGES=/tmp/orb-images cargo bench -p geotask-features --bench lsd
//! --profile test -- --warm-up-time 1 --measurement-time 3`.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use geotask_features::{LineDetector, LsdParams, load_gray, synthetic};
use std::hint::black_box;

fn images() -> Vec<(String, image::GrayImage)> {
    let Ok(dir) = std::env::var("GEOTASK_LSD_IMAGES") else {
        eprintln!("GEOTASK_LSD_IMAGES unset: timing a synthetic texture only");
        return vec![("texture".to_string(), synthetic::texture(640, 480, 3))];
    };
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|p| {
            let name = p.file_stem().unwrap().to_string_lossy().to_string();
            (name, load_gray(p).unwrap())
        })
        .collect()
}

fn bench_lsd(c: &mut Criterion) {
    let det = LineDetector::new(LsdParams {
        max_segments: usize::MAX,
        ..LsdParams::default()
    })
    .unwrap();
    for (name, img) in images() {
        c.bench_function(&format!("lsd_{name}"), |b| {
            b.iter(|| det.detect(black_box(&img)).unwrap())
        });
    }
}

criterion_group!(benches, bench_lsd);
criterion_main!(benches);
