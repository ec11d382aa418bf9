"""Gymnasium environments of the 3D voxel robot (Kriegman, Cheney & Bongard 2018): open-loop gaits (ES)
and closed loop (RL).

Each registered id is a thin subclass of an env class of :mod:`devoevo_gym.envs.base`
that builds its :class:`~devoevo_gym.robots.voxel.VoxelRobot` from its kwargs.
"""

from __future__ import annotations

from gymnasium.vector import AutoresetMode

from devoevo_gym.envs.base import ClosedLoopEnv, ClosedLoopVectorEnv, GaitEnv, GaitVectorEnv
from devoevo_gym.robots import voxel as vx
from devoevo_gym.robots.voxel import VoxelRobot

GAIT_FPS = round(1 / (vx.FRAME_STEPS * vx.DT))


class VoxelGaitEnv(GaitEnv):
    """The voxel robot of Kriegman et al. 2018: one step evaluates a whole 10.5 s gait.

    ## Description
    A 4 x 4 x 3 lattice of 1 cm voxels (E = 5 MPa; 1 kg each, as evosoro's
    density of 1e6 kg/m^3 makes them) on a floor with friction 1 (0.5
    sliding).  Voxel sizes are evolved, mirror-symmetric about the vertical
    plane that holds the direction of travel (left-right, as Kriegman's);
    every voxel starts at nominal size and grows linearly to its size over
    the first 0.25 s, and the robot settles until 0.5 s without actuation.
    Then every voxel pulses at 4 Hz with its own phase: its scale is its size
    s plus 0.14 min(1, (s - 0.25) / 0.75) sin(2 pi (4 t + phase)) in nominal
    units (Voxelyze), within [0.25, 1.75].  See :mod:`devoevo_gym.robots.voxel`
    for the particle-spring approximation of Voxelyze and the frames.

    ## Action Space
    ``Box(0, 1, (genes,), float32)``, the normalised genotype in Kriegman's
    voxel order (his X, lateral, slowest): ``encoding="evo"``: 24 size genes
    (one per mirrored pair) then 48 phase genes (72); ``"evo-devo"``: start
    sizes, end sizes, start phases, end phases (144), interpolated linearly
    from 0.5 s to 10.5 s.  Out-of-range, NaN or misshaped genotypes raise
    ``ValueError``.

    ## Observation Space
    The morphology coefficients (size, stiffness, mass, gravity), as for the starfish.

    ## Rewards
    Displacement of the centre of mass along the direction of travel (the
    engine's x axis; Kriegman's Y, his ``finalDistY``) from 0.5 s to 10.5 s,
    in body lengths (4 cm).  0.0 if the simulation diverges.

    ## Episode End
    Every step terminates.  ``info``: ``distance``, ``revolutions`` (turns in
    the x-z plane, about the lateral axis), ``rolled`` (>= 2 turns), ``finite``, ``diverged``.  The
    paper separates shuffling (< 30 body lengths) from rolling (> 30) by distance.

    ## Arguments
    | kwarg      | default | meaning                                   |
    |------------|---------|-------------------------------------------|
    | encoding   | "evo"   | "evo" or "evo-devo"                       |
    | morphology | adult   | coefficients; the paper's devo-evo develops ``mass`` |
    | render_mode | None   | "rgb_array" or "human"                    |
    | solver     | "converged" | 8 substeps of 5 sweeps; or "paper" (one 2 ms step of 5 sweeps) |
    | model      | v1: "voxelyze", v0: "lattice" | the dynamics: "voxelyze" (the port of Voxelyze's voxels and beams, as Kriegman ran it: docs/voxelyze.md; 2x the lattice's cost at adult mass, more for light robots; no ``solver``) or "lattice" (one particle a voxel, the soft-constraint engine; it does not roll) |

    ## Vectorized environment
    ``gym.make_vec("DevoEvo/VoxelGait-v0", num_envs=N)``: :class:`VoxelGaitVectorEnv`,
    the N robots in one kernel call per step, each lane the result of the single env.

    ## Version History
    * v1 (0.5): the same env with ``model="voxelyze"`` by default: Kriegman's robot moves as
      in Voxelyze (it rolls where his does; the lattice does not).
    * v0: initial version, the lattice by default; ``model="voxelyze"`` added in 0.4.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": GAIT_FPS}

    def __init__(self, encoding: str = "evo", morphology=None, render_mode=None, solver=None,
                 model: str = "lattice"):
        super().__init__(VoxelRobot(solver, encoding, model), morphology, render_mode)


class VoxelGaitVectorEnv(GaitVectorEnv):
    """N voxel gait episodes per ``step`` in one batched kernel call (same-step autoreset;
    see :class:`devoevo_gym.envs.base.GaitVectorEnv`).  The kwargs are :class:`VoxelGaitEnv`'s,
    without rendering."""

    metadata = {"render_modes": [], "render_fps": GAIT_FPS, "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, encoding: str = "evo", morphology=None, render_mode=None, solver=None,
                 model: str = "lattice"):
        super().__init__(VoxelRobot(solver, encoding, model), num_envs, morphology, render_mode)


class VoxelEnv(ClosedLoopEnv):
    """Closed-loop control of the voxel robot, for reinforcement learning.

    ## Description
    The 4 x 4 x 3 voxel robot of :class:`VoxelGaitEnv`, driven step by step:
    each ``step`` holds one scale command per voxel for ``frame_skip`` physics
    steps (2 ms each).  ``reset`` puts the robot on the floor at nominal size
    and lets it settle for 0.5 s.

    ## Action Space
    ``Box(-1, 1, (48,), float32)``: voxel i's scale is ``1 + 0.14 a_i`` (the
    gait's pulse amplitude), voxels in lattice order (x slowest, z fastest).
    Values outside the box are clipped; NaN/inf or a wrong shape raise
    ``ValueError``.

    ## Observation Space
    ``Box(-inf, inf, (292,), float32)``, world axes (x forward, z up):

    | index    | meaning                                                  |
    |----------|----------------------------------------------------------|
    | 0-143    | x (0-47), y (48-95), z (96-143) of each voxel relative to the centre (m) |
    | 144-287  | x, y, z velocities of the voxels (m/s), same order       |
    | 288, 289 | sin and cos of the body's angle in the x-z plane (rolling) |
    | 290      | its angular velocity (rad/s) over the last step          |
    | 291      | time since settling / 10 s (0 to 1)                      |

    ## Rewards
    The centre's x progress during the step, in body lengths (4 cm), as the
    gait env's fitness.  0.0 if the simulation diverges.

    ## Episode End
    Truncated 10 s after settling (500 steps at ``frame_skip`` 10; the last
    step is shorter when frame_skip does not divide 5000).  Terminated, with
    ``info["diverged"]``, if the simulation diverges.  ``info``:
    ``distance`` (body lengths) and ``revolutions`` since settling, ``diverged``.

    ## Arguments
    | kwarg       | default | meaning                                  |
    |-------------|---------|------------------------------------------|
    | morphology  | adult   | the starting morphology (e.g. ``{"mass": 0.25}``) |
    | frame_skip  | 10      | control steps (2 ms) per env step (20 ms) |
    | render_mode | None    | "rgb_array" or "human"                   |
    | solver      | "converged" | 8 substeps of 5 sweeps; or "paper" (one 2 ms step of 5 sweeps) |

    ## Vectorized environment
    :class:`VoxelVectorEnv` (``gym.make_vec``): all sub-envs in one kernel
    call per step, next-step (default) or same-step autoreset; ``infos`` holds
    the same keys as arrays.

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 50}

    def __init__(self, morphology=None, frame_skip: int = 10, render_mode=None, solver=None):
        super().__init__(VoxelRobot(solver, model="lattice"), morphology, frame_skip, render_mode)


class VoxelVectorEnv(ClosedLoopVectorEnv):
    """N closed-loop voxel robots in one World: one kernel call per ``step``
    (see :class:`devoevo_gym.envs.base.ClosedLoopVectorEnv` for the autoreset)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, morphology=None, frame_skip: int = 10, render_mode=None,
                 autoreset_mode=AutoresetMode.NEXT_STEP, solver=None):
        super().__init__(VoxelRobot(solver, model="lattice"), num_envs, morphology, frame_skip, render_mode,
                         autoreset_mode)
