"""Wrappers that apply a developmental schedule between episodes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from devoevo_gym.development import Schedule, parse_generational
from devoevo_gym.checks import check_count


class _ScheduleState:
    """The schedule, the generation and the episode count of both wrappers."""

    def _init_schedule(self, schedule, episodes_per_generation, generation):
        if episodes_per_generation is not None:
            episodes_per_generation = check_count(episodes_per_generation, "episodes_per_generation")
        self.schedule: Schedule = parse_generational(schedule, f"{type(self).__name__}")
        self.episodes_per_generation = episodes_per_generation
        self._episodes = 0
        self.set_generation(generation)

    def set_generation(self, generation: int) -> None:
        """Use the morphology of ``generation`` from the next reset on."""
        self.morphology = self.schedule(generation)
        self.generation = int(generation)
        self._hand_over(self.morphology)


class MorphologySchedule(_ScheduleState, gym.Wrapper):
    """Give the wrapped env the morphology of the current generation.

    Either advance explicitly with :meth:`set_generation` (what the evolution
    runner does), or let the wrapper advance by itself every
    ``episodes_per_generation`` resets.  The morphology is handed to the env
    through ``set_morphology`` (found through the wrapper stack with
    ``get_wrapper_attr``) and takes effect at the env's next reset.

    :param schedule: a :class:`Schedule` or its string form (``"muscle:0.5@2000"``).
    :param episodes_per_generation: advance automatically after this many
        episodes (resets); ``None`` to advance only with :meth:`set_generation`.
    :param generation: the starting generation.
    """

    def __init__(self, env: gym.Env, schedule, episodes_per_generation: int | None = None,
                 generation: int = 1):
        gym.Wrapper.__init__(self, env)
        self._init_schedule(schedule, episodes_per_generation, generation)

    def _hand_over(self, morphology):
        self.env.get_wrapper_attr("set_morphology")(morphology)

    def reset(self, **kwargs):
        if self.episodes_per_generation is not None:
            if self._episodes and self._episodes % self.episodes_per_generation == 0:
                self.set_generation(self.generation + 1)
            self._episodes += 1
        return self.env.reset(**kwargs)


class MorphologyScheduleVector(_ScheduleState, gym.vector.VectorWrapper):
    """:class:`MorphologySchedule` for our vector envs: every sub-env gets the generation's morphology.

    With ``episodes_per_generation``, the generation advances once that many
    episodes have ended (summed over the sub-envs).
    """

    def __init__(self, env, schedule, episodes_per_generation: int | None = None, generation: int = 1):
        gym.vector.VectorWrapper.__init__(self, env)
        self._init_schedule(schedule, episodes_per_generation, generation)

    def _hand_over(self, morphology):
        self.env.unwrapped.set_morphology(morphology)

    def step(self, actions):
        result = self.env.step(actions)
        if self.episodes_per_generation is not None:
            ended = int(np.sum(np.asarray(result[2]) | np.asarray(result[3])))
            before = self._episodes // self.episodes_per_generation
            self._episodes += ended
            advance = self._episodes // self.episodes_per_generation - before
            if advance:
                self.set_generation(self.generation + advance)
        return result
