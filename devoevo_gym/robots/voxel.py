"""The 3D voxel lattice of Kriegman, Cheney & Bongard 2018, approximated with particles.

Voxelyze models each voxel as a rigid body joined to its face neighbours by
beams.  We approximate it in the shared soft-constraint engine: one particle
per voxel centre (contact radius half its size) and springs between

* face neighbours (axial, stiffness E·A/L = E·s for a cube of side s),
* face-diagonal neighbours (shear, G·s with G = E / (2 (1 + nu))),
* second neighbours along an axis (bending, E·s / 2),

with rest lengths following the mean size of the two voxels.  This is a
deliberate approximation (tested for shape stability and for the linear,
mass-proportional sag of a soft solid), not Voxelyze.

Actuation (Voxelyze's ``VXS_Voxel.cpp``, "Adjust actuation relative to
size"): a voxel of size factor s has the scale ``s + a(s) sin(2 pi (4 t +
phase))`` in nominal units, with a(s) = 0.14 min(1, (s - 0.25) / 0.75): the
pulse is added to the size, not multiplied by it, and only voxels below
nominal size pulse less.  Each voxel is one motor channel; every spring is
actuated by its two voxels' channels (rest = L0 * side * (scale_i + scale_j)
/ 2).  The contact radius follows the size factor, not the actuation.
Voxelyze holds a voxel's previous scale when the next would pass 0.25 or 1.75;
the engine clamps the channels to [0.25, 1.75] instead (see ``SCALE_BOUNDS``).

Frames.  The genotype follows Kriegman's arrays, of shape (X, Y, Z) = (4, 4, 3):
his robot travels along Y (his fitness is ``finalDistY``, ``Evo.py``) and its
size genes are mirror-symmetric across X (``networks.py``,
``DirectEncoding.enforce_symmetry``: the voxels X < 2 copy X' = 3 - X), so
the body is left-right symmetric about its direction of travel.  The engine
puts his Y along its x axis, the axis it measures progress and rolling
along, and his X along its y: the lattice of :data:`LATTICE` is (x forward,
y lateral, z up) and its voxels are in lattice order (x slowest, z fastest).
:func:`kriegman_index` maps one order to the other.

Genes are normalised to [0, 1] (v = 2 g - 1 in [-1, 1]): a size factor is
max(0.25, 1 + 0.75 v), one gene per mirrored voxel pair (24, Kriegman's
X = 2, 3 half, in his order); a phase is v (in cycles), one per voxel (48,
in his order).  ``"evo"``: sizes then phases (24 + 48 genes).
``"evo-devo"``: start sizes, end sizes, start phases, end phases (24 + 24 +
48 + 48), interpolated from 0.5 s to 10.5 s.
"""

from __future__ import annotations

import itertools

import numpy as np
from gymnasium import spaces

from devoevo_gym import rendering
from devoevo_gym.morphology import Morphology
from devoevo_gym.physics import Body, Solver, World
from devoevo_gym.physics.solver import SOLVERS
from devoevo_gym.robots.base import GaitResult, Robot, warn_outside_validated_range

VOXEL = 0.01                 # nominal voxel side (m)
YOUNG = 5e6                  # Pa
POISSON = 0.35
SHEAR = YOUNG / (2 * (1 + POISSON))
# evosoro writes Density 1e6 kg/m^3 into every VXA: a 1 cm voxel weighs 1 kg,
# whatever its current size (Voxelyze keeps the nominal mass)
VOXEL_MASS = 1.0
# Voxelyze's SlowDampingZ: every voxel is damped towards the ground frame with
# ratio 0.01 of its own mass and axial stiffness (c = 2 zeta sqrt(m E s))
GLOBAL_DAMPING = 0.01
GRAVITY = 9.81
FRICTION = 1.0               # static; the engine halves it when sliding (0.5, their dynamic value)
LATTICE = (4, 4, 3)          # voxels along x (forward: Kriegman's Y), y (lateral: his X), z (up)
# A 1 kg voxel on its 5e4 N/m axial springs oscillates at ~36 Hz: 2 ms steps
# resolve that 14 times a period and the 4 Hz actuation 125 times.  Against
# 0.25 ms steps, 40 random gaits (a chaotic contact process) moved 0.33 body
# lengths apart on average (0.12 at 0.5 ms), for a mean |distance| of 0.4-0.5.
DT = 0.002
#: what ``solver="converged"`` means for this robot: 8 substeps of 5 sweeps a 2 ms step.  The
#: starfish's 4 x 2 ranks random voxel gaits only 0.59-0.77 alike with the dt/16 reference, where
#: the dt/8 and dt/16 references agree 0.82-0.95; 8 x 5 passes all six points of the validation
#: (both encodings, mass 1, 0.25, 0.1; python -m devoevo_gym.benchmarks.physics --voxel-gaits 200),
#: 2-3x the sweeps (8 x 2, 4 x 5, 16 x 1, 8 x 3) pass 2-3 of them.  Its springs never need more
#: substeps (at most 0.5 radians a substep at mass 0.1): the starfish's cap and bound are kept.
CONVERGED_SOLVER = Solver(substeps=8, iterations=5, relax_iterations=0, max_omega_h=2.0, precision="float32",
                          max_substeps=16, name="converged")


