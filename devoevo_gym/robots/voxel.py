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

So far this module builds the passive lattice.  The environments (actuation,
genotype encodings, evo-devo) are still to come.
"""

from __future__ import annotations

import itertools

import numpy as np

from devoevo_gym.morphology import Morphology
from devoevo_gym.physics import Body

VOXEL = 0.01                 # nominal voxel side (m)
YOUNG = 5e6                  # Pa
POISSON = 0.35
SHEAR = YOUNG / (2 * (1 + POISSON))
VOXEL_MASS = 1e-3            # kg, whatever the voxel's size (as in Kriegman et al.)
GRAVITY = 9.81
FRICTION = 1.0               # static; the engine halves it when sliding (0.5, their dynamic value)
LATTICE = (4, 4, 3)          # voxels along x (forward), y, z (up)
# A 1 g voxel on 5e4 N/m springs needs 0.5 ms steps to come to rest with 5
# iterations (at 1 ms the lattice keeps jittering at ~5 mm/s): tested.
DT = 0.0005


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


def build_body(morphology=None, sizes=None, shape=LATTICE) -> Body:
    """The passive lattice, resting on the floor.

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
    rest = lengths * side * 0.5 * (sizes[pairs[:, 0]] + sizes[pairs[:, 1]])
    radius = 0.5 * side * sizes
    positions[:, 2] += radius.max() - positions[:, 2].min()          # bottom layer on the floor
    return Body(positions=positions, masses=np.full(n, VOXEL_MASS * m.mass), springs=pairs, rest=rest,
                stiffness=stiffness, muscle_springs=np.zeros(0, np.int64),
                muscle_channels=np.zeros(0, np.int64), muscle_rest0=np.zeros(0), muscle_gain=np.zeros(0),
                n_channels=0, track_nodes=np.arange(n), friction=np.full(n, FRICTION), radius=radius)
