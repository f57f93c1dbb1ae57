//! The network (thesis 5.3.1, 5.4; DECISIONS §11): node encoder `phi`, K message-passing
//! layers with sum aggregation and a GRU node update over the constraint's graph prior, sum
//! readout `z`, and the selector `U_k` giving `b_j`.
//!
//! Every weight is drawn from a `ChaCha8Rng` seeded by the caller (uniform `+-1/sqrt(fan_in)`,
//! PyTorch's default bounds, and He-uniform `+-sqrt(6/fan_in)` for the layers that feed a
//! ReLU), so the same seed gives the same model bytes on every backend.

use burn::module::{Module, ModuleMapper, Param, ParamId};
use burn::nn::{Linear, PaddingConfig2d, conv::Conv2d};
use burn::tensor::activation::{leaky_relu, relu, sigmoid};
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::{EncoderKind, TaskFnConfig};

/// The first parameter id of a network: "geotask\0" in ASCII, so the numbered ids cannot
/// meet burn's random ones in practice.
pub(crate) const PARAM_ID_BASE: u64 = 0x6765_6f74_6173_6b00;

/// Numbers a network's parameters in visiting order. burn draws every parameter's id at
/// random and writes it into the weights file; numbered ids make the same config and seed
/// give the same ids, so two identical trainings write identical bytes (and an optimizer's
/// state, keyed by id, still matches its network after a reload).
pub(crate) struct NumberParams(pub(crate) u64);

impl ModuleMapper for NumberParams {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (_, value, mapper) = param.consume();
        self.0 += 1;
        Param::from_mapped_value(ParamId::from(self.0), value, mapper)
    }
}

/// Negative slope of the leaky ReLUs of the deep encoder and the selector's hidden layer.
/// With plain ReLUs, VGS-IL runs at lr 3e-3 died: every selector (or encoder) unit went
/// negative for every input, `b` became one constant and no gradient reached anything again
/// (measured on the simulated insertion demo: the GCR term exactly 0 from epoch 7 on).
pub(crate) const LEAK: f64 = 0.01;

fn uniform(rng: &mut ChaCha8Rng, n: usize, bound: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-bound..=bound)).collect()
}

/// A `Linear` with seeded weights, `[d_in, d_out]` layout, optional bias.
pub(crate) fn linear(
    rng: &mut ChaCha8Rng,
    d_in: usize,
    d_out: usize,
    bias: bool,
    device: &Device,
) -> Linear {
    linear_with_gain(rng, d_in, d_out, bias, 1.0, device)
}

/// [`linear`] whose weight bound is `gain / sqrt(fan_in)`: `sqrt(6)` (He) for a layer
/// feeding a ReLU, `sqrt(3)` for each half of a split layer whose sum feeds one.
pub(crate) fn linear_with_gain(
    rng: &mut ChaCha8Rng,
    d_in: usize,
    d_out: usize,
    bias: bool,
    gain: f32,
    device: &Device,
) -> Linear {
    let k = 1.0 / (d_in as f32).sqrt();
    let w = Tensor::<2>::from_data(
        TensorData::new(uniform(rng, d_in * d_out, gain * k), [d_in, d_out]),
        device,
    );
    let b = bias.then(|| {
        Param::from_tensor(Tensor::<1>::from_data(
            TensorData::new(uniform(rng, d_out, k), [d_out]),
            device,
        ))
    });
    Linear {
        weight: Param::from_tensor(w),
        bias: b,
    }
}

pub(crate) fn conv3x3_s2(
    rng: &mut ChaCha8Rng,
    c_in: usize,
    c_out: usize,
    device: &Device,
) -> Conv2d {
    let fan_in = c_in * 9;
    let k = 1.0 / (fan_in as f32).sqrt();
    // He-uniform weights (every convolution feeds a ReLU): PyTorch's default bound shrinks
    // the activations ~2.5x per layer, and after three convolutions, the GRU and the
    // selector every instance's `b` started out nearly equal (measured: VGS-IL then sat at
    // the uniform selection for epochs).
    let w = Tensor::<4>::from_data(
        TensorData::new(
            uniform(rng, c_out * fan_in, 6f32.sqrt() * k),
            [c_out, c_in, 3, 3],
        ),
        device,
    );
    let b = Tensor::<1>::from_data(TensorData::new(uniform(rng, c_out, k), [c_out]), device);
    Conv2d {
        weight: Param::from_tensor(w),
        bias: Some(Param::from_tensor(b)),
        stride: [2, 2],
        kernel_size: [3, 3],
        dilation: [1, 1],
        groups: 1,
        padding: PaddingConfig2d::Explicit(1, 1, 1, 1),
    }
}

