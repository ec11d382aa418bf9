"""Stable-Baselines3 on our batched envs, with development as a curriculum.

* :class:`SB3VecEnv` exposes one of our Gymnasium vector envs (all robots in
  one kernel call) as an SB3 ``VecEnv``; SB3 does not accept Gymnasium vector
  envs.  It needs same-step autoreset, which ``make_sb3_vec_env`` asks for.
* :class:`DevelopmentCurriculum` advances a developmental schedule with
  training progress (timesteps), handing each new morphology to the envs.
* :func:`train` / :func:`evaluate`: what ``devoevo rl train`` / ``eval`` run.
  Policies are saved as ``policy.npz`` (weights and observation statistics,
  no pickle) next to ``_config.json``; TensorBoard logs go to ``tb/``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor, VecNormalize

import devoevo_gym  # noqa: F401  (registers the ids)
from agents.plugins import env_class, resolve_env_id
from agents.records import atomic_write, write_json_atomic
from devoevo_gym.development import parse_generational
from devoevo_gym.envs.base import GaitEnv, GaitVectorEnv

ALGORITHMS = ("ppo", "sac")


class SB3VecEnv(VecEnv):
    """A Gymnasium vector env with same-step autoreset, as an SB3 ``VecEnv``."""

    def __init__(self, env: gym.vector.VectorEnv):
        if env.metadata.get("autoreset_mode") != AutoresetMode.SAME_STEP:
            raise ValueError("SB3VecEnv needs a vector env with autoreset_mode=SAME_STEP "
                             "(SB3 resets an env in the step that ends it)")
        self.env = env
        self._actions = None
        self.render_mode = getattr(env, "render_mode", None)
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    def reset(self):
        seeds = self._seeds
        seed = seeds if any(s is not None for s in seeds) else None
        if seed is not None and any(s is None for s in seeds):
            raise ValueError("seed all sub-envs or none")
        obs, _ = self.env.reset(seed=seed)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions):
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        dones = terminated | truncated
        infos = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = info["final_obs"][i]
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, np.asarray(reward, dtype=np.float32), dones, infos

    def close(self):
        self.env.close()

    def _targets(self, indices):
        return list(self._get_indices(indices))

    def get_attr(self, attr_name, indices=None):
        value = getattr(self.env.unwrapped, attr_name)
        return [value for _ in self._targets(indices)]

    def set_attr(self, attr_name, value, indices=None):
        setattr(self.env.unwrapped, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        """Calls the vector env's method once for the given sub-envs (``indices=`` is passed on
        to ``set_morphology``)."""
        targets = self._targets(indices)
        method = getattr(self.env.unwrapped, method_name)
        if method_name == "set_morphology":
            method(*method_args, indices=targets, **method_kwargs)
            return [None] * len(targets)
        result = method(*method_args, **method_kwargs)
        return [result] * len(targets)

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._targets(indices)]

    def get_images(self):
        frames = self.env.render()
        return list(frames) if frames is not None else [None] * self.num_envs


def make_sb3_vec_env(env_id: str = "DevoEvo/Starfish-v0", num_envs: int = 8, seed: int | None = 0,
                     **env_kwargs) -> SB3VecEnv:
    """One of our batched vector envs, ready for SB3."""
    resolved = resolve_env_id(env_id)
    cls = env_class(resolved)
    if cls is not None and issubclass(cls, (GaitEnv, GaitVectorEnv)):
        raise ValueError(f"{env_id} is a gait env (one step is a whole open-loop episode, for evolution); "
                         f"reinforcement learning takes a closed-loop env such as DevoEvo/Starfish-v0 or "
                         f"DevoEvo/Voxel-v0")
    vec = gym.make_vec(resolved, num_envs=num_envs, autoreset_mode=AutoresetMode.SAME_STEP, **env_kwargs)
    sb3 = SB3VecEnv(vec)
    if seed is not None:
        sb3.seed(seed)
    return sb3


def make_dummy_vec_env(env_id: str = "DevoEvo/Starfish-v0", num_envs: int = 8, seed: int | None = 0,
                       **env_kwargs) -> DummyVecEnv:
    """SB3's own DummyVecEnv over single envs (the baseline of the throughput benchmark)."""
    env_id = resolve_env_id(env_id)
    vec = DummyVecEnv([lambda: gym.make(env_id, **env_kwargs) for _ in range(num_envs)])
    if seed is not None:
        vec.seed(seed)
    return vec


