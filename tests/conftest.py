import numpy as np
import pytest

from devoevo_gym.physics import Body, World


def particle_body(positions, *, springs=(), stiffness=5e5, friction=0.5, masses=1.0):
    """A body of free particles (and optional springs), no muscles."""
    positions = np.asarray(positions, dtype=float)
    n = len(positions)
    springs = np.asarray(springs, dtype=np.int64).reshape(-1, 2)
    rest = np.linalg.norm(positions[springs[:, 1]] - positions[springs[:, 0]], axis=1) if len(springs) else np.zeros(0)
    return Body(positions=positions, masses=np.broadcast_to(masses, (n,)).astype(float).copy(),
                springs=springs, rest=rest, stiffness=np.full(len(springs), float(stiffness)),
                muscle_springs=np.zeros(0, np.int64), muscle_channels=np.zeros(0, np.int64),
                muscle_rest0=np.zeros(0), muscle_gain=np.zeros(0), n_channels=0,
                track_nodes=np.arange(n), friction=np.broadcast_to(friction, (n,)).astype(float).copy())


def particle_world(body, gravity=100.0, n=1, **kwargs):
    return World([body] * n, gravity=gravity, noise_std=0.0, noise_keys=np.zeros(n, np.uint64),
                 dt=0.005, restitution=0.2, bounce_speed=2.0, **kwargs)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
