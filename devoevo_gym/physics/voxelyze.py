"""Voxelyze's voxel-and-beam model, as Kriegman, Cheney & Bongard 2018 ran it, batched.

A re-implementation from the equations (see ``docs/voxelyze.md`` for the model,
its sources and the values evosoro writes), in this package's conventions:
numba, structure of arrays, the batch ``B`` as the last, contiguous axis, every
lane independent of the others (its results do not depend on the batch it is
simulated in).

Each voxel is a rigid body at its centre: position, orientation quaternion,
linear and angular momentum.  Face neighbours are joined by one bond each, an
Euler-Bernoulli beam of the voxels' nominal side ``L`` (axial ``E A / L``,
bending ``12 E I / L^3``, ``6 E I / L^2``, ``2 E I / L``, torsion ``G J / L``)
whose rest length is the mean of the two voxels' current scales: actuation
and growth change rest lengths, never stiffness or mass.  Bond damping works
on the finite-difference rates of the bond's local deformation, "slow"
damping on every voxel's velocity and angular momentum, and the floor pushes
back a penetrating voxel with twice its axial stiffness, damped, with
Voxelyze's static / dynamic friction (a voxel sticks when it is at rest and
the lateral force is below ``mu_s N``, or when dynamic friction would stop it
within the step).  Integration is explicit: one force pass, then symplectic
Euler on momenta, positions and the quaternion, at a fixed step
``dt = dt_frac / (2 pi sqrt(k_max / m))``.

Self-collision is modelled as evosoro runs it (``SelfColEnabled`` 1,
``ColSystem`` 3, ``CollisionHorizon`` 2): surface voxels more than three bonds
apart repel with ``E L`` times their overlap of 0.75 (s1 + s2), from a
candidate list refreshed whenever the fastest voxel has moved half a lattice
step since the last refresh.  Volume effects, plasticity, failure and
Voxelyze's maximum-velocity limit are off in Kriegman's runs and are not
implemented.  Like Voxelyze, the kernel computes in double precision but
rounds each voxel's phases and sizes to float32, which is how Voxelyze stores
them.

Checked against a build of Voxelyze from Kriegman's sources: finalDistY agrees
to 3.3e-6 voxels at worst over 40 random adult evo gaits, to 1.7e-5 over 20 at
mass 0.1 (rolling gaits included), and to 4.7e-6 over 6 evo-devo gaits
(``docs/voxelyze.md``).  The loops over lanes have no branches and no libm
calls (acos and sin are fdlibm's, as selects), so LLVM vectorises them: about
6 us of CPU per lane and step with AVX2, 0.25 s per 10.5 s adult evaluation
(42 149 steps), 2.7-3.1x less than the scalar port of version 0.4.

Data layout (``N`` voxels, ``E`` bonds, ``B`` lanes):

=================  ============  ===============================================
field              shape         meaning
=================  ============  ===============================================
bond_a, bond_b     (E,)          the bond's voxel on its negative / positive side
bond_axis          (E,)          0, 1, 2: the lattice axis the bond lies along
vox_bond           (N, 6)        a voxel's bonds (+x, -x, +y, -y, +z, -z), -1: none
vox_role           (N, 6)        0: the voxel is the bond's ``a``, 1: its ``b``
fixed              (N,)          True: the voxel is clamped at its start pose
lane               (NL, B)       per-lane constants (mass, stiffnesses, ...; see
                                 ``_LANE_FIELDS``)
pos                (3, N, B)     voxel centres (m); axis 2 is up, floor at z = 0
quat               (4, N, B)     orientations (w, x, y, z)
linmom, angmom     (3, N, B)     linear / angular momentum
scale              (N, B)        current side of each voxel (m)
small              (E, B)        True: the bond is in Voxelyze's small-angle mode
last               (9, E, B)     the bond's last local deformation (pos2, angle1,
                                 angle2), for its damping
size0, size1       (N, B)        the voxels' start / end size factors (1 = nominal)
phase0, phase1     (N, B)        start / end actuation phases (cycles)
ext_force          (3, N, B)     external force on each voxel (tests)
col_a, col_b       (P,)          surface-voxel pairs more than 3 bonds apart
col_list           (P, B)        the pairs (indices into col_a) on the lane's
                                 collision list, in the first col_count[b] rows
col_count          (B,)          the length of each lane's list
col_travel         (B,)          max voxel travel (lattice steps) since the last
                                 refresh of the list (inf: refresh now)
col_force          (3, N, B)     the step's collision force on each voxel
=================  ============  ===============================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from devoevo_gym.physics import libm
from devoevo_gym.physics.kernel import _JIT
from devoevo_gym.physics.world import REGISTER_BYTES

# Voxelyze's sine uses the float literal 3.1415926f (VXS_Voxel.cpp)
TWO_PI_F = 2.0 * float(np.float32(3.1415926))
# VX_Sim.cpp / Vec3D.h at Voxelyze's default precision (PREC_MED)
SA_BOND_BEND_RAD = 0.05
SA_BOND_EXT_PERC = 1.30
HYSTERESIS = 1.1
SMALL_ANGLE_RAD = 1.732e-2
SMALL_ANGLE_W = math.cos(SMALL_ANGLE_RAD * 0.5)
SMALLISH_ANGLE_W = math.cos(HYSTERESIS * SMALL_ANGLE_RAD * 0.5)
DISCARD_ANGLE_RAD = 1e-7
W_THRESH_ACOS2SQRT = 0.9988
SLTHRESH_ACOS2SQRT = 1.0 - W_THRESH_ACOS2SQRT * W_THRESH_ACOS2SQRT
PI = 3.14159265358979
COS_PI_DISCARD = math.cos(PI - DISCARD_ANGLE_RAD)

_LANE_FIELDS = ("mass", "inv_mass", "inv_inertia", "side", "young", "a1", "a2", "b1", "b2", "b3",
                "c_a1m", "c_a2i", "c_b1m", "c_b2fm", "c_b3i", "c_mes", "c_ies", "k_floor", "gravity",
                "temp_amp", "cte", "period", "mu_s", "mu_d")
_L = {name: i for i, name in enumerate(_LANE_FIELDS)}


@dataclass(frozen=True)
class VoxelyzeParams:
    """What a VXA file sets (defaults: Kriegman's ``Evo.py`` through evosoro's writer)."""

    lattice_dim: float = 0.01        # Lattice_Dim (m): the voxels' nominal side
    young: float = 5e6               # Elastic_Mod (Pa)
    poisson: float = 0.35            # Poissons_Ratio
    density: float = 1e6             # Density (kg/m^3): a 1 cm voxel weighs 1 kg
    gravity: float = -9.81           # GravAcc (m/s^2) along z
    mu_static: float = 1.0           # uStatic
    mu_dynamic: float = 0.5          # uDynamic
    bond_damping: float = 1.0        # BondDampingZ
    col_damping: float = 0.8         # ColDampingZ (the floor's)
    slow_damping: float = 0.01       # SlowDampingZ
    dt_frac: float = 0.35            # DtFrac
    temp_amplitude: float = 14.0     # TempAmp 39 - TempBase 25
    cte: float = 0.01                # CTE of the muscle material
    temp_period: float = 0.25        # 1 / frequency (4 Hz)
    init_time: float = 0.5           # InitCmTime: no actuation before, prenatal growth to half of it
    min_temp_fact: float = 0.25      # MinTempFact
    growth_amplitude: float = 0.75   # GrowthAmplitude
    growth_start: float = np.inf     # start of the in-life growth window (evo: never)
    growth_time: float = 0.0         # its length (evo-devo: 10 s from 0.5 s)
    floor: bool = True
    self_collisions: bool = True     # SelfColEnabled
    collision_horizon: float = 2.0   # CollisionHorizon
    mass_factor: float = 1.0         # multiplies the density (devo-evo's mass development)

    @property
    def mass(self) -> float:
        return self.density * self.mass_factor * self.lattice_dim ** 3

    def stable_dt(self) -> float:
        """Voxelyze's ``CalcMaxDt``: 1 / (2 pi sqrt(k / m)), k = E A / L of a bond."""
        k = self.young * self.lattice_dim
        return 1.0 / (np.sqrt(k / self.mass) * 2 * 3.1415926)

    def dt(self) -> float:
        return self.dt_frac * self.stable_dt()


