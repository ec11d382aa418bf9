"""Plug third-party ask/tell optimisers into the runner.

:class:`AskTellAdapter` wraps any object whose ``ask()`` returns one
candidate and whose ``tell(candidate, loss)`` takes a loss to **minimise**
(nevergrad's convention; tested with nevergrad).  The adapter asks
``population`` candidates per generation, maps them to normalised genotypes
and passes back ``-fitness`` as the loss.

Third-party optimisers keep their own state, usually not serialisable without
pickle, so the adapter checkpoints like :class:`agents.cma_es.CMAES`: it
stores the fitness history and, on resume, rebuilds the optimiser from its
factory and replays the history (:class:`agents.base.HistoryReplay`).  That is exact whenever the optimiser is
deterministic given its seed (nevergrad is, with a seeded parametrization).
"""

from __future__ import annotations

import numpy as np

from agents.base import HistoryReplay, Optimizer


def _candidate_array(candidate) -> np.ndarray:
    """nevergrad candidates carry ``.value``; plain arrays are used as they are."""
    value = getattr(candidate, "value", candidate)
    return np.asarray(value, dtype=np.float64).reshape(-1)


class AskTellAdapter(HistoryReplay, Optimizer):
    """Make a one-candidate-at-a-time ask/tell optimiser (minimising) one of ours.

    :param factory: ``factory(dim, seed) -> optimiser`` builds the third-party object.
    :param population: candidates per generation.
    """

    name = "adapter"

    def __init__(self, factory, dim: int = 24, seed: int = 0, population: int = 20):
        super().__init__(dim, seed)
        if int(population) < 1:
            raise ValueError(f"population must be >= 1, got {population}")
        self.factory = factory
        self.population = int(population)
        self._history: list[list[float]] = []
        self._inner = factory(self.dim, self.seed)
        self._pending = None

    def _rebuild(self, state):
        self._inner = self.factory(self.dim, self.seed)
        self._pending = None

    @property
    def evaluations_per_generation(self) -> int:
        return self.population

    def _ask(self) -> np.ndarray:
        self._pending = [self._inner.ask() for _ in range(self.population)]
        genotypes = np.stack([_candidate_array(c) for c in self._pending])
        if genotypes.shape[1] != self.dim:
            raise ValueError(f"the wrapped optimiser returned {genotypes.shape[1]} genes, expected {self.dim}")
        return np.clip(genotypes, 0.0, 1.0)      # new members without parents (the template's default)

    def _tell(self, genotypes, fitness) -> None:
        for candidate, f in zip(self._pending, fitness):
            self._inner.tell(candidate, float(-f))
        self._record(fitness)
        self._pending = None

    def state_dict(self) -> dict:
        state = super().state_dict()
        state["population"] = self.population
        return state


def _nevergrad_factory(optimizer_name: str, budget: int):
    def build(dim, seed):
        import nevergrad as ng

        parametrization = ng.p.Array(shape=(dim,), lower=0.0, upper=1.0)
        parametrization.random_state = np.random.RandomState(seed)
        return ng.optimizers.registry[optimizer_name](parametrization=parametrization, budget=budget)
    return build


class NevergradOptimizer(AskTellAdapter):
    """A nevergrad optimiser by name (``"NGOpt"``, ``"TwoPointsDE"``, ``"OnePlusOne"``, ...).

    Use it from the command line as ``--optimizer agents.adapters:NevergradOptimizer``.
    """

    name = "nevergrad"

    def __init__(self, dim: int = 24, seed: int = 0, population: int = 20, optimizer: str = "TwoPointsDE",
                 budget: int = 1_000_000):
        super().__init__(_nevergrad_factory(optimizer, budget), dim, seed, population)
        self.optimizer = optimizer
