"""CPU cost of one DAgger update of the student networks: 8 Adam steps on batches of 256 samples
of 25 frames of 107 (the recipe's `DistillationConfig`), one torch thread, each network timed in
turn in one run (medians over rounds, so that the machine's load moves them together).

    python scripts/transformer_cost.py [--rounds 9] [--threads 1]

Prints, per network: parameters, median seconds per update, and the ratio to the MLP student.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch import nn

from hybrid_cola.learning.networks import HistoryEncoder, TransformerSizes, linear_head
from hybrid_cola.learning.observations import PROPRIO_FRAME_DIM

FRAMES = 25
ACTION_DIM = 33


class _Transformer(nn.Module):
    def __init__(self, sizes: TransformerSizes):
        super().__init__()
        self.encoder = HistoryEncoder(PROPRIO_FRAME_DIM, FRAMES, sizes, "elu")
        self.head = linear_head(sizes.d_model, ACTION_DIM)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(obs))


def _mlp() -> nn.Module:
    dims = [PROPRIO_FRAME_DIM * FRAMES, 256, 128, 64]
    layers: list[nn.Module] = []
    for a, b in zip(dims[:-1], dims[1:]):
        layers += [nn.Linear(a, b), nn.ELU()]
    return nn.Sequential(*layers, nn.Linear(dims[-1], ACTION_DIM))


def _update_s(net: nn.Module, obs: torch.Tensor, target: torch.Tensor, steps: int) -> float:
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    t0 = time.perf_counter()
    for _ in range(steps):
        loss = ((net(obs) - target) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    nets = {
        "mlp (256, 128, 64)": _mlp(),
        "transformer ff 256, readout 3840 (default)": _Transformer(TransformerSizes()),
        "transformer ff 2048, readout 2048": _Transformer(TransformerSizes(ff_dim=2048, readout_ff_dim=2048)),
    }
    obs, target = torch.randn(256, PROPRIO_FRAME_DIM * FRAMES), torch.randn(256, ACTION_DIM)
    times: dict[str, list[float]] = {name: [] for name in nets}
    for _ in range(args.rounds):
        for name, net in nets.items():
            times[name].append(_update_s(net, obs, target, steps=8))
    base = statistics.median(times["mlp (256, 128, 64)"])
    print(f"{'network':45s} {'parameters':>10s} {'s / update':>10s} {'x mlp':>6s}")
    for name, net in nets.items():
        med = statistics.median(times[name])
        print(f"{name:45s} {sum(p.numel() for p in net.parameters()):10d} {med:10.3f} {med / base:6.1f}")


if __name__ == "__main__":
    main()
