"""The configuration of one episode (`EpisodeConfig`) and its outcome (`EpisodeResult`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from hybrid_cola.controllers.estimation.state_estimator import StateEstimatorConfig
from hybrid_cola.controllers.wbc.config import WBCConfig
from hybrid_cola.sim import scene as scene_mod
from hybrid_cola.sim.disturbance import ForceDisturbance
from hybrid_cola.sim.follower_partner import FollowerParams
from hybrid_cola.sim.objects import OBJECTS
from hybrid_cola.sim.partner import PartnerGains
from hybrid_cola.sim.scenarios import (
    RANDOM_MAX_SPEED_MPS,
    RANDOM_MAX_YAW_RATE_RADPS,
    RANDOM_SPEED_CAP_LIMIT_MPS,
    RANDOM_YAW_RATE_CAP_LIMIT_RADPS,
    SCENARIOS,
    WALK_COMMAND_RANGES,
    WalkCommandRanges,
)
from hybrid_cola.sim.sensor_noise import SensorNoiseConfig
from hybrid_cola.sim.termination import FallCriteria
from hybrid_cola.types import LOG_DT_S, STATE_MODES, check_ablation
from hybrid_cola.validation import is_finite_positive, is_int

__all__ = ["EpisodeConfig", "EpisodeResult", "PARTNER_MODES"]

# How the partner moves: along the scenario's script (it leads, the robot follows), or as a compliant
# human that goes where the object pulls it (`sim.follower_partner`: the robot leads with the goal).
PARTNER_MODES = ("scripted", "follower")


@dataclass(frozen=True)
class EpisodeConfig:
    """One episode. The walk scenarios (`WALK_COMMAND_RANGES`: "walk", "walk-wide") have no object
    and a random command schedule.

    speed_mps: partner speed of the carry scenarios. random_max_speed_mps, random_max_yaw_rate_radps:
    caps of the `random` partner's velocity norm (m/s) and |yaw rate| (rad/s) (`make_scenario`;
    Table II's ranges reach 1.0 m/s and 0.8 rad/s). log_dt_s: logging period.
    settle_s: metrics skip the first settle_s seconds. velocity_window_s: robot and reference
    velocities are averaged over this window (one gait cycle) before comparing, so that the
    step-to-step sway of a walking pelvis is not counted as tracking error.
    randomize: domain randomisation (partner gains x0.8-1.2, object mass x0.8-1.2, friction 0.6-1.4).
    disturbance: an external force on the palms or the torso (`sim.disturbance`), or None.
    policy_file: a learned controller's policy file instead of its shipped checkpoint ("": shipped).
    state: what the controllers act on (`sim.state_source`): "estimated" (sensors with `sensor_noise`
        and the `estimator`) or "true" (the simulator's state).
    partner_mode: one of PARTNER_MODES. "follower": the scenario's motion is the robot's goal
        command only, and the partner is the admittance `follower` (its M and D drawn per seed);
        the velocity metrics compare the robot with the goal, the partner force is the force the
        partner receives.
    ablate: "" or a `types.RESIDUAL_ABLATIONS` channel that a learned controller zeroes (recorded; the
        registry builds the controller with it).
    walk_ranges: a walk scenario's command ranges instead of `WALK_COMMAND_RANGES[scenario]` (None:
        those); ranges of zero width hold one command after the settling second.
    controller, suite and policy_file are recorded with the result; the episode runs the controller
    object it is given (`registry.make_controller` builds it from these names).
    """

    controller: str = "wbc"
    scenario: str = "straight"
    object: str | None = "box"
    seed: int = 0
    duration_s: float = 20.0
    suite: str = "carry"
    speed_mps: float = 0.3
    random_max_speed_mps: float = RANDOM_MAX_SPEED_MPS
    random_max_yaw_rate_radps: float = RANDOM_MAX_YAW_RATE_RADPS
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
    state: str = "estimated"
    sensor_noise: SensorNoiseConfig = field(default_factory=SensorNoiseConfig)
    estimator: StateEstimatorConfig = field(default_factory=StateEstimatorConfig)
    partner_mode: str = "scripted"
    follower: FollowerParams = field(default_factory=FollowerParams)
    ablate: str = ""
    walk_ranges: WalkCommandRanges | None = None

    def __post_init__(self) -> None:
        if self.state not in STATE_MODES:
            raise ValueError(f"state must be one of {', '.join(STATE_MODES)}, got {self.state!r}")
        check_ablation(self.ablate)
        if self.partner_mode not in PARTNER_MODES:
            raise ValueError(f"partner_mode must be one of {', '.join(PARTNER_MODES)}, got {self.partner_mode!r}")
        if self.partner_mode == "follower" and self.object is None:
            raise ValueError("partner_mode 'follower' needs an object to carry")
        if self.disturbance is not None and not isinstance(self.disturbance, ForceDisturbance):
            raise ValueError(f"disturbance must be a ForceDisturbance or None, got {self.disturbance!r}")
        if self.scenario not in WALK_COMMAND_RANGES and self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}; choose from "
                             f"{', '.join((*WALK_COMMAND_RANGES, *SCENARIOS))}")
        if self.object is not None and self.object not in OBJECTS:
            raise ValueError(f"unknown object {self.object!r}; choose from {', '.join(OBJECTS)} or none")
        if not is_finite_positive(self.duration_s):
            raise ValueError(f"duration must be > 0 s, got {self.duration_s}")
        if not is_int(self.seed):
            raise ValueError(f"seed must be an integer, got {self.seed!r}")
        if not 0.0 <= self.speed_mps <= 1.0:
            raise ValueError(f"speed_mps must be in [0, 1] m/s, got {self.speed_mps}")
        for name, top, unit in (("random_max_speed_mps", RANDOM_SPEED_CAP_LIMIT_MPS, "m/s"),
                                ("random_max_yaw_rate_radps", RANDOM_YAW_RATE_CAP_LIMIT_RADPS, "rad/s")):
            if not 0.0 <= getattr(self, name) <= top:
                raise ValueError(f"{name} must be in [0, {top:g}] {unit}, got {getattr(self, name)}")
        if self.scenario in WALK_COMMAND_RANGES and self.object is not None:
            raise ValueError(f"the {self.scenario} scenario has no object: use object=None")
        if self.walk_ranges is not None and (self.scenario not in WALK_COMMAND_RANGES
                                             or not isinstance(self.walk_ranges, WalkCommandRanges)):
            raise ValueError("walk_ranges must be None or a WalkCommandRanges, and only with a walk scenario "
                             f"({', '.join(WALK_COMMAND_RANGES)}), got {self.walk_ranges!r} with {self.scenario!r}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class EpisodeResult:
    """Outcome of one episode. metrics: the METRIC_NAMES of `sim.scoring` (None where undefined), the
    instantaneous velocity errors and "steps" (lift-offs); extras: root_height_drift_m where defined."""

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