class DevelopmentCurriculum(BaseCallback):
    """Develop the morphology with training progress: generation = 1 + timesteps // steps_per_generation.

    Each new morphology takes effect at every sub-env's next reset (the end
    of its current episode).  The generation and the coefficients are logged
    under ``curriculum/``.
    """

    def __init__(self, schedule, steps_per_generation: int, verbose: int = 0):
        super().__init__(verbose)
        if int(steps_per_generation) < 1:
            raise ValueError(f"steps_per_generation must be >= 1, got {steps_per_generation}")
        self.schedule = parse_generational(schedule, "a curriculum")
        self.steps_per_generation = int(steps_per_generation)
        self.generation = 0
        self.history = []          # (timesteps, generation) at each change

    def _apply(self, generation):
        self.generation = generation
        morphology = self.schedule(generation)
        self.training_env.env_method("set_morphology", morphology)
        self.history.append((self.num_timesteps, generation))

    def _on_training_start(self):
        self._apply(1 + self.num_timesteps // self.steps_per_generation)

    def _on_step(self) -> bool:
        generation = 1 + self.num_timesteps // self.steps_per_generation
        if generation != self.generation:
            self._apply(generation)
        m = self.schedule(self.generation)
        self.logger.record("curriculum/generation", self.generation)
        for name in ("size", "stiffness", "mass", "gravity"):
            self.logger.record(f"curriculum/{name}", getattr(m, name))
        return True


def _algorithm(name: str):
    from stable_baselines3 import PPO, SAC

    try:
        return {"ppo": PPO, "sac": SAC}[name]
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r}; use one of {ALGORITHMS}") from None


def save_policy(model, normalizer: VecNormalize, path: Path) -> None:
    """Policy weights and observation statistics as .npz: loading it runs no code."""
    arrays = {f"policy/{k}": v.detach().cpu().numpy() for k, v in model.policy.state_dict().items()}
    arrays["obs_rms/mean"] = normalizer.obs_rms.mean
    arrays["obs_rms/var"] = normalizer.obs_rms.var
    arrays["obs_rms/count"] = np.array(normalizer.obs_rms.count)
    with atomic_write(path, "wb") as f:
        np.savez(f, **arrays)


def load_policy(run_dir: Path, env: VecEnv | None = None, seed: int = 0):
    """Rebuild the model of a run folder from its config and ``policy.npz``.

    :param env: the SB3 vector env to attach (default: one sub-env of the run's env, seeded ``seed``).
    :returns: ``(model, normalizer, config)``; ``normalizer`` is a ``VecNormalize`` over
        ``env`` holding the training's observation statistics, frozen (``training=False``,
        no reward normalisation): ``normalizer.normalize_obs(obs)`` is what the policy saw
        in training.  Close it (it closes ``env``) when done.
    """
    import torch

    run_dir = Path(run_dir)
    config = json.loads((run_dir / "_config.json").read_text())
    if env is None:
        env = make_sb3_vec_env(config["env_id"], 1, seed, frame_skip=config["frame_skip"])
    normalizer = VecNormalize(env, training=False, norm_obs=True, norm_reward=False)
    try:
        model = _algorithm(config["algo"])("MlpPolicy", normalizer, seed=config["seed"], device="cpu")
        with np.load(run_dir / "policy.npz", allow_pickle=False) as data:
            state = {k[len("policy/"):]: torch.as_tensor(data[k]) for k in data.files if k.startswith("policy/")}
            normalizer.obs_rms.mean = data["obs_rms/mean"]
            normalizer.obs_rms.var = data["obs_rms/var"]
            normalizer.obs_rms.count = float(data["obs_rms/count"])
        model.policy.load_state_dict(state)
    except BaseException:
        normalizer.close()
        raise
    return model, normalizer, config


