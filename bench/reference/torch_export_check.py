"""Loads a task function exported by `cargo xtask export` into PyTorch and checks that it
ranks an example frame's instances as the Rust implementation does.

Usage: python torch_export_check.py MODEL.safetensors EXAMPLE.safetensors [--tol 1e-5]

MODEL.safetensors: `cargo xtask export --model RUN --out MODEL.safetensors` (tensor names and
layouts: crates/taskfn/src/export.rs). EXAMPLE.safetensors: the same command with
`--frame IMAGE --example EXAMPLE.safetensors`: the frame's node inputs, the instances' node
rows per prior position, the prior's edges, and Rust's `b` and ranking. The network below is
written from the thesis's description (5.3.1, 5.4) as a PyTorch user would write it, with
stock modules (Conv2d, Linear, GRUCell); nothing is imported from the project.

Prints one JSON document: max |b_torch - b_rust|, whether the top-1 and the whole ranking
agree, and exits 1 when the difference exceeds --tol or the rankings differ (instances whose
b are within --tol of each other may swap places; those ties are reported, not failed)."""
import argparse, json, sys
import torch, torch.nn as nn, torch.nn.functional as F
from safetensors import safe_open
from safetensors.torch import load_file


class TaskFn(nn.Module):
    def __init__(s, cfg, slope, bound):
        super().__init__()
        h = cfg["hidden"]
        s.deep = cfg["encoder"] == "deep"
        if s.deep:
            c = cfg["cnn_channels"]
            s.encoder = nn.Module()
            s.encoder.conv1 = nn.Conv2d(cfg.get("patch_channels") or 1, c[0], 3, 2, 1)
            s.encoder.conv2 = nn.Conv2d(c[0], c[1], 3, 2, 1)
            s.encoder.conv3 = nn.Conv2d(c[1], c[2], 3, 2, 1)
            s.encoder.proj = nn.Linear(c[2], h)
        else:
            s.descriptor = nn.Linear(cfg["input_dim"], h)
        s.msg_src = nn.Linear(h, h, bias=False)
        s.msg_dst = nn.Linear(h, h)
        s.gru = nn.GRUCell(h, h)
        s.sel_hidden = nn.Linear(h, h)
        s.sel_out = nn.Linear(h, 1)
        s.layers, s.slope, s.bound = cfg["layers"], slope, bound

    def encode(s, x):
        if not s.deep:
            return s.descriptor(x)
        e = s.encoder
        for conv in (e.conv1, e.conv2, e.conv3):
            x = F.leaky_relu(conv(x), s.slope)
        return e.proj(x.mean(dim=(2, 3)))

    def forward(s, inputs, positions, edges):
        x = s.encode(inputs)                          # [F, h]
        h = [x[p] for p in positions]                 # P x [N, h]
        nbrs = [[] for _ in positions]
        for a, b in edges.tolist():
            nbrs[a].append(b); nbrs[b].append(a)
        for _ in range(s.layers):
            msgs = []
            for p in range(len(h)):
                d = s.msg_dst(h[p])
                m = torch.zeros_like(d)
                for q in nbrs[p]:
                    m = m + F.relu(s.msg_src(h[q]) + d)
                msgs.append(m)
            h = [s.gru(msgs[p], h[p]) for p in range(len(h))]
        z = torch.stack(h).sum(0)                      # [N, h]
        raw = s.sel_out(F.leaky_relu(s.sel_hidden(z), s.slope)).squeeze(1)
        if s.bound > 0:
            return s.bound * torch.tanh((raw - raw.mean()) / s.bound)
        return raw


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("model"); ap.add_argument("example")
    ap.add_argument("--tol", type=float, default=1e-5)
    a = ap.parse_args()
    with safe_open(a.model, "pt") as f:
        meta = f.metadata()
    cfg = json.loads(meta["config"])
    net = TaskFn(cfg, float(meta["leaky_relu_slope"]), float(meta["logit_bound"]))
    net.load_state_dict(load_file(a.model), strict=True)
    ex = load_file(a.example)
    with torch.no_grad():
        b = net(ex["inputs"], ex["positions"], ex["edges"])
    rust_b, rust_order = ex["b"], ex["order"]
    diff = (b - rust_b).abs().max().item()
    order = sorted(range(len(b)), key=lambda j: (-b[j].item(), j))
    mismatched = [i for i, (x, y) in enumerate(zip(order, rust_order.tolist())) if x != y]
    # A swap between instances whose b differ by less than the tolerance is a tie, not a
    # different ranking.
    ties = all(abs(rust_b[order[i]].item() - rust_b[rust_order[i]].item()) <= a.tol for i in mismatched)
    doc = {
        "instances": len(b), "encoder": cfg["encoder"], "constraint": cfg["constraint"],
        "hidden": cfg["hidden"], "layers": cfg["layers"],
        "max_abs_b_diff": diff, "tolerance": a.tol,
        "top1_torch": order[0], "top1_rust": int(rust_order[0]),
        "ranking_positions_differing": len(mismatched), "differences_are_ties": ties,
        "torch": torch.__version__,
    }
    ok = diff <= a.tol and order[0] == int(rust_order[0]) and ties
    doc["ok"] = ok
    print(json.dumps(doc, indent=2))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
