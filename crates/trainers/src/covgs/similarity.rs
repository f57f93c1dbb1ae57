//! CoVGS-IL's similarity phase (thesis 6.4.3-6.4.4, eq. 6.3-6.6): frames of two different
//! objects paired at the same normalised task phase, the softmax-weighted task embedding
//! `z~ = sum_j g_j z_j` of a frame, their cosine similarity, and the momentum update
//! `theta <- beta theta + (1 - beta) theta_sim` of Algorithm 4.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::Tensor;
use burn::tensor::activation::softmax;
use geotask_taskfn::{PreparedFrame, TaskFnModel, burn};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};

/// One frame of the pooled demos: `(demo, frame)`.
pub type FrameAt = (usize, usize);

/// `count` pairs of frames of two *different* objects at the same normalised task phase:
/// per pair, an object `a` and another `b` drawn uniformly, a demo of each drawn uniformly,
/// a phase `u` uniform in `[0, 1]`, and in each demo the frame `round(u (n - 1))` of its `n`
/// frames. `objects[k]` lists object `k`'s demos as `(demo index, frame count)`. Needs two
/// objects with a demo each (the caller's validation); fewer give no pairs.
pub fn phase_pairs(
    objects: &[Vec<(usize, usize)>],
    count: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<(FrameAt, FrameAt)> {
    let k = objects.len();
    if k < 2 || objects.iter().any(Vec::is_empty) {
        return Vec::new();
    }
    let frame_at = |demos: &[(usize, usize)], pick: usize, u: f64| {
        let (d, n) = demos[pick];
        (d, (u * (n.max(1) - 1) as f64).round() as usize)
    };
    (0..count)
        .map(|_| {
            let a = rng.random_range(0..k);
            let mut b = rng.random_range(0..k - 1);
            if b >= a {
                b += 1;
            }
            let da = rng.random_range(0..objects[a].len());
            let db = rng.random_range(0..objects[b].len());
            let u: f64 = rng.random();
            (frame_at(&objects[a], da, u), frame_at(&objects[b], db, u))
        })
        .collect()
}

/// The frame's task embedding `z~ = sum_j g_j z_j` (`[hidden]`, eq. 6.6), `g = softmax(b)`
/// over the frame's instances (eq. 6.5), through burn's forward (autodiff on an autodiff
/// device).
pub fn weighted_embedding(model: &TaskFnModel, frame: &PreparedFrame) -> Result<Tensor<1>> {
    let out = model
        .forward(&frame.tensors)
        .ok_or_else(|| Error::Invalid {
            what: "similarity step",
            detail: "the frame's node inputs do not fit the encoder".to_owned(),
        })?;
    let [n, hidden] = out.z.dims();
    let g = softmax(out.b, 0).reshape([n, 1]);
    Ok((out.z * g).sum_dim(0).reshape([hidden]))
}

/// A ranked frame's task embedding `z~ = sum_j g_j z_j` (eq. 6.6) from its instances' softmax
/// weights and embeddings (the inference path's twin of [`weighted_embedding`]; what Fig. 6.6
/// plots the first component of). Empty for a frame without instances.
pub fn task_embedding(ranking: &geotask_taskfn::Ranking) -> Vec<f64> {
    let hidden = ranking.instances.first().map_or(0, |i| i.z.len());
    let mut z = vec![0.0; hidden];
    for inst in &ranking.instances {
        for (acc, &v) in z.iter_mut().zip(&inst.z) {
            *acc += f64::from(inst.g) * f64::from(v);
        }
    }
    z
}

/// Cosine similarity of two vectors (eq. 6.4), `[1]`; the norms' product floored at 1e-12.
pub fn cosine(a: Tensor<1>, b: Tensor<1>) -> Tensor<1> {
    let dot = (a.clone() * b.clone()).sum();
    let norms = ((a.clone() * a).sum() * (b.clone() * b).sum()).sqrt();
    dot / norms.clamp_min(1e-12)
}

/// The float parameters of a module, in visiting order, detached.
struct Collect(Vec<Tensor<1>>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let value = param.val().detach();
        let n = value.shape().num_elements();
        self.0.push(value.reshape([n]));
    }
}

/// `theta <- beta theta + (1 - beta) theta_sim`, parameter by parameter in visiting order.
struct Blend {
    beta: f64,
    sim: std::vec::IntoIter<Tensor<1>>,
    mismatch: bool,
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (id, value, mapper) = param.consume();
        let dims = value.dims();
        let require_grad = value.is_require_grad();
        let Some(sim) = self.sim.next() else {
            self.mismatch = true;
            return Param::from_mapped_value(id, value, mapper);
        };
        if sim.dims()[0] != value.shape().num_elements() {
            self.mismatch = true;
            return Param::from_mapped_value(id, value, mapper);
        }
        // Detached again: a fresh leaf, as the optimiser's steps leave the parameters.
        let blended = (value.detach() * self.beta + sim.reshape(dims) * (1.0 - self.beta)).detach();
        let blended = if require_grad {
            blended.require_grad()
        } else {
            blended
        };
        Param::from_mapped_value(id, blended, mapper)
    }
}

/// The momentum update of Algorithm 4: every parameter of `theta` becomes `beta theta +
/// (1 - beta) theta_sim` (ids, and so the optimiser's state, kept). `theta_sim` must be a
/// network of the same config (a clone of `theta` trained on).
pub fn momentum_update(
    theta: TaskFnModel,
    theta_sim: &TaskFnModel,
    beta: f64,
) -> Result<TaskFnModel> {
    let mut collect = Collect(Vec::new());
    theta_sim.visit(&mut collect);
    let mut blend = Blend {
        beta,
        sim: collect.0.into_iter(),
        mismatch: false,
    };
    let blended = theta.map(&mut blend);
    if blend.mismatch || blend.sim.next().is_some() {
        return Err(Error::Invalid {
            what: "momentum update",
            detail: "T_sim's parameters do not match T_k's".to_owned(),
        });
    }
    Ok(blended)
}
