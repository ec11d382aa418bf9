"""Gymnasium environments of the 2D starfish: open-loop gaits (ES) and closed loop (RL)."""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from devoevo_gym import rendering
from devoevo_gym.morphology import Morphology
from devoevo_gym.physics import World
from devoevo_gym.robots import starfish as sf

FRAME_STEPS = 10                    # physics steps between rendered frames (20 fps)
GROWTH_START, GROWTH_END = 10.0, 40.0   # evo-devo: the robot grows between these times (s)
GROWTH_STEPS = 10                   # ... its rest lengths updated every this many steps
RENDER_FPS = round(1 / (FRAME_STEPS * sf.DT))
DIVERGED_REWARD = 0.0               # reward of an episode whose simulation blew up
MAX_COORDINATE = 1e6                # |position| beyond this (m) counts as diverged

MORPHOLOGY_SPACE = spaces.Box(0.0, np.inf, (4,), np.float32)
GENOTYPE_SPACE = spaces.Box(0.0, 1.0, (sf.N_GENES,), np.float32)
COMMAND_SPACE = spaces.Box(-1.0, 1.0, (sf.N_GROUPS,), np.float32)
OBS_SIZE = 4 * sf.N_NODES + 4


@lru_cache(maxsize=256)
def _body(morphology: Morphology):
    return sf.build_body(morphology)


def _new_key(rng: np.random.Generator) -> np.uint64:
    return rng.integers(np.iinfo(np.uint64).max, dtype=np.uint64, endpoint=True)


def make_world(morphologies, noise_keys, noise_std: float = sf.MOTOR_NOISE_STD) -> World:
    """A World holding one starfish per morphology, with its motor-noise key."""
    morphologies = [Morphology.coerce(m) for m in morphologies]
    return World([_body(m) for m in morphologies],
                 gravity=[sf.GRAVITY * m.gravity for m in morphologies],
                 noise_std=noise_std, noise_keys=np.asarray(noise_keys, dtype=np.uint64),
                 dt=sf.DT, restitution=sf.RESTITUTION, actuation_step=sf.SETTLE_STEPS)


def diverged_lanes(world: World) -> np.ndarray:
    """(n_bodies,) True where the simulation is no longer finite or bounded."""
    n = world.n_bodies
    with np.errstate(invalid="ignore"):
        bounded = (np.abs(world.pos[..., :n]) < MAX_COORDINATE).all(axis=(0, 1))
    return ~(world.finite() & bounded)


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


def _gait_world(morphologies, keys, noise_std, growth_start_size):
    """The World of a gait episode and its growth (None, or start and end sizes)."""
    if growth_start_size is None:
        return make_world(morphologies, keys, noise_std), None
    children = [dataclasses.replace(m, size=growth_start_size) for m in morphologies]
    ends = np.array([m.size for m in morphologies])
    return make_world(children, keys, noise_std), (np.full(len(ends), growth_start_size), ends)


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


def _check_action_array(action, shape, what):
    a = np.asarray(action)
    if a.shape != shape:
        raise ValueError(f"{what}: expected an action of shape {shape}, got {a.shape}")
    try:
        a = a.astype(np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: actions must be numbers, got dtype {np.asarray(action).dtype}") from None
    if not np.isfinite(a).all():
        raise ValueError(f"{what}: action contains NaN or inf")
    return a


class _HumanViewer:
    """A matplotlib window showing frames (render_mode="human")."""

    def __init__(self):
        self.figure = self.image = None

    def show(self, frame):
        import matplotlib.pyplot as plt

        if self.figure is None:
            plt.ion()
            self.figure, ax = plt.subplots()
            ax.set_axis_off()
            self.image = ax.imshow(frame)
        else:
            self.image.set_data(frame)
        plt.pause(1.0 / RENDER_FPS)

    def close(self):
        if self.figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self.figure)
            self.figure = None


