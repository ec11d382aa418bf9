"""The four environment classes, written once for every robot: open-loop gaits
(one ``step`` = one whole episode per lane; for evolution strategies) and
closed-loop control (one ``step`` = ``frame_skip`` physics steps under held
commands; for RL), each single and vector.

Each takes a :class:`~devoevo_gym.robots.base.Robot` in its ``__init__``: the
robot owns its timing, spaces, solver and simulation, the env owns episodes,
seeding, morphology bookkeeping, input checks and rendering.  The registered
ids (:mod:`devoevo_gym.envs.starfish`, :mod:`devoevo_gym.envs.voxel`) are thin
subclasses that build their robot from their kwargs.  The closed-loop episode
logic is written once for a batch of lanes; the single env is its one-lane case.
"""

from __future__ import annotations

import copy
import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from devoevo_gym.checks import check_count
from devoevo_gym.morphology import Morphology
from devoevo_gym.physics import World
from devoevo_gym.robots.base import DIVERGED_REWARD, Robot, diverged_lanes, new_key


def morphology_space() -> spaces.Box:
    """The gait envs' observation: the episode's morphology coefficients (a new space for each
    env, so that seeding one env's space does not change another's samples)."""
    return spaces.Box(0.0, np.inf, (4,), np.float32)


#: the same space, for code that imported it before 0.5; the envs build their own
MORPHOLOGY_SPACE = morphology_space()


def check_action_array(action, shape, what):
    """``action`` as float64 of ``shape``, or a ValueError naming ``what``."""
    a = np.asarray(action)
    if a.shape != shape:
        raise ValueError(f"{what}: expected an action of shape {shape}, got {a.shape}")
    if a.dtype.kind not in "biuf":
        raise ValueError(f"{what}: actions must be real numbers, got an array of dtype {a.dtype}")
    a = a.astype(np.float64)
    if not np.isfinite(a).all():
        raise ValueError(f"{what}: action contains NaN or inf")
    return a


def check_frame_skip(frame_skip) -> int:
    if isinstance(frame_skip, bool) or not isinstance(frame_skip, (int, np.integer)) or frame_skip < 1:
        raise ValueError(f"frame_skip must be an integer >= 1, got {frame_skip!r}")
    return int(frame_skip)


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


class _RobotView:
    """What every env tells of its robot's configuration."""

    robot: Robot

    @property
    def solver(self):
        """The physics solver the robot simulates with."""
        return self.robot.solver

    @property
    def motor_noise(self) -> bool:
        return self.robot.motor_noise


class _SingleRobotEnv(_RobotView, gym.Env):
    """Morphology bookkeeping and the human viewer of the single envs."""

    def __init__(self, robot: Robot, morphology=None, render_mode=None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; use one of {self.metadata['render_modes']}")
        self.robot = robot
        self.render_mode = render_mode
        self._pending = robot.check_morphology(morphology if morphology is not None else Morphology())
        self.morphology = self._pending
        self._viewer = HumanViewer(self.metadata["render_fps"]) if render_mode == "human" else None

    def set_morphology(self, morphology) -> None:
        """Use ``morphology`` from the next reset on."""
        self._pending = self.robot.check_morphology(morphology)

    def _start_episode(self, seed):
        super().reset(seed=seed)
        self.morphology = self._pending

    def close(self):
        if self._viewer is not None:
            self._viewer.close()


class _RobotVectorEnv(_RobotView, VectorEnv):
    """Seeding and morphology bookkeeping of the vector envs."""

    def __init__(self, robot: Robot, num_envs: int, morphology=None):
        self.robot = robot
        self.num_envs = check_count(num_envs, "num_envs")
        adult = robot.check_morphology(morphology if morphology is not None else Morphology())
        self._pending = [adult] * self.num_envs
        self.morphologies = list(self._pending)
        self._rngs = [seeding.np_random()[0] for _ in range(self.num_envs)]

    def set_morphology(self, morphology, indices=None) -> None:
        """Use ``morphology`` for the sub-envs ``indices`` (default all) from their next reset.

        ``indices``: integers, or a boolean mask of ``num_envs`` values.  ``morphology`` may also
        be one morphology per index: a sequence of them, or an (len(indices), 4) array (the
        observations' layout).
        """
        idx = self._indices(indices)
        if self._one_per_index(morphology):
            if len(morphology) != len(idx):
                raise ValueError(f"got {len(morphology)} morphologies for {len(idx)} sub-envs")
            values = [self.robot.check_morphology(m) for m in morphology]
        else:
            values = [self.robot.check_morphology(morphology)] * len(idx)
        for i, m in zip(idx, values):
            self._pending[i] = m

    def _indices(self, indices) -> list:
        if indices is None:
            return list(range(self.num_envs))
        idx = np.atleast_1d(np.asarray(indices))
        if idx.size == 0:
            return []
        if idx.dtype == bool:
            if idx.shape != (self.num_envs,):
                raise ValueError(f"a boolean mask of sub-envs needs {self.num_envs} values, got shape {idx.shape}")
            return np.flatnonzero(idx).tolist()
        if idx.ndim != 1 or idx.dtype.kind not in "iu":
            raise ValueError(f"sub-env indices must be integers or a boolean mask, got {indices!r}")
        for i in idx.tolist():
            if not 0 <= i < self.num_envs:
                raise ValueError(f"sub-env index {i} out of range [0, {self.num_envs})")
        return idx.tolist()

    @staticmethod
    def _one_per_index(morphology) -> bool:
        """Whether ``morphology`` holds one morphology per index rather than being one."""
        if isinstance(morphology, np.ndarray):
            return morphology.ndim == 2
        return (isinstance(morphology, (list, tuple)) and len(morphology) > 0
                and isinstance(morphology[0], (Morphology, dict, list, tuple, np.ndarray)))

    def _seed(self, seed):
        if seed is None:
            return
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        elif isinstance(seed, (list, tuple, range, np.ndarray)):
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"expected {self.num_envs} seeds, got {len(seeds)}")
        else:
            raise ValueError(f"seed must be an integer or one integer per sub-env, got {seed!r}")
        self._rngs = [seeding.np_random(s)[0] for s in seeds]

    def _observations(self):
        return np.stack([m.as_array() for m in self.morphologies])


