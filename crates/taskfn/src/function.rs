//! The inference API: a frame's features in, its instances ranked with `b_j`, `g_j`, `z_j`
//! and each instance's geometric error norm `||E_j||` out; saving and loading a model.

use std::path::Path;

use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::{Device, Int, Tensor, TensorData};
use geotask_geometry::{AdmissibleSpace, ConstraintKind, Point, Segment, prior};

use crate::config::{EncoderKind, PatchNorm, TaskFnConfig};
use crate::device::DeviceChoice;
use crate::error::{Error, Result};
use crate::fused::{FusedWeights, ScratchCell};
use crate::model::{FrameOutput, FrameTensors, NodeTensor, TaskFnModel};

/// Per-node input rows of one frame: one row per keypoint (in keypoint order), then two per
/// segment (endpoint 0, endpoint 1, in segment order).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeRows {
    /// Length of one row (`patch_side^2` or the descriptor length).
    pub dim: usize,
    /// Row-major values.
    pub values: Vec<f32>,
}

/// One frame's features as the task function takes them.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameInput {
    /// Hash of the settings the features were computed with.
    pub feature_settings: u64,
    /// Keypoints, normalised coordinates (eq. 7.1), strongest first.
    pub points: Vec<Point>,
    /// Segments (normalised endpoints), longest first.
    pub segments: Vec<Segment>,
    /// Node rows: `points.len() + 2 * segments.len()` rows of the encoder's input.
    pub rows: NodeRows,
}

/// One ranked instance.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RankedInstance {
    /// Index in the frame's admissible space.
    pub instance: usize,
    /// The instance's index pair (see `geotask_geometry::admissible`).
    pub pair: [u16; 2],
    /// Task-relevance factor `b_j`.
    pub b: f32,
    /// Softmax weight `g_j`.
    pub g: f32,
    /// Geometric error norm `||E_j||` (normalised image units).
    pub error_norm: f64,
    /// Embedding `z_j`.
    pub z: Vec<f32>,
}

/// A frame's instances, best first.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Ranking {
    /// All instances, sorted by `b` descending (ties by instance index).
    pub instances: Vec<RankedInstance>,
    /// How many count as selected (top-p, at most the instance count).
    pub top_p: usize,
}

impl Ranking {
    /// The selected constraints (the first `top_p`).
    pub fn selected(&self) -> &[RankedInstance] {
        &self.instances[..self.top_p.min(self.instances.len())]
    }
}

/// A frame prepared for the network: its admissible space, error norms and tensors.
#[derive(Debug, Clone)]
pub struct PreparedFrame {
    /// The instances.
    pub space: AdmissibleSpace,
    /// `||E_j||` per instance.
    pub norms: Vec<f64>,
    /// The network's input.
    pub tensors: FrameTensors,
    /// `positions[p][j]`: the node row of instance `j`'s node at prior position `p`.
    pub positions: Vec<Vec<usize>>,
}

