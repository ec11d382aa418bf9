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
(``docs/voxelyze.md``).  Cost: about 0.9-1.0 s of CPU per 10.5 s adult
evaluation (42 149 steps), whatever the batch size, because the per-lane code
is scalar.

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
col_active         (P, B)        True: the pair is on the lane's collision list
col_travel         (B,)          max voxel travel (lattice steps) since the last
                                 refresh of the list (inf: refresh now)
col_force          (3, N, B)     the step's collision force on each voxel
=================  ============  ===============================================
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numba import njit

# Voxelyze's sine uses the float literal 3.1415926f (VXS_Voxel.cpp)
TWO_PI_F = 2.0 * float(np.float32(3.1415926))
# VX_Sim.cpp / Vec3D.h at Voxelyze's default precision (PREC_MED)
SA_BOND_BEND_RAD = 0.05
SA_BOND_EXT_PERC = 1.30
HYSTERESIS = 1.1
SMALL_ANGLE_RAD = 1.732e-2
SMALL_ANGLE_W = float(np.cos(SMALL_ANGLE_RAD * 0.5))
SMALLISH_ANGLE_W = float(np.cos(HYSTERESIS * SMALL_ANGLE_RAD * 0.5))
DISCARD_ANGLE_RAD = 1e-7
W_THRESH_ACOS2SQRT = 0.9988
SLTHRESH_ACOS2SQRT = 1.0 - W_THRESH_ACOS2SQRT * W_THRESH_ACOS2SQRT
PI = 3.14159265358979
COS_PI_DISCARD = float(np.cos(PI - DISCARD_ANGLE_RAD))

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
# quaternion helpers (scalar, inlined)
# ---------------------------------------------------------------------------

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
    """Rotation vector (axis * angle) of a unit quaternion (Vec3D.h ToRotationVector)."""
    sl = 1.0 - w * w
    if sl <= 0.0:
        return 0.0, 0.0, 0.0
    wc = w if w < 1.0 else 1.0
    if sl < SLTHRESH_ACOS2SQRT:
        f = 2.0 * np.sqrt((2.0 - 2.0 * wc) / sl)
    else:
        f = 2.0 * np.arccos(wc) / np.sqrt(sl)
    return x * f, y * f, z * f


@njit(cache=True, inline="always")
def _to_pos_x(px, py, pz):
    """The quaternion that turns (px, py, pz) onto +x (Vec3D.h FromAngleToPosX).

    Voxelyze takes theta = acos(n_x) of the unit vector n and builds the quaternion from
    cos(theta / 2), sin(theta / 2) and the axis (0, n_z, -n_y) / |(n_y, n_z)|.  The same
    quaternion without trigonometry: w = cos(theta / 2) = sqrt((1 + n_x) / 2) and
    sin(theta / 2) / |(n_y, n_z)| = 1 / (2 w).
    """
    if px == 0.0 and py == 0.0 and pz == 0.0:
        return 1.0, 0.0, 0.0, 0.0
    yx = py / px
    zx = pz / px
    if -SMALL_ANGLE_RAD < yx < SMALL_ANGLE_RAD and -SMALL_ANGLE_RAD < zx < SMALL_ANGLE_RAD:
        y = 0.5 * zx
        z = -0.5 * yx
        return 1.0 + 0.5 * (-y * y - z * z), 0.0, y, z
    inv_n = 1.0 / np.sqrt(px * px + py * py + pz * pz)
    nx = px * inv_n
    if nx < COS_PI_DISCARD:                  # theta > pi - DISCARD_ANGLE_RAD: half a turn about y
        return 0.0, 0.0, 1.0, 0.0
    w = np.sqrt(0.5 * (1.0 + nx))
    h = 0.5 / w
    return w, 0.0, pz * inv_n * h, -py * inv_n * h


@njit(cache=True, inline="always")
def _to_x(axis, x, y, z):
    """A vector in the bond's original orientation -> as if the bond pointed along +x (ToXDirBond)."""
    if axis == 1:
        return y, -x, z
    if axis == 2:
        return z, y, -x
    return x, y, z


@njit(cache=True, inline="always")
def _from_x(axis, x, y, z):
    """Inverse of :func:`_to_x` (ToOrigDirBond)."""
    if axis == 1:
        return -y, x, z
    if axis == 2:
        return -z, y, x
    return x, y, z


# ---------------------------------------------------------------------------
# the bond pass
# ---------------------------------------------------------------------------