def lane_constants(params) -> np.ndarray:
    """(NL, B) per-lane constants of a list of :class:`VoxelyzeParams`."""
    out = np.empty((len(_LANE_FIELDS), len(params)))
    for b, p in enumerate(params):
        L, E, nu = p.lattice_dim, p.young, p.poisson
        m = p.mass
        inertia = m * L * L / 6.0                    # VX_Voxel.cpp: "simple 1D approx"
        first_moment = m * L / 2.0
        G = E / (2 * (1 + nu))
        A, Iy, J = L * L, L ** 4 / 12.0, L * L * (2 * L * L) / 12.0
        a1, a2 = E * A / L, G * J / L
        b1, b2, b3 = 12 * E * Iy / L ** 3, 6 * E * Iy / L ** 2, 2 * E * Iy / L
        values = dict(mass=m, inv_mass=1.0 / m, inv_inertia=1.0 / inertia, side=L, young=E, a1=a1, a2=a2,
                      b1=b1, b2=b2, b3=b3, c_a1m=2 * np.sqrt(a1 * m), c_a2i=2 * np.sqrt(a2 * inertia),
                      c_b1m=2 * np.sqrt(b1 * m), c_b2fm=2 * np.sqrt(b2 * first_moment),
                      c_b3i=2 * np.sqrt(b3 * inertia), c_mes=2 * np.sqrt(m * E * L),
                      c_ies=2 * np.sqrt(inertia * E * L ** 3), k_floor=2 * E * L, gravity=p.gravity,
                      temp_amp=p.temp_amplitude, cte=p.cte, period=p.temp_period, mu_s=p.mu_static,
                      mu_d=p.mu_dynamic)
        for name, i in _L.items():
            out[i, b] = values[name]
    return out


# ---------------------------------------------------------------------------
# scalar helpers, inlined into the lane loops.  They have no branches (every
# condition is a select), so that LLVM vectorises the loops over lanes.
# ---------------------------------------------------------------------------

# fdlibm's e_asin.c: asin(s) = s + s R(s^2) on [0, 1/2], R a rational approximation
_PS = (1.66666666666666657415e-01, -3.25565818622400915405e-01, 2.01212532134862925881e-01,
       -4.00555345006794114027e-02, 7.91534994289814532176e-04, 3.47933107596021167570e-05)
_QS = (-2.40339491173441421878e+00, 2.02094576023350569471e+00, -6.88283971605453293030e-01,
       7.70381505559019352791e-02)
_PIO2 = 1.57079632679489661923
_PI = 3.14159265358979323846
_SQRT2 = 1.41421356237309504880
_SPLIT = 134217729.0                     # 2^27 + 1: Veltkamp's split of a double into two halves


@njit(cache=True, inline="always")
def _asin_r(z):
    """fdlibm's R(z) = (asin(sqrt z) - sqrt z) / sqrt z, for z in [0, 1/4]."""
    p = z * (_PS[0] + z * (_PS[1] + z * (_PS[2] + z * (_PS[3] + z * (_PS[4] + z * _PS[5])))))
    q = 1.0 + z * (_QS[0] + z * (_QS[1] + z * (_QS[2] + z * _QS[3])))
    return p / q

# fdlibm's k_sin.c, k_cos.c and the medium-range Cody-Waite reduction of e_rem_pio2.c
_SIN = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
        2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_COS = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
        -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)
_INV_PIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e+00     # the first 33 bits of pi / 2
_PIO2_2 = 6.07710050630396597660e-11     # the next 33
_PIO2_2T = 2.02226624879595063154e-21    # pi / 2 - _PIO2_1 - _PIO2_2


@njit(cache=True, inline="always")
def _sin(x):
    """sin(x) for |x| < 1e5, within 1 ulp (fdlibm's kernels, the quadrant as a select).

    Like :func:`_rotvec`'s acos, a libm call would keep the voxel loop scalar.
    """
    fn = np.floor(x * _INV_PIO2 + 0.5)
    y = ((x - fn * _PIO2_1) - fn * _PIO2_2) - fn * _PIO2_2T          # in [-pi/4, pi/4]
    z = y * y
    s = y + (z * y) * (_SIN[0] + z * (_SIN[1] + z * (_SIN[2] + z * (_SIN[3] + z * (_SIN[4] + z * _SIN[5])))))
    r = z * (_COS[0] + z * (_COS[1] + z * (_COS[2] + z * (_COS[3] + z * (_COS[4] + z * _COS[5])))))
    t = 0.25 * abs(y) * _SPLIT
    qx = 0.0 if abs(y) < 0.3 else t - (t - 0.25 * abs(y))         # |y| / 4 to 26 bits: 1 - qx is exact
    c = (1.0 - qx) - ((0.5 * z - qx) - z * r)
    quadrant = fn - 4.0 * np.floor(fn * 0.25)
    return s if quadrant == 0.0 else (c if quadrant == 1.0 else (-s if quadrant == 2.0 else -c))


@njit(cache=True, inline="always")
def _rot_inv(w, x, y, z, fx, fy, fz):
    """Rotate (fx, fy, fz) by the inverse of the unit quaternion (w, x, y, z) (Vec3D.h RotateVec3DInv)."""
    tw = x * fx + y * fy + z * fz
    tx = w * fx - y * fz + z * fy
    ty = w * fy + x * fz - z * fx
    tz = w * fz - x * fy + y * fx
    return (tw * x + tx * w + ty * z - tz * y, tw * y - tx * z + ty * w + tz * x, tw * z + tx * y - ty * x + tz * w)


