//! The inference path of the task function, fused on the CPU: the same network as
//! [`crate::TaskFnModel::forward`] (thesis 5.4; DECISIONS §11) computed with plain matrices,
//! one GEMM per weight and layer (faer, single-threaded: [`crate::gemm`]) and the GRU's
//! gates, messages and readout in single passes with a vectorisable `exp`.
//!
//! Why: the control loop ranks a 60-keypoint frame (1770 PP instances) at 30 Hz. burn's CPU
//! backends evaluate `sigmoid`/`tanh` one scalar libm call at a time and materialise every
//! intermediate; inference needs no autodiff graph, so this path takes burn's weights and does
//! the work itself: the deep node encoder (im2col + GEMM per convolution, on the F node rows
//! only) and everything per instance. The descriptor encoders (one small linear map) stay in
//! burn. Training stays entirely in burn. Tests check that both paths agree to 1e-4.
//!
//! After the node encoder, instances are independent: instance `j`'s states at layer `k + 1`
//! depend only on its own states at layer `k`. So the instances run in blocks of a few
//! hundred state rows, all `K` layers, the readout and the selector per block, and a block's
//! matrices stay in the L2 cache instead of streaming every layer's `[P N, 5h]` maps through
//! memory. The buffers live in a [`Scratch`] the caller keeps between frames (no page faults
//! on fresh allocations per call).
//!
//! Shapes: `F` node rows, `P` prior positions, `N` instances, `T` instances of a block, `h`
//! hidden. A block's matrices are feature-major (column-major): states `[h, P T]`, element
//! `(c, i)` at `c P T + i`, with position `p`'s instances in columns `[p T, (p + 1) T)`, so
//! the elementwise loops run along contiguous instances (and matrixmultiply, before faer,
//! packed its left operand a kernel row at a time).

use std::sync::{Mutex, TryLockError};

use ndarray::{Array2, ShapeBuilder};

use crate::error::{Error, Result};
use crate::function::to_vec;
use crate::gemm::gemm;
use crate::model::{FrameTensors, NodeTensor, TaskFnModel};

/// State rows (`P T`) per block: a block's maps, gates, messages and states are `rows x 10h`
/// floats, ~650 KB at hidden 32, near a core's L2 (512 KB) and in L3. Measured (flex, K = 3,
/// 60 keypoints, alternated): 512 rows beat 128 and 256 by 2-10% at hidden 32 and 64 (fewer
/// repackings of the weights, one per GEMM call) and tied with 1024.
pub(crate) const BLOCK_ROWS: usize = 512;

/// A weight `[d_in, d_out]` (burn's layout) and its bias (zero where the layer has none).
pub(crate) fn dense(linear: &burn::nn::Linear) -> Result<(Array2<f32>, Vec<f32>)> {
    let [d_in, d_out] = linear.weight.val().dims();
    let w = to_vec(linear.weight.val())?;
    let actual = w.len();
    let weight = Array2::from_shape_vec((d_in, d_out), w)
        .map_err(|_| shape_err("linear weight values", d_in * d_out, actual))?;
    let bias = match &linear.bias {
        Some(b) => to_vec(b.val())?,
        None => vec![0.0; d_out],
    };
    if bias.len() != d_out {
        return Err(shape_err("linear bias values", d_out, bias.len()));
    }
    Ok((weight, bias))
}

/// An internal shape invariant broken (`expected` elements, `actual` found).
pub(crate) fn shape_err(what: &'static str, expected: usize, actual: usize) -> Error {
    Error::LengthMismatch {
        what,
        expected,
        actual,
    }
}

/// The graph encoder's and selector's weights as plain matrices.
#[derive(Debug, Clone)]
pub(crate) struct FusedWeights {
    /// The deep node encoder on plain matrices (`None` for the descriptor encoders, which
    /// stay in burn: one small GEMM).
    pub(crate) deep: Option<DeepWeights>,
    /// `[W_s | W_d | W_h]` (`[h, 5h]`): the message maps of the source and destination state
    /// and the GRU's state map, one GEMM per layer (measured at hidden 32: packing the state
    /// matrix was 13% of inference when each of the three maps packed it again).
    pub(crate) state_maps: Array2<f32>,
    /// `b_s + b_d` (`[h]`), added where the messages are formed.
    pub(crate) msg_bias: Vec<f32>,
    /// `W_i` (`[h, 3h]`), the GRU's input map.
    pub(crate) gru_input: Array2<f32>,
    /// `[b_ir + b_hr | b_iu + b_hu | b_in | b_hn]` (`[4h]`), added where the gates are formed.
    pub(crate) gate_bias: Vec<f32>,
    pub(crate) sel_hidden: Array2<f32>,
    /// Column-major copies of `state_maps`, `gru_input` and `sel_hidden` for the forward's
    /// `a W`: faer multiplies by a column-major right operand faster than by a row-major one
    /// (`benches/gemm.rs`, hidden 512, the state maps: ~140 against ~80 GFLOP/s). The
    /// backward's `d W^T` reads the row-major ones, whose transposes are column-major.
    pub(crate) state_maps_cm: Array2<f32>,
    pub(crate) gru_input_cm: Array2<f32>,
    pub(crate) sel_hidden_cm: Array2<f32>,
    pub(crate) sel_hidden_bias: Vec<f32>,
    /// The selector's output weights (`[h]`) and bias.
    pub(crate) sel_out: Vec<f32>,
    pub(crate) sel_out_bias: f32,
    pub(crate) hidden: usize,
    pub(crate) layers: usize,
    pub(crate) logit_bound: f32,
}

