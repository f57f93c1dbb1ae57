//! The training path of the task function: the whole network on plain matrices (the fused
//! pass of `crate::fused`: the deep encoder as im2col + GEMM, the graph encoder and the
//! selector in blocks) with a tape of its activations and a hand-written backward, joined to
//! burn's autodiff only at `b`.
//!
//! Why: a VGS-IL step through burn's autodiff records ~20 elementwise tensors per layer and
//! frame, each a scalar loop (burn's CPU backends call libm's `tanh`/`exp` per element), and
//! the backward of the encoder's window gather (burn-flex's `select_add`) took 29% of a
//! training step; a step was 1.8x slower than PyTorch's at the thesis's sizes
//! (docs/LEARNING.md, "Inference and training paths"). The network is the same as
//! [`TaskFnModel::forward`]; the tests check that the gradient of every parameter agrees with
//! burn's autodiff through that forward.
//!
//! A step, on the caller's side (`geotask-trainers`):
//! 1. [`GraphStep::new`] takes the model's weights as plain matrices;
//! 2. [`GraphStep::forward`] runs each frame, keeping the activations in the frame's
//!    [`Tape`], and returns `b` (`[N]`) as a leaf tensor that requires its gradient;
//! 3. the caller builds its loss from the `b` leaves in burn and calls `backward`;
//! 4. [`GraphStep::backward`] reads each leaf's gradient, runs the tapes backward (gradients
//!    summed over the frames) and returns every parameter's gradient as burn's
//!    [`GradientsParams`], ready for the optimiser.
//!
//! Backward of one layer (forward in `crate::fused`; `'` marks the layer's output, `d` the
//! loss's gradient): `dn = dh' (1 - u)`, `du = dh' (h - n)`, `dh = dh' u`; with
//! `a_n = dn (1 - n^2)`, `a_r = a_n (gh_n + b_hn) r (1 - r)`, `a_u = du u (1 - u)`:
//! `dgi = [a_r, a_u, a_n]`, `dgh = [a_r, a_u, a_n r]`; `dm = dgi W_i^T`; each message
//! `relu(src_q + dst_p + b)` passes `dm_p` to `src_q` and `dst_p` where it is positive;
//! `dh += [dsrc, ddst, dgh] [W_s | W_d | W_h]^T`. Layer 0's states are gathered node codes,
//! so its map gradients are scattered to the `F` node rows and multiplied there once.
//!
//! The encoder's backward: the projection and the pooling as any linear map; each
//! convolution `y = leaky(cols K + b)` gives `dK = cols^T dy'`, `dcols = dy' K^T` (with `dy'`
//! the gradient through the leaky ReLU, read from the sign of `y`), and `dcols` is added back
//! to the input maps' pixels by the transpose of im2col.
//!
//! Memory: a tape holds `10 h` floats per state row and layer (`K 10 h P N` per frame): 4 MB
//! at the CPU defaults (40 keypoints, hidden 32, K = 2), 45 MB at 60 keypoints, hidden 64,
//! K = 5, ~360 MB at the thesis's hidden 512.

use burn::module::Param;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Gradients, Tensor, TensorData};
use ndarray::{Array2, ShapeBuilder, s};

use crate::error::{Error, Result};
use crate::function::to_vec;
use crate::fused::{
    BLOCK_ROWS, EncoderScratch, FusedWeights, bound_logits, checked_neighbours, dense, ensure,
    gather_columns, gru_kept, messages, readout, shape_err, vectorised,
};
use crate::gemm::{add_weight_grad, gemm, input_grad};
use crate::model::{FrameTensors, LEAK, NodeTensor, TaskFnModel};

/// One frame's forward pass, kept for the backward. [`GraphStep::forward`] fills it and
/// [`GraphStep::backward`] reads it; reuse one per frame slot from step to step (the buffers
/// keep their capacity).
#[derive(Debug, Default)]
pub struct Tape {
    /// The deep encoder's layers (im2col matrices, outputs, pooled features).
    encoder: EncoderScratch,
    /// The descriptor rows, feature-major `[dim, F]` (descriptor encoders).
    rows_t: Vec<f32>,
    /// The patches `[F, side, side]` (deep encoder).
    patches: Vec<f32>,
    /// The `b` leaf handed to the caller.
    b: Option<Tensor<1>>,
    /// `b` values `[N]`.
    b_val: Vec<f32>,
    /// The node codes, feature-major `[h, F]`.
    codes_t: Vec<f32>,
    f: usize,
    n: usize,
    positions: Vec<Vec<usize>>,
    neighbours: Vec<Vec<usize>>,
    /// Per block (instances `j0..j0 + t`, `rows = P t`) and layer `k`, at
    /// `(j0 P K + k rows) 10 h`: the layer's input states `[h, rows]`, its state maps
    /// `[5h, rows]`, messages `[h, rows]`, and gates `r`, `u`, `n` `[3h, rows]`.
    layers: Vec<f32>,
    /// Per block, at `j0 2 h`: `z` `[h, t]`, then the selector's pre-activation `[h, t]`.
    heads: Vec<f32>,
}

impl Tape {
    /// Number of instances of the taped frame.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether the taped frame has no instances.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
}

/// Gradients of the graph encoder's and the selector's weights, in the shapes of
/// [`FusedWeights`]; the three block weights' gradients are column-major (faer's `A^T B`
/// into a column-major output: ~112 against ~102 GFLOP/s at hidden 512, `benches/gemm.rs`).
#[derive(Debug, Clone)]
struct GraphGrads {
    state_maps: Array2<f32>,
    msg_bias: Vec<f32>,
    gru_input: Array2<f32>,
    /// `[b_ir | b_iu | b_in]`.
    input_bias: Vec<f32>,
    /// `[b_hr | b_hu | b_hn]`.
    state_bias: Vec<f32>,
    sel_hidden: Array2<f32>,
    sel_hidden_bias: Vec<f32>,
    sel_out: Vec<f32>,
    sel_out_bias: f32,
    /// The convolutions' kernels (`[9 C_in, C_out]`) and biases (deep encoder; empty for
    /// the descriptor encoders).
    convs: Vec<(Array2<f32>, Vec<f32>)>,
    /// The projection (deep) or the descriptor map (`[C, h]` / `[dim, h]`) and its bias.
    proj: Array2<f32>,
    proj_bias: Vec<f32>,
}

