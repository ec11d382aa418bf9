"""Gymnasium environments of the 2D starfish: open-loop gaits (ES) and closed loop (RL)."""

from __future__ import annotations

import dataclasses
import math
import warnings
from functools import lru_cache

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from devoevo_gym import rendering
from devoevo_gym.envs.base import (DIVERGED_REWARD, ClosedLoopEnv, ClosedLoopVectorEnv, GaitEnv, GaitVectorEnv,
                                   diverged_lanes, new_key)
from devoevo_gym.morphology import Morphology
from devoevo_gym.physics import World
from devoevo_gym.robots import starfish as sf

FRAME_STEPS = 10                    # physics steps between rendered frames (20 fps)
GROWTH_START, GROWTH_END = 10.0, 40.0   # evo-devo: the robot grows between these times (s)
GROWTH_STEPS = 10                   # ... its rest lengths updated every this many steps
RENDER_FPS = round(1 / (FRAME_STEPS * sf.DT))
GENOTYPE_SPACE = spaces.Box(0.0, 1.0, (sf.N_GENES,), np.float32)
COMMAND_SPACE = spaces.Box(-1.0, 1.0, (sf.N_GROUPS,), np.float32)
OBS_SIZE = 4 * sf.N_NODES + 4


@lru_cache(maxsize=256)
def _body(morphology: Morphology):
    return sf.build_body(morphology)


def make_world(morphologies, noise_keys, noise_std: float = sf.MOTOR_NOISE_STD, solver=None) -> World:
    """A World holding one starfish per morphology, with its motor-noise key.

    :param solver: a solver name (``"converged"``, the default; ``"paper"``) or
        :class:`~devoevo_gym.physics.Solver`.
    """
    morphologies = [Morphology.coerce(m) for m in morphologies]
    for m in set(morphologies):
        _warn_outside_validated_range(m)
    return World([_body(m) for m in morphologies],
                 gravity=[sf.GRAVITY * m.gravity for m in morphologies],
                 noise_std=noise_std, noise_keys=np.asarray(noise_keys, dtype=np.uint64),
                 dt=sf.DT, solver=solver, restitution=sf.RESTITUTION, bounce_speed=sf.BOUNCE_SPEED,
                 sliding_speed=sf.SLIDING_SPEED, actuation_step=sf.SETTLE_STEPS)


def _warn_outside_validated_range(morphology: Morphology) -> None:
    for name, (low, high) in sf.VALIDATED_RANGE.items():
        value = getattr(morphology, name)
        if not low <= value <= high:
            # one message per coefficient and side, so a developmental run warns once
            side = f"below {low:g}" if value < low else f"above {high:g}"
            warnings.warn(f"starfish {name} {side} lies outside the range the physics is validated for "
                          f"({low:g}..{high:g}; python -m benchmarks.physics): results may be numerical artefacts",
                          stacklevel=3)


def episode_steps(episode_time: float) -> int:
    """Physics steps of an episode of ``episode_time`` seconds (settling included)."""
    if not (isinstance(episode_time, (int, float)) and math.isfinite(episode_time)) or episode_time <= sf.SETTLE_TIME:
        raise ValueError(f"episode_time must be a number of seconds > the settling time "
                         f"{sf.SETTLE_TIME:.2f} s, got {episode_time!r}")
    return round(episode_time / sf.DT)


def growth_size(t: float, start, end):
    """Evo-devo size at time t: ``start`` until 10 s, linear to ``end`` at 40 s, then ``end``."""
    p = min(max((t - GROWTH_START) / (GROWTH_END - GROWTH_START), 0.0), 1.0)
    return np.asarray(start) + (np.asarray(end) - np.asarray(start)) * p


