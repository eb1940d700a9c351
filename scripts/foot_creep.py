"""How fast a planted foot slides: the stance foot's velocity at its contact centroid (MuJoCo's
contacts, force-weighted), binned by control ticks since touchdown, for one suite episode and one
setting of MuJoCo's contact options.

    python scripts/foot_creep.py --suite walk-wide --seed 200 --cone pyramidal --impratio 1
    python scripts/foot_creep.py --suite walk-wide --seed 200            # the scene's defaults

A foot counts as in stance when its true normal force is above 20 N. The velocity is the
simulator's (`mj_objectVelocity` of the foot body, moved to the contact centroid), horizontal
part; the table prints its RMS and 95th percentile per bin. On the estimated state it also prints
the estimator's pelvis-velocity RMS error per horizontal axis (the bench's `est_vel_rms_mps` is 3D).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import mujoco
import numpy as np

from hybrid_cola.bench.suites import make_suite
from hybrid_cola.robots.g1 import SIDES
from hybrid_cola.robots.models import FRICTION_CONES, MujocoRobotConfig
from hybrid_cola.sim.episode import EpisodeSim

STANCE_FORCE_N = 20.0
BINS_TICKS = ((1, 3), (3, 6), (6, 12), (12, 25), (25, 10 ** 9))


def contact_centroid_velocity_mps(sim: EpisodeSim, side: str) -> np.ndarray | None:
    """Horizontal velocity (2,) m/s of the foot at its contact centroid; None in swing (normal force
    at most STANCE_FORCE_N)."""
    m, d = sim.scene.model, sim.scene.data
    body = sim.sensors.foot_bodies[side]
    f6 = np.zeros(6)
    points, forces = [], []
    for i in range(d.ncon):
        c = d.contact[i]
        if body in (m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]):
            mujoco.mj_contactForce(m, d, i, f6)
            points.append(c.pos.copy())
            forces.append(abs(f6[0]))
    total_N = float(sum(forces))
    if total_N <= STANCE_FORCE_N:
        return None
    centroid = sum(f * p for f, p in zip(forces, points)) / total_N
    twist = np.zeros(6)  # (angular, linear) at the body's frame origin, world axes
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, body, twist, 0)
    v = twist[3:] + np.cross(twist[:3], centroid - d.xpos[body])
    return v[:2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="walk-wide")
    parser.add_argument("--seed", type=int, default=200)
    parser.add_argument("--controller", default="wbc")
    parser.add_argument("--cone", choices=FRICTION_CONES, default=MujocoRobotConfig.friction_cone)
    parser.add_argument("--impratio", type=float, default=MujocoRobotConfig.impratio)
    args = parser.parse_args()
    try:
        cfg = make_suite(args.suite, [args.controller], 1, args.seed)[0]
        cfg = replace(cfg, scene=replace(cfg.scene, friction_cone=args.cone, impratio=args.impratio))
    except ValueError as exc:
        parser.error(str(exc))
    sim = EpisodeSim(cfg)
    decimation = sim.decimation
    since = {s: 0 for s in SIDES}
    speeds: dict[str, list[tuple[int, float]]] = {s: [] for s in SIDES}
    while not sim.physics_step():
        if sim.step_index % decimation:
            continue
        for s in SIDES:
            sample = contact_centroid_velocity_mps(sim, s)
            since[s] = since[s] + 1 if sample is not None else 0
            if sample is not None:
                speeds[s].append((since[s], float(np.linalg.norm(sample))))
    print(f"{args.suite} seed {args.seed} {args.controller}: cone {args.cone}, impratio {args.impratio}; "
          f"end: {sim.reason or 'no fall'}")
    for s in SIDES:
        ticks, v = (np.array(x) for x in zip(*speeds[s]))
        for lo, hi in BINS_TICKS:
            sel = (ticks >= lo) & (ticks < hi)
            if sel.any():
                print(f"  {s:5s} {lo:3d}-{min(hi, 999) - 1:3d} ticks after touchdown: n {sel.sum():5d}  "
                      f"RMS {np.sqrt(np.mean(v[sel] ** 2)):.4f} m/s  p95 {np.percentile(v[sel], 95):.4f} m/s")
    if sim.estimation_monitor is not None:
        t_s, err = sim.estimation_monitor.velocity_errors()
        err = err[t_s >= 0.5]
        print("  estimator pelvis velocity RMS error x, y (m/s), t >= 0.5 s:", np.sqrt(np.mean(err[:, :2] ** 2, axis=0)).round(4))


if __name__ == "__main__":
    main()