impl GraphGrads {
    fn zeros(h: usize, encoder: &EncoderWeights) -> Self {
        let (convs, proj) = match encoder {
            EncoderWeights::Deep => (Vec::new(), Array2::zeros((0, 0))),
            EncoderWeights::Descriptor(w, _) => (Vec::new(), Array2::zeros(w.dim())),
        };
        Self {
            convs,
            proj,
            proj_bias: vec![0.0; h],
            state_maps: Array2::zeros((h, 5 * h).f()),
            msg_bias: vec![0.0; h],
            gru_input: Array2::zeros((h, 3 * h).f()),
            input_bias: vec![0.0; 3 * h],
            state_bias: vec![0.0; 3 * h],
            sel_hidden: Array2::zeros((h, h).f()),
            sel_hidden_bias: vec![0.0; h],
            sel_out: vec![0.0; h],
            sel_out_bias: 0.0,
        }
    }

    fn clear(&mut self) {
        self.state_maps.fill(0.0);
        self.gru_input.fill(0.0);
        self.sel_hidden.fill(0.0);
        for v in [
            &mut self.msg_bias,
            &mut self.input_bias,
            &mut self.state_bias,
            &mut self.sel_hidden_bias,
            &mut self.sel_out,
        ] {
            v.fill(0.0);
        }
        self.sel_out_bias = 0.0;
        for (k, b) in &mut self.convs {
            k.fill(0.0);
            b.fill(0.0);
        }
        self.proj.fill(0.0);
        self.proj_bias.fill(0.0);
    }
}

/// The node encoder's weights outside burn: the deep encoder's are in
/// [`FusedWeights::deep`]; a descriptor encoder's linear map (`[dim, h]`) and bias here.
#[derive(Debug, Clone)]
enum EncoderWeights {
    Deep,
    Descriptor(Array2<f32>, Vec<f32>),
}

/// Buffers of one block's forward and backward.
#[derive(Debug, Default)]
struct StepScratch {
    node_rows: Vec<usize>,
    /// `[5h, F]`: node codes times `[W_s | W_d | W_h]`.
    node_maps: Vec<f32>,
    state: Vec<f32>,
    gates: Vec<f32>,
    /// `[h, t]`: the selector's GEMM output.
    draw: Vec<f32>,
    dstate: Vec<f32>,
    dgates: Vec<f32>,
    dmsgs: Vec<f32>,
    dmaps: Vec<f32>,
    dsel: Vec<f32>,
    dz: Vec<f32>,
    /// `[5h, F]` and `[h, F]`: layer 0's map and state gradients on the node rows.
    dnode_maps: Vec<f32>,
    dcodes_t: Vec<f32>,
    /// The encoder's backward: a layer's output gradient and its input's.
    dout: Vec<f32>,
    dcols: Vec<f32>,
    dx: Vec<f32>,
}

/// One training step's graph encoder and selector on plain matrices (see the module docs):
/// the weights of the model it was made from, and the step's buffers.
#[derive(Debug)]
pub struct GraphStep {
    w: FusedWeights,
    encoder: EncoderWeights,
    grads: GraphGrads,
    scratch: StepScratch,
}

/// `src[..len]`, or the shape error.
fn part(v: &[f32], at: usize, len: usize) -> Result<&[f32]> {
    v.get(at..at + len)
        .ok_or(shape_err("a taped block's matrices", at + len, v.len()))
}

/// The mutable [`part`].
fn part_mut(v: &mut [f32], at: usize, len: usize) -> Result<&mut [f32]> {
    let l = v.len();
    v.get_mut(at..at + len)
        .ok_or(shape_err("a taped block's matrices", at + len, l))
}

impl GraphStep {
    /// The model's graph encoder and selector weights as plain matrices (take them anew
    /// after every optimiser step).
    pub fn new(model: &TaskFnModel) -> Result<Self> {
        let w = FusedWeights::from_model(model)?;
        let encoder = match (&w.deep, model.descriptor_layer()) {
            (Some(_), _) => EncoderWeights::Deep,
            (None, Some(lin)) => {
                let (dw, db) = dense(lin)?;
                EncoderWeights::Descriptor(dw, db)
            }
            (None, None) => {
                return Err(Error::EncoderInput {
                    encoder: "graph step",
                    given: "a model without a node encoder",
                });
            }
        };
        let mut grads = GraphGrads::zeros(w.hidden, &encoder);
        if let Some(deep) = &w.deep {
            grads.convs = deep
                .convs
                .iter()
                .map(|c| (Array2::zeros(c.kernel.dim()), vec![0.0; c.bias.len()]))
                .collect();
            grads.proj = Array2::zeros(deep.proj.dim());
        }
        Ok(Self {
            w,
            encoder,
            grads,
            scratch: StepScratch::default(),
        })
    }

