//! Preparation of the demos for training (once per run): each frame's tensors and compared
//! errors, the correspondences and flow of every transition, the oracle's and the probe's
//! ground truth, the to-goal falls; and the epoch's windows of transitions (seeded).

use burn::tensor::{Device, Int, Tensor};
use geotask_taskfn::{PreparedFrame, TaskFnConfig, burn, prepare};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::terms::int_tensor;
use super::{ScoreForm, VgsIlParams};
use crate::data::{Demo, corresponding_instances};
use crate::error::{Error, Result};

/// Instances of a frame carried by flow into the next: `(instance, compared error there)`,
/// and the instances' index tensor.
pub(super) type Flowed = (Vec<(usize, f64)>, Tensor<1, Int>);

pub(crate) struct Prepared {
    pub(crate) frames: Vec<PreparedFrame>,
    /// The compared errors (after the error scale) per frame.
    pub(super) errors: Vec<Vec<f64>>,
    /// Per transition t: the corresponding instances `(j in t, j' in t+1)`.
    pub(super) pairs: Vec<Vec<(usize, usize)>>,
    /// Per transition t: instances of frame t carried by optical flow into t+1, with their
    /// compared error there, and the index tensor of those instances.
    pub(super) flowed: Vec<Option<Flowed>>,
    /// Per transition t: (ia, ib) index tensors of corresponding instances, if any.
    pub(super) gcr: Vec<Option<(Tensor<1, Int>, Tensor<1, Int>)>>,
    /// Per frame: the instances ground truth calls correct (oracle only), if any.
    pub(super) truth: Vec<Option<Tensor<1, Int>>>,
    /// Per frame: the same instances as indices (empty: unknown); the probe's only.
    pub(super) truth_ids: Vec<Vec<usize>>,
    /// Per frame t before the last (to-goal and horizons only): every instance's mean fall
    /// per frame of the compared error from t to the last frame (or over the horizons), if
    /// the demo carries flow.
    pub(super) to_goal: Vec<Option<Vec<f64>>>,
}

pub(crate) fn prepare_demos(
    config: &TaskFnConfig,
    params: &VgsIlParams,
    demos: &[Demo],
    device: &Device,
) -> Result<Vec<Prepared>> {
    demos
        .iter()
        .map(|demo| {
            demo.validate()?;
            // GCR's and the matched/expected scores' correspondences (the flow is the same
            // whichever is chosen).
            let matches = demo.correspondences(params.correspondence);
            let frames = demo
                .frames
                .iter()
                .map(|f| prepare(config, f, device))
                .collect::<std::result::Result<Vec<_>, _>>()?;
            if let Some(t) = frames.iter().position(|f| f.space.is_empty()) {
                return Err(Error::Invalid {
                    what: "demo frame",
                    detail: format!(
                        "{} frame {t}: no instances of the constraint type",
                        demo.name
                    ),
                });
            }
            let errors: Vec<Vec<f64>> = frames
                .iter()
                .map(|f| {
                    f.norms
                        .iter()
                        .map(|&n| params.error.apply(n, params.log_floor))
                        .collect()
                })
                .collect();
            let pairs: Vec<Vec<(usize, usize)>> = (0..frames.len() - 1)
                .map(|t| {
                    corresponding_instances(&frames[t].space, &frames[t + 1].space, &matches[t])
                })
                .collect();
            let gcr = pairs
                .iter()
                .map(|p| {
                    (!p.is_empty()).then(|| {
                        let (a, b): (Vec<usize>, Vec<usize>) = p.iter().copied().unzip();
                        (int_tensor(&a, device), int_tensor(&b, device))
                    })
                })
                .collect();
            let flowed = (0..frames.len() - 1)
                .map(|t| {
                    let f = crate::data::flowed_errors(
                        &frames[t].space,
                        &demo.frames[t],
                        &demo.matches[t],
                    )?;
                    let f: Vec<(usize, f64)> = f
                        .into_iter()
                        .map(|(j, n)| (j, params.error.apply(n, params.log_floor)))
                        .collect();
                    let idx: Vec<usize> = f.iter().map(|x| x.0).collect();
                    Ok((!f.is_empty()).then(|| (f, int_tensor(&idx, device))))
                })
                .collect::<Result<Vec<_>>>()?;
            if params.score == ScoreForm::Oracle && demo.truth.iter().all(Vec::is_empty) {
                return Err(Error::Invalid {
                    what: "demo",
                    detail: format!(
                        "{}: the oracle score needs the simulator's ground truth",
                        demo.name
                    ),
                });
            }
            let truth = (0..frames.len())
                .map(|t| {
                    demo.truth
                        .get(t)
                        .filter(|j| !j.is_empty())
                        .map(|j| int_tensor(j, device))
                })
                .collect();
            let last = frames.len() - 1;
            let to_goal = (0..frames.len())
                .map(|t| {
                    let scale = |n| params.error.apply(n, params.log_floor);
                    match params.score {
                        _ if t == last => Ok(None),
                        ScoreForm::ToGoal => {
                            crate::data::goal_falls(demo, t, &frames[t].space, scale)
                        }
                        ScoreForm::Horizons => {
                            crate::data::horizon_falls(demo, t, &frames[t].space, scale)
                        }
                        _ => Ok(None),
                    }
                })
                .collect::<Result<Vec<_>>>()?;
            let truth_ids = (0..frames.len())
                .map(|t| demo.truth.get(t).cloned().unwrap_or_default())
                .collect();
            Ok(Prepared {
                to_goal,
                truth,
                truth_ids,
                frames,
                errors,
                pairs,
                flowed,
                gcr,
            })
        })
        .collect()
}

