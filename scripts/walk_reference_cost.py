"""CPU time of the WBC's kinematic walk reference, split into its parts, in the training env or a carry.

    python scripts/walk_reference_cost.py [env|carry] [--steps 1000]

Wraps `controllers.wbc.walk_reference.WalkReference.advance` (one call per WBC tick) and PlaCo's
`WalkPatternGenerator` (its construction, `replan_supports` and `replan`, once per step) with
process-CPU timers, then runs 1000 policy steps of one `CollabEnv` (small random actions) or a
20 s straight carry of the box (WBC alone). Prints calls, CPU seconds, the share of the whole run
and the cost per call of each. A measurement, not a test; it changes nothing in the package.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import placo


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("case", nargs="?", default="env", choices=("env", "carry"))
    parser.add_argument("--steps", type=int, default=1000, help="policy steps of the env case")
    args = parser.parse_args(argv)

    import hybrid_cola.controllers.wbc.walk_reference as wr

    stats = {name: [0, 0.0] for name in ("WalkReference.advance (all)", "WalkPatternGenerator()",
                                         "WalkPatternGenerator.replan_supports", "WalkPatternGenerator.replan")}

    def timed(name, fn, *a, **k):
        t0 = time.process_time()
        out = fn(*a, **k)
        stats[name][0] += 1
        stats[name][1] += time.process_time() - t0
        return out

    generator = placo.WalkPatternGenerator

    class TimedGenerator:
        def __init__(self, *a):
            self._g = timed("WalkPatternGenerator()", generator, *a)

        def replan(self, *a):
            return timed("WalkPatternGenerator.replan", self._g.replan, *a)

        def replan_supports(self, *a):
            return timed("WalkPatternGenerator.replan_supports", self._g.replan_supports, *a)

        def __getattr__(self, name):
            return getattr(self._g, name)

    advance = wr.WalkReference.advance
    wr.placo.WalkPatternGenerator = TimedGenerator
    wr.WalkReference.advance = lambda self, *a, **k: timed("WalkReference.advance (all)", advance, self, *a, **k)
    if args.case == "env":
        from hybrid_cola.learning.env import CollabEnv, CollabEnvConfig
        from hybrid_cola.learning.residual import ACTION_DIM

        env = CollabEnv(CollabEnvConfig(seed=0))
        env.reset(0)
        actions = 0.1 * np.random.default_rng(0).standard_normal((args.steps, ACTION_DIM))
        t0 = time.process_time()
        for a in actions:
            env.step(a)
    else:
        from hybrid_cola.sim.episode import EpisodeConfig, EpisodeSim

        sim = EpisodeSim(EpisodeConfig(scenario="straight", object="box", seed=0, duration_s=20.0))
        t0 = time.process_time()
        sim.run()
    total_s = time.process_time() - t0
    print(f"{args.case}: {total_s:.2f} CPU s")
    for name, (n, s) in stats.items():
        print(f"  {name:38s} {n:6d} calls {s:7.3f} s {100 * s / total_s:5.1f} %  {1e3 * s / max(n, 1):7.3f} ms/call")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
