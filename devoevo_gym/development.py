"""Developmental schedules: generation -> morphology coefficients.

A schedule maps a generation (1, 2, ...) to a :class:`Morphology`.  The
paper's schedules move a size parameter s linearly from its start at
generation 1 to 1.0 at the end of development, then keep it adult.  The
muscle model develops every characteristic along it (size s, stiffness s**2,
mass s**3); a characteristic that develops alone follows the same path, the
others staying adult: size s, stiffness s**2, mass s**3, gravity s**3 (the
paper's Figure 4: "the development that happened in Figure 3.C when size,
muscle stiffness and mass develop on their own"; its gravity supplement:
"Gravity develops cubically, in the same fashion as mass").  Its start is
given in the characteristic's own units: mass 0.125 is s = 0.5, stiffness
0.49 is s = 0.7::

    MuscleModel(start_size=0.5, length=2000)   # size s, stiffness s**2, mass s**3
    MusclePath("mass", 0.125, 2000)            # mass s**3 alone, s = 0.5 -> 1 (0.42 halfway)
    Linear("mass", 0.125, 2000)                # mass itself linear, 0.125 -> 1 (0.56 halfway)
    Adult()                                    # the control: adult throughout
    Compose(MusclePath("size", 0.5, 2000), MusclePath("mass", 0.125, 1000))

Compact strings (command line, configs) parse with :func:`parse_schedule`:
``adult``, ``muscle:0.5``, ``size:0.5``, ``stiffness:4``, ``mass:0.125``,
``gravity:0.125`` (the paper's paths, :class:`MusclePath`), and
``linear-size:0.5`` ... ``linear-gravity:0.125`` (:class:`Linear`), each
optionally with ``@LENGTH`` (default 2000), joined with ``+`` to compose:
``size:0.5@2000+mass:0.125@1000``.  Size follows the same path either way.
``fixed-mass:0.1`` (:class:`Fixed`) holds a characteristic in every generation.

The paper's evo-devo (its Figure 8) develops within each episode instead:
``EvoDevo(0.5)``, ``evo-devo:0.5``, is adult at every generation
(:attr:`Schedule.across_generations`), grows the robot in every episode
through the env's kwargs (:attr:`Schedule.env_kwargs`: the starfish gait
env's ``growth_start_size``, size 0.5 until 10 s, adult at 40 s) and has a
run's last 50 generations evaluated again on the adult robot
(:attr:`Schedule.adult_reevaluation`).  The runner's ``RunConfig`` applies the
three; a wrapper, which only changes the morphology between episodes, takes
:func:`parse_generational`.
"""

from __future__ import annotations

import abc
import math
import numbers
import re
from dataclasses import dataclass

import numpy as np

from devoevo_gym.checks import is_number
from devoevo_gym.morphology import Morphology

CHARACTERISTICS = ("size", "stiffness", "mass", "gravity")
#: The power of the size parameter s each characteristic follows in the muscle
#: model, alone or together (gravity: the paper's supplement, "in the same
#: fashion as mass").
EXPONENTS = {"size": 1, "stiffness": 2, "mass": 3, "gravity": 3}
LINEAR_PREFIX = "linear-"
FIXED_PREFIX = "fixed-"
DEFAULT_LENGTH = 2000
EVO_DEVO = "evo-devo"
EVO_DEVO_REEVALUATION = 50      # the paper's evo-devo: its last 50 generations again on the adult robot
#: The env kwargs through which a schedule develops within episodes (none on the adult robot).
EPISODE_KWARGS = ("growth_start_size",)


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

    @property
    def across_generations(self) -> "Schedule":
        """What changes the morphology from generation to generation: the schedule itself,
        but for one that develops within episodes (:class:`EvoDevo`: adult)."""
        return self

    @property
    def env_kwargs(self) -> dict:
        """The env's kwargs of development within each episode (none: ``{}``)."""
        return {}

    @property
    def adult_reevaluation(self) -> int:
        """How many last generations of a run to evaluate again on the adult robot (0: none)."""
        return 0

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


def _check_start(name, start) -> float:
    """``start`` as a float (numpy scalars too), or a ValueError."""
    if not is_number(start) or not math.isfinite(start):
        raise ValueError(f"{name} start value must be a finite number, got {start!r}")
    if name == "gravity" and start < 0 or name != "gravity" and start <= 0:
        bound = ">= 0" if name == "gravity" else "> 0"
        raise ValueError(f"{name} start value must be {bound}, got {start}")
    return float(start)


def _check_reaches_adult(s0: float, what: str) -> None:
    """A linear path from ``s0`` must end at the adult's 1 exactly (1e17 + (1 - 1e17) is 0)."""
    if s0 + (1.0 - s0) != 1.0:
        raise ValueError(f"{what} is too far from the adult (1) for its path to end there in floating point")