class _RobotEnvBase(gym.Env):
    """Morphology bookkeeping and the human viewer, shared by the single envs (starfish and voxel)."""

    def _init_common(self, morphology, motor_noise, render_mode):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; use one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.motor_noise = bool(motor_noise)
        self._pending = Morphology.coerce(morphology) if morphology is not None else Morphology()
        self.morphology = self._pending
        self._viewer = _HumanViewer() if render_mode == "human" else None

    def set_morphology(self, morphology) -> None:
        """Use ``morphology`` from the next reset on."""
        self._pending = Morphology.coerce(morphology)

    def _start_episode(self, seed):
        super().reset(seed=seed)
        self.morphology = self._pending

    def _gait_result(self, result):
        """The step tuple of a one-step gait episode from a run's result arrays (one lane)."""
        info = {k: (bool(v[0]) if v.dtype == bool else float(v[0])) for k, v in result.items() if k != "fitness"}
        info["diverged"] = not info["finite"]
        return self.morphology.as_array(), float(result["fitness"][0]), True, False, info

    def close(self):
        if self._viewer is not None:
            self._viewer.close()


class StarfishGaitEnv(_RobotEnvBase):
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
                 growth_start_size=None, render_mode=None):
        self.steps = episode_steps(episode_time)
        self.growth_start_size = _check_growth(growth_start_size)
        self._init_common(morphology, motor_noise, render_mode)
        self.observation_space = MORPHOLOGY_SPACE
        self.action_space = GENOTYPE_SPACE
        self._key = None
        self.episode_frames = []

    def reset(self, *, seed=None, options=None):
        self._start_episode(seed)
        self._key = _new_key(self.np_random)
        self.episode_frames = []
        return self.morphology.as_array(), {}

    def step(self, action):
        if self._key is None:
            raise RuntimeError("call reset() before step()")
        genotype = _check_action_array(action, GENOTYPE_SPACE.shape, "StarfishGait")
        genotype = sf.check_genotypes(genotype)
        world, growth = _gait_world([self.morphology], [self._key], sf.MOTOR_NOISE_STD * self.motor_noise,
                                    self.growth_start_size)
        on_frame = None
        if self.render_mode is not None:
            self.episode_frames = []

            def on_frame(w):
                frame = draw_starfish(w)
                self.episode_frames.append(frame)
                if self._viewer is not None:
                    self._viewer.show(frame)

        result = run_gaits(world, genotype, on_frame, self.steps, growth)
        self._key = None    # one step per episode
        return self._gait_result(result)

    def render(self):
        if self.render_mode == "rgb_array":
            if self.episode_frames:
                return self.episode_frames[-1]
            world = make_world([self.morphology], [0], 0.0)
            return draw_starfish(world)
        return None


class _RobotVectorBase(VectorEnv):
    """Seeding and morphology bookkeeping shared by the vector envs."""

    def __init__(self, num_envs: int, morphology=None, motor_noise: bool = True):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.num_envs = int(num_envs)
        self.motor_noise = bool(motor_noise)
        adult = Morphology.coerce(morphology) if morphology is not None else Morphology()
        self._pending = [adult] * self.num_envs
        self.morphologies = list(self._pending)
        self._rngs = [seeding.np_random()[0] for _ in range(self.num_envs)]

    def set_morphology(self, morphology, indices=None) -> None:
        """Use ``morphology`` for the sub-envs ``indices`` (default all) from their next reset.

        ``morphology`` may also be a sequence of morphologies, one per index.
        """
        idx = range(self.num_envs) if indices is None else np.atleast_1d(indices)
        idx = [int(i) for i in idx]
        for i in idx:
            if not 0 <= i < self.num_envs:
                raise ValueError(f"sub-env index {i} out of range [0, {self.num_envs})")
        if isinstance(morphology, (list, tuple)) and morphology and not isinstance(morphology[0], (int, float)):
            if len(morphology) != len(idx):
                raise ValueError(f"got {len(morphology)} morphologies for {len(idx)} sub-envs")
            values = [Morphology.coerce(m) for m in morphology]
        else:
            values = [Morphology.coerce(morphology)] * len(idx)
        for i, m in zip(idx, values):
            self._pending[i] = m

    def _seed(self, seed):
        if seed is None:
            return
        if isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"expected {self.num_envs} seeds, got {len(seeds)}")
        self._rngs = [seeding.np_random(s)[0] for s in seeds]

    def _observations(self):
        return np.stack([m.as_array() for m in self.morphologies])


