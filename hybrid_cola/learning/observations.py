"""Observation terms and their history buffers.

Per frame (one policy step, 50 Hz):
- `proprio_frame`: joint positions relative to the nominal posture (29), joint velocities (29),
  gravity in the root frame (3), root angular velocity (3), previous actions (33), goal command
  (4), the proprioceptive hand-force estimate of both hands in the heading frame (left xyz,
  right xyz: 6; the generalised-momentum observer the WBC already runs on the commanded torques
  and joint states, `force_estimation`) -> 107 numbers. This is all the student may see. The force
  estimate is proprioceptive (no wrist sensor); it is given explicitly because the torque-level
  WBC holds the hands stiffly, so the partner's pull barely shows in the joint positions.
- `privileged_frame`: object position and velocity in the robot's heading frame (3 + 3), object
  orientation (the first two columns of R_heading_object, 6), angular velocity (3), mass (1),
  the partner's command (vx, vy, wz, end height: 4), the partner's true horizontal force on the
  object (heading frame, 2) -> 22 numbers (teacher and critic only).

`History` keeps the last `length` frames, oldest first, newest last, flattened; a reset fills the
whole history with the first frame (so a new episode does not start with zeros).
"""

from __future__ import annotations

import numpy as np

from hybrid_cola.controllers.admittance import heading_yaw_rad

PROPRIO_FRAME_DIM = 29 + 29 + 3 + 3 + 33 + 4 + 6
PRIVILEGED_FRAME_DIM = 3 + 3 + 6 + 3 + 1 + 4 + 2
_PROPRIO_PART_SIZES = (29, 29, 3, 3, 33, 4, 6)
STUDENT_HISTORY = 25  # frames of the student's history (the shipped students')
TEACHER_HISTORY = 10  # frames of the teacher's and the critic's history


def heading_rotation(yaw_rad: float) -> np.ndarray:
    """R_world_heading (3, 3): rotation about z by the root yaw."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def proprio_frame(joint_pos_rel_rad: np.ndarray, joint_vel_radps: np.ndarray, gravity_root: np.ndarray,
                  gyro_root_radps: np.ndarray, previous_action: np.ndarray, goal_command: np.ndarray,
                  hand_force_heading_N: np.ndarray) -> np.ndarray:
    """One proprioceptive frame, shape (PROPRIO_FRAME_DIM,) = (107,); hand_force_heading_N (6,) [left, right]."""
    parts = (joint_pos_rel_rad, joint_vel_radps, gravity_root, gyro_root_radps, previous_action, goal_command,
             hand_force_heading_N)
    for part, size in zip(parts, _PROPRIO_PART_SIZES):
        shape = part.shape if isinstance(part, np.ndarray) else np.shape(part)
        if shape != (size,):
            raise ValueError(f"proprio_frame: expected a ({size},) part, got shape {shape}")
    return np.concatenate(parts, dtype=np.float32, casting="unsafe")  # each value rounded to float32


def privileged_frame(object_pos_world_m: np.ndarray, object_vel_world_mps: np.ndarray, R_world_object: np.ndarray,
                     object_angvel_world_radps: np.ndarray, object_mass_kg: float, partner_command: np.ndarray,
                     root_pos_world_m: np.ndarray, root_yaw_rad: float,
                     partner_force_world_N: np.ndarray = np.zeros(3)) -> np.ndarray:
    """One privileged frame, shape (PRIVILEGED_FRAME_DIM,) = (22,), expressed in the robot's heading frame."""
    R_hw = heading_rotation(root_yaw_rad).T  # world -> heading
    R_wo = np.asarray(R_world_object, float)
    # the world vectors as the columns of one (3, 6) matrix: one rotation into the heading frame
    world = np.empty((3, 6))
    world[:, 0] = np.asarray(object_pos_world_m, float) - np.asarray(root_pos_world_m, float)
    world[:, 1] = object_vel_world_mps
    world[:, 2:4] = R_wo[:, :2]
    world[:, 4] = object_angvel_world_radps
    world[:, 5] = partner_force_world_N
    h = R_hw @ world
    out = np.empty(PRIVILEGED_FRAME_DIM, dtype=np.float32)
    out[0:3], out[3:6], out[6:9], out[9:12], out[12:15] = h[:, 0], h[:, 1], h[:, 2], h[:, 3], h[:, 4]
    out[15] = object_mass_kg
    out[16:20] = partner_command
    out[20:22] = h[:2, 5]
    return out


def frame_dim(group: str) -> int:
    """Numbers per frame of an observation group: student PROPRIO_FRAME_DIM, teacher / critic + PRIVILEGED_FRAME_DIM."""
    return PROPRIO_FRAME_DIM + (0 if group == "student" else PRIVILEGED_FRAME_DIM)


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
        if not np.isfinite(frame).all():
            raise ValueError("History: frame contains NaN or inf")
        return frame


# -- frames from the controller interface's typed observations ----------------------------------------
# The training env and the deployed policy controllers build their frames with these two functions from
# the same `controllers.base.Proprioception` / `Privileged` objects, so that what a policy sees in
# training is exactly what it sees in `hybrid-cola run` / `bench`.
def hand_force_heading(hand_wrench_world: dict[str, np.ndarray] | None, root_yaw_rad: float) -> np.ndarray:
    """[left force, right force] (6,) in the heading frame from side -> (6,) world wrenches (None: zeros)."""
    if hand_wrench_world is None:
        return np.zeros(6)
    forces = np.empty((3, 2))  # columns: left, right force (world)
    forces[:, 0] = hand_wrench_world["left"][:3]
    forces[:, 1] = hand_wrench_world["right"][:3]
    return (heading_rotation(root_yaw_rad).T @ forces).T.reshape(6)


