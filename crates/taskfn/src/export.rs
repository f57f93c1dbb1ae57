//! A task function's weights as safetensors in PyTorch's layout (docs/LEARNING.md "Exported
//! weights"), and an example frame to check another implementation against this one.
//!
//! Tensor names and shapes (`h` = hidden, `C1..C3` = `cnn_channels`, `D` = `input_dim`),
//! each `F32`, little-endian, in the layout of the PyTorch module of the same name:
//!
//! | name | shape | PyTorch module |
//! |---|---|---|
//! | `encoder.conv{1,2,3}.weight` / `.bias` | `[C_out, C_in, 3, 3]` / `[C_out]` | `nn.Conv2d(C_in, C_out, 3, stride=2, padding=1)` (deep) |
//! | `encoder.proj.weight` / `.bias` | `[h, C3]` / `[h]` | `nn.Linear(C3, h)` (deep) |
//! | `descriptor.weight` / `.bias` | `[h, D]` / `[h]` | `nn.Linear(D, h)` (ORB, SIFT) |
//! | `msg_src.weight` | `[h, h]` | `nn.Linear(h, h, bias=False)` |
//! | `msg_dst.weight` / `.bias` | `[h, h]` / `[h]` | `nn.Linear(h, h)` |
//! | `gru.weight_ih`, `gru.weight_hh` / `gru.bias_ih`, `gru.bias_hh` | `[3h, h]` / `[3h]` | `nn.GRUCell(h, h)` (gates r, z, n as PyTorch) |
//! | `sel_hidden.weight` / `.bias` | `[h, h]` / `[h]` | `nn.Linear(h, h)` |
//! | `sel_out.weight` / `.bias` | `[1, h]` / `[1]` | `nn.Linear(h, 1)` |
//!
//! burn keeps a `Linear`'s weight as `[in, out]`; PyTorch as `[out, in]`: the export
//! transposes. The file's metadata holds the model's `config.json` (key `config`) and the two
//! constants the forward pass needs beside it (`leaky_relu_slope`, `logit_bound`).
//!
//! The example file holds one frame as the network sees it: `inputs` (`[F, 1, P, P]` patches
//! or `[F, D]` rows, one per feature node), `positions` (`I64 [P_count, N]`: the node row of
//! each instance's node at each prior position), `edges` (`I64 [E, 2]`, undirected, over
//! positions), and this crate's output by its fused inference path: `b` (`[N]`, instance
//! order) and `order` (`I64 [N]`, the ranking, best first).

use std::collections::HashMap;
use std::path::Path;

use burn::nn::Linear;
use burn::nn::conv::Conv2d;
use safetensors::tensor::{Dtype, TensorView};

use crate::error::{Error, Result};
use crate::function::{FrameInput, TaskFunction, prepare, to_vec};
use crate::model::{LEAK, NodeTensor};

