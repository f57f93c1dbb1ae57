//! Criterion benchmark of the Gen3 chain: forward kinematics of every frame plus the 6x7
//! effector Jacobian into preallocated buffers (the controller's hot path), and FK of the
//! effector alone.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use geotask_kinova::gen3;
use nalgebra::{Isometry3, Matrix6xX};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let chain = gen3().unwrap();
    let q = [0.1, 0.4, -0.3, 1.2, 0.5, 0.9, -0.7];
    let mut poses = vec![Isometry3::identity(); chain.frames().len()];
    let mut jacobian = Matrix6xX::zeros(chain.dof());
    c.bench_function("gen3 fk + jacobian", |b| {
        b.iter(|| {
            chain
                .forward_and_jacobian_into(black_box(&q), &mut poses, &mut jacobian)
                .unwrap();
            black_box(&jacobian);
        })
    });
    c.bench_function("gen3 base_from_effector", |b| {
        b.iter(|| black_box(chain.base_from_effector(black_box(&q)).unwrap()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
