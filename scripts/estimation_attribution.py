"""Which estimated quantity costs the falls: episodes on the estimated state in which the WBC is
given the simulator's true value of some parts of its input.

    python scripts/estimation_attribution.py --scenario walk-wide --seeds 200 224 --truth vel_xy
    python scripts/estimation_attribution.py --scenario walk-wide --seeds 200 224 --gains '{"com_kd": 10.0}'

--truth (any of, comma-separated; none: the plain estimated state):
  vel_xy, vel_z   the pelvis's horizontal / vertical velocity in the WBC's measured state;
  height          the pelvis height;
  foot_force      the feet's normal forces (the WBC's touchdown test);
  qp_vel          the whole linear velocity for the WBC except its step planner's capture point,
                  which stays on the estimate (vel_xy,vel_z with this: the planner's share).
--gains / --kf / --estimator / --wbc: JSON overrides of `QPGains` / `BaseKFConfig` / `StateEstimatorConfig` /
`WBCConfig` fields (nested: {"walk": {...}} for `WalkConfig`'s, {"command_preview": {...}}). The controller is `wbc`,
the suite's defaults otherwise; --state true runs the same episodes on the true state. Prints the falls, the seeds that fell, the mean estimated-velocity
RMS of the episodes that did not fall and the mean gait-averaged velocity error.

Overriding the inputs patches `EstimatedStateSource.measured_state` (and, for qp_vel, the
controller's capture point) in the worker processes: a diagnostic, not a mode of the stack.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from multiprocessing import get_context

import numpy as np

PARTS = ("vel_xy", "vel_z", "height", "foot_force", "qp_vel")


_PATCHED: list[frozenset[str]] = []  # the parts this worker process is patched for (once)


def _patch(parts: frozenset[str]) -> None:
    """Patch this process for `parts`, once: a second patch would wrap the first."""
    if _PATCHED:
        if _PATCHED[0] != parts:
            raise RuntimeError(f"worker already patched for {sorted(_PATCHED[0])}, not {sorted(parts)}")
        return
    _PATCHED.append(parts)
    from hybrid_cola.controllers.wbc import controller as wbc_controller
    from hybrid_cola.robots.models import quat_wxyz_to_matrix
    from hybrid_cola.sim import state_source

    estimated = state_source.EstimatedStateSource.measured_state
    alt_vel = {}

    def measured_state(self, t_s, hand_wrench_world):
        m = estimated(self, t_s, hand_wrench_world)
        d = self.sensors.scene.data
        q, v = m.q_pin.copy(), m.v_pin.copy()
        true_xy, true_z = bool(parts & {"vel_xy", "qp_vel"}), bool(parts & {"vel_z", "qp_vel"})
        if true_xy or true_z:  # only then: the frame round trip alone moves v by 1e-16, enough to change a fall
            R = quat_wxyz_to_matrix(q[[6, 3, 4, 5]])
            v_world = R @ v[0:3]
            if true_xy:
                v_world[0:2] = d.qvel[0:2]
            if true_z:
                v_world[2] = d.qvel[2]
            v[0:3] = R.T @ v_world
        if "qp_vel" in parts:
            alt_vel["wbc"], alt_vel["v_pin"] = self.wbc, m.v_pin.copy()
        if "height" in parts:
            q[2] = d.qpos[2]
        forces = dict(self.sensors.foot_forces_N()) if "foot_force" in parts else m.foot_force_N
        return replace(m, q_pin=q, v_pin=v, foot_force_N=forces)

    state_source.EstimatedStateSource.measured_state = measured_state
    if "qp_vel" in parts:
        capture_point = wbc_controller.capture_point_xy

        def planner_capture_point(com_m, com_vel_mps, omega):
            wbc = alt_vel.get("wbc")
            if wbc is not None:
                com_vel_mps = np.asarray(wbc.robot.com_jacobian(), dtype=float) @ alt_vel["v_pin"]
            return capture_point(com_m, com_vel_mps, omega)
        wbc_controller.capture_point_xy = planner_capture_point


def _episode(args: tuple) -> tuple:
    scenario, seed, parts, gains, kf, state, est, wbc_over = args
    from hybrid_cola.controllers.estimation.base_kf import BaseKFConfig
    from hybrid_cola.controllers.estimation.state_estimator import StateEstimatorConfig
    from hybrid_cola.controllers.wbc.config import WBCConfig
    from hybrid_cola.overrides import with_overrides
    from hybrid_cola.sim.episode import EpisodeConfig, run_episode
    if parts:
        _patch(frozenset(parts))
    wbc = with_overrides(WBCConfig(), wbc_over)
    wbc = replace(wbc, gains=replace(wbc.gains, **gains))
    cfg = EpisodeConfig(controller="wbc", scenario=scenario, object=None, seed=seed, duration_s=20.0, suite=scenario,
                        state=state, estimator=StateEstimatorConfig(kf=BaseKFConfig(**kf), **est), wbc=wbc)
    r = run_episode(cfg)
    return seed, r.fell, r.metrics.get("est_vel_rms_mps"), r.metrics.get("lin_vel_err_mps")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="walk-wide", choices=("walk", "walk-wide"))
    ap.add_argument("--seeds", type=int, nargs=2, default=(200, 224), metavar=("FIRST", "END"))
    ap.add_argument("--truth", default="", help=f"comma-separated parts of {PARTS}")
    ap.add_argument("--gains", default="{}", help="JSON QPGains overrides")
    ap.add_argument("--kf", default="{}", help="JSON BaseKFConfig overrides")
    ap.add_argument("--wbc", default="{}", help='JSON WBCConfig overrides, nested for its parts ({"walk": {...}})')
    ap.add_argument("--estimator", default="{}", help="JSON StateEstimatorConfig overrides (other than kf)")
    ap.add_argument("--state", default="estimated", choices=("estimated", "true"), help="true: for scale, no --truth")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    parts = tuple(p for p in a.truth.split(",") if p)
    unknown = set(parts) - set(PARTS)
    if unknown:
        ap.error(f"--truth: unknown part(s) {sorted(unknown)}; choose from {PARTS}")
    if parts and a.state == "true":
        ap.error("--truth needs --state estimated")
    try:
        gains, kf, est, wbc_over = json.loads(a.gains), json.loads(a.kf), json.loads(a.estimator), json.loads(a.wbc)
    except json.JSONDecodeError as exc:
        ap.error(f"--gains / --kf / --estimator / --wbc: not JSON ({exc})")
    jobs = [(a.scenario, s, parts, gains, kf, a.state, est, dict(wbc_over)) for s in range(*a.seeds)]
    with get_context("spawn").Pool(a.workers) as pool:
        rows = pool.map(_episode, jobs)
    fell = [s for s, f, _, _ in rows if f]
    ok_rms = [r for _, f, r, _ in rows if not f and r is not None]
    err = [e for _, _, _, e in rows if e is not None]
    print(f"{a.scenario} state={a.state} truth={a.truth or '-'} gains={a.gains} kf={a.kf} estimator={a.estimator} wbc={a.wbc}: falls {len(fell)}/{len(rows)} {fell}"
          f"  est_vel_rms(no fall) {np.mean(ok_rms) if ok_rms else float('nan'):.4f}"
          f"  lin_vel_err {np.mean(err) if err else float('nan'):.4f}")


if __name__ == "__main__":
    main()
