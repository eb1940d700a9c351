"""How the measured hand wrenches are shared between the hands before the QP is told them.

The closed chain arms-object-arms carries an internal squeeze (equal and opposite hand forces)
that no torque can remove without moving the grasp; telling the QP about it only makes it fight
the torque limits. What balance needs is the net wrench of the object on the robot. Both splits
below drop the squeeze; they differ in the net moment:

- "mean": each hand gets the mean of the two wrenches. The net force is kept, the moment of the
  differential forces (a yaw or roll couple, e.g. a long object turned by its other end) is lost.
- "net_wrench": each hand gets half the net force and half the net moment about the hands'
  midpoint, so the pair exerts exactly the measured net wrench on the robot.

Wrenches are (6,) [force N, torque N m about the hand point], world frame, by the object ON the hand.
"""

from __future__ import annotations

import numpy as np

from hybrid_cola.mathutil import cross3
from hybrid_cola.robots.g1 import SIDES

HAND_LOAD_SPLITS = ("mean", "net_wrench")


def mean_split(wrench_world: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Each hand gets the mean (6,) of the two hand wrenches."""
    mean = 0.5 * (np.asarray(wrench_world["left"], dtype=float) + np.asarray(wrench_world["right"], dtype=float))
    return {s: mean.copy() for s in SIDES}


def net_wrench_split(wrench_world: dict[str, np.ndarray], hand_pos_world_m: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Each hand gets (F / 2, M / 2): F the net force, M the net moment about the midpoint of the
    hands (positions (3,) m, world frame)."""
    mid = 0.5 * (np.asarray(hand_pos_world_m["left"], dtype=float) + np.asarray(hand_pos_world_m["right"], dtype=float))
    force, moment = np.zeros(3), np.zeros(3)
    for s in SIDES:
        w = np.asarray(wrench_world[s], dtype=float)
        force += w[:3]
        moment += w[3:] + cross3(np.asarray(hand_pos_world_m[s], dtype=float) - mid, w[:3])
    half = np.concatenate([0.5 * force, 0.5 * moment])
    return {s: half.copy() for s in SIDES}


def split_hand_load(wrench_world: dict[str, np.ndarray], hand_pos_world_m: dict[str, np.ndarray], split: str) -> dict[str, np.ndarray]:
    """The hand wrenches the QP is told under `split` (one of HAND_LOAD_SPLITS)."""
    if split == "mean":
        return mean_split(wrench_world)
    if split == "net_wrench":
        return net_wrench_split(wrench_world, hand_pos_world_m)
    raise ValueError(f"wbc.hand_load_split must be one of {HAND_LOAD_SPLITS}, got {split!r}")
