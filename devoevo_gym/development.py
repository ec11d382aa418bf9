"""Developmental schedules: generation -> morphology coefficients.

A schedule maps a generation (1, 2, ...) to a :class:`Morphology`.  The
paper's schedules move a coefficient linearly from its start value at
generation 1 to the adult value 1.0 at the end of development, then keep it
adult::

    Linear("size", start=0.5, length=2000)     # size 0.5 -> 1 over 2000 generations
    MuscleModel(start_size=0.5, length=2000)   # size s, stiffness s**2, mass s**3
    Adult()                                    # the control: adult throughout
    Compose(Linear("size", 0.5, 2000), Linear("mass", 0.125, 1000))

Compact strings (command line, configs) parse with :func:`parse_schedule`:
``adult``, ``muscle:0.5``, ``size:0.5``, ``stiffness:4``, ``mass:0.125``,
``gravity:0.125``, each optionally with ``@LENGTH`` (default 2000), joined
with ``+`` to compose: ``size:0.5@2000+mass:0.125@1000``.
"""

from __future__ import annotations

import abc
import math
import re
from dataclasses import dataclass

import numpy as np

from devoevo_gym.morphology import Morphology

CHARACTERISTICS = ("size", "stiffness", "mass", "gravity")
DEFAULT_LENGTH = 2000


class Schedule(abc.ABC):
    """Base class: ``schedule(generation) -> Morphology``; ``spec`` is its string form."""

    def __call__(self, generation: int) -> Morphology:
        return Morphology(**self.coefficients(_check_generation(generation)))

    @abc.abstractmethod
    def coefficients(self, generation: int) -> dict:
        """The non-adult coefficients at ``generation`` (absent ones are 1)."""

    @property
    @abc.abstractmethod
    def spec(self) -> str:
        """The compact string form, parsed back by :func:`parse_schedule`."""

    @property
    @abc.abstractmethod
    def length(self) -> int:
        """Last generation of development (0: adult throughout)."""

    def __str__(self):
        return self.spec

    def __eq__(self, other):
        return isinstance(other, Schedule) and self.spec == other.spec

    def __hash__(self):
        return hash(self.spec)


def _check_generation(generation) -> int:
    if isinstance(generation, bool) or not isinstance(generation, (int, np.integer)):
        raise ValueError(f"a generation is a positive integer, got {generation!r}")
    generation = int(generation)
    if generation < 1:
        raise ValueError(f"generations count from 1, got {generation}")
    return generation


def _progress(generation: int, length: int) -> float:
    """0 at generation 1, 1 at generation ``length`` and after."""
    if length <= 1:
        return 1.0
    return min(1.0, (generation - 1) / (length - 1))


def _check_start(name, start):
    if not (isinstance(start, (int, float)) and math.isfinite(start)):
        raise ValueError(f"{name} start value must be a finite number, got {start!r}")
    if name == "gravity" and start < 0 or name != "gravity" and start <= 0:
        bound = ">= 0" if name == "gravity" else "> 0"
        raise ValueError(f"{name} start value must be {bound}, got {start}")


def _check_length(length):
    if isinstance(length, bool) or not isinstance(length, int) or length < 0:
        raise ValueError(f"development length must be an integer >= 0 generations, got {length!r}")


class Adult(Schedule):
    """No development: adult coefficients at every generation."""

    def coefficients(self, generation):
        return {}

    @property
    def spec(self):
        return "adult"

    @property
    def length(self):
        return 0

    def __repr__(self):
        return "Adult()"


@dataclass(frozen=True, eq=False)
class Linear(Schedule):
    """One characteristic from ``start`` (generation 1) to 1.0 (generation ``length``).

    :param characteristic: "size", "stiffness", "mass" or "gravity".
    """

    characteristic: str
    start: float
    length: int = DEFAULT_LENGTH

    def __post_init__(self):
        if self.characteristic not in CHARACTERISTICS:
            raise ValueError(f"unknown characteristic {self.characteristic!r}; expected one of {CHARACTERISTICS}")
        _check_start(self.characteristic, self.start)
        _check_length(self.length)

    def coefficients(self, generation):
        p = _progress(generation, self.length)
        return {self.characteristic: self.start + (1.0 - self.start) * p}

    @property
    def spec(self):
        return f"{self.characteristic}:{_fmt(self.start)}@{self.length}"


