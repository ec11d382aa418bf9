"""devoevo-gym: soft mass-spring robots whose morphology develops across generations.

Importing the package registers the environments in the ``DevoEvo/`` namespace::

    import gymnasium as gym
    import devoevo_gym

    env = gym.make("DevoEvo/StarfishGait-v0")
    vec = gym.make_vec("DevoEvo/StarfishGait-v0", num_envs=20)

The ids and their robots' facts are in :mod:`devoevo_gym.registry`.
"""

from importlib.metadata import PackageNotFoundError, version

from gymnasium.envs import registration

from devoevo_gym.morphology import ADULT, Morphology
from devoevo_gym.registry import ENVS, robot_of

try:
    __version__ = version("devoevo-gym")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

for _id, _entry in ENVS.items():
    if _id not in registration.registry:
        registration.register(id=_id, entry_point=f"devoevo_gym.envs:{_entry.single}",
                              vector_entry_point=f"devoevo_gym.envs:{_entry.vector}", kwargs=dict(_entry.kwargs))

__all__ = ["Morphology", "ADULT", "robot_of", "__version__"]
