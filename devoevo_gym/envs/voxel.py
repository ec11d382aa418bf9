"""Gymnasium environments of the 3D voxel robot (Kriegman, Cheney & Bongard 2018): open-loop gaits (ES)
and closed loop (RL)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from devoevo_gym import rendering
from devoevo_gym.envs.base import (DIVERGED_REWARD, ClosedLoopEnv, ClosedLoopVectorEnv, GaitEnv, GaitVectorEnv,
                                   diverged_lanes)
from devoevo_gym.morphology import Morphology
from devoevo_gym.physics import World
from devoevo_gym.robots import voxel as vx

SETTLE_STEPS = round(vx.SETTLE_TIME / vx.DT)
PRENATAL_STEPS = round(vx.PRENATAL_TIME / vx.DT)   # the voxels grow from nominal to their size (0.25 s)
EPISODE_STEPS = round(vx.EPISODE_TIME / vx.DT)
GROWTH_STEPS = round(0.01 / vx.DT)      # evo-devo: sizes and phases updated every 10 ms
FRAME_STEPS = round(0.05 / vx.DT)       # a rendered frame every 50 ms (20 fps)
N_VOXELS = int(np.prod(vx.LATTICE))


def make_world(morphologies, start_sizes, solver=None) -> World:
    """A World of voxel robots (no motor noise: Kriegman et al. have none), at nominal size.

    Every voxel starts at its nominal size, as Voxelyze's voxels do
    (``ResetVoxel``), channels and contact radii included;
    :func:`run_voxel_gaits` then grows them to ``start_sizes`` over the first
    0.25 s.

    :param start_sizes: (n_bodies, n_voxels) the voxels' genetic size factors
        at the start of the episode, checked here.
    :param solver: a solver name (``"converged"``, the default: for this robot
        :data:`~devoevo_gym.robots.voxel.CONVERGED_SOLVER`, 8 substeps of 5
        sweeps; ``"paper"``: one 2 ms step of 5 sweeps) or
        :class:`~devoevo_gym.physics.Solver`.
    """
    morphologies = [Morphology.coerce(m) for m in morphologies]
    n = int(np.prod(vx.LATTICE))
    start_sizes = np.asarray(start_sizes, dtype=float)
    if start_sizes.shape != (len(morphologies), n):
        raise ValueError(f"start_sizes must have shape ({len(morphologies)}, {n}), got {start_sizes.shape}")
    bodies = [vx.build_body(m, np.ones(n)) for m in morphologies]
    world = World(bodies, gravity=[vx.GRAVITY * m.gravity for m in morphologies], noise_std=0.0,
                  noise_keys=np.zeros(len(bodies), np.uint64), dt=vx.DT, solver=vx.solver(solver), restitution=0.0,
                  omega=2 * np.pi * vx.FREQUENCY, actuation_step=SETTLE_STEPS, channel_bounds=vx.SCALE_BOUNDS)
    world.set_offsets(np.ones((n, len(bodies))))
    return world


def _set_voxels(world: World, sizes, phases):
    offset, amplitude, phase = vx.gait_channels(sizes, phases)
    world.set_gait(amplitude, phase, offset)


def grow_and_settle(world: World, sizes, phases, half_side, until_step: int = SETTLE_STEPS) -> None:
    """Run a nominal-size world (:func:`make_world`) to ``until_step``: the voxels grow
    linearly from nominal to ``sizes`` over the first 0.25 s, one control step at a time
    (Voxelyze's prenatal development), then hold them.  No actuation before 0.5 s.

    :param sizes, phases: (n_bodies, n_voxels) the genetic sizes and the phases.
    :param half_side: (n_voxels, n_bodies) half the nominal side of each voxel (its
        contact radius at size 1).
    """
    while world.step < min(until_step, PRENATAL_STEPS):
        current = vx.prenatal_sizes(sizes, world.step * vx.DT)
        _set_voxels(world, current, phases)
        world.set_radius(half_side * current.T)
        world.run(1)
    if world.step < until_step:
        _set_voxels(world, sizes, phases)
        world.set_radius(half_side * np.asarray(sizes, float).T)
        world.run(until_step - world.step)


def draw_voxel_robot(world: World, lane: int = 0, width: int = 640, height: int = 400,
                     size_factors=None) -> np.ndarray:
    """An RGB frame of one lane: shaded cubes, scaled and coloured by their actuation.

    :param size_factors: (n_voxels,) each voxel's size without actuation;
        default: the channel offsets (the gait envs' sizes).
    """
    offsets = world.ch_offset[:, lane]
    factors = offsets if size_factors is None else np.asarray(size_factors, dtype=float)
    phase_t = world.omega * max(world.step - 1 - world.actuation_step, 0) * world.dt
    active = world.step > world.actuation_step
    pulse = world.ch_amp[:, lane] * (np.sin(phase_t) * world.ch_cos[:, lane] + np.cos(phase_t) * world.ch_sin[:, lane])
    channel = np.clip(offsets + pulse * active, *world.channel_bounds)          # the voxels' current scales
    scales = np.divide(channel, factors, out=np.ones_like(channel), where=factors > 0) - 1.0
    return rendering.draw_voxels(world.pos[:, :, lane].T, 2 * world.radius[:, lane] * (1 + scales), scales,
                                 width=width, height=height)


def run_voxel_gaits(world: World, genes: dict, on_chunk=None) -> dict:
    """Simulate 10.5 s voxel episodes for every lane; distances in body lengths from 0.5 s.

    :param genes: :func:`devoevo_gym.robots.voxel.decode` output, one row per lane.
    :param on_chunk: called with the world after each chunk (evo-devo updates, tests).
    """
    n = world.n_bodies
    evo_devo = not (np.array_equal(genes["size_start"], genes["size_end"])
                    and np.array_equal(genes["phase_start"], genes["phase_end"]))
    radius_per_size = world.radius[:, :n].copy()                        # half the voxel side, per lane
    grow_and_settle(world, genes["size_start"], genes["phase_start"], radius_per_size)
    # progress along the engine's x axis: Kriegman's finalDistY (see devoevo_gym.robots.voxel)
    x0 = world.centre()[0, :n].copy()
    angle0 = world.track_angle[:n].copy()
    if on_chunk is not None:
        on_chunk(world)
    while world.step < EPISODE_STEPS:
        steps = GROWTH_STEPS if (evo_devo or on_chunk is not None) else EPISODE_STEPS - world.step
        if evo_devo:
            # linear from the start values at 0.5 s to the end values at 10.5 s
            p = (world.step - SETTLE_STEPS) / (EPISODE_STEPS - SETTLE_STEPS)
            sizes = genes["size_start"] + p * (genes["size_end"] - genes["size_start"])
            _set_voxels(world, sizes, genes["phase_start"] + p * (genes["phase_end"] - genes["phase_start"]))
            world.set_radius(radius_per_size * sizes.T)                  # contact follows the size
        world.run(min(steps, EPISODE_STEPS - world.step))
        if on_chunk is not None:
            on_chunk(world)
    finite = ~diverged_lanes(world)
    distance = np.where(finite, (world.centre()[0, :n] - x0) / vx.BODY_LENGTH, DIVERGED_REWARD)
    revolutions = np.where(finite, (world.track_angle[:n] - angle0) / (2 * np.pi), 0.0)
    return {"fitness": distance, "distance": distance, "revolutions": revolutions,
            "rolled": np.abs(revolutions) >= 2.0, "finite": finite}


class _VoxelGait:
    """The voxel robot's hooks for the gait envs (see envs.base); no motor noise."""

    resolve_solver = staticmethod(vx.solver)

    def _init_voxel_gait(self, encoding):
        self.genes = vx.n_genes(encoding)
        self.encoding = encoding
        return spaces.Box(0.0, 1.0, (self.genes,), np.float32)

    def _run_episodes(self, morphologies, genotypes, keys, on_frame=None) -> dict:
        genes = vx.decode(genotypes, self.encoding)
        on_chunk = None
        if on_frame is not None:
            def on_chunk(world):
                if (world.step - SETTLE_STEPS) % FRAME_STEPS == 0:
                    on_frame(world)

        return run_voxel_gaits(make_world(morphologies, genes["size_start"], self.solver), genes, on_chunk)

    def _draw(self, world: World) -> np.ndarray:
        return draw_voxel_robot(world)

    def _rest_world(self) -> World:
        world = make_world([self.morphology], [np.ones(N_VOXELS)], self.solver)
        _set_voxels(world, np.ones((1, N_VOXELS)), np.zeros((1, N_VOXELS)))
        return world


class VoxelGaitEnv(_VoxelGait, GaitEnv):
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

    ## Vectorized environment
    ``gym.make_vec("DevoEvo/VoxelGait-v0", num_envs=N)``: :class:`VoxelGaitVectorEnv`,
    the N robots in one kernel call per step, each lane the result of the single env.

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": round(1 / (FRAME_STEPS * vx.DT))}

    def __init__(self, encoding: str = "evo", morphology=None, render_mode=None, solver=None):
        self._init_gait(morphology, False, render_mode, self._init_voxel_gait(encoding), solver)


class VoxelGaitVectorEnv(_VoxelGait, GaitVectorEnv):
    """N voxel gait episodes per ``step`` in one batched kernel call (same-step autoreset;
    see :class:`devoevo_gym.envs.base.GaitVectorEnv`).  The kwargs are :class:`VoxelGaitEnv`'s,
    without rendering."""

    metadata = {"render_modes": [], "render_fps": 20, "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, encoding: str = "evo", morphology=None, render_mode=None, solver=None):
        self._init_gait(num_envs, morphology, False, render_mode, self._init_voxel_gait(encoding), solver)


# ---------------------------------------------------------------------------
# Closed loop
# ---------------------------------------------------------------------------

VOXEL_COMMAND_SPACE = spaces.Box(-1.0, 1.0, (N_VOXELS,), np.float32)
VOXEL_OBS_SIZE = 6 * N_VOXELS + 4


class _VoxelClosedLoop:
    """The voxel robot's timing and hooks for the closed-loop envs (see envs.base)."""

    resolve_solver = staticmethod(vx.solver)

    dt = vx.DT
    settle_steps = SETTLE_STEPS
    episode_steps = EPISODE_STEPS
    distance_unit = vx.BODY_LENGTH

    def _settled_world(self, morphologies, rngs) -> World:
        # deterministic (no motor noise): the RNGs are not drawn from
        world = make_world(morphologies, [np.ones(N_VOXELS)] * len(morphologies), self.solver)
        world.set_offsets(np.ones((N_VOXELS, len(morphologies))))
        world.run(SETTLE_STEPS)
        return world

    def _apply_commands(self, world: World, commands: np.ndarray) -> None:
        """Commands (n, 48) in [-1, 1] -> voxel scales 1 +- 0.14 (the gait's amplitude)."""
        world.set_offsets(1.0 + vx.ACTUATION * np.clip(commands, -1.0, 1.0).T)

    def _observe(self, world: World, state) -> np.ndarray:
        """(n_bodies, VOXEL_OBS_SIZE) float32 observations, see VoxelEnv's table."""
        n = world.n_bodies
        rel = world.pos[:, :, :n] - world.centre()[:, None, :n]          # (3, 48, n)
        vel = world.vel[:, :, :n]
        angle = world.track_angle[:n]
        t = (state.elapsed * vx.DT - vx.SETTLE_TIME) / (vx.EPISODE_TIME - vx.SETTLE_TIME)
        obs = np.concatenate([rel.reshape(-1, n).T, vel.reshape(-1, n).T,
                              np.stack([np.sin(angle), np.cos(angle), state.angular_velocity,
                                        np.broadcast_to(t, (n,))], axis=1)], axis=1)
        return np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)

    def _draw(self, world: World, lane: int) -> np.ndarray:
        return draw_voxel_robot(world, lane, size_factors=np.ones(N_VOXELS))    # the commands are the scales


class VoxelEnv(_VoxelClosedLoop, ClosedLoopEnv):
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
        self._init_closed_loop(morphology, frame_skip, False, render_mode, VOXEL_COMMAND_SPACE, VOXEL_OBS_SIZE,
                               solver)


class VoxelVectorEnv(_VoxelClosedLoop, ClosedLoopVectorEnv):
    """N closed-loop voxel robots in one World: one kernel call per ``step``
    (see :class:`devoevo_gym.envs.base.ClosedLoopVectorEnv` for the autoreset)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, morphology=None, frame_skip: int = 10, render_mode=None,
                 autoreset_mode=AutoresetMode.NEXT_STEP, solver=None):
        self._init_closed_loop(num_envs, morphology, frame_skip, False, render_mode, autoreset_mode,
                               VOXEL_COMMAND_SPACE, VOXEL_OBS_SIZE, solver)