def solver(spec=None) -> Solver:
    """The solver ``spec`` names for the voxel robot: ``"converged"`` (the default) is
    :data:`CONVERGED_SOLVER`; ``"paper"`` and spelled-out settings mean what they say."""
    parsed = Solver.parse(spec)
    return CONVERGED_SOLVER if parsed is SOLVERS["converged"] else parsed
SETTLE_TIME = 0.5
EPISODE_TIME = 10.5
ACTUATION = 0.14             # TempAmp 39 - TempBase 25 (VX_Environment.cpp) times CTE 0.01
FREQUENCY = 4.0
GROWTH_AMPLITUDE = 0.75      # Evo.py: a size factor is 1 + 0.75 v
# Voxelyze's MinTempFact 0.25 and (1 + GrowthAmplitude); past them it keeps the
# previous scale (VXS_Voxel.cpp, "apply limits to scale"), the engine clamps.
# With the amplitude law below the lower bound is never reached (s - a(s) >= 0.25
# for every s >= 0.25), and at the upper one (s > 1.61) the two differ by less
# than one step's change of the pulse (0.14 * 2 pi * 4 Hz * dt, 0.007 at 2 ms),
# the clamp being the hold's limit as the step shrinks.
SCALE_BOUNDS = (0.25, 1.0 + GROWTH_AMPLITUDE)
# VXS_Voxel.cpp, "Prenatal linear development": every voxel starts at nominal
# size and reaches its genetic size linearly at half the settling time (0.25 s)
PRENATAL_TIME = 0.25
BODY_LENGTH = LATTICE[0] * VOXEL     # fitness unit: body lengths
ENCODINGS = ("evo", "evo-devo")


def lattice_springs(shape=LATTICE):
    """Springs of a full lattice: (pairs (S, 2), nominal lengths in voxels (S,), stiffness (S,))."""
    nx, ny, nz = shape
    index = {c: i for i, c in enumerate(itertools.product(range(nx), range(ny), range(nz)))}
    offsets = []
    for axis in range(3):
        e = [0, 0, 0]
        e[axis] = 1
        offsets.append((tuple(e), YOUNG * VOXEL))                     # axial
        e2 = [0, 0, 0]
        e2[axis] = 2
        offsets.append((tuple(e2), YOUNG * VOXEL / 2))                # bending
    for a, b in ((0, 1), (0, 2), (1, 2)):
        for sign in (1, -1):
            e = [0, 0, 0]
            e[a], e[b] = 1, sign
            offsets.append((tuple(e), SHEAR * VOXEL))                 # shear
    pairs, lengths, stiffness = [], [], []
    for c, i in index.items():
        for offset, k in offsets:
            n = tuple(ci + oi for ci, oi in zip(c, offset))
            if n in index:
                pairs.append((i, index[n]))
                lengths.append(float(np.linalg.norm(offset)))
                stiffness.append(k)
    return np.array(pairs), np.array(lengths), np.array(stiffness)


def kriegman_shape(shape=LATTICE) -> tuple:
    """Kriegman's array shape (X lateral, Y forward, Z up) of a lattice of ``shape`` (x forward, y lateral, z)."""
    return (shape[1], shape[0], shape[2])


