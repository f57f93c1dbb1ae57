//! Criterion benchmark: one servoing step of the controller (3 error rows, 4 joints), no rendering.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use geotask_uvs::{ArmLimits, Observation, UvsController, UvsParams};
use nalgebra::DMatrix;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let limits = ArmLimits::new(
        vec![
            None,
            Some([-2.2, 2.2]),
            None,
            Some([-2.5, 2.5]),
            None,
            Some([-2.1, 2.1]),
            None,
        ],
        vec![0.8727; 7],
    )
    .unwrap();
    let mut ctl = UvsController::new(UvsParams::new(vec![0, 1, 3, 5]), limits).unwrap();
    ctl.set_jacobian(DMatrix::from_row_slice(
        3,
        4,
        &[
            0.9, -0.3, 0.2, 0.0, 0.1, 0.7, -0.4, 0.3, -0.2, 0.1, 0.5, 0.8,
        ],
    ))
    .unwrap();
    let mut q = [0.1, 0.2, 0.0, 0.3, 0.0, -0.2, 0.0];
    let mut k = 0u64;
    c.bench_function("uvs_step_3x4", |b| {
        b.iter(|| {
            k += 1;
            // Vary the observation slightly so Broyden updates run every step.
            let s = (k % 7) as f64 * 1e-3;
            q[0] = 0.1 + s;
            let e = [0.05 + s, -0.02, 0.01 * s];
            black_box(
                ctl.step(Observation {
                    q_rad: &q,
                    value: Some(&e),
                })
                .unwrap(),
            )
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
