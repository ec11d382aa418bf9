"""The 2D starfish of Benureau & Tani: a hexagon with six tentacles.

Units m, kg, s.  Body (adult, size 1): a regular hexagon of side 3 m (6
particles, 6 edges and 6 short diagonals, all rigid) and six tentacles, one
per hexagon edge, growing along the edge's outward normal.  A tentacle is 8
sections (a section adds 2 particles h = 4 m further out: 2 rigid diagonals,
a flexible top, and 2 side muscles) and a tip particle h beyond the middle of
the last pair, held by 2 rigid springs.  108 particles, 264 springs, 96
muscles, 12 motor groups (sections 1-4 and 5-8 of each tentacle).

Particle order: hexagon vertices 0-5 (vertex i at angle -30 + 60 i degrees),
then tentacle j = 0..5 (normal at 60 j degrees): its sections' (right, left)
pairs, inner to outer, then its tip.  "Left" is counter-clockwise of the
normal, looking outward.

Genotype (normalised, 24 genes in [0, 1]): gene 2g is the amplitude of motor
group g (mapped to [0, 0.2]), gene 2g+1 its phase (mapped to [-pi, pi]).
Group g = 2 j + half drives tentacle j's sections 1-4 (half 0) or 5-8 (half 1).
Command alpha_g(t) = A_g sin(t - t_settle + phi_g) after settling; the left
muscle's rest length is (1 + alpha) h, the right's (1 - alpha) h, each with its
own motor noise added to alpha.
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import numpy as np
from gymnasium import spaces

from devoevo_gym import rendering
from devoevo_gym.checks import is_number
from devoevo_gym.morphology import Morphology
from devoevo_gym.physics import Body, World, libm
from devoevo_gym.robots.base import GaitResult, Robot, new_key, warn_outside_validated_range

# --- the paper's numbers (Supplementary, "Simulation Details") --------------
DT = 0.005
GRAVITY = 100.0
RESTITUTION = 0.2
# Normal approach speed (m/s) below which a contact does not bounce: keeps
# resting nodes (which gain |g|*dt = 0.5 m/s per step) from jittering.
BOUNCE_SPEED = 2.0
SLIDING_SPEED = 1e-3       # friction is dynamic (halved) above this tangential speed (m/s)
FRICTION = 0.5
TIP_FRICTION = 1.0
SIDE = 3.0                 # hexagon side and section width (m)
SECTION_HEIGHT = 4.0       # h at size 1 (m)
N_SECTIONS = 8
N_TENTACLES = 6
K_RIGID = 500_000.0
K_FLEXIBLE = 65_000.0
K_MUSCLE = 20_000.0
NODE_MASS = 1.0
MAX_AMPLITUDE = 0.2
MOTOR_NOISE_STD = math.sqrt(1e-4)
SETTLE_TIME = 3 * math.pi
EPISODE_TIME = 60.0
SETTLE_STEPS = math.ceil(SETTLE_TIME / DT - 1e-9)     # 1885: first actuated step
EPISODE_STEPS = round(EPISODE_TIME / DT)               # 12000
DROP_GAP = 0.1             # the lowest particle starts this far above the floor (m)
ROLL_REVOLUTIONS = 2.0

# Each coefficient's range over which the default solver is validated
# (python -m devoevo_gym.benchmarks.physics); outside it, the envs warn.
VALIDATED_RANGE = {"size": (0.25, 2.0), "stiffness": (1 / 16, 16.0), "mass": (1 / 16, 16.0),
                   "gravity": (1 / 16, 16.0)}

N_GROUPS = 2 * N_TENTACLES
N_GENES = 2 * N_GROUPS
N_NODES = 6 + N_TENTACLES * (2 * N_SECTIONS + 1)
N_MUSCLES = 2 * N_SECTIONS * N_TENTACLES
HEXAGON = np.arange(6)


def _topology():
    """Springs as (a, b, kind) and muscles as (spring, group, side sign)."""
    springs, kinds, muscles = [], [], []

    def add(a, b, kind):
        springs.append((a, b))
        kinds.append(kind)
        return len(springs) - 1

    for i in range(6):
        add(i, (i + 1) % 6, "rigid")
    for i in range(6):
        add(i, (i + 2) % 6, "rigid")
    node = 6
    tips = []
    for j in range(N_TENTACLES):
        right, left = j, (j + 1) % 6
        for sec in range(N_SECTIONS):
            new_right, new_left = node, node + 1
            node += 2
            add(right, new_left, "diagonal")
            add(left, new_right, "diagonal")
            add(new_right, new_left, "flexible")
            group = 2 * j + (sec >= N_SECTIONS // 2)
            muscles.append((add(left, new_left, "muscle"), group, +1.0))
            muscles.append((add(right, new_right, "muscle"), group, -1.0))
            right, left = new_right, new_left
        tips.append(node)
        add(right, node, "tip")
        add(left, node, "tip")
        node += 1
    return np.array(springs), np.array(kinds), muscles, np.array(tips)


SPRINGS, SPRING_KINDS, _MUSCLES, TIPS = _topology()
MUSCLE_SPRINGS = np.array([m[0] for m in _MUSCLES])
MUSCLE_GROUPS = np.array([m[1] for m in _MUSCLES])
MUSCLE_SIGNS = np.array([m[2] for m in _MUSCLES])
RIGID = np.flatnonzero(np.isin(SPRING_KINDS, ["rigid", "diagonal", "tip"]))


def rest_positions(size: float = 1.0) -> np.ndarray:
    """(108, 2) particle positions of the undeformed robot, centred on the origin."""
    h = SECTION_HEIGHT * size
    pos = np.zeros((N_NODES, 2))
    angles = np.deg2rad(-30.0 + 60.0 * np.arange(6))
    pos[:6] = SIDE * np.stack([libm.cos(angles), libm.sin(angles)], axis=1)
    node = 6
    for j in range(N_TENTACLES):
        normal = np.array([math.cos(math.radians(60 * j)), math.sin(math.radians(60 * j))])
        right, left = pos[j], pos[(j + 1) % 6]
        for sec in range(1, N_SECTIONS + 1):
            pos[node] = right + sec * h * normal
            pos[node + 1] = left + sec * h * normal
            node += 2
        pos[node] = 0.5 * (right + left) + (N_SECTIONS + 1) * h * normal
        node += 1
    return pos


def _rest_coefficients():
    """Each spring's rest length is sqrt(a^2 + (b h)^2): a from the widths, b from the heights."""
    pos0, pos1 = rest_positions(0.0), rest_positions(1.0 / SECTION_HEIGHT)   # h = 0 and h = 1
    d0 = pos0[SPRINGS[:, 1]] - pos0[SPRINGS[:, 0]]
    d1 = pos1[SPRINGS[:, 1]] - pos1[SPRINGS[:, 0]]
    a = np.sqrt((d0 ** 2).sum(axis=1))
    b = np.sqrt(np.maximum((d1 ** 2).sum(axis=1) - a ** 2, 0.0))
    return a, b