def _check_length(length, start: float = 1.0) -> int:
    if not (is_number(length) and isinstance(length, numbers.Integral)) or length < 0:
        raise ValueError(f"development length must be an integer >= 0 generations, got {length!r}")
    if length < 2 and start != 1.0:
        # generation 1 is already adult (the path ends at generation `length`)
        raise ValueError(f"a development over {length} generation{'s' * (length != 1)} never shows its start "
                         f"{start:g}: give a length >= 2 generations (or fixed-CHARACTERISTIC:VALUE for a "
                         f"body that never develops)")
    return int(length)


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


def _check_characteristic(characteristic):
    if characteristic not in CHARACTERISTICS:
        raise ValueError(f"unknown characteristic {characteristic!r}; expected one of {CHARACTERISTICS}")


@dataclass(frozen=True, eq=False)
class _Alone(Schedule):
    """One characteristic develops from ``start`` (generation 1) to adult (``length``), the others adult."""

    characteristic: str
    start: float
    length: int = DEFAULT_LENGTH

    def __post_init__(self):
        _check_characteristic(self.characteristic)
        object.__setattr__(self, "start", _check_start(self.characteristic, self.start))
        object.__setattr__(self, "length", _check_length(self.length, self.start))
        _check_reaches_adult(self._path_start, f"{self.characteristic} start value {self.start!r}")
        Morphology(**self.coefficients(1))            # generation 1 must be a body (float32's range)

    @property
    def _path_start(self) -> float:
        """The start of the linear path that the schedule follows."""
        return self.start


@dataclass(frozen=True, eq=False)
class MusclePath(_Alone):
    """One characteristic alone along the muscle model's path (the paper's schedules).

    The size parameter s goes linearly from ``start ** (1 / k)`` (generation 1)
    to 1 (generation ``length``) and the characteristic is ``s ** k``, with k
    = 1 for size, 2 for stiffness, 3 for mass and gravity; the others stay
    adult.  ``MusclePath("mass", 0.125)`` is the mass of ``MuscleModel(0.5)``.

    :param characteristic: "size", "stiffness", "mass" or "gravity".
    :param start: the characteristic's value at generation 1 (not s).
    """

    @property
    def exponent(self) -> int:
        return EXPONENTS[self.characteristic]

    @property
    def start_size(self) -> float:
        """The size parameter s at generation 1."""
        return float(self.start) ** (1.0 / self.exponent)

    @property
    def _path_start(self) -> float:
        return self.start_size

    def coefficients(self, generation):
        s0 = self.start_size
        s = s0 + (1.0 - s0) * _progress(generation, self.length)
        return {self.characteristic: float(self.start) if s == s0 else s ** self.exponent}

    @property
    def spec(self):
        return f"{self.characteristic}:{_fmt(self.start)}@{self.length}"


@dataclass(frozen=True, eq=False)
class Linear(_Alone):
    """One characteristic itself linear from ``start`` (generation 1) to 1.0 (generation ``length``).

    Not the paper's path for stiffness, mass and gravity (see
    :class:`MusclePath`); for size the two are the same.  String form
    ``linear-mass:0.125@2000``.

    :param characteristic: "size", "stiffness", "mass" or "gravity".
    """

    def coefficients(self, generation):
        p = _progress(generation, self.length)
        return {self.characteristic: self.start + (1.0 - self.start) * p}

    @property
    def spec(self):
        return f"{LINEAR_PREFIX}{self.characteristic}:{_fmt(self.start)}@{self.length}"


@dataclass(frozen=True, eq=False)
class Fixed(Schedule):
    """One characteristic held at ``value`` in every generation, the others adult: a body that
    never develops (the paper's 3D light robots, "evo" at 10 % of the adult mass).  String form
    ``fixed-mass:0.1``.

    :param characteristic: "size", "stiffness", "mass" or "gravity".
    """

    characteristic: str
    value: float

    def __post_init__(self):
        _check_characteristic(self.characteristic)
        object.__setattr__(self, "value", _check_start(self.characteristic, self.value))
        Morphology(**self.coefficients(1))

    def coefficients(self, generation):
        return {self.characteristic: float(self.value)}

    @property
    def spec(self):
        return f"{FIXED_PREFIX}{self.characteristic}:{_fmt(self.value)}"

    @property
    def length(self):
        return 0


@dataclass(frozen=True, eq=False)
class MuscleModel(Schedule):
    """The developmental muscle model: size s, stiffness s**2, mass s**3, s linear in generations."""

    start_size: float
    length: int = DEFAULT_LENGTH

    def __post_init__(self):
        object.__setattr__(self, "start_size", _check_start("size", self.start_size))
        object.__setattr__(self, "length", _check_length(self.length, self.start_size))
        _check_reaches_adult(self.start_size, f"muscle start size {self.start_size!r}")
        Morphology(**self.coefficients(1))

    def coefficients(self, generation):
        s = self.start_size + (1.0 - self.start_size) * _progress(generation, self.length)
        return {"size": s, "stiffness": s ** 2, "mass": s ** 3}

    @property
    def spec(self):
        return f"muscle:{_fmt(self.start_size)}@{self.length}"


