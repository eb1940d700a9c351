"""The residual action of the learned controllers and the controller that applies it to the QP WBC.

A policy action a (33,) in [-1, 1] (clipped) is two corrections on top of the WBC:

- a[:29]: joint-target correction dq = joint_scale_rad * a[:29] (rad), which the WBC turns into the
  torque K dq with K = 2 x effort limit per rad (0.05 rad -> up to 14 N m on the 139 N m knee);
- a[29:33]: correction of the WBC command [vx, vy, wz, root height] = goal + cmd_scale * a[29:33]
  (a QP WBC commanded zero velocity does not step because its joint targets are nudged: the
  command channel is how the policy makes it walk with the partner).

goal: the follower (COLA-F) gets the zero command (`RobotCommand()`: zero velocity, nominal root
height), the leader (COLA-L) the goal command of the episode (the partner's commanded motion as an
oracle leader would give it, `Observation.goal`). A zero action is the WBC alone with that goal. A
unified policy (`TRAINING_ROLES`) is trained on both and run as either: the goal tells it which.
The hand load the WBC is told is the proprioceptive estimate (`HandWrenchEstimator`), as for
`admittance` and `locomotion`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_cola.controllers.admittance import EstimatedWrenchSource
from hybrid_cola.controllers.base import Action, Observation
from hybrid_cola.mathutil import clip_array
from hybrid_cola.robots.g1 import NUM_JOINTS
from hybrid_cola.types import ACTION_KINDS, ROLES, TRAINING_ROLES, RobotCommand, check_ablation
from hybrid_cola.validation import is_finite_nonnegative, is_finite_positive

COMMAND_DIM = 4
ACTION_DIM = NUM_JOINTS + COMMAND_DIM

__all__ = ["ACTION_DIM", "ROLES", "TRAINING_ROLES", "action_kind", "goal_action_config", "ResidualActionConfig", "residual_command", "residual_joint_targets_rad",
           "policy_goal", "ResidualPolicyController"]


@dataclass(frozen=True)
class ResidualActionConfig:
    """Scales of the residual action (see the module docstring).

    joint_scale_rad: rad per unit action of the joint-target correction.
    cmd_scale: (vx m/s, vy m/s, wz rad/s, root height m) per unit action of the command correction.
    clip: the action is clipped to [-clip, clip] before scaling.
    """

    joint_scale_rad: float = 0.05
    cmd_scale: tuple[float, float, float, float] = (0.5, 0.3, 0.6, 0.15)  # reach the partner's 0.5 m/s and a 0.2 m squat
    clip: float = 1.0

    def __post_init__(self) -> None:
        if not is_finite_nonnegative(self.joint_scale_rad):
            raise ValueError(f"ResidualActionConfig.joint_scale_rad must be finite and >= 0, got {self.joint_scale_rad}")
        if len(self.cmd_scale) != COMMAND_DIM or not all(is_finite_nonnegative(c) for c in self.cmd_scale):
            raise ValueError(f"ResidualActionConfig.cmd_scale must be 4 finite values >= 0, got {self.cmd_scale}")
        if not is_finite_positive(self.clip):
            raise ValueError(f"ResidualActionConfig.clip must be finite and > 0, got {self.clip}")


def action_kind(cfg: ResidualActionConfig) -> str:
    """"goal" when the joint-target channel is off (joint_scale_rad 0: the policy gives the WBC
    command alone), else "residual" (`types.ACTION_KINDS`)."""
    return ACTION_KINDS[1] if cfg.joint_scale_rad == 0.0 else ACTION_KINDS[0]


def goal_action_config(cfg: ResidualActionConfig = ResidualActionConfig()) -> ResidualActionConfig:
    """`cfg` with the joint-target channel off: the action kind "goal"."""
    return ResidualActionConfig(joint_scale_rad=0.0, cmd_scale=cfg.cmd_scale, clip=cfg.clip)


def clip_action(action: np.ndarray, cfg: ResidualActionConfig) -> np.ndarray:
    """The action (33,) as float64, clipped to [-cfg.clip, cfg.clip]; ValueError on a bad shape or NaN."""
    a = np.asarray(action, dtype=float)
    if a.shape != (ACTION_DIM,):
        raise ValueError(f"residual action must have shape ({ACTION_DIM},), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError("residual action contains NaN or inf")
    return clip_array(a, -cfg.clip, cfg.clip)


def policy_goal(role: str, goal: RobotCommand) -> RobotCommand:
    """The goal the policy builds on: `RobotCommand()` for a follower, `goal` for a leader."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    return RobotCommand() if role == "follower" else goal