/// The deep-feature node encoder: three stride-2 3x3 convolutions with ReLU, global average
/// pooling, and a linear map to the hidden size (the architecture of the PyTorch reference
/// `bench/reference/torch_taskfn.py`).
#[derive(Module, Debug)]
pub struct DeepEncoder {
    conv1: Conv2d,
    conv2: Conv2d,
    conv3: Conv2d,
    proj: Linear,
}

impl DeepEncoder {
    fn new(
        rng: &mut ChaCha8Rng,
        c_in: usize,
        channels: [usize; 3],
        hidden: usize,
        device: &Device,
    ) -> Self {
        Self {
            conv1: conv3x3_s2(rng, c_in, channels[0], device),
            conv2: conv3x3_s2(rng, channels[0], channels[1], device),
            conv3: conv3x3_s2(rng, channels[1], channels[2], device),
            proj: linear(rng, channels[2], hidden, true, device),
        }
    }

    /// `[F, C, P, P]` patches -> `[F, hidden]`.
    ///
    /// The convolutions run as a gather of each output position's 3x3 window (channels-last,
    /// padding read from an appended zero row) and one GEMM with the kernel: the same values
    /// as `Conv2d::forward`, without burn-ndarray's per-element indexed convolution, which
    /// took ~90% of a training step (measured with perf).
    pub fn forward(&self, patches: Tensor<4>) -> Tensor<2> {
        let [f, c_in, side_h, side_w] = patches.dims();
        let device = patches.device();
        // [F, C, P, P] -> channels-last [F, P * P, C].
        let mut x = patches.reshape([f, c_in, side_h * side_w]).swap_dims(1, 2);
        let (mut h, mut w) = (side_h, side_w);
        for conv in [&self.conv1, &self.conv2, &self.conv3] {
            let (y, ho, wo) = conv3x3_s2_channels_last(conv, x, h, w, &device);
            x = leaky_relu(y, LEAK);
            (h, w) = (ho, wo);
        }
        let [_, _, c] = x.dims();
        let pooled = x.mean_dim(1).reshape([f, c]);
        self.proj.forward(pooled)
    }

    /// The three convolutions and the projection (for the fused inference path).
    pub(crate) fn layers(&self) -> ([&Conv2d; 3], &Linear) {
        ([&self.conv1, &self.conv2, &self.conv3], &self.proj)
    }

    /// The reference path through burn's `Conv2d` (`[F, C, P, P]` -> `[F, hidden]`).
    #[cfg(test)]
    pub(crate) fn forward_conv2d(&self, patches: Tensor<4>) -> Tensor<2> {
        let x = leaky_relu(self.conv1.forward(patches), LEAK);
        let x = leaky_relu(self.conv2.forward(x), LEAK);
        let x = leaky_relu(self.conv3.forward(x), LEAK);
        let [f, c, h, w] = x.dims();
        let pooled = x.reshape([f, c, h * w]).mean_dim(2).reshape([f, c]);
        self.proj.forward(pooled)
    }
}