@njit(cache=True, inline="always")
def _qmul(aw, ax, ay, az, bw, bx, by, bz):
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


@njit(cache=True, inline="always")
def _rotvec(w, x, y, z):
    """Rotation vector (axis * angle) of a unit quaternion (Vec3D.h ToRotationVector).

    Voxelyze scales (x, y, z) by f = 2 acos(w) / sqrt(1 - w^2), or by its approximation
    2 sqrt((2 - 2 w) / (1 - w^2)) = 2 sqrt 2 / sqrt(1 + w) below 5.6 degrees.  Here acos is
    fdlibm's asin in its three ranges, with u = sqrt(1 + w) and v = sqrt(1 - w), so that
    sqrt(1 - w^2) = u v cancels against the asin's sqrt: two square roots and two divisions,
    no libm call, no branch (a call would keep the lane loop scalar).
    """
    wc = w if w < 1.0 else 1.0
    u = np.sqrt(1.0 + wc)
    v = np.sqrt(1.0 - wc)
    aw = abs(wc)
    zr = wc * wc if aw < 0.5 else 0.5 - 0.5 * aw
    r = _asin_r(zr)
    sl = 1.0 - w * w
    near = sl < SLTHRESH_ACOS2SQRT
    # w >= 1/2: acos = 2 asin(v / sqrt 2), so f = 2 sqrt 2 (1 + r) / u; near 1, Voxelyze's 2 sqrt 2 / u
    # |w| < 1/2: acos = pi / 2 - asin w, so f = 2 acos / (u v); w <= -1/2: acos = pi - 2 asin(u / sqrt 2).
    # The two cases select their numerator and denominator, and share one division.
    angle = _PIO2 - (wc + wc * r) if aw < 0.5 else _PI - _SQRT2 * u * (1.0 + r)
    by_u = near | (wc >= 0.5)
    f = ((2.0 * _SQRT2 * (1.0 if near else 1.0 + r)) if by_u else 2.0 * angle) / (u if by_u else u * v)
    zero = sl <= 0.0
    return (0.0 if zero else x * f), (0.0 if zero else y * f), (0.0 if zero else z * f)


@njit(cache=True, inline="always")
def _to_pos_x(px, py, pz):
    """The quaternion that turns (px, py, pz) onto +x (Vec3D.h FromAngleToPosX).

    Voxelyze takes theta = acos(n_x) of the unit vector n and builds the quaternion from
    cos(theta / 2), sin(theta / 2) and the axis (0, n_z, -n_y) / |(n_y, n_z)|.  The same
    quaternion without trigonometry: w = cos(theta / 2) = sqrt((1 + n_x) / 2) and
    sin(theta / 2) / |(n_y, n_z)| = 1 / (2 w).
    """
    yx = py / px
    zx = pz / px
    ys = 0.5 * zx                            # the small-angle form
    zs = -0.5 * yx
    ws = 1.0 + 0.5 * (-ys * ys - zs * zs)
    inv_n = 1.0 / np.sqrt(px * px + py * py + pz * pz)
    nx = px * inv_n
    w = np.sqrt(0.5 * (1.0 + nx))
    h = 0.5 / w
    yl = pz * inv_n * h
    zl = -py * inv_n * h
    zero = (px == 0.0) & (py == 0.0) & (pz == 0.0)
    small = (-SMALL_ANGLE_RAD < yx) & (yx < SMALL_ANGLE_RAD) & (-SMALL_ANGLE_RAD < zx) & (zx < SMALL_ANGLE_RAD)
    flip = nx < COS_PI_DISCARD               # theta > pi - DISCARD_ANGLE_RAD: half a turn about y
    rw = 1.0 if zero else (ws if small else (0.0 if flip else w))
    ry = 0.0 if zero else (ys if small else (1.0 if flip else yl))
    rz = 0.0 if zero else (zs if small else (0.0 if flip else zl))
    return rw, 0.0, ry, rz


@njit(cache=True, inline="always")
def _bond_frame(axis):
    """Voxelyze's ToXDirBond for a bond along ``axis``, as a signed permutation of the world axes:
    the bond's local (x, y, z) are world (i0, sy i1, sz i2), and ToOrigDirBond is its transpose."""
    i1 = 0 if axis == 1 else 1
    i2 = 0 if axis == 2 else 2
    sy = -1.0 if axis == 1 else 1.0
    sz = -1.0 if axis == 2 else 1.0
    return axis, i1, i2, sy, sz


# ---------------------------------------------------------------------------
# the bond pass
# ---------------------------------------------------------------------------

@njit(cache=True, inline="always")
def _bond_geometry(e, b, ia, ib, i0, i1, i2, sy, sz, pos, quat, scale, small):
    """The bond's local deformation (CVXS_BondInternal::CalcLinForce, first half).

    Returns (is_small, changed, p2x, p2y, p2z, a1x, a1y, a1z, a2x, a2y, a2z, rw, rx, ry, rz):
    the bond's small-angle mode and whether it switched this step, the deformation and the
    rotation TotalRot from world (in the bond's +x frame) to the bond's local frame.  Both
    modes are computed and one is selected (they share the second voxel's rotation vector).
    """
    dx = pos[i0, ib, b] - pos[i0, ia, b]
    dy = sy * (pos[i1, ib, b] - pos[i1, ia, b])
    dz = sz * (pos[i2, ib, b] - pos[i2, ia, b])
    w1 = quat[0, ia, b]
    x1 = quat[1 + i0, ia, b]
    y1 = sy * quat[1 + i1, ia, b]
    z1 = sz * quat[1 + i2, ia, b]
    w2 = quat[0, ib, b]
    x2 = quat[1 + i0, ib, b]
    y2 = sy * quat[1 + i1, ib, b]
    z2 = sz * quat[1 + i2, ib, b]
    px, py, pz = _rot_inv(w1, x1, y1, z1, dx, dy, dz)
    nw, nx, ny, nz = _qmul(w1, -x1, -y1, -z1, w2, x2, y2, z2)
    nominal = (scale[ia, b] + scale[ib, b]) * 0.5
    turn = (abs(pz) + abs(py)) / px
    extend = px / nominal
    was_small = small[e, b]
    to_small = (nw > SMALL_ANGLE_W) & (turn < SA_BOND_BEND_RAD) & (extend < SA_BOND_EXT_PERC)
    to_large = ((not nw > SMALLISH_ANGLE_W) | (turn > HYSTERESIS * SA_BOND_BEND_RAD)
                | (extend > HYSTERESIS * SA_BOND_EXT_PERC))
    is_small = (was_small & (not to_large)) | ((not was_small) & to_small)
    qw, qx, qy, qz = _to_pos_x(px, py, pz)                    # large-angle mode
    lw, lx, ly, lz = _qmul(qw, qx, qy, qz, w1, -x1, -y1, -z1)
    length = np.sqrt(dx * dx + dy * dy + dz * dz)
    l1x, l1y, l1z = _rotvec(qw, qx, qy, qz)
    tw, tx, ty, tz = _qmul(lw, lx, ly, lz, w2, x2, y2, z2)
    # the second voxel's angle: of the relative rotation in the small-angle mode, of TotalRot's
    # in the large; the mode selects the quaternion, and one rotation vector serves both
    a2x, a2y, a2z = _rotvec(nw if is_small else tw, nx if is_small else tx, ny if is_small else ty,
                            nz if is_small else tz)
    if is_small:
        return (True, not was_small, px - nominal, py, pz, 0.0, 0.0, 0.0, a2x, a2y, a2z,
                w1, -x1, -y1, -z1)
    return False, was_small, length - nominal, 0.0, 0.0, l1x, l1y, l1z, a2x, a2y, a2z, lw, lx, ly, lz


