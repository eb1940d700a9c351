"""The landing of the swing in progress moved at every tick of the swing by the capture point's
predicted error at touchdown (docs/wbc-balance.md, "Landing tracking during the swing").

With the ZMP where the plan puts it, the capture-point error e = xi_meas - xi_plan grows as
e(T) = e(t) exp(omega (T - t)) until the touchdown at T; a landing moved by e(T) puts the new
support foot where the measured capture point will be relative to the plan's. The correction is
`gain` x that prediction less a dead-band of its norm, at most `max_m` long, with the landing kept
`min_feet_spacing_m` sideways from the stance foot (`footstep_edits.landing_offset_xy`), low-pass
filtered (`filter_s`: the measured capture point's noise would otherwise shake the swing foot), blended
in over the swing (a smoothstep of the swing's elapsed fraction, so that the swing foot's target does
not jump) and held for the last `freeze_s` before touchdown. The plan itself keeps
its landing; the next replan re-anchors it onto the foot where it landed. World frame, metres.
"""

from __future__ import annotations

import math

import numpy as np

from hybrid_cola.controllers.wbc.config import WalkConfig
from hybrid_cola.controllers.wbc.footstep_edits import landing_offset_xy


def predicted_touchdown_error_xy(error_world_xy: np.ndarray, omega_per_s: float, remaining_s: float) -> np.ndarray:
    """The capture-point error (2,) m at touchdown, `remaining_s` from now, for the error (2,) m now
    and the LIPM's omega (1/s): e exp(omega remaining) (the ZMP as planned until then)."""
    return np.asarray(error_world_xy, dtype=float) * math.exp(omega_per_s * max(remaining_s, 0.0))


def smoothstep(x: float) -> float:
    """3 x^2 - 2 x^3 of x clipped to [0, 1]: 0 and 1 with zero slope at both ends."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


class SwingLandingTracker:
    """The landing offset of the current swing (see the module docstring); `update` every tick in
    single support (a new swing, told by its start time, starts from zero)."""

    def __init__(self, wc: WalkConfig):
        self.wc = wc
        self.reset()

    def reset(self) -> None:
        self._swing_t_start_s: float | None = None
        self._target_xy_m = np.zeros(2)
        self.offset_xy_m = np.zeros(2)

    def update(self, t_s: float, swing_t_start_s: float, swing_t_end_s: float, error_world_xy: np.ndarray,
               omega_per_s: float, T_world_stance: np.ndarray, T_world_landing: np.ndarray, landing_is_left: bool,
               dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(offset (2,) m of the swing foot's target now, its rate (2,) m/s) for the swing
        [swing_t_start_s, swing_t_end_s] (its touchdown), the capture-point error (2,) m now and
        the planned landing (4, 4) next to the stance foot (4, 4)."""
        wc = self.wc
        if swing_t_start_s != self._swing_t_start_s:
            self.reset()
            self._swing_t_start_s = swing_t_start_s
        previous = self.offset_xy_m
        remaining_s = swing_t_end_s - t_s
        if remaining_s > wc.swing_track_freeze_s:
            predicted = predicted_touchdown_error_xy(error_world_xy, omega_per_s, remaining_s)
            target = landing_offset_xy(predicted, T_world_stance, T_world_landing, landing_is_left, wc.swing_track_gain,
                                       wc.swing_track_deadband_m, wc.swing_track_max_m, wc.min_feet_spacing_m)
            alpha = 1.0 if wc.swing_track_filter_s <= 0.0 else dt_s / (wc.swing_track_filter_s + dt_s)
            self._target_xy_m = self._target_xy_m + alpha * (target - self._target_xy_m)
        duration_s = max(swing_t_end_s - swing_t_start_s, 1e-6)
        self.offset_xy_m = self._target_xy_m * smoothstep((t_s - swing_t_start_s) / duration_s)
        return self.offset_xy_m, (self.offset_xy_m - previous) / dt_s
