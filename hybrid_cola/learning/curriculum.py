"""A curriculum over the `random` partner's ranges (paper Table II): training starts where the
policy succeeds and widens the ranges as its success rises.

The level `l` in [0, 1] sets the caps of the `random` partner's velocity norm and |yaw rate|
(`EpisodeConfig.random_max_speed_mps`, `random_max_yaw_rate_radps`) by linear interpolation
between `speed_caps_mps` / `yaw_rate_caps_radps` (level 0 -> first, level 1 -> second; the
defaults end at Table II's 1.0 m/s and 0.8 rad/s). The trainer updates the level at its segment
boundaries (`learning.train`), from the episodes that ended in the segment: `next_level`. The
level is part of a training checkpoint, so that a resumed run continues the curriculum exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_cola.sim.scenarios import RANDOM_SPEED_CAP_LIMIT_MPS, RANDOM_YAW_RATE_CAP_LIMIT_RADPS

__all__ = ["CurriculumConfig"]


@dataclass(frozen=True)
class CurriculumConfig:
    """The range curriculum. enabled False: every episode keeps the `EpisodeConfig` caps.

    start_level: the level of iteration 0. step: the change of one promotion or demotion.
    promote_above / demote_below: success rates (share of the segment's finished episodes without a
    fall) above which the level rises by `step` / below which it falls by `step`; in between it
    stays. min_episodes: fewer finished episodes in a segment leave the level as it is (too few to
    judge). speed_caps_mps, yaw_rate_caps_radps: (level 0, level 1) caps, m/s and rad/s.
    """

    enabled: bool = False
    start_level: float = 0.0
    step: float = 0.1
    promote_above: float = 0.8
    demote_below: float = 0.5
    min_episodes: int = 16
    speed_caps_mps: tuple[float, float] = (0.3, 1.0)
    yaw_rate_caps_radps: tuple[float, float] = (0.2, 0.8)

    def __post_init__(self) -> None:
        if not 0.0 <= self.start_level <= 1.0:
            raise ValueError(f"CurriculumConfig.start_level must be in [0, 1], got {self.start_level}")
        if not 0.0 < self.step <= 1.0:
            raise ValueError(f"CurriculumConfig.step must be in (0, 1], got {self.step}")
        if not 0.0 <= self.demote_below <= self.promote_above <= 1.0:
            raise ValueError("CurriculumConfig needs 0 <= demote_below <= promote_above <= 1, got "
                             f"{self.demote_below}, {self.promote_above}")
        if not isinstance(self.min_episodes, int) or self.min_episodes < 1:
            raise ValueError(f"CurriculumConfig.min_episodes must be an integer >= 1, got {self.min_episodes!r}")
        for name, top in (("speed_caps_mps", RANDOM_SPEED_CAP_LIMIT_MPS),
                          ("yaw_rate_caps_radps", RANDOM_YAW_RATE_CAP_LIMIT_RADPS)):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi <= top:
                raise ValueError(f"CurriculumConfig.{name} must satisfy 0 <= level-0 cap <= level-1 cap <= {top}, "
                                 f"got {getattr(self, name)}")

    def caps(self, level: float) -> tuple[float, float]:
        """(velocity-norm cap m/s, |yaw rate| cap rad/s) of the `random` partner at `level` in [0, 1]."""
        if not 0.0 <= level <= 1.0:
            raise ValueError(f"curriculum level must be in [0, 1], got {level}")
        (v0, v1), (w0, w1) = self.speed_caps_mps, self.yaw_rate_caps_radps
        return float(v0 + level * (v1 - v0)), float(w0 + level * (w1 - w0))

    def next_level(self, level: float, fell: np.ndarray) -> float:
        """The level after a segment whose finished episodes fell as `fell` (bools, one per episode)."""
        fell = np.asarray(fell, dtype=bool)
        if fell.size < self.min_episodes:
            return float(level)
        success = 1.0 - float(fell.mean())
        if success > self.promote_above:
            level += self.step
        elif success < self.demote_below:
            level -= self.step
        return float(np.clip(round(level, 9), 0.0, 1.0))