/// The fused path's buffers, reused from frame to frame; [`FusedWeights::forward_into`]
/// leaves `b` (`[N]`) and `z` (`[N, h]`, row-major) of the last frame in them.
#[derive(Debug, Default)]
pub(crate) struct Scratch {
    encoder: EncoderScratch,
    /// `[h, F]`: the node codes, feature-major.
    codes_t: Vec<f32>,
    /// The node rows of a block's state rows (position-major).
    node_rows: Vec<usize>,
    /// `[5h, F]`: the node codes times `[W_s | W_d | W_h]` (layer 0 of every instance),
    /// feature-major.
    node_maps: Vec<f32>,
    state: Vec<f32>,
    maps: Vec<f32>,
    messages: Vec<f32>,
    gates: Vec<f32>,
    /// A block feature's GRU gates `r`, `u` and `n`, `[3, rows]`.
    ru: Vec<f32>,
    selector: Vec<f32>,
    /// `b_j`.
    pub(crate) b: Vec<f32>,
    /// `z_j`, row-major.
    pub(crate) z: Vec<f32>,
}

/// A [`Scratch`] behind a lock, held by a `TaskFunction`: a clone starts with empty buffers,
/// and a call that finds it in use (another thread ranking) works in fresh buffers.
#[derive(Debug, Default)]
pub(crate) struct ScratchCell(Mutex<Scratch>);

