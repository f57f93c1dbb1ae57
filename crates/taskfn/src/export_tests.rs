//! The exported files read back as another implementation would read them: a plain forward
//! pass over the tensors in PyTorch's layout reproduces the fused path's `b` and ranking.

use super::*;
use crate::config::EncoderKind;
use crate::{DeviceChoice, NodeRows, TaskFnConfig};
use geotask_geometry::{ConstraintKind, Point, Segment};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use safetensors::SafeTensors;

fn floats(st: &SafeTensors<'_>, name: &str) -> (Vec<usize>, Vec<f32>) {
    let t = st.tensor(name).unwrap();
    assert_eq!(t.dtype(), Dtype::F32, "{name}");
    let v = t
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    (t.shape().to_vec(), v)
}

fn ints(st: &SafeTensors<'_>, name: &str) -> (Vec<usize>, Vec<usize>) {
    let t = st.tensor(name).unwrap();
    assert_eq!(t.dtype(), Dtype::I64, "{name}");
    let v = t
        .data()
        .chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()) as usize)
        .collect();
    (t.shape().to_vec(), v)
}

/// `y = W x + b` with PyTorch's `[out, in]` weight.
fn linear(st: &SafeTensors<'_>, name: &str, x: &[f32]) -> Vec<f32> {
    let (shape, w) = floats(st, &format!("{name}.weight"));
    let (d_out, d_in) = (shape[0], shape[1]);
    assert_eq!(x.len(), d_in, "{name}");
    let bias = st
        .tensor(&format!("{name}.bias"))
        .is_ok()
        .then(|| floats(st, &format!("{name}.bias")).1);
    (0..d_out)
        .map(|o| {
            let dot: f32 = (0..d_in).map(|i| w[o * d_in + i] * x[i]).sum();
            dot + bias.as_ref().map_or(0.0, |b| b[o])
        })
        .collect()
}

fn leaky(v: f32) -> f32 {
    if v >= 0.0 { v } else { v * LEAK as f32 }
}

fn sigmoid(v: f32) -> f32 {
    1.0 / (1.0 + (-v).exp())
}

/// `Conv2d(3, stride 2, padding 1)` then leaky ReLU, channel-major `[C, h, w]`.
fn conv(
    st: &SafeTensors<'_>,
    name: &str,
    x: &[f32],
    h: usize,
    w: usize,
) -> (Vec<f32>, usize, usize) {
    let (shape, k) = floats(st, &format!("{name}.weight"));
    let (_, bias) = floats(st, &format!("{name}.bias"));
    let (c_out, c_in) = (shape[0], shape[1]);
    let (ho, wo) = ((h - 1) / 2 + 1, (w - 1) / 2 + 1);
    let mut y = vec![0.0; c_out * ho * wo];
    for co in 0..c_out {
        for oy in 0..ho {
            for ox in 0..wo {
                let mut acc = bias[co];
                for ci in 0..c_in {
                    for ky in 0..3 {
                        for kx in 0..3 {
                            let (iy, ix) = ((2 * oy + ky) as isize - 1, (2 * ox + kx) as isize - 1);
                            if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                                acc += k[((co * c_in + ci) * 3 + ky) * 3 + kx]
                                    * x[(ci * h + iy as usize) * w + ix as usize];
                            }
                        }
                    }
                }
                y[(co * ho + oy) * wo + ox] = leaky(acc);
            }
        }
    }
    (y, ho, wo)
}

