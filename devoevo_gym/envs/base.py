"""What every robot's environments share: morphology and seeding bookkeeping,
input checks, divergence, the human viewer, and the episode logic of both
kinds of env, written once for a batch of lanes (a single env is the one-lane case).

Gait envs (one ``step`` = one whole open-loop episode per lane) subclass
:class:`GaitEnv` and :class:`GaitVectorEnv` and provide ``_run_episodes``
(and, for the single env's frames, ``_draw`` and ``_rest_world``).

Closed-loop envs (one ``step`` = ``frame_skip`` physics steps under held
commands) subclass :class:`ClosedLoopEnv` and :class:`ClosedLoopVectorEnv`
and provide the robot's timing (``dt``, ``settle_steps``, ``episode_steps``,
``distance_unit``) and four hooks: ``_settled_world``, ``_apply_commands``,
``_observe`` and ``_draw``.  Their ``info`` (``distance``, ``revolutions``,
``diverged``) comes from one function, :meth:`_ClosedLoopRobot._info`, for
single and vector envs alike.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from devoevo_gym.morphology import Morphology
from devoevo_gym.physics import Solver, World

DIVERGED_REWARD = 0.0               # reward of an episode whose simulation blew up
MAX_COORDINATE = 1e6                # |position| beyond this (m) counts as diverged
MORPHOLOGY_SPACE = spaces.Box(0.0, np.inf, (4,), np.float32)


def diverged_lanes(world: World) -> np.ndarray:
    """(n_bodies,) True where the simulation is no longer finite or bounded."""
    n = world.n_bodies
    with np.errstate(invalid="ignore"):
        bounded = (np.abs(world.pos[..., :n]) < MAX_COORDINATE).all(axis=(0, 1))
    return ~(world.finite() & bounded)


def check_action_array(action, shape, what):
    """``action`` as float64 of ``shape``, or a ValueError naming ``what``."""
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


def new_key(rng: np.random.Generator) -> np.uint64:
    """A motor-noise stream key drawn from an env's RNG."""
    return rng.integers(np.iinfo(np.uint64).max, dtype=np.uint64, endpoint=True)


class HumanViewer:
    """A matplotlib window showing frames (render_mode="human")."""

    def __init__(self, fps: float):
        self.fps = fps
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
        plt.pause(1.0 / self.fps)

    def close(self):
        if self.figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self.figure)
            self.figure = None


class RobotEnv(gym.Env):
    """Morphology bookkeeping and the human viewer, shared by the single envs."""

    #: the robot's reading of a solver spec ("converged" may mean its own setting)
    resolve_solver = staticmethod(Solver.parse)

    def _init_common(self, morphology, motor_noise, render_mode, solver=None):
        self.solver = self.resolve_solver(solver)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; use one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.motor_noise = bool(motor_noise)
        self._pending = Morphology.coerce(morphology) if morphology is not None else Morphology()
        self.morphology = self._pending
        self._viewer = HumanViewer(self.metadata["render_fps"]) if render_mode == "human" else None

    def set_morphology(self, morphology) -> None:
        """Use ``morphology`` from the next reset on."""
        self._pending = Morphology.coerce(morphology)

    def _start_episode(self, seed):
        super().reset(seed=seed)
        self.morphology = self._pending

    def close(self):
        if self._viewer is not None:
            self._viewer.close()


class RobotVectorEnv(VectorEnv):
    """Seeding and morphology bookkeeping shared by the vector envs."""

    resolve_solver = staticmethod(Solver.parse)     # as RobotEnv's

    def __init__(self, num_envs: int, morphology=None, motor_noise: bool = True, solver=None):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.solver = self.resolve_solver(solver)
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


# ---------------------------------------------------------------------------
# Gaits: one step = one whole open-loop episode per lane
# ---------------------------------------------------------------------------

GAIT_INFO = ("distance", "revolutions", "rolled", "finite", "diverged")


def gait_info(result: dict) -> dict:
    """The ``info`` arrays of gait episodes from their result arrays (``_run_episodes``)."""
    info = {k: result[k] for k in GAIT_INFO[:-1]}
    info["diverged"] = ~result["finite"]
    return info


class _GaitRobot(ABC):
    """The hook a robot gives its gait envs."""

    @abstractmethod
    def _run_episodes(self, morphologies, genotypes: np.ndarray, keys: np.ndarray, on_frame=None) -> dict:
        """Simulate one whole gait episode per lane.

        :param morphologies: one :class:`Morphology` per lane.
        :param genotypes: (n, genes) float64, finite; the robot checks their range.
        :param keys: (n,) uint64 motor-noise keys (a robot without motor noise ignores them).
        :param on_frame: None, or called with the World at every rendered frame (one lane).
        :returns: arrays (n,): ``fitness`` and those of :data:`GAIT_INFO` but ``diverged``.
        """


