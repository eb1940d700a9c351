"""Edits of a PlaCo footstep plan at a replan: the swing landing moved by the capture-point error,
and lateral steps kept apart (docs/wbc-balance.md, "Step location adaptation", "Lateral steps").

`supports` is PlaCo's list (`WalkPatternGenerator.replan_supports` or
`FootstepsPlanner.make_supports`), edited in place and by index: a slice of PlaCo's vector is a
copy. World frame, horizontal plane, metres.
"""

from __future__ import annotations

import numpy as np
import placo

from hybrid_cola.controllers.wbc.config import WalkConfig
from hybrid_cola.mathutil import yaw_of

LEFT, RIGHT = placo.HumanoidRobot_Side.left, placo.HumanoidRobot_Side.right


def outward_xy(yaw_rad: float, left: bool) -> np.ndarray:
    """Unit vector (2,) sideways out of a foot frame of heading `yaw_rad`: its +y for the left
    foot's side, -y for the right's."""
    return np.array([-np.sin(yaw_rad), np.cos(yaw_rad)]) * (1.0 if left else -1.0)


def swing_landing_offset(error_world_xy: np.ndarray, T_world_stance: np.ndarray, T_world_landing: np.ndarray,
                         landing_is_left: bool, wc: WalkConfig) -> np.ndarray:
    """World-frame shift (2,) m of a swing's landing for a capture-point error (2,) m at a replan:
    `landing_offset_xy` with `wc.swing_dcm_gain`, `wc.swing_dcm_deadband_m`, `wc.swing_dcm_max_m`."""
    return landing_offset_xy(error_world_xy, T_world_stance, T_world_landing, landing_is_left, wc.swing_dcm_gain,
                             wc.swing_dcm_deadband_m, wc.swing_dcm_max_m, wc.min_feet_spacing_m)


def landing_offset_xy(error_world_xy: np.ndarray, T_world_stance: np.ndarray, T_world_landing: np.ndarray,
                      landing_is_left: bool, gain: float, deadband_m: float, max_m: float,
                      min_feet_spacing_m: float) -> np.ndarray:
    """World-frame shift (2,) m of a landing (4, 4) for an error (2,) m: `gain` x the error less
    `deadband_m` of its norm, at most `max_m` long, and shortened so that the landing stays at
    least `min_feet_spacing_m` to its side of the stance foot (4, 4) (stance heading frame).
    """
    e = np.asarray(error_world_xy, dtype=float)
    norm = float(np.linalg.norm(e))
    if norm <= deadband_m:
        return np.zeros(2)
    shift = e * (gain * (norm - deadband_m) / norm)
    n_shift = float(np.linalg.norm(shift))
    if n_shift > max_m:
        shift *= max_m / n_shift
    lateral_dir = outward_xy(yaw_of(T_world_stance), landing_is_left)
    lateral_m = float(np.dot(np.asarray(T_world_landing[:2, 3]) - T_world_stance[:2, 3], lateral_dir))
    inward_m = -float(np.dot(shift, lateral_dir))
    room_m = max(lateral_m - min_feet_spacing_m, 0.0)
    if inward_m > room_m:
        shift += (inward_m - room_m) * lateral_dir
    return shift


def shift_swing_landing(supports, error_world_xy: np.ndarray, wc: WalkConfig) -> None:
    """Move the landing of the swing in progress, and every support after it, by
    `swing_landing_offset` (supports[0]: the current single support, [1]: the double support of
    the landing; anything else is left alone)."""
    if len(supports) < 2 or supports[0].is_both() or not supports[1].is_both():
        return
    stance_side = supports[0].side()
    T_stance = np.array(supports[0].footstep_frame(stance_side))
    footsteps = supports[1].footsteps
    k = next(i for i, f in enumerate(footsteps) if f.side != stance_side)
    T_landing = np.array(footsteps[k].frame)
    shift = swing_landing_offset(error_world_xy, T_stance, T_landing, footsteps[k].side == LEFT, wc)
    if not np.any(shift):
        return
    T_landing[:2, 3] += shift
    footsteps[k].frame = T_landing
    supports[1].footsteps = footsteps
    for i in range(2, len(supports)):
        supports[i].apply_offset(shift)


def keep_feet_apart(supports, wc: WalkConfig) -> None:
    """Push every planned footstep that lands closer than `wc.min_feet_spacing_m` sideways to the
    footstep before it (the other foot, in that foot's heading frame) outwards, alone (the feet of
    supports[0] stay).

    PlaCo's repetitive planner places a lateral step of dy at spacing + |dy| and spacing - |dy|
    alternately; near its dy limit the inner one nearly touches the stance foot. Pushed out, the
    trailing foot stands wider, the next leading step, placed by PlaCo, keeps its place: the
    commanded lateral speed is kept.
    """
    min_m = wc.min_feet_spacing_m
    last: dict = {}  # side -> (x, y, yaw) of the latest footstep, after its push
    pushed: dict = {}  # (side, x, y) as planned -> its push (2,)
    for f in supports[0].footsteps:
        T = np.array(f.frame)
        last[f.side] = (T[0, 3], T[1, 3], yaw_of(T))
        pushed[(f.side, round(T[0, 3], 9), round(T[1, 3], 9))] = np.zeros(2)
    for i in range(1, len(supports)):
        support = supports[i]
        footsteps = support.footsteps
        changed = False
        for f in footsteps:
            T = np.array(f.frame)
            key = (f.side, round(T[0, 3], 9), round(T[1, 3], 9))
            if key not in pushed:
                push = np.zeros(2)
                other = RIGHT if f.side == LEFT else LEFT
                if other in last:
                    ox, oy, oyaw = last[other]
                    outward = outward_xy(oyaw, f.side == LEFT)
                    lateral = float(np.dot(T[:2, 3] - np.array([ox, oy]), outward))
                    if lateral < min_m:
                        push = (min_m - lateral) * outward
                pushed[key] = push
                last[f.side] = (T[0, 3] + push[0], T[1, 3] + push[1], yaw_of(T))
            if np.any(pushed[key]):
                T[:2, 3] += pushed[key]
                f.frame = T
                changed = True
        if changed:
            support.footsteps = footsteps