impl Clone for ScratchCell {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl ScratchCell {
    /// Runs `f` on the held buffers (or on fresh ones when they are in use).
    pub(crate) fn with<R>(&self, f: impl FnOnce(&mut Scratch) -> R) -> R {
        match self.0.try_lock() {
            Ok(mut guard) => f(&mut guard),
            // A panic elsewhere mid-call left buffers that every call overwrites anyway.
            Err(TryLockError::Poisoned(poisoned)) => f(&mut poisoned.into_inner()),
            Err(TryLockError::WouldBlock) => f(&mut Scratch::default()),
        }
    }
}

/// Runs `op` compiled for the best instruction set the CPU has (pulp's run-time dispatch:
/// AVX2 and FMA on x86-64 where present, the baseline otherwise), so the plain loops it
/// inlines vectorise eight wide instead of SSE's four; no `unsafe`. The elementwise passes
/// (GRU, messages, selector, gathers) run under it.
#[inline(always)]
pub(crate) fn vectorised<R>(op: impl FnOnce() -> R) -> R {
    pulp::Arch::new().dispatch(Vectorised(op))
}

/// [`vectorised`]'s operation.
struct Vectorised<F>(F);

impl<R, F: FnOnce() -> R> pulp::WithSimd for Vectorised<F> {
    type Output = R;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> R {
        (self.0)()
    }
}

/// `exp(x)` in single precision (relative error ~2e-7 on the clamped range), written so the
/// loops that call it vectorise: Cody-Waite reduction by `ln 2`, a degree-6 polynomial, and
/// the exponent set through the bit pattern. The polynomial is evaluated in Estrin's scheme
/// (powers `r^2`, `r^4` and pairs of terms in parallel) rather than Horner's: the GRU loop
/// that calls it three times per element was latency-bound (perf: its time on the dependent
/// multiply-adds of the polynomial and the divisions after it).
#[inline(always)]
pub(crate) fn exp_f32(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // Round to nearest with the 1.5 * 2^23 trick (no branch, no libm): the integer sits in
    // the low mantissa bits of `t`, so no float-to-int conversion is needed either.
    let t = x * std::f32::consts::LOG2_E + 12_582_912.0;
    let n = t - 12_582_912.0;
    let n_int = (t.to_bits() as i32).wrapping_sub(0x4B40_0000);
    let r = x - n * 0.693_145_75 - n * 1.428_606_8e-6;
    let r2 = r * r;
    let r4 = r2 * r2;
    let p01 = 1.0 + r;
    let p23 = 0.5 + r * 0.166_666_67;
    let p45 = 0.041_666_67 + r * 0.008_333_4;
    let p456 = p45 + r2 * 0.001_388_89;
    let p = (p01 + r2 * p23) + r4 * p456;
    let scale = f32::from_bits((n_int.wrapping_add(127) as u32) << 23);
    p * scale
}

/// `(s(a), s(b))` with one division for both: `s(a) = (1 + e^-b) / ((1 + e^-a)(1 + e^-b))`.
/// The arguments are clamped to `+-40` so the product stays finite (`s(-40) ~ 4e-18`,
/// `s(40) = 1` in single precision). At hidden 64 the GRU loop stalled on its divisions
/// (perf: the samples on the instructions waiting for `divps`).
#[inline(always)]
pub(crate) fn sigmoid_pair_f32(a: f32, b: f32) -> (f32, f32) {
    let da = 1.0 + exp_f32(-a.clamp(-40.0, 40.0));
    let db = 1.0 + exp_f32(-b.clamp(-40.0, 40.0));
    let inv = 1.0 / (da * db);
    (db * inv, da * inv)
}

#[inline(always)]
pub(crate) fn tanh_f32(x: f32) -> f32 {
    1.0 - 2.0 / (exp_f32(2.0 * x) + 1.0)
}

/// `m_p = sum_{q in N(p)} relu(src_q + dst_p + b)` for a block of `t` instances: `maps`
/// `[5h, P t]` and `out` `[h, P t]` feature-major (source maps are features `[0, h)`,
/// destination maps `[h, 2h)`; position `p`'s instances are the columns `[p t, (p + 1) t)`).
pub(crate) fn messages(
    maps: &[f32],
    neighbours: &[Vec<usize>],
    t: usize,
    bias: &[f32],
    out: &mut [f32],
) -> Result<()> {
    vectorised(
        #[inline(always)]
        || {
            let h = bias.len();
            let rows = neighbours.len() * t;
            let part = |feature: usize, p: usize| span(maps, feature * rows + p * t, t);
            for (c, (m_c, &b)) in out.chunks_exact_mut(rows).zip(bias).enumerate() {
                for (p, (m, nbrs)) in m_c.chunks_exact_mut(t).zip(neighbours).enumerate() {
                    let dst = part(h + c, p)?;
                    m.fill(0.0);
                    for &q in nbrs {
                        let src = part(c, q)?;
                        for ((m, &s), &d) in m.iter_mut().zip(src).zip(dst) {
                            let v = s + (d + b);
                            *m += if v > 0.0 { v } else { 0.0 };
                        }
                    }
                }
            }
            Ok(())
        },
    )
}

/// `m[at..at + len]`, or the shape error.
pub(crate) fn span(m: &[f32], at: usize, len: usize) -> Result<&[f32]> {
    m.get(at..at + len)
        .ok_or(shape_err("a block matrix's feature row", at + len, m.len()))
}

/// The GRU update (PyTorch's GRUCell) of a block's states in place: `r, u = s(gi + gh)`,
/// `n = tanh(gi_n + r gh_n)`, `h' = n + u (h - n)`, with `state` `[h, rows]`, `gates`
/// (`gi`, no bias) `[3h, rows]` and `gh` (no bias) features `[2h, 5h)` of `maps`
/// `[5h, rows]`, all feature-major. `ru` holds one feature's `r`, `u`, `n` (`[3, rows]`).
pub(crate) fn gru(
    state: &mut [f32],
    gates: &[f32],
    maps: &[f32],
    rows: usize,
    bias: &[f32],
    ru: &mut [f32],
) -> Result<()> {
    vectorised(
        #[inline(always)]
        || {
            if ru.len() < 3 * rows {
                return Err(shape_err("GRU gate buffer", 3 * rows, ru.len()));
            }
            let h = bias.len() / 4;
            for (c, st) in state.chunks_exact_mut(rows).take(h).enumerate() {
                let (r, rest) = ru.split_at_mut(rows);
                let (u, n) = rest.split_at_mut(rows);
                gru_feature(st, c, gates, maps, rows, bias, [r, u, &mut n[..rows]])?;
            }
            Ok(())
        },
    )
}

/// [`gru`] that keeps every feature's gates for the backward: `kept` `[3h, rows]` gets `r`
/// (features `[0, h)`), `u` (`[h, 2h)`) and `n` (`[2h, 3h)`), feature-major.
pub(crate) fn gru_kept(
    state: &mut [f32],
    gates: &[f32],
    maps: &[f32],
    rows: usize,
    bias: &[f32],
    kept: &mut [f32],
) -> Result<()> {
    vectorised(
        #[inline(always)]
        || {
            let h = bias.len() / 4;
            if kept.len() < 3 * h * rows {
                return Err(shape_err("kept GRU gates", 3 * h * rows, kept.len()));
            }
            let (r_all, rest) = kept.split_at_mut(h * rows);
            let (u_all, n_all) = rest.split_at_mut(h * rows);
            for (c, (st, ((r, u), n))) in state
                .chunks_exact_mut(rows)
                .zip(
                    r_all
                        .chunks_exact_mut(rows)
                        .zip(u_all.chunks_exact_mut(rows))
                        .zip(n_all.chunks_exact_mut(rows)),
                )
                .take(h)
                .enumerate()
            {
                gru_feature(st, c, gates, maps, rows, bias, [r, u, n])?;
            }
            Ok(())
        },
    )
}

/// Feature `c` of the GRU update ([`gru`]): `st` (`[rows]`) updated in place, its `r`, `u`,
/// `n` into `out`.
#[inline(always)]
fn gru_feature(
    st: &mut [f32],
    c: usize,
    gates: &[f32],
    maps: &[f32],
    rows: usize,
    bias: &[f32],
    out: [&mut [f32]; 3],
) -> Result<()> {
    let h = bias.len() / 4;
    let feature = |m, f: usize| span(m, f * rows, rows);
    let (gi_r, gi_u, gi_n) = (
        feature(gates, c)?,
        feature(gates, h + c)?,
        feature(gates, 2 * h + c)?,
    );
    let (gh_r, gh_u, gh_n) = (
        feature(maps, 2 * h + c)?,
        feature(maps, 3 * h + c)?,
        feature(maps, 4 * h + c)?,
    );
    let (br, bu, bin, bhn) = (bias[c], bias[h + c], bias[2 * h + c], bias[3 * h + c]);
    let [r_buf, u_buf, n_buf] = out;
    // Two passes (r and u, then n and h'): each pass's chain of dependent operations per
    // element is half as long, so more elements are in flight.
    for ((r, u), ((&ir, &hr), (&iu, &hu))) in r_buf
        .iter_mut()
        .zip(u_buf.iter_mut())
        .zip(gi_r.iter().zip(gh_r).zip(gi_u.iter().zip(gh_u)))
    {
        (*r, *u) = sigmoid_pair_f32(ir + hr + br, iu + hu + bu);
    }
    // Zipped slices (no bounds checks) so the loops vectorise.
    for ((hk, nk), ((&inn, &hn), (&r, &u))) in st
        .iter_mut()
        .zip(n_buf.iter_mut())
        .zip(gi_n.iter().zip(gh_n).zip(r_buf.iter().zip(u_buf.iter())))
    {
        let n = tanh_f32(inn + bin + r * (hn + bhn));
        *nk = n;
        *hk = n + u * (*hk - n);
    }
    Ok(())
}

/// Each prior position's neighbours over the undirected `edges`, after checking that every
/// position lists the node rows (below `f`) of `n` instances and every edge joins positions.
pub(crate) fn checked_neighbours(
    edges: &[[usize; 2]],
    positions: &[Vec<usize>],
    n: usize,
    f: usize,
) -> Result<Vec<Vec<usize>>> {
    for rows in positions {
        if rows.len() != n {
            return Err(shape_err("instances per prior position", n, rows.len()));
        }
        if let Some(&r) = rows.iter().find(|&&r| r >= f) {
            return Err(shape_err("node row index below the row count", f, r));
        }
    }
    let p_count = positions.len();
    let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); p_count];
    for &[a, b] in edges {
        if a.max(b) >= p_count {
            return Err(shape_err(
                "prior edge end below the position count",
                p_count,
                a.max(b),
            ));
        }
        neighbours[a].push(b);
        neighbours[b].push(a);
    }
    Ok(neighbours)
}