/// The whole network from the two files, as a PyTorch port computes it: `b` per instance.
fn reference_b(weights: &[u8], example: &[u8]) -> Vec<f32> {
    let st = SafeTensors::deserialize(weights).unwrap();
    let ex = SafeTensors::deserialize(example).unwrap();
    let (_, meta) = SafeTensors::read_metadata(weights).unwrap();
    let meta = meta.metadata().clone().unwrap();
    let layers: usize = meta["layers"].parse().unwrap();
    let bound: f32 = meta["logit_bound"].parse().unwrap();
    let (in_shape, inputs) = floats(&ex, "inputs");
    let codes: Vec<Vec<f32>> = if in_shape.len() == 4 {
        let (side_h, side_w) = (in_shape[2], in_shape[3]);
        inputs
            .chunks_exact(side_h * side_w)
            .map(|patch| {
                let (mut x, mut h, mut w) = (patch.to_vec(), side_h, side_w);
                for i in 1..=3 {
                    (x, h, w) = conv(&st, &format!("encoder.conv{i}"), &x, h, w);
                }
                let c = x.len() / (h * w);
                let pooled: Vec<f32> = (0..c)
                    .map(|ch| x[ch * h * w..(ch + 1) * h * w].iter().sum::<f32>() / (h * w) as f32)
                    .collect();
                linear(&st, "encoder.proj", &pooled)
            })
            .collect()
    } else {
        inputs
            .chunks_exact(in_shape[1])
            .map(|row| linear(&st, "descriptor", row))
            .collect()
    };
    let (pos_shape, positions) = ints(&ex, "positions");
    let (p_count, n) = (pos_shape[0], pos_shape[1]);
    let (_, edges) = ints(&ex, "edges");
    let d = codes[0].len();
    let mut h: Vec<Vec<Vec<f32>>> = (0..p_count)
        .map(|p| {
            (0..n)
                .map(|j| codes[positions[p * n + j]].clone())
                .collect()
        })
        .collect();
    for _ in 0..layers {
        let mut next = h.clone();
        for p in 0..p_count {
            let neighbours: Vec<usize> = edges
                .chunks_exact(2)
                .filter_map(|e| (e[0] == p).then_some(e[1]).or((e[1] == p).then_some(e[0])))
                .collect();
            for j in 0..n {
                let dst = linear(&st, "msg_dst", &h[p][j]);
                let mut m = vec![0.0; d];
                for &q in &neighbours {
                    let src = linear(&st, "msg_src", &h[q][j]);
                    for k in 0..d {
                        m[k] += (src[k] + dst[k]).max(0.0);
                    }
                }
                let gi = linear(&st, "gru_ih", &m);
                let gh = linear(&st, "gru_hh", &h[p][j]);
                next[p][j] = (0..d)
                    .map(|k| {
                        let r = sigmoid(gi[k] + gh[k]);
                        let z = sigmoid(gi[d + k] + gh[d + k]);
                        let nn = (gi[2 * d + k] + r * gh[2 * d + k]).tanh();
                        (1.0 - z) * nn + z * h[p][j][k]
                    })
                    .collect();
            }
        }
        h = next;
    }
    let raw: Vec<f32> = (0..n)
        .map(|j| {
            let z: Vec<f32> = (0..d)
                .map(|k| (0..p_count).map(|p| h[p][j][k]).sum())
                .collect();
            let hidden: Vec<f32> = linear(&st, "sel_hidden", &z)
                .into_iter()
                .map(leaky)
                .collect();
            linear(&st, "sel_out", &hidden)[0]
        })
        .collect();
    let mean = raw.iter().sum::<f32>() / n as f32;
    raw.iter()
        .map(|r| {
            if bound > 0.0 {
                ((r - mean) / bound).tanh() * bound
            } else {
                *r
            }
        })
        .collect()
}

/// `gru.weight_ih` etc. under the names `linear` looks up.
fn gru_alias(weights: &[u8]) -> Vec<u8> {
    let st = SafeTensors::deserialize(weights).unwrap();
    let (_, meta) = SafeTensors::read_metadata(weights).unwrap();
    let mut named: Vec<(String, TensorView<'_>)> = Vec::new();
    for (name, view) in st.tensors() {
        let alias = name
            .replace("gru.weight_ih", "gru_ih.weight")
            .replace("gru.bias_ih", "gru_ih.bias")
            .replace("gru.weight_hh", "gru_hh.weight")
            .replace("gru.bias_hh", "gru_hh.bias");
        named.push((alias, view));
    }
    safetensors::serialize(named, meta.metadata().clone()).unwrap()
}

fn frame(kind: ConstraintKind, dim: usize, seed: u64) -> FrameInput {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pt = || Point::new(rng.random_range(-0.8..0.8), rng.random_range(-0.6..0.6)).unwrap();
    let points: Vec<Point> = (0..7).map(|_| pt()).collect();
    let segments: Vec<Segment> = if kind == ConstraintKind::PointToPoint {
        Vec::new()
    } else {
        (0..4).map(|_| [pt(), pt()]).collect()
    };
    let rows = points.len() + 2 * segments.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 1);
    FrameInput {
        feature_settings: 5,
        points,
        segments,
        rows: NodeRows {
            dim,
            values: (0..rows * dim).map(|_| rng.random::<f32>()).collect(),
        },
    }
}

