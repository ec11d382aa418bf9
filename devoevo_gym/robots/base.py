"""What a robot is to its environments and to the tools: the :class:`Robot` object.

A robot subclass holds everything that is particular to one robot, so that the
four env classes of :mod:`devoevo_gym.envs.base` (gait / closed loop, single /
vector) are written once for all robots:

* **facts the tools read without simulating** (class attributes and class
  methods, looked up by env id in :mod:`devoevo_gym.registry`): its name, the
  unit of its distances, whether its episodes draw motor noise, which report
  analyses its runs, its rolling threshold, its gene groups, and what a solver
  spec means for it;
* **its timing and spaces**: the physics step, the settling and episode
  lengths of the closed-loop env, the genotype and command spaces, the size of
  the observation, the rendering rate;
* **its simulation**, configured once per env (solver, motor noise, episode
  options): :meth:`Robot.run_gaits` (whole open-loop episodes ->
  :class:`GaitResult`), :meth:`Robot.rest_world` and, for closed-loop control,
  :meth:`Robot.settled_world`, :meth:`Robot.apply_commands`,
  :meth:`Robot.observe` and :meth:`Robot.draw`.

Methods to override: the abstract ones below.  A robot whose original model
needs other physics can give :meth:`Robot.run_gaits` its own kernel; the
closed-loop methods work on the shared :class:`~devoevo_gym.physics.World`.
"""

from __future__ import annotations

import math
import warnings
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np
from gymnasium import spaces

from devoevo_gym.morphology import Morphology

DIVERGED_REWARD = 0.0               # reward of an episode whose simulation blew up
MAX_COORDINATE = 1e6                # |position| beyond this (m) counts as diverged


def diverged_lanes(world) -> np.ndarray:
    """(n_bodies,) True where the simulation is no longer finite or bounded."""
    n = world.n_bodies
    with np.errstate(invalid="ignore"):
        bounded = (np.abs(world.pos[..., :n]) < MAX_COORDINATE).all(axis=(0, 1))
    return ~(world.finite() & bounded)


def warn_outside_validated_range(robot: str, morphology: Morphology, ranges: dict, checked_by: str) -> None:
    """Warn, once per coefficient and side, where ``morphology`` leaves the ``ranges``
    ({coefficient: (low, high)}) that ``checked_by`` validates the robot's physics over."""
    for name, (low, high) in ranges.items():
        value = getattr(morphology, name)
        if not low <= value <= high:
            # one message per coefficient and side, so a developmental run warns once
            side = f"below {low:g}" if value < low else f"above {high:g}"
            warnings.warn(f"{robot} {name} {side} lies outside the range the physics is validated for "
                          f"({low:g}..{high:g}; {checked_by}): results may be numerical artefacts", stacklevel=4)


def new_key(rng: np.random.Generator) -> np.uint64:
    """A motor-noise stream key drawn from an env's RNG."""
    return rng.integers(np.iinfo(np.uint64).max, dtype=np.uint64, endpoint=True)


@dataclass(frozen=True, eq=False)
class GaitResult(Mapping):
    """Per-lane results of whole gait episodes, each an (n,) array.

    Also a read-only mapping of its field names (``result["fitness"]``), so it
    converts to a dict of arrays (``dict(result)``) for storage.
    """

    fitness: np.ndarray         # the env's reward: the distance, or 0.0 where the simulation diverged
    distance: np.ndarray        # progress of the body centre, in the robot's distance unit
    revolutions: np.ndarray     # signed turns of the body
    rolled: np.ndarray          # |revolutions| >= the robot's rolling threshold
    finite: np.ndarray          # the simulation stayed finite and bounded

    @classmethod
    def measure(cls, world, x0, angle0, metres_per_unit: float, rolling_revolutions: float) -> "GaitResult":
        """The result of the episodes ``world`` has just finished, from the centre's x and
        the body angle at the start of the measure (``x0``, ``angle0``, each (n,))."""
        n = world.n_bodies
        finite = ~diverged_lanes(world)
        distance = np.where(finite, (world.centre()[0, :n] - x0) / metres_per_unit, DIVERGED_REWARD)
        revolutions = np.where(finite, (world.track_angle[:n] - angle0) / (2 * math.pi), 0.0)
        return cls(fitness=distance, distance=distance, revolutions=revolutions,
                   rolled=np.abs(revolutions) >= rolling_revolutions, finite=finite)

    @property
    def diverged(self) -> np.ndarray:
        return ~self.finite

    def info(self) -> dict:
        """The gait envs' ``info`` arrays (:attr:`Robot.gait_info_keys`)."""
        return {k: getattr(self, k) for k in Robot.gait_info_keys}

    def __getitem__(self, key):
        if key not in self._names():
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self):
        return iter(self._names())

    def __len__(self):
        return len(self._names())

    @classmethod
    def _names(cls):
        return tuple(f.name for f in fields(cls))


#: What :meth:`Robot.dynamics` reports until a robot's dynamics change.
FIRST_DYNAMICS = "1"


