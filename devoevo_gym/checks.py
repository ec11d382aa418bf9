"""Checks of user input shared by the envs, the schedules and the wrappers (no physics imported):
numbers are Python's or numpy's, and never bools; counts are never rounded."""

from __future__ import annotations

import numbers

import numpy as np


def is_number(value) -> bool:
    """A real number of Python or numpy (``np.float32(0.5)``, ``np.int64(3)``), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def check_count(value, name: str, low: int = 1) -> int:
    """``value`` as an int >= ``low``, or a ValueError: no silent rounding of 2.7 or "2", no bools."""
    if not (is_number(value) and isinstance(value, numbers.Integral)) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)
