"""One episode: scenario -> partner -> controller -> QP WBC -> MuJoCo, logged and scored.

```
scenario -> partner reference -> partner controller -> force on the object end   (every physics step)
measured state -> controller -> WBC command [+ residual] -> QP -> joint torques  (every control tick)
log (50 Hz) -> metrics (bench.metrics)
```
A fall, a failed QP or a diverging simulation ends the episode as a failure with a reason; it
never raises. Metrics are computed on what was logged before the end.
"""

from __future__ import annotations

import ctypes
import math
import time
from dataclasses import asdict, dataclass, field, replace

import mujoco
import numpy as np

from hybrid_cola.bench import metrics as metrics_mod
from hybrid_cola.bench.runner import SUITES
from hybrid_cola.mathutil import clamp, cross3, yaw_rotation_2d
from hybrid_cola.controllers.base import (
    CONTROLLERS, Observation, Privileged, Proprioception, WristFT, is_learned, make_controller,
)
from hybrid_cola.controllers.wbc.config import WBCConfig
from hybrid_cola.controllers.wbc.controller import MeasuredState, QPFailure, QPWholeBodyController
from hybrid_cola.robots.models import mj_qpos_to_pin, mj_qvel_to_pin, quat_wxyz_to_matrix
from hybrid_cola.sim import scene as scene_mod
from hybrid_cola.sim.disturbance import ForceDisturbance, apply_force, disturbance_body_ids
from hybrid_cola.sim.objects import OBJECTS
from hybrid_cola.sim.partner import PartnerController, PartnerGains
from hybrid_cola.sim.scenarios import SCENARIOS, WALK_COMMAND_RANGES, make_command_schedule, make_scenario, oracle_command
from hybrid_cola.robots.g1 import JOINT_QPOS, JOINT_QVEL, NQ, NUM_JOINTS, NV, SIDES
from hybrid_cola.types import LOG_DT_S, RobotCommand

__all__ = ["EpisodeConfig", "EpisodeResult", "run_episode", "CONTROLLERS", "SCENARIOS", "OBJECTS", "SUITES"]


@dataclass(frozen=True)
class FallCriteria:
    """An episode ends as a fall when any of these is crossed."""

    min_pelvis_height_m: float = 0.3  # above the ground below the pelvis
    max_tilt_deg: float = 45.0
    max_grasp_error_m: float = 0.15  # hand to grasp point: the object is dropped
    min_object_end_height_m: float = 0.15


@dataclass(frozen=True)
class EpisodeConfig:
    """One episode. The walk scenarios (`WALK_COMMAND_RANGES`: "walk", "walk-wide") have no object
    and a random command schedule.

    speed_mps: partner speed of the carry scenarios. log_dt_s: logging period.
    settle_s: metrics skip the first settle_s seconds. velocity_window_s: robot and reference
    velocities are averaged over this window (one gait cycle) before comparing, so that the
    step-to-step sway of a walking pelvis is not counted as tracking error.
    randomize: domain randomisation (partner gains x0.8-1.2, object mass x0.8-1.2, friction 0.6-1.4).
    disturbance: an external force on the palms or the torso (`sim.disturbance`), or None.
    policy_file: a learned controller's policy file instead of its shipped checkpoint ("": shipped).
    """

    controller: str = "wbc"
    scenario: str = "straight"
    object: str | None = "box"
    seed: int = 0
    duration_s: float = 20.0
    suite: str = "carry"
    speed_mps: float = 0.3
    log_dt_s: float = LOG_DT_S
    settle_s: float = 1.0
    velocity_window_s: float = 0.96
    randomize: bool = False
    wbc: WBCConfig = field(default_factory=WBCConfig)
    scene: scene_mod.SceneConfig = field(default_factory=lambda: scene_mod.SceneConfig(object_name=None))
    partner_gains: PartnerGains = field(default_factory=PartnerGains)
    falls: FallCriteria = field(default_factory=FallCriteria)
    disturbance: ForceDisturbance | None = None
    policy_file: str = ""

    def __post_init__(self) -> None:
        if self.disturbance is not None and not isinstance(self.disturbance, ForceDisturbance):
            raise ValueError(f"disturbance must be a ForceDisturbance or None, got {self.disturbance!r}")
        if self.controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {self.controller!r}; choose from {', '.join(CONTROLLERS)}")
        if self.policy_file and not is_learned(self.controller):
            raise ValueError(f"policy_file is for a learned controller, not {self.controller!r}")
        if self.scenario not in WALK_COMMAND_RANGES and self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}; choose from "
                             f"{', '.join((*WALK_COMMAND_RANGES, *SCENARIOS))}")
        if self.object is not None and self.object not in OBJECTS:
            raise ValueError(f"unknown object {self.object!r}; choose from {', '.join(OBJECTS)} or none")
        if self.suite not in SUITES:
            raise ValueError(f"unknown suite {self.suite!r}; choose from {', '.join(SUITES)}")
        if not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration must be > 0 s, got {self.duration_s}")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool):
            raise ValueError(f"seed must be an integer, got {self.seed!r}")
        if not 0.0 <= self.speed_mps <= 1.0:
            raise ValueError(f"speed_mps must be in [0, 1] m/s, got {self.speed_mps}")
        if self.scenario in WALK_COMMAND_RANGES and self.object is not None:
            raise ValueError(f"the {self.scenario} scenario has no object: use object=None")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class EpisodeResult:
    """Outcome of one episode. metrics: the METRIC_NAMES of bench.metrics (None where undefined)."""

    config: EpisodeConfig
    fell: bool
    failure_reason: str | None
    sim_time_s: float
    wall_time_s: float
    metrics: dict[str, float | None]
    log: dict[str, np.ndarray]
    extras: dict[str, float] = field(default_factory=dict)

    @property
    def realtime_factor(self) -> float:
        return self.sim_time_s / max(self.wall_time_s, 1e-9)


