"""Cost of the hot call sites of a policy step (microseconds per call), in one or more source trees.

    nice -n 10 python scripts/perf_calls.py /work/wt_perfbase [/work/main ...] [--rounds 5]

Each tree runs in a fresh subprocess with PYTHONPATH=<tree> (alternating, `--rounds` times): it
steps one training env (`CollabEnv`, seed 0) for 60 policy steps into a carry, then times each
call site on that state in process CPU time (best of 5 repeats of N calls: CPU time, unlike wall
time, leaves out the time other processes on a shared machine hold the core). Sites
that change the state (the controller, the WBC tick, the MuJoCo step) are timed on a copy of the
env made for them. Prints each site's median over rounds per tree and its ratio to tree 1's.
Sites missing in a tree print "-".
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

CHILD = r"""
import json, sys, time, timeit
import mujoco
import numpy as np
from hybrid_cola.learning.env import CollabEnv, CollabEnvConfig, reward_inputs, safe_total_reward
from hybrid_cola.learning.residual import ACTION_DIM
from hybrid_cola.sim import scene_state

def make_env():
    env = CollabEnv(CollabEnvConfig(seed=0, random_fraction=0.0, carry_scenarios=("straight",), objects=("box",)))
    env.reset(0)
    rng = np.random.default_rng(0)
    for _ in range(60):
        env.step(0.1 * rng.standard_normal(ACTION_DIM))
    return env

env = make_env()
sim = env.sim
t = sim.t_s
ref = sim.partner_reference(t)
a = np.full(ACTION_DIM, 0.05)
proprio = sim.proprioception(t)
def stepping(step):
    # a call that moves the state on: timed on its own env, which it advances
    e = make_env()
    return lambda: step(e)

sites = {
    "CollabEnv.step (4 physics steps, 2 WBC ticks)": (stepping(lambda e: e.step(a)), 100),
    "EpisodeSim.physics_step x2 (one tick, one between)": (stepping(lambda e: (e.sim.physics_step(), e.sim.physics_step())), 100),
    "mujoco.mj_step": (stepping(lambda e: mujoco.mj_step(e.sim.scene.model, e.sim.scene.data)), 300),
    "HandWrenchEstimator.update": (stepping(lambda e: e.controller.source.estimator.update(proprio)), 300),
    "RobotSensors.proprioception": (lambda: sim.proprioception(t), 2000),
    "RobotSensors.foot_forces_N": (lambda: sim.sensors.foot_forces_N(), 2000),
    "RobotSensors.hand_wrench_world": (lambda: sim.sensors.hand_wrench_world(), 2000),
    "scene_state.object_state": (lambda: scene_state.object_state(sim.scene), 2000),
    "scene_state.partner_state": (lambda: scene_state.partner_state(sim.scene), 2000),
    "PartnerController.step": (lambda: sim.partner.step(ref, scene_state.partner_state(sim.scene)), 2000),
    "Scenario.reference": (lambda: sim.scenario.reference(t + 1e-3), 2000),
    "EpisodeSim.goal_command": (lambda: sim.goal_command(t, ref), 2000),
    "EpisodeSim.failure": (lambda: sim.failure(), 1000),
    "EpisodeSim.privileged": (lambda: sim.privileged(ref), 2000),
    "CollabEnv._observe": (stepping(lambda e: e._observe()), 300),
    "reward_inputs + safe_total_reward": (lambda: safe_total_reward(reward_inputs(sim, ref, a, a, env.joint_lower_rad,
                                          env.joint_upper_rad, False), env.cfg.rewards), 1000),
}
out = {}
for name, spec in sites.items():
    f, n = spec
    try:
        f()
    except Exception:  # a site this tree lacks
        out[name] = None
        continue
    out[name] = min(timeit.repeat(f, number=n, repeat=5, timer=time.process_time)) / n * 1e6
print(json.dumps(out))
"""


def run_tree(tree: Path) -> dict[str, float | None]:
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, check=True, capture_output=True, text=True,
                         cwd=str(tree)).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trees", nargs="+", type=Path, help="a reference tree, then the trees to compare with it")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args(argv)
    runs: list[list[dict]] = [[] for _ in args.trees]
    for k in range(args.rounds):
        order = list(range(len(args.trees)))
        for i in order if k % 2 == 0 else order[::-1]:
            runs[i].append(run_tree(args.trees[i]))
    names = list(runs[0][0])
    print("trees: " + ", ".join(f"{i + 1} = {t}" for i, t in enumerate(args.trees)))
    print(f"{'call site (CPU us per call, median of rounds)':55s} "
          + " ".join(f"{'tree ' + str(i + 1):>9s}" for i in range(len(args.trees)))
          + ("   ratios to tree 1" if len(args.trees) > 1 else ""))
    for name in names:
        med = []
        for r in runs:
            vals = [x[name] for x in r if x.get(name) is not None]
            med.append(float(np.median(vals)) if vals else None)
        cells = " ".join(f"{m:9.1f}" if m is not None else f"{'-':>9s}" for m in med)
        ratios = " ".join(f"{m / med[0]:5.2f}" if m is not None and med[0] else "    -" for m in med[1:])
        print(f"{name:55s} {cells}   {ratios}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