/// Builds a frame's admissible space, error norms and input tensors for `config` on `device`.
///
/// Preconditions checked: feature settings match, rows fit the encoder, all finite. Only the
/// first `max_keypoints` keypoints and `max_segments` segments are used (the space's caps);
/// the encoder runs once on each used node row.
pub fn prepare(
    config: &TaskFnConfig,
    frame: &FrameInput,
    device: &Device,
) -> Result<PreparedFrame> {
    config.check_features(frame.feature_settings)?;
    let kind = config.constraint;
    let m = frame.points.len();
    let s = frame.segments.len();
    let rows_expected = m + 2 * s;
    if frame.rows.dim != config.input_dim {
        return Err(Error::LengthMismatch {
            what: "node row length",
            expected: config.input_dim,
            actual: frame.rows.dim,
        });
    }
    if frame.rows.values.len() != rows_expected * frame.rows.dim {
        return Err(Error::LengthMismatch {
            what: "node rows (keypoints + 2 x segments) x dim",
            expected: rows_expected * frame.rows.dim,
            actual: frame.rows.values.len(),
        });
    }
    if frame.rows.values.iter().any(|v| !v.is_finite()) {
        return Err(Error::NonFinite { what: "node rows" });
    }
    let space = AdmissibleSpace::build(kind, m, s, &config.admissible()?);
    let mut norms = vec![0.0; space.len()];
    space.error_norms(&frame.points, &frame.segments, &mut norms)?;
    // The rows the encoder sees: the used keypoints, then the used segments' endpoints.
    let (_, m_used) = space.keypoints();
    let (_, s_used) = space.segments();
    let uses_points = kind != ConstraintKind::LineToLine;
    let uses_segments = kind != ConstraintKind::PointToPoint;
    let m_in = if uses_points { m_used } else { 0 };
    let s_in = if uses_segments { s_used } else { 0 };
    let dim = frame.rows.dim;
    let mut values = Vec::with_capacity((m_in + 2 * s_in) * dim);
    values.extend_from_slice(&frame.rows.values[..m_in * dim]);
    let seg0 = m * dim;
    values.extend_from_slice(&frame.rows.values[seg0..seg0 + 2 * s_in * dim]);
    let f = m_in + 2 * s_in;
    if config.encoder == EncoderKind::Deep {
        match config.norm() {
            PatchNorm::Standardise => standardise_patches(&mut values, dim),
            PatchNorm::Absolute => values.iter_mut().for_each(|v| *v = 4.0 * (*v - 0.5)),
        }
    }
    let row_of = |node: geotask_geometry::Node| -> i64 {
        match node {
            geotask_geometry::Node::Keypoint(i) => i as i64,
            geotask_geometry::Node::SegmentEnd(k, e) => (m_in + 2 * k + e) as i64,
        }
    };
    let graph = prior(kind)?;
    let p_count = graph.node_count();
    let mut positions = vec![Vec::with_capacity(space.len()); p_count];
    for j in 0..space.len() {
        let nodes = space.nodes(j).ok_or(Error::LengthMismatch {
            what: "instance nodes",
            expected: space.len(),
            actual: j,
        })?;
        for (p, node) in nodes.into_iter().enumerate() {
            positions[p].push(row_of(node));
        }
    }
    let inputs = if f == 0 {
        // No rows: an empty frame; keep the encoder's shape so the forward stays valid.
        empty_inputs(config, device)
    } else {
        match config.encoder {
            EncoderKind::Deep => {
                let side = config.patch_side;
                NodeTensor::Patches(Tensor::<4>::from_data(
                    TensorData::new(values, [f, config.channels(), side, side]),
                    device,
                ))
            }
            EncoderKind::Orb | EncoderKind::Sift => NodeTensor::Rows(Tensor::<2>::from_data(
                TensorData::new(values, [f, dim]),
                device,
            )),
        }
    };
    let plain: Vec<Vec<usize>> = positions
        .iter()
        .map(|rows| rows.iter().map(|&r| r as usize).collect())
        .collect();
    let positions = positions
        .into_iter()
        .map(|rows| {
            let n = rows.len();
            Tensor::<1, Int>::from_data(TensorData::new(rows, [n]), device)
        })
        .collect();
    let instances = space.len();
    Ok(PreparedFrame {
        space,
        norms,
        tensors: FrameTensors {
            inputs,
            positions,
            edges: graph.edges(),
            instances,
        },
        positions: plain,
    })
}

fn empty_inputs(config: &TaskFnConfig, device: &Device) -> NodeTensor {
    match config.encoder {
        EncoderKind::Deep => NodeTensor::Patches(Tensor::<4>::zeros(
            [1, config.channels(), config.patch_side, config.patch_side],
            device,
        )),
        _ => NodeTensor::Rows(Tensor::<2>::zeros([1, config.input_dim], device)),
    }
}

/// A task function: its config, its network and the device it runs on.
#[derive(Debug, Clone)]
pub struct TaskFunction {
    config: TaskFnConfig,
    model: TaskFnModel,
    device: Device,
    /// The same weights as plain matrices, for the fused inference path.
    fused: FusedWeights,
    /// The fused path's buffers, kept from frame to frame.
    scratch: ScratchCell,
}

