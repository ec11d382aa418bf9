"""Age-Fitness Pareto Optimisation (Schmidt & Lipson 2010), as Kriegman et al. 2018 run it.

Each generation, every survivor makes one mutated clone that inherits its
age, one random newcomer of age 0 joins, and the ``population`` best of the
pool by Pareto rank on (fitness up, age down) survive; then every age grows
by one.  The details follow Kriegman's code (``skriegman/how-devo-can-guide-evo``):

* **Networks and rates** (``Evo.py``, ``networks.py``): the genotype is a few
  networks (the voxel robot's sizes and phases; in evo-devo start and end of
  each), and every gene belongs to a rate group (a voxel) with an evolved
  mutation rate, starting at 1/groups and bounded to [1/groups, 1] (his
  ``MUT_RATE = 1/48``).  A newcomer's rates are already mutated
  (``mutate_start_val=True``).
* **Mutation** (``mutation.py``): a clone first mutates every rate by an
  additive N(0, 4/groups) (``META_MUT_RATE = 48/48``, ``META_MUT_SCALE =
  4/48``), clipped to the bounds; then it mutates each network with
  probability 1/networks (his 0.5, 0.5 and 0.25 x 4), drawn again until at
  least one is chosen; in a chosen network each gene changes, with its
  group's new rate, by N(0, 1) on [-1, 1] (``MUT_SCALE``), clipped.  Nothing
  forces a gene to change (``allow_neutral_mutations``): a clone may be its
  parent's copy.
* **Selection** (``selection.py``, ``softbot.py``): an individual's level is
  the number of others at least as fit and at most as old (exact ties go to
  the newer one); whole levels survive in order, the pool sorted by level,
  fitness, youth and newness; the level that does not fit keeps its first,
  then draws the rest at random with a bias to its head (member i of L with
  probability log((i + 1) / i) / log L).
"""

from __future__ import annotations

import math

import numpy as np

from agents.base import Optimizer, parse_size
from devoevo_gym.physics import libm


def pareto_levels(fitness: np.ndarray, age: np.ndarray, ids=None) -> np.ndarray:
    """For each individual, how many others dominate it on (fitness up, age down).

    As Kriegman's ``Population.calc_dominance``: ``a`` dominates ``b`` if it is
    at least as fit and at most as old, and strictly better in one of the two
    or, tied on both, newer (a higher id; without ids, ties dominate no one).
    """
    f, a = np.asarray(fitness, float), np.asarray(age, float)
    no_worse = (f[:, None] >= f[None, :]) & (a[:, None] <= a[None, :])
    better = (f[:, None] > f[None, :]) | (a[:, None] < a[None, :])
    if ids is not None:
        i = np.asarray(ids)
        better |= i[:, None] > i[None, :]
    dominates = no_worse & better          # dominates[i, j]: i dominates j
    return dominates.sum(axis=0)