/// The sum readout of a block: `z` (`[h, t]`) = the sum over the `p_count` positions of
/// `state` (`[h, p_count t]`), both feature-major.
pub(crate) fn readout(state: &[f32], p_count: usize, t: usize, z: &mut [f32]) {
    vectorised(
        #[inline(always)]
        || {
            let rows = p_count * t;
            for (z_c, s_c) in z.chunks_exact_mut(t).zip(state.chunks_exact(rows)) {
                let (first, rest) = s_c.split_at(t);
                z_c.copy_from_slice(first);
                for s_p in rest.chunks_exact(t) {
                    for (z, &s) in z_c.iter_mut().zip(s_p) {
                        *z += s;
                    }
                }
            }
        },
    )
}

/// As the burn forward: raw logits centred on the frame's mean, then bounded,
/// `b = B tanh((raw - mean raw) / B)` (unchanged when `bound` is 0).
pub(crate) fn bound_logits(b: &mut [f32], bound: f32) {
    if bound > 0.0 && !b.is_empty() {
        let mean = (b.iter().map(|&v| f64::from(v)).sum::<f64>() / b.len() as f64) as f32;
        for v in b.iter_mut() {
            *v = ((*v - mean) / bound).tanh() * bound;
        }
    }
}

/// Columns `node_rows` of a feature-major `[width, f]` matrix into a feature-major
/// `[width, node_rows.len()]` one (a block's layer-0 states and maps from the node rows').
pub(crate) fn gather_columns(src: &[f32], f: usize, node_rows: &[usize], dst: &mut [f32]) {
    vectorised(
        #[inline(always)]
        || {
            let rows = node_rows.len();
            for (s, d) in src.chunks_exact(f).zip(dst.chunks_exact_mut(rows)) {
                for (d, &r) in d.iter_mut().zip(node_rows) {
                    *d = s.get(r).copied().unwrap_or(0.0);
                }
            }
        },
    )
}