def proprio_frame_from(proprio, nominal_joint_pos_rad: np.ndarray, previous_action: np.ndarray,
                       goal_command: np.ndarray, hand_wrench_world: dict[str, np.ndarray] | None = None) -> np.ndarray:
    """`proprio_frame` of a `Proprioception`: joint positions relative to `nominal_joint_pos_rad` (29,).

    previous_action: (33,) the policy action applied since the last policy step (clipped, unscaled);
    goal_command: (4,) [vx, vy, wz, root height] the policy is given (zero velocity for a follower);
    hand_wrench_world: side -> (6,) the proprioceptive hand-wrench estimate (world frame; None: zeros).
    Returns (PROPRIO_FRAME_DIM,) float32.
    """
    yaw = heading_yaw_rad(proprio.quat_world_root_wxyz)
    return proprio_frame(np.asarray(proprio.joint_pos_rad, float) - nominal_joint_pos_rad, proprio.joint_vel_radps,
                         proprio.gravity_root, proprio.gyro_root_radps, previous_action, goal_command,
                         hand_force_heading(hand_wrench_world, yaw))


def privileged_frame_from(proprio, privileged) -> np.ndarray:
    """`privileged_frame` of a `Privileged` seen from the root of a `Proprioception`.

    The partner command is [vx, vy (object heading frame, m/s), yaw rate (rad/s), end height (m)].
    `privileged` None (no object) gives zeros. Returns (PRIVILEGED_FRAME_DIM,) float32.
    """
    if privileged is None:
        return np.zeros(PRIVILEGED_FRAME_DIM, dtype=np.float32)
    command = np.array([privileged.partner_vel_cmd_object_mps[0], privileged.partner_vel_cmd_object_mps[1],
                        privileged.partner_yaw_rate_cmd_radps, privileged.partner_end_height_cmd_m])
    base_pos = proprio.base_pos_world_m if privileged.robot_base_pos_world_m is None else privileged.robot_base_pos_world_m
    quat = proprio.quat_world_root_wxyz if privileged.robot_quat_world_wxyz is None else privileged.robot_quat_world_wxyz
    return privileged_frame(privileged.object_pos_world_m, privileged.object_vel_world_mps, privileged.object_rot_world,
                            privileged.object_angvel_world_radps, privileged.object_mass_kg, command,
                            base_pos, heading_yaw_rad(quat), privileged.partner_force_world_N)


OBS_GROUPS = ("student", "teacher", "critic")


class PolicyObserver:
    """The observation groups of one policy, one frame per policy step, with their histories.

    `student` = proprio frames, history `student_history` (STUDENT_HISTORY = 25); `teacher` = `critic` =
    [proprio frame, privileged frame], history `teacher_history` (TEACHER_HISTORY = 10). `observe`
    pushes one frame (the first call after `reset` fills the history) and returns group -> flat
    (length * frame_dim,) float32, oldest frame first. `groups` limits what is computed (a deployed
    student needs no privileged frame).
    """

    def __init__(self, nominal_joint_pos_rad: np.ndarray, student_history: int = STUDENT_HISTORY,
                 teacher_history: int = TEACHER_HISTORY,
                 groups: tuple[str, ...] = OBS_GROUPS):
        unknown = set(groups) - set(OBS_GROUPS)
        if unknown or not groups:
            raise ValueError(f"PolicyObserver.groups must be a non-empty subset of {OBS_GROUPS}, got {groups}")
        self.nominal_joint_pos_rad = np.asarray(nominal_joint_pos_rad, dtype=float).copy()
        self.groups = tuple(groups)
        self.student = History(PROPRIO_FRAME_DIM, student_history)
        self.teacher = History(PROPRIO_FRAME_DIM + PRIVILEGED_FRAME_DIM, teacher_history)
        self._fresh = True

    @property
    def dims(self) -> dict[str, int]:
        """group -> flat observation size."""
        d_student = self.student.length * self.student.frame_dim
        d_teacher = self.teacher.length * self.teacher.frame_dim
        return {g: d_student if g == "student" else d_teacher for g in self.groups}

    def reset(self) -> None:
        """Forget the history: the next `observe` fills it with its frame."""
        self._fresh = True

    def observe(self, proprio, privileged, previous_action: np.ndarray, goal_command: np.ndarray,
                hand_wrench_world: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Push the frame of one policy step; group -> flat history (float32).

        hand_wrench_world: the controller's latest proprioceptive hand-wrench estimate (None: zeros).
        """
        p = proprio_frame_from(proprio, self.nominal_joint_pos_rad, previous_action, goal_command, hand_wrench_world)
        add = (lambda h, f: h.reset(f)) if self._fresh else (lambda h, f: h.push(f))
        self._fresh = False
        out = {}
        if "student" in self.groups:
            add(self.student, p)
            out["student"] = self.student.flat()
        if "teacher" in self.groups or "critic" in self.groups:
            add(self.teacher, np.concatenate([p, privileged_frame_from(proprio, privileged)]))
            flat = self.teacher.flat()
            for g in ("teacher", "critic"):
                if g in self.groups:
                    out[g] = flat
        return out
