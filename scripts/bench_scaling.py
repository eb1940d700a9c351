"""Bench throughput against the number of worker processes: episodes per minute on this machine.

    nice -n 10 python scripts/bench_scaling.py [--workers 1 2 4 8] [--rounds 3] [--duration 4]

Each round runs the same small collab suite (`bench.suites.SuiteSpec("collab")`, the `box`, one
episode per cell, controllers wbc, admittance and student, `--duration` s each) once per worker
count, interleaved (`bench.runner.run_suite` into a temporary folder, no report), and records the
wall time (the pool's start-up included). Prints, per worker count, the median episodes/min,
simulated seconds per wall second and the speed-up over the first worker count. The machine's
load average is printed with it: on a shared machine the other processes take their share of
the cores.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np


def run_once(workers: int, duration_s: float, controllers: tuple[str, ...]) -> dict[str, float]:
    """One run of the suite with `workers` processes: wall s, episodes, simulated s."""
    from hybrid_cola.bench.runner import run_suite
    from hybrid_cola.bench.suites import SuiteSpec

    spec = SuiteSpec("collab", controllers=controllers, episodes=1, duration_s=duration_s, objects=("box",))
    configs = spec.episode_configs()
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        run_suite(configs, out, workers, spec=spec, progress=False, write_report=False)
        wall_s = time.perf_counter() - t0
    return {"wall_s": wall_s, "episodes": len(configs), "sim_s": len(configs) * duration_s}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--duration", type=float, default=4.0, help="episode length (s)")
    parser.add_argument("--controllers", default="wbc,admittance,student")
    args = parser.parse_args(argv)
    controllers = tuple(args.controllers.split(","))
    rows: dict[int, list[dict[str, float]]] = {w: [] for w in args.workers}
    for k in range(args.rounds):
        order = args.workers if k % 2 == 0 else args.workers[::-1]
        for w in order:
            r = run_once(w, args.duration, controllers)
            rows[w].append(r)
            print(f"round {k + 1}: {w} workers: {r['episodes']} episodes of {args.duration:g} s in {r['wall_s']:.1f} s "
                  f"(load average {os.getloadavg()[0]:.1f})", flush=True)
    base = float(np.median([r["wall_s"] for r in rows[args.workers[0]]]))
    print(f"\n{'workers':>7s} {'episodes/min':>13s} {'sim s / wall s':>15s} {'speed-up':>9s}")
    for w, rs in rows.items():
        wall = float(np.median([r["wall_s"] for r in rs]))
        print(f"{w:7d} {60 * rs[0]['episodes'] / wall:13.1f} {rs[0]['sim_s'] / wall:15.2f} {base / wall:9.2f}")
    print(f"({os.cpu_count()} cores; load average now {os.getloadavg()[0]:.1f}; episodes of {args.duration:g} s, "
          f"controllers {', '.join(controllers)}, wall time includes the pool's start-up)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