/// File names inside a model directory.
pub const CONFIG_FILE: &str = "config.json";
/// The weights (burnpack).
pub const WEIGHTS_FILE: &str = "model.bpk";

impl TaskFunction {
    /// A new network for `config` with weights from `seed` on `device`.
    pub fn new(config: TaskFnConfig, seed: u64, device: Device) -> Result<Self> {
        config.validate()?;
        let model = TaskFnModel::new(&config, seed, &device);
        Self::from_parts(config, model, device)
    }

    /// Wraps a trained network.
    pub fn from_parts(config: TaskFnConfig, model: TaskFnModel, device: Device) -> Result<Self> {
        config.validate()?;
        let fused = FusedWeights::from_model(&model)?;
        Ok(Self {
            config,
            model,
            device,
            fused,
            scratch: ScratchCell::default(),
        })
    }

    /// The config.
    pub fn config(&self) -> &TaskFnConfig {
        &self.config
    }

    /// The network.
    pub fn model(&self) -> &TaskFnModel {
        &self.model
    }

    /// The device.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Runs the network on a prepared frame.
    pub fn forward(&self, frame: &PreparedFrame) -> Result<FrameOutput> {
        self.model
            .forward(&frame.tensors)
            .ok_or(Error::EncoderInput {
                encoder: self.config.encoder.name(),
                given: "node inputs of another encoder",
            })
    }

    /// `b` `[N]` and `z` `[N, hidden]` (row-major) of a prepared frame by the fused CPU
    /// inference path (`crate::fused`): the same network as [`TaskFunction::forward`], with
    /// the per-instance work outside burn.
    pub fn forward_fused(&self, frame: &PreparedFrame) -> Result<(Vec<f32>, Vec<f32>)> {
        self.fused
            .forward(&self.model, &frame.tensors, &frame.positions)
    }

    /// Ranks every instance of a frame (thesis 5.4.3: `b_j`, `g_j = softmax(b)`, `z_j`, `||E_j||`).
    pub fn rank(&self, frame: &FrameInput) -> Result<Ranking> {
        let prepared = prepare(&self.config, frame, &self.device)?;
        self.rank_prepared(&prepared)
    }

    /// Ranks a frame already prepared on this function's device.
    pub fn rank_prepared(&self, prepared: &PreparedFrame) -> Result<Ranking> {
        let n = prepared.space.len();
        if n == 0 {
            return Ok(Ranking {
                instances: Vec::new(),
                top_p: 0,
            });
        }
        let d = self.config.hidden;
        let mut instances = self
            .scratch
            .with(|scratch| -> Result<Vec<RankedInstance>> {
                self.fused.forward_into(
                    &self.model,
                    &prepared.tensors,
                    &prepared.positions,
                    scratch,
                )?;
                let (b, z) = (&scratch.b, &scratch.z);
                let g = softmax_f32(b);
                Ok((0..n)
                    .map(|j| RankedInstance {
                        instance: j,
                        pair: prepared.space.pairs()[j],
                        b: b[j],
                        g: g[j],
                        error_norm: prepared.norms[j],
                        z: z[j * d..(j + 1) * d].to_vec(),
                    })
                    .collect())
            })?;
        instances.sort_by(|x, y| y.b.total_cmp(&x.b).then(x.instance.cmp(&y.instance)));
        Ok(Ranking {
            top_p: self.config.top_p.min(n),
            instances,
        })
    }

    /// Saves `config.json` and `model.bpk` into `dir` (created if missing), each atomically.
    pub fn save(&self, dir: &Path) -> Result<()> {
        save_model(&self.config, &self.model, dir)
    }

    /// Loads a model directory onto `device`.
    pub fn load(dir: &Path, device: DeviceChoice) -> Result<Self> {
        let config = load_config(dir)?;
        let device = device.device();
        let model = load_weights(&config, &dir.join(WEIGHTS_FILE), &device)?;
        Self::from_parts(config, model, device)
    }
}

/// Smallest standard deviation a patch is divided by in [`standardise_patches`] (grey levels
/// in `[0, 1]`): a flat patch stays flat instead of having its sensor noise blown up.
pub const PATCH_MIN_STD: f32 = 0.02;