def train(out, algo: str = "ppo", env_id: str = "DevoEvo/Starfish-v0", timesteps: int = 100_000,
          num_envs: int = 8, schedule: str = "adult", steps_per_generation: int | None = None,
          seed: int = 0, frame_skip: int = 10, verbose: int = 0) -> Path:
    """Train a policy; writes ``_config.json``, ``policy.npz`` and TensorBoard logs to ``out``."""
    algorithm = _algorithm(algo)
    schedule = parse_generational(schedule, "an RL curriculum")
    timesteps = int(timesteps)
    if timesteps < 1:
        raise ValueError(f"timesteps must be >= 1, got {timesteps}")
    if steps_per_generation is None:
        # by default development ends halfway through training
        steps_per_generation = max(1, math.ceil(timesteps / (2 * max(schedule.length, 1))))
    env = make_sb3_vec_env(env_id, num_envs, seed, frame_skip=frame_skip)      # bad env ids fail here
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    config = dict(algo=algo, env_id=env_id, timesteps=timesteps, num_envs=num_envs, schedule=schedule.spec,
                  steps_per_generation=int(steps_per_generation), seed=seed, frame_skip=frame_skip,
                  devoevo_gym_version=devoevo_gym.__version__)
    write_json_atomic(out / "_config.json", config)
    env = VecNormalize(VecMonitor(env), norm_obs=True, norm_reward=False)
    if algo == "ppo":
        kwargs = {"n_steps": max(16, 1024 // num_envs)}
    else:  # SAC: a replay buffer of 1e6 x 436 floats would take gigabytes
        kwargs = {"buffer_size": 100_000}
    model = algorithm("MlpPolicy", env, seed=seed, device="cpu", verbose=verbose,
                      tensorboard_log=str(out / "tb"), **kwargs)
    callback = DevelopmentCurriculum(schedule, steps_per_generation)
    model.learn(total_timesteps=timesteps, callback=callback, tb_log_name=algo)
    save_policy(model, env, out / "policy.npz")
    write_json_atomic(out / "_curriculum.json", callback.history)
    env.close()
    return out


def evaluate(run_dir, episodes: int = 1, seed: int = 1000, video=None, morphology=None) -> dict:
    """Roll out the saved policy (deterministic) on single envs; optionally film the first episode."""
    from devoevo_gym.rendering import save_video

    run_dir = Path(run_dir)
    config = json.loads((run_dir / "_config.json").read_text())
    env = gym.make(resolve_env_id(config["env_id"]), frame_skip=config["frame_skip"],
                   render_mode="rgb_array" if video else None)
    normalizer = None
    try:
        if morphology is not None:
            env.unwrapped.set_morphology(morphology)
        model, normalizer, _ = load_policy(run_dir, seed=seed)
        distances, revolutions, frames = [], [], []
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed + episode)
            total, done = 0.0, False
            while not done:
                action, _ = model.predict(normalizer.normalize_obs(obs), deterministic=True)
                obs, reward, terminated, truncated, info = env.step(action)
                total += reward
                done = terminated or truncated
                if video and episode == 0:
                    frames.append(env.render())
            distances.append(total)
            revolutions.append(info["revolutions"])
    finally:
        env.close()
        if normalizer is not None:
            normalizer.close()
    if video:
        save_video(frames, video, fps=env.metadata["render_fps"])
    rev = np.array(revolutions)
    return {"distance": float(np.mean(distances)), "distances": distances,
            "revolutions": rev.tolist(), "rolled": int((np.abs(rev) >= 2).sum()), "episodes": episodes}