# ---------------------------------------------------------------------------
# Gaits: one step = one whole open-loop episode per lane
# ---------------------------------------------------------------------------

class GaitEnv(_SingleRobotEnv):
    """One gait episode per ``step``: ``reset`` draws the episode's motor-noise key,
    ``step(genotype)`` runs the whole episode and ends it.

    :param robot: the robot and its configuration (solver, motor noise, episode options).
    :param morphology: the first episode's morphology (default adult).
    :param render_mode: None, ``"rgb_array"`` or ``"human"``.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}

    def __init__(self, robot: Robot, morphology=None, render_mode=None):
        self.metadata = dict(self.metadata, render_fps=robot.render_fps)
        super().__init__(robot, morphology, render_mode)
        self.observation_space = morphology_space()
        self.action_space = copy.deepcopy(robot.genotype_space)
        self._key = None
        self._last_frame = None
        #: True: ``episode_frames`` keeps every frame of the last episode (for videos; a 60 s
        #: starfish episode is ~1 GB of frames), False: only the last, for ``render()``
        self.keep_frames = False
        self.episode_frames = []

    def reset(self, *, seed=None, options=None):
        self._start_episode(seed)
        self._key = new_key(self.np_random)
        self._last_frame = None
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
                self._last_frame = self.robot.draw(world)
                if self.keep_frames:
                    self.episode_frames.append(self._last_frame)
                if self._viewer is not None:
                    self._viewer.show(self._last_frame)

        result = self.robot.run_gaits([self.morphology], genotype[None], np.array([self._key]), on_frame)
        self._key = None    # one step per episode
        info = {k: v[0].item() for k, v in result.info().items()}
        return self.morphology.as_array(), float(result.fitness[0]), True, False, info

    def render(self):
        """The episode's last frame; before any, the robot at rest."""
        if self.render_mode == "rgb_array":
            if self._last_frame is not None:
                return self._last_frame
            return self.robot.draw(self.robot.rest_world(self.morphology))
        return None


