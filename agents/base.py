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
"""

from __future__ import annotations

import abc

import numpy as np


class Optimizer(abc.ABC):
    """Base class of ask/tell optimisers (maximising).

    :param dim: number of genes.
    :param seed: seed of the optimiser's own RNG.
    """

    name = "optimizer"

    def __init__(self, dim: int, seed: int = 0):
        if int(dim) < 1:
            raise ValueError(f"dim must be >= 1, got {dim}")
        self.dim = int(dim)
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.member_ids = np.zeros(0, dtype=np.int64)
        self.parent_ids = np.zeros(0, dtype=np.int64)

    @abc.abstractmethod
    def ask(self) -> np.ndarray:
        """The genotypes to evaluate, shape (n, dim), values in [0, 1]."""

    @abc.abstractmethod
    def tell(self, genotypes: np.ndarray, fitness: np.ndarray) -> None:
        """Report the fitness (higher is better) of the genotypes just asked."""

    def state_dict(self) -> dict:
        """A JSON-serialisable snapshot, including the RNG state."""
        return {"rng": self.rng.bit_generator.state,
                "member_ids": self.member_ids.tolist(), "parent_ids": self.parent_ids.tolist()}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.member_ids = np.asarray(state["member_ids"], dtype=np.int64)
        self.parent_ids = np.asarray(state["parent_ids"], dtype=np.int64)

    def _check_tell(self, genotypes, fitness):
        genotypes = np.asarray(genotypes, dtype=np.float64)
        fitness = np.asarray(fitness, dtype=np.float64).reshape(-1)
        if genotypes.ndim != 2 or genotypes.shape[1] != self.dim:
            raise ValueError(f"tell: expected genotypes of shape (n, {self.dim}), got {genotypes.shape}")
        if len(fitness) != len(genotypes):
            raise ValueError(f"tell: {len(genotypes)} genotypes but {len(fitness)} fitness values")
        if np.isnan(fitness).any():
            raise ValueError("tell: fitness contains NaN")
        return genotypes, fitness


def mirror(x: np.ndarray) -> np.ndarray:
    """Fold values back into [0, 1] by mirroring at the bounds (0.2 -> 0.2, 1.3 -> 0.7, -0.1 -> 0.1)."""
    y = np.mod(x, 2.0)
    return np.where(y > 1.0, 2.0 - y, y)
