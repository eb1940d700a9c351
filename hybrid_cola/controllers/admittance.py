"""Admittance control (the classical baseline) and the Locomotion baseline, on top of the QP WBC.

Admittance (docs/method.md section 7): the horizontal interaction force F (sum of both hands, in the
robot's heading frame) drives the commanded velocity, the yaw torque tau_z about the pelvis the
commanded yaw rate, and the change of the vertical load the commanded root height:

    M dv/dt + D v = deadband(F_xy),   J dw/dt + D_yaw w = deadband(tau_z),
    h = h_nominal + (F_z - F_z,0) / K_z   (F_z,0: load captured after settling; clamped, rate-limited).

The partner pulling the object forward pulls the hands forward, so the robot walks forward; the
partner lowering its end pushes the hands down, so the robot lowers. The wrench comes from a
`WrenchSource`: the simulated wrist F/T sensors (`admittance-ft`, an upper bound) or the
proprioceptive momentum observer (`admittance`, like COLA: no force sensor). `locomotion` is the WBC
alone with a zero command (a follower without intent), told the same proprioceptive load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from hybrid_cola.controllers.base import Action, Observation
from hybrid_cola.controllers.force_estimation import SIDES, ForceEstimatorConfig, HandWrenchEstimator, pin_state_from_proprio
from hybrid_cola.mathutil import clamp, cross3
from hybrid_cola.robots.models import pinocchio_model
from hybrid_cola.types import RobotCommand

__all__ = [
    "AdmittanceConfig", "AdmittanceController", "LocomotionController", "HandLoads", "WristFTSource",
    "EstimatedWrenchSource", "apply_deadband", "admittance_step", "heading_yaw_rad", "interaction_wrench",
    "root_height_offset_m", "make_locomotion", "make_admittance", "make_admittance_leader", "make_admittance_ft",
]


@dataclass(frozen=True)
class AdmittanceConfig:
    """Admittance law, limits and the vertical (root height) channel.

    mass_kg, damping_Nspm: M, D of the horizontal law (steady state v = F / D).
    yaw_inertia_kgm2, yaw_damping_Nmsprad: J, D_yaw of the yaw law.
    speed_limit_mps (norm of (vx, vy)), acc_limit_mps2 (norm), yaw_rate_limit_radps,
    yaw_acc_limit_radps2: saturations. force_deadband_N, torque_deadband_Nm: subtracted from |F_xy|
    and |tau_z| (direction kept). vertical_stiffness_Npm: K_z; vertical_deadband_N on the load
    change; vertical_filter_s: low-pass of the vertical load; root_height_range_m: clamp of the
    commanded root height (the WBC's range); root_height_rate_mps: rate limit of it.
    settle_s: the vertical baseline is captured at the first tick at or after settle_s.
    dt_s: tick used when `t_s` does not advance (first tick).
    goal_feedforward: the command is the goal plus the admittance's velocity, yaw rate and root
        height offset (`admittance-leader`: the robot leads with the goal and yields to the
        partner's force); False: the admittance alone (a follower).
    """

    mass_kg: float = 5.0  # tuned (docs/admittance.md); docs/method.md section 7 gives 10
    damping_Nspm: float = 35.0  # tuned; section 7 suggests 50 (0.3 m/s then costs 15 N)
    yaw_inertia_kgm2: float = 2.0
    yaw_damping_Nmsprad: float = 10.0
    speed_limit_mps: float = 0.5
    acc_limit_mps2: float = 2.0
    yaw_rate_limit_radps: float = 0.6
    yaw_acc_limit_radps2: float = 3.0
    force_deadband_N: float = 3.0
    torque_deadband_Nm: float = 0.5
    vertical_stiffness_Npm: float = 250.0
    vertical_deadband_N: float = 1.0
    vertical_filter_s: float = 0.2
    root_height_range_m: tuple[float, float] = (0.55, 0.76)
    root_height_rate_mps: float = 0.1
    nominal_root_height_m: float = RobotCommand().root_height_m
    settle_s: float = 1.0
    dt_s: float = 0.01
    goal_feedforward: bool = False

    def __post_init__(self) -> None:
        positive = ("mass_kg", "damping_Nspm", "yaw_inertia_kgm2", "yaw_damping_Nmsprad", "speed_limit_mps",
                    "acc_limit_mps2", "yaw_rate_limit_radps", "yaw_acc_limit_radps2", "vertical_stiffness_Npm",
                    "root_height_rate_mps", "dt_s")
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"AdmittanceConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("force_deadband_N", "torque_deadband_Nm", "vertical_deadband_N", "vertical_filter_s", "settle_s"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"AdmittanceConfig.{name} must be >= 0, got {getattr(self, name)}")
        lo, hi = self.root_height_range_m
        if not lo < hi:
            raise ValueError(f"AdmittanceConfig.root_height_range_m must satisfy lo < hi, got {self.root_height_range_m}")
        if not lo <= self.nominal_root_height_m <= hi:
            raise ValueError(f"AdmittanceConfig.nominal_root_height_m {self.nominal_root_height_m} outside root_height_range_m")


# -- pure functions ----------------------------------------------------------------------------------
def _norm(x: np.ndarray) -> float:
    """Euclidean norm of a small vector (np.linalg.norm costs ~4 us in the control loop)."""
    return math.sqrt(float(np.dot(x, x)))


def apply_deadband(x: np.ndarray | float, width: float) -> np.ndarray:
    """Norm dead-band: x * max(0, |x| - width) / |x| (direction kept); shape of x (a scalar -> (1,))."""
    x = np.atleast_1d(np.asarray(x, dtype=float))
    n = _norm(x)
    if n <= width:
        return np.zeros_like(x)
    return x * ((n - width) / n)


def admittance_step(vel: np.ndarray | float, force: np.ndarray | float, mass: float, damping: float, dt_s: float,
                    acc_limit: float, speed_limit: float) -> np.ndarray:
    """One tick of M dv/dt + D v = F (force held over dt), then the acceleration and speed limits.

    Exact discretisation: v+ = F/D + (v - F/D) exp(-D dt / M), so a constant force from rest gives
    v(t) = (F/D)(1 - exp(-D t / M)) at the ticks. The change is then clamped to |dv| <= acc_limit dt
    and the result to |v| <= speed_limit (norms for vectors). Shapes: vel, force (n,) or scalars;
    returns (n,).
    """
    v = np.atleast_1d(np.asarray(vel, dtype=float))
    f = np.atleast_1d(np.asarray(force, dtype=float))
    v_inf = f / damping
    dv = (v_inf - v) * (1.0 - math.exp(-damping * dt_s / mass))
    dv_norm, dv_max = _norm(dv), acc_limit * dt_s
    if dv_norm > dv_max:
        dv = dv * (dv_max / dv_norm)
    v_new = v + dv
    speed = _norm(v_new)
    if speed > speed_limit:
        v_new = v_new * (speed_limit / speed)
    return v_new


def heading_yaw_rad(quat_world_root_wxyz: np.ndarray) -> float:
    """Yaw (rad) of the pelvis orientation quaternion (w, x, y, z): atan2(R10, R00)."""
    w, x, y, z = (float(c) for c in quat_world_root_wxyz)
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def interaction_wrench(hand_wrench_world: dict[str, np.ndarray], hand_pos_world_m: dict[str, np.ndarray],
                       pelvis_pos_world_m: np.ndarray) -> tuple[np.ndarray, float]:
    """Net hand force (3,) N (world) and torque about world z through the pelvis (N m).

    hand_wrench_world: side -> (6,) [force, torque about the hand point], world frame;
    hand_pos_world_m: side -> (3,) the hand points. tau_z = sum_s ((p_s - p_pelvis) x f_s)_z + t_s,z.
    """
    force = np.zeros(3)
    tau_z = 0.0
    for s in SIDES:
        w = np.asarray(hand_wrench_world[s], dtype=float)
        force += w[:3]
        tau_z += float(cross3(np.asarray(hand_pos_world_m[s], dtype=float) - pelvis_pos_world_m, w[:3])[2]) + float(w[5])
    return force, tau_z


def root_height_offset_m(load_change_z_N: float, stiffness_Npm: float, deadband_N: float) -> float:
    """Root-height offset (m) of a vertical load change (N, + up): deadband(dF_z) / K_z."""
    return float(apply_deadband(load_change_z_N, deadband_N)[0] / stiffness_Npm)


# -- wrench sources ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class HandLoads:
    """Hand wrenches side -> (6,) [N, N m about the hand point], world; hand points side -> (3,) m."""

    wrench_world: dict[str, np.ndarray]
    hand_pos_world_m: dict[str, np.ndarray]


class WrenchSource(Protocol):
    """Where a controller gets the hand wrenches from."""

    needs_wrist_ft: bool

    def reset(self) -> None: ...

    def update(self, obs: Observation) -> HandLoads: ...


class WristFTSource:
    """The simulated wrist F/T sensors (`obs.wrist_ft`); hand points by forward kinematics."""

    needs_wrist_ft = True

    def __init__(self, model=None):
        import pinocchio as pin

        self._pin = pin
        self.model = model if model is not None else pinocchio_model()[0]
        self.data = self.model.createData()
        self.hand_frame_ids = {s: self.model.getFrameId(f"{s}_hand") for s in SIDES}

    def reset(self) -> None:
        return None

    def update(self, obs: Observation) -> HandLoads:
        if obs.wrist_ft is None:
            raise ValueError("WristFTSource needs obs.wrist_ft (the episode passes it when needs_wrist_ft is True)")
        pin = self._pin
        q, _ = pin_state_from_proprio(obs.proprio)
        pin.forwardKinematics(self.model, self.data, q)
        pos = {s: np.array(pin.updateFramePlacement(self.model, self.data, f).translation) for s, f in self.hand_frame_ids.items()}
        wrench = {"left": np.asarray(obs.wrist_ft.wrench_left_world, dtype=float).copy(),
                  "right": np.asarray(obs.wrist_ft.wrench_right_world, dtype=float).copy()}
        return HandLoads(wrench, pos)


class EstimatedWrenchSource:
    """The proprioceptive momentum observer (`force_estimation.HandWrenchEstimator`)."""

    needs_wrist_ft = False

    def __init__(self, cfg: ForceEstimatorConfig = ForceEstimatorConfig()):
        self.estimator = HandWrenchEstimator(cfg)

    def reset(self) -> None:
        self.estimator.reset()

    def update(self, obs: Observation) -> HandLoads:
        wrench = self.estimator.update(obs.proprio)
        return HandLoads(wrench, {s: p.copy() for s, p in self.estimator.last_hand_pos_world_m.items()})


# -- controllers -------------------------------------------------------------------------------------
class AdmittanceController:
    """Admittance on the hand wrench of `source`; the WBC is told the same wrench as its load.

    `last_estimate_world`: side -> (6,) the hand wrench used at the last tick (the estimate for the
    proprioceptive source, the sensor reading for the F/T source).
    """

    needs_privileged = False
    command_preview = False

    def __init__(self, name: str, source: WrenchSource, cfg: AdmittanceConfig = AdmittanceConfig()):
        self.name = name
        self.source = source
        self.cfg = cfg
        self.needs_wrist_ft = bool(source.needs_wrist_ft)
        self.reset()

    def reset(self) -> None:
        self.source.reset()
        self.vel_heading_mps = np.zeros(2)
        self.yaw_rate_radps = 0.0
        self.root_height_cmd_m = self.cfg.nominal_root_height_m
        self._load_z_N: float | None = None
        self._load_z0_N: float | None = None
        self._t_prev_s: float | None = None
        self.last_estimate_world = {s: np.zeros(6) for s in SIDES}

    def _dt(self, t_s: float) -> float:
        dt = self.cfg.dt_s if self._t_prev_s is None else t_s - self._t_prev_s
        self._t_prev_s = t_s
        return dt if dt > 0.0 else self.cfg.dt_s

    def _root_height(self, force_z_N: float, t_s: float, dt: float) -> float:
        c = self.cfg
        alpha = 1.0 if c.vertical_filter_s <= 0.0 else dt / (c.vertical_filter_s + dt)
        self._load_z_N = force_z_N if self._load_z_N is None else self._load_z_N + alpha * (force_z_N - self._load_z_N)
        if self._load_z0_N is None and t_s >= c.settle_s:
            self._load_z0_N = self._load_z_N
        target = c.nominal_root_height_m
        if self._load_z0_N is not None:
            target += root_height_offset_m(self._load_z_N - self._load_z0_N, c.vertical_stiffness_Npm, c.vertical_deadband_N)
        lo, hi = c.root_height_range_m
        target = clamp(target, lo, hi)
        step = c.root_height_rate_mps * dt
        self.root_height_cmd_m = clamp(target, self.root_height_cmd_m - step, self.root_height_cmd_m + step)
        return self.root_height_cmd_m

    def act(self, obs: Observation) -> Action:
        c, p = self.cfg, obs.proprio
        t = float(p.t_s)
        dt = self._dt(t)
        loads = self.source.update(obs)
        self.last_estimate_world = loads.wrench_world
        force_world, tau_z = interaction_wrench(loads.wrench_world, loads.hand_pos_world_m,
                                                np.asarray(p.base_pos_world_m, dtype=float))
        yaw = heading_yaw_rad(p.quat_world_root_wxyz)
        cy, sy = np.cos(yaw), np.sin(yaw)
        force_heading = np.array([cy * force_world[0] + sy * force_world[1], -sy * force_world[0] + cy * force_world[1]])
        self.vel_heading_mps = admittance_step(self.vel_heading_mps, apply_deadband(force_heading, c.force_deadband_N),
                                               c.mass_kg, c.damping_Nspm, dt, c.acc_limit_mps2, c.speed_limit_mps)
        self.yaw_rate_radps = float(admittance_step(self.yaw_rate_radps, apply_deadband(tau_z, c.torque_deadband_Nm),
                                                    c.yaw_inertia_kgm2, c.yaw_damping_Nmsprad, dt,
                                                    c.yaw_acc_limit_radps2, c.yaw_rate_limit_radps)[0])
        root = self._root_height(float(force_world[2]), t, dt)
        command = RobotCommand(float(self.vel_heading_mps[0]), float(self.vel_heading_mps[1]), self.yaw_rate_radps, root)
        if c.goal_feedforward:
            command = RobotCommand.from_array(obs.goal.as_array() + command.as_array()
                                              - RobotCommand(root_height_m=c.nominal_root_height_m).as_array())
        return Action(command=command, hand_wrench_world={s: w.copy() for s, w in loads.wrench_world.items()})


class LocomotionController:
    """`locomotion`: the WBC alone with a zero command (nominal root height), told the estimated load.

    It differs from `admittance` only in the command channel. `last_estimate_world` as there.
    """

    name = "locomotion"
    needs_wrist_ft = False
    needs_privileged = False
    command_preview = False

    def __init__(self, source: WrenchSource | None = None):
        self.source = source if source is not None else EstimatedWrenchSource()
        self.reset()

    def reset(self) -> None:
        self.source.reset()
        self.last_estimate_world = {s: np.zeros(6) for s in SIDES}

    def act(self, obs: Observation) -> Action:
        loads = self.source.update(obs)
        self.last_estimate_world = loads.wrench_world
        return Action(command=RobotCommand(), hand_wrench_world={s: w.copy() for s, w in loads.wrench_world.items()})


def make_locomotion() -> LocomotionController:
    """The registered `locomotion` controller."""
    return LocomotionController(EstimatedWrenchSource())


def make_admittance() -> AdmittanceController:
    """The registered `admittance` controller (proprioceptive wrench estimate)."""
    return AdmittanceController("admittance", EstimatedWrenchSource())


def make_admittance_leader() -> AdmittanceController:
    """The registered `admittance-leader` controller: the goal plus admittance on the proprioceptive estimate."""
    return AdmittanceController("admittance-leader", EstimatedWrenchSource(), AdmittanceConfig(goal_feedforward=True))


def make_admittance_ft() -> AdmittanceController:
    """The registered `admittance-ft` controller (simulated wrist F/T sensors)."""
    return AdmittanceController("admittance-ft", WristFTSource())