@njit(cache=True, inline="always")
def _bond_geometry(axis, e, b, ia, ib, pos, quat, scale, small, update_mode):
    """The bond's local deformation (CVXS_BondInternal::CalcLinForce, first half).

    Returns (changed, p2x, p2y, p2z, a1x, a1y, a1z, a2x, a2y, a2z, rw, rx, ry, rz): whether the
    small-angle mode switched, the deformation and the rotation TotalRot from world
    (in the bond's +x frame) to the bond's local frame.
    """
    dx, dy, dz = _to_x(axis, pos[0, ib, b] - pos[0, ia, b], pos[1, ib, b] - pos[1, ia, b],
                       pos[2, ib, b] - pos[2, ia, b])
    w1 = quat[0, ia, b]
    x1, y1, z1 = _to_x(axis, quat[1, ia, b], quat[2, ia, b], quat[3, ia, b])
    w2 = quat[0, ib, b]
    x2, y2, z2 = _to_x(axis, quat[1, ib, b], quat[2, ib, b], quat[3, ib, b])
    px, py, pz = _rot_inv(w1, x1, y1, z1, dx, dy, dz)
    nw, nx, ny, nz = _qmul(w1, -x1, -y1, -z1, w2, x2, y2, z2)
    nominal = (scale[ia, b] + scale[ib, b]) * 0.5
    turn = (abs(pz) + abs(py)) / px
    extend = px / nominal
    was_small = small[e, b]
    is_small = was_small
    if not was_small and nw > SMALL_ANGLE_W and turn < SA_BOND_BEND_RAD and extend < SA_BOND_EXT_PERC:
        is_small = True
    elif was_small and (not nw > SMALLISH_ANGLE_W or turn > HYSTERESIS * SA_BOND_BEND_RAD
                        or extend > HYSTERESIS * SA_BOND_EXT_PERC):
        is_small = False
    if update_mode:
        small[e, b] = is_small
    changed = is_small != was_small
    if is_small:
        a1x = a1y = a1z = 0.0
        a2x, a2y, a2z = _rotvec(nw, nx, ny, nz)
        p2x, p2y, p2z = px - nominal, py, pz
        rw, rx, ry, rz = w1, -x1, -y1, -z1
    else:
        qw, qx, qy, qz = _to_pos_x(px, py, pz)
        rw, rx, ry, rz = _qmul(qw, qx, qy, qz, w1, -x1, -y1, -z1)
        length = np.sqrt(dx * dx + dy * dy + dz * dz)
        p2x, p2y, p2z = length - nominal, 0.0, 0.0
        a1x, a1y, a1z = _rotvec(qw, qx, qy, qz)
        tw, tx, ty, tz = _qmul(rw, rx, ry, rz, w2, x2, y2, z2)
        a2x, a2y, a2z = _rotvec(tw, tx, ty, tz)
    return changed, p2x, p2y, p2z, a1x, a1y, a1z, a2x, a2y, a2z, rw, rx, ry, rz


@njit(cache=True, nogil=True, error_model="numpy")
def _bond_pass(bond_a, bond_b, bond_axis, lane, pos, quat, scale, small, last, force, m1, m2, dt, bond_z):
    n_bonds = bond_a.shape[0]
    B = pos.shape[2]
    for e in range(n_bonds):
        ia = bond_a[e]
        ib = bond_b[e]
        axis = bond_axis[e]
        for b in range(B):
            (changed, p2x, p2y, p2z, a1x, a1y, a1z, a2x, a2y, a2z,
             rw, rx, ry, rz) = _bond_geometry(axis, e, b, ia, ib, pos, quat, scale, small, True)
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
            if not changed:       # AddDampForces (it also keeps this step's deformation for the next)
                z = 0.5 * bond_z
                inv_dt = 1.0 / dt
                vx = (p2x - last[0, e, b]) * inv_dt
                vy = (p2y - last[1, e, b]) * inv_dt
                vz = (p2z - last[2, e, b]) * inv_dt
                w1x = (a1x - last[3, e, b]) * inv_dt
                w1y = (a1y - last[4, e, b]) * inv_dt
                w1z = (a1z - last[5, e, b]) * inv_dt
                w2x = (a2x - last[6, e, b]) * inv_dt
                w2y = (a2y - last[7, e, b]) * inv_dt
                w2z = (a2z - last[8, e, b]) * inv_dt
                c_a1m = lane[10, b]
                c_a2i = lane[11, b]
                c_b1m = lane[12, b]
                c_b2fm = lane[13, b]
                c_b3i = lane[14, b]
                fx += z * (c_a1m * vx)
                fy += z * (c_b1m * vy - c_b2fm * (w1z + w2z))
                fz += z * (c_b1m * vz + c_b2fm * (w1y + w2y))
                zm = 0.5 * z
                m1x += zm * (-c_a2i * (w2x - w1x))
                m1y += zm * (c_b2fm * vz + c_b3i * (2.0 * w1y + w2y))
                m1z += zm * (-c_b2fm * vy + c_b3i * (2.0 * w1z + w2z))
                m2x += zm * (c_a2i * (w2x - w1x))
                m2y += zm * (c_b2fm * vz + c_b3i * (w1y + 2.0 * w2y))
                m2z += zm * (-c_b2fm * vy + c_b3i * (w1z + 2.0 * w2z))
                last[0, e, b] = p2x
                last[1, e, b] = p2y
                last[2, e, b] = p2z
                last[3, e, b] = a1x
                last[4, e, b] = a1y
                last[5, e, b] = a1z
                last[6, e, b] = a2x
                last[7, e, b] = a2y
                last[8, e, b] = a2z
            # back to world: TotalRot^-1, then the bond's original orientation
            fx, fy, fz = _rot_inv(rw, rx, ry, rz, fx, fy, fz)
            m1x, m1y, m1z = _rot_inv(rw, rx, ry, rz, m1x, m1y, m1z)
            m2x, m2y, m2z = _rot_inv(rw, rx, ry, rz, m2x, m2y, m2z)
            fx, fy, fz = _from_x(axis, fx, fy, fz)
            m1x, m1y, m1z = _from_x(axis, m1x, m1y, m1z)
            m2x, m2y, m2z = _from_x(axis, m2x, m2y, m2z)
            force[0, e, b] = fx
            force[1, e, b] = fy
            force[2, e, b] = fz
            m1[0, e, b] = m1x
            m1[1, e, b] = m1y
            m1[2, e, b] = m1z
            m2[0, e, b] = m2x
            m2[1, e, b] = m2y
            m2[2, e, b] = m2z