@njit(**_JIT)
def _bond_pass(bond_a, bond_b, bond_axis, lane, pos, quat, scale, small, last, force, m1, m2, dt, bond_z):
    n_bonds = bond_a.shape[0]
    B = pos.shape[2]
    inv_dt = 1.0 / dt
    z = 0.5 * bond_z
    zm = 0.5 * z
    for e in range(n_bonds):
        ia = bond_a[e]
        ib = bond_b[e]
        i0, i1, i2, sy, sz = _bond_frame(bond_axis[e])
        for b in range(B):
            (is_small, changed, p2x, p2y, p2z, a1x, a1y, a1z, a2x, a2y, a2z,
             rw, rx, ry, rz) = _bond_geometry(e, b, ia, ib, i0, i1, i2, sy, sz, pos, quat, scale, small)
            small[e, b] = is_small
            L = lane[3, b]
            a2 = lane[6, b]
            b1 = lane[7, b]
            b2 = lane[8, b]
            b3 = lane[9, b]
            stress = lane[4, b] * (p2x / L)               # linear material, CSArea = L^2
            fx = stress * (L * L + L * L) / 2.0
            fy = b1 * p2y - b2 * (a1z + a2z)
            fz = b1 * p2z + b2 * (a1y + a2y)
            m1x = a2 * (a1x - a2x)
            m1y = b2 * p2z + b3 * (2.0 * a1y + a2y)
            m1z = -b2 * p2y + b3 * (2.0 * a1z + a2z)
            m2x = a2 * (a2x - a1x)
            m2y = b2 * p2z + b3 * (a1y + 2.0 * a2y)
            m2z = -b2 * p2y + b3 * (a1z + 2.0 * a2z)
            # AddDampForces, unless the mode switched; it keeps this step's deformation for the next
            o0 = last[0, e, b]
            o1 = last[1, e, b]
            o2 = last[2, e, b]
            o3 = last[3, e, b]
            o4 = last[4, e, b]
            o5 = last[5, e, b]
            o6 = last[6, e, b]
            o7 = last[7, e, b]
            o8 = last[8, e, b]
            if not changed:
                vx = (p2x - o0) * inv_dt
                vy = (p2y - o1) * inv_dt
                vz = (p2z - o2) * inv_dt
                w1x = (a1x - o3) * inv_dt
                w1y = (a1y - o4) * inv_dt
                w1z = (a1z - o5) * inv_dt
                w2x = (a2x - o6) * inv_dt
                w2y = (a2y - o7) * inv_dt
                w2z = (a2z - o8) * inv_dt
                c_a1m = lane[10, b]
                c_a2i = lane[11, b]
                c_b1m = lane[12, b]
                c_b2fm = lane[13, b]
                c_b3i = lane[14, b]
                fx += z * (c_a1m * vx)
                fy += z * (c_b1m * vy - c_b2fm * (w1z + w2z))
                fz += z * (c_b1m * vz + c_b2fm * (w1y + w2y))
                m1x += zm * (-c_a2i * (w2x - w1x))
                m1y += zm * (c_b2fm * vz + c_b3i * (2.0 * w1y + w2y))
                m1z += zm * (-c_b2fm * vy + c_b3i * (2.0 * w1z + w2z))
                m2x += zm * (c_a2i * (w2x - w1x))
                m2y += zm * (c_b2fm * vz + c_b3i * (w1y + 2.0 * w2y))
                m2z += zm * (-c_b2fm * vy + c_b3i * (w1z + 2.0 * w2z))
            last[0, e, b] = o0 if changed else p2x
            last[1, e, b] = o1 if changed else p2y
            last[2, e, b] = o2 if changed else p2z
            last[3, e, b] = o3 if changed else a1x
            last[4, e, b] = o4 if changed else a1y
            last[5, e, b] = o5 if changed else a1z
            last[6, e, b] = o6 if changed else a2x
            last[7, e, b] = o7 if changed else a2y
            last[8, e, b] = o8 if changed else a2z
            # back to world: TotalRot^-1, then the bond's original orientation
            fx, fy, fz = _rot_inv(rw, rx, ry, rz, fx, fy, fz)
            m1x, m1y, m1z = _rot_inv(rw, rx, ry, rz, m1x, m1y, m1z)
            m2x, m2y, m2z = _rot_inv(rw, rx, ry, rz, m2x, m2y, m2z)
            force[i0, e, b] = fx
            force[i1, e, b] = sy * fy
            force[i2, e, b] = sz * fz
            m1[i0, e, b] = m1x
            m1[i1, e, b] = sy * m1y
            m1[i2, e, b] = sz * m1z
            m2[i0, e, b] = m2x
            m2[i1, e, b] = sy * m2y
            m2[i2, e, b] = sz * m2z


# ---------------------------------------------------------------------------
# self-collision (CVX_Sim::UpdateCollisions, CalcL1Bonds; CVXS_BondCollision::CalcContactForce)
# ---------------------------------------------------------------------------

