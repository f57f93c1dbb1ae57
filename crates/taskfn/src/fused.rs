//! The inference path of the graph encoder and selector, fused on the CPU: the same network as
//! [`crate::TaskFnModel::forward`] (thesis 5.4; SPEC 4) computed with plain matrices, one GEMM
//! per weight and layer (ndarray / matrixmultiply, single-threaded) and the GRU's gates,
//! messages and readout in single passes with a vectorisable `exp`.
//!
//! Why: the control loop ranks a 60-keypoint frame (1770 PP instances) at 30 Hz. burn's CPU
//! backends evaluate `sigmoid`/`tanh` one scalar libm call at a time and materialise every
//! intermediate; inference needs no autodiff graph, so this path keeps burn for the node
//! encoder (which runs on the F node rows only) and the weights, and does the per-instance
//! work itself. Training stays entirely in burn. Tests check that both paths agree to 1e-4.
//!
//! Shapes: `F` node rows, `P` prior positions, `N` instances, `h` hidden. States are stored
//! position-major, `[P * N, h]` (rows `[p N, (p + 1) N)` are position `p`), as in burn.

use ndarray::linalg::general_mat_mul;
use ndarray::{Array1, Array2, ArrayView2, s};

use crate::error::{Error, Result};
use crate::function::to_vec;
use crate::model::{FrameTensors, TaskFnModel};

/// A linear map `y = x W + b` with `W` `[d_in, d_out]` (burn's layout).
#[derive(Debug, Clone)]
struct Dense {
    weight: Array2<f32>,
    bias: Option<Array1<f32>>,
}

impl Dense {
    fn from_burn(linear: &burn::nn::Linear) -> Result<Self> {
        let [d_in, d_out] = linear.weight.val().dims();
        let w = to_vec(linear.weight.val())?;
        let actual = w.len();
        let weight =
            Array2::from_shape_vec((d_in, d_out), w).map_err(|_| Error::LengthMismatch {
                what: "linear weight values",
                expected: d_in * d_out,
                actual,
            })?;
        let bias = match &linear.bias {
            Some(b) => Some(Array1::from_vec(to_vec(b.val())?)),
            None => None,
        };
        Ok(Self { weight, bias })
    }

    /// The maps side by side: `x [W_1 | W_2 | ...] + [b_1 | b_2 | ...]` (a missing bias is
    /// zero), so one GEMM packs `x` once for all of them.
    fn stack(maps: &[&Dense]) -> Result<Self> {
        let views: Vec<_> = maps.iter().map(|m| m.weight.view()).collect();
        let weight = ndarray::concatenate(ndarray::Axis(1), &views)
            .map_err(|_| shape_err("stacked weights with equal input sizes", 0, views.len()))?;
        let bias = maps
            .iter()
            .flat_map(|m| match &m.bias {
                Some(b) => b.to_vec(),
                None => vec![0.0; m.weight.ncols()],
            })
            .collect::<Vec<f32>>();
        Ok(Self {
            weight,
            bias: Some(Array1::from_vec(bias)),
        })
    }

    /// `x W + b`, `[R, d_in]` -> `[R, d_out]`.
    fn apply(&self, x: ArrayView2<'_, f32>) -> Array2<f32> {
        let mut out = Array2::zeros((x.nrows(), self.weight.ncols()));
        if let Some(b) = &self.bias {
            for mut row in out.rows_mut() {
                row.assign(b);
            }
        }
        general_mat_mul(1.0, &x, &self.weight, 1.0, &mut out);
        out
    }
}

/// An internal shape invariant broken (`expected` elements, `actual` found).
fn shape_err(what: &'static str, expected: usize, actual: usize) -> Error {
    Error::LengthMismatch {
        what,
        expected,
        actual,
    }
}

/// The graph encoder's and selector's weights as plain matrices.
#[derive(Debug, Clone)]
pub(crate) struct FusedWeights {
    /// `[W_s | W_d | W_h]` (`[h, 5h]`): the message maps of the source and destination state
    /// and the GRU's state map, one GEMM per layer (measured at hidden 32: packing the state
    /// matrix was 13% of inference when each of the three maps packed it again).
    state_maps: Dense,
    gru_input: Dense,
    sel_hidden: Dense,
    sel_out: Dense,
    hidden: usize,
    layers: usize,
    logit_bound: f32,
}

