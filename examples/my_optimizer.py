"""Bring your own optimiser: an OpenAI-style evolution strategy in 30 lines.

Plug it into the runner (records, resume, executors, reports come for free):

    devoevo evolve --optimizer examples.my_optimizer:OpenAIES --schedule muscle:0.5@200 \\
                   --generations 400 --seeds 1-5 --out runs/openai-es

(run from the repository root so that ``examples`` is importable, or put the
file anywhere on ``PYTHONPATH``).  The protocol: ``ask() -> (n, dim)`` array
in [0, 1], ``tell(genotypes, fitness)`` with fitness to **maximise**,
``member_ids``/``parent_ids`` after ``ask``, and a JSON-serialisable
``state_dict``/``load_state_dict`` that includes the RNG state.
"""

import numpy as np

from agents.base import Optimizer, mirror


class OpenAIES(Optimizer):
    """Antithetic Gaussian perturbations of a mean, rank-normalised gradient ascent."""

    def __init__(self, dim=24, seed=0, pairs=10, sigma=0.05, learning_rate=0.03):
        super().__init__(dim, seed)
        self.pairs, self.sigma, self.learning_rate = pairs, sigma, learning_rate
        self.mean = self.rng.random(dim)
        self.generation = 0

    def ask(self):
        self.noise = self.rng.standard_normal((self.pairs, self.dim))
        population = np.concatenate([self.mean + self.sigma * self.noise, self.mean - self.sigma * self.noise])
        n = len(population)
        self.member_ids = np.arange(n, dtype=np.int64) + n * self.generation
        self.parent_ids = np.full(n, -1, dtype=np.int64)
        return mirror(population)

    def tell(self, genotypes, fitness):
        ranks = np.argsort(np.argsort(fitness)) / (len(fitness) - 1) - 0.5     # in [-0.5, 0.5]
        gradient = (ranks[: self.pairs] - ranks[self.pairs:]) @ self.noise / (self.pairs * self.sigma)
        self.mean = mirror(self.mean + self.learning_rate * gradient)
        self.generation += 1

    def state_dict(self):
        return dict(super().state_dict(), mean=self.mean.tolist(), generation=self.generation)

    def load_state_dict(self, state):
        super().load_state_dict(state)
        self.mean, self.generation = np.array(state["mean"]), state["generation"]
