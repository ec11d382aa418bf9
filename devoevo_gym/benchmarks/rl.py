"""Environment throughput under Stable-Baselines3 PPO: our batched VecEnv vs DummyVecEnv.

    python -m devoevo_gym.benchmarks.rl

Env steps per second while PPO collects rollouts and trains (``model.learn``),
with 8 and 32 envs, through :class:`agents.rl.sb3.SB3VecEnv` (one kernel call
per step for all envs) and through SB3's ``DummyVecEnv`` over single envs,
in the same run.  Also the raw stepping rate with random actions.  Needs the
``[rl]`` extra (Stable-Baselines3, imported when the benchmark runs).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

PROG = "python -m devoevo_gym.benchmarks.rl"


def raw_rate(env, steps: int) -> float:
    env.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, env.num_envs, 12)).astype(np.float32)
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    return steps * env.num_envs / (time.perf_counter() - start)


def ppo_rate(env, timesteps: int) -> float:
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", env, n_steps=max(16, 512 // env.num_envs), batch_size=256, n_epochs=2,
                seed=0, device="cpu")
    model.learn(total_timesteps=env.num_envs * model.n_steps)          # warm-up
    start = time.perf_counter()
    model.learn(total_timesteps=timesteps, reset_num_timesteps=False)
    return timesteps / (time.perf_counter() - start)


def main(argv=None):
    argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0]).parse_args(argv)
    try:
        from agents.rl.sb3 import make_dummy_vec_env, make_sb3_vec_env
    except ImportError as exc:
        raise SystemExit(f"the RL benchmark needs the [rl] extra (pip install torch==2.13.0 'devoevo-gym[rl]'): {exc}")
    print("Starfish-v0 (frame_skip 10) env steps per second")
    print(f"{'vec env':28s} {'envs':>5s} {'random actions':>15s} {'PPO learn':>10s}")
    for n in (8, 32):
        rates = {}
        for name, make in (("devoevo SB3VecEnv (batched)", make_sb3_vec_env),
                           ("SB3 DummyVecEnv", make_dummy_vec_env)):
            env = make(num_envs=n, seed=0)
            rates[name] = (raw_rate(env, max(20, 2000 // n)), ppo_rate(env, 4096))
            env.close()
            print(f"{name:28s} {n:5d} {rates[name][0]:15.0f} {rates[name][1]:10.0f}")
        ours, dummy = rates["devoevo SB3VecEnv (batched)"], rates["SB3 DummyVecEnv"]
        print(f"{'  ratio':28s} {'':5s} {ours[0] / dummy[0]:14.1f}x {ours[1] / dummy[1]:9.1f}x")


if __name__ == "__main__":
    main()