/// `exp(x)` in single precision (relative error ~2e-7 on the clamped range), written so the
/// loops that call it vectorise: Cody-Waite reduction by `ln 2`, a degree-6 polynomial, and
/// the exponent set through the bit pattern.
#[inline(always)]
fn exp_f32(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // Round to nearest with the 1.5 * 2^23 trick (no branch, no libm): the integer sits in
    // the low mantissa bits of `t`, so no float-to-int conversion is needed either.
    let t = x * std::f32::consts::LOG2_E + 12_582_912.0;
    let n = t - 12_582_912.0;
    let n_int = (t.to_bits() as i32).wrapping_sub(0x4B40_0000);
    let r = x - n * 0.693_145_75 - n * 1.428_606_8e-6;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (0.166_666_67 + r * (0.041_666_67 + r * (0.008_333_4 + r * 0.001_388_89)))));
    let scale = f32::from_bits((n_int.wrapping_add(127) as u32) << 23);
    p * scale
}

#[inline(always)]
fn sigmoid_f32(x: f32) -> f32 {
    1.0 / (1.0 + exp_f32(-x))
}

#[inline(always)]
fn tanh_f32(x: f32) -> f32 {
    1.0 - 2.0 / (exp_f32(2.0 * x) + 1.0)
}

impl FusedWeights {
    pub(crate) fn from_model(model: &TaskFnModel) -> Result<Self> {
        let parts = model.parts();
        Ok(Self {
            state_maps: Dense::stack(&[
                &Dense::from_burn(parts.msg_src)?,
                &Dense::from_burn(parts.msg_dst)?,
                &Dense::from_burn(parts.gru_state)?,
            ])?,
            gru_input: Dense::from_burn(parts.gru_input)?,
            sel_hidden: Dense::from_burn(parts.sel_hidden)?,
            sel_out: Dense::from_burn(parts.sel_out)?,
            hidden: parts.hidden,
            layers: parts.layers,
            logit_bound: parts.logit_bound,
        })
    }