    /// Runs one frame on plain matrices into `tape`, and returns `b` `[N]` as a leaf tensor
    /// on `frame`'s (autodiff) device that requires its gradient; `positions[p][j]` is instance `j`'s node row at prior position `p` (as in
    /// `PreparedFrame`). Errors: inputs of another encoder, inconsistent positions, a
    /// non-finite code or logit.
    pub fn forward(
        &mut self,
        frame: &FrameTensors,
        positions: &[Vec<usize>],
        tape: &mut Tape,
    ) -> Result<Tensor<1>> {
        let h = self.w.hidden;
        let (f, device) = self.encode(frame, tape)?;
        if tape.codes_t.len() != f * h || tape.codes_t.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite { what: "node codes" });
        }
        let n = frame.len();
        let p_count = positions.len();
        tape.neighbours = checked_neighbours(&frame.edges, positions, n, f)?;
        tape.positions.clear();
        tape.positions.extend_from_slice(positions);
        tape.f = f;
        tape.n = n;
        tape.b_val.clear();
        tape.b_val.resize(n, 0.0);
        if n > 0 && p_count > 0 {
            self.forward_blocks(tape)?;
        }
        bound_logits(&mut tape.b_val, self.w.logit_bound);
        if tape.b_val.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: "network output",
            });
        }
        let b = Tensor::<1>::from_data(TensorData::new(tape.b_val.clone(), [n]), &device)
            .require_grad();
        tape.b = Some(b.clone());
        Ok(b)
    }

    /// The node encoder on `frame`'s inputs into `tape` (codes feature-major in
    /// `tape.codes_t`); returns the node count and the inputs' device.
    fn encode(&self, frame: &FrameTensors, tape: &mut Tape) -> Result<(usize, Device)> {
        let h = self.w.hidden;
        match (&self.w.deep, &self.encoder, &frame.inputs) {
            (Some(deep), _, NodeTensor::Patches(patches)) => {
                let [f, channels, side, side_x] = patches.dims();
                if side != side_x {
                    return Err(shape_err("square patches", side * side, side_x));
                }
                tape.patches = to_vec(patches.clone())?;
                deep.encode(
                    &tape.patches,
                    f,
                    (channels, side),
                    &mut tape.encoder,
                    &mut tape.codes_t,
                )?;
                Ok((f, patches.device()))
            }
            (_, EncoderWeights::Descriptor(w, bias), NodeTensor::Rows(rows)) => {
                let [f, dim] = rows.dims();
                if dim != w.nrows() {
                    return Err(shape_err("descriptor row length", w.nrows(), dim));
                }
                let values = to_vec(rows.clone())?;
                tape.rows_t.clear();
                tape.rows_t
                    .extend((0..dim * f).map(|i| values[(i % f) * dim + i / f]));
                tape.codes_t.clear();
                tape.codes_t.resize(h * f, 0.0);
                gemm(&tape.rows_t, f, w, &mut tape.codes_t)?;
                for (row, &b) in tape.codes_t.chunks_exact_mut(f).zip(bias) {
                    for v in row.iter_mut() {
                        *v += b;
                    }
                }
                Ok((f, rows.device()))
            }
            _ => Err(Error::EncoderInput {
                encoder: "graph step",
                given: "node inputs of another encoder",
            }),
        }
    }

    /// The taped forward of every block of `tape`'s frame (codes, positions filled).
    fn forward_blocks(&mut self, tape: &mut Tape) -> Result<()> {
        let w = &self.w;
        let (h, layers) = (w.hidden, w.layers);
        let (f, n) = (tape.f, tape.n);
        let p_count = tape.positions.len();
        let sc = &mut self.scratch;
        ensure(&mut sc.node_maps, f * 5 * h);
        gemm(&tape.codes_t, f, &w.state_maps_cm, &mut sc.node_maps)?;
        let t_max = (BLOCK_ROWS / p_count).max(1);
        let rows_max = p_count * t_max;
        ensure(&mut sc.state, rows_max * h);
        ensure(&mut sc.gates, rows_max * 3 * h);
        ensure(&mut sc.draw, t_max * h);
        ensure(&mut tape.layers, layers * 10 * h * p_count * n);
        ensure(&mut tape.heads, 2 * h * n);
        for j0 in (0..n).step_by(t_max) {
            let t = t_max.min(n - j0);
            let rows = p_count * t;
            block_rows(&tape.positions, j0, t, &mut sc.node_rows);
            gather_columns(&tape.codes_t, f, &sc.node_rows, &mut sc.state);
            let block = j0 * p_count * layers * 10 * h;
            for k in 0..layers {
                let base = block + k * rows * 10 * h;
                let layer = part_mut(&mut tape.layers, base, rows * 10 * h)?;
                let (state_in, rest) = layer.split_at_mut(rows * h);
                let (maps, rest) = rest.split_at_mut(rows * 5 * h);
                let (msgs, kept) = rest.split_at_mut(rows * h);
                state_in.copy_from_slice(part(&sc.state, 0, rows * h)?);
                if k == 0 {
                    gather_columns(&sc.node_maps, f, &sc.node_rows, maps);
                } else {
                    gemm(&sc.state, rows, &w.state_maps_cm, maps)?;
                }
                messages(maps, &tape.neighbours, t, &w.msg_bias, msgs)?;
                gemm(msgs, rows, &w.gru_input_cm, &mut sc.gates)?;
                gru_kept(&mut sc.state, &sc.gates, maps, rows, &w.gate_bias, kept)?;
            }
            let heads = part_mut(&mut tape.heads, j0 * 2 * h, 2 * h * t)?;
            let (z, sel) = heads.split_at_mut(h * t);
            readout(&sc.state, p_count, t, z);
            gemm(z, t, &w.sel_hidden_cm, sel)?;
            w.select(sel, &mut tape.b_val[j0..j0 + t]);
        }
        Ok(())
    }

    /// The backward of a step: reads the gradient of every tape's `b` leaf in `grads` (the
    /// caller's `loss.backward()`), runs the tapes backward, backpropagates the node codes'
    /// gradients through `model`'s encoder in burn, and returns the gradient of every
    /// parameter of `model` (the model the step's weights came from). A tape whose `b` the
    /// loss did not use contributes nothing.
    pub fn backward(
        &mut self,
        model: &TaskFnModel,
        grads: &Gradients,
        tapes: &[Tape],
    ) -> Result<GradientsParams> {
        self.grads.clear();
        let mut params = GradientsParams::new();
        for tape in tapes {
            let Some(b) = &tape.b else {
                continue;
            };
            let Some(db) = b.grad(grads) else {
                continue;
            };
            let db = to_vec(db)?;
            if db.len() != tape.n {
                return Err(shape_err("gradient of b", tape.n, db.len()));
            }
            if db.iter().any(|v| !v.is_finite()) {
                return Err(Error::NonFinite {
                    what: "gradient of b",
                });
            }
            self.backward_frame(tape, &db)?;
            self.encoder_backward(tape)?;
        }
        let h = self.w.hidden;
        let g = &self.grads;
        let cols = |a: &Array2<f32>, from: usize, to: usize| {
            a.slice(s![.., from..to])
                .iter()
                .copied()
                .collect::<Vec<f32>>()
        };
        let parts = model.parts();
        let p = &mut params;
        register(p, &parts.msg_src.weight, cols(&g.state_maps, 0, h));
        register(p, &parts.msg_dst.weight, cols(&g.state_maps, h, 2 * h));
        register(
            p,
            &parts.gru_state.weight,
            cols(&g.state_maps, 2 * h, 5 * h),
        );
        register(
            p,
            &parts.gru_input.weight,
            g.gru_input.iter().copied().collect(),
        );
        register(
            p,
            &parts.sel_hidden.weight,
            g.sel_hidden.iter().copied().collect(),
        );
        register(p, &parts.sel_out.weight, g.sel_out.clone());
        // `msg_src` has no bias; the messages' bias is `msg_dst`'s.
        register_bias(p, &parts.msg_dst.bias, &g.msg_bias);
        register_bias(p, &parts.gru_input.bias, &g.input_bias);
        register_bias(p, &parts.gru_state.bias, &g.state_bias);
        register_bias(p, &parts.sel_hidden.bias, &g.sel_hidden_bias);
        register_bias(p, &parts.sel_out.bias, &[g.sel_out_bias]);
        // The encoder: burn's conv weights are `[C_out, C_in, 3, 3]`, the transpose of the
        // `[9 C_in, C_out]` kernels (rows `(c, ky, kx)`).
        match (model.deep_encoder(), model.descriptor_layer()) {
            (Some(deep), _) => {
                let (convs, proj) = deep.layers();
                for (conv, (k, b)) in convs.iter().zip(&g.convs) {
                    register(p, &conv.weight, k.t().iter().copied().collect());
                    register_bias(p, &conv.bias, b);
                }
                register(p, &proj.weight, g.proj.iter().copied().collect());
                register_bias(p, &proj.bias, &g.proj_bias);
            }
            (None, Some(lin)) => {
                register(p, &lin.weight, g.proj.iter().copied().collect());
                register_bias(p, &lin.bias, &g.proj_bias);
            }
            (None, None) => {}
        }
        Ok(params)
    }

    /// One tape's backward from `db` (`[N]`): weight gradients added to `self.grads`, the
    /// node codes' gradient into `self.scratch.dcodes_t` (`[h, F]`, feature-major).
    fn backward_frame(&mut self, tape: &Tape, db: &[f32]) -> Result<()> {
        let w = &self.w;
        let g = &mut self.grads;
        let sc = &mut self.scratch;
        let (h, layers) = (w.hidden, w.layers);
        let (f, n) = (tape.f, tape.n);
        let p_count = tape.positions.len();
        sc.dnode_maps.clear();
        sc.dnode_maps.resize(5 * h * f, 0.0);
        sc.dcodes_t.clear();
        sc.dcodes_t.resize(h * f, 0.0);
        if n == 0 || p_count == 0 {
            return Ok(());
        }
        // The logit bound's backward: `b = B tanh((raw - mean) / B)`.
        let bound = w.logit_bound;
        let mut draw: Vec<f32> = if bound > 0.0 {
            db.iter()
                .zip(&tape.b_val)
                .map(|(&d, &b)| d * (1.0 - (b / bound) * (b / bound)))
                .collect()
        } else {
            db.to_vec()
        };
        if bound > 0.0 {
            let mean = (draw.iter().map(|&v| f64::from(v)).sum::<f64>() / n as f64) as f32;
            for v in draw.iter_mut() {
                *v -= mean;
            }
        }
        g.sel_out_bias += draw.iter().sum::<f32>();
        let t_max = (BLOCK_ROWS / p_count).max(1);
        let rows_max = p_count * t_max;
        ensure(&mut sc.dstate, rows_max * h);
        ensure(&mut sc.dgates, rows_max * 3 * h);
        ensure(&mut sc.dmsgs, rows_max * h);
        ensure(&mut sc.dmaps, rows_max * 5 * h);
        ensure(&mut sc.dsel, t_max * h);
        ensure(&mut sc.dz, t_max * h);
        let leak = LEAK as f32;
        for j0 in (0..n).step_by(t_max) {
            let t = t_max.min(n - j0);
            let rows = p_count * t;
            block_rows(&tape.positions, j0, t, &mut sc.node_rows);
            // The selector: raw = w_o . leaky(s) + b_o, s = z W_sh + b_sh.
            let heads = part(&tape.heads, j0 * 2 * h, 2 * h * t)?;
            let (z, sel) = heads.split_at(h * t);
            let d_raw = &draw[j0..j0 + t];
            for (c, (s_c, ds_c)) in sel
                .chunks_exact(t)
                .zip(sc.dsel.chunks_exact_mut(t))
                .enumerate()
            {
                let w_o = w.sel_out[c];
                let (mut dw, mut dbias) = (0.0f32, 0.0f32);
                for ((ds, &s), &dr) in ds_c.iter_mut().zip(s_c).zip(d_raw) {
                    let (a, slope) = if s > 0.0 { (s, 1.0) } else { (leak * s, leak) };
                    dw += dr * a;
                    *ds = dr * w_o * slope;
                    dbias += *ds;
                }
                g.sel_out[c] += dw;
                g.sel_hidden_bias[c] += dbias;
            }
            add_weight_grad(z, &sc.dsel, t, &mut g.sel_hidden)?;
            input_grad(&sc.dsel, t, &w.sel_hidden, false, &mut sc.dz)?;
            // The readout: every position's final state gets dz.
            for (dz_c, ds_c) in sc
                .dz
                .chunks_exact(t)
                .zip(sc.dstate.chunks_exact_mut(rows))
                .take(h)
            {
                for ds_p in ds_c.chunks_exact_mut(t) {
                    ds_p.copy_from_slice(dz_c);
                }
            }
            let block = j0 * p_count * layers * 10 * h;
            for k in (0..layers).rev() {
                let base = block + k * rows * 10 * h;
                let layer = part(&tape.layers, base, rows * 10 * h)?;
                let (state_in, rest) = layer.split_at(rows * h);
                let (maps, rest) = rest.split_at(rows * 5 * h);
                let (msgs, kept) = rest.split_at(rows * h);
                gru_backward(
                    GruTape {
                        state_in,
                        maps,
                        kept,
                        rows,
                    },
                    &w.gate_bias,
                    &mut sc.dstate,
                    &mut sc.dgates,
                    &mut sc.dmaps,
                    g,
                )?;
                add_weight_grad(msgs, &sc.dgates, rows, &mut g.gru_input)?;
                input_grad(&sc.dgates, rows, &w.gru_input, false, &mut sc.dmsgs)?;
                messages_backward(
                    maps,
                    &tape.neighbours,
                    t,
                    &w.msg_bias,
                    &sc.dmsgs,
                    &mut sc.dmaps,
                    &mut g.msg_bias,
                )?;
                if k > 0 {
                    add_weight_grad(state_in, &sc.dmaps, rows, &mut g.state_maps)?;
                    input_grad(&sc.dmaps, rows, &w.state_maps, true, &mut sc.dstate)?;
                } else {
                    // Layer 0: states and maps were gathered from the node rows.
                    scatter_columns(&sc.dmaps, rows, 5 * h, &sc.node_rows, f, &mut sc.dnode_maps);
                    scatter_columns(&sc.dstate, rows, h, &sc.node_rows, f, &mut sc.dcodes_t);
                }
            }
        }
        add_weight_grad(&tape.codes_t, &sc.dnode_maps, f, &mut g.state_maps)?;
        input_grad(&sc.dnode_maps, f, &w.state_maps, true, &mut sc.dcodes_t)?;
        Ok(())
    }

    /// The node encoder's backward from `self.scratch.dcodes_t` (`[h, F]`, feature-major):
    /// its weights' gradients added to `self.grads`.
    fn encoder_backward(&mut self, tape: &Tape) -> Result<()> {
        let f = tape.f;
        let sc = &mut self.scratch;
        let g = &mut self.grads;
        // The projection (deep) or the descriptor map: `codes = x W + b`.
        let x: &[f32] = match (&self.w.deep, &self.encoder) {
            (Some(_), _) => &tape.encoder.pooled,
            (None, EncoderWeights::Descriptor(..)) => &tape.rows_t,
            (None, EncoderWeights::Deep) => return Ok(()),
        };
        add_weight_grad(x, &sc.dcodes_t, f, &mut g.proj)?;
        for (gb, row) in g.proj_bias.iter_mut().zip(sc.dcodes_t.chunks_exact(f)) {
            *gb += row.iter().sum::<f32>();
        }
        let Some(deep) = &self.w.deep else {
            return Ok(());
        };
        let c_last = deep.proj.nrows();
        ensure(&mut sc.dx, c_last * f);
        input_grad(&sc.dcodes_t, f, &deep.proj, false, &mut sc.dx)?;
        // The pooling: every pixel of a map gets its mean's gradient over the area.
        let [_, _, ho, wo] = tape.encoder.sizes[2];
        let area = ho * wo;
        sc.dout.clear();
        sc.dout.extend(
            part(&sc.dx, 0, c_last * f)?
                .iter()
                .flat_map(|&d| std::iter::repeat_n(d / area as f32, area)),
        );
        let leak = LEAK as f32;
        for (l, (conv, (gk, gb))) in deep.convs.iter().zip(g.convs.iter_mut()).enumerate().rev() {
            let (k_rows, c_out) = conv.kernel.dim();
            let [hi, wi, ho, wo] = tape.encoder.sizes[l];
            let m = f * ho * wo;
            let out = part(&tape.encoder.outs[l], 0, c_out * m)?;
            if sc.dout.len() != c_out * m {
                return Err(shape_err("encoder map gradient", c_out * m, sc.dout.len()));
            }
            // Through the leaky ReLU (the output's sign is its input's).
            for (d, &y) in sc.dout.iter_mut().zip(out) {
                if y <= 0.0 {
                    *d *= leak;
                }
            }
            add_weight_grad(&tape.encoder.cols[l], &sc.dout, m, gk)?;
            for (b, plane) in gb.iter_mut().zip(sc.dout.chunks_exact(m)) {
                *b += plane.iter().sum::<f32>();
            }
            if l == 0 {
                break;
            }
            ensure(&mut sc.dcols, k_rows * m);
            input_grad(&sc.dout, m, &conv.kernel, false, &mut sc.dcols)?;
            let c_in = k_rows / 9;
            sc.dx.clear();
            sc.dx.resize(c_in * f * hi * wi, 0.0);
            col2im(
                part(&sc.dcols, 0, k_rows * m)?,
                f,
                (hi, wi),
                (ho, wo),
                &mut sc.dx,
            );
            std::mem::swap(&mut sc.dout, &mut sc.dx);
        }
        Ok(())
    }
}