@dataclass(frozen=True, eq=False)
class MuscleModel(Schedule):
    """The developmental muscle model: size s, stiffness s**2, mass s**3, s linear in generations."""

    start_size: float
    length: int = DEFAULT_LENGTH

    def __post_init__(self):
        _check_start("size", self.start_size)
        _check_length(self.length)

    def coefficients(self, generation):
        s = self.start_size + (1.0 - self.start_size) * _progress(generation, self.length)
        return {"size": s, "stiffness": s ** 2, "mass": s ** 3}

    @property
    def spec(self):
        return f"muscle:{_fmt(self.start_size)}@{self.length}"


class Compose(Schedule):
    """Several schedules at once; coefficients multiply (each is 1 where a schedule is silent)."""

    def __init__(self, *schedules: Schedule):
        if not schedules:
            raise ValueError("Compose needs at least one schedule")
        for s in schedules:
            if not isinstance(s, Schedule):
                raise ValueError(f"Compose takes schedules, got {s!r}")
        self.schedules = tuple(schedules)

    def coefficients(self, generation):
        out = {}
        for s in self.schedules:
            for k, v in s.coefficients(generation).items():
                out[k] = out.get(k, 1.0) * v
        return out

    @property
    def spec(self):
        return "+".join(s.spec for s in self.schedules)

    @property
    def length(self):
        return max(s.length for s in self.schedules)

    def __repr__(self):
        return f"Compose{self.schedules!r}"


def _fmt(x: float) -> str:
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text


_TERM = re.compile(r"^(?P<name>[a-z]+)(?::(?P<start>[^@]+))?(?:@(?P<length>.+))?$")


def parse_schedule(text) -> Schedule:
    """Parse the compact form (see the module docstring); ``ValueError`` on anything malformed."""
    if isinstance(text, Schedule):
        return text
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"a schedule is a non-empty string such as 'muscle:0.5@2000', got {text!r}")
    terms = [t.strip() for t in text.strip().split("+")]
    schedules = [_parse_term(t, text) for t in terms]
    if len(schedules) == 1:
        return schedules[0]
    if any(isinstance(s, Adult) for s in schedules):
        raise ValueError(f"'adult' cannot be combined with other schedules in {text!r}")
    return Compose(*schedules)


def _parse_term(term: str, text: str) -> Schedule:
    known = "adult, muscle:S, size:S, stiffness:S, mass:S, gravity:S (each optionally @LENGTH)"
    m = _TERM.match(term.lower())
    if not term or m is None:
        raise ValueError(f"cannot parse schedule term {term!r} in {text!r}; expected one of {known}")
    name, start, length = m.group("name"), m.group("start"), m.group("length")
    if name == "adult":
        if start is not None or length is not None:
            raise ValueError(f"'adult' takes no start value or length, got {term!r}")
        return Adult()
    if name != "muscle" and name not in CHARACTERISTICS:
        raise ValueError(f"unknown characteristic {name!r} in schedule {text!r}; expected one of {known}")
    if start is None:
        raise ValueError(f"schedule term {term!r} needs a start value, e.g. '{name}:0.5'")
    try:
        start_value = float(start)
    except ValueError:
        raise ValueError(f"start value {start!r} in {text!r} is not a number") from None
    try:
        length_value = DEFAULT_LENGTH if length is None else int(length)
    except ValueError:
        raise ValueError(f"development length {length!r} in {text!r} is not an integer") from None
    if name == "muscle":
        return MuscleModel(start_value, length_value)
    return Linear(name, start_value, length_value)
