"""What the partner (carry scenarios) or the goal command (walk suite) does over time.

Every schedule is a piecewise-constant *target* signal passed through a per-component rate limiter,
evaluated analytically (`RampSchedule`): velocities change with a bounded acceleration, heights with
a bounded rate, so the partner never jerks. All schedules start with `SETTLE_S` of standing still at
the nominal height so the robot settles.

Frames: partner velocities are in the object's heading frame (x from the robot's end towards the
partner's end, see `hybrid_cola.types`); robot commands in the robot's heading frame.
"""

from __future__ import annotations

import bisect
import functools
from dataclasses import dataclass

import numpy as np

from hybrid_cola.mathutil import clamp, clip_array
from hybrid_cola.types import NOMINAL_ROOT_HEIGHT_M, PartnerReference, RobotCommand
from hybrid_cola.validation import is_finite_nonnegative, is_finite_positive

SCENARIOS = ("stand", "straight", "backward", "lateral", "turn", "squat", "slope", "random")
# The carry scenarios the partner leads in: the collab suite's cells and the training env's draws.
COLLAB_SCENARIOS = ("straight", "turn", "backward", "lateral", "squat", "slope")
TERRAINS = ("flat", "slope")

SETTLE_S = 1.0
NOMINAL_END_HEIGHT_M = 0.75  # height of the robot's hands (the object's ends) at the nominal posture
ORACLE_ROOT_HEIGHT_RANGE_M = (0.55, 0.76)

TURN_YAW_RATE_RADPS = 0.3
SQUAT_DEPTH_M = 0.20  # squat goes from the nominal 0.75 m end height down to 0.55 m
SQUAT_HALF_PERIOD_S = 4.0
# caps of the `random` partner (norm of its velocity, |yaw rate|) unless an episode sets its own
# (`EpisodeConfig.random_max_speed_mps`): below Table II's 1.0 m/s and 0.8 rad/s, which the WBC does not track
RANDOM_MAX_SPEED_MPS = 0.5
RANDOM_MAX_YAW_RATE_RADPS = 0.4
# the largest caps an episode may set (the paper's WBC command range reaches 1.2 rad/s)
RANDOM_SPEED_CAP_LIMIT_MPS = 1.0
RANDOM_YAW_RATE_CAP_LIMIT_RADPS = 1.2


@dataclass(frozen=True)
class RampSchedule:
    """Piecewise-constant targets followed through a per-component rate limiter.

    knot_times_s: (K,) strictly increasing switch times, the first 0.0; target k holds on
        [knot_times_s[k], knot_times_s[k+1]).
    targets: K target vectors of dimension D.
    rate_limits: (D,) maximum rate of change of each component (units of the component per s).
    The output starts at targets[0] at t = 0 and moves towards the active target at the limit rate.
    """

    knot_times_s: tuple[float, ...]
    targets: tuple[tuple[float, ...], ...]
    rate_limits: tuple[float, ...]

    def __post_init__(self) -> None:
        times = np.asarray(self.knot_times_s, dtype=float)
        if times.ndim != 1 or times.size == 0 or times[0] != 0.0 or np.any(np.diff(times) <= 0.0):
            raise ValueError(f"RampSchedule.knot_times_s must be increasing from 0.0, got {self.knot_times_s}")
        targets = np.asarray(self.targets, dtype=float)
        if targets.shape != (times.size, len(self.rate_limits)) or not np.all(np.isfinite(targets)):
            raise ValueError(
                f"RampSchedule.targets must be finite with shape {(times.size, len(self.rate_limits))}, "
                f"got {targets.shape}")
        if not all(is_finite_positive(r) for r in self.rate_limits):
            raise ValueError(f"RampSchedule.rate_limits must be finite and > 0, got {self.rate_limits}")

    @functools.cached_property
    def _knot_values(self) -> np.ndarray:
        """(K, D) output of the rate limiter at each knot time."""
        targets = np.asarray(self.targets, dtype=float)
        rates = np.asarray(self.rate_limits, dtype=float)
        values = np.empty_like(targets)
        values[0] = targets[0]
        for k in range(1, len(targets)):
            span_s = self.knot_times_s[k] - self.knot_times_s[k - 1]
            values[k] = _ramp_towards(values[k - 1], targets[k - 1], rates * span_s)
        return values

    @functools.cached_property
    def _target_values(self) -> np.ndarray:
        """(K, D) targets as an array (read at every control tick)."""
        return np.asarray(self.targets, dtype=float)

    @functools.cached_property
    def _rates(self) -> np.ndarray:
        """(D,) rate limits as an array."""
        return np.asarray(self.rate_limits, dtype=float)

    def value(self, t_s: float) -> np.ndarray:
        """(D,) rate-limited output at time t_s >= 0 (the last target holds forever)."""
        if not is_finite_nonnegative(t_s):
            raise ValueError(f"time must be finite and >= 0, got {t_s}")
        k = bisect.bisect_right(self.knot_times_s, t_s) - 1  # knot_times_s is sorted: np.searchsorted's "right"
        elapsed_s = t_s - self.knot_times_s[k]
        return _ramp_towards(self._knot_values[k], self._target_values[k], self._rates * elapsed_s)


