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

from devoevo_gym.morphology import Morphology
from devoevo_gym.physics import Body, Solver
from devoevo_gym.physics.solver import SOLVERS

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
#: (both encodings, mass 1, 0.25, 0.1; python -m benchmarks.physics --voxel-gaits 200), 2-3x
#: the sweeps (8 x 2, 4 x 5, 16 x 1, 8 x 3) pass 2-3 of them.  Its springs never need more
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