def _yaw(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


def reference_velocity_world_mps(vel_xy_object_mps: np.ndarray, yaw_rate_radps: float, object_yaw_rad: float,
                                 root_xy_world_m: np.ndarray, partner_end_xy_world_m: np.ndarray) -> np.ndarray:
    """The partner's commanded motion carried rigidly to the robot's root, world frame (2,) m/s.

    v_ref = R(object yaw) v_cmd,object + w x (p_root - p_partner_end): the reference of the
    velocity metric (the object point under the pelvis) and of the learning env's reward.
    """
    r = np.asarray(root_xy_world_m, float) - np.asarray(partner_end_xy_world_m, float)
    return yaw_rotation_2d(object_yaw_rad) @ np.asarray(vel_xy_object_mps, float) + yaw_rate_radps * np.array([-r[1], r[0]])


def seed_c_rand(seed: int) -> None:
    """Seed the C library's rand() (`srand`), which PlaCo's solvers draw from.

    Without it, an episode depends on how many rand() draws earlier episodes of the same process
    made (the WBC's initial pose differs by ~1e-15 and contact dynamics amplify it); with it, an
    episode is a function of its config alone. No-op where libc cannot be loaded.
    """
    try:
        ctypes.CDLL(None).srand(ctypes.c_uint(int(seed) & 0xFFFFFFFF))
    except (OSError, AttributeError, TypeError):
        pass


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


def moving_average(x: np.ndarray, window: int) -> np.ndarray:
    """Causal moving average over `window` samples along axis 0 (shorter at the start)."""
    x = np.asarray(x, dtype=float)
    if window <= 1 or len(x) == 0:
        return x.copy()
    c = np.cumsum(x, axis=0)
    out = np.empty_like(x)
    out[:window] = c[:window] / np.arange(1, min(window, len(x)) + 1).reshape(-1, *([1] * (x.ndim - 1)))
    out[window:] = (c[window:] - c[:-window]) / window
    return out


class _Episode:
    """The state of one running episode (kept in one object so that `run_episode` stays readable)."""

    def __init__(self, cfg: EpisodeConfig):
        self.cfg = cfg
        rng = np.random.default_rng(cfg.seed)
        scene_cfg = replace(cfg.scene, object_name=cfg.object,
                            terrain="slope" if cfg.scenario == "slope" else "flat")
        gains = cfg.partner_gains
        if cfg.randomize:
            scene_cfg = replace(scene_cfg, friction=float(rng.uniform(0.6, 1.4)),
                                object_mass_scale=float(rng.uniform(0.8, 1.2)))
            gains = gains.scaled(float(rng.uniform(0.8, 1.2)))
        self.wbc = QPWholeBodyController(cfg.wbc)
        self.scene = scene_mod.build_scene(scene_cfg, self.wbc.initial_joint_positions_rad())
        m, d = self.scene.model, self.scene.data
        if abs(m.opt.timestep * round(cfg.wbc.control_dt_s / m.opt.timestep) - cfg.wbc.control_dt_s) > 1e-9:
            raise ValueError("wbc.control_dt_s must be a multiple of the physics timestep")
        self.decimation = int(round(cfg.wbc.control_dt_s / m.opt.timestep))
        self.log_every = max(1, int(round(cfg.log_dt_s / m.opt.timestep)))
        self.controller = make_controller(cfg.controller, cfg.policy_file or None)
        self.has_object = cfg.object is not None
        root_h0 = float(d.qpos[2])
        self.nominal_root_m = cfg.wbc.nominal_root_height_m
        if self.has_object:
            # the end height the robot holds at the nominal root height (hands move with the root)
            self.nominal_end_m = float(self.scene_robot_end()[2]) + (self.nominal_root_m - root_h0)
            obj0 = scene_mod.object_state(self.scene)
            # distances back along the object from the partner end: to the robot's end and to its root
            self.lever_end_m = float(obj0.pos_partner_end_world_m[0] - obj0.pos_robot_end_world_m[0])
            self.lever_root_m = float(obj0.pos_partner_end_world_m[0] - d.qpos[0])
            self.scenario = make_scenario(cfg.scenario, cfg.seed, cfg.speed_mps, cfg.duration_s,
                                          nominal_end_height_m=self.nominal_end_m, turn_lever_arm_m=self.lever_end_m)
            self.partner = PartnerController(gains, m.opt.timestep, self.scene.supported_mass_kg)
            self.schedule = None
        else:
            self.scenario = None
            self.partner = None
            self.schedule = (make_command_schedule(cfg.seed, cfg.duration_s, ranges=WALK_COMMAND_RANGES[cfg.scenario])
                             if cfg.scenario in WALK_COMMAND_RANGES else None)
        self.foot_bodies = {s: m.body(f"{s}_ankle_roll_link").id for s in SIDES}
        self.imu_gyro_adr = int(m.sensor_adr[m.sensor("imu_gyro").id])
        self.hand_mass_kg = {s: float(m.body_subtreemass[b]) for s, b in zip(SIDES, self.scene.hand_body_ids)}
        self.ft_site_ids = tuple(m.site(f"{s}_ft").id for s in SIDES)
        self.log: dict[str, list] = {}
        self.disturbance = cfg.disturbance
        if self.disturbance is not None:
            self.disturbance_bodies = disturbance_body_ids(m, self.disturbance.target, self.scene.hand_body_ids)
            self.disturbance_sites = self.scene.hand_site_ids if self.disturbance.target == "hands" else None
        self.last_partner_force = np.zeros(3)
        self._f6 = np.zeros(6)
        self._reference_t_s, self._reference = None, None
        self._object_state_time_s, self._object_state = None, None

    # -- measurements -------------------------------------------------------------------------
    def partner_reference(self, t_s: float):
        """`scenario.reference(t_s)`, computed once per time: a control tick, the rewards and the
        policy observation of the learning env all ask for the one at a policy tick."""
        if t_s != self._reference_t_s:
            self._reference = self.scenario.reference(t_s)
            self._reference_t_s = t_s
        return self._reference

    def object_state(self) -> scene_mod.ObjectState:
        """`scene.object_state` of the current physics step (`data.time`), computed once per step:
        the fall check, the rewards and the privileged observation all read it. Valid while the
        state changes only through `mj_step` (as in an episode)."""
        if self.scene.data.time != self._object_state_time_s:
            self._object_state = scene_mod.object_state(self.scene)
            self._object_state_time_s = self.scene.data.time
        return self._object_state

    def scene_robot_end(self) -> np.ndarray:
        return scene_mod.object_state(self.scene).pos_robot_end_world_m

    def foot_forces_N(self) -> dict[str, float]:
        m, d = self.scene.model, self.scene.data
        out = {s: 0.0 for s in SIDES}
        if d.ncon == 0:
            return out
        pairs = m.geom_bodyid[d.contact.geom[:d.ncon]].tolist()  # the two bodies of each contact
        for s, bid in self.foot_bodies.items():
            for i, (b0, b1) in enumerate(pairs):  # a few contacts: a Python loop beats numpy's overhead
                if b0 == bid or b1 == bid:
                    mujoco.mj_contactForce(m, d, i, self._f6)
                    out[s] += abs(self._f6[0])
        return out

    def hand_wrench_world(self) -> dict[str, np.ndarray]:
        """External wrench on each hand (world frame, about the hand site) from the wrist F/T sensor.

        MuJoCo's force/torque sensor reports, in the sensor site frame, the wrench the hand body
        receives from its parent (the wrist). The hand's own weight is removed (static compensation),
        the sign flipped so that the result is the load the object puts on the hand, and the torque
        moved to the hand site, where the WBC applies the load.
        """
        d = self.scene.data
        out = {}
        for s, fadr, tadr, ft_site, hand_site in zip(SIDES, self.scene.wrist_force_adr, self.scene.wrist_torque_adr,
                                                     self.ft_site_ids, self.scene.hand_site_ids):
            if not self.has_object and self.disturbance is None:
                out[s] = np.zeros(6)
                continue
            R = d.site_xmat[ft_site].reshape(3, 3)
            force = -(R @ d.sensordata[fadr:fadr + 3])
            force[2] -= self.hand_mass_kg[s] * self.scene.model.opt.gravity[2]  # remove the hand's own weight
            torque = -(R @ d.sensordata[tadr:tadr + 3]) + cross3(d.site_xpos[ft_site] - d.site_xpos[hand_site], force)
            out[s] = np.concatenate([force, torque])
        return out

    def wrist_ft(self) -> WristFT:
        """The simulated wrist F/T readings as a `WristFT` observation."""
        hands = self.hand_wrench_world()
        return WristFT(hands["left"], hands["right"])

    def proprioception(self, t_s: float) -> Proprioception:
        d = self.scene.data
        R = quat_wxyz_to_matrix(d.qpos[3:7])
        return Proprioception(
            t_s=t_s, joint_pos_rad=d.qpos[JOINT_QPOS].copy(), joint_vel_radps=d.qvel[JOINT_QVEL].copy(),
            quat_world_root_wxyz=d.qpos[3:7].copy(), gyro_root_radps=d.sensordata[self.imu_gyro_adr:self.imu_gyro_adr + 3].copy(),
            gravity_root=R.T @ np.array([0.0, 0.0, -1.0]), joint_target_rad=self.wbc.joint_targets_rad(),
            joint_torque_Nm=self.wbc.last_tau_Nm.copy(), joint_torque_applied_Nm=d.actuator_force[:NUM_JOINTS].copy(),
            base_pos_world_m=d.qpos[0:3].copy(), base_lin_vel_world_mps=d.qvel[0:3].copy(),
        )

    def privileged(self, ref) -> Privileged:
        """Object and partner state for controllers allowed to see it (teacher, oracle)."""
        obj = self.object_state()
        return Privileged(
            object_pos_world_m=obj.pos_com_world_m, object_rot_world=obj.rot_world_object,
            object_vel_world_mps=obj.vel_com_world_mps, object_angvel_world_radps=obj.angvel_world_radps,
            object_mass_kg=float(self.scene.model.body_mass[self.scene.object.body_id]),
            partner_vel_cmd_object_mps=np.asarray(ref.vel_xy_object_mps, dtype=float),
            partner_yaw_rate_cmd_radps=float(ref.yaw_rate_radps), partner_end_height_cmd_m=float(ref.end_height_m),
            partner_force_world_N=np.asarray(self.last_partner_force, dtype=float).copy(),
        )

    def goal_command(self, t_s: float, ref=None) -> RobotCommand:
        """The goal command at t_s: the oracle leader's (carry), the schedule's (walk) or zero."""
        if self.scenario is not None:
            return oracle_command(ref if ref is not None else self.partner_reference(t_s), self.nominal_root_m, nominal_end_height_m=self.nominal_end_m,
                                  lever_arm_m=self.lever_root_m)
        if self.schedule is not None:
            return self.schedule.command(t_s)
        return RobotCommand(root_height_m=self.nominal_root_m)

    def failure(self) -> str | None:
        d, f = self.scene.data, self.cfg.falls
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            return "diverged: NaN/inf in the state"
        ground = scene_mod.terrain_height_m(self.scene.config, float(d.qpos[0]))
        if d.qpos[2] - ground < f.min_pelvis_height_m:
            return f"fell: pelvis below {f.min_pelvis_height_m} m"
        R = quat_wxyz_to_matrix(d.qpos[3:7])
        tilt = math.degrees(math.acos(clamp(float(R[2, 2]), -1.0, 1.0)))
        if tilt > f.max_tilt_deg:
            return f"fell: torso tilt {tilt:.0f} deg above {f.max_tilt_deg:.0f} deg"
        if self.has_object:
            mujoco.mj_kinematics(self.scene.model, d)
            err = scene_mod.grasp_error_m(self.scene)
            if np.max(err) > f.max_grasp_error_m:
                return f"object dropped: grasp error {np.max(err):.2f} m"
            ends = self.object_state()
            low = min(ends.pos_robot_end_world_m[2], ends.pos_partner_end_world_m[2]) - ground
            if low < f.min_object_end_height_m:
                return "object dropped: an end below 0.15 m"
        return None

    # -- logging -----------------------------------------------------------------------------
    def record(self, t_s: float, goal: RobotCommand) -> None:
        d = self.scene.data
        R = quat_wxyz_to_matrix(d.qpos[3:7])
        yaw = _yaw(R)
        row = {
            "t_s": t_s,
            "vel_robot_xy_world_mps": d.qvel[0:2].copy(),
            "yaw_rate_robot_radps": float((R @ d.qvel[3:6])[2]),
            "root_height_m": float(d.qpos[2]),
            "base_pos_world_m": d.qpos[0:3].copy(),
            "cmd_heading": goal.as_array(),
            "force_disturbance_world_N": np.zeros(3) if self.disturbance is None else self.disturbance.force_N(t_s),
        }
        if self.has_object or self.disturbance is not None:
            hands = self.hand_wrench_world()
            row["force_hands_ft_world_N"] = hands["left"][:3] + hands["right"][:3]
            estimate = getattr(self.controller, "last_estimate_world", None)
            if estimate is not None:
                # the controller's hand-force estimate against the simulated wrist F/T (net force of both hands)
                err = sum(np.asarray(estimate[s][:3], float) - hands[s][:3] for s in SIDES)
                row["force_estimate_error_N"] = float(np.linalg.norm(err))
        if self.has_object:
            ref = self.partner_reference(t_s)
            obj = self.object_state()
            row["vel_ref_xy_world_mps"] = reference_velocity_world_mps(
                ref.vel_xy_object_mps, ref.yaw_rate_radps, obj.yaw_rad, d.qpos[0:2], obj.pos_partner_end_world_m[:2])
            row["yaw_rate_ref_radps"] = ref.yaw_rate_radps
            row["end_height_partner_m"] = float(obj.pos_partner_end_world_m[2])
            row["end_height_robot_m"] = float(obj.pos_robot_end_world_m[2])
            row["force_partner_xy_N"] = self.last_partner_force[:2].copy()
            row["force_partner_z_N"] = float(self.last_partner_force[2])
            row["partner_pos_world_m"] = obj.pos_partner_end_world_m.copy()
        else:
            row["vel_ref_xy_world_mps"] = yaw_rotation_2d(yaw) @ goal.as_array()[:2]
            row["yaw_rate_ref_radps"] = goal.wz_radps
        for k, v in row.items():
            self.log.setdefault(k, []).append(v)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.log.items()}


