"""Reinforcement-learning baselines with Stable-Baselines3 (the ``[rl]`` extra)."""
