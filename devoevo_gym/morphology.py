"""Morphology coefficients, relative to the adult robot (adult = 1)."""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass

import numpy as np


@dataclass(frozen=True)
class Morphology:
    """Coefficients of a robot's body relative to the adult.

    :param size: scales the height of tentacle sections and tips (starfish) or
        the voxels' nominal scale.
    :param stiffness: scales the muscles' stiffness (passive springs unchanged).
    :param mass: scales every particle's mass.
    :param gravity: scales gravity (environmental scaffolding).
    """

    size: float = 1.0
    stiffness: float = 1.0
    mass: float = 1.0
    gravity: float = 1.0

    def __post_init__(self):
        for name in ("size", "stiffness", "mass"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value) and value > 0):
                raise ValueError(f"Morphology {name} must be a finite number > 0, got {value!r}")
        g = self.gravity
        if not (isinstance(g, (int, float, np.floating, np.integer)) and math.isfinite(g) and g >= 0):
            raise ValueError(f"Morphology gravity must be a finite number >= 0, got {g!r}")
        for name in ("size", "stiffness", "mass", "gravity"):
            object.__setattr__(self, name, float(getattr(self, name)))

    def as_array(self) -> np.ndarray:
        """(4,) float32 array: size, stiffness, mass, gravity."""
        return np.array(astuple(self), dtype=np.float32)

    @classmethod
    def coerce(cls, value) -> "Morphology":
        """Accept a Morphology, a mapping of coefficients, or a 4-sequence."""
        if isinstance(value, Morphology):
            return value
        if isinstance(value, dict):
            unknown = set(value) - {"size", "stiffness", "mass", "gravity"}
            if unknown:
                raise ValueError(f"unknown morphology coefficients {sorted(unknown)}")
            return cls(**value)
        try:
            values = [float(v) for v in value]
        except TypeError:
            raise ValueError(f"cannot make a Morphology from {value!r}") from None
        if len(values) != 4:
            raise ValueError(f"a morphology has 4 coefficients (size, stiffness, mass, gravity), got {len(values)}")
        return cls(*values)


ADULT = Morphology()
