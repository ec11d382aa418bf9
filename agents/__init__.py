"""Optimisers (ask/tell), the evolution runner, executors, run records and analyses."""

from agents.base import Optimizer, mirror
from agents.mu_lambda import MuLambdaES
from agents.runner import RunConfig, run_evolution

__all__ = ["Optimizer", "MuLambdaES", "RunConfig", "run_evolution", "mirror"]