@njit(**_JIT)
def _collision_pass(col_a, col_b, col_list, col_count, col_travel, lane, pos, linmom, scale, col_force, dt,
                    horizon, vmax2):
    """Self-collision forces; ``vmax2`` (B,) is scratch.  Each lane keeps its own list of the
    candidate pairs in reach (``col_list[:col_count[b], b]``, in the order of ``col_a``)."""
    N = pos.shape[1]
    B = pos.shape[2]
    # the list is refreshed when the fastest voxel has travelled (horizon - 1) / 2 lattice steps
    for b in range(B):
        vmax2[b] = 0.0
    for i in range(N):
        for b in range(B):
            inv_m = lane[1, b]
            vx = linmom[0, i, b] * inv_m
            vy = linmom[1, i, b] * inv_m
            vz = linmom[2, i, b] * inv_m
            v2 = vx * vx + vy * vy + vz * vz
            vmax2[b] = v2 if v2 > vmax2[b] else vmax2[b]
    for b in range(B):
        col_travel[b] += abs(np.sqrt(vmax2[b]) * dt / lane[3, b])
    for i in range(N):
        for b in range(B):
            col_force[0, i, b] = 0.0
            col_force[1, i, b] = 0.0
            col_force[2, i, b] = 0.0
    for b in range(B):
        if col_travel[b] > (horizon - 1.0) / 2.0:
            col_travel[b] = 0.0
            filt = horizon * 1.5 * lane[3, b]
            n = 0
            for k in range(col_a.shape[0]):
                ia = col_a[k]
                ib = col_b[k]
                dx = pos[0, ia, b] - pos[0, ib, b]
                dy = pos[1, ia, b] - pos[1, ib, b]
                dz = pos[2, ia, b] - pos[2, ib, b]
                d2 = dx * dx + dy * dy + dz * dz
                act = horizon * (scale[ia, b] + scale[ia, b]) * 0.5     # (sic: voxel a's scale twice)
                if d2 < filt * filt and d2 < act * act:
                    col_list[n, b] = k
                    n += 1
            col_count[b] = n
        a1 = lane[5, b]
        for n in range(col_count[b]):
            k = col_list[n, b]
            ia = col_a[k]
            ib = col_b[k]
            dx = pos[0, ib, b] - pos[0, ia, b]
            dy = pos[1, ib, b] - pos[1, ia, b]
            dz = pos[2, ib, b] - pos[2, ia, b]
            d = np.sqrt(dx * dx + dy * dy + dz * dz)
            overlap = (scale[ia, b] + scale[ib, b]) * 0.75 - d
            if overlap > 0.0:
                f = a1 * overlap / d
                col_force[0, ib, b] += dx * f
                col_force[1, ib, b] += dy * f
                col_force[2, ib, b] += dz * f
                col_force[0, ia, b] -= dx * f
                col_force[1, ia, b] -= dy * f
                col_force[2, ia, b] -= dz * f


# ---------------------------------------------------------------------------
# the voxel pass (CVXS_Voxel::EulerStep)
# ---------------------------------------------------------------------------

@njit(**_JIT)
def _voxel_pass(vox_bond, vox_role, fixed, lane, pos, quat, linmom, angmom, scale, force, m1, m2, ext_force,
                col_force, size0, size1, phase0, phase1, t, dt, slow_z, col_z, floor, init_time, min_temp_fact,
                growth_amp, growth_start, growth_time, acc):
    """Every voxel of every lane: forces, floor and friction, symplectic Euler, then its scale.

    ``acc`` (6, B) is scratch for the sums of a voxel's bond forces and moments.  The loops over
    lanes have no branches (the floor's cases are selects), so that LLVM vectorises them.
    """
    N = pos.shape[1]
    B = pos.shape[2]
    # prenatal development: nominal at 0, the start size at half the settling time
    c_pre = 1.0 if t >= 0.5 * init_time else 2.0 * t / init_time
    k_dev = 0.0
    if t >= growth_start and growth_time > 0.0:
        te = t if t <= growth_start + growth_time else growth_start + growth_time
        k_dev = (te - growth_start) / growth_time
    actuate = t >= init_time
    for i in range(N):
        if not fixed[i]:
            # slow damping, then the voxel's bonds (each pushes its a voxel forward, b back)
            for b in range(B):
                c_mes = lane[15, b]
                acc[0, b] = -slow_z * (linmom[0, i, b] * lane[1, b]) * c_mes
                acc[1, b] = -slow_z * (linmom[1, i, b] * lane[1, b]) * c_mes
                acc[2, b] = -slow_z * (linmom[2, i, b] * lane[1, b]) * c_mes
                acc[3, b] = 0.0
                acc[4, b] = 0.0
                acc[5, b] = 0.0
            for j in range(6):
                e = vox_bond[i, j]
                if e < 0:
                    continue
                if vox_role[i, j] == 1:
                    for b in range(B):
                        acc[0, b] -= force[0, e, b]
                        acc[1, b] -= force[1, e, b]
                        acc[2, b] -= force[2, e, b]
                        acc[3, b] -= m2[0, e, b]
                        acc[4, b] -= m2[1, e, b]
                        acc[5, b] -= m2[2, e, b]
                else:
                    for b in range(B):
                        acc[0, b] += force[0, e, b]
                        acc[1, b] += force[1, e, b]
                        acc[2, b] += force[2, e, b]
                        acc[3, b] -= m1[0, e, b]
                        acc[4, b] -= m1[1, e, b]
                        acc[5, b] -= m1[2, e, b]
            for b in range(B):
                m = lane[0, b]
                inv_m = lane[1, b]
                inv_i = lane[2, b]
                c_mes = lane[15, b]
                vx = linmom[0, i, b] * inv_m
                vy = linmom[1, i, b] * inv_m
                vz = linmom[2, i, b] * inv_m
                fx = acc[0, b] + col_force[0, i, b]
                fy = acc[1, b] + col_force[1, i, b]
                fz = acc[2, b] + col_force[2, i, b]
                fz += m * lane[18, b]
                fx += ext_force[0, i, b]
                fy += ext_force[1, i, b]
                fz += ext_force[2, i, b]
                # CalcFloorEffect: a penetrating voxel is pushed up, damped, and sticks (its lateral
                # force cancelled) at rest below mu_s N, or where dynamic friction would stop it
                # within the step (then its lateral momentum is zeroed); otherwise it slides
                pen = 0.5 * scale[i, b] - pos[2, i, b]
                touching = floor & (pen > 0.0)
                normal = lane[17, b] * pen
                ffz = normal - col_z * c_mes * vz
                surface_vel = np.sqrt(vx * vx + vy * vy)
                surface_force = np.sqrt(fx * fx + fy * fy)
                d_fric = lane[23, b] * normal
                at_rest = (vx == 0.0) & (vy == 0.0)
                slides = d_fric * dt < m * surface_vel
                sliding = touching & (not at_rest) & slides
                stopped = touching & (not at_rest) & (not slides)
                static = (touching & at_rest & (surface_force < lane[22, b] * normal)) | stopped
                ffx = -vx / surface_vel * d_fric if sliding else 0.0
                ffy = -vy / surface_vel * d_fric if sliding else 0.0
                fx = fx + ffx if touching else fx
                fy = fy + ffy if touching else fy
                fz = fz + ffz if touching else fz
                fx = 0.0 if static else fx
                fy = 0.0 if static else fy
                lx = (0.0 if stopped else linmom[0, i, b]) + fx * dt
                ly = (0.0 if stopped else linmom[1, i, b]) + fy * dt
                lz = linmom[2, i, b] + fz * dt
                linmom[0, i, b] = lx
                linmom[1, i, b] = ly
                linmom[2, i, b] = lz
                pos[0, i, b] += lx * (dt * inv_m)
                pos[1, i, b] += ly * (dt * inv_m)
                pos[2, i, b] += lz * (dt * inv_m)
                fact = 1.0 - 10.0 * slow_z * inv_i * lane[16, b] * dt
                ax = (angmom[0, i, b] + acc[3, b] * dt) * fact
                ay = (angmom[1, i, b] + acc[4, b] * dt) * fact
                az = (angmom[2, i, b] + acc[5, b] * dt) * fact
                angmom[0, i, b] = ax
                angmom[1, i, b] = ay
                angmom[2, i, b] = az
                wx = ax * inv_i
                wy = ay * inv_i
                wz = az * inv_i
                qw = quat[0, i, b]
                qx = quat[1, i, b]
                qy = quat[2, i, b]
                qz = quat[3, i, b]
                sw, sx, sy, sz = _qmul(0.0, wx, wy, wz, qw, qx, qy, qz)
                qw += 0.5 * sw * dt
                qx += 0.5 * sx * dt
                qy += 0.5 * sy * dt
                qz += 0.5 * sz * dt
                n = np.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
                li = 1.0 / n
                unit = n != 0.0
                qw = qw * li if unit else qw
                qx = qx * li if unit else qx
                qy = qy * li if unit else qy
                qz = qz * li if unit else qz
                snap = qw >= 1.0
                quat[0, i, b] = 1.0 if snap else qw
                quat[1, i, b] = 0.0 if snap else qx
                quat[2, i, b] = 0.0 if snap else qy
                quat[3, i, b] = 0.0 if snap else qz
        # the voxel's scale: prenatal growth, in-life development, actuation, limits.  Voxelyze
        # keeps a voxel's start and end sizes (in m), phases and current size in float32
        # members (VXS_Voxel.h): rounded alike here, or chaotic gaits drift from its runs.
        for b in range(B):
            L = lane[3, b]
            s0 = np.float32(size0[i, b] * L)
            s1 = np.float32(size1[i, b] * L)
            pre = c_pre * (s0 / L - 1.0)
            dev = k_dev * (np.float32(s1 / s0) - 1.0)
            grown = (1.0 + pre) * (1.0 + dev)
            ctrl = 0.0
            if actuate:
                ph0 = np.float32(phase0[i, b])
                ph = ph0 + k_dev * np.float32(np.float32(phase1[i, b]) - ph0)
                ctrl = (lane[19, b] * _sin(TWO_PI_F * (t / lane[21, b] + ph))) * lane[20, b]
                current = np.float32(grown * L)
                sig = ((current / L - 1.0) / growth_amp + 1.0) * 0.5      # "adjust actuation relative to size"
                ctrl = ctrl * (0.5 if sig > 0.5 else sig) * 2.0
            new = ctrl * L + grown * L
            last_s = scale[i, b]
            shrink_limit = (new < last_s) & (new < min_temp_fact * L)
            new = last_s if shrink_limit else new
            grow_limit = (new > last_s) & (new > (1.0 + growth_amp) * L)
            scale[i, b] = last_s if grow_limit else new