class GaitEnv(_GaitRobot, RobotEnv):
    """One gait episode per ``step`` (the single gait envs): ``reset`` draws the
    episode's motor-noise key, ``step(genotype)`` runs the whole episode and ends it."""

    def _init_gait(self, morphology, motor_noise, render_mode, action_space, solver=None):
        self._init_common(morphology, motor_noise, render_mode, solver)
        self.observation_space = MORPHOLOGY_SPACE
        self.action_space = action_space
        self._key = None
        self.episode_frames = []

    @abstractmethod
    def _draw(self, world: World) -> np.ndarray:
        """An RGB frame of the World's only lane."""

    @abstractmethod
    def _rest_world(self) -> World:
        """A World of the robot at its morphology, at rest (rendered before any episode)."""

    def reset(self, *, seed=None, options=None):
        self._start_episode(seed)
        self._key = new_key(self.np_random)
        self.episode_frames = []
        return self.morphology.as_array(), {}

    def step(self, action):
        if self._key is None:
            raise RuntimeError("call reset() before step()")
        genotype = check_action_array(action, self.action_space.shape, type(self).__name__)
        on_frame = None
        if self.render_mode is not None:
            self.episode_frames = []

            def on_frame(world):
                frame = self._draw(world)
                self.episode_frames.append(frame)
                if self._viewer is not None:
                    self._viewer.show(frame)

        result = self._run_episodes([self.morphology], genotype[None], np.array([self._key]), on_frame)
        self._key = None    # one step per episode
        info = {k: v[0].item() for k, v in gait_info(result).items()}
        return self.morphology.as_array(), float(result["fitness"][0]), True, False, info

    def render(self):
        """The episode's last frame; before any, the robot at rest."""
        if self.render_mode == "rgb_array":
            if self.episode_frames:
                return self.episode_frames[-1]
            return self._draw(self._rest_world())
        return None


class GaitVectorEnv(_GaitRobot, RobotVectorEnv):
    """N gait episodes per ``step``, simulated in one batched kernel call.

    Every step is a whole episode, so every sub-env terminates at every step
    and is reset in the same step (``AutoresetMode.SAME_STEP``): call
    ``reset(seed=...)`` once, then ``step(genotypes)`` once per generation.
    ``infos`` holds the arrays of :data:`GAIT_INFO` (with Gymnasium's ``_key``
    masks) and ``final_obs``, the morphology each genotype was evaluated on.
    Sub-env i of ``reset(seed=s)`` reproduces a single env reset with seed s+i.
    """

    def _init_gait(self, num_envs, morphology, motor_noise, render_mode, action_space, solver=None):
        if render_mode is not None:
            raise ValueError(f"{type(self).__name__} does not render; use the single env or "
                             "devoevo_gym.rendering.record_gait for videos")
        RobotVectorEnv.__init__(self, num_envs, morphology, motor_noise, solver)
        self.render_mode = None
        self.single_observation_space = MORPHOLOGY_SPACE
        self.single_action_space = action_space
        self.observation_space = batch_space(MORPHOLOGY_SPACE, self.num_envs)
        self.action_space = batch_space(action_space, self.num_envs)
        self._keys = None

    def reset(self, *, seed=None, options=None):
        self._seed(seed)
        self._start_episodes()
        return self._observations(), {}

    def _start_episodes(self):
        self.morphologies = list(self._pending)
        self._keys = np.array([new_key(r) for r in self._rngs], dtype=np.uint64)

    def step(self, actions):
        if self._keys is None:
            raise RuntimeError("call reset() before step()")
        genotypes = check_action_array(actions, self.action_space.shape, type(self).__name__)
        result = self._run_episodes(self.morphologies, genotypes, self._keys)
        n = self.num_envs
        infos = gait_info(result)
        infos["final_obs"] = self._observations()
        for k in list(infos):
            infos["_" + k] = np.ones(n, dtype=bool)
        self._start_episodes()
        return (self._observations(), result["fitness"].astype(np.float64),
                np.ones(n, dtype=bool), np.zeros(n, dtype=bool), infos)


# ---------------------------------------------------------------------------
# Closed loop: one step = frame_skip physics steps under held commands
# ---------------------------------------------------------------------------

