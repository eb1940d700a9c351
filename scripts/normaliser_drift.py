"""How much a teacher policy's output moves with another policy file's observation normaliser.

Collects teacher observations from a few expert-driven episodes of the training env, then prints
the RMS of the command outputs (action units) of policy A, the RMS change when A's MLP reads the
observations through B's normaliser, and the RMS change to policy B itself (B's normaliser and
weights), per command dim [vx, vy, wz, root height], and the normaliser statistics' shift.

    python scripts/normaliser_drift.py hybrid_cola/checkpoints/teacher.pt RUN/policies/policy_000006.pt
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from hybrid_cola.learning.env import CollabEnv, CollabEnvConfig
from hybrid_cola.learning.policy import load_plain_file
from hybrid_cola.robots.g1 import NUM_JOINTS


def mlp_output(state: dict, x: torch.Tensor, hidden_layers: int) -> torch.Tensor:
    """The MLP (ELU between its Linear layers mlp.0, mlp.2, ...) of a policy state dict on normalised x."""
    h = x
    for i in range(hidden_layers + 1):
        h = h @ state[f"mlp.{2 * i}.weight"].T + state[f"mlp.{2 * i}.bias"]
        if i < hidden_layers:
            h = torch.nn.functional.elu(h)
    return h


def normalised(state: dict, x: torch.Tensor, eps: float = 1e-2) -> torch.Tensor:
    """rsl_rl's EmpiricalNormalization: (x - mean) / (std + eps)."""
    return (x - state["obs_normalizer._mean"]) / (state["obs_normalizer._std"] + eps)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("policy_a", type=Path)
    p.add_argument("policy_b", type=Path)
    p.add_argument("--episodes", type=int, default=4, help="expert-driven episodes (env indices 0..N-1, epoch 0)")
    p.add_argument("--steps", type=int, default=300, help="policy steps per episode at most")
    args = p.parse_args(argv)
    a, b = load_plain_file(args.policy_a, "policy A"), load_plain_file(args.policy_b, "policy B")
    sa, sb = a["state_dict"], b["state_dict"]
    layers = len(a["hidden_dims"])
    obs = []
    for index in range(args.episodes):
        env = CollabEnv(CollabEnvConfig(duration_s=args.steps * 0.02 + 0.02), env_index=index)
        o = env.reset(0)
        for _ in range(args.steps):
            obs.append(o["teacher"].copy())
            r = env.step(o["expert"].astype(float))
            o = r.obs
            if r.episode is not None:
                break
    x = torch.tensor(np.array(obs), dtype=torch.float32)
    with torch.no_grad():
        ya = mlp_output(sa, normalised(sa, x), layers)
        ya_bnorm = mlp_output(sa, normalised(sb, x), layers)
        yb = mlp_output(sb, normalised(sb, x), layers)
    cmd = slice(NUM_JOINTS, None)
    rms = lambda t: t.pow(2).mean(0).sqrt().numpy().round(4)  # noqa: E731
    print(f"{len(x)} observations; normaliser counts A {int(sa['obs_normalizer.count'])}, B {int(sb['obs_normalizer.count'])}")
    print("normaliser shift B - A: mean RMS", round(float((sb["obs_normalizer._mean"] - sa["obs_normalizer._mean"]).pow(2).mean().sqrt()), 3),
          "(A's mean RMS", round(float(sa["obs_normalizer._mean"].pow(2).mean().sqrt()), 3), "), std RMS",
          round(float((sb["obs_normalizer._std"] - sa["obs_normalizer._std"]).pow(2).mean().sqrt()), 3),
          "(A's std RMS", round(float(sa["obs_normalizer._std"].pow(2).mean().sqrt()), 3), ")")
    print("command output of A, RMS [vx, vy, wz, height]:", rms(ya[:, cmd]))
    print("change with B's normaliser alone, RMS:       ", rms((ya_bnorm - ya)[:, cmd]))
    print("change to policy B, RMS:                     ", rms((yb - ya)[:, cmd]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
