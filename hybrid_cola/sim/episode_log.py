"""The episode log: one row of named values every `EpisodeConfig.log_dt_s`, arrays at the end.

Keys (T rows): t_s, vel_robot_xy_world_mps (T, 2), yaw_rate_robot_radps, root_height_m,
base_pos_world_m (T, 3), cmd_heading (T, 4), force_disturbance_world_N (T, 3),
vel_ref_xy_world_mps (T, 2), yaw_rate_ref_radps; with an object or a disturbance
force_hands_ft_world_N (T, 3) (and force_estimate_error_N for a controller with a hand-force
estimate); with an object end_height_partner_m, end_height_robot_m, force_partner_xy_N (T, 2),
force_partner_z_N, partner_pos_world_m (T, 3). `sim.scoring` scores it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hybrid_cola.mathutil import yaw_rotation_2d
from hybrid_cola.robots.g1 import SIDES
from hybrid_cola.robots.models import quat_wxyz_to_matrix
from hybrid_cola.types import RobotCommand


def reference_velocity_world_mps(vel_xy_object_mps: np.ndarray, yaw_rate_radps: float, object_yaw_rad: float,
                                 root_xy_world_m: np.ndarray, partner_end_xy_world_m: np.ndarray) -> np.ndarray:
    """The partner's commanded motion carried rigidly to the robot's root, world frame (2,) m/s.

    v_ref = R(object yaw) v_cmd,object + w x (p_root - p_partner_end): the reference of the
    velocity metric (the object point under the pelvis) and of the learning env's reward.
    """
    r = np.asarray(root_xy_world_m, float) - np.asarray(partner_end_xy_world_m, float)
    return yaw_rotation_2d(object_yaw_rad) @ np.asarray(vel_xy_object_mps, float) + yaw_rate_radps * np.array([-r[1], r[0]])


def log_row(sim: Any, t_s: float, goal: RobotCommand) -> dict[str, Any]:
    """The log row of an `EpisodeSim` at time t_s, with the goal command of that tick."""
    d = sim.scene.data
    R = quat_wxyz_to_matrix(d.qpos[3:7])
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    row = {
        "t_s": t_s,
        "vel_robot_xy_world_mps": d.qvel[0:2].copy(),
        "yaw_rate_robot_radps": float((R @ d.qvel[3:6])[2]),
        "root_height_m": float(d.qpos[2]),
        "base_pos_world_m": d.qpos[0:3].copy(),
        "cmd_heading": goal.as_array(),
        "force_disturbance_world_N": np.zeros(3) if sim.disturbance is None else sim.disturbance.force_N(t_s),
    }
    if sim.has_object or sim.disturbance is not None:
        hands = sim.sensors.hand_wrench_world()
        row["force_hands_ft_world_N"] = hands["left"][:3] + hands["right"][:3]
        estimate = getattr(sim.controller, "last_estimate_world", None)
        if estimate is not None:
            # the controller's hand-force estimate against the simulated wrist F/T (net force of both hands)
            err = sum(np.asarray(estimate[s][:3], float) - hands[s][:3] for s in SIDES)
            row["force_estimate_error_N"] = float(np.linalg.norm(err))
    if sim.has_object:
        ref = sim.partner_reference(t_s)
        obj = sim.object_state()
        row["vel_ref_xy_world_mps"] = reference_velocity_world_mps(
            ref.vel_xy_object_mps, ref.yaw_rate_radps, obj.yaw_rad, d.qpos[0:2], obj.pos_partner_end_world_m[:2])
        row["yaw_rate_ref_radps"] = ref.yaw_rate_radps
        row["end_height_partner_m"] = float(obj.pos_partner_end_world_m[2])
        row["end_height_robot_m"] = float(obj.pos_robot_end_world_m[2])
        row["force_partner_xy_N"] = sim.last_partner_force[:2].copy()
        row["force_partner_z_N"] = float(sim.last_partner_force[2])
        row["partner_pos_world_m"] = obj.pos_partner_end_world_m.copy()
    else:
        row["vel_ref_xy_world_mps"] = yaw_rotation_2d(yaw) @ goal.as_array()[:2]
        row["yaw_rate_ref_radps"] = goal.wz_radps
    return row


class EpisodeLog:
    """Rows appended one at a time (`append`), handed out as arrays (`arrays`)."""

    def __init__(self) -> None:
        self.columns: dict[str, list] = {}

    def append(self, row: dict[str, Any]) -> None:
        for k, v in row.items():
            self.columns.setdefault(k, []).append(v)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.columns.items()}