def residual_command(goal: RobotCommand, action: np.ndarray, cfg: ResidualActionConfig) -> RobotCommand:
    """goal + cmd_scale * action[29:33] as a RobotCommand; action (33,) already clipped."""
    a = action[NUM_JOINTS:].tolist()
    s = cfg.cmd_scale
    return RobotCommand(float(goal.vx_mps + s[0] * a[0]), float(goal.vy_mps + s[1] * a[1]),
                        float(goal.wz_radps + s[2] * a[2]), float(goal.root_height_m + s[3] * a[3]))


def residual_joint_targets_rad(action: np.ndarray, cfg: ResidualActionConfig) -> np.ndarray:
    """joint_scale_rad * action[:29] (rad), shape (29,); action already clipped."""
    return cfg.joint_scale_rad * action[:NUM_JOINTS]


class ResidualPolicyController:
    """Applies the latest policy action (set with `set_action`) at every WBC tick.

    `action` holds the clipped action (33,) (zeros after `reset`). `last_estimate_world`: side ->
    (6,) the hand-wrench estimate of the last tick (logged by the episode against the F/T sensors).
    ablate: "" or one of RESIDUAL_ABLATIONS: that channel is zeroed where the action is applied
    ("joint-residual": a[:29], "command-residual": a[29:33]); `action`, which a policy observes as
    its previous action, keeps what the policy chose.
    """

    needs_wrist_ft = False
    needs_privileged = False
    command_preview = False

    def __init__(self, role: str = "follower", cfg: ResidualActionConfig = ResidualActionConfig(),
                 name: str = "residual", ablate: str = ""):
        policy_goal(role, RobotCommand())  # validates the role
        self.name, self.role, self.cfg = name, role, cfg
        self.source = EstimatedWrenchSource()
        self.set_ablation(ablate)
        self.reset()

    def set_ablation(self, ablate: str) -> None:
        """Zero the channel `ablate` ("" none, or one of RESIDUAL_ABLATIONS) where the action is applied."""
        check_ablation(ablate)
        self.ablate = ablate
        self._applied_mask = np.ones(ACTION_DIM)
        if ablate == "joint-residual":
            self._applied_mask[:NUM_JOINTS] = 0.0
        elif ablate == "command-residual":
            self._applied_mask[NUM_JOINTS:] = 0.0

    def reset(self) -> None:
        self.source.reset()
        self.action = np.zeros(ACTION_DIM)
        self.last_estimate_world = {s: np.zeros(6) for s in ("left", "right")}

    def set_action(self, action: np.ndarray) -> np.ndarray:
        """Hold `action` (33,) (clipped) until the next call; returns the clipped action."""
        self.action = clip_action(action, self.cfg)
        return self.action.copy()

    def act(self, obs: Observation) -> Action:
        loads = self.source.update(obs)
        self.last_estimate_world = loads.wrench_world
        goal = policy_goal(self.role, obs.goal)
        applied = self.action * self._applied_mask if self.ablate else self.action
        return Action(command=residual_command(goal, applied, self.cfg),
                      dq_residual_rad=residual_joint_targets_rad(applied, self.cfg),
                      hand_wrench_world={s: w.copy() for s, w in loads.wrench_world.items()})