def run_gaits(world: World, genotypes, on_frame=None, steps: int = sf.EPISODE_STEPS, growth=None) -> dict:
    """Simulate whole gait episodes (settling then actuation) for every lane.

    :param genotypes: (n_bodies, 24) normalised genotypes (validated).
    :param on_frame: called with the world every FRAME_STEPS steps (rendering).
    :param steps: episode length in physics steps (60 s by default).
    :param growth: ``(start_sizes, end_sizes)``, each (n_bodies,): grow the
        robots within the episode (evo-devo), the world having been built at
        the start sizes; rest lengths are updated every GROWTH_STEPS steps.
    :returns: arrays (n_bodies,): fitness, distance, revolutions, rolled, finite.
    """
    amplitude, phase = sf.decode(genotypes)
    if amplitude.shape[0] != world.n_bodies:
        raise ValueError(f"expected {world.n_bodies} genotypes, got {amplitude.shape[0]}")
    world.set_gait(sf.muscle_channels(amplitude.T), sf.muscle_channels(phase.T))
    stops = {sf.SETTLE_STEPS, steps}
    if on_frame is not None:
        on_frame(world)
        stops |= set(range(FRAME_STEPS, steps + 1, FRAME_STEPS))
    growth_from = round(GROWTH_START / sf.DT)
    growth_to = round(GROWTH_END / sf.DT)
    if growth is not None:
        stops |= set(range(growth_from, min(growth_to, steps) + 1, GROWTH_STEPS))
    x0 = angle0 = None
    for stop in sorted(stops):
        if growth is not None and growth_from <= world.step <= growth_to:
            world.set_rest_lengths(*sf.rest_lengths(growth_size(world.step * sf.DT, *growth)))
        world.run(stop - world.step)
        if stop == sf.SETTLE_STEPS:
            n = world.n_bodies
            x0 = world.centre()[0, :n].copy()
            angle0 = world.track_angle[:n].copy()
        if on_frame is not None and stop % FRAME_STEPS == 0:
            on_frame(world)
    n = world.n_bodies
    finite = ~diverged_lanes(world)
    distance = np.where(finite, world.centre()[0, :n] - x0, DIVERGED_REWARD)
    revolutions = np.where(finite, (world.track_angle[:n] - angle0) / (2 * math.pi), 0.0)
    return {"fitness": distance, "distance": distance, "revolutions": revolutions,
            "rolled": np.abs(revolutions) >= sf.ROLL_REVOLUTIONS, "finite": finite}


def _check_growth(size):
    if size is None:
        return None
    if not (isinstance(size, (int, float)) and math.isfinite(size) and size > 0):
        raise ValueError(f"growth_start_size must be a finite number > 0, got {size!r}")
    return float(size)


def _gait_world(morphologies, keys, noise_std, growth_start_size, solver=None):
    """The World of a gait episode and its growth (None, or start and end sizes)."""
    if growth_start_size is None:
        return make_world(morphologies, keys, noise_std, solver), None
    children = [dataclasses.replace(m, size=growth_start_size) for m in morphologies]
    ends = np.array([m.size for m in morphologies])
    return make_world(children, keys, noise_std, solver), (np.full(len(ends), growth_start_size), ends)


def draw_starfish(world: World, lane: int = 0, width: int = 640, height: int = 400) -> np.ndarray:
    """An RGB frame of one lane: floor, springs (muscles coloured by command), centre."""
    pos = world.pos[:, :, lane].T
    colours = [rendering.FLEXIBLE if k == "flexible" else rendering.RIGID for k in sf.SPRING_KINDS]
    widths = np.where(sf.SPRING_KINDS == "muscle", 3, 2)
    rest0 = world.act_rest0[:, lane]
    for m, s in enumerate(sf.MUSCLE_SPRINGS):
        # the command is the relative change of the muscle's rest length
        colours[s] = rendering.muscle_colour(world.rest[s, lane] / rest0[m] - 1.0, sf.MAX_AMPLITUDE)
    centre = world.centre()[:, lane]
    return rendering.draw_springs_2d(pos, sf.SPRINGS, colours, widths, centre, width=width, height=height)