/// `v` resized to `len` (contents unspecified: every user overwrites what it reads).
pub(crate) fn ensure(v: &mut Vec<f32>, len: usize) {
    if v.len() < len {
        v.resize(len, 0.0);
    }
}

/// A 3x3, stride-2, padding-1 convolution as a GEMM operand: `kernel` `[9 C_in, C_out]`
/// with rows ordered `(c, ky, kx)` (burn's `[C_out, C_in, 3, 3]` transposed), and its bias.
#[derive(Debug, Clone)]
pub(crate) struct Conv {
    pub(crate) kernel: Array2<f32>,
    pub(crate) bias: Vec<f32>,
}

impl Conv {
    fn from_burn(conv: &burn::nn::conv::Conv2d) -> Result<Self> {
        let [c_out, c_in, kh, kw] = conv.weight.val().dims();
        if [kh, kw] != [3, 3] || conv.stride != [2, 2] {
            return Err(shape_err("3x3 stride-2 convolution kernels", 9, kh * kw));
        }
        let w = to_vec(conv.weight.val())?;
        let len = w.len();
        let kernel = Array2::from_shape_vec((9 * c_in, c_out).f(), w)
            .map_err(|_| shape_err("convolution kernel values", 9 * c_in * c_out, len))?
            .as_standard_layout()
            .to_owned();
        let bias = match &conv.bias {
            Some(b) => to_vec(b.val())?,
            None => vec![0.0; c_out],
        };
        if bias.len() != c_out {
            return Err(shape_err("convolution bias values", c_out, bias.len()));
        }
        Ok(Self { kernel, bias })
    }
}

/// The deep node encoder ([`crate::model::DeepEncoder`]) on plain matrices: each
/// convolution is a gather of the 3x3 windows (im2col) and one GEMM, on channel-planar maps
/// (`[C, F, H, W]`), which are the GEMM's feature-major output and make the gather of the
/// next convolution contiguous along `x`.
#[derive(Debug, Clone)]
pub(crate) struct DeepWeights {
    pub(crate) convs: [Conv; 3],
    pub(crate) proj: Array2<f32>,
    pub(crate) proj_bias: Vec<f32>,
}

/// `[C, F, H, W]` maps -> the im2col matrix of a 3x3 stride-2 padding-1 convolution,
/// feature-major `[9 C, F Ho Wo]` (rows `(c, ky, kx)`, zeros where a window leaves the map).
pub(crate) fn im2col(
    x: &[f32],
    f: usize,
    (hi, wi): (usize, usize),
    (ho, wo): (usize, usize),
    out: &mut [f32],
) {
    let plane = f * hi * wi;
    let m = f * ho * wo;
    for (c_rows, x_c) in out.chunks_exact_mut(9 * m).zip(x.chunks_exact(plane)) {
        for (k, row) in c_rows.chunks_exact_mut(m).enumerate() {
            let (ky, kx) = (k / 3, k % 3);
            for (row_f, x_f) in row.chunks_exact_mut(ho * wo).zip(x_c.chunks_exact(hi * wi)) {
                for (oy, out_row) in row_f.chunks_exact_mut(wo).enumerate() {
                    let iy = (2 * oy + ky).wrapping_sub(1);
                    match x_f.get(iy.wrapping_mul(wi)..iy.wrapping_mul(wi).wrapping_add(wi)) {
                        Some(in_row) if iy < hi => {
                            for (ox, v) in out_row.iter_mut().enumerate() {
                                let ix = (2 * ox + kx).wrapping_sub(1);
                                *v = in_row.get(ix).copied().unwrap_or(0.0);
                            }
                        }
                        _ => out_row.fill(0.0),
                    }
                }
            }
        }
    }
}

impl DeepWeights {
    pub(crate) fn from_model(model: &TaskFnModel) -> Result<Option<Self>> {
        let Some(deep) = model.deep_encoder() else {
            return Ok(None);
        };
        let ([c1, c2, c3], proj) = deep.layers();
        let (proj, proj_bias) = dense(proj)?;
        Ok(Some(Self {
            convs: [
                Conv::from_burn(c1)?,
                Conv::from_burn(c2)?,
                Conv::from_burn(c3)?,
            ],
            proj,
            proj_bias,
        }))
    }