@njit(cache=True, nogil=True, error_model="numpy")
def _run(n_steps, t, dt, bond_a, bond_b, bond_axis, vox_bond, vox_role, fixed, lane, pos, quat, linmom, angmom,
         scale, small, last, force, m1, m2, ext_force, col_a, col_b, col_list, col_count, col_travel, col_force,
         collisions, horizon, size0, size1, phase0, phase1, bond_z, slow_z, col_z, floor,
         init_time, min_temp_fact, growth_amp, growth_start, growth_time):
    acc = np.empty((6, pos.shape[2]))
    vmax2 = np.empty(pos.shape[2])
    for _ in range(n_steps):
        if collisions:
            _collision_pass(col_a, col_b, col_list, col_count, col_travel, lane, pos, linmom, scale, col_force, dt,
                            horizon, vmax2)
        _bond_pass(bond_a, bond_b, bond_axis, lane, pos, quat, scale, small, last, force, m1, m2, dt, bond_z)
        _voxel_pass(vox_bond, vox_role, fixed, lane, pos, quat, linmom, angmom, scale, force, m1, m2, ext_force,
                    col_force, size0, size1, phase0, phase1, t, dt, slow_z, col_z, floor, init_time, min_temp_fact,
                    growth_amp, growth_start, growth_time, acc)
        t += dt
    return t


@njit(cache=True, nogil=True, error_model="numpy")
def _strain_energy(bond_a, bond_b, bond_axis, lane, pos, quat, scale, small, out):
    """(B,) elastic energy of the bonds at the current state (CVXS_Bond::CalcStrainEnergy)."""
    B = pos.shape[2]
    for b in range(B):
        out[b] = 0.0
    for e in range(bond_a.shape[0]):
        i0, i1, i2, sy, sz = _bond_frame(bond_axis[e])
        for b in range(B):
            (_, _, p2x, p2y, p2z, a1x, a1y, a1z, a2x, a2y, a2z,
             _, _, _, _) = _bond_geometry(e, b, bond_a[e], bond_b[e], i0, i1, i2, sy, sz, pos, quat, scale, small)
            L = lane[3, b]
            a1 = lane[5, b]
            a2 = lane[6, b]
            b2 = lane[8, b]
            b3 = lane[9, b]
            fx = lane[4, b] * (p2x / L) * L * L
            m1x = a2 * (a1x - a2x)
            m1y = b2 * p2z + b3 * (2.0 * a1y + a2y)
            m1z = -b2 * p2y + b3 * (2.0 * a1z + a2z)
            m2y = b2 * p2z + b3 * (a1y + 2.0 * a2y)
            m2z = -b2 * p2y + b3 * (a1z + 2.0 * a2z)
            out[b] += (fx * fx / (2.0 * a1) + m1x * m1x / (2.0 * a2)
                       + (m1z * m1z - m1z * m2z + m2z * m2z) / (3.0 * b3)
                       + (m1y * m1y - m1y * m2y + m2y * m2y) / (3.0 * b3))


# ---------------------------------------------------------------------------
# Python side
# ---------------------------------------------------------------------------

def lattice_bonds(cells):
    """Bonds of a set of lattice cells (K, 3) ints: (bond_a, bond_b, bond_axis, vox_bond, vox_role).

    As ``CVX_Sim::Import``: every voxel bonds to its +x, +y, +z neighbours.
    """
    cells = np.asarray(cells, dtype=np.int64)
    index = {tuple(c): i for i, c in enumerate(cells)}
    a, b, axis = [], [], []
    for i, c in enumerate(cells):
        for ax in range(3):
            n = list(c)
            n[ax] += 1
            j = index.get(tuple(n))
            if j is not None:
                a.append(i)
                b.append(j)
                axis.append(ax)
    vox_bond = -np.ones((len(cells), 6), dtype=np.int64)
    vox_role = np.zeros((len(cells), 6), dtype=np.int64)
    for e, (i, j, ax) in enumerate(zip(a, b, axis)):
        vox_bond[i, 2 * ax] = e           # the +axis bond of voxel i
        vox_bond[j, 2 * ax + 1] = e       # the -axis bond of voxel j
        vox_role[j, 2 * ax + 1] = 1
    return (np.array(a, dtype=np.int64), np.array(b, dtype=np.int64), np.array(axis, dtype=np.int64),
            vox_bond, vox_role)