_REST_A, _REST_B = _rest_coefficients()


def rest_lengths(size) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest lengths for size coefficient(s) ``size`` (shape (n,)): springs (S, n),
    muscle rest0 (M, n) and muscle gains (M, n), as :func:`build_body` sets them."""
    size = np.atleast_1d(np.asarray(size, dtype=float))
    h = SECTION_HEIGHT * size
    rest = np.sqrt(_REST_A[:, None] ** 2 + (_REST_B[:, None] * h[None]) ** 2)
    rest0 = np.broadcast_to(h, (N_MUSCLES, len(h)))
    return rest, rest0, MUSCLE_SIGNS[:, None] * h[None]


def build_body(morphology: Morphology) -> Body:
    """The starfish for the given morphology, dropped just above the floor."""
    m = Morphology.coerce(morphology)
    pos = rest_positions(m.size)
    pos[:, 1] += DROP_GAP - pos[:, 1].min()
    delta = pos[SPRINGS[:, 1]] - pos[SPRINGS[:, 0]]
    rest = np.sqrt((delta ** 2).sum(axis=1))
    stiffness = np.select(
        [SPRING_KINDS == "muscle", SPRING_KINDS == "flexible"],
        [K_MUSCLE * m.stiffness, K_FLEXIBLE], K_RIGID)
    h = SECTION_HEIGHT * m.size
    friction = np.full(N_NODES, FRICTION)
    friction[TIPS] = TIP_FRICTION
    return Body(
        positions=pos,
        masses=np.full(N_NODES, NODE_MASS * m.mass),
        springs=SPRINGS, rest=rest, stiffness=stiffness,
        muscle_springs=MUSCLE_SPRINGS,
        muscle_channels=np.arange(N_MUSCLES),          # one channel a muscle: own noise
        muscle_rest0=np.full(N_MUSCLES, h),
        muscle_gain=MUSCLE_SIGNS * h,
        n_channels=N_MUSCLES,
        track_nodes=HEXAGON,
        friction=friction,
        rigid=np.isin(SPRING_KINDS, ["rigid", "diagonal", "tip"]),
    )


def check_genotypes(genotypes) -> np.ndarray:
    """Validate normalised genotypes: (n, 24) finite values in [0, 1]."""
    g = np.asarray(genotypes, dtype=np.float64)
    if g.ndim == 1:
        g = g[None]
    if g.ndim != 2 or g.shape[1] != N_GENES:
        raise ValueError(f"a starfish genotype has {N_GENES} genes: expected shape (n, {N_GENES}), "
                         f"got {np.shape(genotypes)}")
    if not np.isfinite(g).all():
        raise ValueError("genotype contains NaN or inf")
    if (g < 0).any() or (g > 1).any():
        bad = g[(g < 0) | (g > 1)]
        raise ValueError(f"normalised genes must lie in [0, 1]; got values such as {bad[0]:.4g}")
    return g


def decode(genotypes) -> tuple[np.ndarray, np.ndarray]:
    """Normalised genotypes (n, 24) -> amplitudes and phases, each (n, 12)."""
    g = check_genotypes(genotypes)
    return g[:, 0::2] * MAX_AMPLITUDE, (g[:, 1::2] * 2.0 - 1.0) * math.pi


def encode(amplitudes, phases) -> np.ndarray:
    """Amplitudes in [0, 0.2] and phases in [-pi, pi], each (n, 12) -> genotypes (n, 24)."""
    a = np.atleast_2d(np.asarray(amplitudes, float))
    p = np.atleast_2d(np.asarray(phases, float))
    g = np.empty((a.shape[0], N_GENES))
    g[:, 0::2] = a / MAX_AMPLITUDE
    g[:, 1::2] = (p / math.pi + 1.0) / 2.0
    return g


def muscle_channels(group_values: np.ndarray) -> np.ndarray:
    """Per-group values (12, n) -> per-muscle channel values (96, n)."""
    return group_values[MUSCLE_GROUPS]


# --- the simulation ----------------------------------------------------------

FRAME_STEPS = 10                    # physics steps between rendered frames (20 fps)
GROWTH_START, GROWTH_END = 10.0, 40.0   # evo-devo: the robot grows between these times (s)
GROWTH_STEPS = 10                   # ... its rest lengths updated every this many steps
RENDER_FPS = round(1 / (FRAME_STEPS * DT))
GENOTYPE_SPACE = spaces.Box(0.0, 1.0, (N_GENES,), np.float32)
COMMAND_SPACE = spaces.Box(-1.0, 1.0, (N_GROUPS,), np.float32)
OBS_SIZE = 4 * N_NODES + 4


@lru_cache(maxsize=256)
def _body(morphology: Morphology):
    return build_body(morphology)


def make_world(morphologies, noise_keys, noise_std: float = MOTOR_NOISE_STD, solver=None) -> World:
    """A World holding one starfish per morphology, with its motor-noise key.

    :param solver: a solver name (``"converged"``, the default; ``"paper"``) or
        :class:`~devoevo_gym.physics.Solver`.
    """
    morphologies = [Morphology.coerce(m) for m in morphologies]
    for m in set(morphologies):
        _warn_outside_validated_range(m)
    return World([_body(m) for m in morphologies],
                 gravity=[GRAVITY * m.gravity for m in morphologies],
                 noise_std=noise_std, noise_keys=np.asarray(noise_keys, dtype=np.uint64),
                 dt=DT, solver=solver, restitution=RESTITUTION, bounce_speed=BOUNCE_SPEED,
                 sliding_speed=SLIDING_SPEED, actuation_step=SETTLE_STEPS)


def _warn_outside_validated_range(morphology: Morphology) -> None:
    warn_outside_validated_range("starfish", morphology, VALIDATED_RANGE, "python -m devoevo_gym.benchmarks.physics")


def episode_steps(episode_time: float) -> int:
    """Physics steps of an episode of ``episode_time`` seconds (settling included)."""
    if not is_number(episode_time) or not math.isfinite(episode_time) or episode_time <= SETTLE_TIME:
        raise ValueError(f"episode_time must be a number of seconds > the settling time "
                         f"{SETTLE_TIME:.2f} s, got {episode_time!r}")
    return round(float(episode_time) / DT)


def growth_size(t: float, start, end):
    """Evo-devo size at time t: ``start`` until 10 s, linear to ``end`` at 40 s, then ``end``."""
    p = min(max((t - GROWTH_START) / (GROWTH_END - GROWTH_START), 0.0), 1.0)
    return np.asarray(start) + (np.asarray(end) - np.asarray(start)) * p


def run_gaits(world: World, genotypes, on_frame=None, steps: int = EPISODE_STEPS, growth=None) -> GaitResult:
    """Simulate whole gait episodes (settling then actuation) for every lane.

    :param genotypes: (n_bodies, 24) normalised genotypes (validated).
    :param on_frame: called with the world every FRAME_STEPS steps (rendering).
    :param steps: episode length in physics steps (60 s by default).
    :param growth: ``(start_sizes, end_sizes)``, each (n_bodies,): grow the
        robots within the episode (evo-devo), the world having been built at
        the start sizes; rest lengths are updated every GROWTH_STEPS steps.
    :returns: fitness = distance (m) of the body centre from the start of actuation.
    """
    amplitude, phase = decode(genotypes)
    if amplitude.shape[0] != world.n_bodies:
        raise ValueError(f"expected {world.n_bodies} genotypes, got {amplitude.shape[0]}")
    world.set_gait(muscle_channels(amplitude.T), muscle_channels(phase.T))
    stops = {SETTLE_STEPS, steps}
    if on_frame is not None:
        on_frame(world)
        stops |= set(range(FRAME_STEPS, steps + 1, FRAME_STEPS))
    growth_from = round(GROWTH_START / DT)
    growth_to = round(GROWTH_END / DT)
    if growth is not None:
        stops |= set(range(growth_from, min(growth_to, steps) + 1, GROWTH_STEPS))
    x0 = angle0 = None
    for stop in sorted(stops):
        if growth is not None and growth_from <= world.step <= growth_to:
            world.set_rest_lengths(*rest_lengths(growth_size(world.step * DT, *growth)))
        world.run(stop - world.step)
        if stop == SETTLE_STEPS:
            n = world.n_bodies
            x0 = world.centre()[0, :n].copy()
            angle0 = world.track_angle[:n].copy()
        if on_frame is not None and stop % FRAME_STEPS == 0:
            on_frame(world)
    return GaitResult.measure(world, x0, angle0, StarfishRobot.metres_per_unit, StarfishRobot.rolling_revolutions)


def _check_growth(size):
    if size is None:
        return None
    if not is_number(size) or not (math.isfinite(size) and size > 0):
        raise ValueError(f"growth_start_size must be a finite number > 0, got {size!r}")
    return float(size)


def _gait_world(morphologies, keys, noise_std, growth_start_size, solver=None):
    """The World of a gait episode and its growth (None, or start and end sizes)."""
    if growth_start_size is None:
        return make_world(morphologies, keys, noise_std, solver), None
    children = [dataclasses.replace(m, size=growth_start_size) for m in morphologies]
    ends = np.array([m.size for m in morphologies])
    return make_world(children, keys, noise_std, solver), (np.full(len(ends), growth_start_size), ends)


def draw_starfish(world: World, lane: int = 0, width: int = 640, height: int = 400) -> np.ndarray:
    """An RGB frame of one lane: floor, springs (muscles coloured by command), centre."""
    pos = world.pos[:, :, lane].T
    colours = [rendering.FLEXIBLE if k == "flexible" else rendering.RIGID for k in SPRING_KINDS]
    widths = np.where(SPRING_KINDS == "muscle", 3, 2)
    rest0 = world.act_rest0[:, lane]
    for m, s in enumerate(MUSCLE_SPRINGS):
        # the command is the relative change of the muscle's rest length
        colours[s] = rendering.muscle_colour(world.rest[s, lane] / rest0[m] - 1.0, MAX_AMPLITUDE)
    centre = world.centre()[:, lane]
    return rendering.draw_springs_2d(pos, SPRINGS, colours, widths, centre, width=width, height=height)


class StarfishRobot(Robot):
    """The starfish as its envs see it (:mod:`devoevo_gym.robots.base`).

    :param solver: the physics solver (``"converged"``, ``"paper"``, ...).
    :param motor_noise: False switches the motor noise off.
    :param episode_time: a gait episode's length in s, settling included (the
        closed-loop episode is always 60 s).
    :param growth_start_size: evo-devo: grow within each gait episode from this
        size (at 10 s) to the morphology's (at 40 s).
    """

    name = "starfish"
    gait_options = ("episode_time", "growth_start_size")
    rolling_revolutions = ROLL_REVOLUTIONS
    dt = DT
    settle_steps = SETTLE_STEPS
    episode_steps = EPISODE_STEPS
    render_fps = RENDER_FPS
    command_space = COMMAND_SPACE
    observation_size = OBS_SIZE
    genotype_space = GENOTYPE_SPACE

    def __init__(self, solver=None, motor_noise: bool = True, episode_time: float = EPISODE_TIME,
                 growth_start_size=None):
        self.gait_steps = episode_steps(episode_time)
        self.growth_start_size = _check_growth(growth_start_size)
        super().__init__(solver, motor_noise)

    @property
    def noise_std(self) -> float:
        return MOTOR_NOISE_STD * self.motor_noise

    def run_gaits(self, morphologies, genotypes, keys, on_frame=None) -> GaitResult:
        genotypes = check_genotypes(genotypes)
        world, growth = _gait_world(morphologies, keys, self.noise_std, self.growth_start_size, self.solver)
        return run_gaits(world, genotypes, on_frame, self.gait_steps, growth)

    def rest_world(self, morphology) -> World:
        return make_world([morphology], [0], 0.0, self.solver)

    def settled_world(self, morphologies, rngs) -> World:
        world = make_world(morphologies, [new_key(r) for r in rngs], self.noise_std, self.solver)
        world.run(SETTLE_STEPS)
        return world

    def apply_commands(self, world: World, commands: np.ndarray) -> None:
        """Commands (n, 12) in [-1, 1] -> constant muscle channels (scaled to +-0.2)."""
        groups = np.clip(commands, -1.0, 1.0).T * MAX_AMPLITUDE
        world.set_offsets(muscle_channels(groups))

    def observe(self, world: World, elapsed, angular_velocity) -> np.ndarray:
        """(n_bodies, OBS_SIZE) float32 observations, see StarfishEnv's table."""
        n = world.n_bodies
        centre = world.centre()[:, :n]                        # (2, n)
        angle = world.track_angle[:n]
        c, s = np.cos(angle), np.sin(angle)
        rel = world.pos[:, :, :n] - centre[:, None, :]         # (2, N, n)
        vel = world.vel[:, :, :n]
        # rotate by -angle: world frame -> body frame
        px = c * rel[0] + s * rel[1]
        py = -s * rel[0] + c * rel[1]
        vx = c * vel[0] + s * vel[1]
        vy = -s * vel[0] + c * vel[1]
        t = (elapsed * DT - SETTLE_TIME) / (EPISODE_TIME - SETTLE_TIME)
        obs = np.concatenate([px.T, py.T, vx.T, vy.T,
                              np.stack([s, c, angular_velocity, np.broadcast_to(t, (n,))], axis=1)], axis=1)
        return np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)

    def draw(self, world: World, lane: int = 0) -> np.ndarray:
        return draw_starfish(world, lane)
