"""The carried objects: rigid boxes of uniform density, long axis = the object's x axis.

The object's frame (see `hybrid_cola/types.py`) has x along the long axis, pointing from the robot's end
to the partner's end; the scene (`sim/scene.py`) puts the partner at the +x end face and the
robot's hands near the -x end face.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_cola.validation import is_finite_nonnegative, is_finite_positive


@dataclass(frozen=True)
class ObjectSpec:
    """One carried object: a solid box (uniform density) of `size_xyz_m`, long axis x.

    name: registry key.
    size_xyz_m: full extents (length x, width y, thickness z), metres.
    mass_kg: total mass (kg).
    rgba: display colour, 4 values in [0, 1].
    leg_length_m: length of 4 visual-only, massless legs hanging below the top (0 = no legs).
    """

    name: str
    size_xyz_m: tuple[float, float, float]
    mass_kg: float
    rgba: tuple[float, float, float, float] = (0.7, 0.5, 0.3, 1.0)
    leg_length_m: float = 0.0

    def __post_init__(self) -> None:
        if len(self.size_xyz_m) != 3 or not all(is_finite_positive(s) for s in self.size_xyz_m):
            raise ValueError(f"ObjectSpec.size_xyz_m must be 3 finite values > 0, got {self.size_xyz_m}")
        if not is_finite_positive(self.mass_kg):
            raise ValueError(f"ObjectSpec.mass_kg must be finite and > 0, got {self.mass_kg}")
        if len(self.rgba) != 4 or not all(0.0 <= c <= 1.0 for c in self.rgba):
            raise ValueError(f"ObjectSpec.rgba must be 4 values in [0, 1], got {self.rgba}")
        if not is_finite_nonnegative(self.leg_length_m):
            raise ValueError(f"ObjectSpec.leg_length_m must be finite and >= 0, got {self.leg_length_m}")

    @property
    def length_m(self) -> float:
        """Extent along the long (x) axis (m)."""
        return float(self.size_xyz_m[0])

    @property
    def half_size_xyz_m(self) -> np.ndarray:
        """Half extents, shape (3,), metres (MuJoCo box `size`)."""
        return 0.5 * np.asarray(self.size_xyz_m, dtype=float)


OBJECTS: dict[str, ObjectSpec] = {
    spec.name: spec
    for spec in (
        ObjectSpec("box", (0.6, 0.4, 0.3), 5.0, (0.72, 0.53, 0.31, 1.0)),
        ObjectSpec("rod", (1.6, 0.04, 0.04), 1.0, (0.6, 0.6, 0.65, 1.0)),
        ObjectSpec("stretcher", (2.0, 0.55, 0.05), 8.0, (0.2, 0.45, 0.3, 1.0)),
        ObjectSpec("desk", (1.2, 0.6, 0.05), 10.0, (0.55, 0.4, 0.25, 1.0), leg_length_m=0.4),
    )
}


def get_object(name: str) -> ObjectSpec:
    """The registered `ObjectSpec` called `name`.

    Raises:
        ValueError: `name` is not in `OBJECTS` (the message lists the known names).
    """
    try:
        return OBJECTS[name]
    except KeyError:
        raise ValueError(f"unknown object {name!r}; choose from {', '.join(OBJECTS)}") from None
