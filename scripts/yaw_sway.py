"""Where a controller's instantaneous yaw-rate error comes from, on the first N episodes of a suite.

Per controller, means over the episodes' 50 Hz samples after the settling second:
- `|w - ref|`: the instantaneous yaw-rate error (the bench's `yaw_rate_err_inst_radps`);
- `|cmd - ref|`: the yaw rate the WBC is commanded against the reference (what the controller asks);
- `sway`: |w - w_1s| with w_1s the pelvis yaw rate's 1 s moving average (the gait's yaw oscillation);
- `|w_1s - ref|`: the slow part of the error;
- `standing`: the share of samples in the WBC's standing mode; `steps`: footsteps per episode;
- `speed`: the mean commanded planar speed |(vx, vy)| (m/s), what the sway grows with.

    python scripts/yaw_sway.py --controllers admittance,student,wbc --episodes 6 [--suite collab] [--seed 1000]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from hybrid_cola.bench.suites import make_suite
from hybrid_cola.registry import make_controller
from hybrid_cola.sim.episode import EpisodeSim


def episode_yaw_terms(cfg) -> dict[str, float]:
    """The terms of the module docstring for one episode config."""
    sim = EpisodeSim(cfg, make_controller(cfg.controller))
    cmd_wz, cmd_speed, standing = [], [], []

    def record(_data, _t_s, _arrows) -> None:
        cmd = sim.wbc.applied_command
        cmd_wz.append(float(cmd[2]))
        cmd_speed.append(float(np.hypot(cmd[0], cmd[1])))
        standing.append(bool(sim.wbc.walk.standing))

    result = sim.run((record,))
    log = result.log
    dt_s = float(log["t_s"][1] - log["t_s"][0])
    k0 = int(round(cfg.settle_s / dt_s))
    w, ref = log["yaw_rate_robot_radps"][k0:], log["yaw_rate_ref_radps"][k0:]
    cmd = np.asarray(cmd_wz[k0:k0 + len(w)])
    window = max(1, int(round(1.0 / dt_s)))
    slow = np.convolve(w, np.ones(window) / window, mode="same")
    return {"|w - ref|": float(np.mean(np.abs(w - ref))), "|cmd - ref|": float(np.mean(np.abs(cmd - ref[:len(cmd)]))),
            "sway": float(np.mean(np.abs(w - slow))), "|w_1s - ref|": float(np.mean(np.abs(slow - ref))),
            "standing": float(np.mean(standing[k0:])), "steps": float(result.metrics["steps"]),
            "speed": float(np.mean(cmd_speed[k0:])),
            "fell": float(result.fell)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--controllers", default="admittance,student,wbc")
    parser.add_argument("--episodes", type=int, default=6, help="the first N episodes of the suite's cells")
    parser.add_argument("--suite", default="collab")
    parser.add_argument("--seed", type=int, default=1000)
    args = parser.parse_args()
    if args.episodes < 1:
        print("yaw_sway: error: --episodes must be >= 1", file=sys.stderr)
        return 2
    for controller in args.controllers.split(","):
        configs = make_suite(args.suite, controllers=[controller], episodes=1, seed=args.seed)[:args.episodes]
        terms = [episode_yaw_terms(cfg) for cfg in configs]
        mean = {k: float(np.mean([t[k] for t in terms])) for k in terms[0]}
        print(f"{controller:20s} n={len(terms)} " + "  ".join(f"{k} {v:.3f}" for k, v in mean.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
