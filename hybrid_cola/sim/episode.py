"""One episode: scenario -> partner -> controller -> QP WBC -> MuJoCo, logged and scored.

```
scenario -> partner reference -> partner controller -> force on the object end   (every physics step)
state source (estimated or true) -> controller -> WBC command [+ residual] -> QP -> joint torques  (every control tick)
log (50 Hz, sim.episode_log) -> metrics (sim.scoring)
```
The controllers act on `sim.state_source` (the sensors and the state estimator, or the
simulator's state: `EpisodeConfig.state`); the log, the metrics and the fall checks read the
simulator's state.
A fall, a failed QP or a diverging simulation (`sim.termination`) ends the episode as a failure
with a reason; it never raises. Metrics are computed on what was logged before the end.
The episode runs the controller it is given (`run_episode(cfg, controller)`); the registry
(`hybrid_cola.registry`) builds controllers by name.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import mujoco
import numpy as np

from hybrid_cola.controllers.base import Controller, GoalFollowingController, Observation, Privileged, Proprioception, WristFT
from hybrid_cola.controllers.wbc.controller import QPFailure, QPWholeBodyController
from hybrid_cola.robots.g1 import NUM_JOINTS
from hybrid_cola.sim import scene as scene_mod
from hybrid_cola.sim import scene_state
from hybrid_cola.sim.disturbance import apply_force, disturbance_body_ids
from hybrid_cola.sim.episode_config import EpisodeConfig, EpisodeResult
from hybrid_cola.sim.episode_log import EpisodeLog, log_row, reference_velocity_world_mps
from hybrid_cola.sim.estimation_metrics import EstimationMonitor
from hybrid_cola.sim.follower_partner import FollowerPartner
from hybrid_cola.sim.objects import OBJECTS
from hybrid_cola.sim.partner import PartnerController
from hybrid_cola.sim.scenarios import SCENARIOS, WALK_COMMAND_RANGES, make_command_schedule, make_scenario, oracle_command
from hybrid_cola.sim.scoring import METRIC_NAMES, gait_window_samples, moving_average, root_height_drift_m, score
from hybrid_cola.sim.sensors import RobotSensors
from hybrid_cola.sim.state_source import EstimatedStateSource, StateSource, TrueStateSource
from hybrid_cola.sim.termination import CheckedStepper, fall_reason
from hybrid_cola.types import RobotCommand

__all__ = ["EpisodeConfig", "EpisodeResult", "EpisodeSim", "run_episode", "reference_velocity_world_mps", "SCENARIOS",
           "OBJECTS"]
# A step callback: (mjData, simulated time s, force arrows {name: (origin (3,), force (3,) N)} or None).
StepCallback = Callable[[mujoco.MjData, float, Any], Any]


class EpisodeSim:
    """One episode that can be advanced physics step by physics step (`run`'s loop).

    controller: the controller to run (None: the WBC alone, for cfg.controller "wbc"). The
    learning env passes the object that holds the policy's latest action. After `done`,
    `result()` gives the EpisodeResult. `monitor=False` skips the per-`log_dt_s` fall check and
    log row in `physics_step` (the learning env checks `failure()` itself once per policy step and
    keeps no log; `result()` is then empty).
    """

    def __init__(self, cfg: EpisodeConfig, controller: Controller | None = None, monitor: bool = True):
        self.cfg = cfg
        rng = np.random.default_rng(cfg.seed)
        scene_cfg = replace(cfg.scene, object_name=cfg.object,
                            terrain="slope" if cfg.scenario == "slope" else "flat")
        gains = cfg.partner_gains
        if cfg.randomize:
            scene_cfg = replace(scene_cfg, friction=float(rng.uniform(0.6, 1.4)),
                                object_mass_scale=float(rng.uniform(0.8, 1.2)))
            gains = gains.scaled(float(rng.uniform(0.8, 1.2)))
        self.controller = controller if controller is not None else _default_controller(cfg)
        wbc_cfg = cfg.wbc
        if not self.controller.command_preview:  # a feedback command: planned as it is
            wbc_cfg = replace(wbc_cfg, command_preview=replace(wbc_cfg.command_preview, lead_s=0.0))
        self.wbc = QPWholeBodyController(wbc_cfg)
        self.scene = scene_mod.build_scene(scene_cfg, self.wbc.initial_joint_positions_rad())
        m, d = self.scene.model, self.scene.data
        if abs(m.opt.timestep * round(cfg.wbc.control_dt_s / m.opt.timestep) - cfg.wbc.control_dt_s) > 1e-9:
            raise ValueError("wbc.control_dt_s must be a multiple of the physics timestep")
        self.decimation = int(round(cfg.wbc.control_dt_s / m.opt.timestep))
        self._dt_s = float(m.opt.timestep)
        self._inter_tick_feedback = cfg.wbc.inter_tick_kd_per_effort_s > 0.0
        self.log_every = max(1, int(round(cfg.log_dt_s / m.opt.timestep)))
        self.has_object = cfg.object is not None
        root_h0 = float(d.qpos[2])
        self.nominal_root_m = cfg.wbc.nominal_root_height_m
        if self.has_object:
            # the end height the robot holds at the nominal root height (hands move with the root)
            self.nominal_end_m = float(self.scene_robot_end()[2]) + (self.nominal_root_m - root_h0)
            obj0 = scene_state.object_state(self.scene)
            # distances back along the object from the partner end: to the robot's end and to its root
            self.lever_end_m = float(obj0.pos_partner_end_world_m[0] - obj0.pos_robot_end_world_m[0])
            self.lever_root_m = float(obj0.pos_partner_end_world_m[0] - d.qpos[0])
            self.scenario = make_scenario(cfg.scenario, cfg.seed, cfg.speed_mps, cfg.duration_s,
                                          nominal_end_height_m=self.nominal_end_m, turn_lever_arm_m=self.lever_end_m,
                                          max_speed_mps=cfg.random_max_speed_mps,
                                          max_yaw_rate_radps=cfg.random_max_yaw_rate_radps)
            self.partner = PartnerController(gains, m.opt.timestep, self.scene.supported_mass_kg)
            self.follower = None
            if cfg.partner_mode == "follower":
                self.follower = FollowerPartner(cfg.follower.sampled(rng) if cfg.randomize else cfg.follower,
                                                m.opt.timestep, self.scene.supported_mass_kg,
                                                scene_state.partner_state(self.scene).end_height_m)
            self.schedule = None
        else:
            self.scenario = None
            self.partner = None
            self.follower = None
            self.schedule = (make_command_schedule(cfg.seed, cfg.duration_s,
                                                   ranges=cfg.walk_ranges or WALK_COMMAND_RANGES[cfg.scenario])
                             if cfg.scenario in WALK_COMMAND_RANGES else None)
        self.disturbance = cfg.disturbance
        self.sensors = RobotSensors(self.scene, self.wbc, measure_hands=self.has_object or self.disturbance is not None)
        self.state_source = self._state_source(cfg)
        self.estimation_monitor = (EstimationMonitor(cfg.wbc.gains.contact_force_threshold_N)
                                   if isinstance(self.state_source, EstimatedStateSource) else None)
        self.log = EpisodeLog()
        if self.disturbance is not None:
            self.disturbance_bodies = disturbance_body_ids(m, self.disturbance.target, self.scene.hand_body_ids)
            self.disturbance_sites = self.scene.hand_site_ids if self.disturbance.target == "hands" else None
        self.last_partner_force = np.zeros(3)
        self.last_partner_yaw_torque_Nm = 0.0
        self._reference_t_s, self._reference = None, None
        self._object_state_time_s, self._object_state = None, None
        self.monitor = bool(monitor)
        self.n_steps = int(round(cfg.duration_s / m.opt.timestep))
        self.step_index = 0
        self._t_tick_s = 0.0  # time of the last control tick (torques between ticks, WBCConfig)
        self.reason: str | None = None
        self.end_time_s: float | None = None  # simulated time at a failure (MuJoCo may have reset data.time)
        self.done = False
        self._stepper = CheckedStepper(m, d)
        self.goal = self.goal_command(0.0)
        self.partner_ref = self.partner_reference(0.0) if self.scenario is not None else None
        self.last_action = None
        self.callbacks: tuple[StepCallback, ...] = ()
        self.wall0 = time.perf_counter()

    def _state_source(self, cfg: EpisodeConfig) -> StateSource:
        if cfg.state == "true":
            return TrueStateSource(self.sensors)
        source = EstimatedStateSource(self.sensors, self.wbc, cfg.sensor_noise, cfg.estimator, cfg.seed)
        source.reset_at(self.scene.data.qpos[0:3].copy())
        return source

    def partner_reference(self, t_s: float):
        """`scenario.reference(t_s)`, computed once per time: a control tick, the rewards and the
        policy observation of the learning env all ask for the one at a policy tick."""
        if t_s != self._reference_t_s:
            self._reference = self.scenario.reference(t_s)
            self._reference_t_s = t_s
        return self._reference

    def object_state(self) -> scene_state.ObjectState:
        """`scene_state.object_state` of the current physics step (`data.time`), computed once per step:
        the fall check, the rewards and the privileged observation all read it. Valid while the
        state changes only through `mj_step` (as in an episode)."""
        if self.scene.data.time != self._object_state_time_s:
            self._object_state = scene_state.object_state(self.scene)
            self._object_state_time_s = self.scene.data.time
        return self._object_state

    def scene_robot_end(self) -> np.ndarray:
        """The robot's end of the object, world frame (3,) m, at the current state."""
        return scene_state.object_state(self.scene).pos_robot_end_world_m

    def proprioception(self, t_s: float) -> Proprioception:
        """The robot's `Proprioception` at the current state, from `state_source`."""
        return self.state_source.proprioception(t_s)

    def wrist_ft(self) -> WristFT:
        """The wrist F/T readings at the current state (`RobotSensors.wrist_ft`)."""
        return self.sensors.wrist_ft()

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
            robot_base_pos_world_m=self.scene.data.qpos[0:3].copy(), robot_quat_world_wxyz=self.scene.data.qpos[3:7].copy(),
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
        """`termination.fall_reason` of the current state."""
        return fall_reason(self.scene, self.cfg.falls, self.has_object, self.object_state)

    def record(self, t_s: float, goal: RobotCommand) -> None:
        """Append the log row of t_s (`episode_log.log_row`)."""
        self.log.append(log_row(self, t_s, goal))

    @property
    def t_s(self) -> float:
        return self.step_index * self._dt_s

    def control_tick(self, t: float) -> None:
        """Controller + WBC at a control tick: sets the motor torques. Raises QPFailure."""
        self.goal = self.goal_command(t, self.partner_ref)
        obs = Observation(
            proprio=self.proprioception(t), goal=self.goal,
            wrist_ft=self.wrist_ft() if self.controller.needs_wrist_ft else None,
            privileged=self.privileged(self.partner_ref) if self.controller.needs_privileged and self.has_object else None,
        )
        action = self.controller.act(obs)
        self.last_action = action
        state = self.state_source.measured_state(t, action.hand_wrench_world)
        if self.estimation_monitor is not None:
            self._monitor_estimate(t)
        self._set_motor_torques(self.wbc.step(state, action.command, action.hand_offset_trunk_m, action.dq_residual_rad),
                                "QP returned non-finite torques")
        self._t_tick_s = t

    def _monitor_estimate(self, t: float) -> None:
        """Sample the estimate the controllers acted on against the simulator's truth (metrics only)."""
        d, est = self.scene.data, self.state_source.estimate
        self.estimation_monitor.record(t, est.v_world_base_mps, d.qvel[0:3], est.p_world_base_m[2], d.qpos[2],
                                       est.contact, self.sensors.foot_forces_N())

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
        d = self.scene.data
        step, t = self.step_index, self.t_s
        try:
            if self.partner is not None:
                if step % self.decimation == 0:
                    self.partner_ref = self.partner_reference(t)  # references change slowly: once per tick
                partner_state = scene_state.partner_state(self.scene)
                if self.follower is None:
                    partner_ref = self.partner_ref
                else:  # the scenario is the robot's goal; the partner goes where the object pulls it
                    level_m = float(self.object_state().pos_robot_end_world_m[2]) - partner_state.ground_height_m
                    partner_ref = self.follower.reference(self.last_partner_force, self.last_partner_yaw_torque_Nm,
                                                          partner_state.yaw_object_rad, level_m)
                wrench = self.partner.step(partner_ref, partner_state)
                scene_state.set_partner_wrench(self.scene, wrench.force_world_N, wrench.yaw_torque_Nm)
            self.state_source.on_physics_step(t)
            if step % self.decimation == 0:
                self.control_tick(t)
            elif self._inter_tick_feedback:  # held torques need no rewrite
                self._set_motor_torques(self.wbc.torque_between_ticks(self.state_source.joint_vel_radps(t), t - self._t_tick_s),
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
            self.last_partner_force, self.last_partner_yaw_torque_Nm = scene_state.partner_actuator_force(self.scene)
        if self.monitor and step % self.log_every == 0:
            reason = self.failure()
            if reason is not None:
                return self._end(reason)
            self.record(t, self.goal)
            if self.callbacks:
                self._call_back(t)
        if self.step_index >= self.n_steps:
            self.done = True
        return self.done

    def _end(self, reason: str, t_s: float | None = None) -> bool:
        """End the episode as a failure at simulated time t_s (default: data.time)."""
        self.end_time_s = float(self.scene.data.time if t_s is None else t_s)
        self.reason = f"{reason} at t={self.end_time_s:.2f} s"
        self.done = True
        return True

    def _call_back(self, t: float) -> None:
        """Call the step callbacks with the state, its time and the force arrows to draw."""
        d = self.scene.data
        arrows = None
        if self.has_object:
            arrows = {"partner_force": (scene_state.object_state(self.scene).pos_partner_end_world_m, self.last_partner_force)}
        if self.disturbance is not None:
            arrows = dict(arrows or {})
            arrows["disturbance"] = (d.xipos[self.disturbance_bodies[0]].copy(), self.disturbance.force_N(t))
        for callback in self.callbacks:
            callback(d, d.time, arrows)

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
        log = self.log.arrays()
        if "vel_robot_xy_world_mps" in log:  # horizontal pelvis speed, gait-cycle averaged as in `score`
            window = gait_window_samples(cfg.velocity_window_s, cfg.log_dt_s)
            log["base_speed_mps"] = np.linalg.norm(moving_average(log["vel_robot_xy_world_mps"], window), axis=1)
        try:
            metrics = score(log, cfg.settle_s, cfg.log_dt_s, cfg.velocity_window_s)
        except ValueError as exc:  # e.g. NaNs in what was logged
            metrics = {name: None for name in METRIC_NAMES}
            reason = reason or f"metrics undefined: {exc}"
        metrics["steps"] = float(self.wbc.qp.liftoffs)
        if self.estimation_monitor is not None:
            metrics.update(self.estimation_monitor.metrics(cfg.settle_s))
        extras = {}
        drift_m = root_height_drift_m(log["root_height_m"], cfg.log_dt_s) if "root_height_m" in log else None
        if drift_m is not None:
            extras["root_height_drift_m"] = drift_m
        return EpisodeResult(config=cfg, fell=reason is not None, failure_reason=reason, sim_time_s=sim_time_s,
                             wall_time_s=wall, metrics=metrics, log=log, extras=extras)

    def run(self, callbacks: Sequence[StepCallback] = ()) -> EpisodeResult:
        """Step to the end and return the result; `callbacks` are called at every log row."""
        self.callbacks = tuple(callbacks)
        while not self.physics_step():
            pass
        return self.result()


def _default_controller(cfg: EpisodeConfig) -> Controller:
    """The controller of an episode given none: the WBC alone, for cfg.controller "wbc"."""
    if cfg.controller != "wbc":
        raise ValueError(f"controller {cfg.controller!r}: pass the built controller "
                         "(hybrid_cola.registry.make_controller) to the episode")
    return GoalFollowingController()


def run_episode(cfg: EpisodeConfig, controller: Controller | None = None,
                callbacks: Sequence[StepCallback] = ()) -> EpisodeResult:
    """Run one episode; never raises for simulation failures (they end the episode with a reason).

    controller: the controller to run (`registry.make_controller(cfg.controller, ...)`); None runs
    the WBC alone (cfg.controller must be "wbc").
    callbacks: called at every log row as callback(data, t_s, arrows) (a viewer, a recorder).
    """
    return EpisodeSim(cfg, controller).run(callbacks)
