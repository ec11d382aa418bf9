"""devoevo-gym: soft mass-spring robots whose morphology develops across generations.

Importing the package registers the environments in the ``DevoEvo/`` namespace::

    import gymnasium as gym
    import devoevo_gym

    env = gym.make("DevoEvo/StarfishGait-v0")
    vec = gym.make_vec("DevoEvo/StarfishGait-v0", num_envs=20)
"""

from importlib.metadata import PackageNotFoundError, version

from gymnasium.envs.registration import register, registry

from devoevo_gym.morphology import ADULT, Morphology

try:
    __version__ = version("devoevo-gym")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

_ENVS = {
    "DevoEvo/StarfishGait-v0": ("StarfishGaitEnv", "StarfishGaitVectorEnv"),
    "DevoEvo/Starfish-v0": ("StarfishEnv", "StarfishVectorEnv"),
    "DevoEvo/VoxelGait-v0": ("VoxelGaitEnv", "VoxelGaitVectorEnv"),
    "DevoEvo/Voxel-v0": ("VoxelEnv", "VoxelVectorEnv"),
}

for _id, (_single, _vector) in _ENVS.items():
    if _id not in registry:
        register(id=_id, entry_point=f"devoevo_gym.envs:{_single}",
                 vector_entry_point=f"devoevo_gym.envs:{_vector}")

__all__ = ["Morphology", "ADULT", "__version__"]