def _ramp_towards(start: np.ndarray, target: np.ndarray, max_step: np.ndarray) -> np.ndarray:
    return start + clip_array(target - start, -max_step, max_step)


# Rate limits of the partner reference components [vx, vy, wz, end height].
PARTNER_RATE_LIMITS = (0.5, 0.5, 0.5, 0.1)  # m/s^2, m/s^2, rad/s^2, m/s
# Rate limits of the walk command components [vx, vy, wz, root height].
COMMAND_RATE_LIMITS = (0.5, 0.5, 0.5, 0.1)


@dataclass(frozen=True)
class Scenario:
    """A partner behaviour: `reference(t_s)` gives what the partner does at time t_s.

    schedule components: [vx, vy] object heading frame (m/s), yaw rate (rad/s), end height (m).
    """

    name: str
    terrain: str
    duration_s: float
    schedule: RampSchedule

    def __post_init__(self) -> None:
        if self.terrain not in TERRAINS:
            raise ValueError(f"Scenario.terrain must be one of {TERRAINS}, got {self.terrain!r}")
        if not is_finite_positive(self.duration_s):
            raise ValueError(f"Scenario.duration_s must be finite and > 0, got {self.duration_s}")
        if len(self.schedule.rate_limits) != 4:
            raise ValueError("Scenario.schedule must have 4 components [vx, vy, wz, end height]")

    def reference(self, t_s: float) -> PartnerReference:
        """Partner reference at time t_s (s, >= 0; after `duration_s` the last value holds)."""
        v = self.schedule.value(t_s)
        return PartnerReference(vel_xy_object_mps=v[:2].copy(), yaw_rate_radps=float(v[2]),
                                end_height_m=float(v[3]))


@dataclass(frozen=True)
class RandomPartnerRanges:
    """Sampling ranges of the `random` scenario: paper Table II partner ranges (docs/method.md).

    Each range is intersected with the suite's limits (`max_speed_mps`, `max_yaw_rate_radps` of
    `make_scenario`) and sampled uniformly inside the intersection. `vy_mps` is not in Table II; it
    is kept at the lateral scenario's scale.
    """

    vx_mps: tuple[float, float] = (-0.6, 1.0)
    vy_mps: tuple[float, float] = (-0.15, 0.15)
    yaw_rate_radps: tuple[float, float] = (-0.8, 0.8)
    end_height_m: tuple[float, float] = (0.5, 0.85)
    resample_s: float = 2.0  # twice the goal command rate (4 s)

    def __post_init__(self) -> None:
        for name in ("vx_mps", "vy_mps", "yaw_rate_radps", "end_height_m"):
            _check_range(f"RandomPartnerRanges.{name}", getattr(self, name))
        if not is_finite_positive(self.resample_s):
            raise ValueError(f"RandomPartnerRanges.resample_s must be > 0, got {self.resample_s}")


@dataclass(frozen=True)
class WalkCommandRanges:
    """Sampling ranges of the walk suite's goal command (robot heading frame)."""

    vx_mps: tuple[float, float] = (-0.3, 0.4)
    vy_mps: tuple[float, float] = (-0.15, 0.15)
    wz_radps: tuple[float, float] = (-0.4, 0.4)
    root_height_m: tuple[float, float] = (0.60, 0.76)
    settle_root_height_m: float = NOMINAL_ROOT_HEIGHT_M

    def __post_init__(self) -> None:
        for name in ("vx_mps", "vy_mps", "wz_radps", "root_height_m"):
            _check_range(f"WalkCommandRanges.{name}", getattr(self, name))
        if not is_finite_positive(self.settle_root_height_m):
            raise ValueError(f"WalkCommandRanges.settle_root_height_m must be > 0, got {self.settle_root_height_m}")