def collision_pairs(vox_bond, bond_a, bond_b, hops=3):
    """Candidate self-collision pairs (a < b): surface voxels (a missing face bond) more than
    ``hops`` bonds apart (``CVX_Voxel::CalcNearby`` with 1.5 x CollisionHorizon hops)."""
    N = len(vox_bond)
    nbrs = [[] for _ in range(N)]
    for i, j in zip(bond_a, bond_b):
        nbrs[i].append(j)
        nbrs[j].append(i)
    surface = [i for i in range(N) if (vox_bond[i] < 0).any()]
    pairs = []
    for i in surface:
        near = {i}
        frontier = [i]
        for _ in range(hops):
            frontier = [n for f in frontier for n in nbrs[f] if n not in near]
            near.update(frontier)
        pairs.extend((i, j) for j in surface if j > i and j not in near)
    pairs = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    return np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1])


def voxel_mean(values) -> np.ndarray:
    """Mean over the voxel axis of (..., N, B) values, summed voxel by voxel: numpy's own mean
    sums a strided axis in an order that depends on B, and a lane's result must not."""
    total = np.zeros(values.shape[:-2] + values.shape[-1:])
    for i in range(values.shape[-2]):
        total += values[..., i, :]
    return total / values.shape[-2]


class VoxelyzeWorld:
    """B lanes of one lattice shape, each with its own :class:`VoxelyzeParams` and genes.

    Voxel ``i`` starts at ``(cell_i + 0.5) * lattice_dim`` (Voxelyze's nominal positions:
    the bottom layer's centres at half a voxel, on the floor), at rest, at nominal size.

    :param cells: (N, 3) lattice cells of the voxels (axis 2 up).
    :param params: one :class:`VoxelyzeParams` per lane, or one for all (then ``n_lanes``).
    :param sizes, final_sizes: (N, B) size factors (evosoro's 1 + 0.75 v floored at
        MinTempFact); default nominal; ``final_sizes`` default ``sizes``.
    :param phases, final_phases: (N, B) phase offsets in cycles (evosoro's v); default 0.
    :param dt: the step (default: the smallest lane's ``params.dt()``; pass it to make
        results independent of which lanes share a batch).
    """

    def __init__(self, cells, params=None, n_lanes=None, sizes=None, phases=None, final_sizes=None,
                 final_phases=None, fixed=None, dt=None):
        cells = np.asarray(cells, dtype=np.int64)
        N = len(cells)
        if params is None:
            params = VoxelyzeParams()
        if isinstance(params, VoxelyzeParams):
            params = [params] * (n_lanes or 1)
        B = len(params)
        self.params = list(params)
        p0 = params[0]
        for p in params:
            if replace(p, mass_factor=p0.mass_factor, density=p0.density, young=p0.young,
                       gravity=p0.gravity, lattice_dim=p0.lattice_dim) != p0:
                raise ValueError("lanes may differ only in mass, density, stiffness, gravity and size")
        self.cells = cells
        self.bond_a, self.bond_b, self.bond_axis, self.vox_bond, self.vox_role = lattice_bonds(cells)
        self.lane = lane_constants(params)
        self.dt = float(min(p.dt() for p in params)) if dt is None else float(dt)
        self.fixed = np.zeros(N, dtype=np.bool_) if fixed is None else np.asarray(fixed, dtype=np.bool_)
        L = self.lane[_L["side"]]
        self.pos = np.ascontiguousarray(((cells.T[:, :, None] + 0.5) * L[None, None, :]).astype(np.float64))
        self.quat = np.zeros((4, N, B))
        self.quat[0] = 1.0
        self.linmom = np.zeros((3, N, B))
        self.angmom = np.zeros((3, N, B))
        self.scale = np.ascontiguousarray(np.broadcast_to(L, (N, B)).astype(np.float64))
        E = len(self.bond_a)
        self.small = np.ones((E, B), dtype=np.bool_)
        self.last = np.zeros((9, E, B))
        self.force = np.zeros((3, E, B))
        self.m1 = np.zeros((3, E, B))
        self.m2 = np.zeros((3, E, B))
        self.ext_force = np.zeros((3, N, B))
        self.col_a, self.col_b = collision_pairs(self.vox_bond, self.bond_a, self.bond_b,
                                                 int(p0.collision_horizon * 1.5))
        self.col_list = np.zeros((len(self.col_a), B), dtype=np.int64)
        self.col_count = np.zeros(B, dtype=np.int64)
        self.col_travel = np.full(B, np.inf)
        self.col_force = np.zeros((3, N, B))

        def lanes(x, default):
            x = np.full((N, B), default, dtype=np.float64) if x is None else np.asarray(x, dtype=np.float64)
            return np.ascontiguousarray(np.broadcast_to(x, (N, B)).copy())

        self.size0 = lanes(sizes, 1.0)
        self.size1 = lanes(final_sizes, 1.0) if final_sizes is not None else self.size0.copy()
        self.phase0 = lanes(phases, 0.0)
        self.phase1 = lanes(final_phases, 0.0) if final_phases is not None else self.phase0.copy()
        self.t = 0.0
        self.steps = 0

    @property
    def n_lanes(self) -> int:
        return self.pos.shape[2]

    def run(self, n_steps: int) -> None:
        p = self.params[0]
        self.t = _run(int(n_steps), self.t, self.dt, self.bond_a, self.bond_b, self.bond_axis, self.vox_bond,
                      self.vox_role, self.fixed, self.lane, self.pos, self.quat, self.linmom, self.angmom,
                      self.scale, self.small, self.last, self.force, self.m1, self.m2, self.ext_force,
                      self.col_a, self.col_b, self.col_list, self.col_count, self.col_travel, self.col_force,
                      p.self_collisions and len(self.col_a) > 0, p.collision_horizon, self.size0, self.size1,
                      self.phase0, self.phase1, p.bond_damping, p.slow_damping,
                      p.col_damping, p.floor, p.init_time, p.min_temp_fact, p.growth_amplitude,
                      p.growth_start, p.growth_time)
        self.steps += int(n_steps)

    def run_until(self, time: float) -> None:
        """Step until the clock passes ``time`` (Voxelyze's ``CurTime > time``)."""
        n = int(np.floor(time / self.dt)) + 1 - self.steps
        if n > 0:
            self.run(n)
        while not self.t > time:
            self.run(1)

    def centre(self) -> np.ndarray:
        """(3, B) centre of mass (``CVX_Sim::GetCM``; every voxel has the same mass)."""
        return voxel_mean(self.pos)

    def velocity(self) -> np.ndarray:
        return self.linmom * self.lane[_L["inv_mass"]]

    def energy(self) -> dict:
        """(B,) kinetic (Voxelyze's: 1/2 m v^2 + 1/2 I w^2), gravitational, floor and bond energy."""
        m, inv_m, inv_i = self.lane[0], self.lane[1], self.lane[2]
        kinetic = (0.5 * inv_m * (self.linmom ** 2).sum(axis=0).sum(axis=0)
                   + 0.5 * inv_i * (self.angmom ** 2).sum(axis=0).sum(axis=0))
        potential = -(m * self.lane[_L["gravity"]]) * self.pos[2].sum(axis=0)
        pen = np.maximum(0.5 * self.scale - self.pos[2], 0.0) if self.params[0].floor else 0.0 * self.scale
        floor = 0.5 * self.lane[_L["k_floor"]] * (pen ** 2).sum(axis=0)
        bonds = np.zeros(self.n_lanes)
        _strain_energy(self.bond_a, self.bond_b, self.bond_axis, self.lane, self.pos, self.quat, self.scale,
                       self.small, bonds)
        return {"kinetic": kinetic, "potential": potential, "floor": floor, "bonds": bonds,
                "total": kinetic + potential + floor + bonds}

    def rotations(self, lane: int = 0) -> np.ndarray:
        """(N, 3, 3) rotation matrices of one lane's voxels (from their quaternions)."""
        w, x, y, z = self.quat[:, :, lane]
        return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                         np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                         np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)

    def heading_angle(self, a: int, b: int, plane=(1, 2)) -> np.ndarray:
        """(B,) angle of voxel b - voxel a in the plane of two world axes (for counting turns)."""
        d = self.pos[:, b] - self.pos[:, a]
        return libm.atan2(d[plane[1]], d[plane[0]])


