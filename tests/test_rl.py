"""Stable-Baselines3: the VecEnv adapter, the development curriculum, a PPO smoke run."""

import json

import numpy as np
import pytest

sb3 = pytest.importorskip("stable_baselines3")

from agents.rl.sb3 import (DevelopmentCurriculum, SB3VecEnv, evaluate, make_dummy_vec_env,  # noqa: E402
                           make_sb3_vec_env, train)
from devoevo_gym import Morphology  # noqa: E402


def test_adapter_matches_sb3_dummy_vec_env(rng):
    ours = make_sb3_vec_env(num_envs=3, seed=11, frame_skip=400)        # 26-step episodes
    dummy = make_dummy_vec_env(num_envs=3, seed=11, frame_skip=400)
    assert np.array_equal(ours.reset(), dummy.reset())
    ended = 0
    for _ in range(30):                                                # crosses an episode end
        actions = rng.uniform(-1, 1, (3, 12)).astype(np.float32)
        o1, r1, d1, i1 = ours.step(actions)
        o2, r2, d2, i2 = dummy.step(actions)
        ended += int(d1.sum())
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2.astype(np.float32)) and np.array_equal(d1, d2)
        for a, b in zip(i1, i2):
            if "terminal_observation" in b:
                assert np.array_equal(a["terminal_observation"], b["terminal_observation"])
                assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
    assert ended == 3                       # every sub-env ended (and was reset) once


def test_adapter_needs_same_step_autoreset():
    import gymnasium as gym

    with pytest.raises(ValueError, match="SAME_STEP"):
        SB3VecEnv(gym.make_vec("DevoEvo/Starfish-v0", num_envs=2))


def test_curriculum_advances_with_timesteps():
    from stable_baselines3 import PPO

    env = make_sb3_vec_env(num_envs=2, seed=0, frame_skip=50)
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu")
    curriculum = DevelopmentCurriculum("size:0.5@3", steps_per_generation=64)
    model.learn(total_timesteps=192, callback=curriculum)
    assert [g for _, g in curriculum.history] == [1, 2, 3, 4]
    # every sub-env got the generation-4 (adult) morphology, effective from its next reset
    assert env.env.unwrapped._pending == [Morphology()] * 2
    assert [t for t, _ in curriculum.history] == [0, 64, 128, 192]


def test_ppo_smoke_trains_saves_reloads_and_evaluates(tmp_path, monkeypatch):
    out = train(tmp_path / "ppo", algo="ppo", timesteps=2048, num_envs=4, schedule="muscle:0.5@4",
                frame_skip=50, seed=1)
    assert (out / "policy.npz").exists() and any((out / "tb").rglob("events.out.tfevents*"))
    assert sorted(p.name for p in out.iterdir()) == ["_config.json", "_curriculum.json", "policy.npz", "tb"]
    with np.load(out / "policy.npz", allow_pickle=False) as data:     # no pickle inside
        assert any(k.startswith("policy/") for k in data.files)
        mean, var = data["obs_rms/mean"], data["obs_rms/var"]
    history = json.loads((out / "_curriculum.json").read_text())
    assert history[0][1] == 1 and history[-1][1] >= 4
    # the policy comes back with SB3's own VecNormalize, frozen, holding the training's statistics
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.rl.sb3 import load_policy

    model, normalizer, config = load_policy(out)
    assert isinstance(normalizer, VecNormalize) and not normalizer.training and not normalizer.norm_reward
    obs = normalizer.venv.reset()
    assert np.array_equal(normalizer.normalize_obs(obs),
                          np.clip((obs - mean) / np.sqrt(var + 1e-8), -10, 10).astype(np.float32))
    assert not np.array_equal(normalizer.normalize_obs(obs), obs)
    normalizer.close()
    # evaluate closes the vector env it builds to load the policy
    closed = []
    real_close = SB3VecEnv.close
    monkeypatch.setattr(SB3VecEnv, "close", lambda self: closed.append(self) or real_close(self))
    result = evaluate(out, episodes=1, video=tmp_path / "eval.gif")
    assert len(closed) == 1
    assert np.isfinite(result["distance"]) and result["episodes"] == 1
    assert (tmp_path / "eval.gif").stat().st_size > 10_000
    again = evaluate(out, episodes=1)
    assert again["distance"] == result["distance"]                   # deterministic policy, same seed


@pytest.mark.parametrize("argv, message", [
    (["rl", "train", "--timesteps", "abc", "--out", "x"], "timesteps"),
    (["rl", "train", "--algo", "dqn", "--out", "x"], "unknown algorithm"),
    (["rl", "train", "--schedule", "mass", "--out", "x"], "start value"),
    (["rl", "eval", "no/such/run"], "no trained policy"),
    (["rl", "train", "--env", "DevoEvo/StarfishGait-v0", "--out", "x"], "is a gait env"),
    (["rl", "train", "--env", "DevoEvo/VoxelGait-v1", "--out", "x"], "such as DevoEvo/Starfish-v0 or DevoEvo/Voxel-v0"),
    (["rl", "train", "--env", "Nope-v0", "--out", "x"], "Nope"),
])
def test_bad_rl_arguments(tmp_path, monkeypatch, capsys, argv, message):
    from agents.cli import main

    monkeypatch.chdir(tmp_path)
    try:
        code = main(argv)
    except SystemExit as exit_:          # argparse's own errors
        code = exit_.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "x").exists()


def test_sac_smoke(tmp_path):
    out = train(tmp_path / "sac", algo="sac", timesteps=300, num_envs=2, frame_skip=200, seed=0)
    result = evaluate(out, episodes=1)
    assert np.isfinite(result["distance"])


def test_ppo_on_the_voxel_robot_with_a_mass_curriculum(tmp_path):
    out = train(tmp_path / "voxel", algo="ppo", env_id="DevoEvo/Voxel-v0", timesteps=1024, num_envs=4,
                schedule="mass:0.25@4", frame_skip=250, seed=0)
    history = json.loads((out / "_curriculum.json").read_text())
    assert history[0][1] == 1 and history[-1][1] >= 4
    result = evaluate(out, episodes=1, morphology={"mass": 0.25}, video=tmp_path / "voxel.gif")
    assert np.isfinite(result["distance"]) and (tmp_path / "voxel.gif").stat().st_size > 10_000