def _check_range(name: str, bounds: tuple[float, float]) -> None:
    if len(bounds) != 2 or not all(np.isfinite(bounds)) or bounds[0] > bounds[1]:
        raise ValueError(f"{name} must be a finite (low, high) with low <= high, got {bounds}")


# The walk scenarios (no object, seeded random goal commands) and their command ranges: "walk" is
# the WBC's comfortable range, "walk-wide" the ranges of the paper's WBC (docs/method.md).
WALK_COMMAND_RANGES: dict[str, WalkCommandRanges] = {
    "walk": WalkCommandRanges(),
    "walk-wide": WalkCommandRanges(vx_mps=(-0.6, 1.0), vy_mps=(-0.3, 0.3), wz_radps=(-0.8, 0.8),
                                   root_height_m=(0.55, 0.80)),
}


def _intersect(bounds: tuple[float, float], limit: float) -> tuple[float, float]:
    low, high = max(bounds[0], -limit), min(bounds[1], limit)
    if low > high:
        raise ValueError(f"range {bounds} does not intersect [-{limit}, {limit}]")
    return low, high


def _knot_times(duration_s: float, period_s: float) -> list[float]:
    """[0, SETTLE_S, SETTLE_S + period, ...] up to (excluding) duration_s."""
    times = [0.0]
    t = SETTLE_S
    while t < duration_s:
        times.append(t)
        t += period_s
    return times


def make_scenario(
    name: str,
    seed: int,
    speed_mps: float = 0.3,
    duration_s: float = 20.0,
    *,
    nominal_end_height_m: float = NOMINAL_END_HEIGHT_M,
    max_speed_mps: float = RANDOM_MAX_SPEED_MPS,
    max_yaw_rate_radps: float = RANDOM_MAX_YAW_RATE_RADPS,
    random_ranges: RandomPartnerRanges = RandomPartnerRanges(),
    turn_lever_arm_m: float = 0.0,
) -> Scenario:
    """Build one of `SCENARIOS`.

    After SETTLE_S (1 s) of standing at `nominal_end_height_m`:
    stand: keep standing; straight / slope: +x at speed_mps (slope on "slope" terrain);
    backward: -x at speed_mps; lateral: +y at speed_mps / 2; turn: +x at speed_mps / 2 with
    0.3 rad/s yaw rate; squat: no motion, end height alternates every 4 s between nominal - 0.2 m
    and nominal (8 s period); random: velocity, yaw rate and end height re-sampled every 2 s
    from `random_ranges` limited to max_speed_mps (norm of the velocity) and max_yaw_rate_radps,
    drawn with numpy.random.default_rng(seed) (deterministic; `seed` is unused otherwise).

    The velocities above are those of the robot's end of the object. The partner end, which is
    `turn_lever_arm_m` ahead of it along the object, also moves sideways at yaw_rate *
    turn_lever_arm_m (rigid-body transport), so that in turns the robot's end moves along the
    object like a trailer: a follower walks forward and turns instead of side-stepping.
    """
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS)}")
    for label, value in (("speed_mps", speed_mps), ("max_speed_mps", max_speed_mps),
                         ("max_yaw_rate_radps", max_yaw_rate_radps)):
        if not is_finite_nonnegative(value):
            raise ValueError(f"{label} must be finite and >= 0, got {value}")
    if not is_finite_positive(duration_s):
        raise ValueError(f"duration_s must be finite and > 0, got {duration_s}")
    h0 = nominal_end_height_m
    stand = (0.0, 0.0, 0.0, h0)
    motion = {
        "stand": stand,
        "straight": (speed_mps, 0.0, 0.0, h0),
        "slope": (speed_mps, 0.0, 0.0, h0),
        "backward": (-speed_mps, 0.0, 0.0, h0),
        "lateral": (0.0, 0.5 * speed_mps, 0.0, h0),
        "turn": (0.5 * speed_mps, 0.0, min(TURN_YAW_RATE_RADPS, max_yaw_rate_radps), h0),
    }
    if name in motion:
        times = [0.0, SETTLE_S] if duration_s > SETTLE_S else [0.0]
        targets = [stand, motion[name]][: len(times)]
    elif name == "squat":
        times = _knot_times(duration_s, SQUAT_HALF_PERIOD_S)
        targets = [stand] + [(0.0, 0.0, 0.0, h0 - SQUAT_DEPTH_M if k % 2 == 0 else h0)
                             for k in range(len(times) - 1)]
    else:  # random
        times = _knot_times(duration_s, random_ranges.resample_s)
        targets = [stand] + _sample_random_targets(
            np.random.default_rng(seed), len(times) - 1, random_ranges, max_speed_mps, max_yaw_rate_radps)
    # targets give the motion of the robot's end; the partner end (turn_lever_arm_m ahead of it)
    # adds the rigid-body term w x r: a sideways velocity w * turn_lever_arm_m
    targets = [(vx, vy + wz * turn_lever_arm_m, wz, h) for vx, vy, wz, h in targets]
    schedule = RampSchedule(tuple(times), tuple(tuple(map(float, x)) for x in targets), PARTNER_RATE_LIMITS)
    return Scenario(name=name, terrain="slope" if name == "slope" else "flat",
                    duration_s=float(duration_s), schedule=schedule)


