"""Gymnasium environments: spaces, rewards and episodes over the robots."""

from devoevo_gym.envs.starfish import (StarfishEnv, StarfishGaitEnv, StarfishGaitVectorEnv,
                                       StarfishVectorEnv)

__all__ = ["StarfishGaitEnv", "StarfishGaitVectorEnv", "StarfishEnv", "StarfishVectorEnv"]
