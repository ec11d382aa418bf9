"""Age-Fitness Pareto Optimisation (Schmidt & Lipson 2010), as Kriegman et al. 2018 use it.

Each generation, every survivor makes one mutated clone that inherits its
age, one random newcomer of age 0 joins, and the ``population`` best of the
pool by Pareto rank on (fitness up, age down) survive; then every age grows
by one.  Genes mutate with per-group evolved rates (Kriegman: one rate per
voxel, starting at 1/48 and bounded to [1/48, 1]).
"""

from __future__ import annotations

import numpy as np

from agents.base import Optimizer, parse_size


def pareto_levels(fitness: np.ndarray, age: np.ndarray) -> np.ndarray:
    """For each individual, how many others dominate it on (fitness up, age down).

    ``a`` dominates ``b`` if it is at least as fit and at most as old, and
    strictly better in one of the two.
    """
    f, a = np.asarray(fitness, float), np.asarray(age, float)
    no_worse = (f[:, None] >= f[None, :]) & (a[:, None] <= a[None, :])
    better = (f[:, None] > f[None, :]) | (a[:, None] < a[None, :])
    dominates = no_worse & better          # dominates[i, j]: i dominates j
    return dominates.sum(axis=0)


def pareto_select(fitness, age, ids, n: int) -> np.ndarray:
    """Indices of the ``n`` survivors: whole Pareto levels first, the last level
    cut by fitness (then youth, then the newer id)."""
    levels = pareto_levels(fitness, age)
    order = np.lexsort((-np.asarray(ids), np.asarray(age), -np.asarray(fitness), levels))
    return np.sort(order[:n])


class AFPO(Optimizer):
    """Age-Fitness Pareto Optimisation on the normalised genotype (maximising fitness).

    :param population: survivors per generation (Kriegman: 30).
    :param rate_groups: (dim,) group of each gene; genes of a group share one
        evolved mutation rate (one group per voxel for the voxel robot).
        Default: one group per gene.
    :param sigma: mutation step in normalised units (N(0, 1) on [-1, 1] genes
        is N(0, 0.5) here); mutated genes are clipped to [0, 1].
    :param reevaluate: whether survivors are evaluated again each generation
        (needed under development or motor noise; the paper's devo-evo does).

    The rates mutate too: each, with probability 1 / groups, is multiplied by
    a log-normal factor (sigma 0.5) and kept within [1 / groups, 1].  A clone
    always changes at least one gene.
    """

    name = "afpo"
    gene_groups_parameter = "rate_groups"

    def __init__(self, dim: int, seed: int = 0, population: int = 30, rate_groups=None, sigma: float = 0.5,
                 reevaluate: bool = True):
        super().__init__(dim, seed)
        if int(population) < 1:
            raise ValueError(f"population must be >= 1, got {population}")
        self.population = int(population)
        groups = np.arange(self.dim) if rate_groups is None else np.asarray(rate_groups, dtype=np.int64)
        if groups.shape != (self.dim,) or groups.min() < 0:
            raise ValueError(f"rate_groups must give a group >= 0 for each of the {self.dim} genes")
        self.groups = groups
        self.n_groups = int(groups.max()) + 1
        self.min_rate = 1.0 / self.n_groups
        self.sigma = float(sigma)
        self.reevaluate = bool(reevaluate)
        # the survivors (None before the first tell)
        self.genotypes = self.rates = self.ages = self.ids = self.parents = self.fitness = None
        self._asked = None

    @classmethod
    def parse_population(cls, text) -> dict:
        """``--population N``: the survivors (default 30, as Kriegman et al.)."""
        if text is None:
            return {"population": 30}
        return {"population": parse_size(text, "afpo", "the number of survivors N (Kriegman et al.: 30; "
                                                  "a generation then evaluates 2N + 1)")}

    @property
    def evaluations_per_generation(self) -> int:
        """Survivors (when re-evaluated), their clones and one newcomer."""
        return (2 if self.reevaluate else 1) * self.population + 1

    def _random(self, n):
        return self.rng.random((n, self.dim)), np.full((n, self.n_groups), self.min_rate)

    def _mutate(self, genotype, rates):
        child, child_rates = genotype.copy(), rates.copy()
        genes = self.rng.random(self.dim) < rates[self.groups]
        if not genes.any():
            genes[self.rng.integers(self.dim)] = True
        child[genes] = np.clip(child[genes] + self.rng.normal(0.0, self.sigma, genes.sum()), 0.0, 1.0)
        changing = self.rng.random(self.n_groups) < 1.0 / self.n_groups
        child_rates[changing] *= np.exp(self.rng.normal(0.0, 0.5, changing.sum()))
        return child, np.clip(child_rates, self.min_rate, 1.0)

    def ask(self) -> np.ndarray:
        if self.genotypes is None:
            g, r = self._random(self.population)
            pool = dict(genotypes=g, rates=r, ages=np.zeros(self.population, np.int64),
                        ids=self._new_ids(self.population), parents=np.full(self.population, -1, np.int64))
            survivors = 0
        else:
            clones = [self._mutate(g, r) for g, r in zip(self.genotypes, self.rates)]
            newcomer_g, newcomer_r = self._random(1)
            n = len(clones)
            pool = dict(genotypes=np.concatenate([self.genotypes, [c[0] for c in clones], newcomer_g]),
                        rates=np.concatenate([self.rates, [c[1] for c in clones], newcomer_r]),
                        ages=np.concatenate([self.ages, self.ages, [0]]),
                        ids=np.concatenate([self.ids, self._new_ids(n + 1)]),
                        parents=np.concatenate([self.ids, self.ids, [-1]]))
            survivors = n
        self._asked = (pool, survivors)
        evaluate = slice(0, None) if self.reevaluate or survivors == 0 else slice(survivors, None)
        self.member_ids, self.parent_ids = pool["ids"][evaluate], pool["parents"][evaluate]
        return pool["genotypes"][evaluate].copy()

    def tell(self, genotypes, fitness) -> None:
        genotypes, fitness = self._check_tell(genotypes, fitness)
        if self._asked is None:
            raise ValueError("tell: pass back the genotypes of the last ask()")
        pool, survivors = self._asked
        if not self.reevaluate and survivors:
            fitness = np.concatenate([self.fitness, fitness])
        if len(fitness) != len(pool["ids"]):
            raise ValueError("tell: pass back the genotypes of the last ask()")
        keep = pareto_select(fitness, pool["ages"], pool["ids"], self.population)
        self.genotypes, self.rates = pool["genotypes"][keep], pool["rates"][keep]
        self.ages = pool["ages"][keep] + 1
        self.ids, self.parents, self.fitness = pool["ids"][keep], pool["parents"][keep], fitness[keep]
        self._asked = None
        self._update_best(pool["genotypes"], fitness, pool["ids"])

    def state_dict(self) -> dict:
        state = super().state_dict()
        state.update(population=self.population)
        for name in ("genotypes", "rates", "ages", "ids", "parents", "fitness"):
            value = getattr(self, name)
            state[name] = None if value is None else value.tolist()
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        for name, dtype in (("genotypes", float), ("rates", float), ("ages", np.int64), ("ids", np.int64),
                            ("parents", np.int64), ("fitness", float)):
            value = state[name]
            setattr(self, name, None if value is None else np.asarray(value, dtype=dtype))
        self._asked = None
