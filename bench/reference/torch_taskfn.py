"""PyTorch timing of the VGS-IL task function on one frame (the thesis's software stack).

Gives the PyTorch rows of docs/LEARNING.md, "Current figures: Speed", and of the journal's
docs/journal/speed.md. See README.md in this folder for the set-up.

    python torch_taskfn.py M HIDDEN K THREADS

M keypoints with 20x20 grey patches -> a small CNN (three stride-2 3x3 convolutions,
16/32/64 channels, ReLU, global average pool, linear to HIDDEN) -> node states; all C(M, 2)
point-to-point instances as 2-node graphs; K message-passing layers (a message MLP on
[h_u, h_v], sum aggregation, GRU update); sum readout; a selector MLP; softmax over the
frame's instances; the weighted error `sum_j g_j e_j`; backward. The same network as
geotask-taskfn's deep-encoder PP graph (its bench `crates/taskfn/benches/taskfn.rs` runs at
these sizes). Prints one JSON line with the mean milliseconds of a forward + backward pass
over 10 passes after 3 warm-up passes, seeded (`torch.manual_seed(0)`).
"""
import itertools
import json
import sys
import time

import torch
import torch.nn as nn


class TaskFn(nn.Module):
    def __init__(self, hidden, layers):
        super().__init__()
        self.layers = layers
        self.cnn = nn.Sequential(
            nn.Conv2d(1, 16, 3, 2, 1), nn.ReLU(),
            nn.Conv2d(16, 32, 3, 2, 1), nn.ReLU(),
            nn.Conv2d(32, 64, 3, 2, 1), nn.ReLU(),
            nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(64, hidden),
        )
        self.message = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.ReLU())
        self.gru = nn.GRUCell(hidden, hidden)
        self.selector = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, patches, pairs, errors):
        nodes = self.cnn(patches)                            # [m, h]
        hu, hv = nodes[pairs[:, 0]], nodes[pairs[:, 1]]      # [N, h] each
        for _ in range(self.layers):
            to_u = self.message(torch.cat([hv, hu], 1))
            to_v = self.message(torch.cat([hu, hv], 1))
            hu, hv = self.gru(to_u, hu), self.gru(to_v, hv)
        b = self.selector(hu + hv).squeeze(1)
        return (torch.softmax(b, 0) * errors).sum()


def main():
    if len(sys.argv) != 5:
        sys.exit("usage: torch_taskfn.py M HIDDEN K THREADS")
    m, hidden, layers, threads = (int(a) for a in sys.argv[1:])
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    net = TaskFn(hidden, layers)
    patches = torch.randn(m, 1, 20, 20)
    pairs = torch.tensor(list(itertools.combinations(range(m), 2)))
    errors = torch.rand(len(pairs))
    for _ in range(3):
        net(patches, pairs, errors).backward()
    passes = 10
    start = time.perf_counter()
    for _ in range(passes):
        net.zero_grad()
        net(patches, pairs, errors).backward()
    ms = 1e3 * (time.perf_counter() - start) / passes
    print(json.dumps(dict(m=m, instances=len(pairs), hidden=hidden, K=layers, threads=threads,
                          ms_fwd_bwd=ms)))


if __name__ == "__main__":
    main()