# ---------------------------------------------------------------------------
# self-collision (CVX_Sim::UpdateCollisions, CalcL1Bonds; CVXS_BondCollision::CalcContactForce)
# ---------------------------------------------------------------------------

@njit(cache=True, nogil=True, error_model="numpy")
def _collision_pass(col_a, col_b, col_active, col_travel, lane, pos, linmom, scale, col_force, dt, horizon):
    N = pos.shape[1]
    B = pos.shape[2]
    n_pairs = col_a.shape[0]
    for b in range(B):
        inv_m = lane[1, b]
        L = lane[3, b]
        # the list is refreshed when the fastest voxel has travelled (horizon - 1) / 2 lattice steps
        vmax2 = 0.0
        for i in range(N):
            vx = linmom[0, i, b] * inv_m
            vy = linmom[1, i, b] * inv_m
            vz = linmom[2, i, b] * inv_m
            v2 = vx * vx + vy * vy + vz * vz
            if v2 > vmax2:
                vmax2 = v2
        col_travel[b] += abs(np.sqrt(vmax2) * dt / L)
        if col_travel[b] > (horizon - 1.0) / 2.0:
            col_travel[b] = 0.0
            filt = horizon * 1.5 * L
            for k in range(n_pairs):
                ia = col_a[k]
                ib = col_b[k]
                dx = pos[0, ia, b] - pos[0, ib, b]
                dy = pos[1, ia, b] - pos[1, ib, b]
                dz = pos[2, ia, b] - pos[2, ib, b]
                d2 = dx * dx + dy * dy + dz * dz
                act = horizon * (scale[ia, b] + scale[ia, b]) * 0.5     # (sic: voxel a's scale twice)
                col_active[k, b] = d2 < filt * filt and d2 < act * act
        for i in range(N):
            col_force[0, i, b] = 0.0
            col_force[1, i, b] = 0.0
            col_force[2, i, b] = 0.0
        a1 = lane[5, b]
        for k in range(n_pairs):
            if not col_active[k, b]:
                continue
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