/// Each `dim`-long patch row to zero mean and unit deviation (at most divided by
/// [`PATCH_MIN_STD`]), as descriptor networks do: the deep encoder then sees contrast, not
/// brightness, so lighting and a human hand vs a robot gripper change its input less, and
/// its inputs are O(1) rather than grey levels clustered near their mean. A colour patch is
/// standardised over its three planes together, so the planes' differences (its hue) stay.
fn standardise_patches(values: &mut [f32], dim: usize) {
    for row in values.chunks_exact_mut(dim.max(1)) {
        let n = row.len() as f32;
        let mean = row.iter().sum::<f32>() / n;
        let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
        let scale = 1.0 / var.sqrt().max(PATCH_MIN_STD);
        for v in row.iter_mut() {
            *v = (*v - mean) * scale;
        }
    }
}

/// `softmax(b)` in double precision accumulation (max-shifted).
fn softmax_f32(b: &[f32]) -> Vec<f32> {
    let max = b.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f64> = b.iter().map(|&v| f64::from(v - max).exp()).collect();
    let sum: f64 = e.iter().sum();
    e.iter().map(|&v| (v / sum) as f32).collect()
}

/// A library's error (burn's recorder) as the `io::Error` of [`Error::Io`].
fn io_other(e: impl std::fmt::Display) -> std::io::Error {
    std::io::Error::other(e.to_string())
}

fn io_err(path: &Path, e: impl Into<std::io::Error>) -> Error {
    Error::Io {
        path: path.display().to_string(),
        source: e.into(),
    }
}

/// Writes `bytes` to `path` atomically (`geotask_atomic`: temporary file, fsync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    geotask_atomic::write(path, bytes).map_err(|e| io_err(path, e))
}

/// Saves a config and weights into `dir` atomically.
pub fn save_model(config: &TaskFnConfig, model: &TaskFnModel, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let json = serde_json::to_vec_pretty(config).map_err(|e| io_err(&dir.join(CONFIG_FILE), e))?;
    write_atomic(&dir.join(CONFIG_FILE), &json)?;
    save_weights(model, &dir.join(WEIGHTS_FILE))
}

/// Saves a network's weights (burnpack) atomically.
pub fn save_weights(model: &TaskFnModel, path: &Path) -> Result<()> {
    save_module(model, path)
}

/// Saves any of the crate's networks (the graph model, the pixel model) as burnpack,
/// atomically.
pub(crate) fn save_module<M: Module>(model: &M, path: &Path) -> Result<()> {
    geotask_atomic::write_via_path(path, |tmp| {
        model
            .clone()
            .into_record()
            .save(tmp)
            .map_err(|e| std::io::Error::other(e.to_string()))
    })
    .map_err(|e| io_err(path, e))
}

/// Reads and validates `dir/config.json`.
pub fn load_config(dir: &Path) -> Result<TaskFnConfig> {
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| io_err(&path, e))?;
    let config: TaskFnConfig = serde_json::from_str(&text).map_err(|e| io_err(&path, e))?;
    config.validate()?;
    Ok(config)
}

/// Loads weights saved by [`save_weights`] into a network shaped by `config`.
pub fn load_weights(config: &TaskFnConfig, path: &Path, device: &Device) -> Result<TaskFnModel> {
    let record = ModuleRecord::load(path).map_err(|e| io_err(path, io_other(e)))?;
    TaskFnModel::new(config, 0, device)
        .try_load_record(record)
        .map_err(|e| io_err(path, io_other(e)))
}

