"""The ask/tell optimiser protocol on normalised genotypes.

Every optimiser works on genotypes normalised to [0, 1] per gene and
**maximises** fitness.  A generation is::

    genotypes = opt.ask()            # (n, dim) array in [0, 1]
    fitness = evaluate(genotypes)    # (n,) floats, higher is better
    opt.tell(genotypes, fitness)

After ``ask``, ``opt.member_ids`` and ``opt.parent_ids`` (both ``(n,)`` int
arrays) identify the asked members and their parents (-1 for a member with
none), so genealogies can be recorded.  An optimiser owns its
``numpy.random.Generator``; ``state_dict()`` returns a JSON-serialisable dict
(no pickle) that ``load_state_dict`` restores exactly, including the RNG.

As in pycma, ``stop()`` returns the termination conditions that hold (an
empty dict, falsy, while the optimiser wants to go on; the runner ends a run
early when it is not empty) and ``best`` the best member told so far.

An optimiser also owns the meaning of the command line's ``--population``:
the class method :meth:`Optimizer.parse_population` turns that text into
constructor arguments, or refuses it with a ``ValueError``; and
``evaluations_per_generation`` says what a generation costs.

Writing one (as evosax's ``algorithms/base.py``): ``ask`` and ``tell`` are
fixed template methods that check, store and track the best; an optimiser
implements only

* ``_ask() -> (n, dim) array``: sample a generation.  It may set
  ``member_ids``/``parent_ids`` (with :meth:`Optimizer._new_ids`); if it
  leaves them, every genotype is a new member without a parent.
* ``_tell(genotypes, fitness)``: update on the told generation, already
  checked: ``(n, dim)`` float64 genotypes of the shape last asked, ``(n,)``
  finite float64 fitness.  ``best`` is updated after it returns.

A subclass that overrides ``ask`` and ``tell`` whole (the protocol of
devoevo-gym 0.3) still works; it then checks and calls :meth:`Optimizer._update_best`
itself, as it did.
"""

from __future__ import annotations

import abc
import inspect
from typing import NamedTuple

import numpy as np


class Best(NamedTuple):
    """The best member told so far: its genotype, its fitness, its member id."""
    genotype: np.ndarray
    fitness: float
    member: int