/// `sum v` in eight interleaved partial sums (a fixed order, so deterministic; vectorises,
/// which one running sum does not).
fn sum_f32(v: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    let chunks = v.chunks_exact(8);
    let rest: f32 = chunks.remainder().iter().sum();
    for c in chunks {
        for (l, &x) in lanes.iter_mut().zip(c) {
            *l += x;
        }
    }
    lanes.iter().sum::<f32>() + rest
}

/// Registers `v` as the gradient of `param` (burn's layout and dims) in `params`.
fn register<const D: usize>(params: &mut GradientsParams, param: &Param<Tensor<D>>, v: Vec<f32>) {
    let value = param.val();
    let t = Tensor::<D>::from_data(TensorData::new(v, value.dims()), &value.device());
    params.register(param.id, t.inner());
}

/// [`register`] for an optional bias.
fn register_bias(params: &mut GradientsParams, param: &Option<Param<Tensor<1>>>, v: &[f32]) {
    if let Some(param) = param {
        register(params, param, v.to_vec());
    }
}

/// The transpose of `crate::fused::im2col`: the feature-major `[9 C, F Ho Wo]` window
/// gradients added to the `[C, F, H, W]` maps' pixels they were read from.
fn col2im(
    dcols: &[f32],
    f: usize,
    (hi, wi): (usize, usize),
    (ho, wo): (usize, usize),
    dx: &mut [f32],
) {
    let plane = f * hi * wi;
    let m = f * ho * wo;
    for (c_rows, dx_c) in dcols.chunks_exact(9 * m).zip(dx.chunks_exact_mut(plane)) {
        for (k, row) in c_rows.chunks_exact(m).enumerate() {
            let (ky, kx) = (k / 3, k % 3);
            for (row_f, dx_f) in row
                .chunks_exact(ho * wo)
                .zip(dx_c.chunks_exact_mut(hi * wi))
            {
                for (oy, out_row) in row_f.chunks_exact(wo).enumerate() {
                    let iy = (2 * oy + ky).wrapping_sub(1);
                    if iy >= hi {
                        continue;
                    }
                    let Some(in_row) = dx_f.get_mut(iy * wi..iy * wi + wi) else {
                        continue;
                    };
                    for (ox, &v) in out_row.iter().enumerate() {
                        let ix = (2 * ox + kx).wrapping_sub(1);
                        if let Some(x) = in_row.get_mut(ix) {
                            *x += v;
                        }
                    }
                }
            }
        }
    }
}

