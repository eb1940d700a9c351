"""Observation terms and their history buffers.

Per frame (one policy step, 50 Hz):
- `proprio_frame`: joint positions relative to the nominal posture (29), joint velocities (29),
  gravity in the root frame (3), root angular velocity (3), previous actions (33), goal command
  (4) -> 101 numbers. This is all the student may see.
- `privileged_frame`: object position and velocity in the robot's heading frame (3 + 3), object
  orientation (the first two columns of R_heading_object, 6), angular velocity (3), mass (1),
  the partner's command (vx, vy, wz, end height: 4) -> 20 numbers (teacher and critic only).

`History` keeps the last `length` frames, oldest first, newest last, flattened; a reset fills the
whole history with the first frame (so a new episode does not start with zeros).
"""

from __future__ import annotations

import numpy as np

PROPRIO_FRAME_DIM = 29 + 29 + 3 + 3 + 33 + 4
PRIVILEGED_FRAME_DIM = 3 + 3 + 6 + 3 + 1 + 4


def heading_rotation(yaw_rad: float) -> np.ndarray:
    """R_world_heading (3, 3): rotation about z by the root yaw."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def proprio_frame(joint_pos_rel_rad: np.ndarray, joint_vel_radps: np.ndarray, gravity_root: np.ndarray,
                  gyro_root_radps: np.ndarray, previous_action: np.ndarray, goal_command: np.ndarray) -> np.ndarray:
    """One proprioceptive frame, shape (PROPRIO_FRAME_DIM,) = (101,)."""
    parts = (joint_pos_rel_rad, joint_vel_radps, gravity_root, gyro_root_radps, previous_action, goal_command)
    sizes = (29, 29, 3, 3, 33, 4)
    for part, size in zip(parts, sizes):
        if np.shape(part) != (size,):
            raise ValueError(f"proprio_frame: expected a ({size},) part, got shape {np.shape(part)}")
    return np.concatenate([np.asarray(p, dtype=np.float32) for p in parts])


def privileged_frame(object_pos_world_m: np.ndarray, object_vel_world_mps: np.ndarray, R_world_object: np.ndarray,
                     object_angvel_world_radps: np.ndarray, object_mass_kg: float, partner_command: np.ndarray,
                     root_pos_world_m: np.ndarray, root_yaw_rad: float) -> np.ndarray:
    """One privileged frame, shape (PRIVILEGED_FRAME_DIM,) = (20,), expressed in the robot's heading frame."""
    R_hw = heading_rotation(root_yaw_rad).T  # world -> heading
    pos = R_hw @ (np.asarray(object_pos_world_m, float) - np.asarray(root_pos_world_m, float))
    vel = R_hw @ np.asarray(object_vel_world_mps, float)
    R_ho = R_hw @ np.asarray(R_world_object, float)
    angvel = R_hw @ np.asarray(object_angvel_world_radps, float)
    return np.concatenate([pos, vel, R_ho[:, 0], R_ho[:, 1], angvel, [object_mass_kg],
                           np.asarray(partner_command, float)]).astype(np.float32)


class History:
    """Fixed-length history of frames, flattened oldest -> newest."""

    def __init__(self, frame_dim: int, length: int):
        if frame_dim < 1 or length < 1:
            raise ValueError(f"History needs frame_dim >= 1 and length >= 1, got {frame_dim}, {length}")
        self.frame_dim, self.length = frame_dim, length
        self._buf = np.zeros((length, frame_dim), dtype=np.float32)

    def reset(self, frame: np.ndarray) -> None:
        """Fill the whole history with `frame`."""
        self._buf[:] = self._check(frame)

    def push(self, frame: np.ndarray) -> None:
        """Drop the oldest frame, append `frame` as the newest."""
        self._buf[:-1] = self._buf[1:]
        self._buf[-1] = self._check(frame)

    def flat(self) -> np.ndarray:
        """(length * frame_dim,) float32, oldest frame first."""
        return self._buf.reshape(-1).copy()

    def _check(self, frame: np.ndarray) -> np.ndarray:
        frame = np.asarray(frame, dtype=np.float32)
        if frame.shape != (self.frame_dim,):
            raise ValueError(f"History: expected a frame of shape ({self.frame_dim},), got {frame.shape}")
        if not np.all(np.isfinite(frame)):
            raise ValueError("History: frame contains NaN or inf")
        return frame
