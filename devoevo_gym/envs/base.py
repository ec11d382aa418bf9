"""What every robot's environments share: morphology and seeding bookkeeping,
input checks, divergence, the human viewer, and the closed-loop episode logic.

A robot's closed-loop envs subclass :class:`ClosedLoopEnv` and
:class:`ClosedLoopVectorEnv` and provide its timing (``dt``,
``settle_steps``, ``episode_steps``, ``distance_unit``) and four hooks:
``_settled_world``, ``_apply_commands``, ``_observe`` and ``_draw``.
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

    def _init_common(self, morphology, motor_noise, render_mode, solver=None):
        self.solver = Solver.parse(solver)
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

    def _gait_result(self, result):
        """The step tuple of a one-step gait episode from a run's result arrays (one lane)."""
        info = {k: (bool(v[0]) if v.dtype == bool else float(v[0])) for k, v in result.items() if k != "fitness"}
        info["diverged"] = not info["finite"]
        return self.morphology.as_array(), float(result["fitness"][0]), True, False, info

    def close(self):
        if self._viewer is not None:
            self._viewer.close()


class RobotVectorEnv(VectorEnv):
    """Seeding and morphology bookkeeping shared by the vector envs."""

    def __init__(self, num_envs: int, morphology=None, motor_noise: bool = True, solver=None):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.solver = Solver.parse(solver)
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
# Closed loop
# ---------------------------------------------------------------------------

class ClosedLoopState:
    """Per-lane episode bookkeeping of the closed-loop envs."""

    def __init__(self, world: World, steps: int):
        n = world.n_bodies
        self.elapsed = np.full(n, steps, dtype=np.int64)   # physics steps since the drop
        self.x = world.centre()[0, :n].copy()
        self.angle = world.track_angle[:n].copy()
        self.angular_velocity = np.zeros(n)


class _ClosedLoopRobot(ABC):
    """The hooks and timing a robot gives its closed-loop envs (documented in the module)."""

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

    def _check_frame_skip(self, frame_skip):
        if isinstance(frame_skip, bool) or not isinstance(frame_skip, (int, np.integer)) or frame_skip < 1:
            raise ValueError(f"frame_skip must be an integer >= 1, got {frame_skip!r}")
        return int(frame_skip)


