"""Batched soft-constraint particle-spring engine with a floor (2D and 3D)."""

from devoevo_gym.physics.solver import DEFAULT_SOLVER, SOLVERS, Solver, soft_constraint
from devoevo_gym.physics.world import Body, World, set_threads

__all__ = ["Body", "World", "Solver", "SOLVERS", "DEFAULT_SOLVER", "soft_constraint", "set_threads"]