def common_mode(hand_wrench_world: dict[str, np.ndarray] | None) -> dict[str, np.ndarray]:
    """Split the net hand wrench equally over both hands.

    The closed chain arms-object-arms carries an internal squeeze (equal and opposite hand forces)
    that no torque can remove without moving the grasp; telling the QP about it only makes it fight
    the torque limits. The net load is what balance needs.
    """
    if hand_wrench_world is None:
        return {"left": np.zeros(6), "right": np.zeros(6)}
    mean = 0.5 * (np.asarray(hand_wrench_world["left"], float) + np.asarray(hand_wrench_world["right"], float))
    return {"left": mean.copy(), "right": mean.copy()}


def score(log: dict[str, np.ndarray], cfg: EpisodeConfig) -> dict[str, float | None]:
    """Table III metrics of a log (velocities averaged over `cfg.velocity_window_s`)."""
    empty = {name: None for name in metrics_mod.METRIC_NAMES}
    n = len(log.get("t_s", ()))
    start = int(np.ceil(cfg.settle_s / cfg.log_dt_s))
    if n <= start + 1:
        return empty
    window = max(1, int(round(cfg.velocity_window_s / cfg.log_dt_s)))
    smoothed = dict(log)
    for key in ("vel_robot_xy_world_mps", "vel_ref_xy_world_mps", "yaw_rate_robot_radps", "yaw_rate_ref_radps"):
        smoothed[key] = moving_average(log[key], window)
    metrics = metrics_mod.summarise_episode(smoothed, skip_s=cfg.settle_s, dt_s=cfg.log_dt_s)
    metrics.update(metrics_mod.instantaneous_velocity_errors(log, skip_s=cfg.settle_s, dt_s=cfg.log_dt_s))
    return metrics


