"""Bring your own optimiser: an OpenAI-style evolution strategy in 30 lines.

Plug it into the runner (records, resume, executors, reports come for free),
as a file or as a module importable from the working directory:

    devoevo evolve --optimizer examples/my_optimizer.py:OpenAIES --schedule muscle:0.5@200 \\
                   --generations 400 --seeds 1-5 --out runs/openai-es
    devoevo evolve --optimizer examples.my_optimizer:OpenAIES ...      # from the repository root

The protocol (``agents.base.Optimizer``): the base class's ``ask`` and ``tell``
check shapes and fitness, keep ``best`` and call what you write:
``_ask() -> (n, dim)`` array in [0, 1], and ``_tell(genotypes, fitness)`` with
fitness to **maximise**; plus a JSON-serialisable ``state_dict``/``load_state_dict``
that includes the RNG state.  Members are numbered for you (new ones, without
parents); an optimiser that breeds sets ``member_ids``/``parent_ids`` in ``_ask``
(``_new_ids`` numbers members).  ``parse_population`` says what ``--population``
means for it.
"""

import numpy as np

from agents.base import Optimizer, mirror, parse_size


class OpenAIES(Optimizer):
    """Antithetic Gaussian perturbations of a mean, rank-normalised gradient ascent."""

    def __init__(self, dim=24, seed=0, pairs=10, sigma=0.05, learning_rate=0.03):
        super().__init__(dim, seed)
        self.pairs, self.sigma, self.learning_rate = pairs, sigma, learning_rate
        self.mean = self.rng.random(dim)

    @classmethod
    def parse_population(cls, text):
        """``--population N``: N / 2 antithetic pairs (default 20 evaluations)."""
        n = 20 if text is None else parse_size(text, "OpenAIES", "an even size N >= 2", 2)
        if n % 2:
            raise ValueError(f"OpenAIES takes --population as an even size N >= 2, got {text!r}")
        return {} if text is None else {"pairs": n // 2}

    def _ask(self):
        self.noise = self.rng.standard_normal((self.pairs, self.dim))
        return mirror(np.concatenate([self.mean + self.sigma * self.noise, self.mean - self.sigma * self.noise]))

    def _tell(self, genotypes, fitness):
        ranks = np.argsort(np.argsort(fitness)) / (len(fitness) - 1) - 0.5     # in [-0.5, 0.5]
        gradient = (ranks[: self.pairs] - ranks[self.pairs:]) @ self.noise / (self.pairs * self.sigma)
        self.mean = mirror(self.mean + self.learning_rate * gradient)

    def state_dict(self):
        return dict(super().state_dict(), mean=self.mean.tolist())

    def load_state_dict(self, state):
        super().load_state_dict(state)
        self.mean = np.array(state["mean"])