/// A 3x3, stride-2, padding-1 convolution of channels-last maps `x` `[F, h * w, C]` with
/// `conv`'s kernel `[C_out, C, 3, 3]` and bias: `[F, ho * wo, C_out]` with
/// `ho = (h - 1) / 2 + 1` (and `wo` likewise).
pub(crate) fn conv3x3_s2_channels_last(
    conv: &Conv2d,
    x: Tensor<3>,
    h: usize,
    w: usize,
    device: &Device,
) -> (Tensor<3>, usize, usize) {
    let [f, hw, c] = x.dims();
    let (ho, wo) = ((h - 1) / 2 + 1, (w - 1) / 2 + 1);
    // Row hw of the extended map is zero: it stands for every padded position.
    let x = Tensor::cat(vec![x, Tensor::zeros([f, 1, c], device)], 1);
    let mut index = Vec::with_capacity(ho * wo * 9);
    for oy in 0..ho {
        for ox in 0..wo {
            for ky in 0..3 {
                for kx in 0..3 {
                    let (iy, ix) = ((2 * oy + ky) as isize - 1, (2 * ox + kx) as isize - 1);
                    let inside = iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w;
                    index.push(if inside {
                        (iy as usize * w + ix as usize) as i64
                    } else {
                        hw as i64
                    });
                }
            }
        }
    }
    let n = index.len();
    let index = Tensor::<1, Int>::from_data(TensorData::new(index, [n]), device);
    // [F, ho*wo*9, C] -> [F*ho*wo, 9*C], columns ordered (ky, kx, c).
    let windows = x.select(1, index).reshape([f * ho * wo, 9 * c]);
    let weight = conv.weight.val(); // [C_out, C, 3, 3]
    let c_out = weight.dims()[0];
    let kernel = weight.permute([2, 3, 1, 0]).reshape([9 * c, c_out]);
    let mut y = windows.matmul(kernel);
    if let Some(bias) = &conv.bias {
        y = y + bias.val().reshape([1, c_out]);
    }
    (y.reshape([f, ho * wo, c_out]), ho, wo)
}

/// A GRU cell (PyTorch's `GRUCell` equations):
/// `r = s(W_ir x + W_hr h)`, `u = s(W_iu x + W_hu h)`, `n = tanh(W_in x + r (W_hn h))`,
/// `h' = n + u (h - n)`; the three gates share one matmul per input.
#[derive(Module, Debug)]
pub struct GruCell {
    input: Linear,
    state: Linear,
    hidden: usize,
}

impl GruCell {
    fn new(rng: &mut ChaCha8Rng, hidden: usize, device: &Device) -> Self {
        Self {
            input: linear(rng, hidden, 3 * hidden, true, device),
            state: linear(rng, hidden, 3 * hidden, true, device),
            hidden,
        }
    }

    /// One update of states `h` `[N, hidden]` with inputs `x` `[N, hidden]`.
    pub fn forward(&self, x: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        let gh = self.state.forward(h.clone());
        self.forward_with_state_map(x, gh, h)
    }

    /// The state-side map `W_h h + b_h`, `[N, hidden]` -> `[N, 3 hidden]`.
    pub fn state_map(&self, h: Tensor<2>) -> Tensor<2> {
        self.state.forward(h)
    }

    /// [`GruCell::forward`] with the state-side map `gh = W_h h + b_h` `[N, 3 hidden]`
    /// already computed (the first layer computes it on the node rows and gathers it).
    pub fn forward_with_state_map(&self, x: Tensor<2>, gh: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        let d = self.hidden;
        let gi = self.input.forward(x);
        let n_rows = h.dims()[0];
        // r and u together: one sigmoid over [N, 2d].
        let ru = sigmoid(
            gi.clone().slice([0..n_rows, 0..2 * d]) + gh.clone().slice([0..n_rows, 0..2 * d]),
        );
        let r = ru.clone().slice([0..n_rows, 0..d]);
        let u = ru.slice([0..n_rows, d..2 * d]);
        let n =
            (gi.slice([0..n_rows, 2 * d..3 * d]) + r * gh.slice([0..n_rows, 2 * d..3 * d])).tanh();
        n.clone() + u * (h - n)
    }
}

/// The whole task-function network.
#[derive(Module, Debug)]
pub struct TaskFnModel {
    deep: Option<DeepEncoder>,
    descriptor: Option<Linear>,
    /// Message `M(h_src, h_dst) = relu(W_s h_src + W_d h_dst + b)`: a linear map of
    /// `[h_src, h_dst]`, split in two so each node state is multiplied once per layer.
    msg_src: Linear,
    msg_dst: Linear,
    gru: GruCell,
    sel_hidden: Linear,
    sel_out: Linear,
    layers: usize,
    /// `b = B tanh((raw - mean raw) / B)` with this `B` (0: unbounded); see
    /// [`TaskFnConfig::logit_bound`].
    logit_bound: f32,
}

/// Borrowed layers of a [`TaskFnModel`].
pub(crate) struct ModelParts<'a> {
    pub(crate) msg_src: &'a Linear,
    pub(crate) msg_dst: &'a Linear,
    pub(crate) gru_input: &'a Linear,
    pub(crate) gru_state: &'a Linear,
    pub(crate) sel_hidden: &'a Linear,
    pub(crate) sel_out: &'a Linear,
    pub(crate) hidden: usize,
    pub(crate) layers: usize,
    pub(crate) logit_bound: f32,
}

