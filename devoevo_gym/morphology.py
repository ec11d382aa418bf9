"""Morphology coefficients, relative to the adult robot (adult = 1)."""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass

import numpy as np

from devoevo_gym.checks import is_number

FLOAT32_TINY = float(np.finfo(np.float32).tiny)
FLOAT32_MAX = float(np.finfo(np.float32).max)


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
        for name in ("size", "stiffness", "mass", "gravity"):
            value = getattr(self, name)
            low = "> 0" if name != "gravity" else ">= 0"
            if not is_number(value):
                raise ValueError(f"Morphology {name} must be a number {low}, got {value!r}")
            if not (math.isfinite(value) and (value > 0 or (name == "gravity" and value == 0))):
                raise ValueError(f"Morphology {name} must be a finite number {low}, got {value!r}")
            # observations are float32: a coefficient must survive the cast, as itself and not 0 or inf
            if not FLOAT32_TINY <= value <= FLOAT32_MAX and value != 0:
                raise ValueError(f"Morphology {name} {value!r} lies outside float32's normal range "
                                 f"({FLOAT32_TINY:.3g}..{FLOAT32_MAX:.3g}); coefficients are relative to the adult")
            object.__setattr__(self, name, float(value))

    def as_array(self) -> np.ndarray:
        """(4,) float32 array: size, stiffness, mass, gravity."""
        return np.array(astuple(self), dtype=np.float32)

    @classmethod
    def coerce(cls, value) -> "Morphology":
        """Accept a Morphology, a mapping of coefficients, or a 4-sequence."""
        if isinstance(value, Morphology):
            return value
        if isinstance(value, (str, bytes)):
            raise ValueError(f"cannot make a Morphology from the string {value!r}: give a Morphology, a dict "
                             "of coefficients or 4 numbers (size, stiffness, mass, gravity)")
        if isinstance(value, dict):
            unknown = set(value) - {"size", "stiffness", "mass", "gravity"}
            if unknown:
                raise ValueError(f"unknown morphology coefficients {sorted(unknown)}")
            return cls(**value)
        try:
            values = list(value)
        except TypeError:
            raise ValueError(f"cannot make a Morphology from {value!r}: give a Morphology, a dict of "
                             "coefficients or 4 numbers (size, stiffness, mass, gravity)") from None
        if len(values) != 4:
            raise ValueError(f"a morphology has 4 coefficients (size, stiffness, mass, gravity), got {len(values)}")
        return cls(*[v.item() if isinstance(v, np.generic) else v for v in values])


ADULT = Morphology()
