"""Error of the proprioceptive hand-force estimator against the wrist F/T, for several torso weights.

One `admittance-ft` episode (its command comes from the F/T, so every estimator variant sees the
same motion) runs with estimators of different `ForceEstimatorConfig.torso_force_regularisation`
beside it. Prints, per variant, the RMS error of the net hand force (x, y, z; N) against the F/T
and the mean torso-force estimate, after `--settle` s.

    python scripts/estimator_error.py --scenario straight --object box
    python scripts/estimator_error.py --scenario stand --object none --torso-push 40 --direction 1,0,0
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from hybrid_cola.controllers.admittance import make_admittance_ft
from hybrid_cola.controllers.force_estimation import ForceEstimatorConfig, HandWrenchEstimator
from hybrid_cola.sim.disturbance import ForceDisturbance
from hybrid_cola.sim.episode import EpisodeConfig, EpisodeSim


class EstimatorProbe:
    """`admittance-ft`, plus estimators that read the same proprioception (rows: t, F/T net, variants)."""

    needs_privileged = False
    needs_wrist_ft = True
    command_preview = False

    def __init__(self, torso_regs: list[float]):
        self.inner = make_admittance_ft()
        self.name = self.inner.name
        self.estimators = [HandWrenchEstimator(ForceEstimatorConfig(torso_force_regularisation=r)) for r in torso_regs]
        self.rows: list[list[float]] = []

    def reset(self) -> None:
        self.inner.reset()
        for e in self.estimators:
            e.reset()

    def act(self, obs):
        action = self.inner.act(obs)
        ft = obs.wrist_ft
        row = [float(obs.proprio.t_s), *(np.asarray(ft.wrench_left_world)[:3] + np.asarray(ft.wrench_right_world)[:3])]
        for e in self.estimators:
            w = e.update(obs.proprio)
            row += [*(w["left"][:3] + w["right"][:3]), *e.last_torso_force_world_N[:2]]
        self.rows.append(row)
        return action


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="straight")
    ap.add_argument("--object", default="box", help="object name or 'none'")
    ap.add_argument("--torso-regs", default="0,1e-4", help="comma list of torso_force_regularisation values (0: none)")
    ap.add_argument("--torso-push", type=float, default=0.0, help="a torso force (N) ramped in over 1 s from t = 2 s")
    ap.add_argument("--direction", default="1,0,0", help="its world direction x,y,z")
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--settle", type=float, default=1.0, help="errors are taken after this time (s)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    try:
        regs = [float(x) for x in a.torso_regs.split(",")]
        direction = tuple(float(x) for x in a.direction.split(","))
        disturbance = (ForceDisturbance("torso", direction, 0.0, a.torso_push, 2.0, 1.0) if a.torso_push > 0.0 else None)
        cfg = EpisodeConfig(controller="admittance-ft", scenario=a.scenario, object=None if a.object == "none" else a.object,
                            seed=a.seed, duration_s=a.duration, suite="push" if disturbance else "collab",
                            randomize=True, disturbance=disturbance)
        probe = EstimatorProbe(regs)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sim = EpisodeSim(cfg, controller=probe)
    while not sim.physics_step():
        pass
    result = sim.result()
    print(f"{a.scenario} / {a.object}: fell {result.fell}")
    rows = np.array(probe.rows)
    after = rows[:, 0] > a.settle
    ft = rows[after, 1:4]
    for i, reg in enumerate(regs):
        est = rows[after, 4 + 5 * i:7 + 5 * i]
        torso = rows[after, 7 + 5 * i:9 + 5 * i]
        rms = np.sqrt(((est - ft) ** 2).mean(axis=0))
        print(f"torso weight {reg:g}: net hand force error RMS x y z {np.round(rms, 2)} N; "
              f"mean torso force estimate x y {np.round(torso.mean(axis=0), 1)} N")
    return 0


if __name__ == "__main__":
    sys.exit(main())