class _StarfishGait:
    """The starfish's hooks for the gait envs (see envs.base)."""

    def _init_starfish_gait(self, episode_time, growth_start_size):
        self.steps = episode_steps(episode_time)
        self.growth_start_size = _check_growth(growth_start_size)

    def _run_episodes(self, morphologies, genotypes, keys, on_frame=None) -> dict:
        genotypes = sf.check_genotypes(genotypes)
        world, growth = _gait_world(morphologies, keys, sf.MOTOR_NOISE_STD * self.motor_noise,
                                    self.growth_start_size, self.solver)
        return run_gaits(world, genotypes, on_frame, self.steps, growth)

    def _draw(self, world: World) -> np.ndarray:
        return draw_starfish(world)

    def _rest_world(self) -> World:
        return make_world([self.morphology], [0], 0.0, self.solver)


class StarfishGaitEnv(_StarfishGait, GaitEnv):
    """The paper's task: one step evaluates a whole 60 s open-loop gait.

    ## Description
    The 2D starfish of Benureau & Tani ("Morphological development at the
    evolutionary timescale") on a flat floor: a hexagonal body and six
    tentacles of 8 sections whose side springs are muscles.  The gait is
    open-loop: motor group g follows ``A_g sin(t + phi_g)``.  One ``step`` is
    one episode: the robot is dropped, settles for 3 pi s with zero command,
    then actuates until 60 s.  Made for evolution strategies.

    ## Action Space
    ``Box(0, 1, (24,), float32)``: the normalised genotype.  Gene 2g is the
    amplitude of motor group g (0..0.2), gene 2g+1 its phase (-pi..pi); group
    g = 2 j + half drives tentacle j's sections 1-4 (half 0) or 5-8 (half 1).
    Genes outside [0, 1], NaN or a wrong shape raise ``ValueError``.

    ## Observation Space
    ``Box(0, inf, (4,), float32)``: the morphology coefficients of the
    episode (relative to the adult).

    | index | meaning   | min | max |
    |-------|-----------|-----|-----|
    | 0     | size      | 0   | inf |
    | 1     | stiffness | 0   | inf |
    | 2     | mass      | 0   | inf |
    | 3     | gravity   | 0   | inf |

    ## Rewards
    The fitness: x displacement (m, rightwards positive) of the body centre
    (mean of the hexagon) from the start of actuation to 60 s.  If the
    simulation diverges, the reward is 0.0 and ``info["diverged"]`` is True.

    ## Starting State
    The robot at rest, its lowest particle 0.1 m above the floor.  Motor noise
    (independent, variance 1e-4, on every muscle at every step) is drawn from
    the env's seeded RNG, so ``reset(seed=s)`` fixes the episode.

    ## Episode End
    Every step terminates the episode.  ``info``: ``distance``, ``revolutions``
    (signed turns of the body; positive = counter-clockwise), ``rolled``
    (|revolutions| >= 2), ``finite``, ``diverged``.

    ## Arguments
    | kwarg         | default      | meaning                                   |
    |---------------|--------------|-------------------------------------------|
    | morphology    | adult        | a ``Morphology`` (or dict / 4-sequence)   |
    | motor_noise   | True         | False switches the motor noise off        |
    | episode_time  | 60.0         | episode length in s (settling included)   |
    | growth_start_size | None     | evo-devo: grow within the episode from this size (10 s) to the morphology's (40 s) |
    | render_mode   | None         | "rgb_array" or "human"                    |
    | solver        | "converged"  | the physics solver; "paper": the authors' literal 5 ms step of 5 sweeps, which creates energy in light and stiff robots (:mod:`devoevo_gym.physics.solver`) |

    ``set_morphology(m)`` changes the morphology from the next ``reset``.

    ## Vectorized environment
    ``gym.make_vec("DevoEvo/StarfishGait-v0", num_envs=N)`` simulates the N
    robots in one kernel call (:class:`StarfishGaitVectorEnv`); sub-env i of
    ``reset(seed=s)`` gives exactly the result of a single env reset with s+i.

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": RENDER_FPS}

    def __init__(self, morphology=None, motor_noise: bool = True, episode_time: float = sf.EPISODE_TIME,
                 growth_start_size=None, render_mode=None, solver=None):
        self._init_starfish_gait(episode_time, growth_start_size)
        self._init_gait(morphology, motor_noise, render_mode, GENOTYPE_SPACE, solver)


class StarfishGaitVectorEnv(_StarfishGait, GaitVectorEnv):
    """N starfish gait episodes per ``step`` in one batched kernel call (same-step
    autoreset, ``infos`` arrays with ``final_obs``: see
    :class:`devoevo_gym.envs.base.GaitVectorEnv`).  Sub-env i of ``reset(seed=s)``
    reproduces a single :class:`StarfishGaitEnv` reset with seed s+i.  The kwargs
    are :class:`StarfishGaitEnv`'s, without rendering.
    """

    metadata = {"render_modes": [], "render_fps": RENDER_FPS, "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, morphology=None, motor_noise: bool = True,
                 episode_time: float = sf.EPISODE_TIME, growth_start_size=None, render_mode=None, solver=None):
        self._init_starfish_gait(episode_time, growth_start_size)
        self._init_gait(num_envs, morphology, motor_noise, render_mode, GENOTYPE_SPACE, solver)


# ---------------------------------------------------------------------------
# Closed loop
# ---------------------------------------------------------------------------

class _StarfishClosedLoop:
    """The starfish's timing and hooks for the closed-loop envs (see envs.base)."""

    dt = sf.DT
    settle_steps = sf.SETTLE_STEPS
    episode_steps = sf.EPISODE_STEPS

    def _settled_world(self, morphologies, rngs) -> World:
        world = make_world(morphologies, [new_key(r) for r in rngs], sf.MOTOR_NOISE_STD * self.motor_noise,
                           self.solver)
        world.run(sf.SETTLE_STEPS)
        return world

    def _apply_commands(self, world: World, commands: np.ndarray) -> None:
        """Commands (n, 12) in [-1, 1] -> constant muscle channels (scaled to +-0.2)."""
        groups = np.clip(commands, -1.0, 1.0).T * sf.MAX_AMPLITUDE
        world.set_offsets(sf.muscle_channels(groups))

    def _observe(self, world: World, state) -> np.ndarray:
        """(n_bodies, OBS_SIZE) float32 observations, see StarfishEnv's table."""
        n = world.n_bodies
        centre = world.centre()[:, :n]                        # (2, n)
        angle = world.track_angle[:n]
        c, s = np.cos(angle), np.sin(angle)
        rel = world.pos[:, :, :n] - centre[:, None, :]         # (2, N, n)
        vel = world.vel[:, :, :n]
        # rotate by -angle: world frame -> body frame
        px = c * rel[0] + s * rel[1]
        py = -s * rel[0] + c * rel[1]
        vx = c * vel[0] + s * vel[1]
        vy = -s * vel[0] + c * vel[1]
        t = (state.elapsed * sf.DT - sf.SETTLE_TIME) / (sf.EPISODE_TIME - sf.SETTLE_TIME)
        obs = np.concatenate([px.T, py.T, vx.T, vy.T,
                              np.stack([s, c, state.angular_velocity, np.broadcast_to(t, (n,))], axis=1)], axis=1)
        return np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)

    def _draw(self, world: World, lane: int) -> np.ndarray:
        return draw_starfish(world, lane)


