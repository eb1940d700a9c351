"""The velocity command the step planner plans for: the command extrapolated over the plan's delay
(docs/wbc-balance.md, "Command preview").

A step planned at a replan is walked about one step period later: its landing ends the swing in
progress and the CoM covers it over the next step. Planned with the command of the replan, the
robot trails a ramping command by ~0.5 s. The preview plans with

    c_plan = clip(c + clip(lead_s * r, -lead_max, +lead_max), command limits)

where c = [vx m/s, vy m/s, wz rad/s] is the (clamped) command and r (3,) its rate, a first-order
low-pass (time constant `filter_s`) of the finite-difference rate clipped to `rate_max`. A held
command previews as itself; a ramp of rate a previews as c + min(lead_s a, lead_max) once the
filter has settled.
"""

from __future__ import annotations

import numpy as np

from hybrid_cola.controllers.wbc.config import CommandPreviewConfig


class CommandPreview:
    """Command extrapolation for the step planner, one instance per walk (it keeps the last command).

    limits_lo, limits_hi: the command limits (3,) [vx m/s, vy m/s, wz rad/s] the preview is clipped to.
    """

    def __init__(self, cfg: CommandPreviewConfig, limits_lo: np.ndarray, limits_hi: np.ndarray):
        self.cfg = cfg
        self.lo = np.asarray(limits_lo, dtype=float).reshape(3)
        self.hi = np.asarray(limits_hi, dtype=float).reshape(3)
        self.rate_max = np.asarray(cfg.rate_max, dtype=float)
        self.lead_max = np.asarray(cfg.lead_max, dtype=float)
        self.rate = np.zeros(3)  # filtered command rate [m/s2, m/s2, rad/s2]
        self._last: np.ndarray | None = None

    def update(self, command: np.ndarray, dt_s: float) -> np.ndarray:
        """Take the command (3,) [vx, vy, wz] of this tick, `dt_s` (s, > 0) after the previous one,
        and return the command to plan for (3,); `lead_s` 0 returns the command itself."""
        command = np.asarray(command, dtype=float).reshape(3)
        if self.cfg.lead_s <= 0.0:
            return command.copy()
        if self._last is not None:
            raw = np.clip((command - self._last) / dt_s, -self.rate_max, self.rate_max)
            alpha = dt_s / (dt_s + self.cfg.filter_s)
            self.rate += alpha * (raw - self.rate)
        self._last = command.copy()
        offset = np.clip(self.cfg.lead_s * self.rate, -self.lead_max, self.lead_max)
        return np.clip(command + offset, self.lo, self.hi)
