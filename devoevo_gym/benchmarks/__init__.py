"""Benchmarks: speed and scaling, against peers, and the physics validation, each a module to run.

    python -m devoevo_gym.benchmarks.engine     # engine speed, both solvers, vs pymunk and Box2D
    python -m devoevo_gym.benchmarks.physics    # the physics validation tables (devoevo bench --physics)
    python -m devoevo_gym.benchmarks.peers      # one starfish episode in pymunk and in Box2D
    python -m devoevo_gym.benchmarks.runner     # runner overhead, workers and Ray, projections
    python -m devoevo_gym.benchmarks.rl         # env throughput under Stable-Baselines3 PPO

``devoevo bench`` runs the first two from an installed package.  Nothing here
is imported by ``import devoevo_gym``, and the optional peers (pymunk, Box2D,
Stable-Baselines3) are imported only by the code that runs them.  Results
that are cached (the physics references) go to a per-user cache folder,
never into the package (:func:`devoevo_gym.benchmarks.physics.default_cache`).
"""
