"""Checks of numbers and names shared by the config dataclasses and the command line.

Predicates: they say whether a value passes; the caller raises the ValueError (or argparse error)
with a message that names the field or the argument.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def is_int(value: Any) -> bool:
    """An integer (Python or numpy), not a bool."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def is_number(value: Any) -> bool:
    """A real number (Python or numpy int / float), not a bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def is_finite_positive(value: Any) -> bool:
    """A finite number > 0."""
    return is_finite(value) and value > 0


def is_finite(value: Any) -> bool:
    """A finite real number."""
    return is_number(value) and math.isfinite(value)


def is_finite_nonnegative(value: Any) -> bool:
    """A finite number >= 0."""
    return is_finite(value) and value >= 0