def pareto_select(fitness, age, ids, n: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """Indices of the ``n`` survivors, sorted (Kriegman's ``pareto_selection``).

    Whole Pareto levels first, each in the order level, fitness (down), age
    (up), id (down).  The level that does not fit keeps its first member, then
    member i (i = 1 .. L - 1) is drawn with probability log((i + 1) / i) / log L
    until the survivors are ``n``; without ``rng``, that level is cut in order.
    """
    fitness, age, ids = np.asarray(fitness, float), np.asarray(age), np.asarray(ids)
    levels = pareto_levels(fitness, age, ids)
    order = np.lexsort((-ids, age, -fitness, levels))
    keep = []
    for level in np.unique(levels):
        members = order[levels[order] == level]
        room = n - len(keep)
        if room <= 0:
            break
        if len(members) <= room or rng is None:
            keep.extend(members[:room])
            continue
        # selection.py: this_level[0], then this_level[i] for log(i)/log(L) <= r < log(i+1)/log(L)
        chosen = [0]
        edges = libm.log(np.arange(1, len(members) + 1)) / math.log(len(members))
        while len(chosen) < room:
            i = int(np.searchsorted(edges, rng.random(), side="right"))
            if i not in chosen:
                chosen.append(i)
        keep.extend(members[chosen])
    return np.sort(np.asarray(keep, dtype=np.int64))


def _networks(dim: int, rate_groups):
    """(per-gene rate groups, list of (start, stop) networks) from ``rate_groups``."""
    if rate_groups is None:
        return np.arange(dim), [(0, dim)]
    blocks = list(rate_groups)
    nested = len(blocks) > 0 and all(np.ndim(b) == 1 for b in blocks)
    if not nested:
        blocks = [blocks]
    try:
        groups = np.concatenate([np.asarray(b, dtype=np.int64).reshape(-1) for b in blocks])
    except (TypeError, ValueError):
        groups = None
    if groups is None or groups.shape != (dim,) or groups.min() < 0 or any(len(b) == 0 for b in blocks):
        raise ValueError(f"rate_groups must give a group >= 0 for each of the {dim} genes: a list of {dim} "
                         f"integers, or a list of networks (non-empty lists) whose lengths add up to {dim}")
    bounds = np.cumsum([0] + [len(b) for b in blocks])
    return groups, list(zip(bounds[:-1].tolist(), bounds[1:].tolist()))


class AFPO(Optimizer):
    """Age-Fitness Pareto Optimisation on the normalised genotype (maximising fitness).

    :param population: survivors per generation (Kriegman: 30).
    :param rate_groups: the rate group of each gene: ``dim`` integers (one
        network), or one list per network, in genotype order (the voxel
        robot's :func:`devoevo_gym.robots.voxel.rate_groups`).  Default: every
        gene its own group, one network.
    :param sigma: mutation step in normalised units (N(0, 1) on [-1, 1] genes
        is N(0, 0.5) here); mutated genes are clipped to [0, 1].
    :param rate_sigma: the rates' additive mutation (default 4 / groups, his 4/48).
    :param reevaluate: whether survivors are evaluated again each generation: ``True``
        (needed under motor noise), ``False`` (a deterministic robot that does not develop:
        a survivor keeps its fitness), or ``N``, in generations 2 to N only (the paper's
        devo-evo: while the body develops, then no more).  In an experiment file,
        ``"development"`` stands for the condition's development length.
    """

    name = "afpo"
    gene_groups_parameter = "rate_groups"
    development_parameter = "reevaluate"

    def __init__(self, dim: int, seed: int = 0, population: int = 30, rate_groups=None, sigma: float = 0.5,
                 reevaluate: bool = True, rate_sigma: float | None = None):
        super().__init__(dim, seed)
        if int(population) < 1:
            raise ValueError(f"population must be >= 1, got {population}")
        self.population = int(population)
        self.groups, self.networks = _networks(self.dim, rate_groups)
        self.n_groups = int(self.groups.max()) + 1
        self.min_rate = 1.0 / self.n_groups
        self.rate_sigma = 4.0 / self.n_groups if rate_sigma is None else float(rate_sigma)
        if not self.rate_sigma >= 0:
            raise ValueError(f"rate_sigma must be >= 0, got {rate_sigma}")
        self.network_probability = 1.0 / len(self.networks)
        self.sigma = float(sigma)
        if isinstance(reevaluate, (bool, np.bool_)):
            self.reevaluate_until = None if reevaluate else 0      # None: every generation
        elif isinstance(reevaluate, (int, np.integer)) and reevaluate >= 0:
            self.reevaluate_until = int(reevaluate)
        else:
            raise ValueError(f"reevaluate must be true, false or a number of generations >= 0, got {reevaluate!r}"
                             + (' ("development" is resolved by experiment files, which know the schedule)'
                                if reevaluate == "development" else ""))
        self.generation = 0          # generations told
        # the survivors (None before the first tell)
        self.genotypes = self.rates = self.ages = self.ids = self.parents = self.fitness = None
        self._pool = None            # the last ask's pool and its number of survivors
        self._reevaluated = True     # whether the last ask evaluated its survivors again

    @classmethod
    def parse_population(cls, text) -> dict:
        """``--population N``: the survivors (default 30, as Kriegman et al.)."""
        if text is None:
            return {"population": 30}
        return {"population": parse_size(text, "afpo", "the number of survivors N (Kriegman et al.: 30; "
                                                  "a generation then evaluates 2N + 1)")}

    def _reevaluates(self, generation: int) -> bool:
        return self.reevaluate_until is None or generation <= self.reevaluate_until

    @property
    def reevaluate(self) -> bool:
        """Whether the next generation evaluates its survivors again."""
        return self._reevaluates(self.generation + 1)

    @property
    def evaluations_per_generation(self) -> int:
        """Survivors (when re-evaluated), their clones and one newcomer, in the next generation
        once the run is under way."""
        return (2 if self._reevaluates(max(2, self.generation + 1)) else 1) * self.population + 1

    def _mutate_rates(self, rates):
        """Every rate, additively (Evo.py: META_MUT_RATE 48/48, META_MUT_SCALE 4/48), within [1/groups, 1]."""
        return np.clip(rates + self.rng.normal(0.0, self.rate_sigma, rates.shape), self.min_rate, 1.0)

    def _random(self, n):
        """Uniform genotypes; rates at 1/groups, already mutated (networks.py: mutate_start_val)."""
        genotypes = self.rng.random((n, self.dim))
        return genotypes, self._mutate_rates(np.full((n, self.n_groups), self.min_rate))

    def _mutate(self, genotype, rates):
        child, child_rates = genotype.copy(), self._mutate_rates(rates)
        # mutation.py: the rate network always (probability 1), the others each with their
        # probability, drawn again until at least one of them is chosen
        chosen = np.zeros(len(self.networks), bool)
        while not chosen.any():
            chosen = self.rng.random(len(self.networks)) < self.network_probability
        for (start, stop), on in zip(self.networks, chosen):
            if not on:
                continue
            # the clone's own, just mutated, rates (mutation.py reads them from the clone)
            genes = start + np.flatnonzero(self.rng.random(stop - start) < child_rates[self.groups[start:stop]])
            child[genes] = np.clip(child[genes] + self.rng.normal(0.0, self.sigma, len(genes)), 0.0, 1.0)
        return child, child_rates

    def _ask(self) -> np.ndarray:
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
        self._pool = (pool, survivors)
        self._reevaluated = self.reevaluate or survivors == 0
        evaluate = slice(0, None) if self._reevaluated else slice(survivors, None)
        self.member_ids, self.parent_ids = pool["ids"][evaluate], pool["parents"][evaluate]
        return pool["genotypes"][evaluate]

    def _tell(self, genotypes, fitness) -> None:
        pool, survivors = self._pool
        if not self._reevaluated:
            fitness = np.concatenate([self.fitness, fitness])     # survivors keep the fitness they were told
        keep = pareto_select(fitness, pool["ages"], pool["ids"], self.population, self.rng)
        self.genotypes, self.rates = pool["genotypes"][keep], pool["rates"][keep]
        self.ages = pool["ages"][keep] + 1
        self.ids, self.parents, self.fitness = pool["ids"][keep], pool["parents"][keep], fitness[keep]
        self._pool = None
        self.generation += 1

    def state_dict(self) -> dict:
        state = super().state_dict()
        state.update(population=self.population, generation=self.generation)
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
        if "generation" in state:
            self.generation = int(state["generation"])
        elif self.reevaluate_until not in (None, 0):
            raise ValueError("this AFPO checkpoint does not say its generation (written before 0.5), so it "
                             "cannot re-evaluate for a number of generations: resume it with reevaluate true "
                             "or false")
        self._pool = None