/// What the network gives for one frame's instances.
#[derive(Debug, Clone)]
pub struct FrameOutput {
    /// Task-relevance factors `b_j`, `[N]`.
    pub b: Tensor<1>,
    /// Embeddings `z_j`, `[N, hidden]`.
    pub z: Tensor<2>,
}

/// One frame as tensors: node inputs (one row per feature node, the encoder runs once per row)
/// and, per prior node position, the row of every instance's node.
#[derive(Debug, Clone)]
pub struct FrameTensors {
    /// `[F, input_dim]` rows (descriptor encoders) or `[F, 1, P, P]` patches (deep).
    pub(crate) inputs: NodeTensor,
    /// `positions[p][j]` = the input row of instance `j`'s node `p` (prior order).
    pub(crate) positions: Vec<Tensor<1, Int>>,
    /// Undirected prior edges over positions.
    pub(crate) edges: Vec<[usize; 2]>,
    /// Number of instances.
    pub(crate) instances: usize,
}

/// Node inputs in the shape the encoder wants.
#[derive(Debug, Clone)]
pub(crate) enum NodeTensor {
    Patches(Tensor<4>),
    Rows(Tensor<2>),
}

impl FrameTensors {
    /// Number of instances.
    pub fn len(&self) -> usize {
        self.instances
    }

    /// Whether the frame has no instances.
    pub fn is_empty(&self) -> bool {
        self.instances == 0
    }

    /// The frame with every patch (deep encoder) mapped by the same element `k` of the
    /// dihedral group of the square (`k` in `0..8`: rotation by `(k % 4) * 90` degrees, then
    /// a mirror if `k >= 4`; `k = 0` is the identity). A training-time augmentation: a task
    /// part seen in one orientation in the demo (a peg held upright by a hand) is seen at
    /// another on the robot (tilted in the gripper). Descriptor rows (ORB, SIFT: oriented
    /// by construction) are returned unchanged. Shapes: patches `[F, C, P, P]` stay
    /// `[F, C, P, P]`.
    pub fn dihedral(&self, k: usize) -> Self {
        let inputs = match &self.inputs {
            NodeTensor::Patches(p) if !k.is_multiple_of(8) => {
                let mut t = p.clone();
                // A quarter turn: transpose the two spatial axes, then mirror the columns.
                for _ in 0..k % 4 {
                    t = t.swap_dims(2, 3).flip([3]);
                }
                if k % 8 >= 4 {
                    t = t.flip([3]);
                }
                NodeTensor::Patches(t)
            }
            other => other.clone(),
        };
        Self {
            inputs,
            positions: self.positions.clone(),
            edges: self.edges.clone(),
            instances: self.instances,
        }
    }
}

impl TaskFnModel {
    /// A freshly initialised network for `config` (validated by the caller), weights from `seed`.
    pub fn new(config: &TaskFnConfig, seed: u64, device: &Device) -> Self {
        use rand::SeedableRng;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let h = config.hidden;
        let (deep, descriptor) = match config.encoder {
            EncoderKind::Deep => (
                Some(DeepEncoder::new(
                    &mut rng,
                    config.channels(),
                    config.cnn_channels,
                    h,
                    device,
                )),
                None,
            ),
            EncoderKind::Orb | EncoderKind::Sift => (
                None,
                Some(linear(&mut rng, config.input_dim, h, true, device)),
            ),
        };
        let model = Self {
            deep,
            descriptor,
            msg_src: linear_with_gain(&mut rng, h, h, false, 3f32.sqrt(), device),
            msg_dst: linear_with_gain(&mut rng, h, h, true, 3f32.sqrt(), device),
            gru: GruCell::new(&mut rng, h, device),
            sel_hidden: linear_with_gain(&mut rng, h, h, true, 6f32.sqrt(), device),
            sel_out: linear(&mut rng, h, 1, true, device),
            layers: config.layers,
            logit_bound: config.logit_bound as f32,
        };
        model.map(&mut NumberParams(PARAM_ID_BASE))
    }

    /// The deep node encoder, if this network has one.
    pub(crate) fn deep_encoder(&self) -> Option<&DeepEncoder> {
        self.deep.as_ref()
    }

