"""Python side of the engine: bodies, batches and the soft-constraint coefficients.

A :class:`Body` describes one robot (any dimension) as particles, springs,
actuated springs and motor channels.  A :class:`World` stacks bodies of the
same topology into the batched arrays of :mod:`devoevo_gym.physics.kernel`
and advances them together.  Nothing here knows about starfish or voxels.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from devoevo_gym.physics.kernel import simulate

# Batches are padded to a multiple of this many lanes (float64 in a 256-bit
# register, the width LLVM vectorises with here), so no lane runs through a
# scalar remainder loop; fewer bodies than that are simulated unpadded.
LANE_WIDTH = 4


@dataclass
class Body:
    """One robot: particles, springs and muscles.

    :param positions: (N, D) initial particle positions; axis D-1 is up.
    :param masses: (N,) particle masses (kg).
    :param springs: (S, 2) particle indices.
    :param rest: (S,) rest lengths.
    :param stiffness: (S,) stiffness (N/m).
    :param muscle_springs: (M,) indices (into springs) of actuated springs.
    :param muscle_channels: (M,) motor channel of each muscle, or (M, K) for
        springs driven by K channels (a voxel pair: both voxels' scales).
    :param muscle_rest0: (M,) and ``muscle_gain`` (M,) or (M, K): rest length
        = rest0 + sum of gain * channel.
    :param n_channels: number of motor channels.
    :param track_nodes: particles whose mean is the body centre; the first also
        defines the heading used for the body angle.
    :param friction: (N,) static friction coefficients with the floor.
    :param radius: (N,) contact radii.
    :param damping_ratio: of every spring.
    :param drag: (N,) viscous drag coefficient (N s/m) of each particle
        against the ground frame (Voxelyze's global damping); 0 = none.
    """

    positions: np.ndarray
    masses: np.ndarray
    springs: np.ndarray
    rest: np.ndarray
    stiffness: np.ndarray
    muscle_springs: np.ndarray
    muscle_channels: np.ndarray
    muscle_rest0: np.ndarray
    muscle_gain: np.ndarray
    n_channels: int
    track_nodes: np.ndarray
    friction: np.ndarray
    radius: np.ndarray = field(default=None)
    damping_ratio: float = 1.0
    drag: np.ndarray = field(default=None)

    def __post_init__(self):
        if self.radius is None:
            self.radius = np.zeros(len(self.masses))
        if self.drag is None:
            self.drag = np.zeros(len(self.masses))
        self.drag = np.asarray(self.drag, dtype=float)
        if self.drag.shape != (len(self.masses),) or not (np.isfinite(self.drag) & (self.drag >= 0)).all():
            raise ValueError(f"drag must be {len(self.masses)} finite coefficients >= 0, got shape "
                             f"{self.drag.shape}")

    @property
    def dim(self) -> int:
        return self.positions.shape[1]

    def same_topology(self, other: "Body") -> bool:
        return (self.positions.shape == other.positions.shape
                and np.array_equal(self.springs, other.springs)
                and np.array_equal(self.muscle_springs, other.muscle_springs)
                and np.array_equal(self.muscle_channels, other.muscle_channels)
                and np.array_equal(self.track_nodes, other.track_nodes)
                and self.n_channels == other.n_channels)


def soft_constraint(stiffness, damping_ratio, inv_mass_a, inv_mass_b, dt):
    """Catto's soft-constraint coefficients of springs (all arrays broadcast).

    :returns: (gamma, soft_mass, bias_coef) with gamma = 1/(dt (c + dt k)),
        soft_mass = 1/(W + gamma), bias_coef = dt k gamma.
    """
    w = inv_mass_a + inv_mass_b
    reduced_mass = 1.0 / w
    damping = 2.0 * reduced_mass * damping_ratio * np.sqrt(stiffness / reduced_mass)
    gamma = 1.0 / (dt * (damping + dt * stiffness))
    return gamma, 1.0 / (w + gamma), dt * stiffness * gamma


class World:
    """A batch of bodies of one topology, simulated together.

    Lanes ``0 .. n_bodies-1`` are the bodies given; a batch of at least
    :data:`LANE_WIDTH` bodies is padded with copies of the first body up to a
    multiple of it so the kernel runs full vector registers.  Padding lanes are
    simulated and ignored.  Lanes never interact: a body's trajectory is the
    same, bit for bit, whatever the batch it is simulated in.

    :param bodies: bodies of identical topology.
    :param gravity: (n_bodies,) gravity magnitude (m/s^2), along -up.
    :param noise_std: (n_bodies,) standard deviation of the motor noise.
    :param noise_keys: (n_bodies,) uint64 keys of the motor-noise streams.
    """

    def __init__(self, bodies, gravity, noise_std, noise_keys, *, dt=0.005,
                 restitution=0.2, iterations=5, omega=1.0, actuation_step=0,
                 channel_bounds=(-np.inf, np.inf)):
        bodies = list(bodies)
        if not bodies:
            raise ValueError("a World needs at least one body")
        first = bodies[0]
        for body in bodies[1:]:
            if not first.same_topology(body):
                raise ValueError("all bodies of a World must share one topology")
        self.n_bodies = len(bodies)
        width = self.n_bodies if self.n_bodies < LANE_WIDTH else -(-self.n_bodies // LANE_WIDTH) * LANE_WIDTH
        lanes = bodies + [first] * (width - self.n_bodies)
        self.dt = float(dt)
        self.restitution = float(restitution)
        self.iterations = int(iterations)
        self.omega = float(omega)
        self.actuation_step = int(actuation_step)
        self.step = 0

        def stack(get, dtype=np.float64):
            return np.ascontiguousarray(np.stack([get(b) for b in lanes], axis=-1), dtype=dtype)

        def pad(values, dtype=np.float64):
            values = np.asarray(values, dtype=dtype).reshape(-1)
            if values.size == 1:
                values = np.repeat(values, self.n_bodies)
            if values.size != self.n_bodies:
                raise ValueError(f"expected {self.n_bodies} values, got {values.size}")
            return np.ascontiguousarray(np.concatenate([values, np.repeat(values[:1], width - self.n_bodies)]))

        self.pos = stack(lambda b: b.positions.T)            # (D, N, B)
        self.vel = np.zeros_like(self.pos)
        self.mass = stack(lambda b: b.masses)
        self.inv_mass = 1.0 / self.mass
        self.radius = stack(lambda b: b.radius)
        self.mu = stack(lambda b: b.friction)
        # exact decay of v' = -(c / m) v over one step
        self.drag = stack(lambda b: np.exp(-self.dt * b.drag / b.masses))
        self.spring_a = np.ascontiguousarray(first.springs[:, 0], dtype=np.int64)
        self.spring_b = np.ascontiguousarray(first.springs[:, 1], dtype=np.int64)
        self.rest = stack(lambda b: b.rest)
        stiffness = stack(lambda b: b.stiffness)
        self.gamma, self.soft_mass, self.bias_coef = (np.ascontiguousarray(x) for x in soft_constraint(
            stiffness, first.damping_ratio, self.inv_mass[self.spring_a], self.inv_mass[self.spring_b], self.dt))
        self.impulse = np.zeros_like(self.rest)
        self.act_spring = np.ascontiguousarray(first.muscle_springs, dtype=np.int64)
        channels = np.asarray(first.muscle_channels, dtype=np.int64)
        self.act_channel = np.ascontiguousarray(channels[:, None] if channels.ndim == 1 else channels)
        self.act_rest0 = stack(lambda b: b.muscle_rest0)
        self.act_gain = stack(lambda b: np.asarray(b.muscle_gain, dtype=float).reshape(self.act_channel.shape))
        self.channel_bounds = (float(channel_bounds[0]), float(channel_bounds[1]))
        shape = (first.n_channels, width)
        self.ch_offset = np.zeros(shape)
        self.ch_amp = np.zeros(shape)
        self.ch_cos = np.ones(shape)
        self.ch_sin = np.zeros(shape)
        self.gravity = pad(gravity)
        self.noise_std = pad(noise_std)
        self.noise_key = pad(noise_keys, np.uint64)
        self.track_nodes = np.ascontiguousarray(first.track_nodes, dtype=np.int64)
        self.track_angle = np.zeros(width)
        up = self.pos.shape[0] - 1
        heading = self.pos[:, self.track_nodes[0]] - self.pos[:, self.track_nodes].mean(axis=1)
        self.track_heading = np.ascontiguousarray(heading[[0, up]])

    # every array whose last axis is the batch: what a lane's state consists of
    _LANE_ARRAYS = ("pos", "vel", "mass", "inv_mass", "radius", "mu", "drag", "rest", "gamma",
                    "soft_mass", "bias_coef", "impulse", "act_rest0", "act_gain",
                    "ch_offset", "ch_amp", "ch_cos", "ch_sin", "gravity", "noise_std",
                    "noise_key", "track_angle", "track_heading")

    def copy_lanes(self, source: "World", source_lanes, lanes):
        """Overwrite ``lanes`` of this world with ``source_lanes`` of ``source``.

        The copied lanes keep their own clock: their noise keys are shifted so
        that the noise they draw from now on is what they would have drawn in
        ``source`` (the noise counter is global step * channels + channel).
        """
        lanes = np.asarray(lanes, dtype=np.int64)
        source_lanes = np.asarray(source_lanes, dtype=np.int64)
        for name in self._LANE_ARRAYS:
            getattr(self, name)[..., lanes] = getattr(source, name)[..., source_lanes]
        with np.errstate(over="ignore"):
            shift = np.uint64((source.step - self.step) % 2**64) * np.uint64(self.ch_offset.shape[0])
            self.noise_key[lanes] = self.noise_key[lanes] + shift * np.uint64(0x9E3779B97F4A7C15)

    @property
    def width(self) -> int:
        """Number of simulated lanes (the batch padded to LANE_WIDTH)."""
        return self.pos.shape[2]

    def set_gait(self, amplitude, phase, offset=None):
        """Set the channels' sinusoids; arrays of shape (n_channels, n_bodies)."""
        n = self.n_bodies
        self.ch_amp[:, :n] = amplitude
        self.ch_cos[:, :n] = np.cos(phase)
        self.ch_sin[:, :n] = np.sin(phase)
        if offset is not None:
            self.ch_offset[:, :n] = offset
        self._repad()

    def set_offsets(self, offset):
        """Set constant channel commands, shape (n_channels, n_bodies)."""
        self.ch_offset[:, :self.n_bodies] = offset
        self._repad()

    def set_radius(self, radius):
        """Change the particles' contact radii (growth), shape (N, n_bodies)."""
        self.radius[:, :self.n_bodies] = radius
        self.radius[:, self.n_bodies:] = self.radius[:, :1]

    def set_rest_lengths(self, rest, muscle_rest0, muscle_gain):
        """Change the bodies' rest lengths (growth): springs (S, n), muscles (M, n) each."""
        n = self.n_bodies
        self.rest[:, :n] = rest
        self.act_rest0[:, :n] = muscle_rest0
        self.act_gain[..., :n] = np.asarray(muscle_gain).reshape(self.act_gain.shape[:-1] + (n,))
        for a in (self.rest, self.act_rest0, self.act_gain):
            a[..., n:] = a[..., :1]

    def _repad(self):
        n = self.n_bodies
        for a in (self.ch_amp, self.ch_cos, self.ch_sin, self.ch_offset):
            a[:, n:] = a[:, :1]

    def run(self, n_steps: int):
        """Advance all lanes by ``n_steps`` physics steps."""
        n_steps = int(n_steps)
        if n_steps <= 0:
            return
        D = self.pos.shape[0]
        simulate(tuple(self.pos[d] for d in range(D)), tuple(self.vel[d] for d in range(D)),
                 self.inv_mass, self.mass, self.radius, self.mu, self.drag,
                 self.spring_a, self.spring_b, self.rest, self.bias_coef, self.gamma,
                 self.soft_mass, self.impulse,
                 self.act_spring, self.act_channel, self.act_rest0, self.act_gain,
                 self.ch_offset, self.ch_amp, self.ch_cos, self.ch_sin, *self.channel_bounds,
                 self.noise_std, self.noise_key, self.gravity,
                 self.dt, self.restitution, self.iterations, self.omega,
                 self.step, n_steps, self.actuation_step,
                 self.track_nodes, self.track_angle, self.track_heading)
        self.step += n_steps

    @property
    def time(self) -> float:
        return self.step * self.dt

    def centre(self) -> np.ndarray:
        """(D, width) mean position of the tracked particles."""
        return self.pos[:, self.track_nodes].mean(axis=1)

    def finite(self) -> np.ndarray:
        """(n_bodies,) True where every position and velocity is finite."""
        n = self.n_bodies
        return (np.isfinite(self.pos[..., :n]).all(axis=(0, 1))
                & np.isfinite(self.vel[..., :n]).all(axis=(0, 1)))

    def spring_lengths(self) -> np.ndarray:
        """(S, n_bodies) current spring lengths."""
        n = self.n_bodies
        delta = self.pos[:, self.spring_b, :n] - self.pos[:, self.spring_a, :n]
        return np.sqrt((delta ** 2).sum(axis=0))