class StarfishEnv(_StarfishClosedLoop, ClosedLoopEnv):
    """Closed-loop control of the starfish, for reinforcement learning.

    ## Description
    The starfish of :class:`StarfishGaitEnv`, driven step by step: each
    ``step`` holds 12 motor-group commands for ``frame_skip`` physics steps
    (0.005 s each).  ``reset`` drops the robot and lets it settle for 3 pi s.

    ## Action Space
    ``Box(-1, 1, (12,), float32)``: one command per motor group (ordered as
    the gait env's groups), scaled to +-0.2 (the muscles' rest-length change).
    Values outside the box are clipped; NaN/inf or a wrong shape raise
    ``ValueError``.  Motor noise is added to every muscle at every step.

    ## Observation Space
    ``Box(-inf, inf, (436,), float32)``, in the body frame (origin at the
    body centre, x axis along the body angle):

    | index     | meaning                                              |
    |-----------|------------------------------------------------------|
    | 0-107     | x of particles 0..107 relative to the centre (m)     |
    | 108-215   | y of particles relative to the centre (m)            |
    | 216-323   | x velocity of the particles, body frame (m/s)        |
    | 324-431   | y velocity of the particles, body frame (m/s)        |
    | 432, 433  | sin and cos of the body angle                        |
    | 434       | body angular velocity (rad/s) over the last step     |
    | 435       | time since actuation started / 50.58 s (0 to 1)      |

    Particle order: hexagon 0-5, then each tentacle's section pairs and tip
    (see :mod:`devoevo_gym.robots.starfish`).

    ## Rewards
    The body centre's x progress (m) during the step.  0.0 if the simulation
    diverges.

    ## Episode End
    Truncated at 60 s after the drop (1012 steps at ``frame_skip`` 10; the
    last step is shorter).  Terminated, with ``info["diverged"]``, if the
    simulation diverges.  ``info``: ``distance`` and ``revolutions`` since the
    start of actuation, ``diverged``.

    ## Arguments
    | kwarg       | default | meaning                                 |
    |-------------|---------|-----------------------------------------|
    | morphology  | adult   | the starting morphology                 |
    | frame_skip  | 10      | control steps (5 ms) per env step       |
    | motor_noise | True    | False switches the motor noise off      |
    | render_mode | None    | "rgb_array" or "human"                  |
    | solver      | "converged" | or "paper", as for StarfishGait-v0  |

    ## Vectorized environment
    :class:`StarfishVectorEnv` (``gym.make_vec``): all sub-envs in one kernel
    call per step, next-step (default) or same-step autoreset; ``infos`` holds
    the same keys as arrays.

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": RENDER_FPS}

    def __init__(self, morphology=None, frame_skip: int = 10, motor_noise: bool = True, render_mode=None,
                 solver=None):
        self._init_closed_loop(morphology, frame_skip, motor_noise, render_mode, COMMAND_SPACE, OBS_SIZE, solver)


class StarfishVectorEnv(_StarfishClosedLoop, ClosedLoopVectorEnv):
    """N closed-loop starfish in one World: one kernel call per ``step``.

    Sub-env i of ``reset(seed=s)`` reproduces a single :class:`StarfishEnv`
    reset with seed s+i, bit for bit.  A sub-env that ends is reset (settled in
    a separate batch, then copied into its lane) according to
    ``autoreset_mode``: ``NEXT_STEP`` (Gymnasium's default; the next step
    resets it and ignores its action) or ``SAME_STEP`` (reset at once; the
    last observation is in ``infos["final_obs"]``, as Stable-Baselines3 expects).
    ``infos`` holds ``distance``, ``revolutions`` and ``diverged`` arrays, as the single env's ``info``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": RENDER_FPS,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, morphology=None, frame_skip: int = 10,
                 motor_noise: bool = True, render_mode=None, autoreset_mode=AutoresetMode.NEXT_STEP,
                 solver=None):
        self._init_closed_loop(num_envs, morphology, frame_skip, motor_noise, render_mode, autoreset_mode,
                               COMMAND_SPACE, OBS_SIZE, solver)