class ClosedLoopState:
    """Per-lane episode bookkeeping of the closed-loop envs."""

    FIELDS = ("elapsed", "x", "angle", "angular_velocity", "x0", "angle0")

    def __init__(self, world: World, steps: int):
        n = world.n_bodies
        self.elapsed = np.full(n, steps, dtype=np.int64)   # physics steps since the drop
        self.x = world.centre()[0, :n].copy()              # the centre's x at the last measure
        self.angle = world.track_angle[:n].copy()          # the body angle at the last measure
        self.angular_velocity = np.zeros(n)
        self.x0, self.angle0 = self.x.copy(), self.angle.copy()    # ... at the start of the episode

    def restart(self, lanes: np.ndarray, fresh: "ClosedLoopState") -> None:
        """Lanes ``lanes`` start the episodes of ``fresh`` (one of its lanes each, in order)."""
        for name in self.FIELDS:
            getattr(self, name)[lanes] = getattr(fresh, name)


class _ClosedLoopRobot(ABC):
    """The hooks and timing a robot gives its closed-loop envs (documented in the module),
    and the episode logic of every lane, shared by the single and the vector env."""

    dt: float
    settle_steps: int
    episode_steps: int          # physics steps from the drop to the end of the episode
    distance_unit: float = 1.0  # rewards and distances are in metres / this

    @abstractmethod
    def _settled_world(self, morphologies, rngs) -> World:
        """A World of the robots dropped and settled, one per morphology (rngs: the lanes' RNGs)."""

    @abstractmethod
    def _apply_commands(self, world: World, commands: np.ndarray) -> None:
        """Hold the actions (n, action size) as the robots' motor channels."""

    @abstractmethod
    def _observe(self, world: World, state: ClosedLoopState) -> np.ndarray:
        """(n_bodies, obs size) float32 observations."""

    @abstractmethod
    def _draw(self, world: World, lane: int) -> np.ndarray:
        """An RGB frame of one lane."""

    def _init_robot(self, frame_skip, action_space, obs_size):
        if isinstance(frame_skip, bool) or not isinstance(frame_skip, (int, np.integer)) or frame_skip < 1:
            raise ValueError(f"frame_skip must be an integer >= 1, got {frame_skip!r}")
        self.frame_skip = int(frame_skip)
        self._obs_size = obs_size
        self.world = None
        return spaces.Box(-np.inf, np.inf, (obs_size,), np.float32), action_space

    def _start_world(self, morphologies, rngs):
        self.world = self._settled_world(morphologies, rngs)
        self.state = ClosedLoopState(self.world, self.settle_steps)
        return self._observe(self.world, self.state)

    def _advance(self, commands: np.ndarray, resetting: np.ndarray):
        """Hold ``commands`` (n, action size) and advance every lane but those ``resetting``.

        Lanes advance min(frame_skip, remaining) steps; they differ only for a
        lane's shorter last step.  Each lane is measured when it reaches its
        count; a lane that ended keeps running, unobserved, until it is reset.

        :returns: observations, rewards, terminated (diverged) and truncated, (n,) arrays;
            the rows of the ``resetting`` lanes are zeros and False.
        """
        world, state = self.world, self.state
        self._apply_commands(world, commands)
        n = resetting.size
        targets = np.where(resetting, 0, np.minimum(self.frame_skip, self.episode_steps - state.elapsed))
        reward = np.zeros(n)
        diverged = np.zeros(n, dtype=bool)
        obs = np.zeros((n, self._obs_size), dtype=np.float32)
        done = 0
        for stop in np.unique(targets[targets > 0]):
            world.run(int(stop) - done)
            done = int(stop)
            sel = np.flatnonzero(targets == stop)
            bad = diverged_lanes(world)[sel]
            x = world.centre()[0, sel]
            angle = world.track_angle[sel]
            reward[sel] = np.where(bad, DIVERGED_REWARD, (x - state.x[sel]) / self.distance_unit)
            with np.errstate(invalid="ignore"):
                state.angular_velocity[sel] = np.where(bad, 0.0, (angle - state.angle[sel]) / (stop * self.dt))
            state.x[sel], state.angle[sel] = x, angle
            state.elapsed[sel] += int(stop)
            diverged[sel] = bad
            obs[sel] = self._observe(world, state)[sel]
        truncated = (state.elapsed >= self.episode_steps) & ~diverged & ~resetting
        return obs, reward, diverged, truncated

    def _info(self, diverged: np.ndarray) -> dict:
        """The ``info`` arrays of every lane: ``distance`` (metres / distance_unit) and
        ``revolutions`` since the start of its episode (0 where it diverged), ``diverged``."""
        state = self.state
        with np.errstate(invalid="ignore"):
            distance = np.where(diverged, 0.0, (state.x - state.x0) / self.distance_unit)
            revolutions = np.where(diverged, 0.0, (state.angle - state.angle0) / (2 * math.pi))
        return {"distance": distance, "revolutions": revolutions, "diverged": diverged.copy()}