class StarfishGaitVectorEnv(_RobotVectorBase):
    """N open-loop gait episodes per ``step``, simulated in one batched kernel call.

    Every step is a whole episode, so every sub-env terminates at every step
    and is reset in the same step (``AutoresetMode.SAME_STEP``): call
    ``reset(seed=...)`` once, then ``step(genotypes)`` once per generation.
    ``infos`` holds arrays ``distance``, ``revolutions``, ``rolled``,
    ``finite``, ``diverged`` (with Gymnasium's ``_key`` masks) and
    ``final_obs``, the morphology each genotype was evaluated on.
    Sub-env i of ``reset(seed=s)`` reproduces a single env reset with seed s+i.
    """

    metadata = {"render_modes": [], "render_fps": RENDER_FPS, "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, morphology=None, motor_noise: bool = True,
                 episode_time: float = sf.EPISODE_TIME, growth_start_size=None, render_mode=None):
        if render_mode is not None:
            raise ValueError("StarfishGaitVectorEnv does not render; use the single env or "
                             "devoevo_gym.rendering.record_gait for videos")
        super().__init__(num_envs, morphology, motor_noise)
        self.steps = episode_steps(episode_time)
        self.growth_start_size = _check_growth(growth_start_size)
        self.render_mode = None
        self.single_observation_space = MORPHOLOGY_SPACE
        self.single_action_space = GENOTYPE_SPACE
        self.observation_space = batch_space(MORPHOLOGY_SPACE, self.num_envs)
        self.action_space = batch_space(GENOTYPE_SPACE, self.num_envs)
        self._keys = None

    def reset(self, *, seed=None, options=None):
        self._seed(seed)
        self._start_episodes()
        return self._observations(), {}

    def _start_episodes(self):
        self.morphologies = list(self._pending)
        self._keys = np.array([_new_key(r) for r in self._rngs], dtype=np.uint64)

    def step(self, actions):
        if self._keys is None:
            raise RuntimeError("call reset() before step()")
        genotypes = _check_action_array(actions, self.action_space.shape, "StarfishGait vector env")
        genotypes = sf.check_genotypes(genotypes)
        world, growth = _gait_world(self.morphologies, self._keys, sf.MOTOR_NOISE_STD * self.motor_noise,
                                    self.growth_start_size)
        result = run_gaits(world, genotypes, steps=self.steps, growth=growth)
        final_obs = self._observations()
        n = self.num_envs
        infos = {k: result[k] for k in ("distance", "revolutions", "rolled", "finite")}
        infos["diverged"] = ~result["finite"]
        infos["final_obs"] = final_obs
        for k in list(infos):
            infos["_" + k] = np.ones(n, dtype=bool)
        self._start_episodes()
        return (self._observations(), result["fitness"].astype(np.float64),
                np.ones(n, dtype=bool), np.zeros(n, dtype=bool), infos)


# ---------------------------------------------------------------------------
# Closed loop
# ---------------------------------------------------------------------------

def _observe(world: World, elapsed_steps, angular_velocity) -> np.ndarray:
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
    t = (np.asarray(elapsed_steps) * sf.DT - sf.SETTLE_TIME) / (sf.EPISODE_TIME - sf.SETTLE_TIME)
    obs = np.concatenate([px.T, py.T, vx.T, vy.T,
                          np.stack([s, c, angular_velocity, np.broadcast_to(t, (n,))], axis=1)], axis=1)
    return np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)


class _ClosedLoopState:
    """Per-lane episode bookkeeping of the closed-loop envs."""

    def __init__(self, world: World, steps: int):
        n = world.n_bodies
        self.elapsed = np.full(n, steps, dtype=np.int64)   # physics steps since the drop
        self.x = world.centre()[0, :n].copy()
        self.angle = world.track_angle[:n].copy()
        self.angular_velocity = np.zeros(n)


def _settled_world(morphologies, keys, noise_std) -> World:
    world = make_world(morphologies, keys, noise_std)
    world.run(sf.SETTLE_STEPS)
    return world


def _apply_commands(world: World, commands: np.ndarray) -> None:
    """Commands (n, 12) in [-1, 1] -> constant muscle channels (scaled to +-0.2)."""
    groups = np.clip(commands, -1.0, 1.0).T * sf.MAX_AMPLITUDE
    world.set_offsets(sf.muscle_channels(groups))