    /// The descriptor encoders' linear map, if this network has one.
    pub(crate) fn descriptor_layer(&self) -> Option<&Linear> {
        self.descriptor.as_ref()
    }

    /// The graph encoder's and selector's layers (for the fused inference path).
    pub(crate) fn parts(&self) -> ModelParts<'_> {
        ModelParts {
            msg_src: &self.msg_src,
            msg_dst: &self.msg_dst,
            gru_input: &self.gru.input,
            gru_state: &self.gru.state,
            sel_hidden: &self.sel_hidden,
            sel_out: &self.sel_out,
            hidden: self.gru.hidden,
            layers: self.layers,
            logit_bound: self.logit_bound,
        }
    }

    /// The node codes of a frame, `[F, hidden]` row-major (`None` when the inputs do not fit
    /// the encoder, or on a non-finite code).
    pub(crate) fn encode_nodes(&self, frame: &FrameTensors) -> Option<Vec<f32>> {
        self.encode(&frame.inputs)
            .and_then(|x| crate::function::to_vec(x).ok())
    }

    /// Encodes every node row once: `[F, hidden]`.
    fn encode(&self, inputs: &NodeTensor) -> Option<Tensor<2>> {
        match (inputs, &self.deep, &self.descriptor) {
            (NodeTensor::Patches(p), Some(deep), _) => Some(deep.forward(p.clone())),
            (NodeTensor::Rows(r), _, Some(lin)) => Some(lin.forward(r.clone())),
            _ => None,
        }
    }

    /// `b` and `z` of every instance of a frame (all instances in one batch). Returns `None`
    /// when the node inputs do not fit the encoder (the caller built them from the config,
    /// so this does not happen through the public API).
    pub fn forward(&self, frame: &FrameTensors) -> Option<FrameOutput> {
        let x = self.encode(&frame.inputs)?;
        let n = frame.instances;
        let p_count = frame.positions.len();
        // States of all positions stacked: rows [p * n, (p + 1) * n) are position p.
        let gather = |t: &Tensor<2>| {
            Tensor::cat(
                frame
                    .positions
                    .iter()
                    .map(|idx| t.clone().select(0, idx.clone()))
                    .collect(),
                0,
            )
        };
        let mut h = gather(&x);
        let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); p_count];
        for &[a, b] in &frame.edges {
            neighbours[a].push(b);
            neighbours[b].push(a);
        }
        let hidden = h.dims()[1];
        for layer in 0..self.layers {
            // Layer 0's states are gathered node encodings, so its three state-side maps are
            // computed once per node row (F rows) and gathered, instead of once per instance
            // position (P x N rows): the same values, a quarter of the first layer's matmuls.
            let (src, dst, gh) = if layer == 0 {
                (
                    gather(&self.msg_src.forward(x.clone())),
                    gather(&self.msg_dst.forward(x.clone())),
                    gather(&self.gru.state_map(x.clone())),
                )
            } else {
                (
                    self.msg_src.forward(h.clone()),
                    self.msg_dst.forward(h.clone()),
                    self.gru.state_map(h.clone()),
                )
            };
            let part = |t: &Tensor<2>, p: usize| t.clone().slice([p * n..(p + 1) * n, 0..hidden]);
            let messages: Vec<Tensor<2>> = (0..p_count)
                .map(|p| {
                    let d = part(&dst, p);
                    neighbours[p]
                        .iter()
                        .map(|&q| relu(part(&src, q) + d.clone()))
                        .reduce(|a, b| a + b)
                        .unwrap_or_else(|| d.zeros_like())
                })
                .collect();
            h = self
                .gru
                .forward_with_state_map(Tensor::cat(messages, 0), gh, h);
        }
        let z = h
            .reshape([p_count, n, hidden])
            .sum_dim(0)
            .reshape([n, hidden]);
        let raw = self
            .sel_out
            .forward(leaky_relu(self.sel_hidden.forward(z.clone()), LEAK))
            .reshape([n]);
        // Centred on the frame's mean, then bounded: the softmax over the frame is unchanged
        // by the centring, and a common offset can no longer drift every instance into the
        // bound's flat tails (which, measured, froze training: b constant, no gradient).
        let b = if self.logit_bound > 0.0 {
            let centred = raw.clone() - raw.mean();
            (centred / self.logit_bound).tanh() * self.logit_bound
        } else {
            raw
        };
        Some(FrameOutput { b, z })
    }
}
