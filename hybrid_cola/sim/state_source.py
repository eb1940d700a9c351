"""What the controllers act on, from one of two sources with one interface.

- `TrueStateSource` ("true"): the simulator's pelvis pose and velocity, joint state and foot contact
  forces, noiseless (the upper bound a perfect estimator would give).
- `EstimatedStateSource` ("estimated", the default): the IMU and encoders of `RobotSensors.read`,
  corrupted by `sim.sensor_noise` (noise, bias, quantisation, latency), and the pelvis position,
  velocity and foot contact of `controllers.estimation.StateEstimator` on them. Nothing of the
  simulator's state beyond those readings reaches a controller.

Per control tick an episode asks `proprioception(t_s)` (the controllers' observation) and
`measured_state(t_s, ...)` (the WBC's); between ticks, `joint_vel_radps(t_s)` (the torque feedback).
`on_physics_step(t_s)` runs every physics step (the latency buffer fills at the physics rate).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from hybrid_cola.controllers.base import Proprioception
from hybrid_cola.controllers.estimation.readings import SensorReadings
from hybrid_cola.controllers.estimation.state_estimator import (
    EstimatedState,
    StateEstimator,
    StateEstimatorConfig,
    proprioception_from,
)
from hybrid_cola.controllers.wbc.controller import MeasuredState, QPWholeBodyController
from hybrid_cola.robots.g1 import JOINT_QVEL, NQ, NV, SIDES
from hybrid_cola.robots.models import mj_qpos_to_pin, mj_qvel_to_pin
from hybrid_cola.sim.sensor_noise import SensorDelay, SensorNoise, SensorNoiseConfig
from hybrid_cola.sim.sensors import RobotSensors

NOISE_SEED_SALT = 0x5E45  # the sensor noise's seed stream is not the episode's


class StateSource(Protocol):
    def on_physics_step(self, t_s: float) -> None: ...

    def proprioception(self, t_s: float) -> Proprioception: ...

    def measured_state(self, t_s: float, hand_wrench_world: dict[str, np.ndarray] | None) -> MeasuredState: ...

    def joint_vel_radps(self, t_s: float) -> np.ndarray: ...


def _told(hand_wrench_world: dict[str, np.ndarray] | None) -> dict:
    return {} if hand_wrench_world is None else {"hand_wrench_world": hand_wrench_world}  # else MeasuredState's zeros


class TrueStateSource:
    """The simulator's state (see the module docstring)."""

    def __init__(self, sensors: RobotSensors):
        self.sensors = sensors
        self.data = sensors.scene.data

    def on_physics_step(self, t_s: float) -> None:
        pass

    def proprioception(self, t_s: float) -> Proprioception:
        return self.sensors.proprioception(t_s)

    def measured_state(self, t_s: float, hand_wrench_world: dict[str, np.ndarray] | None) -> MeasuredState:
        d = self.data
        return MeasuredState(q_pin=mj_qpos_to_pin(d.qpos[:NQ]), v_pin=mj_qvel_to_pin(d.qpos[:NQ], d.qvel[:NV]),
                             foot_force_N=self.sensors.foot_forces_N(), **_told(hand_wrench_world))

    def joint_vel_radps(self, t_s: float) -> np.ndarray:
        return self.data.qvel[JOINT_QVEL]


class EstimatedStateSource:
    """Sensor readings -> noise -> latency -> `StateEstimator` (see the module docstring).

    The estimator starts at the episode's known initial pose (`reset_at`), as a robot's odometry
    starts where it was switched on.
    """

    def __init__(self, sensors: RobotSensors, wbc: QPWholeBodyController, noise: SensorNoiseConfig,
                 estimator: StateEstimatorConfig, seed: int, estimator_model=None):
        self.sensors, self.wbc = sensors, wbc
        self.noise = SensorNoise(noise, seed=int(np.random.SeedSequence([int(seed), NOISE_SEED_SALT]).generate_state(1)[0]))
        self.delay = SensorDelay(noise.latency_steps)
        self._every_step = noise.latency_steps > 0
        self.estimator = StateEstimator(estimator, model=estimator_model)
        self._readings_t_s: float | None = None
        self._readings: SensorReadings | None = None
        self._estimate_t_s: float | None = None
        self.estimate: EstimatedState | None = None
        self._proprio: Proprioception | None = None

    def reset_at(self, p_world_base_m: np.ndarray) -> None:
        """Start the estimator at the pelvis position (3,) of the initial state, at rest."""
        self.estimate = self.estimator.reset(self.readings(0.0), p_world_base_m)
        self._estimate_t_s = None

    def readings(self, t_s: float) -> SensorReadings:
        """The (noisy, delayed) readings of time t_s, one draw per time."""
        if t_s != self._readings_t_s:
            self._readings = self.delay.push(self.noise.corrupt(self.sensors.read(t_s)))
            self._readings_t_s = t_s
        return self._readings

    def on_physics_step(self, t_s: float) -> None:
        if self._every_step:
            self.readings(t_s)

    def _update(self, t_s: float) -> EstimatedState:
        if t_s != self._estimate_t_s:
            readings = self.readings(t_s)
            targets = self.wbc.last_targets
            planned = None if targets is None else {SIDES[0]: targets.support_left, SIDES[1]: targets.support_right}
            self.estimate = self.estimator.update(readings, planned)
            self._proprio = proprioception_from(readings, self.estimate, self.wbc.joint_targets_rad(),
                                                self.wbc.last_tau_Nm.copy())
            self._estimate_t_s = t_s
        return self.estimate

    def proprioception(self, t_s: float) -> Proprioception:
        self._update(t_s)
        return self._proprio

    def measured_state(self, t_s: float, hand_wrench_world: dict[str, np.ndarray] | None) -> MeasuredState:
        est = self._update(t_s)
        readings = self._readings
        q_pin, v_pin = est.pin_state(readings.joint_pos_rad, readings.joint_vel_radps)
        return MeasuredState(q_pin=q_pin, v_pin=v_pin, foot_force_N=dict(est.foot_force_N), **_told(hand_wrench_world))

    def joint_vel_radps(self, t_s: float) -> np.ndarray:
        return self.readings(t_s).joint_vel_radps
