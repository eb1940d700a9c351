"""A bench suite's episodes with the state estimator's settings overridden: the tuning runs of
docs/state-estimation.md for the carry-like suites and `heldout`.

    python scripts/estimator_suite.py --suite collab --seed 1000 --episodes 4 --controllers wbc,admittance,student \
        --kf '{"accel_bias_walk_mps2": 0.0005, "accel_bias_init_mps2": 0.05}' [--scenarios slope]

--kf / --estimator: JSON overrides of `BaseKFConfig` / `StateEstimatorConfig` (other than kf) on
every episode of `make_suite(...)` (the same episodes as `hybrid-cola bench` with those arguments).
Prints per controller the episodes without a fall, the mean partner force (N, episodes that have
one), the mean estimated-velocity RMS error (m/s) and the episodes that fell (scenario/object/seed).
Nothing is written.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from dataclasses import replace
from multiprocessing import get_context

import numpy as np


def _episode(cfg) -> tuple:
    import torch

    from hybrid_cola.bench.runner import run_configured_episode

    torch.set_num_threads(1)
    r = run_configured_episode(cfg)
    return (cfg.controller, f"{cfg.scenario}/{cfg.object}/{cfg.seed}", r.fell,
            r.metrics.get("partner_force_N"), r.metrics.get("est_vel_rms_mps"))


def _summary(rows: list[tuple]) -> list[str]:
    by_controller: dict[str, list[tuple]] = defaultdict(list)
    for row in rows:
        by_controller[row[0]].append(row)
    lines = []
    for name, got in by_controller.items():
        fell = [cell for _, cell, f, _, _ in got if f]
        force = [x for *_, x, _ in got if x is not None]
        rms = [x for *_, x in got if x is not None]
        lines.append(f"{name}: {len(got) - len(fell)}/{len(got)} without a fall, partner force "
                     f"{np.mean(force) if force else float('nan'):.2f} N, est. vel. RMS "
                     f"{np.mean(rms) if rms else float('nan'):.4f} m/s, fell {fell}")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--suite", required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int)
    ap.add_argument("--controllers", default="wbc", help="comma-separated")
    ap.add_argument("--scenarios", nargs="*", help="narrow a carry-like suite to these scenarios")
    ap.add_argument("--kf", default="{}", help="JSON BaseKFConfig overrides")
    ap.add_argument("--estimator", default="{}", help="JSON StateEstimatorConfig overrides (other than kf)")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    from hybrid_cola.bench.suites import make_suite
    from hybrid_cola.overrides import with_overrides

    try:
        kf, est = json.loads(a.kf), json.loads(a.estimator)
    except json.JSONDecodeError as exc:
        ap.error(f"--kf / --estimator: not JSON ({exc})")
    narrow = {"scenarios": tuple(a.scenarios)} if a.scenarios else {}
    try:
        configs = make_suite(a.suite, controllers=a.controllers.split(","), seed=a.seed, episodes=a.episodes, **narrow)
        configs = [replace(c, estimator=with_overrides(replace(c.estimator, kf=with_overrides(c.estimator.kf, kf)), est))
                   for c in configs]
    except (ValueError, TypeError) as exc:
        ap.error(str(exc))
    with get_context("spawn").Pool(max(1, a.workers)) as pool:
        rows = pool.map(_episode, configs, chunksize=1)
    print(f"{a.suite} --seed {a.seed} --episodes {a.episodes} {narrow or ''} kf={a.kf} estimator={a.estimator}")
    for line in _summary(rows):
        print("  " + line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
