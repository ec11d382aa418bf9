"""Batched soft-constraint particle-spring engine with a floor (2D and 3D)."""

from devoevo_gym.physics.world import LANE_WIDTH, Body, World, soft_constraint

__all__ = ["Body", "World", "soft_constraint", "LANE_WIDTH"]
