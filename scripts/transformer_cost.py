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

from hybrid_cola.learning.networks import TransformerSizes
from hybrid_cola.learning.observations import PROPRIO_FRAME_DIM, STUDENT_HISTORY
from hybrid_cola.learning.policy import PolicyMeta, PolicyNetwork
from hybrid_cola.learning.residual import ACTION_DIM, ResidualActionConfig
from hybrid_cola.learning.train_config import STUDENT_NETWORK

FRAMES = STUDENT_HISTORY  # 25
MLP_NAME = f"mlp {STUDENT_NETWORK.hidden_dims}"


def _network(transformer: TransformerSizes | None) -> nn.Module:
    """The student's deployed network (`policy.PolicyNetwork`, no observation normaliser) on 25 frames."""
    meta = PolicyMeta("student", FRAMES * PROPRIO_FRAME_DIM, ACTION_DIM, () if transformer else STUDENT_NETWORK.hidden_dims, "elu",
                      False, "follower", FRAMES, 0.02, ResidualActionConfig(), transformer)
    return PolicyNetwork(meta)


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
        MLP_NAME: _network(None),
        "transformer ff 256, readout 3840 (default)": _network(TransformerSizes()),
        "transformer ff 2048, readout 2048": _network(TransformerSizes(ff_dim=2048, readout_ff_dim=2048)),
    }
    obs, target = torch.randn(256, PROPRIO_FRAME_DIM * FRAMES), torch.randn(256, ACTION_DIM)
    times: dict[str, list[float]] = {name: [] for name in nets}
    for _ in range(args.rounds):
        for name, net in nets.items():
            times[name].append(_update_s(net, obs, target, steps=8))
    base = statistics.median(times[MLP_NAME])
    print(f"{'network':45s} {'parameters':>10s} {'s / update':>10s} {'x mlp':>6s}")
    for name, net in nets.items():
        med = statistics.median(times[name])
        print(f"{name:45s} {sum(p.numel() for p in net.parameters()):10d} {med:10.3f} {med / base:6.1f}")


if __name__ == "__main__":
    main()
