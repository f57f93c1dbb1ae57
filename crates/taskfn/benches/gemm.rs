#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]
//! matrixmultiply (through ndarray's `general_mat_mul`) against faer's `matmul` (`Par::Seq`)
//! on the GEMM shapes of the fused inference (`fused.rs`) and the taped training step
//! (`tape.rs`): a block of `R = 512` feature-major state rows (`T = 256` PP instances),
//! hidden `h`, the stacked state maps `[W_s | W_d | W_h]` (`[h, 5h]`), the GRU's input map
//! (`[h, 3h]`), the selector (`[h, h]`), the backward's weight gradients (`A^T B`) and input
//! gradients (`D W^T`), and the deep encoder's two larger convolutions (60 nodes).
//! `GEMM_BENCH_HIDDEN` picks one hidden size (default: 64 and 512).
//! Run: `cargo bench -p geotask-taskfn --bench gemm --profile test -- --warm-up-time 1
//! --measurement-time 2`.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use ndarray::linalg::general_mat_mul;
use ndarray::{ArrayView2, ArrayViewMut2, ShapeBuilder};

/// `C [m, n] (+)= A [m, k] B [k, n]`, each operand column-major (`true`) or row-major.
#[derive(Clone, Copy)]
struct Shape {
    name: &'static str,
    m: usize,
    k: usize,
    n: usize,
    a_cm: bool,
    b_cm: bool,
    c_cm: bool,
    accumulate: bool,
}

fn view(v: &[f32], rows: usize, cols: usize, cm: bool) -> ArrayView2<'_, f32> {
    if cm {
        ArrayView2::from_shape((rows, cols).f(), v).unwrap()
    } else {
        ArrayView2::from_shape((rows, cols), v).unwrap()
    }
}

fn view_mut(v: &mut [f32], rows: usize, cols: usize, cm: bool) -> ArrayViewMut2<'_, f32> {
    if cm {
        ArrayViewMut2::from_shape((rows, cols).f(), v).unwrap()
    } else {
        ArrayViewMut2::from_shape((rows, cols), v).unwrap()
    }
}

fn mat(v: &[f32], rows: usize, cols: usize, cm: bool) -> MatRef<'_, f32> {
    if cm {
        MatRef::from_column_major_slice(v, rows, cols)
    } else {
        MatRef::from_row_major_slice(v, rows, cols)
    }
}

fn mat_mut(v: &mut [f32], rows: usize, cols: usize, cm: bool) -> MatMut<'_, f32> {
    if cm {
        MatMut::from_column_major_slice_mut(v, rows, cols)
    } else {
        MatMut::from_row_major_slice_mut(v, rows, cols)
    }
}

fn shapes(h: usize) -> Vec<Shape> {
    let (r, t, f) = (512, 256, 60);
    let s = |name, (m, k, n), (a_cm, b_cm, c_cm), accumulate| Shape {
        name,
        m,
        k,
        n,
        a_cm,
        b_cm,
        c_cm,
        accumulate,
    };
    let fwd = (true, false, true);
    // Weight gradient `G [d_a, d_b] += A^T B`: `A^T` of a column-major `A` is row-major.
    let wgrad = (false, true, false);
    // Input gradient `out [R, d_in] = D [R, d_out] W^T`: `W^T` of a row-major `W` is
    // column-major.
    let igrad = (true, true, true);
    vec![
        s("fwd_state_maps", (r, h, 5 * h), fwd, false),
        s("fwd_gru_input", (r, h, 3 * h), fwd, false),
        s("fwd_selector", (t, h, h), fwd, false),
        s("fwd_node_maps", (f, h, 5 * h), fwd, false),
        s("bwd_wgrad_state_maps", (h, r, 5 * h), wgrad, true),
        s("bwd_wgrad_gru_input", (h, r, 3 * h), wgrad, true),
        s("bwd_wgrad_selector", (h, t, h), wgrad, true),
        s("bwd_igrad_state_maps", (r, 5 * h, h), igrad, true),
        s("bwd_igrad_gru_input", (r, 3 * h, h), igrad, false),
        s("bwd_igrad_selector", (t, h, h), igrad, false),
    ]
}

fn encoder_shapes() -> Vec<Shape> {
    let fwd = (true, false, true);
    vec![
        Shape {
            name: "enc_conv2",
            m: 60 * 25,
            k: 144,
            n: 32,
            a_cm: fwd.0,
            b_cm: fwd.1,
            c_cm: fwd.2,
            accumulate: false,
        },
        Shape {
            name: "enc_conv3",
            m: 60 * 9,
            k: 288,
            n: 64,
            a_cm: fwd.0,
            b_cm: fwd.1,
            c_cm: fwd.2,
            accumulate: false,
        },
    ]
}

