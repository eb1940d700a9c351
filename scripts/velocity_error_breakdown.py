"""Where a walk suite's velocity error comes from: `wbc` episodes of `walk` / `walk-wide`, their
gait-averaged error split by what the command did and by axis, and the error against a delayed
reference (how far the robot trails the command).

    python scripts/velocity_error_breakdown.py --suite walk-wide --seeds 200 232
    python scripts/velocity_error_breakdown.py --suite walk-wide --seeds 200 232 --wbc '{"command_preview": {"lead_s": 0.0}}'

Prints, over the samples after the settling second of the episodes that did not fall:
- the mean error norm, and its share while the command ramps (any of vx, vy, wz changing);
- the mean error along and across the robot's heading, by commanded vx and by |vy|;
- the mean norm of v_robot(t) - v_ref(t - lag) for lags 0..1 s: the lag where it is least is
  how long the robot trails the command.
Velocities are gait-averaged as the bench's `lin_vel_err_mps` (`EpisodeConfig.velocity_window_s`).
--wbc: JSON `WBCConfig` overrides, nested for its parts ({"walk": {...}}, {"command_preview": {...}}).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from multiprocessing import get_context

import numpy as np

from hybrid_cola.overrides import with_overrides

LAGS_S = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 1.0)


def episode(args: tuple) -> dict | None:
    """The gait-averaged world-frame velocities and heading-frame errors of one episode (None: it fell)."""
    suite, seed, state, wbc_overrides = args
    from hybrid_cola.bench.suites import make_suite
    from hybrid_cola.sim.episode import EpisodeSim
    from hybrid_cola.sim.scoring import gait_window_samples, moving_average

    cfg = make_suite(suite, controllers=["wbc"], episodes=1, seed=seed)[0]
    cfg = replace(cfg, state=state, wbc=with_overrides(cfg.wbc, wbc_overrides))
    result = EpisodeSim(cfg).run()
    if result.fell:
        return None
    log = result.log
    window = gait_window_samples(cfg.velocity_window_s, cfg.log_dt_s)
    v_robot = moving_average(log["vel_robot_xy_world_mps"], window)
    v_ref = moving_average(log["vel_ref_xy_world_mps"], window)
    cmd = log["cmd_heading"][:, :3]
    # heading from the reference: v_ref_world = R(yaw) cmd_xy
    yaw = (np.arctan2(log["vel_ref_xy_world_mps"][:, 1], log["vel_ref_xy_world_mps"][:, 0])
           - np.arctan2(cmd[:, 1], cmd[:, 0]))
    err = v_robot - v_ref
    c, s = np.cos(yaw), np.sin(yaw)
    err_heading = np.stack([c * err[:, 0] + s * err[:, 1], -s * err[:, 0] + c * err[:, 1]], axis=1)
    ramping = np.r_[False, np.abs(np.diff(cmd, axis=0)).max(axis=1) / cfg.log_dt_s > 0.05]
    start = int(np.ceil(cfg.settle_s / cfg.log_dt_s))
    return {"v_robot": v_robot[start:], "v_ref": v_ref[start:], "err_heading": err_heading[start:],
            "ramping": ramping[start:], "cmd": moving_average(cmd, window)[start:], "dt_s": cfg.log_dt_s}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", choices=("walk", "walk-wide"), default="walk-wide")
    ap.add_argument("--seeds", type=int, nargs=2, metavar=("FIRST", "END"), default=(200, 232))
    ap.add_argument("--state", choices=("estimated", "true"), default="estimated")
    ap.add_argument("--wbc", default="{}", help="JSON WBCConfig overrides, nested for its parts")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    try:
        overrides = json.loads(a.wbc)
        if not isinstance(overrides, dict):
            raise ValueError("not a JSON object")
        from hybrid_cola.controllers.wbc.config import WBCConfig
        with_overrides(WBCConfig(), overrides)
    except (ValueError, TypeError) as exc:
        ap.error(f"--wbc: {exc}")
    if a.seeds[1] <= a.seeds[0] or a.workers < 1:
        ap.error("--seeds: need FIRST < END; --workers: need >= 1")
    jobs = [(a.suite, seed, a.state, overrides) for seed in range(*a.seeds)]
    with get_context("spawn").Pool(a.workers) as pool:
        runs = pool.map(episode, jobs)
    kept = [r for r in runs if r is not None]
    print(f"{a.suite} seeds {a.seeds[0]}-{a.seeds[1] - 1}, {a.state} state, wbc {a.wbc}: {len(runs) - len(kept)} falls of {len(runs)}")
    if not kept:
        return 1
    err_h = np.concatenate([r["err_heading"] for r in kept])
    norm = np.linalg.norm(err_h, axis=1)
    ramping = np.concatenate([r["ramping"] for r in kept])
    cmd = np.concatenate([r["cmd"] for r in kept])
    print(f"mean error {norm.mean():.3f} m/s; the command ramps {ramping.mean():.0%} of the time "
          f"(error {norm[ramping].mean():.3f}, held {norm[~ramping].mean():.3f}: {norm[ramping].sum() / norm.sum():.0%} of it)")
    print(f"along the heading: mean {err_h[:, 0].mean():+.3f}, mean |.| {np.abs(err_h[:, 0]).mean():.3f}; "
          f"across: mean |.| {np.abs(err_h[:, 1]).mean():.3f} m/s")
    for lo, hi in ((-0.7, -0.3), (-0.3, 0.0), (0.0, 0.3), (0.3, 0.6), (0.6, 0.8), (0.8, 1.01)):
        m = (cmd[:, 0] >= lo) & (cmd[:, 0] < hi)
        if m.any():
            print(f"  commanded vx {lo:+.1f}..{hi:+.1f} m/s ({m.mean():4.0%}): along {err_h[m, 0].mean():+.3f}, "
                  f"|along| {np.abs(err_h[m, 0]).mean():.3f}, |across| {np.abs(err_h[m, 1]).mean():.3f}, norm {norm[m].mean():.3f}")
    for lo, hi in ((0.0, 0.1), (0.1, 0.2), (0.2, 0.31)):
        m = (np.abs(cmd[:, 1]) >= lo) & (np.abs(cmd[:, 1]) < hi)
        if m.any():
            print(f"  commanded |vy| {lo:.1f}..{hi:.1f} m/s ({m.mean():4.0%}): |across| {np.abs(err_h[m, 1]).mean():.3f}, norm {norm[m].mean():.3f}")
    for lag_s in LAGS_S:
        parts = []
        for r in kept:
            k = int(round(lag_s / r["dt_s"]))
            parts.append(np.linalg.norm(r["v_robot"][k:] - r["v_ref"][:len(r["v_ref"]) - k], axis=1))
        print(f"  lag {lag_s:.1f} s: mean |v_robot(t) - v_ref(t - lag)| {np.concatenate(parts).mean():.3f} m/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