/// A float tensor's values, refusing non-finite ones.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    let v: Vec<f32> = t
        .into_data()
        .try_into_vec::<f32>()
        .map_err(|_| Error::NonFinite {
            what: "tensor readback",
        })?;
    if v.iter().any(|x| !x.is_finite()) {
        return Err(Error::NonFinite {
            what: "network output",
        });
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn pt(x: f64, y: f64) -> Point {
        Point::new(x, y).unwrap()
    }

    fn rows(n: usize, dim: usize, seed: u64) -> Vec<Vec<f32>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| (0..dim).map(|_| rng.random::<f32>()).collect())
            .collect()
    }

    fn function(kind: ConstraintKind, encoder: EncoderKind, dim: usize) -> TaskFunction {
        let config = TaskFnConfig::new(kind, encoder, dim, 9)
            .with_hidden(12)
            .with_layers(3);
        TaskFunction::new(config, 3, DeviceChoice::Ndarray.device()).unwrap()
    }

    fn z_of(f: &TaskFunction, frame: &FrameInput, pair: [u16; 2]) -> Vec<f32> {
        let r = f.rank(frame).unwrap();
        r.instances.into_iter().find(|i| i.pair == pair).unwrap().z
    }

    fn close(a: &[f32], b: &[f32]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-4)
    }

    #[test]
    fn the_same_seed_saves_the_same_bytes() {
        // Parameter ids are numbered, not drawn: two networks of one config and seed write
        // identical weights files, which load back with the same ids.
        let dir = tempfile::tempdir().unwrap();
        for encoder in [EncoderKind::Deep, EncoderKind::Orb] {
            let dim = if encoder == EncoderKind::Deep {
                400
            } else {
                256
            };
            let (a, b) = (dir.path().join("a"), dir.path().join("b"));
            function(ConstraintKind::LineToLine, encoder, dim)
                .save(&a)
                .unwrap();
            function(ConstraintKind::LineToLine, encoder, dim)
                .save(&b)
                .unwrap();
            let bytes = std::fs::read(a.join(WEIGHTS_FILE)).unwrap();
            assert_eq!(bytes, std::fs::read(b.join(WEIGHTS_FILE)).unwrap());
            let loaded = TaskFunction::load(&a, DeviceChoice::Ndarray).unwrap();
            loaded.save(&b).unwrap();
            assert_eq!(bytes, std::fs::read(b.join(WEIGHTS_FILE)).unwrap());
        }
    }

    #[test]
    fn gathered_convolutions_equal_burns_conv2d() {
        for device in DeviceChoice::ALL {
            let config = TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Deep, 400, 9)
                .with_hidden(16);
            let model = TaskFnModel::new(&config, 2, &device.device());
            let values = rows(5, 400, 8).concat();
            let patches =
                Tensor::<4>::from_data(TensorData::new(values, [5, 1, 20, 20]), &device.device());
            let deep = model.deep_encoder().unwrap();
            let a = to_vec(deep.forward(patches.clone())).unwrap();
            let b = to_vec(deep.forward_conv2d(patches)).unwrap();
            assert_eq!(a.len(), 5 * 16);
            assert!(close(&a, &b), "{device:?}");
            // Colour: three planes per patch.
            let config =
                TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Deep, 1200, 9)
                    .with_hidden(16)
                    .with_patch_channels(Some(3));
            let model = TaskFnModel::new(&config, 2, &device.device());
            let values = rows(5, 1200, 8).concat();
            let patches =
                Tensor::<4>::from_data(TensorData::new(values, [5, 3, 20, 20]), &device.device());
            let deep = model.deep_encoder().unwrap();
            let a = to_vec(deep.forward(patches.clone())).unwrap();
            let b = to_vec(deep.forward_conv2d(patches)).unwrap();
            assert!(close(&a, &b), "{device:?} colour");
        }
    }

    #[test]
    fn fused_inference_agrees_with_the_burn_forward() {
        // PP (deep, 2 layers), PL and LL (sift): b and z of every instance, both backends.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut point = || pt(rng.random_range(-0.9..0.9), rng.random_range(-0.9..0.9));
        let points: Vec<Point> = (0..7).map(|_| point()).collect();
        let segments: Vec<Segment> = (0..4).map(|_| [point(), point()]).collect();
        for (kind, encoder, dim) in [
            (ConstraintKind::PointToPoint, EncoderKind::Deep, 400),
            (ConstraintKind::PointToPoint, EncoderKind::Deep, 1200),
            (ConstraintKind::PointToLine, EncoderKind::Sift, 6),
            (ConstraintKind::LineToLine, EncoderKind::Sift, 6),
        ] {
            for device in DeviceChoice::ALL {
                let config = TaskFnConfig::new(kind, encoder, dim, 9)
                    .with_hidden(16)
                    .with_layers(3)
                    .with_patch_channels(Some(if dim == 1200 { 3 } else { 1 }));
                let f = TaskFunction::new(config.clone(), 5, device.device()).unwrap();
                let frame = FrameInput {
                    feature_settings: 9,
                    points: points.clone(),
                    segments: segments.clone(),
                    rows: NodeRows {
                        dim,
                        values: rows(7 + 8, dim, 4).concat(),
                    },
                };
                let prepared = prepare(&config, &frame, f.device()).unwrap();
                assert!(prepared.space.len() >= 6);
                let out = f.forward(&prepared).unwrap();
                let (b, z) = f.forward_fused(&prepared).unwrap();
                let (b_ref, z_ref) = (to_vec(out.b).unwrap(), to_vec(out.z).unwrap());
                assert_eq!((b.len(), z.len()), (b_ref.len(), z_ref.len()));
                assert!(close(&b, &b_ref), "{kind:?} {device:?} b");
                assert!(close(&z, &z_ref), "{kind:?} {device:?} z");
            }
        }
    }

    #[test]
    fn fused_inference_agrees_over_several_blocks_and_calls() {
        // 30 keypoints: 435 PP instances, more than one block of the fused path (256 PP
        // instances) and a partial last one; the second call reuses the first one's buffers.
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let points: Vec<Point> = (0..30)
            .map(|_| pt(rng.random_range(-0.9..0.9), rng.random_range(-0.9..0.9)))
            .collect();
        for device in DeviceChoice::ALL {
            let config = TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Sift, 6, 9)
                .with_hidden(8)
                .with_layers(2);
            let f = TaskFunction::new(config.clone(), 6, device.device()).unwrap();
            for seed in [1, 2] {
                let frame = FrameInput {
                    feature_settings: 9,
                    points: points.clone(),
                    segments: vec![],
                    rows: NodeRows {
                        dim: 6,
                        values: rows(30, 6, seed).concat(),
                    },
                };
                let prepared = prepare(&config, &frame, f.device()).unwrap();
                assert_eq!(prepared.space.len(), 435);
                let out = f.forward(&prepared).unwrap();
                let (b_ref, z_ref) = (to_vec(out.b).unwrap(), to_vec(out.z).unwrap());
                let ranking = f.rank_prepared(&prepared).unwrap();
                for i in &ranking.instances {
                    let j = i.instance;
                    assert!((i.b - b_ref[j]).abs() < 1e-4, "{device:?} b");
                    assert!(close(&i.z, &z_ref[j * 8..(j + 1) * 8]), "{device:?} z");
                }
            }
        }
    }

    #[test]
    fn pp_embedding_is_invariant_to_swapping_the_points() {
        let f = function(ConstraintKind::PointToPoint, EncoderKind::Sift, 6);
        let r = rows(3, 6, 1);
        let mk = |order: [usize; 3]| FrameInput {
            feature_settings: 9,
            points: order.iter().map(|&i| pt(0.1 * i as f64, 0.2)).collect(),
            segments: vec![],
            rows: NodeRows {
                dim: 6,
                values: order.iter().flat_map(|&i| r[i].clone()).collect(),
            },
        };
        let z = z_of(&f, &mk([0, 1, 2]), [0, 1]);
        let z_swapped = z_of(&f, &mk([1, 0, 2]), [0, 1]);
        assert!(close(&z, &z_swapped));
        // A different pair is a different embedding.
        let other = z_of(&f, &mk([0, 1, 2]), [0, 2]);
        assert!(!close(&z, &other));
    }

    #[test]
    fn ll_embedding_respects_the_prior_symmetries_and_not_regrouping() {
        let f = function(ConstraintKind::LineToLine, EncoderKind::Sift, 5);
        let r = rows(4, 5, 2); // endpoints x1, x2 (line A) and x3, x4 (line B)
        let p = [pt(0.0, 0.0), pt(0.5, 0.1), pt(0.0, 0.5), pt(0.6, 0.4)];
        let mk = |ends: [[usize; 2]; 2]| FrameInput {
            feature_settings: 9,
            points: vec![],
            segments: ends.iter().map(|e| [p[e[0]], p[e[1]]]).collect(),
            rows: NodeRows {
                dim: 5,
                values: ends.iter().flatten().flat_map(|&i| r[i].clone()).collect(),
            },
        };
        let z = z_of(&f, &mk([[0, 1], [2, 3]]), [0, 1]);
        // Swapping the points inside a line, and swapping the two lines.
        assert!(close(&z, &z_of(&f, &mk([[1, 0], [2, 3]]), [0, 1])));
        assert!(close(&z, &z_of(&f, &mk([[0, 1], [3, 2]]), [0, 1])));
        assert!(close(&z, &z_of(&f, &mk([[2, 3], [0, 1]]), [0, 1])));
        assert!(close(&z, &z_of(&f, &mk([[3, 2], [1, 0]]), [0, 1])));
        // A regrouping [x1, x4], [x3, x2] is a different constraint.
        assert!(!close(&z, &z_of(&f, &mk([[0, 3], [2, 1]]), [0, 1])));
    }

    #[test]
    fn pl_embedding_is_invariant_to_swapping_the_line_ends() {
        let f = function(ConstraintKind::PointToLine, EncoderKind::Sift, 4);
        let r = rows(3, 4, 3);
        let mk = |ends: [usize; 2]| FrameInput {
            feature_settings: 9,
            points: vec![pt(0.3, 0.3)],
            segments: vec![[pt(0.0, 0.0), pt(0.5, 0.0)]],
            rows: NodeRows {
                dim: 4,
                values: [0, ends[0], ends[1]]
                    .iter()
                    .flat_map(|&i| r[i].clone())
                    .collect(),
            },
        };
        let z = z_of(&f, &mk([1, 2]), [0, 0]);
        assert!(close(&z, &z_of(&f, &mk([2, 1]), [0, 0])));
    }

    #[test]
    fn deep_encoder_ranks_and_round_trips_through_files() {
        let f = function(ConstraintKind::PointToPoint, EncoderKind::Deep, 400);
        let patches = rows(5, 400, 4);
        let frame = FrameInput {
            feature_settings: 9,
            points: (0..5)
                .map(|i| pt(0.1 * i as f64, -0.1 * i as f64))
                .collect(),
            segments: vec![],
            rows: NodeRows {
                dim: 400,
                values: patches.concat(),
            },
        };
        let a = f.rank(&frame).unwrap();
        assert_eq!(a.instances.len(), 10);
        assert_eq!(a.selected().len(), 1);
        assert!(a.instances.windows(2).all(|w| w[0].b >= w[1].b));
        let dir = std::env::temp_dir().join(format!("geotask-taskfn-{}", std::process::id()));
        f.save(&dir).unwrap();
        for device in DeviceChoice::ALL {
            let g = TaskFunction::load(&dir, device).unwrap();
            let b = g.rank(&frame).unwrap();
            for (x, y) in a.instances.iter().zip(&b.instances) {
                assert_eq!(x.instance, y.instance);
                assert!((x.b - y.b).abs() < 1e-4, "{device:?}");
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn dihedral_augmentation_turns_and_mirrors_the_patches() {
        let side = 20;
        let config = TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Deep, 400, 9)
            .with_patch_side(side);
        // Patch 0: one bright sample at (row 0, column 1); patch 1: random.
        let mut values = vec![0.0f32; 400];
        values[1] = 1.0;
        values.extend(rows(1, 400, 8).concat());
        let frame = FrameInput {
            feature_settings: 9,
            points: vec![pt(0.0, 0.0), pt(0.5, 0.5)],
            segments: vec![],
            rows: NodeRows { dim: 400, values },
        };
        let device = DeviceChoice::Ndarray.device();
        let prepared = prepare(&config, &frame, &device).unwrap();
        let data = |t: &FrameTensors| -> Vec<f32> {
            match &t.inputs {
                NodeTensor::Patches(p) => p.clone().into_data().try_to_vec::<f32>().unwrap(),
                NodeTensor::Rows(_) => panic!("deep frames carry patches"),
            }
        };
        let id = data(&prepared.tensors);
        let brightest = |v: &[f32]| {
            (0..400)
                .max_by(|&a, &b| v[a].total_cmp(&v[b]))
                .map(|i| (i / side, i % side))
                .unwrap()
        };
        // A quarter turn is clockwise: (r, c) -> (c, side - 1 - r).
        let quarter = prepared.tensors.dihedral(1);
        assert_eq!(brightest(&data(&quarter)), (1, side - 1));
        // The mirror flips the columns.
        assert_eq!(
            brightest(&data(&prepared.tensors.dihedral(4))),
            (0, side - 2)
        );
        // Four quarter turns and two mirrors are the identity; 0 is the identity.
        let mut t = prepared.tensors.clone();
        for _ in 0..4 {
            t = t.dihedral(1);
        }
        assert_eq!(data(&t), id);
        assert_eq!(data(&prepared.tensors.dihedral(4).dihedral(4)), id);
        assert_eq!(data(&prepared.tensors.dihedral(0)), id);
        // The eight elements give eight different images of a generic patch.
        let mut images: Vec<Vec<f32>> = (0..8)
            .map(|k| data(&prepared.tensors.dihedral(k))[400..].to_vec())
            .collect();
        images.sort_by(|a, b| a.partial_cmp(b).unwrap());
        images.dedup();
        assert_eq!(images.len(), 8);
        // Descriptor rows are left alone.
        let f = function(ConstraintKind::PointToPoint, EncoderKind::Sift, 16);
        let rows_frame = FrameInput {
            feature_settings: 9,
            points: vec![pt(0.0, 0.0), pt(0.5, 0.5)],
            segments: vec![],
            rows: NodeRows {
                dim: 16,
                values: rows(2, 16, 3).concat(),
            },
        };
        let p = prepare(f.config(), &rows_frame, &device).unwrap();
        match (&p.tensors.inputs, &p.tensors.dihedral(3).inputs) {
            (NodeTensor::Rows(a), NodeTensor::Rows(b)) => assert_eq!(
                a.clone().into_data().try_to_vec::<f32>().unwrap(),
                b.clone().into_data().try_to_vec::<f32>().unwrap()
            ),
            _ => panic!("descriptor frames carry rows"),
        }
    }

    #[test]
    fn refuses_bad_input_with_typed_errors() {
        let f = function(ConstraintKind::PointToPoint, EncoderKind::Sift, 3);
        let good = FrameInput {
            feature_settings: 9,
            points: vec![pt(0.0, 0.0), pt(0.1, 0.1)],
            segments: vec![],
            rows: NodeRows {
                dim: 3,
                values: vec![0.5; 6],
            },
        };
        assert!(f.rank(&good).is_ok());
        let other = FrameInput {
            feature_settings: 10,
            ..good.clone()
        };
        assert!(matches!(f.rank(&other), Err(Error::FeatureSettings { .. })));
        let mut short = good.clone();
        short.rows.values.pop();
        assert!(matches!(f.rank(&short), Err(Error::LengthMismatch { .. })));
        let mut nan = good;
        nan.rows.values[0] = f32::NAN;
        assert!(matches!(f.rank(&nan), Err(Error::NonFinite { .. })));
        assert!(
            TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Deep, 10, 0)
                .validate()
                .is_err()
        );
    }

    #[test]
    fn thesis_sizes_work() {
        let config = TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Deep, 400, 0)
            .with_hidden(512)
            .with_layers(5);
        let f = TaskFunction::new(config, 1, DeviceChoice::Flex.device()).unwrap();
        let frame = FrameInput {
            feature_settings: 0,
            points: (0..4).map(|i| pt(0.1 * i as f64, 0.0)).collect(),
            segments: vec![],
            rows: NodeRows {
                dim: 400,
                values: rows(4, 400, 5).concat(),
            },
        };
        let r = f.rank(&frame).unwrap();
        assert_eq!(r.instances.len(), 6);
        assert_eq!(r.instances[0].z.len(), 512);
    }
}