@njit(cache=True, nogil=True, error_model="numpy")
def _voxel_pass(vox_bond, vox_role, fixed, lane, pos, quat, linmom, angmom, scale, force, m1, m2, ext_force,
                col_force, size0, size1, phase0, phase1, t, dt, slow_z, col_z, floor, init_time, min_temp_fact,
                growth_amp, growth_start, growth_time):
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
        for b in range(B):
            m = lane[0, b]
            inv_m = lane[1, b]
            inv_i = lane[2, b]
            L = lane[3, b]
            if not fixed[i]:
                vx = linmom[0, i, b] * inv_m
                vy = linmom[1, i, b] * inv_m
                vz = linmom[2, i, b] * inv_m
                c_mes = lane[15, b]
                fx = -slow_z * vx * c_mes
                fy = -slow_z * vy * c_mes
                fz = -slow_z * vz * c_mes
                for j in range(6):
                    e = vox_bond[i, j]
                    if e < 0:
                        continue
                    if vox_role[i, j] == 1:
                        fx -= force[0, e, b]
                        fy -= force[1, e, b]
                        fz -= force[2, e, b]
                    else:
                        fx += force[0, e, b]
                        fy += force[1, e, b]
                        fz += force[2, e, b]
                fx += col_force[0, i, b]
                fy += col_force[1, i, b]
                fz += col_force[2, i, b]
                fz += m * lane[18, b]
                fx += ext_force[0, i, b]
                fy += ext_force[1, i, b]
                fz += ext_force[2, i, b]
                static = False
                if floor:                                  # CalcFloorEffect
                    pen = 0.5 * scale[i, b] - pos[2, i, b]
                    if pen > 0.0:
                        normal = lane[17, b] * pen
                        ffz = normal - col_z * c_mes * vz
                        ffx = 0.0
                        ffy = 0.0
                        surface_vel = np.sqrt(vx * vx + vy * vy)
                        surface_force = np.sqrt(fx * fx + fy * fy)
                        d_fric = lane[23, b] * normal
                        if vx == 0.0 and vy == 0.0:
                            if surface_force < lane[22, b] * normal:
                                static = True
                        elif d_fric * dt < m * surface_vel:
                            ffx = -vx / surface_vel * d_fric
                            ffy = -vy / surface_vel * d_fric
                        else:                              # would stop within the step: stop
                            static = True
                            linmom[0, i, b] = 0.0
                            linmom[1, i, b] = 0.0
                        fx += ffx
                        fy += ffy
                        fz += ffz
                if static:
                    fx = 0.0
                    fy = 0.0
                lx = linmom[0, i, b] + fx * dt
                ly = linmom[1, i, b] + fy * dt
                lz = linmom[2, i, b] + fz * dt
                linmom[0, i, b] = lx
                linmom[1, i, b] = ly
                linmom[2, i, b] = lz
                pos[0, i, b] += lx * (dt * inv_m)
                pos[1, i, b] += ly * (dt * inv_m)
                pos[2, i, b] += lz * (dt * inv_m)
                # moments: each bond's on this voxel, with Voxelyze's sign
                mx = 0.0
                my = 0.0
                mz = 0.0
                for j in range(6):
                    e = vox_bond[i, j]
                    if e < 0:
                        continue
                    if vox_role[i, j] == 1:
                        mx -= m2[0, e, b]
                        my -= m2[1, e, b]
                        mz -= m2[2, e, b]
                    else:
                        mx -= m1[0, e, b]
                        my -= m1[1, e, b]
                        mz -= m1[2, e, b]
                fact = 1.0 - 10.0 * slow_z * inv_i * lane[16, b] * dt
                ax = (angmom[0, i, b] + mx * dt) * fact
                ay = (angmom[1, i, b] + my * dt) * fact
                az = (angmom[2, i, b] + mz * dt) * fact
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
                if n != 0.0:
                    li = 1.0 / n
                    qw *= li
                    qx *= li
                    qy *= li
                    qz *= li
                if qw >= 1.0:
                    qw = 1.0
                    qx = 0.0
                    qy = 0.0
                    qz = 0.0
                quat[0, i, b] = qw
                quat[1, i, b] = qx
                quat[2, i, b] = qy
                quat[3, i, b] = qz
            # the voxel's scale: prenatal growth, in-life development, actuation, limits.  Voxelyze
            # keeps a voxel's start and end sizes (in m), phases and current size in float32
            # members (VXS_Voxel.h): rounded alike here, or chaotic gaits drift from its runs.
            s0 = np.float32(size0[i, b] * L)
            s1 = np.float32(size1[i, b] * L)
            pre = c_pre * (s0 / L - 1.0)
            dev = k_dev * (np.float32(s1 / s0) - 1.0)
            grown = (1.0 + pre) * (1.0 + dev)
            ctrl = 0.0
            if actuate:
                ph0 = np.float32(phase0[i, b])
                ph = ph0 + k_dev * np.float32(np.float32(phase1[i, b]) - ph0)
                ctrl = (lane[19, b] * np.sin(TWO_PI_F * (t / lane[21, b] + ph))) * lane[20, b]
                current = np.float32(grown * L)
                sig = ((current / L - 1.0) / growth_amp + 1.0) * 0.5      # "adjust actuation relative to size"
                ctrl = ctrl * (0.5 if sig > 0.5 else sig) * 2.0
            new = ctrl * L + grown * L
            last_s = scale[i, b]
            if new < last_s and new < min_temp_fact * L:
                new = last_s
            if new > last_s and new > (1.0 + growth_amp) * L:
                new = last_s
            scale[i, b] = new