class StarfishEnv(_RobotEnvBase):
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
    | frame_skip  | 10      | physics steps per env step              |
    | motor_noise | True    | False switches the motor noise off      |
    | render_mode | None    | "rgb_array" or "human"                  |

    ## Vectorized environment
    :class:`StarfishVectorEnv` (``gym.make_vec``): all sub-envs in one kernel
    call per step, next-step autoreset.

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": RENDER_FPS}

    def __init__(self, morphology=None, frame_skip: int = 10, motor_noise: bool = True, render_mode=None):
        if int(frame_skip) < 1:
            raise ValueError(f"frame_skip must be >= 1, got {frame_skip}")
        self.frame_skip = int(frame_skip)
        self.metadata = dict(self.metadata, render_fps=max(1, round(1 / (self.frame_skip * sf.DT))))
        self._init_common(morphology, motor_noise, render_mode)
        self.observation_space = spaces.Box(-np.inf, np.inf, (OBS_SIZE,), np.float32)
        self.action_space = COMMAND_SPACE
        self.world = None

    def reset(self, *, seed=None, options=None):
        self._start_episode(seed)
        self.world = _settled_world([self.morphology], [_new_key(self.np_random)],
                                    sf.MOTOR_NOISE_STD * self.motor_noise)
        self.state = _ClosedLoopState(self.world, sf.SETTLE_STEPS)
        self._x0, self._angle0 = float(self.state.x[0]), float(self.state.angle[0])
        if self.render_mode == "human":
            self.render()
        return _observe(self.world, self.state.elapsed, self.state.angular_velocity)[0], {}

    def step(self, action):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        command = _check_action_array(action, COMMAND_SPACE.shape, "Starfish")
        world, state = self.world, self.state
        _apply_commands(world, command[None])
        n_steps = min(self.frame_skip, sf.EPISODE_STEPS - int(state.elapsed[0]))
        world.run(n_steps)
        state.elapsed += n_steps
        diverged = bool(diverged_lanes(world)[0])
        x = world.centre()[0, 0]
        angle = world.track_angle[0]
        reward = DIVERGED_REWARD if diverged else float(x - state.x[0])
        state.angular_velocity[0] = 0.0 if diverged else (angle - state.angle[0]) / (n_steps * sf.DT)
        state.x[0], state.angle[0] = x, angle
        truncated = bool(state.elapsed[0] >= sf.EPISODE_STEPS) and not diverged
        obs = _observe(world, state.elapsed, state.angular_velocity)[0]
        revolutions = (angle - self._angle0) / (2 * math.pi)
        info = {"distance": 0.0 if diverged else float(x - self._x0),
                "revolutions": 0.0 if diverged else float(revolutions), "diverged": diverged}
        if self.render_mode == "human":
            self.render()
        return obs, reward, diverged, truncated, info

    def render(self):
        if self.render_mode is None:
            return None
        world = self.world if self.world is not None else make_world([self.morphology], [0], 0.0)
        frame = draw_starfish(world)
        if self.render_mode == "human":
            self._viewer.show(frame)
            return None
        return frame