/// A block's taped layer as the GRU backward reads it.
struct GruTape<'a> {
    state_in: &'a [f32],
    maps: &'a [f32],
    kept: &'a [f32],
    rows: usize,
}

/// The GRU's backward for a block (see the module docs): `dstate` (`[h, rows]`) holds `dh'`
/// on entry and the direct part `dh' u` on exit; `dgates` (`[3h, rows]`) gets the input
/// map's output gradient, `dmaps`' features `[2h, 5h)` the state map's; the gate biases'
/// gradients are added to `g`.
fn gru_backward(
    tape: GruTape<'_>,
    gate_bias: &[f32],
    dstate: &mut [f32],
    dgates: &mut [f32],
    dmaps: &mut [f32],
    g: &mut GraphGrads,
) -> Result<()> {
    vectorised(
        #[inline(always)]
        || {
            let GruTape {
                state_in,
                maps,
                kept,
                rows,
            } = tape;
            let h = gate_bias.len() / 4;
            let (dg_r, rest) = dgates.split_at_mut(h * rows);
            let (dg_u, dg_n) = rest.split_at_mut(h * rows);
            let dmaps = part_mut(dmaps, 0, 5 * h * rows)?;
            let (_, dgh) = dmaps.split_at_mut(2 * h * rows);
            let (dgh_r, rest) = dgh.split_at_mut(h * rows);
            let (dgh_u, dgh_n) = rest.split_at_mut(h * rows);
            for c in 0..h {
                let at = c * rows;
                let r = part(kept, at, rows)?;
                let u = part(kept, (h + c) * rows, rows)?;
                let nn = part(kept, (2 * h + c) * rows, rows)?;
                let hp = part(state_in, at, rows)?;
                let gh_n = part(maps, (4 * h + c) * rows, rows)?;
                let b_hn = gate_bias[3 * h + c];
                let dh = part_mut(dstate, at, rows)?;
                let (dgr, dgu, dgn) = (
                    part_mut(dg_r, at, rows)?,
                    part_mut(dg_u, at, rows)?,
                    part_mut(dg_n, at, rows)?,
                );
                let (dhr, dhu, dhn) = (
                    part_mut(dgh_r, at, rows)?,
                    part_mut(dgh_u, at, rows)?,
                    part_mut(dgh_n, at, rows)?,
                );
                // Zipped slices (no bounds checks) so the loop vectorises; the gate-bias sums after.
                for ((((dgr, dgu), (dgn, dhn)), (dh, &hp)), (((&r, &u), &n), &ghn)) in dgr
                    .iter_mut()
                    .zip(dgu.iter_mut())
                    .zip(dgn.iter_mut().zip(dhn.iter_mut()))
                    .zip(dh.iter_mut().zip(hp))
                    .zip(r.iter().zip(u).zip(nn).zip(gh_n))
                {
                    let d = *dh;
                    let dn = d * (1.0 - u);
                    let du = d * (hp - n);
                    let a_n = dn * (1.0 - n * n);
                    *dgr = a_n * (ghn + b_hn) * r * (1.0 - r);
                    *dgu = du * u * (1.0 - u);
                    *dgn = a_n;
                    *dhn = a_n * r;
                    *dh = d * u;
                }
                dhr.copy_from_slice(dgr);
                dhu.copy_from_slice(dgu);
                let (s_r, s_u, s_n, s_hn) =
                    (sum_f32(dgr), sum_f32(dgu), sum_f32(dgn), sum_f32(dhn));
                g.input_bias[c] += s_r;
                g.input_bias[h + c] += s_u;
                g.input_bias[2 * h + c] += s_n;
                g.state_bias[c] += s_r;
                g.state_bias[h + c] += s_u;
                g.state_bias[2 * h + c] += s_hn;
            }
            Ok(())
        },
    )
}

