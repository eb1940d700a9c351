"""External-force disturbances (paper Fig. 5 and 6): a world-frame force on the palms or the torso.

A `ForceDisturbance` is a force schedule: zero until `ramp_start_s`, then a linear ramp from
`start_N` to `end_N` over `ramp_duration_s`, then held at `end_N`, along the fixed unit vector
`direction_world`. The episode loop applies it every physics step through `data.xfrc_applied`:

- target "hands": the total force is split equally over the two hand bodies
  (`Scene.hand_body_ids`, the bodies that hold the wrist F/T sites, so the sensors see it) and
  acts at the hand sites (the palms): xfrc_applied holds the force and the moment
  (p_site - p_com) x F that moves it from the body's centre of mass to the palm;
- target "torso": the whole force on `TORSO_BODY` at its centre of mass.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hybrid_cola.mathutil import cross3
from hybrid_cola.validation import is_finite_nonnegative, is_finite_positive

if TYPE_CHECKING:  # only for annotations: the suites build disturbances without importing MuJoCo
    import mujoco

TARGETS = ("hands", "torso")
TORSO_BODY = "torso_link"
_DIRECTION_WORDS = {(1, 0, 0): "forward", (-1, 0, 0): "backward", (0, 1, 0): "left", (0, -1, 0): "right",
                    (0, 0, 1): "up", (0, 0, -1): "down"}


@dataclass(frozen=True)
class ForceDisturbance:
    """A ramp-then-hold external force, world frame.

    target: "hands" (split equally over both palms) or "torso" (`TORSO_BODY`).
    direction_world: (3,) direction of the force (normalised here; +x is the robot's initial forward).
    start_N, end_N: TOTAL force magnitude at the start and at the end of the ramp (N, >= 0); for
        "hands" each palm gets half.
    ramp_start_s: time the force switches on at start_N (s, >= 0); zero force before.
    ramp_duration_s: ramp length (s, >= 0; 0 = a step to end_N).
    hold_s: how long end_N is held after the ramp (s, > 0), then zero; None = until the episode ends.
        A step with a short hold is an impulse: end_N x hold_s (N s).
    """

    target: str = "hands"
    direction_world: tuple[float, float, float] = (1.0, 0.0, 0.0)
    start_N: float = 0.0
    end_N: float = 20.0
    ramp_start_s: float = 1.0
    ramp_duration_s: float = 1.0
    hold_s: float | None = None

    def __post_init__(self) -> None:
        if self.target not in TARGETS:
            raise ValueError(f"ForceDisturbance.target must be one of {TARGETS}, got {self.target!r}")
        try:
            direction = np.asarray(self.direction_world, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"ForceDisturbance.direction_world must be 3 numbers, got {self.direction_world!r}") from None
        if direction.shape != (3,) or not np.all(np.isfinite(direction)) or np.linalg.norm(direction) < 1e-9:
            raise ValueError(f"ForceDisturbance.direction_world must be a finite non-zero (3,) vector, "
                             f"got {self.direction_world!r}")
        object.__setattr__(self, "direction_world", tuple(float(v) for v in direction / np.linalg.norm(direction)))
        for name in ("start_N", "end_N", "ramp_start_s", "ramp_duration_s"):
            value = getattr(self, name)
            if not is_finite_nonnegative(value):
                raise ValueError(f"ForceDisturbance.{name} must be a finite number >= 0, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.hold_s is not None:
            if not is_finite_positive(self.hold_s):
                raise ValueError(f"ForceDisturbance.hold_s must be None or a finite number > 0, got {self.hold_s!r}")
            object.__setattr__(self, "hold_s", float(self.hold_s))

    def magnitude_N(self, t_s: float) -> float:
        """Total force magnitude at time t_s (N): 0 before ramp_start_s, the ramp, then end_N (for
        hold_s after the ramp, or to the end); 0 after the hold."""
        if t_s < self.ramp_start_s or (self.hold_s is not None and t_s >= self.ramp_end_s + self.hold_s):
            return 0.0
        if self.ramp_duration_s <= 0.0 or t_s >= self.ramp_start_s + self.ramp_duration_s:
            return self.end_N
        alpha = (t_s - self.ramp_start_s) / self.ramp_duration_s
        return self.start_N + alpha * (self.end_N - self.start_N)

    def force_N(self, t_s: float) -> np.ndarray:
        """Total world force (3,) N at time t_s (split over the palms for target "hands")."""
        return self.magnitude_N(t_s) * np.asarray(self.direction_world)

    @property
    def ramp_end_s(self) -> float:
        """Time the force reaches end_N (s)."""
        return self.ramp_start_s + self.ramp_duration_s

    @property
    def label(self) -> str:
        """A short name for tables and row keys, e.g. 'hands 20 N down (10 N/palm), 1 s ramp'.

        The size is end_N (start_N-end_N when start_N > 0); "hands" adds the per-palm share.
        """
        key = tuple(round(v) if abs(abs(v) - 1.0) < 1e-9 or abs(v) < 1e-9 else None for v in self.direction_world)
        word = _DIRECTION_WORDS.get(key, "along (" + ", ".join(f"{v:.2f}" for v in self.direction_world) + ")")
        per_palm = f" ({self._size_text(0.5)}/palm)" if self.target == "hands" else ""
        ramp = f", {self.ramp_duration_s:g} s ramp" if self.ramp_duration_s > 0 else ""
        hold = f" for {self.hold_s:g} s" if self.hold_s is not None else ""
        return f"{self.target} {self._size_text(1.0)}{hold} {word}{per_palm}{ramp}"

    def _size_text(self, scale: float) -> str:
        """'20 N' (end_N x scale), or '10-20 N' when a ramp starts above zero."""
        low = f"{self.start_N * scale:g}-" if self.start_N > 0 and self.ramp_duration_s > 0 else ""
        return f"{low}{self.end_N * scale:g} N"


def disturbance_body_ids(model: mujoco.MjModel, target: str, hand_body_ids: tuple[int, ...]) -> tuple[int, ...]:
    """The bodies a `target` force acts on: the hand bodies, or (`TORSO_BODY`,)."""
    if target == "hands":
        return tuple(int(b) for b in hand_body_ids)
    if target == "torso":
        return (int(model.body(TORSO_BODY).id),)
    raise ValueError(f"target must be one of {TARGETS}, got {target!r}")


def apply_force(data: mujoco.MjData, body_ids: tuple[int, ...], force_world_N: np.ndarray,
                point_site_ids: tuple[int, ...] | None = None) -> None:
    """Set `data.xfrc_applied` of `body_ids` to an equal share of `force_world_N` (3,) N each.

    With `point_site_ids` (one per body) each share acts at that site (needs current kinematics:
    data.site_xpos, data.xipos), i.e. xfrc_applied also gets the moment (p_site - p_com) x F_share.
    Other bodies' xfrc_applied are left as they are.
    """
    share_N = np.asarray(force_world_N, dtype=float) / len(body_ids)
    for k, body in enumerate(body_ids):
        data.xfrc_applied[body, 0:3] = share_N
        if point_site_ids is None:
            data.xfrc_applied[body, 3:6] = 0.0
        else:
            data.xfrc_applied[body, 3:6] = cross3(data.site_xpos[point_site_ids[k]] - data.xipos[body], share_N)