class StarfishVectorEnv(_RobotVectorBase):
    """N closed-loop starfish in one World: one kernel call per ``step``.

    Sub-env i of ``reset(seed=s)`` reproduces a single :class:`StarfishEnv`
    reset with seed s+i, bit for bit.  A sub-env that ends is reset (settled in
    a separate batch, then copied into its lane) according to
    ``autoreset_mode``: ``NEXT_STEP`` (Gymnasium's default; the next step
    resets it and ignores its action) or ``SAME_STEP`` (reset at once; the
    last observation is in ``infos["final_obs"]``, as Stable-Baselines3 expects).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": RENDER_FPS,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, morphology=None, frame_skip: int = 10,
                 motor_noise: bool = True, render_mode=None, autoreset_mode=AutoresetMode.NEXT_STEP):
        if int(frame_skip) < 1:
            raise ValueError(f"frame_skip must be >= 1, got {frame_skip}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; use 'rgb_array'")
        autoreset_mode = AutoresetMode(autoreset_mode)
        if autoreset_mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode must be NEXT_STEP or SAME_STEP")
        super().__init__(num_envs, morphology, motor_noise)
        self.metadata = dict(self.metadata, autoreset_mode=autoreset_mode)
        self.render_mode = render_mode
        self.frame_skip = int(frame_skip)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (OBS_SIZE,), np.float32)
        self.single_action_space = COMMAND_SPACE
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(COMMAND_SPACE, self.num_envs)
        self.world = None
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def _noise_std(self):
        return sf.MOTOR_NOISE_STD * self.motor_noise

    def reset(self, *, seed=None, options=None):
        self._seed(seed)
        self.morphologies = list(self._pending)
        keys = [_new_key(r) for r in self._rngs]
        self.world = _settled_world(self.morphologies, keys, self._noise_std())
        self.state = _ClosedLoopState(self.world, sf.SETTLE_STEPS)
        self._autoreset[:] = False
        return _observe(self.world, self.state.elapsed, self.state.angular_velocity), {}

    def _restart(self, lanes, obs) -> None:
        """Start new episodes in ``lanes`` (settled in a batch of their own); fill their obs rows."""
        for i in lanes:
            self.morphologies[i] = self._pending[i]
        fresh = _settled_world([self.morphologies[i] for i in lanes],
                               [_new_key(self._rngs[i]) for i in lanes], self._noise_std())
        self.world.copy_lanes(fresh, np.arange(lanes.size), lanes)
        st = _ClosedLoopState(fresh, sf.SETTLE_STEPS)
        state = self.state
        state.elapsed[lanes], state.x[lanes], state.angle[lanes] = st.elapsed, st.x, st.angle
        state.angular_velocity[lanes] = 0.0
        obs[lanes] = _observe(fresh, st.elapsed, st.angular_velocity)

    def step(self, actions):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        commands = _check_action_array(actions, self.action_space.shape, "Starfish vector env")
        n = self.num_envs
        world, state = self.world, self.state
        resetting = self._autoreset.copy()          # NEXT_STEP: lanes that ended last step
        _apply_commands(world, commands)

        # Lanes advance min(frame_skip, remaining) steps; they differ only for
        # a lane's shorter last step.  Each lane is measured when it reaches
        # its count; a lane that ended keeps running, unobserved, until reset.
        targets = np.where(resetting, 0, np.minimum(self.frame_skip, sf.EPISODE_STEPS - state.elapsed))
        reward = np.zeros(n)
        diverged = np.zeros(n, dtype=bool)
        obs = np.zeros((n, OBS_SIZE), dtype=np.float32)
        done = 0
        for stop in np.unique(targets[targets > 0]):
            world.run(int(stop) - done)
            done = int(stop)
            sel = np.flatnonzero(targets == stop)
            bad = diverged_lanes(world)[sel]
            x = world.centre()[0, sel]
            angle = world.track_angle[sel]
            reward[sel] = np.where(bad, DIVERGED_REWARD, x - state.x[sel])
            with np.errstate(invalid="ignore"):
                state.angular_velocity[sel] = np.where(bad, 0.0, (angle - state.angle[sel]) / (stop * sf.DT))
            state.x[sel], state.angle[sel] = x, angle
            state.elapsed[sel] += int(stop)
            diverged[sel] = bad
            obs[sel] = _observe(world, state.elapsed, state.angular_velocity)[sel]
        if resetting.any():
            # new episodes start from their settled state; their action is ignored
            self._restart(np.flatnonzero(resetting), obs)
        terminated = diverged
        truncated = (state.elapsed >= sf.EPISODE_STEPS) & ~diverged & ~resetting
        ended = terminated | truncated
        infos = {"diverged": diverged, "_diverged": np.ones(n, dtype=bool)}
        if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP:
            if ended.any():
                infos["final_obs"] = obs.copy()
                infos["_final_obs"] = ended.copy()
                self._restart(np.flatnonzero(ended), obs)
        else:
            self._autoreset = ended
        return obs, reward, terminated, truncated, infos

    def render(self):
        if self.render_mode != "rgb_array" or self.world is None:
            return None
        return tuple(draw_starfish(self.world, i) for i in range(self.num_envs))
