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

import math

import numpy as np

from devoevo_gym.morphology import Morphology
from devoevo_gym.physics import Body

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
# (python -m benchmarks.physics); outside it, the envs warn.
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
    pos[:6] = SIDE * np.stack([np.cos(angles), np.sin(angles)], axis=1)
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