class EpisodeSim(_Episode):
    """One episode that can be advanced physics step by physics step (run_episode's loop).

    `controller` overrides the one named by `cfg.controller` (the learning env passes the object
    that holds the policy's latest action). After `done`, `result()` gives the EpisodeResult.
    `monitor=False` skips the per-`log_dt_s` fall check and log row in `physics_step` (the learning
    env checks `failure()` itself once per policy step and keeps no log; `result()` is then empty).
    """

    def __init__(self, cfg: EpisodeConfig, controller=None, viewer=None, recorder=None, realtime: bool = False,
                 monitor: bool = True):
        seed_c_rand(cfg.seed)  # an episode is a function of its config, whatever ran before in the process
        super().__init__(cfg)
        self.monitor = bool(monitor)
        if controller is not None:
            self.controller = controller
        self.viewer, self.recorder, self.realtime = viewer, recorder, realtime
        self.n_steps = int(round(cfg.duration_s / self.scene.model.opt.timestep))
        self.step_index = 0
        self._t_tick_s = 0.0  # time of the last control tick (torques between ticks, WBCConfig)
        self.reason: str | None = None
        self.end_time_s: float | None = None  # simulated time at a failure (MuJoCo may have reset data.time)
        self.done = False
        self._stepper = CheckedStepper(self.scene.model, self.scene.data)
        self.goal = self.goal_command(0.0)
        self.partner_ref = self.partner_reference(0.0) if self.scenario is not None else None
        self.last_action = None
        self.wall0 = time.perf_counter()

    @property
    def t_s(self) -> float:
        return self.step_index * self.scene.model.opt.timestep

    def control_tick(self, t: float) -> None:
        """Controller + WBC at a control tick: sets the motor torques. Raises QPFailure."""
        d = self.scene.data
        self.goal = self.goal_command(t, self.partner_ref)
        obs = Observation(
            proprio=self.proprioception(t), goal=self.goal,
            wrist_ft=self.wrist_ft() if self.controller.needs_wrist_ft else None,
            privileged=self.privileged(self.partner_ref) if self.controller.needs_privileged and self.has_object else None,
        )
        action = self.controller.act(obs)
        self.last_action = action
        state = MeasuredState(q_pin=mj_qpos_to_pin(d.qpos[:NQ]), v_pin=mj_qvel_to_pin(d.qpos[:NQ], d.qvel[:NV]),
                              foot_force_N=self.foot_forces_N(), hand_wrench_world=common_mode(action.hand_wrench_world))
        self._set_motor_torques(self.wbc.step(state, action.command, action.hand_offset_trunk_m, action.dq_residual_rad),
                                "QP returned non-finite torques")
        self._t_tick_s = t

    def _set_motor_torques(self, tau: np.ndarray, non_finite_message: str) -> None:
        """Write joint torques (29,) N m to the motors; QPFailure(non_finite_message) on NaN / inf."""
        if not np.isfinite(tau).all():
            raise QPFailure(non_finite_message)
        self.scene.data.ctrl[:NUM_JOINTS] = tau

    def physics_step(self) -> bool:
        """Advance one physics step (partner, control tick when due, disturbance, MuJoCo, log).

        Returns True when the episode has ended (duration reached or a failure, see `reason`).
        """
        if self.done:
            return True
        m, d = self.scene.model, self.scene.data
        step, t = self.step_index, self.t_s
        try:
            if self.partner is not None:
                if step % self.decimation == 0:
                    self.partner_ref = self.partner_reference(t)  # references change slowly: once per tick
                wrench = self.partner.step(self.partner_ref, scene_mod.partner_state(self.scene))
                scene_mod.set_partner_wrench(self.scene, wrench.force_world_N, wrench.yaw_torque_Nm)
            if step % self.decimation == 0:
                self.control_tick(t)
            elif self.cfg.wbc.inter_tick_kd_per_effort_s > 0.0:  # held torques need no rewrite
                self._set_motor_torques(self.wbc.torque_between_ticks(d.qvel[JOINT_QVEL], t - self._t_tick_s),
                                        "non-finite torques between QP ticks")
            if self.disturbance is not None:
                apply_force(d, self.disturbance_bodies, self.disturbance.force_N(t), self.disturbance_sites)
            diverged = self._stepper.step()
        except QPFailure as exc:
            return self._end(str(exc))
        self.step_index += 1
        if diverged is not None:  # MuJoCo reset the state: data.time no longer counts the steps
            return self._end(diverged, t_s=self.t_s)
        if self.partner is not None:
            self.last_partner_force, _ = scene_mod.partner_actuator_force(self.scene)
        if self.monitor and step % self.log_every == 0:
            reason = self.failure()
            if reason is not None:
                return self._end(reason)
            self.record(t, self.goal)
            self._draw(step, t)
        if self.step_index >= self.n_steps:
            self.done = True
        return self.done

    def _end(self, reason: str, t_s: float | None = None) -> bool:
        """End the episode as a failure at simulated time t_s (default: data.time)."""
        self.end_time_s = float(self.scene.data.time if t_s is None else t_s)
        self.reason = f"{reason} at t={self.end_time_s:.2f} s"
        self.done = True
        return True

    def _draw(self, step: int, t: float) -> None:
        if self.viewer is None and self.recorder is None:
            return
        d = self.scene.data
        frame_arrows = None
        if self.has_object:
            frame_arrows = {"partner_force": (scene_mod.object_state(self.scene).pos_partner_end_world_m, self.last_partner_force)}
        if self.disturbance is not None:
            frame_arrows = dict(frame_arrows or {})
            frame_arrows["disturbance"] = (d.xipos[self.disturbance_bodies[0]].copy(), self.disturbance.force_N(t))
        if self.recorder is not None:
            self.recorder.add_frame(d, d.time, frame_arrows)
        if self.viewer is not None and step % (2 * self.log_every) == 0:
            self.viewer.update(d, frame_arrows)
            if self.realtime:
                lag = d.time - (time.perf_counter() - self.wall0)
                if lag > 0:
                    time.sleep(lag)

    def result(self) -> EpisodeResult:
        """The EpisodeResult of what has run so far (metrics on the logged part).

        An episode that has not run its whole duration is a failure: its own reason, else
        "incomplete: ..." (result() asked before the end).
        """
        cfg, d = self.cfg, self.scene.data
        reason = self.reason
        sim_time_s = float(d.time) if self.end_time_s is None else self.end_time_s
        if reason is None and self.step_index < self.n_steps:
            reason = f"incomplete: stopped at t={self.t_s:.2f} s of {cfg.duration_s:g} s"
        wall = time.perf_counter() - self.wall0
        log = self.arrays()
        if "vel_robot_xy_world_mps" in log:  # horizontal pelvis speed, gait-cycle averaged as in `score`
            window = max(1, int(round(cfg.velocity_window_s / cfg.log_dt_s)))
            log["base_speed_mps"] = np.linalg.norm(moving_average(log["vel_robot_xy_world_mps"], window), axis=1)
        try:
            metrics = score(log, cfg)
        except ValueError as exc:  # e.g. NaNs in what was logged
            metrics = {name: None for name in metrics_mod.METRIC_NAMES}
            reason = reason or f"metrics undefined: {exc}"
        metrics["steps"] = float(self.wbc.qp.liftoffs)
        extras = {}
        if "root_height_m" in log and len(log["root_height_m"]) > int(2.0 / cfg.log_dt_s):
            h = log["root_height_m"]
            k = int(1.0 / cfg.log_dt_s)
            extras["root_height_drift_m"] = float(abs(np.mean(h[-k:]) - np.mean(h[k:2 * k])))
        return EpisodeResult(config=cfg, fell=reason is not None, failure_reason=reason, sim_time_s=sim_time_s,
                             wall_time_s=wall, metrics=metrics, log=log, extras=extras)


def run_episode(cfg: EpisodeConfig, viewer=None, recorder=None, realtime: bool = False) -> EpisodeResult:
    """Run one episode; never raises for simulation failures (they end the episode with a reason).

    viewer: a `viz.MeshcatViewer` (live, throttled to ~25 Hz); recorder: a `viz.Recorder`;
    realtime: pace the loop to wall-clock time (for a live view).
    """
    sim = EpisodeSim(cfg, viewer=viewer, recorder=recorder, realtime=realtime)
    while not sim.physics_step():
        pass
    return sim.result()
