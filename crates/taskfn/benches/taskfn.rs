#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]
//! Task-function speed at the sizes of `bench/reference/torch_taskfn.py`: m = 60 keypoints with
//! 20x20 patches -> 1770 PP instances, hidden 64, K = 5; inference (forward + softmax + top-1)
//! (the fused path of `rank`, and burn's forward) and one training step's forward + backward
//! of `sum_j g_j e_j` (through burn's autodiff, and the taped path `GraphStep` that training
//! uses), on ndarray and flex. `TASKFN_BENCH_K` / `TASKFN_BENCH_HIDDEN` change the
//! sizes; `RAYON_NUM_THREADS=1` keeps burn-flex's GEMM on one thread.
//! Run: `cargo bench -p geotask-taskfn --bench taskfn -- --warm-up-time 1 --measurement-time 3`.

use criterion::{Criterion, criterion_group, criterion_main};
use geotask_geometry::{ConstraintKind, Point};
use geotask_taskfn::burn::tensor::activation::softmax;
use geotask_taskfn::burn::tensor::{Tensor, TensorData};
use geotask_taskfn::{
    DeviceChoice, EncoderKind, FrameInput, GraphStep, NodeRows, Tape, TaskFnConfig, TaskFnModel,
    TaskFunction, prepare,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn frame(m: usize) -> FrameInput {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    FrameInput {
        feature_settings: 0,
        points: (0..m)
            .map(|_| Point::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)).unwrap())
            .collect(),
        segments: vec![],
        rows: NodeRows {
            dim: 400,
            values: (0..m * 400).map(|_| rng.random::<f32>()).collect(),
        },
    }
}

fn bench(c: &mut Criterion) {
    let layers: usize = std::env::var("TASKFN_BENCH_K")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let hidden: usize = std::env::var("TASKFN_BENCH_HIDDEN")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64);
    let config = TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Deep, 400, 0)
        .with_hidden(hidden)
        .with_layers(layers);
    let input = frame(60);
    for choice in DeviceChoice::ALL {
        let f = TaskFunction::new(config.clone(), 1, choice.device()).unwrap();
        let prepared = prepare(&config, &input, f.device()).unwrap();
        assert_eq!(prepared.space.len(), 1770);
        // The ranking API (fused inference path: deep encoder and the rest on plain matrices).
        c.bench_function(
            &format!("{}/infer_pp_m60_h{hidden}_k{layers}", choice.name()),
            |b| b.iter(|| f.rank_prepared(&prepared).unwrap()),
        );
        // The same network through burn's forward (what training runs).
        c.bench_function(
            &format!("{}/infer_burn_pp_m60_h{hidden}_k{layers}", choice.name()),
            |b| {
                b.iter(|| {
                    let out = f.forward(&prepared).unwrap();
                    softmax(out.b, 0).into_data()
                })
            },
        );
        let device = choice.autodiff();
        let model = TaskFnModel::new(&config, 1, &device);
        let prepared = prepare(&config, &input, &device).unwrap();
        let norms: Vec<f32> = prepared.norms.iter().map(|&v| v as f32).collect();
        let err = Tensor::<1>::from_data(TensorData::new(norms, [1770]), &device);
        c.bench_function(
            &format!("{}/fwd_bwd_pp_m60_h{hidden}_k{layers}", choice.name()),
            |b| {
                b.iter(|| {
                    let out = model.forward(&prepared.tensors).unwrap();
                    let loss = (softmax(out.b, 0) * err.clone()).sum();
                    loss.backward()
                })
            },
        );
        // The training path: node encoder in burn, the graph on plain matrices with a tape
        // and a hand-written backward (`GraphStep`), every parameter's gradient out.
        let mut tape = Tape::default();
        c.bench_function(
            &format!("{}/taped_fwd_bwd_pp_m60_h{hidden}_k{layers}", choice.name()),
            |b| {
                b.iter(|| {
                    let mut step = GraphStep::new(&model).unwrap();
                    let out = step
                        .forward(&prepared.tensors, &prepared.positions, &mut tape)
                        .unwrap();
                    let loss = (softmax(out, 0) * err.clone()).sum();
                    let grads = loss.backward();
                    step.backward(&model, &grads, std::slice::from_ref(&tape))
                        .unwrap()
                })
            },
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