/// The epoch's steps: `(demo, frames)` windows of `batch` transitions between the listed
/// frames (increasing). With `span == 1` the frames are consecutive: windows of `batch`
/// transitions starting at a random phase in `[0, batch)` per demo (the first window of a demo
/// may be shorter), covering every transition exactly once. With `span > 1` the demo is walked
/// from a random first frame in `[0, span)` by gaps drawn uniformly from `[1, span]`, and the
/// walk is cut into windows of `batch` transitions; walks repeat until the epoch holds as many
/// transitions as the demo.
pub(super) fn windows(
    data: &[Prepared],
    batch: usize,
    span: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<(usize, Vec<usize>)> {
    use rand::Rng;
    let mut out = Vec::new();
    for (d, p) in data.iter().enumerate() {
        let n = p.frames.len() - 1;
        if span <= 1 {
            let phase = rng.random_range(0..batch);
            let mut start = 0;
            if phase > 0 {
                out.push((d, (0..=phase.min(n)).collect()));
                start = phase.min(n);
            }
            while start < n {
                let len = batch.min(n - start);
                out.push((d, (start..=start + len).collect()));
                start += len;
            }
        } else {
            // Walks until the epoch holds as many transitions as the demo has.
            let mut transitions = 0;
            while transitions < n {
                // From a first frame in [0, span) to the last by gaps in [1, span] (the last
                // gap shortened to land on the demo's end), so every walk makes progress.
                let mut walk = vec![rng.random_range(0..span.min(n))];
                while let Some(&t) = walk.last().filter(|&&t| t < n) {
                    walk.push(t + rng.random_range(1..=span.min(n - t)));
                }
                let mut start = 0;
                while start + 1 < walk.len() {
                    let end = (start + batch).min(walk.len() - 1);
                    out.push((d, walk[start..=end].to_vec()));
                    transitions += end - start;
                    start = end;
                }
            }
        }
    }
    out
}

/// The seeded generator of one epoch's `salt`-th stream (order, Monte Carlo, goal, augmentation).
pub(crate) fn epoch_rng(seed: u64, epoch: usize, salt: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(
        seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ salt.wrapping_mul(0xD1B5_4A32_D192_ED03),
    )
}