class ClosedLoopEnv(_ClosedLoopRobot, RobotEnv):
    """One robot driven step by step: ``reset`` drops and settles it, each
    ``step`` holds the commands for ``frame_skip`` physics steps; the reward is
    the centre's x progress during the step.  The one-lane case of
    :class:`ClosedLoopVectorEnv`'s logic, bit for bit."""

    _NO_RESET = np.zeros(1, dtype=bool)

    def _init_closed_loop(self, morphology, frame_skip, motor_noise, render_mode, action_space, obs_size,
                          solver=None):
        self.observation_space, self.action_space = self._init_robot(frame_skip, action_space, obs_size)
        self.metadata = dict(self.metadata, render_fps=max(1, round(1 / (self.frame_skip * self.dt))))
        self._init_common(morphology, motor_noise, render_mode, solver)

    def reset(self, *, seed=None, options=None):
        self._start_episode(seed)
        obs = self._start_world([self.morphology], [self.np_random])
        if self.render_mode == "human":
            self.render()
        return obs[0], {}

    def step(self, action):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        if self.state.elapsed[0] >= self.episode_steps:
            raise RuntimeError("the episode is over: call reset()")
        command = check_action_array(action, self.action_space.shape, type(self).__name__)
        obs, reward, terminated, truncated = self._advance(command[None], self._NO_RESET)
        info = {k: v[0].item() for k, v in self._info(terminated).items()}
        if self.render_mode == "human":
            self.render()
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def render(self):
        """The current frame; before the first reset, the robot settled at its starting morphology."""
        if self.render_mode is None:
            return None
        world = self.world if self.world is not None else self._settled_world([self.morphology],
                                                                              [np.random.default_rng(0)])
        frame = self._draw(world, 0)
        if self.render_mode == "human":
            self._viewer.show(frame)
            return None
        return frame


class ClosedLoopVectorEnv(_ClosedLoopRobot, RobotVectorEnv):
    """N closed-loop robots in one World: one kernel call per ``step``.

    Sub-env i of ``reset(seed=s)`` reproduces a single env reset with seed
    s+i, bit for bit, ``info`` included.  A sub-env that ends is reset
    (settled in a separate batch, then copied into its lane) according to
    ``autoreset_mode``: ``NEXT_STEP`` (Gymnasium's default; the next step
    resets it and ignores its action) or ``SAME_STEP`` (reset at once; the
    last observation is in ``infos["final_obs"]``, as Stable-Baselines3
    expects, and ``infos`` holds the ended episode's last ``info``).
    """

    def _init_closed_loop(self, num_envs, morphology, frame_skip, motor_noise, render_mode, autoreset_mode,
                          action_space, obs_size, solver=None):
        single_observation_space, action_space = self._init_robot(frame_skip, action_space, obs_size)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; use 'rgb_array'")
        autoreset_mode = AutoresetMode(autoreset_mode)
        if autoreset_mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode must be NEXT_STEP or SAME_STEP")
        RobotVectorEnv.__init__(self, num_envs, morphology, motor_noise, solver)
        self.metadata = dict(self.metadata, autoreset_mode=autoreset_mode)
        self.render_mode = render_mode
        self.single_observation_space = single_observation_space
        self.single_action_space = action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(action_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        self._seed(seed)
        self.morphologies = list(self._pending)
        obs = self._start_world(self.morphologies, self._rngs)
        self._autoreset[:] = False
        return obs, {}

    def _restart(self, lanes, obs) -> None:
        """Start new episodes in ``lanes`` (settled in a batch of their own); fill their obs rows."""
        for i in lanes:
            self.morphologies[i] = self._pending[i]
        fresh = self._settled_world([self.morphologies[i] for i in lanes], [self._rngs[i] for i in lanes])
        self.world.copy_lanes(fresh, np.arange(lanes.size), lanes)
        st = ClosedLoopState(fresh, self.settle_steps)
        self.state.restart(lanes, st)
        obs[lanes] = self._observe(fresh, st)

    def step(self, actions):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        commands = check_action_array(actions, self.action_space.shape, type(self).__name__)
        resetting = self._autoreset.copy()          # NEXT_STEP: lanes that ended last step
        obs, reward, terminated, truncated = self._advance(commands, resetting)
        if resetting.any():
            # new episodes start from their settled state; their action is ignored
            self._restart(np.flatnonzero(resetting), obs)
        infos = self._info(terminated)
        for k in list(infos):
            infos["_" + k] = np.ones(self.num_envs, dtype=bool)
        ended = terminated | truncated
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
        return tuple(self._draw(self.world, i) for i in range(self.num_envs))
