"""Speed of one source tree against another, as ratios from one interleaved run.

    nice -n 10 python scripts/perf_ratio.py /work/wt_perfbase /work/main [--rounds 5] [--cases carry env]

Every round runs each case once in each tree (alternating which tree goes first), each in a fresh
subprocess with PYTHONPATH=<tree> and single-threaded BLAS; a case times only its stepping
(start-up excluded) in process CPU time, which leaves out the time other processes on a
shared machine hold the core. Cases: "carry" (a 10 s straight carry of the box, WBC alone: real-time
factor), "walk" (a 10 s walk episode), "admittance" (a 10 s collab episode of the admittance
controller), "env" (one in-process `CollabEnv`, 400 policy steps of small random actions:
policy steps/s). Prints, per case, each tree's median rate and the median of the per-round ratios
(tree 2 / tree 1): on a shared machine, rates drift from minute to minute, the ratio of two runs
made side by side much less. `--run CASE` runs one case in this process instead (a profiling
target: `py-spy record -f raw -o prof.txt -- python scripts/perf_ratio.py --run env`).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

CASES = ("carry", "walk", "admittance", "env")

CHILD = r"""
import json, sys, time
import numpy as np
case = sys.argv[1]
if case == "env":
    from hybrid_cola.learning.env import CollabEnv, CollabEnvConfig
    from hybrid_cola.learning.residual import ACTION_DIM
    env = CollabEnv(CollabEnvConfig(seed=0))
    env.reset(0)
    rng = np.random.default_rng(0)
    actions = 0.1 * rng.standard_normal((400, ACTION_DIM))
    t0 = time.process_time()
    for a in actions:
        env.step(a)
    rate = len(actions) / (time.process_time() - t0)
else:
    from hybrid_cola.sim.episode import EpisodeConfig, EpisodeSim
    if case == "walk":
        cfg = EpisodeConfig(scenario="walk", object=None, seed=0, duration_s=10.0, suite="walk")
        controller = None
    elif case == "carry":
        cfg = EpisodeConfig(scenario="straight", object="box", seed=0, duration_s=10.0, speed_mps=0.3)
        controller = None
    else:
        from hybrid_cola.registry import make_controller
        cfg = EpisodeConfig(controller="admittance", scenario="turn", object="box", seed=0, duration_s=10.0,
                            suite="collab", speed_mps=0.4, randomize=True)
        controller = make_controller("admittance")
    sim = EpisodeSim(cfg, controller)
    t0 = time.process_time()
    result = sim.run()
    rate = result.sim_time_s / (time.process_time() - t0)
print(json.dumps({"rate": rate}))
"""


def run_case(tree: Path, case: str) -> float:
    """The rate of `case` in a fresh subprocess importing hybrid_cola from `tree`."""
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", CHILD, case], env=env, check=True, capture_output=True, text=True,
                         cwd=str(tree)).stdout
    return float(json.loads(out.strip().splitlines()[-1])["rate"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trees", nargs="*", type=Path, help="reference tree, tree to measure")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    parser.add_argument("--run", choices=CASES, default=None,
                        help="run one case here, in this process (a target for py-spy / cProfile), and print its rate")
    args = parser.parse_args(argv)
    if args.run is not None:
        sys.argv = ["-c", args.run]
        exec(compile(CHILD, "perf_ratio-case", "exec"), {"__name__": "__main__"})
        return 0
    if len(args.trees) != 2:
        parser.error("give two trees: reference, tree to measure")
    rates = {c: ([], []) for c in args.cases}
    for k in range(args.rounds):
        for case in args.cases:
            order = (0, 1) if k % 2 == 0 else (1, 0)
            for i in order:
                rates[case][i].append(run_case(args.trees[i], case))
            a, b = rates[case][0][-1], rates[case][1][-1]
            print(f"round {k + 1} {case:10s} {a:8.2f} {b:8.2f}  ratio {b / a:.3f}", flush=True)
    unit = {"env": "policy steps per CPU s"}
    print(f"\n{'case':10s} {'tree 1':>10s} {'tree 2':>10s}  ratio (median of {args.rounds} per-round ratios, range)")
    for case, (a, b) in rates.items():
        r = np.array(b) / np.array(a)
        print(f"{case:10s} {np.median(a):10.2f} {np.median(b):10.2f}  {np.median(r):.3f} ({r.min():.3f}-{r.max():.3f})"
              f"  [{unit.get(case, 'sim s per CPU s')}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