    /// `[F, C, side, side]` patches (row-major planes) -> the node codes feature-major,
    /// `[h, F]`, into `codes_t`; every layer's im2col matrix and output stay in `scratch`
    /// (the training path's backward reads them).
    pub(crate) fn encode(
        &self,
        patches: &[f32],
        f: usize,
        (channels, side): (usize, usize),
        scratch: &mut EncoderScratch,
        codes_t: &mut Vec<f32>,
    ) -> Result<()> {
        let EncoderScratch {
            planes,
            cols,
            outs,
            sizes,
            pooled,
        } = scratch;
        let area = side * side;
        if patches.len() < f * channels * area {
            return Err(shape_err("patches", f * channels * area, patches.len()));
        }
        // im2col reads channel-major maps `[C, F, P, P]`: one channel needs no copy.
        let patches = if channels == 1 {
            patches
        } else {
            planes.clear();
            for c in 0..channels {
                for node in patches.chunks_exact(channels * area).take(f) {
                    planes.extend_from_slice(&node[c * area..(c + 1) * area]);
                }
            }
            planes.as_slice()
        };
        let (mut hi, mut wi) = (side, side);
        let mut c_in = channels;
        let leak = crate::model::LEAK as f32;
        for (l, conv) in self.convs.iter().enumerate() {
            let (k_rows, c_out) = conv.kernel.dim();
            if k_rows != 9 * c_in {
                return Err(shape_err("convolution input channels", 9 * c_in, k_rows));
            }
            let (ho, wo) = ((hi.max(1) - 1) / 2 + 1, (wi.max(1) - 1) / 2 + 1);
            let m = f * ho * wo;
            sizes[l] = [hi, wi, ho, wo];
            ensure(&mut cols[l], 9 * c_in * m);
            ensure(&mut outs[l], c_out * m);
            let (before, rest) = outs.split_at_mut(l);
            let x = match l {
                0 => patches.get(..c_in * f * hi * wi),
                _ => before.get(l - 1).and_then(|x| x.get(..c_in * f * hi * wi)),
            };
            let (Some(x), Some(col), Some(out)) =
                (x, cols[l].get_mut(..9 * c_in * m), rest.first_mut())
            else {
                return Err(shape_err("encoder maps", c_in * f * hi * wi, patches.len()));
            };
            im2col(x, f, (hi, wi), (ho, wo), col);
            gemm(col, m, &conv.kernel, out)?;
            for (plane, &b) in out.chunks_exact_mut(m).zip(&conv.bias) {
                for v in plane.iter_mut() {
                    let y = *v + b;
                    *v = if y > 0.0 { y } else { leak * y };
                }
            }
            (hi, wi, c_in) = (ho, wo, c_out);
        }
        // Global average pooling (`[C, F]`, feature-major), then the projection.
        let area = hi * wi;
        pooled.clear();
        pooled.extend(
            outs[2]
                .chunks_exact(area)
                .take(c_in * f)
                .map(|w| w.iter().sum::<f32>() / area as f32),
        );
        let h = self.proj.ncols();
        codes_t.clear();
        codes_t.resize(h * f, 0.0);
        gemm(pooled, f, &self.proj, codes_t)?;
        for (row, &b) in codes_t.chunks_exact_mut(f).zip(&self.proj_bias) {
            for v in row.iter_mut() {
                *v += b;
            }
        }
        Ok(())
    }
}

/// The plain deep encoder's buffers: per convolution its im2col matrix (`[9 C_in, F Ho
/// Wo]`), its output after the leaky ReLU (`[C_out, F, Ho, Wo]`) and its sizes `[Hi, Wi,
/// Ho, Wo]`; the pooled features `[C, F]`.
#[derive(Debug, Default)]
pub(crate) struct EncoderScratch {
    /// A multi-channel input as `[C, F, P, P]` planes (the first im2col's layout).
    pub(crate) planes: Vec<f32>,
    pub(crate) cols: [Vec<f32>; 3],
    pub(crate) outs: [Vec<f32>; 3],
    pub(crate) sizes: [[usize; 4]; 3],
    pub(crate) pooled: Vec<f32>,
}

impl FusedWeights {
    /// The selector's output for a block of `t` instances: `sel` (`[h, t]`, feature-major)
    /// is `z W_sh` on entry and `z W_sh + b_sh` on exit (the backward reads it), `raw` (`[t]`)
    /// gets `w_o . leaky(sel) + b_o`.
    pub(crate) fn select(&self, sel: &mut [f32], raw: &mut [f32]) {
        vectorised(
            #[inline(always)]
            || {
                let t = raw.len();
                let leak = crate::model::LEAK as f32;
                raw.fill(self.sel_out_bias);
                for ((s_c, &b), &w) in sel
                    .chunks_exact_mut(t)
                    .zip(&self.sel_hidden_bias)
                    .zip(&self.sel_out)
                {
                    for (raw, v) in raw.iter_mut().zip(s_c.iter_mut()) {
                        *v += b;
                        let v = *v;
                        *raw += if v > 0.0 { v } else { leak * v } * w;
                    }
                }
            },
        )
    }

