"""The paper's (mu + lambda) evolution strategy."""

from __future__ import annotations

import math

import numpy as np

from agents.base import Optimizer, mirror

DEFAULT_POPULATION = "5+15"      # the paper's


def parse_mu_lambda(text) -> dict:
    """``"5+15"`` -> ``{"mu": 5, "lam": 15}`` (parents + children)."""
    parts = str(text).split("+")
    try:
        mu, lam = (int(p) for p in parts)
    except ValueError:
        raise ValueError(f"mu-lambda takes --population as PARENTS+CHILDREN such as 5+15, got {text!r}") from None
    if mu < 1 or lam < 1:
        raise ValueError(f"population needs at least 1 parent and 1 child, got {text!r}")
    return {"mu": mu, "lam": lam}


class MuLambdaES(Optimizer):
    """(mu + lambda) ES of Benureau & Tani, on normalised genotypes.

    Generation 1 is ``mu + lam`` uniform random genotypes.  Afterwards the
    ``mu`` best members of the last generation are parents: they survive and
    are **re-evaluated** (their morphology changed and motor noise makes
    fitness stochastic), and they make ``lam`` children, dealt in rank order
    (parent ``j % mu`` makes child ``j``: 3 children each for 5 + 15).  A child
    copies its parent and changes ``mutated_genes`` distinct genes by
    N(0, variance 0.05), mirrored back into [0, 1].

    :param mu: parents (paper: 5; also 1, 2, 3, 10, 15, 30).
    :param lam: children (paper: 15).
    """

    name = "mu-lambda"

    def __init__(self, dim: int = 24, mu: int = 5, lam: int = 15, seed: int = 0,
                 mutated_genes: int = 2, variance: float = 0.05):
        super().__init__(dim, seed)
        if int(mu) < 1 or int(lam) < 1:
            raise ValueError(f"mu and lambda must be >= 1, got {mu} and {lam}")
        if not 1 <= int(mutated_genes) <= self.dim:
            raise ValueError(f"mutated_genes must be in [1, {self.dim}], got {mutated_genes}")
        if not variance > 0:
            raise ValueError(f"variance must be > 0, got {variance}")
        self.mu, self.lam = int(mu), int(lam)
        self.mutated_genes = int(mutated_genes)
        self.sigma = math.sqrt(variance)
        self.parents = None          # (mu, dim) genotypes, best first
        self.parent_member_ids = None

    @classmethod
    def parse_population(cls, text) -> dict:
        """``--population PARENTS+CHILDREN`` (default 5+15)."""
        return parse_mu_lambda(DEFAULT_POPULATION if text is None else text)

    @property
    def population_size(self) -> int:
        return self.mu + self.lam

    @property
    def evaluations_per_generation(self) -> int:
        return self.population_size

    def mutate(self, parent: np.ndarray) -> np.ndarray:
        child = parent.copy()
        genes = self.rng.choice(self.dim, self.mutated_genes, replace=False)
        child[genes] = mirror(child[genes] + self.rng.normal(0.0, self.sigma, self.mutated_genes))
        return child

    def _ask(self) -> np.ndarray:
        if self.parents is None:
            genotypes = self.rng.random((self.population_size, self.dim))
            self.member_ids = self._new_ids(self.population_size)
            self.parent_ids = np.full(self.population_size, -1, dtype=np.int64)
        else:
            which = np.arange(self.lam) % self.mu
            children = np.stack([self.mutate(self.parents[j]) for j in which])
            genotypes = np.concatenate([self.parents, children])
            self.member_ids = np.concatenate([self.parent_member_ids, self._new_ids(self.lam)])
            self.parent_ids = np.concatenate([self.parent_member_ids, self.parent_member_ids[which]])
        return genotypes

    def _tell(self, genotypes, fitness) -> None:
        # best first; ties keep the earlier member (parents before children)
        order = np.argsort(-fitness, kind="stable")[: self.mu]
        self.parents = genotypes[order].copy()
        self.parent_member_ids = self.member_ids[order].copy()

    def state_dict(self) -> dict:
        state = super().state_dict()
        state.update(mu=self.mu, lam=self.lam,
                     parents=None if self.parents is None else self.parents.tolist(),
                     parent_member_ids=None if self.parent_member_ids is None else self.parent_member_ids.tolist())
        return state

    def load_state_dict(self, state: dict) -> None:
        if (state["mu"], state["lam"]) != (self.mu, self.lam):
            raise ValueError(f"checkpoint is for mu={state['mu']}, lambda={state['lam']}, "
                             f"not {self.mu}+{self.lam}")
        super().load_state_dict(state)
        self.parents = None if state["parents"] is None else np.asarray(state["parents"], dtype=np.float64)
        ids = state["parent_member_ids"]
        self.parent_member_ids = None if ids is None else np.asarray(ids, dtype=np.int64)