class Optimizer(abc.ABC):
    """Base class of ask/tell optimisers (maximising).

    :param dim: number of genes.
    :param seed: seed of the optimiser's own RNG.

    Subclasses implement :meth:`_ask` and :meth:`_tell`; they number their
    members with :meth:`_new_ids` (the counter is checkpointed here).
    """

    name = "optimizer"

    #: The constructor parameter that takes the env's gene groups (genes that
    #: belong together, e.g. one group per voxel for the voxel robot), or None
    #: if the optimiser has no use for them.
    gene_groups_parameter: str | None = None

    #: The constructor parameter in which experiment files resolve the value
    #: ``"development"`` to the condition's development length in generations
    #: (AFPO's ``reevaluate``: re-evaluate while the body develops), or None.
    development_parameter: str | None = None

    def __init__(self, dim: int, seed: int = 0):
        if int(dim) < 1:
            raise ValueError(f"dim must be >= 1, got {dim}")
        self.dim = int(dim)
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.member_ids = np.zeros(0, dtype=np.int64)
        self.parent_ids = np.zeros(0, dtype=np.int64)
        self.next_id = 0
        self._best: Best | None = None
        self._last_ask: np.ndarray | None = None      # the genotypes of the ask not told yet

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        # the protocol of 0.3: ask and tell overridden whole, no _ask/_tell
        for public, private in (("ask", "_ask"), ("tell", "_tell")):
            if getattr(cls, public) is not getattr(Optimizer, public) and \
                    getattr(getattr(cls, private), "__isabstractmethod__", False):
                setattr(cls, private, _overridden(public))

    # --- the protocol: fixed template methods ------------------------------------

    def ask(self) -> np.ndarray:
        """The genotypes to evaluate, shape (n, dim), values in [0, 1] (those of :meth:`_ask`, checked).

        :raises ValueError: if :meth:`_ask` returned another shape, non-finite genes, or
            ``member_ids``/``parent_ids`` of another length.
        """
        members = self.member_ids
        genotypes = np.array(self._ask(), dtype=np.float64)
        who = f"{type(self).__name__}._ask"
        if genotypes.ndim != 2 or genotypes.shape[1] != self.dim or len(genotypes) == 0:
            raise ValueError(f"{who} returned genotypes of shape {genotypes.shape}, expected (n, {self.dim}) "
                             f"with n >= 1")
        if not np.isfinite(genotypes).all():
            raise ValueError(f"{who} returned non-finite genes (NaN or inf)")
        n = len(genotypes)
        if self.member_ids is members:      # _ask numbered no one: new members without parents
            self.member_ids = self._new_ids(n)
            self.parent_ids = np.full(n, -1, dtype=np.int64)
        if len(self.member_ids) != n or len(self.parent_ids) != n:
            raise ValueError(f"{who} returned {n} genotypes but set {len(self.member_ids)} member_ids and "
                             f"{len(self.parent_ids)} parent_ids")
        self._last_ask = genotypes
        return genotypes.copy()

    def tell(self, genotypes: np.ndarray, fitness: np.ndarray) -> None:
        """Report the fitness (higher is better) of the genotypes just asked.

        :raises ValueError: if nothing is asked, the genotypes are not of the last ask's
            shape, or the fitness is not one finite number per genotype.
        """
        genotypes, fitness = self._check_tell(genotypes, fitness)
        if self._last_ask is None:
            raise ValueError("tell: nothing to tell: call ask() first (each ask is told once)")
        if genotypes.shape != self._last_ask.shape:
            raise ValueError(f"tell: pass back the genotypes of the last ask() (shape {self._last_ask.shape}), "
                             f"got shape {genotypes.shape}")
        self._tell(genotypes, fitness)
        self._last_ask = None
        self._update_best(genotypes, fitness)

    # --- what an optimiser implements ----------------------------------------------

    @abc.abstractmethod
    def _ask(self) -> np.ndarray:
        """Sample a generation: an (n, dim) array in [0, 1].  May set ``member_ids`` and
        ``parent_ids`` (default: new members without parents)."""

    @abc.abstractmethod
    def _tell(self, genotypes: np.ndarray, fitness: np.ndarray) -> None:
        """Update on the last ask's ``genotypes`` ((n, dim) float64) and their ``fitness``
        ((n,) float64, finite), both checked by :meth:`tell`."""

    def stop(self) -> dict:
        """The termination conditions that hold, as ``{name: value}`` (pycma's ``stop()``);
        empty (falsy) while the optimiser wants to go on.  This one never stops."""
        return {}

    @property
    def best(self) -> Best | None:
        """The best member told so far (one evaluation of it: under motor noise or
        development, a lucky one), or None before the first ``tell``."""
        return self._best

    @property
    def evaluations_per_generation(self) -> int:
        """Evaluations a generation costs once the run is under way.  This default
        is the size of the last ``ask``; optimisers whose first generation differs
        say so."""
        return len(self.member_ids)

    @classmethod
    def parse_population(cls, text) -> dict:
        """Constructor arguments for the command line's ``--population TEXT`` (None: not given).

        This default passes ``population=N`` to optimisers whose constructor takes
        a ``population`` and refuses anything else; override it to give the text
        another meaning.
        """
        if text is None:
            return {}
        takes = "population" in inspect.signature(cls.__init__).parameters
        if not takes:
            raise ValueError(f"{cls.__name__} takes no --population (it has no population parameter); "
                             f"leave --population out")
        return {"population": parse_size(text, cls.__name__, "a population size N >= 1")}

    # --- checkpoints ----------------------------------------------------------------

    def state_dict(self) -> dict:
        """A JSON-serialisable snapshot, including the RNG state."""
        best = None if self._best is None else {"genotype": self._best.genotype.tolist(),
                                                "fitness": self._best.fitness, "member": self._best.member}
        return {"rng": self.rng.bit_generator.state,
                "member_ids": self.member_ids.tolist(), "parent_ids": self.parent_ids.tolist(),
                "next_id": self.next_id, "best": best}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.member_ids = np.asarray(state["member_ids"], dtype=np.int64)
        self.parent_ids = np.asarray(state["parent_ids"], dtype=np.int64)
        self._last_ask = None
        if "next_id" in state:          # checkpoints of optimisers that replay their history may lack it
            self.next_id = int(state["next_id"])
        if "best" in state:             # absent from checkpoints written before it existed
            best = state["best"]
            self._best = None if best is None else Best(np.asarray(best["genotype"], dtype=np.float64),
                                                        float(best["fitness"]), int(best["member"]))

    # --- helpers for subclasses -------------------------------------------------------

    def _new_ids(self, n: int) -> np.ndarray:
        """``n`` fresh member ids."""
        ids = np.arange(self.next_id, self.next_id + n, dtype=np.int64)
        self.next_id += n
        return ids

    def _update_best(self, genotypes, fitness, member_ids=None) -> None:
        """Keep the best of the told members (the first of equals)."""
        fitness = np.asarray(fitness, dtype=np.float64).reshape(-1)
        if len(fitness) == 0:
            return
        i = int(np.argmax(fitness))
        if self._best is None or fitness[i] > self._best.fitness:
            ids = self.member_ids if member_ids is None else member_ids
            member = int(ids[i]) if len(ids) == len(fitness) else -1
            self._best = Best(np.array(genotypes[i], dtype=np.float64), float(fitness[i]), member)

    def _check_tell(self, genotypes, fitness):
        """``(genotypes, fitness)`` as float64 arrays, or a ValueError naming what is wrong."""
        genotypes = np.asarray(genotypes, dtype=np.float64)
        fitness = np.asarray(fitness, dtype=np.float64).reshape(-1)
        if genotypes.ndim != 2 or genotypes.shape[1] != self.dim:
            raise ValueError(f"tell: expected genotypes of shape (n, {self.dim}), got {genotypes.shape}")
        if len(fitness) != len(genotypes):
            raise ValueError(f"tell: {len(genotypes)} genotypes but {len(fitness)} fitness values")
        bad = np.flatnonzero(~np.isfinite(fitness))
        if len(bad):
            value = "NaN" if np.isnan(fitness[bad[0]]) else f"{fitness[bad[0]]:g}"
            raise ValueError(f"tell: fitness must be finite, got {value} for genotype {bad[0]} "
                             f"({len(bad)} non-finite value{'s' if len(bad) > 1 else ''})")
        return genotypes, fitness