fn bench_shape(c: &mut Criterion, group: &str, s: Shape) {
    let a: Vec<f32> = (0..s.m * s.k)
        .map(|i| (i % 97) as f32 * 0.01 - 0.4)
        .collect();
    let b: Vec<f32> = (0..s.k * s.n)
        .map(|i| (i % 89) as f32 * 0.01 - 0.4)
        .collect();
    let mut c_mm = vec![0.0f32; s.m * s.n];
    let mut c_faer = vec![0.0f32; s.m * s.n];
    let beta = if s.accumulate { 1.0 } else { 0.0 };
    let accum = if s.accumulate {
        Accum::Add
    } else {
        Accum::Replace
    };
    let flops = 2 * s.m * s.k * s.n;
    // Same product both ways (a check that the layouts are read alike).
    general_mat_mul(
        1.0,
        &view(&a, s.m, s.k, s.a_cm),
        &view(&b, s.k, s.n, s.b_cm),
        0.0,
        &mut view_mut(&mut c_mm, s.m, s.n, s.c_cm),
    );
    matmul(
        mat_mut(&mut c_faer, s.m, s.n, s.c_cm),
        Accum::Replace,
        mat(&a, s.m, s.k, s.a_cm),
        mat(&b, s.k, s.n, s.b_cm),
        1.0,
        Par::Seq,
    );
    let worst = c_mm
        .iter()
        .zip(&c_faer)
        .map(|(x, y)| (x - y).abs() / (1.0 + x.abs()))
        .fold(0.0f32, f32::max);
    assert!(
        worst < 1e-4,
        "{}: faer and matrixmultiply differ by {worst}",
        s.name
    );
    // Throughput in "elements" = FLOPs: criterion's `thrpt` reads as GFLOP/s (`Gelem/s`).
    let mut g = c.benchmark_group(format!("{group}/{}", s.name));
    g.throughput(Throughput::Elements(flops as u64));
    g.bench_function("matrixmultiply", |bch| {
        bch.iter(|| {
            general_mat_mul(
                1.0,
                &view(&a, s.m, s.k, s.a_cm),
                &view(&b, s.k, s.n, s.b_cm),
                beta,
                &mut view_mut(&mut c_mm, s.m, s.n, s.c_cm),
            );
        })
    });
    g.bench_function("faer", |bch| {
        bch.iter(|| {
            matmul(
                mat_mut(&mut c_faer, s.m, s.n, s.c_cm),
                accum,
                mat(&a, s.m, s.k, s.a_cm),
                mat(&b, s.k, s.n, s.b_cm),
                1.0,
                Par::Seq,
            );
        })
    });
    g.finish();
}

fn bench(c: &mut Criterion) {
    let hidden: Vec<usize> = match std::env::var("GEMM_BENCH_HIDDEN")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        Some(h) => vec![h],
        None => vec![64, 512],
    };
    for s in encoder_shapes() {
        bench_shape(c, "gemm", s);
    }
    for h in hidden {
        if std::env::var("GEMM_BENCH_VARIANTS").is_ok() {
            // Layouts and block sizes not used by the paths, to choose between them.
            let v = |name, m, n, b_cm| Shape {
                name,
                m,
                k: h,
                n,
                a_cm: true,
                b_cm,
                c_cm: true,
                accumulate: false,
            };
            for s in [
                v("var_state_maps_w_colmajor", 512, 5 * h, true),
                v("var_state_maps_rows2048", 2048, 5 * h, false),
                v("var_state_maps_rows128", 128, 5 * h, false),
                v("var_one_map", 512, h, false),
                v("var_two_maps", 512, 2 * h, false),
                v("var_gru_input_rows2048", 2048, 3 * h, false),
                // The weight gradient into a column-major `G`, and over 4 blocks at once.
                Shape {
                    name: "var_wgrad_state_maps_g_colmajor",
                    m: h,
                    k: 512,
                    n: 5 * h,
                    a_cm: false,
                    b_cm: true,
                    c_cm: true,
                    accumulate: true,
                },
                Shape {
                    name: "var_wgrad_state_maps_rows2048",
                    m: h,
                    k: 2048,
                    n: 5 * h,
                    a_cm: false,
                    b_cm: true,
                    c_cm: false,
                    accumulate: true,
                },
            ] {
                bench_shape(c, &format!("gemm_h{h}"), s);
            }
        }
        for s in shapes(h) {
            bench_shape(c, &format!("gemm_h{h}"), s);
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