    /// `b` `[N]` and `z` `[N, h]` (row-major) of a frame; the node encoder runs in burn.
    pub(crate) fn forward(
        &self,
        model: &TaskFnModel,
        frame: &FrameTensors,
        positions: &[Vec<usize>],
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let h = self.hidden;
        let n = frame.len();
        let p_count = positions.len();
        let codes = model.encode_nodes(frame).ok_or(Error::EncoderInput {
            encoder: "fused",
            given: "node inputs of another encoder",
        })?;
        let f = codes.len() / h.max(1);
        let code_len = codes.len();
        let x = Array2::from_shape_vec((f, h), codes)
            .map_err(|_| shape_err("node codes (rows x hidden)", f * h, code_len))?;
        for rows in positions {
            if rows.len() != n {
                return Err(shape_err("instances per prior position", n, rows.len()));
            }
            if let Some(&r) = rows.iter().find(|&&r| r >= f) {
                return Err(shape_err("node row index below the row count", f, r));
            }
        }
        let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); p_count];
        for &[a, b] in &frame.edges {
            neighbours[a].push(b);
            neighbours[b].push(a);
        }
        // Row of position p, instance j in a per-node matrix (layer 0) or a state matrix.
        let gather = |m: &Array2<f32>| -> Array2<f32> {
            let mut out = Array2::zeros((p_count * n, m.ncols()));
            for (p, rows) in positions.iter().enumerate() {
                for (j, &r) in rows.iter().enumerate() {
                    out.row_mut(p * n + j).assign(&m.row(r));
                }
            }
            out
        };
        let mut state = gather(&x);
        let mut messages = Array2::<f32>::zeros((p_count * n, h));
        for layer in 0..self.layers {
            // [src | dst | gh] per state row: layer 0 maps the F node rows and gathers them.
            let maps = if layer == 0 {
                gather(&self.state_maps.apply(x.view()))
            } else {
                self.state_maps.apply(state.view())
            };
            let src = maps.slice(s![.., 0..h]);
            let dst = maps.slice(s![.., h..2 * h]);
            // m_p = sum_{q in N(p)} relu(src_q + dst_p).
            messages.fill(0.0);
            for (p, nbrs) in neighbours.iter().enumerate() {
                for &q in nbrs {
                    let mut mp = messages.slice_mut(s![p * n..(p + 1) * n, ..]);
                    let sq = src.slice(s![q * n..(q + 1) * n, ..]);
                    let dp = dst.slice(s![p * n..(p + 1) * n, ..]);
                    ndarray::Zip::from(&mut mp)
                        .and(&sq)
                        .and(&dp)
                        .for_each(|m, &a, &b| *m += (a + b).max(0.0));
                }
            }
            let gi = self.gru_input.apply(messages.view());
            // GRU (PyTorch's GRUCell): r, u = s(gi + gh); n = tanh(gi_n + r gh_n);
            // h' = n + u (h - n). One pass per row over the three gate blocks.
            let (Some(hs), Some(gis), Some(all)) =
                (state.as_slice_mut(), gi.as_slice(), maps.as_slice())
            else {
                return Err(shape_err("contiguous state and gate matrices", 3, 0));
            };
            // Zipped slices (no bounds checks) so the loop vectorises; a state row's GRU
            // state map is the last 3h of its `maps` row.
            for ((hrow, girow), ghrow) in hs
                .chunks_exact_mut(h)
                .zip(gis.chunks_exact(3 * h))
                .zip(all.chunks_exact(5 * h).map(|row| &row[2 * h..]))
            {
                let (gi_r, gi_rest) = girow.split_at(h);
                let (gi_u, gi_n) = gi_rest.split_at(h);
                let (gh_r, gh_rest) = ghrow.split_at(h);
                let (gh_u, gh_n) = gh_rest.split_at(h);
                for ((((((hk, &ir), &iu), &inn), &hr), &hu), &hn) in hrow
                    .iter_mut()
                    .zip(gi_r)
                    .zip(gi_u)
                    .zip(gi_n)
                    .zip(gh_r)
                    .zip(gh_u)
                    .zip(gh_n)
                {
                    let r = sigmoid_f32(ir + hr);
                    let u = sigmoid_f32(iu + hu);
                    let nn = tanh_f32(inn + r * hn);
                    *hk = nn + u * (*hk - nn);
                }
            }
        }
        // Sum readout over positions, then the selector.
        let mut z = Array2::<f32>::zeros((n, h));
        for p in 0..p_count {
            z += &state.slice(s![p * n..(p + 1) * n, ..]);
        }
        let mut hidden = self.sel_hidden.apply(z.view());
        let leak = crate::model::LEAK as f32;
        hidden.mapv_inplace(|v| if v > 0.0 { v } else { leak * v });
        let b = self.sel_out.apply(hidden.view());
        let bound = self.logit_bound;
        let b: Vec<f32> = if bound > 0.0 {
            // As the burn forward: centred on the frame's mean, then bounded.
            let mean =
                (b.iter().map(|&v| f64::from(v)).sum::<f64>() / b.len().max(1) as f64) as f32;
            b.into_iter()
                .map(|v| ((v - mean) / bound).tanh() * bound)
                .collect()
        } else {
            b.into_iter().collect()
        };
        let z: Vec<f32> = z.into_iter().collect();
        if b.iter().chain(&z).any(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: "network output",
            });
        }
        Ok((b, z))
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
            let s = (sigmoid_f32(x) - 1.0 / (1.0 + (-x).exp())).abs();
            let t = (tanh_f32(x) - x.tanh()).abs();
            worst = [worst[0].max(e), worst[1].max(s), worst[2].max(t)];
        }
        assert!(worst[0] < 1e-6, "exp rel err {}", worst[0]);
        assert!(worst[1] < 1e-6, "sigmoid abs err {}", worst[1]);
        assert!(worst[2] < 1e-6, "tanh abs err {}", worst[2]);
        // Saturation, no NaN at the ends.
        assert!(sigmoid_f32(-1e9) < 1e-30);
        assert_eq!(sigmoid_f32(1e9), 1.0);
        assert_eq!(tanh_f32(1e9), 1.0);
        assert_eq!(tanh_f32(-1e9), -1.0);
    }
}
