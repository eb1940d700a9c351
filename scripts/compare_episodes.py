"""Run a fixed set of episodes in two source trees and compare what they logged, field by field.

    python scripts/compare_episodes.py /work/wt_perfbase /work/main [--tol 1e-6]

Each tree runs in its own subprocess with PYTHONPATH=<tree> (so that its `hybrid_cola` is the one
imported): a walk episode, a carry episode (WBC), a collab episode with the admittance
controller, a torso push, a collab episode of the shipped student and of the shipped teacher
(policy controllers), and 150 steps of the training env (`CollabEnv`, short episodes so that
resets happen) with fixed random actions. Every log array, metric, fall reason and env output
(observations, rewards, reward terms, episode metrics) is compared; prints the largest absolute
difference per case and exits 1 when one exceeds --tol (or a field is missing on one side).
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

CASES = ("walk", "carry", "collab-admittance", "push", "collab-student", "collab-teacher", "env")


def _episode_record(result) -> dict[str, object]:
    rec = {f"log.{k}": np.asarray(v) for k, v in result.log.items()}
    rec.update({f"metric.{k}": (np.nan if v is None else float(v)) for k, v in result.metrics.items()})
    rec.update({f"extra.{k}": float(v) for k, v in result.extras.items()})
    rec["fell"] = float(result.fell)
    rec["reason"] = str(result.failure_reason)
    rec["sim_time_s"] = float(result.sim_time_s)
    return rec


def run_case(name: str) -> dict[str, object]:
    """The record of one case, in the tree on sys.path."""
    from hybrid_cola.sim.disturbance import ForceDisturbance
    from hybrid_cola.sim.episode import EpisodeConfig, run_episode

    if name == "walk":
        return _episode_record(run_episode(EpisodeConfig(scenario="walk", object=None, seed=3, duration_s=6.0, suite="walk")))
    if name == "carry":
        return _episode_record(run_episode(EpisodeConfig(scenario="turn", object="box", seed=1, duration_s=6.0,
                                                          speed_mps=0.3, randomize=True)))
    if name == "push":
        push = ForceDisturbance("torso", (1.0, 0.0, 0.0), 0.0, 40.0, 1.0, 1.0)
        return _episode_record(run_episode(EpisodeConfig(scenario="stand", object=None, seed=2, duration_s=4.0,
                                                         suite="push", disturbance=push, randomize=True)))
    if name.startswith("collab-"):
        from hybrid_cola import registry

        controller = name.removeprefix("collab-")
        cfg = EpisodeConfig(controller=controller, scenario="lateral" if controller == "admittance" else "straight",
                            object="rod" if controller == "teacher" else "box", seed=4, duration_s=5.0, suite="collab",
                            speed_mps=0.4, randomize=True)
        return _episode_record(run_episode(cfg, registry.make_controller(controller)))
    if name == "env":
        from hybrid_cola.learning.env import CollabEnv, CollabEnvConfig
        from hybrid_cola.learning.residual import ACTION_DIM

        env = CollabEnv(CollabEnvConfig(seed=5, duration_s=1.0))
        rng = np.random.default_rng(0)
        obs = env.reset(0)
        rec: dict[str, list] = {f"obs.{k}": [v] for k, v in obs.items()}
        rec.update({"reward": [], "terminated": [], "time_out": [], "terms": [], "episode": []})
        for _ in range(150):
            r = env.step(0.3 * rng.standard_normal(ACTION_DIM))
            for k, v in r.obs.items():
                rec[f"obs.{k}"].append(v)
            rec["reward"].append(r.reward)
            rec["terminated"].append(float(r.terminated))
            rec["time_out"].append(float(r.time_out))
            rec["terms"].append(r.terms)
            if r.episode is not None:
                rec["episode"].append(r.episode)
        return {k: np.asarray(v, dtype=float) for k, v in rec.items()}
    raise ValueError(f"unknown case {name!r}")


def run_tree(tree: Path, cases: tuple[str, ...], out: Path) -> None:
    """Run the cases in a subprocess that imports hybrid_cola from `tree`; records pickled to `out`."""
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1"}
    subprocess.run([sys.executable, __file__, "--child", str(out), "--tree", str(tree), "--cases", *cases],
                   env=env, check=True)


def max_abs_diff(a: object, b: object) -> float:
    """Largest |a - b| (inf on a shape or type mismatch, 0 for equal strings, NaNs equal)."""
    if isinstance(a, str) or isinstance(b, str):
        return 0.0 if a == b else np.inf
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return np.inf
    if a.size == 0:
        return 0.0
    both_nan = np.isnan(a) & np.isnan(b)
    d = np.where(both_nan, 0.0, np.abs(a - b))
    return float(np.nanmax(np.where(np.isnan(d), np.inf, d)))


def compare(base: dict[str, dict], new: dict[str, dict], tol: float) -> bool:
    """Print the largest difference per case (and the fields above tol); True when all are within tol."""
    ok = True
    for case in base:
        b, n = base[case], new[case]
        diffs = {k: max_abs_diff(b[k], n[k]) if k in n else np.inf for k in b}
        diffs.update({k: np.inf for k in n if k not in b})
        worst = max(diffs, key=diffs.get)
        print(f"{case:20s} {len(diffs):3d} fields, max |diff| {diffs[worst]:.3g} ({worst})")
        for k, v in sorted(diffs.items()):
            if v > tol:
                ok = False
                print(f"    {k}: {v:.3g}")
    return ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trees", nargs="*", type=Path, help="baseline tree, tree to check")
    parser.add_argument("--tol", type=float, default=1e-6)
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    parser.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--tree", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child is not None:
        import hybrid_cola

        here = Path(hybrid_cola.__file__).resolve().parent.parent
        if here != args.tree.resolve():
            raise SystemExit(f"imported hybrid_cola from {here}, not from {args.tree}")
        records = {c: run_case(c) for c in args.cases}
        args.child.write_bytes(pickle.dumps(records))
        return 0
    if len(args.trees) != 2:
        parser.error("give two trees: baseline, tree to check")
    with tempfile.TemporaryDirectory() as tmp:
        outs = [Path(tmp) / f"{i}.pkl" for i in range(2)]
        for tree, out in zip(args.trees, outs):
            run_tree(tree, tuple(args.cases), out)
        base, new = (pickle.loads(o.read_bytes()) for o in outs)
    ok = compare(base, new, args.tol)
    print("within tolerance" if ok else f"DIFFERENCES above {args.tol:g}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