class Robot(ABC):
    """One robot, configured for one env (see the module docstring).

    :param solver: a solver name (``"converged"``, the default, or ``"paper"``),
        settings or a :class:`~devoevo_gym.physics.Solver`, read by :meth:`resolve_solver`.
    :param motor_noise: False switches the motor noise off (robots without any ignore it).
    """

    # --- facts (class level: the tools read them from the registry) ---------
    name: ClassVar[str]
    distance_unit: ClassVar[str] = "m"          #: unit of distances, rewards and fitness
    metres_per_unit: ClassVar[float] = 1.0      #: ... in metres
    motor_noise: ClassVar[bool] = True  #: its episodes draw motor noise (an instance: whether this one does)
    report: ClassVar[str] = "paper"             #: "paper" (Benureau & Tani's) or "voxel" (Kriegman's)
    rolling_revolutions: ClassVar[float] = 2.0  #: a gait rolls at this many turns of the body
    #: the gait envs' ``info`` keys; the runner records those the records schema names
    gait_info_keys: ClassVar[tuple] = ("distance", "revolutions", "rolled", "finite", "diverged")
    closed_loop_info_keys: ClassVar[tuple] = ("distance", "revolutions", "diverged")
    #: the episode options its gait envs take (``episode_time``, ...); None: not known (a plug-in)
    gait_options: ClassVar[tuple | None] = ()

    # --- timing and spaces of the closed-loop env -----------------------------
    dt: ClassVar[float]
    settle_steps: ClassVar[int]
    episode_steps: ClassVar[int]                #: physics steps from the drop to the end of the episode
    render_fps: ClassVar[int]                   #: the gait envs' frame rate
    command_space: ClassVar[spaces.Box]         #: one closed-loop step's action
    observation_size: ClassVar[int]             #: the closed-loop observation's length

    @classmethod
    def resolve_solver(cls, spec=None):
        """The :class:`~devoevo_gym.physics.Solver` that ``spec`` means for this robot:
        what its envs simulate and its run folders record."""
        from devoevo_gym.physics import Solver

        return Solver.parse(spec)

    @classmethod
    def gene_groups(cls, encoding=None):
        """Groups of genes of the gait genotype that belong together (AFPO's mutation
        rates), for ``encoding`` (None: the default); None if the robot has none."""
        return None

    @classmethod
    def dynamics(cls, env_kwargs=None) -> str:
        """The version of the dynamics that the robot made with ``env_kwargs`` simulates, beyond
        its solver's settings; run folders record it and are resumed only on the same (a
        folder from before the record holds :data:`FIRST_DYNAMICS`)."""
        return FIRST_DYNAMICS

    def __init__(self, solver=None, motor_noise: bool = True):
        if not isinstance(motor_noise, (bool, np.bool_)):
            raise ValueError(f"motor_noise must be True or False, got {motor_noise!r}")
        self.solver = self.resolve_solver(solver)
        self.motor_noise = bool(motor_noise) and type(self).motor_noise

    def check_morphology(self, morphology):
        """``morphology`` as the :class:`~devoevo_gym.Morphology` the envs will simulate, or a
        ValueError if this robot cannot simulate it: envs call it when a morphology is set, so that
        bad input fails there, not deep in a later ``step``."""
        return Morphology.coerce(morphology)

    # --- the simulation --------------------------------------------------------
    @property
    @abstractmethod
    def genotype_space(self) -> spaces.Box:
        """The gait env's action: one normalised genotype."""

    @abstractmethod
    def run_gaits(self, morphologies, genotypes: np.ndarray, keys: np.ndarray, on_frame=None) -> GaitResult:
        """Simulate one whole gait episode per lane.

        :param morphologies: one :class:`~devoevo_gym.Morphology` per lane.
        :param genotypes: (n, genes) float64, finite; the robot checks their range.
        :param keys: (n,) uint64 motor-noise keys (ignored without motor noise).
        :param on_frame: None, or called with the World at every rendered frame (one lane).
        """

    @abstractmethod
    def rest_world(self, morphology):
        """A World of one robot at ``morphology``, at rest (drawn before any episode)."""

    @abstractmethod
    def settled_world(self, morphologies, rngs):
        """A World of the robots dropped and settled, one per morphology (rngs: the lanes' RNGs,
        for their motor-noise keys)."""

    @abstractmethod
    def apply_commands(self, world, commands: np.ndarray) -> None:
        """Hold closed-loop actions (n, command size) as the robots' motor channels."""

    @abstractmethod
    def observe(self, world, elapsed: np.ndarray, angular_velocity: np.ndarray) -> np.ndarray:
        """(n_bodies, observation_size) float32 closed-loop observations.

        :param elapsed: (n,) physics steps since each lane's drop.
        :param angular_velocity: (n,) the body's angular velocity over the last step.
        """

    @abstractmethod
    def draw(self, world, lane: int = 0) -> np.ndarray:
        """An RGB frame of one lane of a gait episode."""

    def draw_closed_loop(self, world, lane: int = 0) -> np.ndarray:
        """An RGB frame of one lane under closed-loop control (default: :meth:`draw`)."""
        return self.draw(world, lane)


class GenericRobot(Robot):
    """The facts the tools assume of a plug-in env's robot (one the registry does not list):
    distances in metres, motor noise, no gene groups, the paper's report.  Not simulated."""

    name = "generic"
    gait_options = None