    pub(crate) fn from_model(model: &TaskFnModel) -> Result<Self> {
        let mut w = Self::graph_from_model(model)?;
        w.deep = DeepWeights::from_model(model)?;
        Ok(w)
    }

    /// The graph encoder's and selector's weights only (`deep` is `None`: the node encoder
    /// stays in burn, as in training).
    pub(crate) fn graph_from_model(model: &TaskFnModel) -> Result<Self> {
        let parts = model.parts();
        let h = parts.hidden;
        let (w_s, b_s) = dense(parts.msg_src)?;
        let (w_d, b_d) = dense(parts.msg_dst)?;
        let (w_h, b_h) = dense(parts.gru_state)?;
        let (w_i, b_i) = dense(parts.gru_input)?;
        let (sel_hidden, sel_hidden_bias) = dense(parts.sel_hidden)?;
        let (w_o, b_o) = dense(parts.sel_out)?;
        let state_maps =
            ndarray::concatenate(ndarray::Axis(1), &[w_s.view(), w_d.view(), w_h.view()])
                .map_err(|_| shape_err("stacked weights with equal input sizes", h, w_s.nrows()))?;
        if state_maps.dim() != (h, 5 * h) || w_i.dim() != (h, 3 * h) || b_h.len() != 3 * h {
            return Err(shape_err(
                "GRU and message weights of the hidden size",
                5 * h,
                state_maps.ncols(),
            ));
        }
        let msg_bias = b_s.iter().zip(&b_d).map(|(a, b)| a + b).collect();
        let mut gate_bias: Vec<f32> = b_i[..2 * h]
            .iter()
            .zip(&b_h[..2 * h])
            .map(|(a, b)| a + b)
            .collect();
        gate_bias.extend_from_slice(&b_i[2 * h..]);
        gate_bias.extend_from_slice(&b_h[2 * h..]);
        if w_o.dim() != (h, 1) || sel_hidden.dim() != (h, h) {
            return Err(shape_err(
                "selector weights of the hidden size",
                h,
                w_o.nrows(),
            ));
        }
        let col_major = |w: &Array2<f32>| {
            let mut c = Array2::zeros(w.dim().f());
            c.assign(w);
            c
        };
        Ok(Self {
            deep: None,
            state_maps_cm: col_major(&state_maps),
            gru_input_cm: col_major(&w_i),
            sel_hidden_cm: col_major(&sel_hidden),
            state_maps,
            msg_bias,
            gru_input: w_i,
            gate_bias,
            sel_hidden,
            sel_hidden_bias,
            sel_out: w_o.into_iter().collect(),
            sel_out_bias: b_o.first().copied().unwrap_or(0.0),
            hidden: h,
            layers: parts.layers,
            logit_bound: parts.logit_bound,
        })
    }

    /// `b` `[N]` and `z` `[N, h]` (row-major) of a frame, in fresh buffers.
    pub(crate) fn forward(
        &self,
        model: &TaskFnModel,
        frame: &FrameTensors,
        positions: &[Vec<usize>],
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let mut scratch = Scratch::default();
        self.forward_into(model, frame, positions, &mut scratch)?;
        Ok((
            std::mem::take(&mut scratch.b),
            std::mem::take(&mut scratch.z),
        ))
    }