/// The messages' backward for a block of `t` instances (forward: `crate::fused::messages`):
/// `dmsgs` `[h, P t]` in, `dmaps`' features `[0, 2h)` (source and destination maps)
/// overwritten, the bias's gradient added to `dbias`.
fn messages_backward(
    maps: &[f32],
    neighbours: &[Vec<usize>],
    t: usize,
    bias: &[f32],
    dmsgs: &[f32],
    dmaps: &mut [f32],
    dbias: &mut [f32],
) -> Result<()> {
    vectorised(
        #[inline(always)]
        || {
            let h = bias.len();
            let rows = neighbours.len() * t;
            let dmaps = part_mut(dmaps, 0, 2 * h * rows)?;
            dmaps.fill(0.0);
            let (dsrc, ddst) = dmaps.split_at_mut(h * rows);
            for c in 0..h {
                let b = bias[c];
                for (p, nbrs) in neighbours.iter().enumerate() {
                    let at_p = c * rows + p * t;
                    let dst = part(maps, (h + c) * rows + p * t, t)?;
                    let dm = part(dmsgs, at_p, t)?;
                    for &q in nbrs {
                        let src = part(maps, c * rows + q * t, t)?;
                        // `dsrc_q` and `ddst_p` are different matrices, so both can be written here.
                        let ds = part_mut(dsrc, c * rows + q * t, t)?;
                        let dd = part_mut(ddst, at_p, t)?;
                        for ((((ds, dd), &s), &d), &g) in
                            ds.iter_mut().zip(dd.iter_mut()).zip(src).zip(dst).zip(dm)
                        {
                            let v = if s + (d + b) > 0.0 { g } else { 0.0 };
                            *ds += v;
                            *dd += v;
                        }
                    }
                }
                // Every message's gradient reached its destination once: the bias's is their sum.
                dbias[c] += sum_f32(part(ddst, c * rows, rows)?);
            }
            Ok(())
        },
    )
}

