"""CMA-ES through pycma, as an ask/tell optimiser of our protocol."""

from __future__ import annotations

import cma
import numpy as np

from agents.base import HistoryReplay, Optimizer, parse_size
from agents.mu_lambda import parse_mu_lambda


class _IsolatedGlobalRNG:
    """Run pycma with its own copy of numpy's global RNG (pycma draws from ``np.random``)."""

    def __init__(self, seed: int):
        saved = np.random.get_state()
        np.random.seed(seed)
        self.state = np.random.get_state()
        np.random.set_state(saved)

    def __enter__(self):
        self._saved = np.random.get_state()
        np.random.set_state(self.state)

    def __exit__(self, *exc):
        self.state = np.random.get_state()
        np.random.set_state(self._saved)


class CMAES(HistoryReplay, Optimizer):
    """CMA-ES (Hansen) on the normalised genotype, bounds [0, 1], maximising.

    pycma minimises and seeds numpy's global RNG; this wrapper negates the
    fitness and keeps pycma's random state apart, so it neither disturbs nor
    is disturbed by other code.  Checkpoints hold no pickle: ``state_dict``
    stores the fitness history, and ``load_state_dict`` replays it through a
    fresh pycma instance (pycma is deterministic given its seed), which
    reproduces the exact state.

    :param sigma0: initial step size in normalised units.
    :param popsize: population size (pycma's default 4 + 3 ln(dim) if None).
    :param x0: initial mean (default: uniform random, from ``seed``).

    ``stop()`` is pycma's, ``best`` the best member told (in [0, 1], as evaluated).
    """

    name = "cma"

    def __init__(self, dim: int = 24, seed: int = 0, sigma0: float = 0.25, popsize: int | None = None,
                 x0=None):
        super().__init__(dim, seed)
        if not sigma0 > 0:
            raise ValueError(f"sigma0 must be > 0, got {sigma0}")
        self.sigma0 = float(sigma0)
        self.popsize = None if popsize is None else int(popsize)
        self.x0 = (self.rng.random(self.dim) if x0 is None else np.asarray(x0, dtype=float)).tolist()
        self._history: list[list[float]] = []
        self._build()

    @classmethod
    def parse_population(cls, text) -> dict:
        """``--population N`` (>= 2), or PARENTS+CHILDREN for the same budget as the paper's ES
        (5+15 -> 20); default 20."""
        if text is None:
            return {"popsize": 20}
        if "+" in str(text):
            return {"popsize": sum(parse_mu_lambda(text).values())}
        return {"popsize": parse_size(text, "cma", "a population size N >= 2 (or PARENTS+CHILDREN such as "
                                                 "5+15 for the same budget)", minimum=2)}

    def _build(self):
        # pycma treats seed 0 as "seed from the clock": derive a positive one
        cma_seed = int(np.random.SeedSequence(self.seed).generate_state(1, np.uint32)[0]) or 1
        self._global = _IsolatedGlobalRNG(cma_seed)
        options = {"bounds": [0.0, 1.0], "seed": cma_seed, "verbose": -9}
        if self.popsize is not None:
            options["popsize"] = self.popsize
        with self._global:
            self.es = cma.CMAEvolutionStrategy(self.x0, self.sigma0, options)
        self._solutions = None

    def _rebuild(self, state):
        self.x0, self.sigma0, self.popsize = state["x0"], state["sigma0"], state["popsize"]
        self._build()

    @property
    def population_size(self) -> int:
        return int(self.es.popsize)

    @property
    def evaluations_per_generation(self) -> int:
        return self.population_size

    def stop(self) -> dict:
        """pycma's termination conditions (tolfun, tolx, stagnation, ...) that hold."""
        with self._global:
            return dict(self.es.stop())

    def _ask(self) -> np.ndarray:
        with self._global:
            self._solutions = self.es.ask()
        # CMA-ES samples, it does not breed: new members without parents (the template's default)
        return np.clip(np.asarray(self._solutions, dtype=np.float64), 0.0, 1.0)

    def _tell(self, genotypes, fitness) -> None:
        with self._global:
            self.es.tell(self._solutions, (-fitness).tolist())     # pycma minimises, unclipped as it sampled
        self._record(fitness)
        self._solutions = None

    def state_dict(self) -> dict:
        state = super().state_dict()
        state.update(x0=self.x0, sigma0=self.sigma0, popsize=self.popsize)
        return state
