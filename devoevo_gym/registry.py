"""The environments of devoevo-gym and the facts about their robots, in one table.

Tools (the runner, the reports, replays) look a robot up by env id here,
never guess it from the id's spelling::

    from devoevo_gym.registry import robot_of

    robot = robot_of("DevoEvo/VoxelGait-v0")
    robot.distance_unit         # 'body lengths'
    robot.gene_groups("evo")    # the genes that share a mutation rate (AFPO)
    robot.report                # 'voxel': Kriegman et al.'s conventions

Importing :mod:`devoevo_gym` registers every id of :data:`ENVS` with
Gymnasium.  An env that is not listed (a plug-in, ``module:ID``) is
:data:`GENERIC`: distances in metres, motor noise, no gene groups, the
paper's report.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class Robot:
    """What the tools need to know of a robot beyond its envs.

    :param name: ``"starfish"``, ``"voxel"``, ...
    :param distance_unit: the unit of its distances, rewards and fitness.
    :param motor_noise: whether its gait episodes draw motor noise (then a
        replay with a new seed does not give the recorded fitness again).
    :param report: which report analyses its runs: ``"paper"`` (Benureau &
        Tani's figures and tests) or ``"voxel"`` (Kriegman et al.'s medians,
        bootstrapped CIs and shuffling/rolling split).
    :param gene_groups_function: ``"module:function"`` giving, for an
        encoding, the groups of genes that belong together (one per voxel for
        the voxel robot); None: no groups.
    :param solver_function: ``"module:function"`` reading a solver spec for this
        robot (its own meaning of ``"converged"``); None: the default presets.
    """

    name: str
    distance_unit: str = "m"
    motor_noise: bool = True
    report: str = "paper"
    gene_groups_function: str | None = None
    solver_function: str | None = None

    def gene_groups(self, encoding=None):
        """The groups of genes of the gait env's genotype for ``encoding`` (None: its default), or None."""
        if self.gene_groups_function is None:
            return None
        function = _function(self.gene_groups_function)
        return function() if encoding is None else function(encoding)

    def solver(self, spec=None):
        """The :class:`~devoevo_gym.physics.Solver` that ``spec`` (a name, settings or a Solver)
        means for this robot: what its envs simulate and its run folders record."""
        if self.solver_function is None:
            from devoevo_gym.physics import Solver

            return Solver.parse(spec)
        return _function(self.solver_function)(spec)


def _function(spec: str):
    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(module), name)


@dataclass(frozen=True)
class EnvEntry:
    """One registered env: its robot and its classes in :mod:`devoevo_gym.envs`."""

    robot: Robot
    single: str
    vector: str


STARFISH = Robot("starfish")
VOXEL = Robot("voxel", distance_unit="body lengths", motor_noise=False, report="voxel",
              gene_groups_function="devoevo_gym.robots.voxel:rate_groups",
              solver_function="devoevo_gym.robots.voxel:solver")
GENERIC = Robot("generic")

ENVS = {
    "DevoEvo/StarfishGait-v0": EnvEntry(STARFISH, "StarfishGaitEnv", "StarfishGaitVectorEnv"),
    "DevoEvo/Starfish-v0": EnvEntry(STARFISH, "StarfishEnv", "StarfishVectorEnv"),
    "DevoEvo/VoxelGait-v0": EnvEntry(VOXEL, "VoxelGaitEnv", "VoxelGaitVectorEnv"),
    "DevoEvo/Voxel-v0": EnvEntry(VOXEL, "VoxelEnv", "VoxelVectorEnv"),
}


def robot_of(env_id: str) -> Robot:
    """The robot of ``env_id`` (a Gymnasium id, or a plug-in's ``module:ID``); :data:`GENERIC` if not listed."""
    entry = ENVS.get(str(env_id))
    return GENERIC if entry is None else entry.robot