/// The node rows of instances `j0..j0 + t` in position-major order (position `p` of every
/// instance of the block, then position `p + 1`), written into `rows`.
fn block_rows(positions: &[Vec<usize>], j0: usize, t: usize, rows: &mut Vec<usize>) {
    rows.clear();
    for pos in positions {
        rows.extend_from_slice(&pos[j0..j0 + t]);
    }
}

/// Adds the columns of a feature-major `[width, rows]` block matrix to the node-row columns
/// `node_rows` of a feature-major `[width, f]` one (the transpose of `gather_columns`).
fn scatter_columns(
    src: &[f32],
    rows: usize,
    width: usize,
    node_rows: &[usize],
    f: usize,
    dst: &mut [f32],
) {
    vectorised(
        #[inline(always)]
        || {
            for (s, d) in src
                .chunks_exact(rows)
                .zip(dst.chunks_exact_mut(f))
                .take(width)
            {
                for (&v, &r) in s.iter().zip(node_rows) {
                    if let Some(x) = d.get_mut(r) {
                        *x += v;
                    }
                }
            }
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{EncoderKind, TaskFnConfig};
    use crate::device::DeviceChoice;
    use crate::function::{FrameInput, NodeRows, prepare};
    use burn::module::{Module, ModuleVisitor, ParamId};
    use burn::tensor::activation::softmax;
    use geotask_geometry::{ConstraintKind, Point, Segment};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Every float parameter's id and rank.
    struct Ids(Vec<(ParamId, usize)>);
    impl ModuleVisitor for Ids {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.push((param.id, D));
        }
    }

    fn grad_values(g: &GradientsParams, id: ParamId, rank: usize) -> Option<Vec<f32>> {
        match rank {
            1 => g.get::<1>(id).map(|t| to_vec(t).unwrap()),
            2 => g.get::<2>(id).map(|t| to_vec(t).unwrap()),
            4 => g.get::<4>(id).map(|t| to_vec(t).unwrap()),
            _ => None,
        }
    }

    /// The test loss of a frame's `b`: a linear part and a softmax-weighted error, so the
    /// gradient reaches every instance unevenly.
    fn loss(b: Tensor<1>, c: &Tensor<1>, e: &Tensor<1>) -> Tensor<1> {
        (b.clone() * c.clone()).sum() + (softmax(b, 0) * e.clone()).sum() * 3.0
    }

    #[test]
    fn taped_gradients_equal_burns_autodiff() {
        // PP with the deep encoder over two blocks (300 instances), PL and LL with the
        // descriptor encoder, with and without the logit bound; two frames in one step.
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut point =
            || Point::new(rng.random_range(-0.9..0.9), rng.random_range(-0.9..0.9)).unwrap();
        let points: Vec<Point> = (0..25).map(|_| point()).collect();
        let segments: Vec<Segment> = (0..4).map(|_| [point(), point()]).collect();
        for (kind, encoder, dim, m, s, bound) in [
            (
                ConstraintKind::PointToPoint,
                EncoderKind::Deep,
                400,
                25,
                0,
                4.0,
            ),
            (
                ConstraintKind::PointToPoint,
                EncoderKind::Deep,
                1200,
                8,
                0,
                4.0,
            ),
            (ConstraintKind::PointToLine, EncoderKind::Sift, 6, 5, 4, 0.0),
            (ConstraintKind::LineToLine, EncoderKind::Sift, 6, 0, 4, 3.0),
        ] {
            let config = TaskFnConfig::new(kind, encoder, dim, 9)
                .with_hidden(8)
                .with_layers(2)
                .with_logit_bound(bound)
                .with_patch_channels(Some(if dim == 1200 { 3 } else { 1 }));
            let device = DeviceChoice::Flex.autodiff();
            let model = TaskFnModel::new(&config, 5, &device);
            let mut data = ChaCha8Rng::seed_from_u64(22);
            let frames: Vec<_> = (0..2)
                .map(|_| {
                    let frame = FrameInput {
                        feature_settings: 9,
                        points: points[..m].to_vec(),
                        segments: segments[..s].to_vec(),
                        rows: NodeRows {
                            dim,
                            values: (0..(m + 2 * s) * dim)
                                .map(|_| data.random::<f32>())
                                .collect(),
                        },
                    };
                    prepare(&config, &frame, &device).unwrap()
                })
                .collect();
            let n = frames[0].space.len();
            assert!(n >= 6, "{kind:?}: {n} instances");
            let weights: Vec<(Tensor<1>, Tensor<1>)> = (0..2)
                .map(|_| {
                    let mut v = |lo: f32, hi: f32| {
                        Tensor::<1>::from_data(
                            TensorData::new(
                                (0..n)
                                    .map(|_| data.random_range(lo..hi))
                                    .collect::<Vec<f32>>(),
                                [n],
                            ),
                            &device,
                        )
                    };
                    (v(-1.0, 1.0), v(0.0, 2.0))
                })
                .collect();
            // burn's autodiff through the burn forward.
            let reference = frames
                .iter()
                .zip(&weights)
                .map(|(p, (c, e))| loss(model.forward(&p.tensors).unwrap().b, c, e))
                .reduce(|a, b| a + b)
                .unwrap();
            let expected = GradientsParams::from_grads(reference.backward(), &model);
            // The taped path.
            let mut step = GraphStep::new(&model).unwrap();
            let mut tapes: Vec<Tape> = (0..2).map(|_| Tape::default()).collect();
            let mut total = None;
            for ((p, (c, e)), tape) in frames.iter().zip(&weights).zip(tapes.iter_mut()) {
                let b = step.forward(&p.tensors, &p.positions, tape).unwrap();
                let b_ref = to_vec(model.forward(&p.tensors).unwrap().b).unwrap();
                let b_val = to_vec(b.clone()).unwrap();
                assert!(b_val.iter().zip(&b_ref).all(|(x, y)| (x - y).abs() < 1e-4));
                let l = loss(b, c, e);
                total = Some(match total {
                    Some(t) => t + l,
                    None => l,
                });
            }
            let grads = total.unwrap().backward();
            let got = step.backward(&model, &grads, &tapes).unwrap();
            let mut ids = Ids(Vec::new());
            model.visit(&mut ids);
            assert!(ids.0.len() >= 12);
            for (id, rank) in ids.0 {
                let want = grad_values(&expected, id, rank).unwrap();
                let have = grad_values(&got, id, rank)
                    .unwrap_or_else(|| panic!("{kind:?}: no gradient for a rank-{rank} parameter"));
                assert_eq!(want.len(), have.len());
                let scale = want.iter().fold(1e-3f32, |a, v| a.max(v.abs()));
                let worst = want
                    .iter()
                    .zip(&have)
                    .fold(0.0f32, |a, (x, y)| a.max((x - y).abs()));
                assert!(
                    worst < 1e-4 * scale.max(1.0),
                    "{kind:?}: rank-{rank} parameter off by {worst} (scale {scale})"
                );
            }
        }
    }

    #[test]
    fn taped_forward_refuses_inconsistent_inputs() {
        let device = DeviceChoice::Flex.autodiff();
        let sift = TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Sift, 6, 9)
            .with_hidden(8)
            .with_layers(2);
        let deep = TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Deep, 400, 9)
            .with_hidden(8)
            .with_layers(2);
        let frame = FrameInput {
            feature_settings: 9,
            points: (0..4)
                .map(|i| Point::new(0.1 * i as f64, 0.2).unwrap())
                .collect(),
            segments: vec![],
            rows: NodeRows {
                dim: 6,
                values: (0..24).map(|v| v as f32 / 24.0).collect(),
            },
        };
        let prepared = prepare(&sift, &frame, &device).unwrap();
        let mut tape = Tape::default();
        // Descriptor rows given to a deep-encoder model.
        let mut step = GraphStep::new(&TaskFnModel::new(&deep, 1, &device)).unwrap();
        let err = step
            .forward(&prepared.tensors, &prepared.positions, &mut tape)
            .unwrap_err();
        assert!(matches!(err, Error::EncoderInput { .. }), "{err}");
        // A node row past the frame's rows, and a position list of the wrong length.
        let model = TaskFnModel::new(&sift, 1, &device);
        let mut step = GraphStep::new(&model).unwrap();
        let mut bad = prepared.positions.clone();
        bad[1][0] = 4;
        let err = step
            .forward(&prepared.tensors, &bad, &mut tape)
            .unwrap_err();
        assert!(matches!(err, Error::LengthMismatch { .. }), "{err}");
        bad[1].pop();
        let err = step
            .forward(&prepared.tensors, &bad, &mut tape)
            .unwrap_err();
        assert!(matches!(err, Error::LengthMismatch { .. }), "{err}");
        // The consistent frame runs, and gives burn's forward's six `b`.
        let b = step
            .forward(&prepared.tensors, &prepared.positions, &mut tape)
            .unwrap();
        assert_eq!(tape.len(), 6);
        let want = to_vec(model.forward(&prepared.tensors).unwrap().b).unwrap();
        let have = to_vec(b).unwrap();
        assert!(have.iter().zip(&want).all(|(x, y)| (x - y).abs() < 1e-4));
    }

    #[test]
    fn thesis_sizes_train() {
        // K = 5, hidden 512 (thesis 5.5): one step's forward and backward run and reach
        // every parameter.
        let device = DeviceChoice::Flex.autodiff();
        let config = TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Deep, 400, 0)
            .with_hidden(512)
            .with_layers(5);
        let model = TaskFnModel::new(&config, 1, &device);
        let mut data = ChaCha8Rng::seed_from_u64(3);
        let frame = FrameInput {
            feature_settings: 0,
            points: (0..4)
                .map(|i| Point::new(0.1 * i as f64, 0.0).unwrap())
                .collect(),
            segments: vec![],
            rows: NodeRows {
                dim: 400,
                values: (0..1600).map(|_| data.random::<f32>()).collect(),
            },
        };
        let prepared = prepare(&config, &frame, &device).unwrap();
        let mut step = GraphStep::new(&model).unwrap();
        let mut tape = Tape::default();
        let b = step
            .forward(&prepared.tensors, &prepared.positions, &mut tape)
            .unwrap();
        let e = Tensor::<1>::from_data(
            TensorData::new(vec![1.0f32, 0.0, 2.0, 0.5, 0.1, 3.0], [6]),
            &device,
        );
        let grads = (softmax(b, 0) * e).sum().backward();
        let got = step
            .backward(&model, &grads, std::slice::from_ref(&tape))
            .unwrap();
        let mut ids = Ids(Vec::new());
        model.visit(&mut ids);
        for (id, rank) in ids.0 {
            let g = grad_values(&got, id, rank).unwrap();
            assert!(g.iter().all(|v| v.is_finite()));
        }
    }
}