class ClosedLoopEnv(_ClosedLoopRobot, RobotEnv):
    """One robot driven step by step: ``reset`` drops and settles it, each
    ``step`` holds the commands for ``frame_skip`` physics steps; the reward is
    the centre's x progress during the step."""

    def _init_closed_loop(self, morphology, frame_skip, motor_noise, render_mode, action_space, obs_size,
                          solver=None):
        self.frame_skip = self._check_frame_skip(frame_skip)
        self.metadata = dict(self.metadata, render_fps=max(1, round(1 / (self.frame_skip * self.dt))))
        self._init_common(morphology, motor_noise, render_mode, solver)
        self.observation_space = spaces.Box(-np.inf, np.inf, (obs_size,), np.float32)
        self.action_space = action_space
        self.world = None

    def reset(self, *, seed=None, options=None):
        self._start_episode(seed)
        self.world = self._settled_world([self.morphology], [self.np_random])
        self.state = ClosedLoopState(self.world, self.settle_steps)
        self._x0, self._angle0 = float(self.state.x[0]), float(self.state.angle[0])
        if self.render_mode == "human":
            self.render()
        return self._observe(self.world, self.state)[0], {}

    def step(self, action):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        if self.state.elapsed[0] >= self.episode_steps:
            raise RuntimeError("the episode is over: call reset()")
        command = check_action_array(action, self.action_space.shape, type(self).__name__)
        world, state = self.world, self.state
        self._apply_commands(world, command[None])
        n_steps = min(self.frame_skip, self.episode_steps - int(state.elapsed[0]))
        world.run(n_steps)
        state.elapsed += n_steps
        diverged = bool(diverged_lanes(world)[0])
        x = world.centre()[0, 0]
        angle = world.track_angle[0]
        reward = DIVERGED_REWARD if diverged else float(x - state.x[0]) / self.distance_unit
        state.angular_velocity[0] = 0.0 if diverged else (angle - state.angle[0]) / (n_steps * self.dt)
        state.x[0], state.angle[0] = x, angle
        truncated = bool(state.elapsed[0] >= self.episode_steps) and not diverged
        obs = self._observe(world, state)[0]
        info = {"distance": 0.0 if diverged else float(x - self._x0) / self.distance_unit,
                "revolutions": 0.0 if diverged else float((angle - self._angle0) / (2 * math.pi)),
                "diverged": diverged}
        if self.render_mode == "human":
            self.render()
        return obs, reward, diverged, truncated, info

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
    s+i, bit for bit.  A sub-env that ends is reset (settled in a separate
    batch, then copied into its lane) according to ``autoreset_mode``:
    ``NEXT_STEP`` (Gymnasium's default; the next step resets it and ignores
    its action) or ``SAME_STEP`` (reset at once; the last observation is in
    ``infos["final_obs"]``, as Stable-Baselines3 expects).
    """

    def _init_closed_loop(self, num_envs, morphology, frame_skip, motor_noise, render_mode, autoreset_mode,
                          action_space, obs_size, solver=None):
        self.frame_skip = self._check_frame_skip(frame_skip)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; use 'rgb_array'")
        autoreset_mode = AutoresetMode(autoreset_mode)
        if autoreset_mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode must be NEXT_STEP or SAME_STEP")
        RobotVectorEnv.__init__(self, num_envs, morphology, motor_noise, solver)
        self.metadata = dict(self.metadata, autoreset_mode=autoreset_mode)
        self.render_mode = render_mode
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (obs_size,), np.float32)
        self.single_action_space = action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(action_space, self.num_envs)
        self.world = None
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        self._seed(seed)
        self.morphologies = list(self._pending)
        self.world = self._settled_world(self.morphologies, self._rngs)
        self.state = ClosedLoopState(self.world, self.settle_steps)
        self._autoreset[:] = False
        return self._observe(self.world, self.state), {}

    def _restart(self, lanes, obs) -> None:
        """Start new episodes in ``lanes`` (settled in a batch of their own); fill their obs rows."""
        for i in lanes:
            self.morphologies[i] = self._pending[i]
        fresh = self._settled_world([self.morphologies[i] for i in lanes], [self._rngs[i] for i in lanes])
        self.world.copy_lanes(fresh, np.arange(lanes.size), lanes)
        st = ClosedLoopState(fresh, self.settle_steps)
        state = self.state
        state.elapsed[lanes], state.x[lanes], state.angle[lanes] = st.elapsed, st.x, st.angle
        state.angular_velocity[lanes] = 0.0
        obs[lanes] = self._observe(fresh, st)

    def step(self, actions):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        commands = check_action_array(actions, self.action_space.shape, type(self).__name__)
        n = self.num_envs
        world, state = self.world, self.state
        resetting = self._autoreset.copy()          # NEXT_STEP: lanes that ended last step
        self._apply_commands(world, commands)

        # Lanes advance min(frame_skip, remaining) steps; they differ only for
        # a lane's shorter last step.  Each lane is measured when it reaches
        # its count; a lane that ended keeps running, unobserved, until reset.
        targets = np.where(resetting, 0, np.minimum(self.frame_skip, self.episode_steps - state.elapsed))
        reward = np.zeros(n)
        diverged = np.zeros(n, dtype=bool)
        obs = np.zeros((n,) + self.single_observation_space.shape, dtype=np.float32)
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
        if resetting.any():
            # new episodes start from their settled state; their action is ignored
            self._restart(np.flatnonzero(resetting), obs)
        terminated = diverged
        truncated = (state.elapsed >= self.episode_steps) & ~diverged & ~resetting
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
        return tuple(self._draw(self.world, i) for i in range(self.num_envs))