def kriegman_index(shape=LATTICE) -> np.ndarray:
    """(n_voxels,) for each voxel in lattice order, its index in Kriegman's (X, Y, Z) arrays
    (X slowest): voxel (x, y, z) of the lattice is his (X, Y, Z) = (y, x, z)."""
    nx, ny, nz = shape
    return np.array([j * nx * nz + i * nz + k for i, j, k in itertools.product(range(nx), range(ny), range(nz))])


def _n_sizes(shape) -> int:
    X, Y, Z = kriegman_shape(shape)
    return (X - X // 2) * Y * Z


def mirror_index(shape=LATTICE) -> np.ndarray:
    """(n_voxels,) the size gene of each voxel in lattice order.

    Kriegman's voxels (X, Y, Z) and (X' = nX - 1 - X, Y, Z) share one gene, that
    of the one with X >= nX // 2 (``DirectEncoding.enforce_symmetry`` copies it
    onto the other); the genes are those voxels in his order.  In the lattice,
    voxels (x, y, z) and (x, ny - 1 - y, z) share one: the body is symmetric
    about the x-z mid-plane, which holds the direction of travel.
    """
    X, Y, Z = kriegman_shape(shape)
    out = []
    for i, j, k in itertools.product(*(range(n) for n in shape)):
        master = max(j, X - 1 - j)                 # his X of the voxel the gene is written on
        out.append((master - X // 2) * Y * Z + i * Z + k)
    return np.array(out)


def n_genes(encoding: str, shape=LATTICE) -> int:
    if encoding not in ENCODINGS:
        raise ValueError(f"unknown encoding {encoding!r}; use one of {ENCODINGS}")
    n = int(np.prod(shape))
    return (_n_sizes(shape) + n) * (1 if encoding == "evo" else 2)


def rate_groups(encoding: str = "evo", shape=LATTICE) -> list[list[int]]:
    """Kriegman's networks and the mutation-rate group of their genes, for AFPO.

    One list per network, in genotype order ("evo": sizes, phases; "evo-devo":
    start sizes, end sizes, start phases, end phases; ``Evo.py``,
    ``Evo_Devo.py``): for each of its genes, the voxel (in his order) whose
    evolved mutation rate it uses.  A size gene is written on the voxel with
    X >= nX // 2 of its pair, whose rate decides whether it mutates
    (``DirectEncoding.mutate`` draws every voxel, then ``enforce_symmetry``).
    """
    n = int(np.prod(shape))
    X, Y, Z = kriegman_shape(shape)
    sizes = [g + (X // 2) * Y * Z for g in range(_n_sizes(shape))]
    phases = list(range(n))
    n_genes(encoding, shape)
    return [sizes, phases] if encoding == "evo" else [sizes, list(sizes), phases, list(phases)]


def decode(genotypes, encoding: str = "evo", shape=LATTICE) -> dict:
    """Normalised genotypes (n, genes) -> per-voxel start/end sizes and phases, each (n, n_voxels)."""
    g = np.asarray(genotypes, dtype=np.float64)
    if g.ndim == 1:
        g = g[None]
    genes = n_genes(encoding, shape)
    if g.ndim != 2 or g.shape[1] != genes:
        raise ValueError(f"a {encoding!r} voxel genotype has {genes} genes: expected shape (n, {genes}), "
                         f"got {np.shape(genotypes)}")
    if not np.isfinite(g).all():
        raise ValueError("genotype contains NaN or inf")
    if (g < 0).any() or (g > 1).any():
        raise ValueError("normalised genes must lie in [0, 1]")
    v = 2.0 * g - 1.0
    n_sizes = _n_sizes(shape)
    n = int(np.prod(shape))
    mirror, order = mirror_index(shape), kriegman_index(shape)

    def sizes(block):
        return np.maximum(SCALE_BOUNDS[0], 1.0 + GROWTH_AMPLITUDE * block)[:, mirror]

    def phases(block):
        return block[:, order]

    if encoding == "evo":
        s, p = sizes(v[:, :n_sizes]), phases(v[:, n_sizes:])
        return {"size_start": s, "size_end": s, "phase_start": p, "phase_end": p}
    s0, s1 = sizes(v[:, :n_sizes]), sizes(v[:, n_sizes:2 * n_sizes])
    p0, p1 = phases(v[:, 2 * n_sizes:2 * n_sizes + n]), phases(v[:, 2 * n_sizes + n:])
    return {"size_start": s0, "size_end": s1, "phase_start": p0, "phase_end": p1}


def actuation_amplitude(sizes):
    """The pulse amplitude of voxels of size factors ``sizes``, in nominal units:
    0.14 min(1, (s - 0.25) / 0.75) (VXS_Voxel.cpp: the actuation times twice the
    "positive sigmoid" (s - 1) / 0.75 mapped to (0, 1), capped at 0.5)."""
    sizes = np.asarray(sizes, float)
    return ACTUATION * np.minimum(1.0, (sizes - 1.0 + GROWTH_AMPLITUDE) / GROWTH_AMPLITUDE)


def gait_channels(sizes, phases):
    """Per-voxel sizes and phases (n, n_voxels) -> channel offset, amplitude, phase (rad), each (n_voxels, n).

    The scale is offset + amplitude sin(...): the size plus a pulse in nominal
    units (VXS_Voxel.cpp: ``CtrlTempFact*NominalSize + size*NominalSize``).
    """
    sizes, phases = np.asarray(sizes, float), np.asarray(phases, float)
    return sizes.T, actuation_amplitude(sizes).T, (2 * np.pi * phases).T


def prenatal_sizes(sizes, t):
    """The voxels' size factors at time ``t`` < 0.5 s: linear from nominal (1) at 0 to
    ``sizes`` at 0.25 s, then ``sizes`` (VXS_Voxel.cpp, "Prenatal linear development")."""
    c = min(1.0, max(0.0, float(t) / PRENATAL_TIME))
    return 1.0 + c * (np.asarray(sizes, float) - 1.0)


def build_body(morphology=None, sizes=None, shape=LATTICE) -> Body:
    """The lattice resting on the floor, every spring actuated by its two voxels' scales.

    Its channels must hold the voxels' scales (e.g. the sizes, as channel
    offsets): a World built from it without them has rest lengths 0.

    :param sizes: (n_voxels,) size factor of each voxel (1 = nominal), in
        lattice order (x slowest, z fastest).
    """
    m = Morphology.coerce(morphology) if morphology is not None else Morphology()
    n = int(np.prod(shape))
    sizes = np.ones(n) if sizes is None else np.asarray(sizes, dtype=float)
    if sizes.shape != (n,) or not np.isfinite(sizes).all() or (sizes <= 0).any():
        raise ValueError(f"sizes must be {n} finite numbers > 0, got shape {np.shape(sizes)}")
    side = VOXEL * m.size
    centres = np.array(list(itertools.product(*(range(k) for k in shape))), dtype=float)
    positions = (centres + 0.5) * side
    pairs, lengths, stiffness = lattice_springs(shape)
    stiffness = stiffness * m.size * m.stiffness                      # E A / L grows with the side
    rest = lengths * side * 0.5 * (sizes[pairs[:, 0]] + sizes[pairs[:, 1]])
    radius = 0.5 * side * sizes
    positions[:, 2] += radius.max() - positions[:, 2].min()          # bottom layer on the floor
    half_length = 0.5 * lengths * side
    mass = VOXEL_MASS * m.mass
    drag = 2 * GLOBAL_DAMPING * np.sqrt(mass * YOUNG * side * m.stiffness)
    return Body(positions=positions, masses=np.full(n, mass), springs=pairs, rest=rest, drag=np.full(n, drag),
                stiffness=stiffness, muscle_springs=np.arange(len(pairs)), muscle_channels=pairs,
                muscle_rest0=np.zeros(len(pairs)), muscle_gain=np.stack([half_length, half_length], axis=1),
                n_channels=n, track_nodes=np.arange(n), friction=np.full(n, FRICTION), radius=radius)


# --- the simulation ----------------------------------------------------------

SETTLE_STEPS = round(SETTLE_TIME / DT)
PRENATAL_STEPS = round(PRENATAL_TIME / DT)   # the voxels grow from nominal to their size (0.25 s)
EPISODE_STEPS = round(EPISODE_TIME / DT)
GROWTH_STEPS = round(0.01 / DT)      # evo-devo: sizes and phases updated every 10 ms
FRAME_STEPS = round(0.05 / DT)       # a rendered frame every 50 ms (20 fps)
N_VOXELS = int(np.prod(LATTICE))
COMMAND_SPACE = spaces.Box(-1.0, 1.0, (N_VOXELS,), np.float32)
OBS_SIZE = 6 * N_VOXELS + 4


def make_world(morphologies, start_sizes, solver=None) -> World:
    """A World of voxel robots (no motor noise: Kriegman et al. have none), at nominal size.

    Every voxel starts at its nominal size, as Voxelyze's voxels do
    (``ResetVoxel``), channels and contact radii included;
    :func:`run_voxel_gaits` then grows them to ``start_sizes`` over the first
    0.25 s.

    :param start_sizes: (n_bodies, n_voxels) the voxels' genetic size factors
        at the start of the episode, checked here.
    :param solver: a solver name (``"converged"``, the default: for this robot
        :data:`CONVERGED_SOLVER`, 8 substeps of 5 sweeps; ``"paper"``: one 2 ms
        step of 5 sweeps) or :class:`~devoevo_gym.physics.Solver`.
    """
    morphologies = [Morphology.coerce(m) for m in morphologies]
    n = N_VOXELS
    start_sizes = np.asarray(start_sizes, dtype=float)
    if start_sizes.shape != (len(morphologies), n):
        raise ValueError(f"start_sizes must have shape ({len(morphologies)}, {n}), got {start_sizes.shape}")
    bodies = [build_body(m, np.ones(n)) for m in morphologies]
    world = World(bodies, gravity=[GRAVITY * m.gravity for m in morphologies], noise_std=0.0,
                  noise_keys=np.zeros(len(bodies), np.uint64), dt=DT, solver=VoxelRobot.resolve_solver(solver),
                  restitution=0.0, omega=2 * np.pi * FREQUENCY, actuation_step=SETTLE_STEPS,
                  channel_bounds=SCALE_BOUNDS)
    world.set_offsets(np.ones((n, len(bodies))))
    return world


def _set_voxels(world: World, sizes, phases):
    offset, amplitude, phase = gait_channels(sizes, phases)
    world.set_gait(amplitude, phase, offset)


def grow_and_settle(world: World, sizes, phases, half_side, until_step: int = SETTLE_STEPS) -> None:
    """Run a nominal-size world (:func:`make_world`) to ``until_step``: the voxels grow
    linearly from nominal to ``sizes`` over the first 0.25 s, one control step at a time
    (Voxelyze's prenatal development), then hold them.  No actuation before 0.5 s.

    :param sizes, phases: (n_bodies, n_voxels) the genetic sizes and the phases.
    :param half_side: (n_voxels, n_bodies) half the nominal side of each voxel (its
        contact radius at size 1).
    """
    while world.step < min(until_step, PRENATAL_STEPS):
        current = prenatal_sizes(sizes, world.step * DT)
        _set_voxels(world, current, phases)
        world.set_radius(half_side * current.T)
        world.run(1)
    if world.step < until_step:
        _set_voxels(world, sizes, phases)
        world.set_radius(half_side * np.asarray(sizes, float).T)
        world.run(until_step - world.step)


def draw_voxel_robot(world: World, lane: int = 0, width: int = 640, height: int = 400,
                     size_factors=None) -> np.ndarray:
    """An RGB frame of one lane: shaded cubes, scaled and coloured by their actuation.

    :param size_factors: (n_voxels,) each voxel's size without actuation;
        default: the channel offsets (the gait envs' sizes).
    """
    offsets = world.ch_offset[:, lane]
    factors = offsets if size_factors is None else np.asarray(size_factors, dtype=float)
    phase_t = world.omega * max(world.step - 1 - world.actuation_step, 0) * world.dt
    active = world.step > world.actuation_step
    pulse = world.ch_amp[:, lane] * (np.sin(phase_t) * world.ch_cos[:, lane] + np.cos(phase_t) * world.ch_sin[:, lane])
    channel = np.clip(offsets + pulse * active, *world.channel_bounds)          # the voxels' current scales
    scales = np.divide(channel, factors, out=np.ones_like(channel), where=factors > 0) - 1.0
    return rendering.draw_voxels(world.pos[:, :, lane].T, 2 * world.radius[:, lane] * (1 + scales), scales,
                                 width=width, height=height)


def run_voxel_gaits(world: World, genes: dict, on_chunk=None) -> GaitResult:
    """Simulate 10.5 s voxel episodes for every lane; distances in body lengths from 0.5 s.

    :param genes: :func:`decode` output, one row per lane.
    :param on_chunk: called with the world after each chunk (evo-devo updates, tests).
    """
    n = world.n_bodies
    evo_devo = not (np.array_equal(genes["size_start"], genes["size_end"])
                    and np.array_equal(genes["phase_start"], genes["phase_end"]))
    radius_per_size = world.radius[:, :n].copy()                        # half the voxel side, per lane
    grow_and_settle(world, genes["size_start"], genes["phase_start"], radius_per_size)
    # progress along the engine's x axis: Kriegman's finalDistY (see the module docstring)
    x0 = world.centre()[0, :n].copy()
    angle0 = world.track_angle[:n].copy()
    if on_chunk is not None:
        on_chunk(world)
    while world.step < EPISODE_STEPS:
        steps = GROWTH_STEPS if (evo_devo or on_chunk is not None) else EPISODE_STEPS - world.step
        if evo_devo:
            # linear from the start values at 0.5 s to the end values at 10.5 s
            p = (world.step - SETTLE_STEPS) / (EPISODE_STEPS - SETTLE_STEPS)
            sizes = genes["size_start"] + p * (genes["size_end"] - genes["size_start"])
            _set_voxels(world, sizes, genes["phase_start"] + p * (genes["phase_end"] - genes["phase_start"]))
            world.set_radius(radius_per_size * sizes.T)                  # contact follows the size
        world.run(min(steps, EPISODE_STEPS - world.step))
        if on_chunk is not None:
            on_chunk(world)
    return GaitResult.measure(world, x0, angle0, VoxelRobot.metres_per_unit, VoxelRobot.rolling_revolutions)


#: the voxel robot's dynamics: "lattice", one particle a voxel in the shared soft-constraint
#: engine (fast, and not Voxelyze: docs/voxelyze.md, section 9), or "voxelyze", the batched port of
#: Voxelyze's voxels and beams as Kriegman ran it (devoevo_gym.physics.voxelyze: gait by gait
#: within 2e-5 voxels of the real simulator, twice the lattice's cost at adult mass)
MODELS = ("lattice", "voxelyze")
#: each model's dynamics version (Robot.dynamics): the voxelyze port's lane loops vectorise since
#: version 2, with acos and sin within 1-2 ulp of libm's, so that its runs of version 1 are not resumed
DYNAMICS = {"lattice": "1", "voxelyze": "2"}
#: each coefficient's range over which the voxel models are checked (docs/physics/voxel_validation.md
#: for the lattice, docs/voxelyze.md sections 8-12 against the real Voxelyze, at masses 1, 0.25 and
#: 0.1); outside it, the envs warn
VALIDATED_RANGE = {"stiffness": (1.0, 1.0), "mass": (0.1, 1.0), "gravity": (1.0, 1.0)}
#: the voxelyze model's step follows sqrt(mass / stiffness): an episode of more steps than this
#: (~240 adult evaluations; mass ~1.8e-5) is refused, not left to run for hours
MAX_VOXELYZE_STEPS = 10_000_000


def _warn_outside_validated_range(morphology: Morphology) -> None:
    warn_outside_validated_range("voxel robot", morphology, VALIDATED_RANGE,
                                 "docs/physics/voxel_validation.md, docs/voxelyze.md")


def voxelyze_params(morphology):
    """Voxelyze's settings (Kriegman's VXA files) for a morphology: mass scales the density,
    stiffness the Young's modulus, gravity the gravity; size is not developed in his robots."""
    from devoevo_gym.physics import voxelyze

    m = Morphology.coerce(morphology)
    if m.size != 1.0:
        raise ValueError(f"the voxelyze model develops mass, stiffness and gravity, not size (got size {m.size:g})")
    base = voxelyze.VoxelyzeParams()
    return voxelyze.VoxelyzeParams(young=base.young * m.stiffness, gravity=base.gravity * m.gravity,
                                   mass_factor=m.mass)


def run_voxelyze_gaits(morphologies, genes: dict, on_frame=None) -> GaitResult:
    """Kriegman's evaluation on the port of Voxelyze, one lane per morphology and row of ``genes``
    (:func:`decode` output): distance finalDistY / 4 from 0.5 s to 10.5 s, in body lengths.

    :param on_frame: called with the :class:`~devoevo_gym.physics.voxelyze.VoxelyzeWorld` every
        50 ms after settling (one morphology only: each has its own batch)."""
    from devoevo_gym.physics import voxelyze

    evo_devo = not (np.array_equal(genes["size_start"], genes["size_end"])
                    and np.array_equal(genes["phase_start"], genes["phase_end"]))
    order = voxelyze.from_lattice_order
    morphologies = [Morphology.coerce(m) for m in morphologies]
    if on_frame is not None and len(set(morphologies)) > 1:
        raise ValueError("rendering the voxelyze model takes one morphology at a time")
    out = {k: np.zeros(len(morphologies), dtype=bool if k == "finite" else float)
           for k in ("fitness", "distance", "revolutions", "finite")}
    # one batch per morphology: Voxelyze's step follows the mass, and a batch takes one step,
    # so a lane's result must not depend on the morphologies beside it
    for morphology in dict.fromkeys(morphologies):
        lanes = np.array([i for i, m in enumerate(morphologies) if m == morphology])
        part = {k: v[lanes] for k, v in genes.items()}
        final = (dict(final_sizes=order(part["size_end"]).T, final_phases=order(part["phase_end"]).T)
                 if evo_devo else {})
        result = voxelyze.run_evo_gaits(order(part["size_start"]).T, order(part["phase_start"]).T,
                                        params=voxelyze_params(morphology), on_frame=on_frame, **final)
        for k in out:
            out[k][lanes] = result[k]
    return GaitResult(fitness=out["fitness"], distance=out["distance"], revolutions=out["revolutions"],
                      rolled=np.abs(out["revolutions"]) >= VoxelRobot.rolling_revolutions, finite=out["finite"])


def draw_voxelyze_robot(world, lane: int = 0, width: int = 640, height: int = 400) -> np.ndarray:
    """An RGB frame of one lane of a :class:`~devoevo_gym.physics.voxelyze.VoxelyzeWorld`: its
    voxels as turned, scaled cubes, coloured by their actuation (their current side against
    their grown one), in the lattice robot's view (his Y forward is its x)."""
    from devoevo_gym.physics import voxelyze

    swap = [1, 0, 2]                         # Kriegman's (X lateral, Y forward, Z up) -> (x fwd, y, z)
    rotations = world.rotations(lane)[:, swap][:, :, swap]
    side = world.params[0].lattice_dim
    grown = np.float32(world.size0[:, lane] * side)
    scales = world.scale[:, lane] / grown - 1.0 if world.t >= voxelyze.SETTLE_TIME else np.zeros(len(grown))
    return rendering.draw_voxels(world.pos[swap, :, lane].T, world.scale[:, lane], scales, width=width,
                                 height=height, orientations=rotations)


class VoxelRobot(Robot):
    """The voxel robot as its envs see it (:mod:`devoevo_gym.robots.base`); no motor noise.

    :param solver: the lattice model's solver (``"converged"`` means :data:`CONVERGED_SOLVER`).
    :param encoding: the gait genotype, ``"evo"`` or ``"evo-devo"``.
    :param model: its gait dynamics, ``"lattice"`` or ``"voxelyze"`` (:data:`MODELS`;
        ``DevoEvo/VoxelGait-v1`` is registered with ``"voxelyze"``, v0 keeps the lattice); the
        closed-loop env uses the lattice.
    """

    name = "voxel"
    gait_options = ("encoding", "model")
    distance_unit = "body lengths"
    metres_per_unit = BODY_LENGTH
    motor_noise = False
    report = "voxel"
    rolling_revolutions = 2.0
    dt = DT
    settle_steps = SETTLE_STEPS
    episode_steps = EPISODE_STEPS
    render_fps = round(1 / (FRAME_STEPS * DT))
    command_space = COMMAND_SPACE
    observation_size = OBS_SIZE

    @classmethod
    def resolve_solver(cls, spec=None) -> Solver:
        return solver(spec)

    @classmethod
    def gene_groups(cls, encoding=None):
        return rate_groups() if encoding is None else rate_groups(encoding)

    @classmethod
    def dynamics(cls, env_kwargs=None) -> str:
        model = (env_kwargs or {}).get("model", "lattice")
        if model not in DYNAMICS:
            raise ValueError(f"unknown voxel model {model!r}; use one of {MODELS}")
        return DYNAMICS[model]

    def __init__(self, solver=None, encoding: str = "evo", model: str = "lattice"):
        if model not in MODELS:
            raise ValueError(f"unknown voxel model {model!r}; use one of {MODELS}")
        if model == "voxelyze" and self.resolve_solver(solver).settings != CONVERGED_SOLVER.settings:
            raise ValueError("the voxelyze model integrates as Voxelyze does (explicit, DtFrac 0.35 of its "
                             "stable step): solver= other than 'converged' applies to the lattice model only "
                             "(model='lattice')")
        self.genes = n_genes(encoding)
        self.encoding = encoding
        self.model = model
        super().__init__(solver, motor_noise=False)

    @property
    def genotype_space(self) -> spaces.Box:
        return spaces.Box(0.0, 1.0, (self.genes,), np.float32)

    def check_morphology(self, morphology) -> Morphology:
        m = Morphology.coerce(morphology)
        if self.model == "voxelyze":
            steps = EPISODE_TIME / voxelyze_params(m).dt()        # refuses size != 1
            if steps > MAX_VOXELYZE_STEPS:
                raise ValueError(f"{m} takes {steps:.3g} voxelyze steps an episode (an adult takes "
                                 f"{EPISODE_TIME / voxelyze_params(Morphology()).dt():.0f}: the step follows "
                                 f"sqrt(mass / stiffness)); at most {MAX_VOXELYZE_STEPS:.0e} are run")
        return m

    def run_gaits(self, morphologies, genotypes, keys, on_frame=None) -> GaitResult:
        genes = decode(genotypes, self.encoding)
        morphologies = [Morphology.coerce(m) for m in morphologies]
        for m in set(morphologies):             # a generation's lanes share one or a few
            self.check_morphology(m)
            _warn_outside_validated_range(m)
        if self.model == "voxelyze":
            return run_voxelyze_gaits(morphologies, genes, on_frame)
        on_chunk = None
        if on_frame is not None:
            def on_chunk(world):
                if (world.step - SETTLE_STEPS) % FRAME_STEPS == 0:
                    on_frame(world)

        return run_voxel_gaits(make_world(morphologies, genes["size_start"], self.solver), genes, on_chunk)

    def rest_world(self, morphology):
        if self.model == "voxelyze":
            from devoevo_gym.physics import voxelyze

            return voxelyze.VoxelyzeWorld(voxelyze.kriegman_cells(), voxelyze_params(morphology))
        world = make_world([morphology], [np.ones(N_VOXELS)], self.solver)
        _set_voxels(world, np.ones((1, N_VOXELS)), np.zeros((1, N_VOXELS)))
        return world

    def settled_world(self, morphologies, rngs) -> World:
        # deterministic (no motor noise): the RNGs are not drawn from
        world = make_world(morphologies, [np.ones(N_VOXELS)] * len(morphologies), self.solver)
        world.set_offsets(np.ones((N_VOXELS, len(morphologies))))
        world.run(SETTLE_STEPS)
        return world

    def apply_commands(self, world: World, commands: np.ndarray) -> None:
        """Commands (n, 48) in [-1, 1] -> voxel scales 1 +- 0.14 (the gait's amplitude)."""
        world.set_offsets(1.0 + ACTUATION * np.clip(commands, -1.0, 1.0).T)

    def observe(self, world: World, elapsed, angular_velocity) -> np.ndarray:
        """(n_bodies, OBS_SIZE) float32 observations, see VoxelEnv's table."""
        n = world.n_bodies
        rel = world.pos[:, :, :n] - world.centre()[:, None, :n]          # (3, 48, n)
        vel = world.vel[:, :, :n]
        angle = world.track_angle[:n]
        t = (elapsed * DT - SETTLE_TIME) / (EPISODE_TIME - SETTLE_TIME)
        obs = np.concatenate([rel.reshape(-1, n).T, vel.reshape(-1, n).T,
                              np.stack([np.sin(angle), np.cos(angle), angular_velocity,
                                        np.broadcast_to(t, (n,))], axis=1)], axis=1)
        return np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)

    def draw(self, world, lane: int = 0) -> np.ndarray:
        return draw_voxel_robot(world, lane) if isinstance(world, World) else draw_voxelyze_robot(world, lane)

    def draw_closed_loop(self, world: World, lane: int = 0) -> np.ndarray:
        return draw_voxel_robot(world, lane, size_factors=np.ones(N_VOXELS))    # the commands are the scales