    /// `b` `[N]` and `z` `[N, h]` of a frame into `scratch.b` and `scratch.z`; the node
    /// encoder runs in burn.
    pub(crate) fn forward_into(
        &self,
        model: &TaskFnModel,
        frame: &FrameTensors,
        positions: &[Vec<usize>],
        scratch: &mut Scratch,
    ) -> Result<()> {
        let h = self.hidden;
        let n = frame.len();
        let p_count = positions.len();
        let f = match (&self.deep, &frame.inputs) {
            (Some(deep), NodeTensor::Patches(patches)) => {
                let [f, channels, side, side_x] = patches.dims();
                if side != side_x {
                    return Err(shape_err("square patches", side * side, side_x));
                }
                let patches = to_vec(patches.clone())?;
                deep.encode(
                    &patches,
                    f,
                    (channels, side),
                    &mut scratch.encoder,
                    &mut scratch.codes_t,
                )?;
                f
            }
            _ => {
                let codes = model.encode_nodes(frame).ok_or(Error::EncoderInput {
                    encoder: "fused",
                    given: "node inputs of another encoder",
                })?;
                let f = codes.len() / h.max(1);
                if codes.len() != f * h {
                    return Err(shape_err("node codes (rows x hidden)", f * h, codes.len()));
                }
                scratch.codes_t.clear();
                scratch
                    .codes_t
                    .extend((0..h * f).map(|i| codes[(i % f) * h + i / f]));
                f
            }
        };
        if scratch.codes_t.len() != f * h || scratch.codes_t.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite { what: "node codes" });
        }
        let neighbours = checked_neighbours(&frame.edges, positions, n, f)?;
        scratch.b.clear();
        scratch.b.resize(n, 0.0);
        scratch.z.clear();
        scratch.z.resize(n * h, 0.0);
        if n == 0 || p_count == 0 {
            return Ok(());
        }
        // Layer 0's state maps on the F node rows (each block gathers its columns).
        ensure(&mut scratch.node_maps, f * 5 * h);
        gemm(
            &scratch.codes_t,
            f,
            &self.state_maps_cm,
            &mut scratch.node_maps,
        )?;
        let t_max = (BLOCK_ROWS / p_count).max(1);
        let rows_max = p_count * t_max;
        ensure(&mut scratch.state, rows_max * h);
        ensure(&mut scratch.maps, rows_max * 5 * h);
        ensure(&mut scratch.messages, rows_max * h);
        ensure(&mut scratch.gates, rows_max * 3 * h);
        ensure(&mut scratch.selector, t_max * h);
        ensure(&mut scratch.ru, 3 * rows_max);
        let Scratch {
            encoder: _,
            codes_t,
            node_rows,
            node_maps,
            state,
            maps,
            messages: msgs,
            gates,
            ru,
            selector,
            b: b_out,
            z: z_out,
        } = scratch;
        for j0 in (0..n).step_by(t_max) {
            let t = t_max.min(n - j0);
            let rows = p_count * t;
            // Layer 0's states and state maps: the block's nodes' codes and node maps.
            node_rows.clear();
            for pos in positions {
                node_rows.extend_from_slice(&pos[j0..j0 + t]);
            }
            gather_columns(codes_t, f, node_rows, state);
            gather_columns(node_maps, f, node_rows, maps);
            for layer in 0..self.layers {
                if layer > 0 {
                    gemm(state, rows, &self.state_maps_cm, maps)?;
                }
                messages(maps, &neighbours, t, &self.msg_bias, msgs)?;
                gemm(msgs, rows, &self.gru_input_cm, gates)?;
                gru(state, gates, maps, rows, &self.gate_bias, ru)?;
            }
            // Sum readout over positions (into `msgs`, `[h, t]`), then the selector.
            let z_t = &mut msgs[..h * t];
            readout(state, p_count, t, z_t);
            gemm(z_t, t, &self.sel_hidden_cm, selector)?;
            self.select(&mut selector[..h * t], &mut b_out[j0..j0 + t]);
            // z row-major out.
            for (k, z_row) in z_out[j0 * h..(j0 + t) * h].chunks_exact_mut(h).enumerate() {
                for (z, &v) in z_row.iter_mut().zip(z_t.iter().skip(k).step_by(t)) {
                    *z = v;
                }
            }
        }
        bound_logits(b_out, self.logit_bound);
        if b_out.iter().chain(z_out.iter()).any(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: "network output",
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_sigmoid_tanh_match_libm() {
        let mut worst = [0.0f32; 3];
        for i in -2000..=2000 {
            let x = i as f32 * 0.01;
            let e = (exp_f32(x) - x.exp()).abs() / x.exp();
            let (sa, sb) = sigmoid_pair_f32(x, -0.7 * x);
            let s = (sa - 1.0 / (1.0 + (-x).exp()))
                .abs()
                .max((sb - 1.0 / (1.0 + (0.7 * x).exp())).abs());
            let t = (tanh_f32(x) - x.tanh()).abs();
            worst = [worst[0].max(e), worst[1].max(s), worst[2].max(t)];
        }
        assert!(worst[0] < 1e-6, "exp rel err {}", worst[0]);
        assert!(worst[1] < 1e-6, "sigmoid abs err {}", worst[1]);
        assert!(worst[2] < 1e-6, "tanh abs err {}", worst[2]);
        // Saturation, no NaN at the ends.
        assert_eq!(sigmoid_pair_f32(1e9, -1e9).0, 1.0);
        assert!(sigmoid_pair_f32(1e9, -1e9).1 < 1e-17);
        assert_eq!(sigmoid_pair_f32(-1e9, -1e9), sigmoid_pair_f32(-40.0, -40.0));
        assert_eq!(tanh_f32(1e9), 1.0);
        assert_eq!(tanh_f32(-1e9), -1.0);
    }
}
