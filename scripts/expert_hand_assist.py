"""The privileged expert with its hand assist at several fractions, on the same training-env episodes.

Drives `CollabEnv` (the training distribution: `random` partner in about half, every object,
domain randomisation, 20 s) with the expert's own action for `--episodes` episodes per fraction
(the same episodes for every fraction: an episode is a function of its config) and prints, per
fraction, the falls and the partner force (mean over each episode's policy steps, then over
episodes), and the paired change against the first fraction over the episodes both finish.

    python scripts/expert_hand_assist.py --fractions 0 0.3 0.5 1 2 --episodes 12 --seed 777 --json out.json
    python scripts/expert_hand_assist.py --fractions 0 1 --scenarios backward   # carry scenarios only, no `random`
    python scripts/expert_hand_assist.py --fractions 0 1 --backward-fraction 0   # no pulling in (`ExpertConfig`)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from hybrid_cola.learning.env import EPISODE_METRICS, CollabEnv, CollabEnvConfig
from hybrid_cola.learning.expert import ExpertConfig


def run(fraction: float, episodes: int, seed: int, scenarios: tuple[str, ...] = (),
        backward_fraction: float | None = None) -> list[dict[str, float]]:
    """Per-episode EPISODE_METRICS of the expert with `fraction` (env 0, epoch 0, episodes 0..N-1);
    `scenarios`: draw only these carry scenarios (no `random` partner); empty: the training mix."""
    fields = dict(carry_scenarios=scenarios, random_fraction=0.0) if scenarios else {}
    expert = ExpertConfig(hand_assist_fraction=fraction, hand_assist_backward_fraction=backward_fraction)
    env = CollabEnv(CollabEnvConfig(seed=seed, expert=expert, **fields), env_index=0)
    obs = env.reset(epoch=0)
    out: list[dict[str, float]] = []
    while len(out) < episodes:
        r = env.step(obs["expert"].astype(float))
        obs = r.obs
        if r.episode is not None:
            out.append(dict(zip(EPISODE_METRICS, map(float, r.episode))))
    return out


def paired_change(base: list[dict], other: list[dict]) -> tuple[float, float, int]:
    """Mean and 95 % CI half-width (normal) of other - base partner force over episodes neither fell in."""
    d = np.array([o["partner_force_N"] - b["partner_force_N"] for b, o in zip(base, other)
                  if not b["fell"] and not o["fell"]])
    if d.size < 2:
        return float("nan"), float("nan"), int(d.size)
    return float(d.mean()), float(1.96 * d.std(ddof=1) / np.sqrt(d.size)), int(d.size)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fractions", type=float, nargs="+", default=[0.0, 1.0])
    p.add_argument("--episodes", type=int, default=12)
    p.add_argument("--seed", type=int, default=777)
    p.add_argument("--scenarios", nargs="+", default=[], help="carry scenarios only (default: the training mix)")
    p.add_argument("--backward-fraction", type=float, default=None,
                   help="ExpertConfig.hand_assist_backward_fraction (default: unset, the same share backwards)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    results = {f: run(f, args.episodes, args.seed, tuple(args.scenarios), args.backward_fraction)
               for f in args.fractions}
    base = results[args.fractions[0]]
    rows = []
    for f, eps in results.items():
        force = np.array([e["partner_force_N"] for e in eps])
        change, ci, n = paired_change(base, eps)
        rows.append({"fraction": f, "episodes": len(eps), "falls": int(sum(e["fell"] for e in eps)),
                     "partner_force_N": float(force.mean()), "paired_change_N": change, "paired_ci_N": ci,
                     "paired_episodes": n, "per_episode": eps})
        print(f"fraction {f:.2f}: falls {rows[-1]['falls']}/{len(eps)}, partner force {force.mean():.2f} N, "
              f"paired change {change:+.2f} +- {ci:.2f} N over {n}", flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps({"seed": args.seed, "scenarios": args.scenarios,
                                          "backward_fraction": args.backward_fraction, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
