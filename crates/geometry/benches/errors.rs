//! Criterion benchmark: the error of every PP instance at m = 60 and every LL instance at s = 64.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use geotask_geometry::{AdmissibleParams, AdmissibleSpace, ConstraintKind, Point, Segment};
use std::hint::black_box;

/// Deterministic pseudo-random coordinates in [-1, 1] (a fixed LCG; no RNG dependency).
fn coords(n: usize, seed: u64) -> Vec<f64> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let params = AdmissibleParams::default();
    let xy = coords(120, 1);
    let points: Vec<Point> = xy.chunks(2).map(|c| Point { x: c[0], y: c[1] }).collect();
    let pp = AdmissibleSpace::build(ConstraintKind::PointToPoint, 60, 0, &params);
    let mut out = vec![0.0; pp.len()];
    let mut g = c.benchmark_group("error_norms");
    g.throughput(Throughput::Elements(pp.len() as u64));
    g.bench_function("pp_m60_1770_instances", |b| {
        b.iter(|| pp.error_norms(black_box(&points), &[], &mut out).unwrap())
    });

    let xy = coords(256, 2);
    let segments: Vec<Segment> = xy
        .chunks(4)
        .map(|c| [Point { x: c[0], y: c[1] }, Point { x: c[2], y: c[3] }])
        .collect();
    let ll = AdmissibleSpace::build(ConstraintKind::LineToLine, 0, 64, &params);
    let mut out = vec![0.0; ll.len()];
    g.throughput(Throughput::Elements(ll.len() as u64));
    g.bench_function("ll_s64_2016_instances", |b| {
        b.iter(|| ll.error_norms(&[], black_box(&segments), &mut out).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