/// One named tensor of an export: shape and little-endian bytes.
struct Named {
    name: String,
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

fn f32_tensor(name: impl Into<String>, shape: Vec<usize>, values: &[f32]) -> Named {
    Named {
        name: name.into(),
        dtype: Dtype::F32,
        shape,
        bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

fn i64_tensor(name: impl Into<String>, shape: Vec<usize>, values: &[usize]) -> Named {
    Named {
        name: name.into(),
        dtype: Dtype::I64,
        shape,
        bytes: values
            .iter()
            .flat_map(|&v| (v as i64).to_le_bytes())
            .collect(),
    }
}

/// A burn `Linear` (`[in, out]`) as PyTorch's `weight` `[out, in]` and `bias`.
fn push_linear(out: &mut Vec<Named>, name: &str, layer: &Linear) -> Result<()> {
    push_linear_as(
        out,
        &format!("{name}.weight"),
        &format!("{name}.bias"),
        layer,
    )
}

/// [`push_linear`] under explicit tensor names (`nn.GRUCell`'s `weight_ih`, `bias_ih`, ...).
fn push_linear_as(
    out: &mut Vec<Named>,
    weight_name: &str,
    bias_name: &str,
    layer: &Linear,
) -> Result<()> {
    let weight = layer.weight.val();
    let [d_in, d_out] = weight.dims();
    let values = to_vec(weight.transpose())?;
    out.push(f32_tensor(weight_name, vec![d_out, d_in], &values));
    if let Some(bias) = &layer.bias {
        out.push(f32_tensor(bias_name, vec![d_out], &to_vec(bias.val())?));
    }
    Ok(())
}

/// A burn `Conv2d` (`[C_out, C_in, kh, kw]`, PyTorch's layout already).
fn push_conv(out: &mut Vec<Named>, name: &str, conv: &Conv2d) -> Result<()> {
    let weight = conv.weight.val();
    let shape = weight.dims().to_vec();
    out.push(f32_tensor(
        format!("{name}.weight"),
        shape,
        &to_vec(weight)?,
    ));
    if let Some(bias) = &conv.bias {
        let b = to_vec(bias.val())?;
        out.push(f32_tensor(format!("{name}.bias"), vec![b.len()], &b));
    }
    Ok(())
}

fn serialize(tensors: &[Named], metadata: HashMap<String, String>, path: &Path) -> Result<()> {
    let io = |e: safetensors::SafeTensorError| Error::Io {
        path: path.display().to_string(),
        source: std::io::Error::other(e.to_string()),
    };
    let views = tensors
        .iter()
        .map(|t| {
            TensorView::new(t.dtype, t.shape.clone(), &t.bytes).map(|view| (t.name.clone(), view))
        })
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(io)?;
    let bytes = safetensors::serialize(views, Some(metadata)).map_err(io)?;
    crate::function::write_atomic(path, &sorted_header(bytes, path)?)
}

/// The file with its JSON header's keys in sorted order: the safetensors crate writes the
/// metadata `HashMap` in its (per-process random) iteration order, so two exports of one
/// model differed in their header bytes. The same keys and values re-serialised compactly have
/// the same length, so the padded header keeps its size and the data offsets stay valid.
fn sorted_header(mut bytes: Vec<u8>, path: &Path) -> Result<Vec<u8>> {
    let bad = |what: &str| Error::Io {
        path: path.display().to_string(),
        source: std::io::Error::other(format!("safetensors header: {what}")),
    };
    let len_bytes: [u8; 8] = bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .ok_or_else(|| bad("too short"))?;
    let len = usize::try_from(u64::from_le_bytes(len_bytes)).map_err(|_| bad("length"))?;
    let header = bytes.get(8..8 + len).ok_or_else(|| bad("truncated"))?;
    // serde_json's map is ordered by key (no `preserve_order` in this build).
    let value: serde_json::Value =
        serde_json::from_slice(header).map_err(|e| bad(&e.to_string()))?;
    let mut sorted = serde_json::to_vec(&value).map_err(|e| bad(&e.to_string()))?;
    if sorted.len() > len {
        return Err(bad("re-serialised header is longer"));
    }
    sorted.resize(len, b' ');
    bytes[8..8 + len].copy_from_slice(&sorted);
    Ok(bytes)
}

/// Writes `function`'s weights to `path` as safetensors (names, shapes and layouts in the
/// module docs), atomically.
pub fn write_safetensors(function: &TaskFunction, path: &Path) -> Result<()> {
    let model = function.model();
    let mut tensors = Vec::new();
    if let Some(deep) = model.deep_encoder() {
        let (convs, proj) = deep.layers();
        for (i, conv) in convs.iter().enumerate() {
            push_conv(&mut tensors, &format!("encoder.conv{}", i + 1), conv)?;
        }
        push_linear(&mut tensors, "encoder.proj", proj)?;
    }
    if let Some(descriptor) = model.descriptor_layer() {
        push_linear(&mut tensors, "descriptor", descriptor)?;
    }
    let parts = model.parts();
    push_linear(&mut tensors, "msg_src", parts.msg_src)?;
    push_linear(&mut tensors, "msg_dst", parts.msg_dst)?;
    for (side, layer) in [("ih", parts.gru_input), ("hh", parts.gru_state)] {
        let (w, b) = (format!("gru.weight_{side}"), format!("gru.bias_{side}"));
        push_linear_as(&mut tensors, &w, &b, layer)?;
    }
    push_linear(&mut tensors, "sel_hidden", parts.sel_hidden)?;
    push_linear(&mut tensors, "sel_out", parts.sel_out)?;
    let config = serde_json::to_string(function.config()).map_err(|e| Error::Io {
        path: path.display().to_string(),
        source: std::io::Error::other(e),
    })?;
    let metadata = HashMap::from([
        ("format".to_owned(), "pt".to_owned()),
        ("config".to_owned(), config),
        ("leaky_relu_slope".to_owned(), LEAK.to_string()),
        ("logit_bound".to_owned(), parts.logit_bound.to_string()),
        ("layers".to_owned(), parts.layers.to_string()),
    ]);
    serialize(&tensors, metadata, path)
}

/// Writes one frame as the network sees it, with this crate's `b` and ranking of it, to
/// `path` (tensors in the module docs). Errors when the frame does not fit the function
/// (feature settings, row lengths) or has no instance.
pub fn write_example(function: &TaskFunction, frame: &FrameInput, path: &Path) -> Result<()> {
    let prepared = prepare(function.config(), frame, function.device())?;
    let n = prepared.space.len();
    if n == 0 {
        return Err(Error::LengthMismatch {
            what: "instances in the example frame (at least one)",
            expected: 1,
            actual: 0,
        });
    }
    let (b, _) = function.forward_fused(&prepared)?;
    let ranking = function.rank_prepared(&prepared)?;
    let order: Vec<usize> = ranking.instances.iter().map(|i| i.instance).collect();
    let inputs = match &prepared.tensors.inputs {
        NodeTensor::Patches(t) => {
            let shape = t.dims().to_vec();
            f32_tensor("inputs", shape, &to_vec(t.clone())?)
        }
        NodeTensor::Rows(t) => {
            let shape = t.dims().to_vec();
            f32_tensor("inputs", shape, &to_vec(t.clone())?)
        }
    };
    let p_count = prepared.positions.len();
    let positions: Vec<usize> = prepared.positions.iter().flatten().copied().collect();
    let edges: Vec<usize> = prepared.tensors.edges.iter().flatten().copied().collect();
    let tensors = [
        inputs,
        i64_tensor("positions", vec![p_count, n], &positions),
        i64_tensor("edges", vec![prepared.tensors.edges.len(), 2], &edges),
        f32_tensor("b", vec![n], &b),
        i64_tensor("order", vec![n], &order),
    ];
    let metadata = HashMap::from([(
        "constraint".to_owned(),
        function.config().constraint.short_name().to_owned(),
    )]);
    serialize(&tensors, metadata, path)
}

#[cfg(test)]
#[path = "export_tests.rs"]
mod tests;
