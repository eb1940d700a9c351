"""How well a teacher policy reproduces the expert's labels on expert-driven training-env episodes.

Drives `CollabEnv` with the expert's own action (with `--hand-assist FRACTION`, its hand assist)
for `--episodes` episodes (env indices 0..N-1, epoch 0, at most `--steps` policy steps each) and
prints, per arm joint and per command dim, the label's RMS, the policy mean's RMS, R^2 and the
least-squares slope of prediction on label (1: the full label; 0.75: three quarters of it).

    python scripts/clone_fit.py RUN/policy.pt --hand-assist 1.0 --episodes 4 --seed 777
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from normaliser_drift import mlp_output, normalised  # noqa: E402

from hybrid_cola.learning.env import CollabEnv, CollabEnvConfig  # noqa: E402
from hybrid_cola.learning.expert import ExpertConfig  # noqa: E402
from hybrid_cola.learning.policy import load_plain_file  # noqa: E402
from hybrid_cola.robots.g1 import NUM_JOINTS, load_g1  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("policy", type=Path)
    p.add_argument("--hand-assist", type=float, default=1.0)
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--seed", type=int, default=777)
    args = p.parse_args(argv)
    policy = load_plain_file(args.policy, "policy")
    state, layers = policy["state_dict"], len(policy["network"]["hidden_dims"])
    obs, labels = [], []
    for index in range(args.episodes):
        env = CollabEnv(CollabEnvConfig(seed=args.seed, expert=ExpertConfig(hand_assist_fraction=args.hand_assist)),
                        env_index=index)
        o = env.reset(0)
        for _ in range(args.steps):
            obs.append(o["teacher"].copy())
            labels.append(o["expert"].copy())
            r = env.step(o["expert"].astype(float))
            o = r.obs
            if r.episode is not None:
                break
    x, y = torch.tensor(np.array(obs)), np.array(labels, dtype=float)
    with torch.no_grad():
        pred = mlp_output(state, normalised(state, x), layers).numpy().astype(float)
    g1 = load_g1()
    rows = [(g1.joint_names[j], j) for j in np.flatnonzero(g1.arm_joint_mask)]
    rows += [(name, NUM_JOINTS + k) for k, name in enumerate(("cmd vx", "cmd vy", "cmd wz", "cmd height"))]
    print(f"{len(x)} observations from {args.episodes} expert-driven episodes (hand assist {args.hand_assist})")
    print(f"{'output':32s} {'label RMS':>9s} {'pred RMS':>9s} {'R^2':>6s} {'slope':>6s}")
    for name, k in rows:
        yk, pk = y[:, k], pred[:, k]
        var = float(((yk - yk.mean()) ** 2).sum())
        r2 = 1.0 - float(((yk - pk) ** 2).sum()) / var if var > 0 else float("nan")
        slope = float(np.polyfit(yk, pk, 1)[0]) if var > 0 else float("nan")
        print(f"{name:32s} {np.sqrt((yk ** 2).mean()):9.3f} {np.sqrt((pk ** 2).mean()):9.3f} {r2:6.2f} {slope:6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