def _overridden(public: str):
    """Stands for ``_ask``/``_tell`` in a class that overrides ``ask``/``tell`` whole."""
    def method(self, *args):
        raise TypeError(f"{type(self).__name__} overrides {public}() whole; its _{public}() is not used")
    method.__name__ = f"_{public}"
    return method


class HistoryReplay:
    """Checkpoints for optimisers that wrap a third-party one whose state is not
    serialisable without pickle (pycma, nevergrad).

    ``state_dict`` stores the fitness told each generation; ``load_state_dict``
    builds a fresh inner optimiser (:meth:`_rebuild`) and replays the history
    through ``ask``/``tell``, which is exact whenever the inner optimiser is
    deterministic given its seed.  Subclasses call :meth:`_record` in ``_tell``.
    Put it before :class:`Optimizer` among the bases.
    """

    @abc.abstractmethod
    def _rebuild(self, state: dict) -> None:
        """Make a fresh inner optimiser from the constructor's settings (and ``state``'s)."""

    def _record(self, fitness) -> None:
        self._history.append(np.asarray(fitness, dtype=np.float64).tolist())

    def state_dict(self) -> dict:
        state = super().state_dict()
        state["history"] = [list(f) for f in self._history]
        return state

    def load_state_dict(self, state: dict) -> None:
        self._rebuild(state)
        self._history, self.next_id, self._best = [], 0, None
        for fitness in state["history"]:
            self.tell(self.ask(), fitness)
        super().load_state_dict(state)


def parse_size(text, who: str, expected: str, minimum: int = 1) -> int:
    """An integer >= ``minimum`` from ``--population`` text, or a ValueError naming ``who``."""
    value = str(text).strip()
    if not value.isdigit() or int(value) < minimum:
        raise ValueError(f"{who} takes --population as {expected}, got {text!r}")
    return int(value)


def mirror(x: np.ndarray) -> np.ndarray:
    """Fold values back into [0, 1] by mirroring at the bounds (0.2 -> 0.2, 1.3 -> 0.7, -0.1 -> 0.1)."""
    y = np.mod(x, 2.0)
    return np.where(y > 1.0, 2.0 - y, y)