fn check(kind: ConstraintKind, encoder: EncoderKind, dim: usize) {
    let mut config = TaskFnConfig::new(kind, encoder, dim, 5)
        .with_hidden(6)
        .with_layers(2);
    if encoder == EncoderKind::Deep {
        config = config.with_patch_side(8).with_cnn_channels([3, 4, 5]);
    }
    let function = TaskFunction::new(config, 11, DeviceChoice::Ndarray.device()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (w, e) = (
        dir.path().join("model.safetensors"),
        dir.path().join("example.safetensors"),
    );
    write_safetensors(&function, &w).unwrap();
    let input = frame(kind, dim, 3);
    write_example(&function, &input, &e).unwrap();
    let (weights, example) = (std::fs::read(&w).unwrap(), std::fs::read(&e).unwrap());
    let ours = floats(&SafeTensors::deserialize(&example).unwrap(), "b").1;
    let theirs = reference_b(&gru_alias(&weights), &example);
    assert_eq!(ours.len(), theirs.len());
    for (a, b) in ours.iter().zip(&theirs) {
        assert!((a - b).abs() < 1e-5, "{kind:?} {encoder:?}: {a} vs {b}");
    }
    let order = ints(&SafeTensors::deserialize(&example).unwrap(), "order").1;
    let ranking = function.rank(&input).unwrap();
    let expected: Vec<usize> = ranking.instances.iter().map(|i| i.instance).collect();
    assert_eq!(order, expected);
    // The config travels in the metadata and reads back as the model's.
    let (_, meta) = SafeTensors::read_metadata(&weights).unwrap();
    let config: TaskFnConfig =
        serde_json::from_str(&meta.metadata().clone().unwrap()["config"]).unwrap();
    assert_eq!(&config, function.config());
}

#[test]
fn exported_deep_pp_network_is_reproduced_from_pytorch_layout() {
    check(ConstraintKind::PointToPoint, EncoderKind::Deep, 64);
}

#[test]
fn exported_descriptor_ll_network_is_reproduced_from_pytorch_layout() {
    check(ConstraintKind::LineToLine, EncoderKind::Sift, 9);
}

#[test]
fn exported_pl_network_is_reproduced_from_pytorch_layout() {
    check(ConstraintKind::PointToLine, EncoderKind::Orb, 16);
}

#[test]
fn the_same_model_exports_the_same_bytes() {
    let config = TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Sift, 4, 5);
    let function = TaskFunction::new(config, 1, DeviceChoice::Ndarray.device()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let files: Vec<Vec<u8>> = (0..4)
        .map(|i| {
            let path = dir.path().join(format!("m{i}.safetensors"));
            write_safetensors(&function, &path).unwrap();
            std::fs::read(&path).unwrap()
        })
        .collect();
    assert!(
        files.windows(2).all(|w| w[0] == w[1]),
        "export bytes differ"
    );
    // Still a valid file whose metadata reads back.
    let (_, meta) = SafeTensors::read_metadata(&files[0]).unwrap();
    assert!(meta.metadata().clone().unwrap().contains_key("config"));
}

#[test]
fn an_example_without_instances_is_refused() {
    let config = TaskFnConfig::new(ConstraintKind::PointToPoint, EncoderKind::Sift, 4, 5);
    let function = TaskFunction::new(config, 1, DeviceChoice::Ndarray.device()).unwrap();
    let mut input = frame(ConstraintKind::PointToPoint, 4, 1);
    input.points.truncate(1);
    input.rows.values.truncate(4);
    let dir = tempfile::tempdir().unwrap();
    let err = write_example(&function, &input, &dir.path().join("e.safetensors")).unwrap_err();
    assert!(err.to_string().contains("instances"), "{err}");
}