# ---------------------------------------------------------------------------
# Kriegman's evaluation
# ---------------------------------------------------------------------------

KRIEGMAN_SHAPE = (4, 4, 3)           # his (X lateral, Y forward, Z up)
SETTLE_TIME = 0.5                     # InitCmTime
EPISODE_TIME = 10.5                   # StopConditionValue
BODY_LENGTH_VOXELS = 4                # plot_main.py: finalDistY / 4


def kriegman_cells(shape=KRIEGMAN_SHAPE) -> np.ndarray:
    """(N, 3) cells (X, Y, Z) in Voxelyze's voxel order (X fastest, then Y, then Z)."""
    X, Y, Z = shape
    return np.array([(x, y, z) for z in range(Z) for y in range(Y) for x in range(X)], dtype=np.int64)


def from_lattice_order(values, shape=KRIEGMAN_SHAPE) -> np.ndarray:
    """Per-voxel values (..., N) in ``devoevo_gym.robots.voxel``'s lattice order (x forward
    slowest, y lateral, z up fastest) -> Voxelyze's order on Kriegman's cells: his (X, Y, Z)
    is the lattice's (y, x, z)."""
    X, Y, Z = shape
    values = np.asarray(values)
    out = np.empty_like(values)
    for x in range(Y):                 # lattice x = his Y
        for y in range(X):             # lattice y = his X
            for z in range(Z):
                out[..., y + X * x + X * Y * z] = values[..., (x * X + y) * Z + z]
    return out


def run_evo_gaits(sizes, phases, final_sizes=None, final_phases=None, params=None, dt=None,
                  turn_every=0.01, on_frame=None, frame_every=0.05) -> dict:
    """Kriegman's evaluation of B gaits: Voxelyze from rest, prenatal growth to 0.25 s, settle
    to 0.5 s, actuation (and evo-devo growth, if ``final_*`` are given) to 10.5 s.

    :param sizes, phases: (N, B) size factors (max(0.25, 1 + 0.75 v)) and phases (cycles) in
        Voxelyze's voxel order on :func:`kriegman_cells` (see :func:`from_lattice_order`).
    :param params: one :class:`VoxelyzeParams` per lane or one for all (default Kriegman's).
    :param on_frame: called with the world at 0.5 s and every ``frame_every`` s after (a multiple
        of ``turn_every``; rendering reads the state and changes nothing).
    :returns: ``distance`` (finalDistY / 4, body lengths, from the first step past 0.5 s to the
        first past 10.5 s), ``revolutions`` (turns of the back-to-front axis in the forward-up
        plane; negative: rolling forward), ``rolled`` (>= 2 turns), ``finite``; ``fitness`` is
        ``distance`` (0 where the simulation diverged).
    """
    sizes = np.asarray(sizes, dtype=np.float64)
    B = sizes.shape[1]
    if params is None:
        params = VoxelyzeParams()
    evo_devo = final_sizes is not None or final_phases is not None
    if isinstance(params, VoxelyzeParams):
        params = [params] * B
    if evo_devo:
        params = [replace(p, growth_start=SETTLE_TIME, growth_time=EPISODE_TIME - SETTLE_TIME) for p in params]
    # pad the batch to whole registers with copies of the first lane (lanes are independent),
    # so that no lane runs through the loops' scalar remainder
    width = REGISTER_BYTES // 8
    n_pad = -B % width if B >= width else 0
    params = list(params) + [params[0]] * n_pad

    def padded(x):
        if x is None:
            return None
        x = np.broadcast_to(np.asarray(x, dtype=np.float64), sizes.shape)
        return np.concatenate([x, np.repeat(x[:, :1], n_pad, axis=1)], axis=1)

    cells = kriegman_cells()
    w = VoxelyzeWorld(cells, params, sizes=padded(sizes), phases=padded(phases), final_sizes=padded(final_sizes),
                      final_phases=padded(final_phases), dt=dt)
    front, back = cells[:, 1] == cells[:, 1].max(), cells[:, 1] == 0

    def angle():
        d = voxel_mean(w.pos[:, front]) - voxel_mean(w.pos[:, back])
        return libm.atan2(d[2], d[1])

    w.run_until(SETTLE_TIME)
    y0 = w.centre()[1].copy()
    a_prev = angle()
    turns = np.zeros(w.n_lanes)
    t = SETTLE_TIME
    chunks_per_frame = max(1, round(frame_every / turn_every))
    if on_frame is not None:
        on_frame(w)
    chunk = 0
    while t < EPISODE_TIME:
        t = min(EPISODE_TIME, t + turn_every)
        w.run_until(t)
        a = angle()
        turns += [math.remainder(x, math.tau) for x in (a - a_prev).tolist()]     # wrapped to [-pi, pi], exactly
        a_prev = a
        chunk += 1
        if on_frame is not None and chunk % chunks_per_frame == 0:
            on_frame(w)
    lattice = w.params[0].lattice_dim
    distance = (w.centre()[1, :B] - y0[:B]) / lattice / BODY_LENGTH_VOXELS
    turns = turns[:B]
    pos = w.pos[:, :, :B]
    finite = np.isfinite(pos).all(axis=(0, 1)) & (np.abs(pos) < 1e6).all(axis=(0, 1))
    distance = np.where(finite, distance, 0.0)
    revolutions = np.where(finite, turns / (2 * np.pi), 0.0)
    return {"fitness": distance, "distance": distance, "revolutions": revolutions,
            "rolled": np.abs(revolutions) >= 2.0, "finite": finite, "steps": w.steps, "dt": w.dt}