@dataclass(frozen=True, eq=False)
class EvoDevo(Schedule):
    """The paper's evo-devo (its Figure 8): development within each episode, none across generations.

    In every episode the robot grows from size ``start_size`` (until 10 s) to
    the adult (at 40 s): the starfish gait env's ``growth_start_size``.  Every
    generation is adult, and the last 50 generations of a run are evaluated
    again on the adult robot without growth.  String form ``evo-devo:0.5``.

    :param start_size: the size at the start of each episode (> 0).
    """

    start_size: float

    def __post_init__(self):
        s = self.start_size
        if not is_number(s) or not (math.isfinite(s) and s > 0):
            raise ValueError(f"evo-devo takes a start size > 0, e.g. evo-devo:0.5, got {self.start_size!r}")
        object.__setattr__(self, "start_size", float(s))

    def coefficients(self, generation):
        return {}

    @property
    def spec(self):
        return f"{EVO_DEVO}:{_fmt(self.start_size)}"

    @property
    def length(self):
        return 0

    @property
    def across_generations(self):
        return Adult()

    @property
    def env_kwargs(self):
        return {EPISODE_KWARGS[0]: float(self.start_size)}

    @property
    def adult_reevaluation(self):
        return EVO_DEVO_REEVALUATION


class Compose(Schedule):
    """Several schedules at once; coefficients multiply (each is 1 where a schedule is silent)."""

    def __init__(self, *schedules: Schedule):
        if not schedules:
            raise ValueError("Compose needs at least one schedule")
        for s in schedules:
            if not isinstance(s, Schedule):
                raise ValueError(f"Compose takes schedules, got {s!r}")
            if s.across_generations is not s:
                raise ValueError(f"{s.spec!r} develops within episodes and cannot be composed with other schedules")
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
    text = repr(float(x)).replace("e+", "e")         # "+" composes schedules: 1e+20 would not parse back
    return text[:-2] if text.endswith(".0") else text


_TERM = re.compile(r"^(?P<name>[a-z][a-z-]*)(?::(?P<start>[^@]+))?(?:@(?P<length>.+))?$")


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


def parse_generational(text, user: str = "this") -> Schedule:
    """:func:`parse_schedule` for what changes the morphology only between episodes (the
    wrappers, RL curricula): ``ValueError`` for a schedule that develops within episodes."""
    schedule = parse_schedule(text)
    if schedule.across_generations is not schedule:
        raise ValueError(f"schedule {schedule.spec!r} develops within episodes, which {user} cannot do; make the "
                         f"env with {schedule.env_kwargs} and use {schedule.across_generations.spec!r} "
                         f"(as the evolution runner does)")
    return schedule


def _parse_term(term: str, text: str) -> Schedule:
    known = ("adult, muscle:S, size:S, stiffness:S, mass:S, gravity:S (the paper's paths: stiffness s^2, "
             "mass and gravity s^3, s linear), or linear-size:S, linear-stiffness:S, linear-mass:S, "
             "linear-gravity:S (the coefficient itself linear); each optionally @LENGTH; fixed-mass:S ... "
             "(held at S in every generation); or evo-devo:S (growth within each episode)")
    m = _TERM.match(term.lower())
    if not term or m is None:
        raise ValueError(f"cannot parse schedule term {term!r} in {text!r}; expected one of {known}")
    name, start, length = m.group("name"), m.group("start"), m.group("length")
    if name == "adult":
        if start is not None or length is not None:
            raise ValueError(f"'adult' takes no start value or length, got {term!r}")
        return Adult()
    if name == EVO_DEVO:
        if start is None or length is not None:
            raise ValueError(f"evo-devo takes a start size and no length, e.g. evo-devo:0.5, got {term!r}")
        try:
            return EvoDevo(float(start))
        except ValueError:
            raise ValueError(f"evo-devo takes a start size > 0, e.g. evo-devo:0.5, got {text!r}") from None
    if name.startswith(FIXED_PREFIX):
        characteristic = name[len(FIXED_PREFIX):]
        if characteristic not in CHARACTERISTICS or start is None or length is not None:
            raise ValueError(f"a fixed term is fixed-CHARACTERISTIC:VALUE with no length, e.g. fixed-mass:0.1 "
                             f"(characteristics {CHARACTERISTICS}), got {term!r} in {text!r}")
        try:
            value = float(start)
        except ValueError:
            raise ValueError(f"value {start!r} in {text!r} is not a number") from None
        return Fixed(characteristic, value)
    linear = name.startswith(LINEAR_PREFIX)
    characteristic = name[len(LINEAR_PREFIX):] if linear else name
    if (linear or characteristic != "muscle") and characteristic not in CHARACTERISTICS:
        raise ValueError(f"unknown characteristic {characteristic!r} in schedule {text!r}; expected one of {known}")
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
    return (Linear if linear else MusclePath)(characteristic, start_value, length_value)
