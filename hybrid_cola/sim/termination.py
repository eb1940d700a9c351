"""How an episode ends early: a fall, a dropped object, or a diverged simulation.

`FallCriteria` holds the thresholds and `fall_reason` checks them on the current state;
`CheckedStepper` steps MuJoCo and reports a divergence, which MuJoCo itself hides.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from hybrid_cola.mathutil import clamp
from hybrid_cola.sim import scene as scene_mod
from hybrid_cola.sim import scene_state


@dataclass(frozen=True)
class FallCriteria:
    """An episode ends as a fall when any of these is crossed."""

    min_pelvis_height_m: float = 0.3  # above the ground below the pelvis
    max_tilt_deg: float = 45.0
    max_grasp_error_m: float = 0.15  # hand to grasp point: the object is dropped
    min_object_end_height_m: float = 0.15


def fall_reason(scene: scene_mod.Scene, falls: FallCriteria, has_object: bool,
                object_state: Callable[[], scene_state.ObjectState]) -> str | None:
    """Why the episode ends at the current state ("fell: ...", "object dropped: ...", "diverged: ..."),
    or None. object_state: the object's state of the current physics step (read only with an object)."""
    d, f = scene.data, falls
    # a sum is finite exactly when every entry is (a MuJoCo state stays far below the float range)
    if not (math.isfinite(d.qpos.sum()) and math.isfinite(d.qvel.sum())):
        return "diverged: NaN/inf in the state"
    x, _, z, qw, qx, qy, qz = d.qpos[:7].tolist()
    ground = scene_mod.terrain_height_m(scene.config, x)
    if z - ground < f.min_pelvis_height_m:
        return f"fell: pelvis below {f.min_pelvis_height_m} m"
    R22 = qw * qw - qx * qx - qy * qy + qz * qz  # R[2, 2] of the (unit) root quaternion
    tilt = math.degrees(math.acos(clamp(R22, -1.0, 1.0)))
    if tilt > f.max_tilt_deg:
        return f"fell: torso tilt {tilt:.0f} deg above {f.max_tilt_deg:.0f} deg"
    if has_object:
        mujoco.mj_kinematics(scene.model, d)
        err_m = float(scene_state.grasp_error_m(scene).max())
        if err_m > f.max_grasp_error_m:
            return f"object dropped: grasp error {err_m:.2f} m"
        ends = object_state()
        low = min(ends.pos_robot_end_world_m[2], ends.pos_partner_end_world_m[2]) - ground
        if low < f.min_object_end_height_m:
            return "object dropped: an end below 0.15 m"
    return None


# MuJoCo's instability warnings: mj_step found NaN, inf or a value above mjMAXVAL (1e10) in the state
# or the accelerations, warned on stderr and (auto-reset) reset mjData to the model's initial state.
_DIVERGENCE_WARNINGS = (
    (int(mujoco.mjtWarning.mjWARN_BADQACC), "bad QACC", "DOF"),
    (int(mujoco.mjtWarning.mjWARN_BADQVEL), "bad QVEL", "DOF"),
    (int(mujoco.mjtWarning.mjWARN_BADQPOS), "bad QPOS", "qpos"),
)


class CheckedStepper:
    """`mj_step` that reports a diverged simulation, which MuJoCo itself hides by resetting the state.

    On NaN / inf / huge values in qpos, qvel or qacc, mj_step warns, resets mjData (time, qpos,
    qvel, ctrl) and goes on: the state stays finite, so a NaN check on it never fires. `step()`
    compares MuJoCo's warning counters (`data.warning[...].number`) and the clock before and after
    the step: a counter that went up, or a clock that went back (a reset, which clears the counters
    before it counts the culprit), is a divergence.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model, self.data = model, data
        self._counts = data.warning.number  # (mjNWARNING,) int view into mjData, read twice per step

    def step(self) -> str | None:
        """One `mj_step`. Returns None, or "diverged: MuJoCo bad QACC at DOF 10 (left_ankle_pitch_joint)"-like."""
        d = self.data
        before, t0_s = self._counts.tolist(), d.time
        mujoco.mj_step(self.model, d)
        after = self._counts.tolist()
        if after == before and d.time > t0_s:
            return None
        reset = d.time <= t0_s  # mjData was reset: its counters are zero but the culprit's (1)
        for index, name, what in _DIVERGENCE_WARNINGS:
            if after[index] > before[index] or (reset and after[index] > 0):
                return f"diverged: MuJoCo {name} at {what} {self._where(index, what)}"
        if reset:
            return "diverged: MuJoCo reset the simulation (unstable)"
        return None  # another warning (e.g. too many contacts): not a divergence

    def _where(self, index: int, what: str) -> str:
        """Index of the bad entry, with its joint's name where it has one: "10 (left_knee_joint)"."""
        i = int(self.data.warning[index].lastinfo)
        m = self.model
        if what == "DOF" and 0 <= i < m.nv:
            joint = int(m.dof_jntid[i])
        elif what == "qpos" and 0 <= i < m.nq:
            joint = int(np.searchsorted(m.jnt_qposadr, i, side="right")) - 1
        else:
            return str(i)
        name = m.joint(joint).name
        return f"{i} ({name})" if name else str(i)
