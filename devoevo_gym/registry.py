"""The environments of devoevo-gym and their robots, in one table.

Tools (the runner, the reports, replays) look a robot up by env id here,
never guess it from the id's spelling::

    from devoevo_gym.registry import robot_of

    robot = robot_of("DevoEvo/VoxelGait-v0")    # the robot class: its facts need no simulation
    robot.distance_unit         # 'body lengths'
    robot.gene_groups("evo")    # the genes that share a mutation rate (AFPO)
    robot.report                # 'voxel': Kriegman et al.'s conventions
    robot.resolve_solver()      # what "converged" means for it

Importing :mod:`devoevo_gym` registers every id of :data:`ENVS` with
Gymnasium; the robot modules (and the engine) are imported only when a robot
is looked up.  An env that is not listed (a plug-in, ``module:ID``) is
:class:`~devoevo_gym.robots.base.GenericRobot`: distances in metres, motor noise, no gene groups, the
paper's report.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from devoevo_gym.robots.base import GenericRobot, Robot


@dataclass(frozen=True)
class EnvEntry:
    """One registered env: its robot class (``"module:Class"``), its env classes in
    :mod:`devoevo_gym.envs` and the kwargs it is registered with (``(name, value)`` pairs)."""

    robot: str
    single: str
    vector: str
    kwargs: tuple = ()


STARFISH = "devoevo_gym.robots.starfish:StarfishRobot"
VOXEL = "devoevo_gym.robots.voxel:VoxelRobot"

ENVS = {
    "DevoEvo/StarfishGait-v0": EnvEntry(STARFISH, "StarfishGaitEnv", "StarfishGaitVectorEnv"),
    "DevoEvo/Starfish-v0": EnvEntry(STARFISH, "StarfishEnv", "StarfishVectorEnv"),
    "DevoEvo/VoxelGait-v0": EnvEntry(VOXEL, "VoxelGaitEnv", "VoxelGaitVectorEnv"),
    # v1: Kriegman's robot as Voxelyze simulates it by default (v0 keeps the lattice, for its runs)
    "DevoEvo/VoxelGait-v1": EnvEntry(VOXEL, "VoxelGaitEnv", "VoxelGaitVectorEnv", (("model", "voxelyze"),)),
    "DevoEvo/Voxel-v0": EnvEntry(VOXEL, "VoxelEnv", "VoxelVectorEnv"),
}


def registered_kwargs(env_id: str) -> dict:
    """The kwargs ``env_id`` is registered with (its defaults beyond the env class's; none for a
    plug-in): what a run's ``env_kwargs`` leave out."""
    entry = ENVS.get(str(env_id))
    return dict(entry.kwargs) if entry is not None else {}


def robot_of(env_id: str) -> type[Robot]:
    """The :class:`~devoevo_gym.robots.base.Robot` class of ``env_id`` (a Gymnasium id, or a
    plug-in's ``module:ID``); :class:`~devoevo_gym.robots.base.GenericRobot` if not listed."""
    entry = ENVS.get(str(env_id))
    if entry is None:
        return GenericRobot
    module, _, name = entry.robot.partition(":")
    return getattr(importlib.import_module(module), name)