def _sample_random_targets(rng: np.random.Generator, count: int, ranges: RandomPartnerRanges,
                           max_speed_mps: float, max_yaw_rate_radps: float) -> list[tuple[float, ...]]:
    vx_range = _intersect(ranges.vx_mps, max_speed_mps)
    vy_range = _intersect(ranges.vy_mps, max_speed_mps)
    wz_range = _intersect(ranges.yaw_rate_radps, max_yaw_rate_radps)
    targets = []
    for _ in range(count):
        vel_xy = np.array([rng.uniform(*vx_range), rng.uniform(*vy_range)])
        speed = float(np.linalg.norm(vel_xy))
        if speed > max_speed_mps:
            vel_xy *= max_speed_mps / speed
        targets.append((vel_xy[0], vel_xy[1], rng.uniform(*wz_range), rng.uniform(*ranges.end_height_m)))
    return targets


@dataclass(frozen=True)
class CommandSchedule:
    """Goal commands of the walk suite; schedule components [vx, vy, wz, root height]."""

    duration_s: float
    schedule: RampSchedule

    def command(self, t_s: float) -> RobotCommand:
        """Robot command at time t_s (s, >= 0)."""
        return RobotCommand.from_array(self.schedule.value(t_s))


def make_command_schedule(seed: int, duration_s: float = 20.0, resample_s: float = 4.0,
                          ranges: WalkCommandRanges = WalkCommandRanges()) -> CommandSchedule:
    """Random walk-suite commands: SETTLE_S standing at `ranges.settle_root_height_m`, then
    (vx, vy, wz, root height) drawn uniformly from `ranges` every `resample_s`, with
    numpy.random.default_rng(seed) (deterministic), rate-limited by COMMAND_RATE_LIMITS."""
    if not is_finite_positive(duration_s):
        raise ValueError(f"duration_s must be finite and > 0, got {duration_s}")
    if not is_finite_positive(resample_s):
        raise ValueError(f"resample_s must be finite and > 0, got {resample_s}")
    rng = np.random.default_rng(seed)
    times = _knot_times(duration_s, resample_s)
    targets = [(0.0, 0.0, 0.0, ranges.settle_root_height_m)]
    for _ in range(len(times) - 1):
        targets.append(tuple(float(rng.uniform(*bounds)) for bounds in
                             (ranges.vx_mps, ranges.vy_mps, ranges.wz_radps, ranges.root_height_m)))
    return CommandSchedule(float(duration_s), RampSchedule(tuple(times), tuple(targets), COMMAND_RATE_LIMITS))


def oracle_command(
    ref: PartnerReference,
    root_height_m: float = NOMINAL_ROOT_HEIGHT_M,
    *,
    nominal_end_height_m: float = NOMINAL_END_HEIGHT_M,
    root_height_range_m: tuple[float, float] = ORACLE_ROOT_HEIGHT_RANGE_M,
    lever_arm_m: float = 0.0,
) -> RobotCommand:
    """The command an oracle leader would give the robot to move with the partner.

    The robot faces along the object, so its heading frame is the object's heading frame:
    vx, vy = ref velocity (+ the rigid-body lever-arm term -wz * lever_arm_m on vy, where
    lever_arm_m is the distance from the partner end back to the robot's root along the object;
    0 copies the partner end's velocity), wz = ref yaw rate. The root height follows the end
    height: root_height_m + (ref.end_height_m - nominal_end_height_m), clipped to
    root_height_range_m (so non-squat references give root_height_m itself).
    """
    vx, vy = (float(v) for v in ref.vel_xy_object_mps)
    root_m = clamp(root_height_m + ref.end_height_m - nominal_end_height_m, *root_height_range_m)
    return RobotCommand(vx_mps=vx, vy_mps=vy - float(ref.yaw_rate_radps) * lever_arm_m,
                        wz_radps=float(ref.yaw_rate_radps), root_height_m=root_m)