@njit(cache=True, nogil=True, error_model="numpy")
def _run(n_steps, t, dt, bond_a, bond_b, bond_axis, vox_bond, vox_role, fixed, lane, pos, quat, linmom, angmom,
         scale, small, last, force, m1, m2, ext_force, col_a, col_b, col_active, col_travel, col_force, collisions,
         horizon, size0, size1, phase0, phase1, bond_z, slow_z, col_z, floor,
         init_time, min_temp_fact, growth_amp, growth_start, growth_time):
    for _ in range(n_steps):
        if collisions:
            _collision_pass(col_a, col_b, col_active, col_travel, lane, pos, linmom, scale, col_force, dt, horizon)
        _bond_pass(bond_a, bond_b, bond_axis, lane, pos, quat, scale, small, last, force, m1, m2, dt, bond_z)
        _voxel_pass(vox_bond, vox_role, fixed, lane, pos, quat, linmom, angmom, scale, force, m1, m2, ext_force,
                    col_force, size0, size1, phase0, phase1, t, dt, slow_z, col_z, floor, init_time, min_temp_fact,
                    growth_amp, growth_start, growth_time)
        t += dt
    return t


@njit(cache=True, nogil=True, error_model="numpy")
def _strain_energy(bond_a, bond_b, bond_axis, lane, pos, quat, scale, small, out):
    """(B,) elastic energy of the bonds at the current state (CVXS_Bond::CalcStrainEnergy)."""
    B = pos.shape[2]
    for b in range(B):
        out[b] = 0.0
    for e in range(bond_a.shape[0]):
        for b in range(B):
            (_, p2x, p2y, p2z, a1x, a1y, a1z, a2x, a2y, a2z,
             _, _, _, _) = _bond_geometry(bond_axis[e], e, b, bond_a[e], bond_b[e], pos, quat, scale, small, False)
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
        self.col_active = np.zeros((len(self.col_a), B), dtype=np.bool_)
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
                      self.col_a, self.col_b, self.col_active, self.col_travel, self.col_force,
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
        return self.pos.mean(axis=1)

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

    def heading_angle(self, a: int, b: int, plane=(1, 2)) -> np.ndarray:
        """(B,) angle of voxel b - voxel a in the plane of two world axes (for counting turns)."""
        d = self.pos[:, b] - self.pos[:, a]
        return np.arctan2(d[plane[1]], d[plane[0]])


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
                  turn_every=0.01) -> dict:
    """Kriegman's evaluation of B gaits: Voxelyze from rest, prenatal growth to 0.25 s, settle
    to 0.5 s, actuation (and evo-devo growth, if ``final_*`` are given) to 10.5 s.

    :param sizes, phases: (N, B) size factors (max(0.25, 1 + 0.75 v)) and phases (cycles) in
        Voxelyze's voxel order on :func:`kriegman_cells` (see :func:`from_lattice_order`).
    :param params: one :class:`VoxelyzeParams` per lane or one for all (default Kriegman's).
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
    cells = kriegman_cells()
    w = VoxelyzeWorld(cells, params, sizes=sizes, phases=phases, final_sizes=final_sizes,
                      final_phases=final_phases, dt=dt)
    front, back = cells[:, 1] == cells[:, 1].max(), cells[:, 1] == 0

    def angle():
        d = w.pos[:, front].mean(axis=1) - w.pos[:, back].mean(axis=1)
        return np.arctan2(d[2], d[1])

    w.run_until(SETTLE_TIME)
    y0 = w.centre()[1].copy()
    a_prev = angle()
    turns = np.zeros(B)
    t = SETTLE_TIME
    while t < EPISODE_TIME:
        t = min(EPISODE_TIME, t + turn_every)
        w.run_until(t)
        a = angle()
        turns += np.angle(np.exp(1j * (a - a_prev)))
        a_prev = a
    lattice = w.params[0].lattice_dim
    distance = (w.centre()[1] - y0) / lattice / BODY_LENGTH_VOXELS
    finite = np.isfinite(w.pos).all(axis=(0, 1)) & (np.abs(w.pos) < 1e6).all(axis=(0, 1))
    distance = np.where(finite, distance, 0.0)
    revolutions = np.where(finite, turns / (2 * np.pi), 0.0)
    return {"fitness": distance, "distance": distance, "revolutions": revolutions,
            "rolled": np.abs(revolutions) >= 2.0, "finite": finite, "steps": w.steps, "dt": w.dt}
