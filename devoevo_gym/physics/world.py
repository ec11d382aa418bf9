"""Python side of the engine: bodies, batches and the soft-constraint coefficients.

A :class:`Body` describes one robot (any dimension) as particles, springs,
actuated springs and motor channels.  A :class:`World` stacks bodies of the
same topology into the batched arrays of :mod:`devoevo_gym.physics.kernel`
and advances them together.  Nothing here knows about starfish or voxels.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from devoevo_gym.physics import libm
from devoevo_gym.physics.kernel import Gait, State, System, simulate
from devoevo_gym.physics.solver import Solver, soft_constraint

# Batches are padded to a multiple of the lanes of one 256-bit register (the
# width LLVM vectorises with here: 8 in float32, 4 in float64), so no lane runs
# through a scalar remainder loop; fewer bodies than that are simulated unpadded.
REGISTER_BYTES = 32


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
    :param rigid: (S,) True for springs that stand for rigid links (the
        solver's relax sweeps hold them without their position bias).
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
    rigid: np.ndarray = field(default=None)

    def __post_init__(self):
        self.rigid = np.zeros(len(self.springs), bool) if self.rigid is None else np.asarray(self.rigid, bool)
        if self.rigid.shape != (len(self.springs),):
            raise ValueError(f"rigid must be {len(self.springs)} flags, one a spring, got shape {self.rigid.shape}")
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
                and np.array_equal(self.rigid, other.rigid)
                and self.n_channels == other.n_channels)


# the System fields with a batch axis (last), which a thread's tile slices
_SYSTEM_LANES = ("inv_mass", "mass", "radius", "mu", "drag", "gravity", "gamma", "soft_mass", "bias_coef",
                 "link_mass", "act_rest0", "act_gain")


_threads = 1


def set_threads(n: int) -> None:
    """Threads each World of this process splits its lanes over (for Worlds created from now on)."""
    global _threads
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"threads must be an integer >= 1, got {n!r}")
    _threads = int(n)


def _lanes(array, lanes):
    """Some lanes (a slice or indices) of an array (or tuple of arrays) with the batch as last
    axis, contiguous."""
    if isinstance(array, tuple):
        return tuple(np.ascontiguousarray(a[..., lanes]) for a in array)
    return np.ascontiguousarray(array[..., lanes])


class World:
    """A batch of bodies of one topology, simulated together.

    Lanes ``0 .. n_bodies-1`` are the bodies given; a batch of at least
    :attr:`lane_width` bodies is padded with copies of the first body up to a
    multiple of it so the kernel runs full vector registers.  Padding lanes are
    simulated and ignored.  Lanes never interact: a body's trajectory is the
    same, bit for bit, whatever the batch it is simulated in.

    :param bodies: bodies of identical topology.
    :param gravity: (n_bodies,) gravity magnitude (m/s^2), along -up.
    :param noise_std: (n_bodies,) standard deviation of the motor noise.
    :param noise_keys: (n_bodies,) uint64 keys of the motor-noise streams.
    :param dt: control step (s): motor commands and noise change once a step.
    :param solver: a :class:`Solver`, a preset name (``"converged"``, the
        default, or ``"paper"``) or a spec string.
    :param restitution: of the floor.
    :param bounce_speed: approach speed (m/s) below which contacts do not bounce.
    :param sliding_speed: tangential speed (m/s) above which friction is halved.
    :param omega: angular frequency of the channels' sines (rad/s).
    :param actuation_step: the sines start at this step (settling before).
    :param channel_bounds: channel values are clamped to this interval.
    """

    def __init__(self, bodies, gravity, noise_std, noise_keys, *, dt, solver=None,
                 restitution=0.0, bounce_speed=0.0, sliding_speed=1e-3, omega=1.0, actuation_step=0,
                 channel_bounds=(-np.inf, np.inf)):
        bodies = list(bodies)
        if not bodies:
            raise ValueError("a World needs at least one body")
        first = bodies[0]
        for body in bodies[1:]:
            if not first.same_topology(body):
                raise ValueError("all bodies of a World must share one topology")
        self.solver = Solver.parse(solver)
        self.n_bodies = len(bodies)
        real = np.dtype(self.solver.precision)     # of the velocity-level arrays (kernel docstring)
        self.lane_width = REGISTER_BYTES // real.itemsize
        lw = self.lane_width
        width = self.n_bodies if self.n_bodies < lw else -(-self.n_bodies // lw) * lw
        lanes = bodies + [first] * (width - self.n_bodies)
        self.dt = float(dt)
        self.omega = float(omega)
        self.actuation_step = int(actuation_step)
        self.threads = _threads      # threads over tiles of lanes (see run)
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

        pos = stack(lambda b: b.positions.T)                 # (D, N, B)
        mass = stack(lambda b: b.masses)
        inv_mass = 1.0 / mass
        spring_a = np.ascontiguousarray(first.springs[:, 0], dtype=np.int64)
        spring_b = np.ascontiguousarray(first.springs[:, 1], dtype=np.int64)
        self.damping_ratio = float(first.damping_ratio)
        # each lane takes the substeps that resolve its stiffest spring (within the solver's
        # bounds: a lane's count depends on its body alone); springs stiffer than that are held
        # at the highest frequency it resolves; self.stiffness is what the solver simulates (and
        # World.energy counts)
        w = inv_mass[spring_a] + inv_mass[spring_b]
        stiffness = stack(lambda b: b.stiffness)
        self.lane_substeps = self.solver.substeps_for(np.sqrt(stiffness * w).max(axis=0, initial=0.0) * self.dt)
        h = self.dt / self.lane_substeps                     # (width,), broadcast over springs
        self.stiffness = np.minimum(stiffness, (self.solver.max_omega_h / h) ** 2 / w)
        # computed in float64, solved in the kernel's precision
        gamma, soft_mass, bias_coef, link_mass = (np.ascontiguousarray(x, dtype=real) for x in soft_constraint(
            self.stiffness, self.damping_ratio, inv_mass[spring_a], inv_mass[spring_b], h))
        channels = np.asarray(first.muscle_channels, dtype=np.int64)
        act_channel = np.ascontiguousarray(channels[:, None] if channels.ndim == 1 else channels)
        self.channel_bounds = (float(channel_bounds[0]), float(channel_bounds[1]))
        self.system = System(
            dt=self.dt, substeps=int(self.lane_substeps[0]), iterations=self.solver.iterations,
            relax_iterations=self.solver.relax_iterations, restitution=float(restitution),
            bounce_speed=float(bounce_speed), sliding_speed=float(sliding_speed),
            omega=self.omega, actuation_step=self.actuation_step,
            inv_mass=inv_mass.astype(real), mass=mass.astype(real), radius=stack(lambda b: b.radius),
            mu=stack(lambda b: b.friction, real),
            # exact decay of v' = -(c / m) v over one substep
            drag=np.ascontiguousarray(libm.exp(-h * stack(lambda b: b.drag) / mass), dtype=real),
            gravity=pad(gravity, real),
            spring_a=spring_a, spring_b=spring_b, rigid=np.ascontiguousarray(first.rigid),
            gamma=gamma, soft_mass=soft_mass, bias_coef=bias_coef, link_mass=link_mass, uniform=False,
            act_spring=np.ascontiguousarray(first.muscle_springs, dtype=np.int64), act_channel=act_channel,
            act_rest0=stack(lambda b: b.muscle_rest0),
            act_gain=stack(lambda b: np.asarray(b.muscle_gain, dtype=float).reshape(act_channel.shape)),
            ch_lo=self.channel_bounds[0], ch_hi=self.channel_bounds[1],
            track_nodes=np.ascontiguousarray(first.track_nodes, dtype=np.int64))
        shape = (first.n_channels, width)
        self.gait = Gait(offset=np.zeros(shape), amp=np.zeros(shape), cos=np.ones(shape), sin=np.zeros(shape),
                         noise_std=pad(noise_std), noise_key=pad(noise_keys, np.uint64))
        self._check_uniform()
        up = pos.shape[0] - 1
        tracked = self.system.track_nodes
        heading = pos[:, tracked[0]] - pos[:, tracked].mean(axis=1)
        self.pos = pos
        self.vel = np.zeros_like(pos, dtype=real)
        D = pos.shape[0]
        self.state = State(pos=tuple(self.pos[d] for d in range(D)), vel=tuple(self.vel[d] for d in range(D)),
                           rest=stack(lambda b: b.rest), impulse=np.zeros((len(spring_a), width), real),
                           angle=np.zeros(width), heading=np.ascontiguousarray(heading[[0, up]]))

    # Arrays by name, for the envs and tests: views of the kernel's tuples.
    mass = property(lambda self: self.system.mass)
    inv_mass = property(lambda self: self.system.inv_mass)
    radius = property(lambda self: self.system.radius)
    spring_a = property(lambda self: self.system.spring_a)
    spring_b = property(lambda self: self.system.spring_b)
    act_rest0 = property(lambda self: self.system.act_rest0)
    act_gain = property(lambda self: self.system.act_gain)
    track_nodes = property(lambda self: self.system.track_nodes)
    rest = property(lambda self: self.state.rest)
    impulse = property(lambda self: self.state.impulse)
    track_angle = property(lambda self: self.state.angle)
    ch_offset = property(lambda self: self.gait.offset)
    ch_amp = property(lambda self: self.gait.amp)
    ch_cos = property(lambda self: self.gait.cos)
    ch_sin = property(lambda self: self.gait.sin)
    noise_key = property(lambda self: self.gait.noise_key)

    def _check_uniform(self):
        """Tell the kernel whether every lane has the same masses and spring coefficients (one
        morphology in the whole batch, as in a generation): it then loads them once a particle or
        spring instead of once a lane."""
        sy = self.system
        same = all(np.array_equal(x, np.broadcast_to(x[..., :1], x.shape))
                   for x in (sy.mass, sy.inv_mass, sy.gamma, sy.soft_mass, sy.bias_coef))
        self.system = self.system._replace(uniform=same)

    def _lane_arrays(self):
        """Every array whose last axis is the batch: what a lane's state consists of."""
        arrays = [self.pos, self.vel, self.state.rest, self.state.impulse, self.state.angle, self.state.heading,
                  self.stiffness, self.lane_substeps]
        arrays += [getattr(self.system, f) for f in _SYSTEM_LANES]
        return arrays + list(self.gait)

    def copy_lanes(self, source: "World", source_lanes, lanes):
        """Overwrite ``lanes`` of this world with ``source_lanes`` of ``source``.

        The copied lanes keep their own clock: their noise keys are shifted so
        that the noise they draw from now on is what they would have drawn in
        ``source`` (the noise counter is global step * channels + channel).
        """
        if source.solver != self.solver or source.dt != self.dt:
            raise ValueError("copy_lanes needs worlds of the same solver and step")
        lanes = np.asarray(lanes, dtype=np.int64)
        source_lanes = np.asarray(source_lanes, dtype=np.int64)
        for mine, theirs in zip(self._lane_arrays(), source._lane_arrays()):
            mine[..., lanes] = theirs[..., source_lanes]
        self._check_uniform()
        with np.errstate(over="ignore"):
            shift = np.uint64((source.step - self.step) % 2**64) * np.uint64(self.ch_offset.shape[0])
            self.noise_key[lanes] = self.noise_key[lanes] + shift * np.uint64(0x9E3779B97F4A7C15)

    @property
    def width(self) -> int:
        """Number of simulated lanes (the batch padded to a multiple of lane_width)."""
        return self.pos.shape[2]

    def set_gait(self, amplitude, phase, offset=None):
        """Set the channels' sinusoids; arrays of shape (n_channels, n_bodies)."""
        n = self.n_bodies
        self.ch_amp[:, :n] = amplitude
        self.ch_cos[:, :n] = libm.cos(phase)
        self.ch_sin[:, :n] = libm.sin(phase)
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
        """Advance all lanes by ``n_steps`` control steps.

        With ``self.threads`` > 1 the lanes are split into that many tiles (of
        whole vector registers), simulated in parallel threads by the nogil
        kernel; lanes of different substep counts (light and heavy robots in
        one World) run as separate groups.  Lanes never interact, so the result
        is the same, bit for bit, whatever the number of threads or the batch.
        (Smaller tiles on one thread were measured slower: the short lane loops
        cost more than the cache they save.)
        """
        n_steps = int(n_steps)
        if n_steps <= 0:
            return
        # lanes of each substep count are a group (usually one: all lanes, as slices), split
        # into a tile of whole registers per thread
        counts = np.unique(self.lane_substeps)
        jobs = []
        for count in counts:
            group = np.flatnonzero(self.lane_substeps == count) if len(counts) > 1 else None
            n = self.width if group is None else len(group)
            registers = -(-n // self.lane_width)
            per_tile = -(-registers // self.threads) * self.lane_width
            for lo in range(0, n, per_tile):
                tile = slice(lo, min(lo + per_tile, n)) if group is None else group[lo:lo + per_tile]
                jobs.append((tile, int(count)))
        if len(jobs) == 1:       # (copy_lanes may have changed every lane's count)
            simulate(self.system._replace(substeps=jobs[0][1]), self.gait, self.state, self.step, n_steps)
        else:
            def run_job(job):
                lanes, count = job
                system = self.system._replace(substeps=count,
                                              **{f: _lanes(getattr(self.system, f), lanes) for f in _SYSTEM_LANES})
                gait = Gait(*(_lanes(x, lanes) for x in self.gait))
                state = State(*(_lanes(x, lanes) for x in self.state))
                simulate(system, gait, state, self.step, n_steps)
                for whole, tile in zip(self.state, state):
                    for w, t in zip(whole, tile) if isinstance(whole, tuple) else [(whole, tile)]:
                        w[..., lanes] = t

            with ThreadPoolExecutor(min(self.threads, len(jobs))) as pool:
                list(pool.map(run_job, jobs))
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

    def energy(self) -> dict:
        """Mechanical energy of each body (J), each (n_bodies,): kinetic, gravitational
        (above the floor) and elastic (1/2 k (length - rest)^2), and their total."""
        n = self.n_bodies
        mass = self.mass[:, :n]
        kinetic = 0.5 * (mass * (self.vel[..., :n] ** 2).sum(axis=0)).sum(axis=0)
        gravitational = (mass * self.system.gravity[:n] * self.pos[-1, :, :n]).sum(axis=0)
        strain = self.spring_lengths() - self.rest[:, :n]
        elastic = 0.5 * (self.stiffness[:, :n] * strain ** 2).sum(axis=0)
        return {"kinetic": kinetic, "gravitational": gravitational, "elastic": elastic,
                "total": kinetic + gravitational + elastic}