class GaitVectorEnv(_RobotVectorEnv):
    """N gait episodes per ``step``, simulated in one batched kernel call.

    Every step is a whole episode, so every sub-env terminates at every step
    and is reset in the same step (``AutoresetMode.SAME_STEP``): call
    ``reset(seed=...)`` once, then ``step(genotypes)`` once per generation.
    ``infos`` holds the robot's gait ``info`` arrays (with Gymnasium's ``_key``
    masks), ``final_obs``, the morphology each genotype was evaluated on, and
    ``final_info``, the same ``info`` arrays, as Gymnasium's same-step autoreset gives them.
    Sub-env i of ``reset(seed=s)`` reproduces a single env reset with seed s+i.
    """

    metadata = {"render_modes": [], "render_fps": 20, "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, robot: Robot, num_envs: int = 1, morphology=None, render_mode=None):
        if render_mode is not None:
            raise ValueError(f"{type(self).__name__} does not render; use the single env or "
                             "devoevo_gym.rendering.record_gait for videos")
        super().__init__(robot, num_envs, morphology)
        self.metadata = dict(self.metadata, render_fps=robot.render_fps)
        self.render_mode = None
        self.single_observation_space = morphology_space()
        self.single_action_space = copy.deepcopy(robot.genotype_space)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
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
        result = self.robot.run_gaits(self.morphologies, genotypes, self._keys)
        n = self.num_envs
        infos = result.info()
        for k in list(infos):
            infos["_" + k] = np.ones(n, dtype=bool)
        infos["final_info"] = dict(infos)
        infos["final_obs"] = self._observations()
        infos["_final_info"] = infos["_final_obs"] = np.ones(n, dtype=bool)
        self._start_episodes()
        return (self._observations(), result.fitness.astype(np.float64),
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


class _ClosedLoopLanes:
    """The closed-loop episode logic of every lane, shared by the single and the vector env."""

    robot: Robot

    def _init_lanes(self, frame_skip):
        self.frame_skip = check_frame_skip(frame_skip)
        self.world = None
        return spaces.Box(-np.inf, np.inf, (self.robot.observation_size,), np.float32)

    def _observe(self, world, state: ClosedLoopState) -> np.ndarray:
        return self.robot.observe(world, state.elapsed, state.angular_velocity)

    def _start_world(self, morphologies, rngs):
        self.world = self.robot.settled_world(morphologies, rngs)
        self.state = ClosedLoopState(self.world, self.robot.settle_steps)
        return self._observe(self.world, self.state)

    def _advance(self, commands: np.ndarray, resetting: np.ndarray):
        """Hold ``commands`` (n, action size) and advance every lane but those ``resetting``.

        Lanes advance min(frame_skip, remaining) steps; they differ only for a
        lane's shorter last step.  Each lane is measured when it reaches its
        count; a lane that ended keeps running, unobserved, until it is reset.

        :returns: observations, rewards, terminated (diverged) and truncated, (n,) arrays;
            the rows of the ``resetting`` lanes are zeros and False.
        """
        world, state, robot = self.world, self.state, self.robot
        robot.apply_commands(world, commands)
        n = resetting.size
        targets = np.where(resetting, 0, np.minimum(self.frame_skip, robot.episode_steps - state.elapsed))
        reward = np.zeros(n)
        diverged = np.zeros(n, dtype=bool)
        obs = np.zeros((n, robot.observation_size), dtype=np.float32)
        done = 0
        for stop in np.unique(targets[targets > 0]):
            world.run(int(stop) - done)
            done = int(stop)
            sel = np.flatnonzero(targets == stop)
            bad = diverged_lanes(world)[sel]
            x = world.centre()[0, sel]
            angle = world.track_angle[sel]
            reward[sel] = np.where(bad, DIVERGED_REWARD, (x - state.x[sel]) / robot.metres_per_unit)
            with np.errstate(invalid="ignore"):
                state.angular_velocity[sel] = np.where(bad, 0.0, (angle - state.angle[sel]) / (stop * robot.dt))
            state.x[sel], state.angle[sel] = x, angle
            state.elapsed[sel] += int(stop)
            diverged[sel] = bad
            obs[sel] = self._observe(world, state)[sel]
        truncated = (state.elapsed >= robot.episode_steps) & ~diverged & ~resetting
        return obs, reward, diverged, truncated

    def _info(self, diverged: np.ndarray) -> dict:
        """The ``info`` arrays of every lane (the robot's ``closed_loop_info_keys``): ``distance``
        and ``revolutions`` since the start of its episode (0 where it diverged), ``diverged``."""
        state = self.state
        with np.errstate(invalid="ignore"):
            distance = np.where(diverged, 0.0, (state.x - state.x0) / self.robot.metres_per_unit)
            revolutions = np.where(diverged, 0.0, (state.angle - state.angle0) / (2 * math.pi))
        return {"distance": distance, "revolutions": revolutions, "diverged": diverged.copy()}


class ClosedLoopEnv(_ClosedLoopLanes, _SingleRobotEnv):
    """One robot driven step by step: ``reset`` drops and settles it, each
    ``step`` holds the commands for ``frame_skip`` physics steps; the reward is
    the centre's x progress during the step (in the robot's distance unit).
    The one-lane case of :class:`ClosedLoopVectorEnv`'s logic, bit for bit.

    :param robot: the robot and its configuration.
    :param morphology: the starting morphology (default adult).
    :param frame_skip: physics steps per env step.
    :param render_mode: None, ``"rgb_array"`` or ``"human"``.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}
    _NO_RESET = np.zeros(1, dtype=bool)

    def __init__(self, robot: Robot, morphology=None, frame_skip: int = 10, render_mode=None):
        self.robot = robot                      # _init_lanes reads it
        self.observation_space = self._init_lanes(frame_skip)
        self.action_space = copy.deepcopy(robot.command_space)
        self._ended = False
        self.metadata = dict(self.metadata, render_fps=max(1, round(1 / (self.frame_skip * robot.dt))))
        _SingleRobotEnv.__init__(self, robot, morphology, render_mode)

    def reset(self, *, seed=None, options=None):
        self._start_episode(seed)
        obs = self._start_world([self.morphology], [self.np_random])
        self._ended = False
        if self.render_mode == "human":
            self.render()
        return obs[0], {}

    def step(self, action):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        if self._ended:
            raise RuntimeError("the episode is over: call reset()")
        command = check_action_array(action, self.action_space.shape, type(self).__name__)
        obs, reward, terminated, truncated = self._advance(command[None], self._NO_RESET)
        self._ended = bool(terminated[0] or truncated[0])
        info = {k: v[0].item() for k, v in self._info(terminated).items()}
        if self.render_mode == "human":
            self.render()
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def render(self):
        """The current frame; before the first reset, the robot settled at its starting morphology."""
        if self.render_mode is None:
            return None
        world = self.world if self.world is not None else self.robot.settled_world([self.morphology],
                                                                                   [np.random.default_rng(0)])
        frame = self.robot.draw_closed_loop(world, 0)
        if self.render_mode == "human":
            self._viewer.show(frame)
            return None
        return frame


class ClosedLoopVectorEnv(_ClosedLoopLanes, _RobotVectorEnv):
    """N closed-loop robots in one World: one kernel call per ``step``.

    Sub-env i of ``reset(seed=s)`` reproduces a single env reset with seed
    s+i, bit for bit, ``info`` included.  A sub-env that ends is reset
    (settled in a separate batch, then copied into its lane) according to
    ``autoreset_mode``: ``NEXT_STEP`` (Gymnasium's default; the next step
    resets it and ignores its action) or ``SAME_STEP`` (reset at once; the
    last observation is in ``infos["final_obs"]``, as Stable-Baselines3
    expects; ``infos`` holds the ended episode's last ``info``, and
    ``infos["final_info"]`` the same for the lanes that ended, as in Gymnasium).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, robot: Robot, num_envs: int = 1, morphology=None, frame_skip: int = 10,
                 render_mode=None, autoreset_mode=AutoresetMode.NEXT_STEP):
        self.robot = robot
        single_observation_space = self._init_lanes(frame_skip)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; use 'rgb_array'")
        autoreset_mode = AutoresetMode(autoreset_mode)
        if autoreset_mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode must be NEXT_STEP or SAME_STEP")
        _RobotVectorEnv.__init__(self, robot, num_envs, morphology)
        self.metadata = dict(self.metadata, autoreset_mode=autoreset_mode)
        self.render_mode = render_mode
        self.single_observation_space = single_observation_space
        self.single_action_space = copy.deepcopy(robot.command_space)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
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
        fresh = self.robot.settled_world([self.morphologies[i] for i in lanes], [self._rngs[i] for i in lanes])
        self.world.copy_lanes(fresh, np.arange(lanes.size), lanes)
        st = ClosedLoopState(fresh, self.robot.settle_steps)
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
                # Gymnasium's layout: the ended episodes' info, masked by the lanes that ended
                infos["final_info"] = {k: (ended.copy() if k.startswith("_") else v.copy())
                                       for k, v in infos.items() if k not in ("final_obs", "_final_obs")}
                infos["_final_info"] = ended.copy()
                self._restart(np.flatnonzero(ended), obs)
        else:
            self._autoreset = ended
        return obs, reward, terminated, truncated, infos

    def render(self):
        if self.render_mode != "rgb_array" or self.world is None:
            return None
        return tuple(self.robot.draw_closed_loop(self.world, i) for i in range(self.num_envs))
