"""Gymnasium environments: spaces, rewards and episodes over the robots."""

from devoevo_gym.envs.starfish import (StarfishEnv, StarfishGaitEnv, StarfishGaitVectorEnv,
                                       StarfishVectorEnv)
from devoevo_gym.envs.voxel import VoxelEnv, VoxelGaitEnv, VoxelGaitVectorEnv, VoxelVectorEnv

__all__ = ["StarfishGaitEnv", "StarfishGaitVectorEnv", "StarfishEnv", "StarfishVectorEnv",
           "VoxelGaitEnv", "VoxelGaitVectorEnv", "VoxelEnv", "VoxelVectorEnv"]
