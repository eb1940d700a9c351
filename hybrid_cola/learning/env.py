"""One closed-loop training environment (no torch): episode sampling, policy steps, rewards, worker loop.

A policy step (50 Hz) = 4 physics steps of an `EpisodeSim`
(200 Hz physics, 100 Hz WBC) whose controller is a `ResidualPolicyController` holding the action.
`CollabEnv` is one such environment; `worker_main` serves one or more `CollabEnv`s over a
`multiprocessing` pipe (commands) and shared memory (observations, actions) for `vec_env.CollabVecEnv`.

Episodes: `episode_config(cfg, env_index, epoch, episode)` draws scenario, object, partner speed and
seed from numpy.random.default_rng([cfg.seed, env_index, epoch, episode]) (deterministic): the
paper's `random` partner (Table II ranges, re-sampled every 2 s, twice the goal-command rate) with
probability `random_fraction`, otherwise one of `carry_scenarios`; every object; domain
randomisation on. `epoch` is set by `reset(epoch)` (the trainer resets every env at each segment
boundary with epoch = iteration, so that a resumed run sees the same episodes as an uninterrupted one).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from hybrid_cola.controllers.admittance import heading_yaw_rad
from hybrid_cola.learning import rewards as rw
from hybrid_cola.learning.curriculum import CurriculumConfig
from hybrid_cola.learning.expert import ExpertConfig, PrivilegedExpert
from hybrid_cola.learning.observations import STUDENT_HISTORY, TEACHER_HISTORY, PolicyObserver
from hybrid_cola.learning.residual import ACTION_DIM, TRAINING_ROLES, ResidualActionConfig, ResidualPolicyController, policy_goal
from hybrid_cola.mathutil import yaw_rotation_2d
from hybrid_cola.robots.g1 import JOINT_QPOS, load_g1
from hybrid_cola.robots.models import quat_wxyz_to_matrix
from hybrid_cola.sim.episode import EpisodeConfig, EpisodeSim
from hybrid_cola.sim.episode_log import reference_velocity_world_mps
from hybrid_cola.sim.objects import OBJECTS
from hybrid_cola.sim.scenarios import COLLAB_SCENARIOS, SCENARIOS, SETTLE_S
from hybrid_cola.sim.scene_state import hand_jacobians_world
from hybrid_cola.types import POLICY_DT_S
from hybrid_cola.validation import is_finite_positive, is_int

REWARD_TERMS = ("lin_vel_tracking", "yaw_rate_tracking", "object_vertical_velocity", "end_height_difference",
                "partner_force", "action_rate", "joint_limits", "torques", "termination")
# per finished episode: length (s), fell (0/1), means over its policy steps of the partner force (N),
# the velocity tracking error ||v_robot - v_ref|| (m/s, not gait-averaged) and the end height difference (m)
EPISODE_METRICS = ("length_s", "fell", "partner_force_N", "lin_vel_err_mps", "height_err_m")
# the groups an env computes (critic = teacher: the vector env shares the array). "expert": the privileged
# expert's action (33,) for the current state, the label of the teacher's behaviour-cloning start (train.py)
WIRE_GROUPS = ("student", "teacher", "expert")
# layout of the scalars at the end of a worker row (wire_layout): STEP_SCALAR_HEAD, then the reward
# terms (REWARD_TERMS), then the ended episode's metrics (EPISODE_METRICS)
STEP_SCALAR_HEAD = ("reward", "terminated", "time_out", "has_episode", "command_replanned")
STEP_SCALARS = len(STEP_SCALAR_HEAD) + len(REWARD_TERMS) + len(EPISODE_METRICS)

__all__ = ["CollabEnvConfig", "CollabEnv", "StepResult", "episode_config", "role_schedule", "role_at", "reward_inputs", "safe_total_reward",
           "default_num_envs", "REWARD_TERMS", "EPISODE_METRICS", "WIRE_GROUPS", "STEP_SCALAR_HEAD", "STEP_SCALARS"]


@dataclass(frozen=True)
class CollabEnvConfig:
    """The training environment.

    role: "follower" (COLA-F: the policy is given the zero goal command), "leader" (COLA-L: the
    oracle leader's goal command) or "unified" (one policy for both: each episode starts as a
    leader with probability leader_fraction, and with probability role_switch_fraction switches
    role once, at a time drawn uniformly between SETTLE_S + 1 s and 1 s before the end; `role_schedule`).
    seed: base seed of the episode draws. duration_s: episode
    length (timeout). policy_dt_s: policy period (a multiple of the physics and WBC periods).
    random_fraction: share of `random` (Table II) episodes; the others draw from carry_scenarios.
    objects: carried objects (uniform). speed_range_mps: partner speed of the carry scenarios
    (uniform). randomize: domain randomisation of `EpisodeConfig`. state: `EpisodeConfig.state`. student_history,
    teacher_history: frames of the observation histories. action, rewards: see `residual`, `rewards`.
    expert: the privileged expert whose action every step reports (`expert`, obs group "expert").
    curriculum: the range curriculum of the `random` partner (`curriculum.CurriculumConfig`; the
    level of an episode is the env's `curriculum_level` when it starts).
    """

    role: str = "follower"
    seed: int = 0
    leader_fraction: float = 0.5
    role_switch_fraction: float = 0.5
    duration_s: float = 20.0
    policy_dt_s: float = POLICY_DT_S
    random_fraction: float = 0.5
    carry_scenarios: tuple[str, ...] = COLLAB_SCENARIOS
    objects: tuple[str, ...] = tuple(OBJECTS)
    speed_range_mps: tuple[float, float] = (0.2, 0.5)
    randomize: bool = True
    state: str = "estimated"
    student_history: int = STUDENT_HISTORY
    teacher_history: int = TEACHER_HISTORY
    action: ResidualActionConfig = field(default_factory=ResidualActionConfig)
    rewards: rw.RewardWeights = field(default_factory=rw.RewardWeights)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)

    def __post_init__(self) -> None:
        if self.role not in TRAINING_ROLES:
            raise ValueError(f"CollabEnvConfig.role must be one of {TRAINING_ROLES}, got {self.role!r}")
        for name in ("leader_fraction", "role_switch_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"CollabEnvConfig.{name} must be in [0, 1], got {getattr(self, name)}")
        if not is_int(self.seed) or self.seed < 0:
            raise ValueError(f"CollabEnvConfig.seed must be an integer >= 0, got {self.seed!r}")
        for name in ("duration_s", "policy_dt_s"):
            value = getattr(self, name)
            if not is_finite_positive(value):
                raise ValueError(f"CollabEnvConfig.{name} must be finite and > 0, got {value}")
        if not 0.0 <= self.random_fraction <= 1.0:
            raise ValueError(f"CollabEnvConfig.random_fraction must be in [0, 1], got {self.random_fraction}")
        bad = [s for s in self.carry_scenarios if s not in SCENARIOS or s == "random"]
        if bad or (not self.carry_scenarios and self.random_fraction < 1.0):
            raise ValueError(f"CollabEnvConfig.carry_scenarios: unknown or empty {self.carry_scenarios}")
        if not self.objects or any(o not in OBJECTS for o in self.objects):
            raise ValueError(f"CollabEnvConfig.objects must be names from {tuple(OBJECTS)}, got {self.objects}")
        lo, hi = self.speed_range_mps
        if not (0.0 <= lo <= hi <= 1.0):
            raise ValueError(f"CollabEnvConfig.speed_range_mps must satisfy 0 <= lo <= hi <= 1, got {self.speed_range_mps}")
        for name in ("student_history", "teacher_history"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(f"CollabEnvConfig.{name} must be an integer >= 1, got {getattr(self, name)!r}")

    @property
    def max_episode_length(self) -> int:
        """Policy steps of a full episode (1000 for 20 s at 50 Hz)."""
        return round(self.duration_s / self.policy_dt_s)


ROLE_STREAM = 1  # the role schedule's draws: a stream of their own, so that the episode draws stay as they are


def role_schedule(cfg: CollabEnvConfig, env_index: int, epoch: int, episode: int) -> tuple[str, float | None]:
    """(role at the start, switch time s or None) of an episode: (cfg.role, None) unless cfg.role is
    "unified"; then drawn from numpy.random.default_rng([seed, env_index, epoch, episode, ROLE_STREAM])."""
    if cfg.role != "unified":
        return cfg.role, None
    rng = np.random.default_rng([cfg.seed, env_index, epoch, episode, ROLE_STREAM])
    first = "leader" if rng.uniform() < cfg.leader_fraction else "follower"
    switch = rng.uniform() < cfg.role_switch_fraction
    low_s, high_s = SETTLE_S + 1.0, cfg.duration_s - 1.0
    switch_s = float(rng.uniform(low_s, high_s)) if switch and high_s > low_s else None
    return first, switch_s


def role_at(schedule: tuple[str, float | None], t_s: float) -> str:
    """The role of `role_schedule`'s schedule at t_s: the first, the other one from the switch time on."""
    first, switch_s = schedule
    if switch_s is None or t_s < switch_s:
        return first
    return "follower" if first == "leader" else "leader"


def episode_config(cfg: CollabEnvConfig, env_index: int, epoch: int, episode: int, level: float | None = None):
    """The `EpisodeConfig` of episode `episode` of env `env_index` after reset epoch `epoch` (deterministic).

    level: the curriculum level (default `cfg.curriculum.start_level`); with `cfg.curriculum.enabled`
    it sets the `random` partner's caps (`CurriculumConfig.caps`), else the episode keeps its defaults.
    """
    rng = np.random.default_rng([cfg.seed, env_index, epoch, episode])
    scenario = "random" if rng.uniform() < cfg.random_fraction else str(rng.choice(cfg.carry_scenarios))
    obj = str(rng.choice(cfg.objects))
    speed = float(rng.uniform(*cfg.speed_range_mps))
    seed = int(rng.integers(0, 2**31 - 1))
    caps = {}
    if cfg.curriculum.enabled:
        speed_cap, yaw_cap = cfg.curriculum.caps(cfg.curriculum.start_level if level is None else level)
        caps = {"random_max_speed_mps": speed_cap, "random_max_yaw_rate_radps": yaw_cap}
    # controller "wbc" is a placeholder: EpisodeSim gets the ResidualPolicyController
    return EpisodeConfig(controller="wbc", scenario=scenario, object=obj, seed=seed, duration_s=cfg.duration_s,
                         suite="carry", speed_mps=speed, randomize=cfg.randomize, state=cfg.state, **caps)




def reward_inputs(sim, ref, action: np.ndarray, previous_action: np.ndarray, joint_lower_rad: np.ndarray,
                  joint_upper_rad: np.ndarray, terminated: bool) -> rw.RewardInputs:
    """`RewardInputs` of an `EpisodeSim` with an object at its current state.

    ref: the scenario's `PartnerReference` now. Velocities in the robot's heading frame (pelvis
    yaw); the robot's yaw rate is the pelvis angular velocity about world z.
    """
    d = sim.scene.data
    R = quat_wxyz_to_matrix(d.qpos[3:7])
    R_heading_world = yaw_rotation_2d(float(np.arctan2(R[1, 0], R[0, 0]))).T
    obj = sim.object_state()
    v_ref_world = reference_velocity_world_mps(ref.vel_xy_object_mps, ref.yaw_rate_radps, obj.yaw_rad, d.qpos[0:2],
                                               obj.pos_partner_end_world_m[:2])
    return rw.RewardInputs(
        vel_robot_xy_mps=R_heading_world @ d.qvel[0:2], vel_ref_xy_mps=R_heading_world @ v_ref_world,
        yaw_rate_robot_radps=float((R @ d.qvel[3:6])[2]), yaw_rate_ref_radps=float(ref.yaw_rate_radps),
        vel_object_z_mps=float(obj.vel_com_world_mps[2]), height_partner_end_m=float(obj.pos_partner_end_world_m[2]),
        height_robot_end_m=float(obj.pos_robot_end_world_m[2]), force_partner_xy_N=np.array(sim.last_partner_force[:2]),
        action=np.asarray(action, float), previous_action=np.asarray(previous_action, float),
        joint_pos_rad=d.qpos[JOINT_QPOS].copy(), joint_lower_rad=joint_lower_rad, joint_upper_rad=joint_upper_rad,
        joint_torque_Nm=np.asarray(sim.wbc.last_tau_Nm, float).copy(), terminated=bool(terminated),
    )


def safe_total_reward(x: rw.RewardInputs, w: rw.RewardWeights) -> tuple[float, dict[str, float]]:
    """`total_reward`, except that a non-finite result (a diverged state) gives the termination penalty alone."""
    total, terms = rw.total_reward(x, w)
    if np.isfinite(total):
        return total, terms
    terms = {k: 0.0 for k in terms}
    terms["termination"] = -w.termination
    return -w.termination, terms


@dataclass(frozen=True)
class StepResult:
    """One policy step of one env. obs: WIRE_GROUPS -> flat observation (of the NEW episode after a done).

    terms: (len(REWARD_TERMS),) weighted reward terms. episode: (len(EPISODE_METRICS),) metrics of
    the episode that ended at this step, or None. command_replanned: the walk reference planned
    footsteps from the velocity command during this step (about once per gait step: the steps at
    which the action's vx / vy / wz correction decides where the next foot lands).
    """

    obs: dict[str, np.ndarray]
    reward: float
    terminated: bool
    time_out: bool
    terms: np.ndarray
    episode: np.ndarray | None
    command_replanned: bool = False

    def scalars(self) -> np.ndarray:
        """The scalars of a worker row (STEP_SCALARS,): STEP_SCALAR_HEAD, terms, episode metrics (zeros if none)."""
        ep = self.episode if self.episode is not None else np.zeros(len(EPISODE_METRICS))
        return np.concatenate([[self.reward, self.terminated, self.time_out, self.episode is not None,
                                self.command_replanned], self.terms, ep])


class CollabEnv:
    """One training environment: an `EpisodeSim` stepped at the policy rate, auto-reset on done.

    Counters: `epoch` (set by `reset(epoch)`), `episode` (episodes started in this epoch),
    `episodes_total` (all episodes started, for logging). `curriculum_level`: the curriculum level
    of the episodes it starts (`episode_config`; set by the trainer, effective at the next start).
    """

    def __init__(self, cfg: CollabEnvConfig, env_index: int = 0):
        self.cfg, self.env_index = cfg, int(env_index)
        g1 = load_g1()
        self.joint_lower_rad, self.joint_upper_rad = g1.lower_limits_rad, g1.upper_limits_rad
        self.arm_joint_mask = g1.arm_joint_mask
        self.roles: tuple[str, float | None] = role_schedule(cfg, self.env_index, 0, 0)
        self.controller = ResidualPolicyController(role_at(self.roles, 0.0), cfg.action)
        self.observer = PolicyObserver(g1.nominal_joint_pos_rad(), cfg.student_history, cfg.teacher_history,
                                       groups=("student", "teacher"))
        self.expert = PrivilegedExpert(cfg.expert, cfg.action)
        self.epoch, self.episode, self.episodes_total = 0, 0, 0
        self.curriculum_level = cfg.curriculum.start_level
        self.sim = None
        self._physics_per_policy: int | None = None

    @property
    def dims(self) -> dict[str, int]:
        """Observation group -> size, in WIRE_GROUPS order."""
        return {**self.observer.dims, "expert": ACTION_DIM}

    def counters(self) -> np.ndarray:
        """[epoch, episode, episodes_total] (int64)."""
        return np.array([self.epoch, self.episode, self.episodes_total], dtype=np.int64)

    def set_counters(self, counters: np.ndarray) -> None:
        """Restore `counters()` (takes effect at the next episode start)."""
        self.epoch, self.episode, self.episodes_total = (int(c) for c in counters)

    def reset(self, epoch: int | None = None) -> dict[str, np.ndarray]:
        """Start a new episode (with `epoch`: start reset epoch `epoch` at its episode 0); its first observation."""
        if epoch is not None:
            self.epoch, self.episode = int(epoch), 0
        ep_cfg = episode_config(self.cfg, self.env_index, self.epoch, self.episode, self.curriculum_level)
        self.roles = role_schedule(self.cfg, self.env_index, self.epoch, self.episode)
        self.episode += 1
        self.episodes_total += 1
        self.controller.reset()
        self.controller.role = role_at(self.roles, 0.0)
        self.expert.reset()
        self.sim = EpisodeSim(ep_cfg, controller=self.controller, monitor=False)
        if self._physics_per_policy is None:
            self._physics_per_policy = self._steps_per_policy_step()
        self.observer.reset()
        self.previous_action = np.zeros(ACTION_DIM)
        self._sums = np.zeros(3)  # partner force, velocity error, height error over the episode's steps
        self._steps = 0
        return self._observe()

    def _steps_per_policy_step(self) -> int:
        dt = self.sim.scene.model.opt.timestep
        n = round(self.cfg.policy_dt_s / dt)
        if n < 1 or abs(n * dt - self.cfg.policy_dt_s) > 1e-9 or n % self.sim.decimation != 0:
            raise ValueError(f"CollabEnvConfig.policy_dt_s {self.cfg.policy_dt_s} s must be a multiple of the WBC "
                             f"period {self.sim.decimation * dt} s")
        return n

    def _observe(self) -> dict[str, np.ndarray]:
        sim = self.sim
        t = sim.t_s
        ref = sim.partner_reference(t)
        oracle = sim.goal_command(t, ref)
        goal = policy_goal(role_at(self.roles, t), oracle)
        proprio = sim.proprioception(t)
        obs = self.observer.observe(proprio, sim.privileged(ref), self.previous_action, goal.as_array(),
                                    self.controller.last_estimate_world)
        assist = {}
        if self.cfg.expert.hand_assist_fraction > 0.0:
            assist = dict(hand_jacobians_world=hand_jacobians_world(sim.scene), arm_joint_mask=self.arm_joint_mask,
                          residual_stiffness_Nm_per_rad=sim.wbc.K_residual)
        obs["expert"] = self.expert.action(goal, oracle, sim.last_partner_force[:2],
                                           heading_yaw_rad(proprio.quat_world_root_wxyz),
                                           self.cfg.policy_dt_s, **assist).astype(np.float32)
        self._last_obs = obs
        return obs

    def step(self, action: np.ndarray, auto_reset: bool = True) -> StepResult:
        """Apply `action` (33,) for one policy step; on done, report it and start the next episode.

        auto_reset False: on done, no new episode starts and `obs` is the finished episode's last
        observation (`final_observation`); the next step needs a `reset()` (the Gymnasium contract).
        """
        a = self.controller.set_action(action)
        sim = self.sim
        plans_before = sim.wbc.walk.plans_made
        self.controller.role = role_at(self.roles, sim.t_s)  # the role the observation was made in
        for _ in range(self._physics_per_policy):
            if sim.physics_step():
                break
        if not sim.done:  # monitor=False: the fall check runs here, once per policy step, on the state the policy sees
            reason = sim.failure()
            if reason is not None:
                sim._end(reason)
        fell = sim.reason is not None
        x = reward_inputs(sim, sim.partner_reference(sim.t_s), a, self.previous_action, self.joint_lower_rad,
                          self.joint_upper_rad, terminated=fell)
        reward, terms = safe_total_reward(x, self.cfg.rewards)
        self.previous_action = a
        step_metrics = np.array([rw.partner_force(x.force_partner_xy_N),
                                 float(np.linalg.norm(x.vel_robot_xy_mps - x.vel_ref_xy_mps)),
                                 rw.end_height_difference(x.height_partner_end_m, x.height_robot_end_m)])
        if np.isfinite(step_metrics).all():
            self._sums += step_metrics
            self._steps += 1
        terms_array = np.array([terms[k] for k in REWARD_TERMS])
        replanned = sim.wbc.walk.plans_made != plans_before
        if not sim.done:
            return StepResult(self._observe(), reward, False, False, terms_array, None, replanned)
        episode = np.concatenate([[sim.t_s, float(fell)], self._sums / max(self._steps, 1)])
        obs = self.reset() if auto_reset else self.final_observation()
        return StepResult(obs, reward, fell, not fell, terms_array, episode, replanned)

    def final_observation(self) -> dict[str, np.ndarray]:
        """The observation of the current state of a finished episode; where that state is not
        finite (a diverged simulation), the observation of the policy step before it."""
        try:
            obs = self._observe()
        except ValueError:  # `History` refuses a non-finite frame
            return self._last_obs
        self._last_obs = obs
        return obs


def default_num_envs() -> int:
    """One env per core."""
    return max(1, os.cpu_count() or 1)
