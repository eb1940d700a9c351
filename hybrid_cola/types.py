"""Small value types and constants shared by every layer: commands, the partner reference, gravity.

Frames: `world` is z-up; the object's frame has x along its long axis, pointing from the robot's
end to the partner's end (the robot faces the partner, so "forward" for both is +x of the object);
the robot's heading frame is the pelvis yaw frame (x forward, z up).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY_MPS2 = 9.81  # magnitude of gravity (m/s^2): MuJoCo's default, which the scene keeps (model.opt.gravity)
# Rates: physics 200 Hz, QP WBC 100 Hz, learned policy and episode log 50 Hz.
PHYSICS_DT_S = 0.005
CONTROL_DT_S = 2 * PHYSICS_DT_S
POLICY_DT_S = 2 * CONTROL_DT_S
LOG_DT_S = POLICY_DT_S
NOMINAL_ROOT_HEIGHT_M = 0.72  # pelvis height the WBC stands and walks at by default
# What the controllers act on: the state estimator's output from the simulated sensors, or the
# simulator's true state (`sim.state_source`).
STATE_MODES = ("estimated", "true")
# Test-time ablations of a learned residual (`learning.residual`): the channel that is zeroed when applied.
RESIDUAL_ABLATIONS = ("joint-residual", "command-residual")


def check_ablation(ablate: str, label: str = "ablate") -> None:
    """ValueError starting with `label` unless `ablate` is "" (none) or one of RESIDUAL_ABLATIONS."""
    if ablate not in ("", *RESIDUAL_ABLATIONS):
        raise ValueError(f"{label} must be one of {', '.join(RESIDUAL_ABLATIONS)} or empty, got {ablate!r}")


# The roles of a learned controller, and what a policy is trained for: one role, or "unified" (both,
# told apart by the goal command: zero = follow, a command = lead), which a controller runs as one of ROLES.
ROLES = ("follower", "leader")
TRAINING_ROLES = (*ROLES, "unified")
# What a learned policy outputs (`learning.residual.action_kind`): the residual on the WBC (joint
# targets + command correction), or the WBC command alone ("goal": Explicit Goal Estimation).
ACTION_KINDS = ("residual", "goal")
# The learned policies' network kinds (`learning.networks`).
NETWORK_KINDS = ("mlp", "transformer")


@dataclass(frozen=True)
class PartnerReference:
    """What the scenario asks the partner to do at one instant.

    vel_xy_object_mps: horizontal velocity of the partner end, in the object's heading (yaw) frame.
    yaw_rate_radps: yaw rate of the object about world z.
    end_height_m: height of the partner's end of the object above the ground below it.
    """

    vel_xy_object_mps: np.ndarray
    yaw_rate_radps: float
    end_height_m: float


@dataclass(frozen=True)
class RobotCommand:
    """WBC command: velocity in the robot's heading frame, yaw rate, pelvis (root) height."""

    vx_mps: float = 0.0
    vy_mps: float = 0.0
    wz_radps: float = 0.0
    root_height_m: float = NOMINAL_ROOT_HEIGHT_M

    def as_array(self) -> np.ndarray:
        """[vx, vy, wz, root height], shape (4,)."""
        return np.array([self.vx_mps, self.vy_mps, self.wz_radps, self.root_height_m])

    @staticmethod
    def from_array(a: np.ndarray) -> RobotCommand:
        return RobotCommand(float(a[0]), float(a[1]), float(a[2]), float(a[3]))
