"""The batched soft-constraint solver: particles, springs and a flat floor.

One kernel serves every robot, in 2 or 3 dimensions.  Robots differ only in
the arrays they fill.  Positions and velocities are tuples of one array per
axis, so the dimension ``D = len(pos)`` is part of the *type*: numba compiles
one specialisation per dimension from the same source, the loops over axes
are unrolled, and the loops over the batch vectorise.

The kernel is ``simulate(system, gait, state, step0, n_steps)`` (Brax's
``step(sys, state, act)`` shape): a :class:`System` of what does not change
during an episode (masses, springs and their soft-constraint coefficients,
wiring of the muscles, solver settings), the :class:`Gait` that drives the
motor channels, and the :class:`State` that the kernel advances in place.

Data layout (structure of arrays, batch axis ``B`` last and contiguous, so
that LLVM vectorises every inner loop over the batch).  Arrays marked *real*
are in the solver's precision, the dtype of ``State.impulse``: float32 (the
default solver: the sweeps are bound by loads and stores, and float32 moves
half the bytes in twice the lanes) or float64 (the paper's setting).  numba
compiles one specialisation per precision from this source.  Positions, rest
lengths and gaits are always float64: 500 m from the origin float32 would
keep ~30 um, a fortieth of what a robot walking 1 m/s moves in a substep.

=================  ============  ===============================================
field              shape         meaning
=================  ============  ===============================================
**System**
dt                 float         control step (s); motor commands and noise
                                 change once per control step
substeps           int           solver substeps per control step, h = dt/substeps
iterations         int           Gauss-Seidel sweeps per substep, with bias
relax_iterations   int           sweeps after each substep's position update,
                                 without the rigid springs' position bias
restitution        float         normal restitution of the floor
bounce_speed       float         approach speed (m/s) below which contacts do
                                 not bounce (resting contacts do not jitter)
sliding_speed      float         tangential speed above which friction halves
omega              float         gait angular frequency (rad/s)
actuation_step     int           the gait's sines start at this control step
inv_mass, mass     (N, B) real   1/m and m of each particle
radius             (N, B)        contact radius (0 for point masses)
mu                 (N, B) real   static friction coefficient with the floor
drag               (N, B) real   velocity factor per substep (exp(-h c / m))
gravity            (B,) real     gravity magnitude (m/s^2) along -up
spring_a, spring_b (S,)          particle indices of each spring
rigid              (S,)          True: a rigid link, relaxed without its bias
gamma              (S, B) real   softness 1/(h (c + h k)) (per substep h)
soft_mass          (S, B) real   1/(W + gamma), W = 1/m_a + 1/m_b
bias_coef          (S, B) real   h k gamma: turns length error into velocity bias
link_mass          (S, B) real   1/W, the rigid links' mass in the relax sweeps
uniform            bool          True: every lane has the same masses and spring
                                 coefficients (one morphology, as in a generation);
                                 the sweeps then load them once a particle or
                                 spring (lane 0's) instead of once a lane
act_spring         (M,)          index of each actuated spring (muscle)
act_channel        (M, K)        the K channels that drive it
act_rest0          (M, B)        rest = rest0 + sum_k gain[k] * channel[k]
act_gain           (M, K, B)
ch_lo, ch_hi       float         channel values are clamped to [ch_lo, ch_hi]
track_nodes        (T,)          particles whose mean is the tracked centre
**Gait**
offset, amp        (C, B)        channel = offset + amp*sin(omega*t + phase),
                                 the sine only from actuation_step on, plus
                                 noise, clamped to [ch_lo, ch_hi]
cos, sin           (C, B)        cos(phase), sin(phase)
noise_std          (B,)          motor-noise standard deviation
noise_key          (B,)          uint64 key of each robot's motor-noise stream
**State**
pos, vel           D x (N, B)    particle positions (float64) / velocities (real),
                                 a tuple of one array per axis; axis D-1 is up
rest               (S, B)        current rest length (muscles rewritten each step)
impulse            (S, B) real   accumulated impulse of the last substep,
                                 warm-starts the next one
angle              (B,)          unwrapped body angle, updated every step
heading            (2, B)        previous heading vector (track_nodes[0] - centre
                                 in the (axis 0, up) plane), for unwrapping
=================  ============  ===============================================

The solver (Catto 2011; Box2D v3's "soft step"): each control step sets the
muscles' rest lengths, then ``substeps`` times: gravity and drag, speculative
floor contacts, spring geometry and warm start, ``iterations`` sweeps of
sequential impulses (contacts, then springs with their soft bias), symplectic
Euler, then ``relax_iterations`` sweeps in which the rigid links are solved as
velocity constraints without their position bias, so that the velocity they
used to correct a length error does not stay in the robot as kinetic energy.
The paper's literal setting is 1 substep of 5 sweeps and no relax.

Motor noise is counter-based: the noise of channel ``c`` at step ``k`` of the
robot with key ``key`` is a pure function of (key, k, c).  It does not depend
on the batch a robot is simulated in, and costs a few integer operations
instead of a call into a random-number library.
"""

from collections import namedtuple

import numpy as np
from numba import njit

System = namedtuple("System", [
    "dt", "substeps", "iterations", "relax_iterations", "restitution", "bounce_speed", "sliding_speed",
    "omega", "actuation_step",
    "inv_mass", "mass", "radius", "mu", "drag", "gravity",
    "spring_a", "spring_b", "rigid", "gamma", "soft_mass", "bias_coef", "link_mass", "uniform",
    "act_spring", "act_channel", "act_rest0", "act_gain", "ch_lo", "ch_hi", "track_nodes"])
Gait = namedtuple("Gait", ["offset", "amp", "cos", "sin", "noise_std", "noise_key"])
State = namedtuple("State", ["pos", "vel", "rest", "impulse", "angle", "heading"])


def _noalias_option():
    """``{"noalias": True}`` where this numba supports it, else ``{}``.

    The kernel never passes overlapping arrays, but LLVM cannot know it and
    would guard every vectorised loop with dozens of runtime overlap checks
    (3x slower).  Numba has a ``noalias`` compiler flag without a decorator
    option; this maps the option onto the flag.
    """
    try:
        from numba.core.compiler import Flags
        from numba.core.cpu import CPUTargetOptions
        from numba.core.options import TargetOptions

        if "noalias" not in Flags.options:
            return {}
        if not hasattr(CPUTargetOptions, "noalias"):
            CPUTargetOptions.noalias = TargetOptions.Mapping("noalias")
        return {"noalias": True}
    except (ImportError, AttributeError):
        return {}


# error_model="numpy": no zero-division checks, which would block vectorisation.
# nogil: World.run may simulate tiles of lanes in several threads at once.
_JIT = dict(cache=True, error_model="numpy", nogil=True, **_noalias_option())

# splitmix64 constants (Steele, Lea & Flood 2014).
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S16 = np.uint64(16)
_S32 = np.uint64(32)
_S48 = np.uint64(48)
_LOW16 = np.uint64(0xFFFF)
# 1 / standard deviation of a sum of four uniforms on {0, ..., 65535}
_INV_STD4 = 1.0 / np.sqrt((65536.0**2 - 1.0) / 3.0)


@njit(cache=True, inline="always")
def _unit_normal(key, counter):
    """Zero-mean, unit-variance noise from a splitmix64 hash of (key, counter).

    The sum of four 16-bit uniforms (Irwin-Hall, n=4) rescaled to unit
    variance: close to a Gaussian (bounded at +-3.46 sigma), and vectorisable.
    """
    z = key + counter * _GOLDEN
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    z = z ^ (z >> _S31)
    s = (np.float64(z & _LOW16) + np.float64((z >> _S16) & _LOW16)
         + np.float64((z >> _S32) & _LOW16) + np.float64(z >> _S48))
    # each term is uniform on {0..65535}: mean 32767.5, variance (65536^2-1)/12
    return (s - 131070.0) * _INV_STD4


@njit(cache=True, inline="always")
def _contact_impulse(vel, target_vn, friction, acc_n, acc_t, n, b, mass, inv_mass):
    """Solve particle ``n``'s floor contact in lane ``b`` (one Gauss-Seidel update)."""
    real = acc_n.dtype.type
    D = len(vel)
    up = D - 1
    # normal impulse: never into the floor, never pulling
    li = -mass * (vel[up][n, b] - target_vn[n, b])
    new_n = max(acc_n[n, b] + li, real(0.0))
    vel[up][n, b] += (new_n - acc_n[n, b]) * inv_mass
    acc_n[n, b] = new_n
    # Coulomb friction: tangential impulse within mu * normal impulse
    # (an interval in 2D, a disc in 3D; D is a compile-time constant)
    limit = friction[n, b] * new_n
    if D == 2:
        t = acc_t[0, n, b] - mass * vel[0][n, b]
        t = min(max(t, -limit), limit)
        vel[0][n, b] += (t - acc_t[0, n, b]) * inv_mass
        acc_t[0, n, b] = t
    else:
        norm2 = real(0.0)
        for d in range(up):
            t = acc_t[d, n, b] - mass * vel[d][n, b]
            norm2 += t * t
        scale = limit / np.sqrt(norm2)   # inf or nan when norm2 == 0
        scale = scale if scale < real(1.0) else real(1.0)
        for d in range(up):
            t = (acc_t[d, n, b] - mass * vel[d][n, b]) * scale
            vel[d][n, b] += (t - acc_t[d, n, b]) * inv_mass
            acc_t[d, n, b] = t


@njit(**_JIT)
def _solve_contacts(vel, sy, target_vn, friction, acc_n, acc_t):
    """One Gauss-Seidel sweep over the floor contacts of every particle."""
    N, B = vel[0].shape
    mass, inv_mass = sy.mass, sy.inv_mass
    for n in range(N):
        if sy.uniform:
            m, im = mass[n, 0], inv_mass[n, 0]
            for b in range(B):
                _contact_impulse(vel, target_vn, friction, acc_n, acc_t, n, b, m, im)
        else:
            for b in range(B):
                _contact_impulse(vel, target_vn, friction, acc_n, acc_t, n, b, mass[n, b], inv_mass[n, b])


@njit(cache=True, inline="always")
def _particles(sy, s):
    """Spring ``s``'s particles, as unsigned indices: a signed index loaded from an array costs
    every lane loop a negative-index wraparound in each of its address computations."""
    return np.uint64(sy.spring_a[s]), np.uint64(sy.spring_b[s])


@njit(cache=True, inline="always")
def _geometry(pos, rest, dirs, bias, s, b, i, j, bias_coef):
    """Spring ``s``'s direction and soft bias in lane ``b``, from the positions."""
    real = dirs.dtype.type
    # positions are float64, their difference is small: the solver's precision from here
    length2 = real(0.0)
    for d in range(len(pos)):
        delta = real(pos[d][j, b] - pos[d][i, b])
        length2 += delta * delta
    length = np.sqrt(length2)
    bias[s, b] = (length - rest[s, b]) * bias_coef
    inv_length = real(1.0) / length if length > real(1e-12) else real(0.0)
    for d in range(len(pos)):
        dirs[d, s, b] = real(pos[d][j, b] - pos[d][i, b]) * inv_length


@njit(cache=True, inline="always")
def _relative_speed(vel, dirs, s, b, i, j):
    """Lane ``b``'s speed of extension of spring ``s`` (particles ``i``, ``j``)."""
    cdot = dirs.dtype.type(0.0)
    for d in range(len(vel)):
        cdot += dirs[d, s, b] * (vel[d][j, b] - vel[d][i, b])
    return cdot


@njit(cache=True, inline="always")
def _apply_impulse(vel, dirs, s, b, i, j, li, inv_mass_i, inv_mass_j):
    """Add impulse ``li`` along spring ``s`` to its particles' velocities in lane ``b``."""
    li_i = li * inv_mass_i
    li_j = li * inv_mass_j
    for d in range(len(vel)):
        u = dirs[d, s, b]
        vel[d][i, b] -= li_i * u
        vel[d][j, b] += li_j * u


@njit(cache=True, inline="always")
def _soft_impulse(vel, dirs, bias, impulse, s, b, i, j, soft_mass, gamma, inv_mass_i, inv_mass_j):
    """Solve spring ``s``'s soft constraint in lane ``b`` (one Gauss-Seidel update)."""
    li = -soft_mass * (_relative_speed(vel, dirs, s, b, i, j) + bias[s, b] + gamma * impulse[s, b])
    impulse[s, b] += li
    _apply_impulse(vel, dirs, s, b, i, j, li, inv_mass_i, inv_mass_j)


@njit(**_JIT)
def _solve_springs(vel, sy, dirs, bias, impulse, relax):
    """One Gauss-Seidel sweep over the springs (soft constraints, Catto 2011).

    :param relax: rigid links are solved as pure velocity constraints (no
        position bias, no softness), the elastic springs as always.
    """
    S, B = impulse.shape
    inv_mass = sy.inv_mass
    soft_mass, gamma, link_mass = sy.soft_mass, sy.gamma, sy.link_mass
    for s in range(S):
        i, j = _particles(sy, s)
        if relax and sy.rigid[s]:
            for b in range(B):
                li = -link_mass[s, b] * _relative_speed(vel, dirs, s, b, i, j)
                impulse[s, b] += li
                _apply_impulse(vel, dirs, s, b, i, j, li, inv_mass[i, b], inv_mass[j, b])
        elif sy.uniform:
            # every lane has the same coefficients: load them once, not once a lane
            # (the sweeps are bound by loads and stores)
            sm, g, ia, ie = soft_mass[s, 0], gamma[s, 0], inv_mass[i, 0], inv_mass[j, 0]
            for b in range(B):
                _soft_impulse(vel, dirs, bias, impulse, s, b, i, j, sm, g, ia, ie)
        else:
            for b in range(B):
                _soft_impulse(vel, dirs, bias, impulse, s, b, i, j, soft_mass[s, b], gamma[s, b],
                              inv_mass[i, b], inv_mass[j, b])


@njit(cache=True, inline="always")
def _actuate(sy, gait, rest, channel, step):
    """The motor channels at control step ``step`` (gait, noise, clamp), then the muscles'
    rest lengths from them."""
    B = rest.shape[1]
    M, K = sy.act_channel.shape
    C = gait.offset.shape[0]
    active = 1.0 if step >= sy.actuation_step else 0.0
    phase_t = sy.omega * (step - sy.actuation_step) * sy.dt
    s_t = np.sin(phase_t) * active
    c_t = np.cos(phase_t) * active
    base = np.uint64(step) * np.uint64(C)
    for c in range(C):
        counter = base + np.uint64(c)
        for b in range(B):
            value = (gait.offset[c, b]
                     + gait.amp[c, b] * (s_t * gait.cos[c, b] + c_t * gait.sin[c, b])
                     + gait.noise_std[b] * _unit_normal(gait.noise_key[b], counter))
            channel[c, b] = min(max(value, sy.ch_lo), sy.ch_hi)
    for m in range(M):
        s = sy.act_spring[m]
        for b in range(B):
            rest[s, b] = sy.act_rest0[m, b]
        for k in range(K):
            c = sy.act_channel[m, k]
            for b in range(B):
                rest[s, b] += sy.act_gain[m, k, b] * channel[c, b]


@njit(cache=True, inline="always")
def _external_forces(vel, sy, h_real, has_drag):
    """Gravity, then drag towards the ground frame, over one substep."""
    D = len(vel)
    N, B = vel[0].shape
    vup = vel[D - 1]
    for n in range(N):
        for b in range(B):
            vup[n, b] -= h_real * sy.gravity[b]
    if has_drag:
        for d in range(D):
            vd = vel[d]
            for n in range(N):
                for b in range(B):
                    vd[n, b] *= sy.drag[n, b]


@njit(cache=True, inline="always")
def _target_contacts(pos, vel, sy, h, inv_h, target_vn, friction, acc_n, acc_t):
    """The floor contacts' target normal speeds and friction coefficients for this substep.

    Speculative contacts: every particle may approach the floor by at most its
    gap this substep, so none sinks and none hops off and back on (resting
    contact without chatter).  One that reaches the floor this substep faster
    than the bounce speed bounces with the restitution.  The targets use the
    velocities *before* the springs' warm start, which would make heavily
    loaded resting contacts look like impacts.
    """
    real = acc_n.dtype.type
    up = len(pos) - 1
    N, B = pos[0].shape
    radius = sy.radius
    for n in range(N):
        for b in range(B):
            gap = pos[up][n, b] - radius[n, b]
            vn = vel[up][n, b]
            bounces = (gap + h * vn <= 0.0) & (vn < -sy.bounce_speed)
            target_vn[n, b] = -sy.restitution * vn if bounces else -gap * inv_h
            speed2 = real(0.0)
            for d in range(up):
                speed2 += vel[d][n, b] * vel[d][n, b]
            sliding = speed2 > sy.sliding_speed * sy.sliding_speed
            friction[n, b] = sy.mu[n, b] * real(0.5 if sliding else 1.0)
            acc_n[n, b] = 0.0
            for d in range(up):
                acc_t[d, n, b] = 0.0


@njit(cache=True, inline="always")
def _prepare_springs(pos, vel, rest, impulse, sy, dirs, bias):
    """Every spring's direction and soft bias from the positions, then its warm start
    (last substep's impulse applied again)."""
    S, B = impulse.shape
    inv_mass, bias_coef = sy.inv_mass, sy.bias_coef
    for s in range(S):
        i, j = _particles(sy, s)
        if sy.uniform:
            bc = bias_coef[s, 0]
            for b in range(B):
                _geometry(pos, rest, dirs, bias, s, b, i, j, bc)
        else:
            for b in range(B):
                _geometry(pos, rest, dirs, bias, s, b, i, j, bias_coef[s, b])
        # warm start, in a loop of its own: it writes velocities, which
        # the loop above would otherwise have to check against positions
        if sy.uniform:
            inv_i, inv_j = inv_mass[i, 0], inv_mass[j, 0]
            for b in range(B):
                _apply_impulse(vel, dirs, s, b, i, j, impulse[s, b], inv_i, inv_j)
        else:
            for b in range(B):
                _apply_impulse(vel, dirs, s, b, i, j, impulse[s, b], inv_mass[i, b], inv_mass[j, b])


@njit(cache=True, inline="always")
def _integrate(pos, vel, radius, h):
    """Symplectic Euler, then sunk particles put back on the floor."""
    D = len(pos)
    N, B = pos[0].shape
    for d in range(D):
        pd = pos[d]
        vd = vel[d]
        for n in range(N):
            for b in range(B):
                pd[n, b] += h * vd[n, b]
    pup = pos[D - 1]
    for n in range(N):
        for b in range(B):
            pup[n, b] = max(pup[n, b], radius[n, b])


@njit(cache=True, inline="always")
def _track_angle(pos, sy, angle, heading):
    """Unwrap the body angle: the heading is ``track_nodes[0]`` minus the centre (the mean of
    ``track_nodes``) in the (axis 0, up) plane."""
    up = len(pos) - 1
    B = pos[0].shape[1]
    T = sy.track_nodes.shape[0]
    hn = sy.track_nodes[0]
    for b in range(B):
        cx = 0.0
        cy = 0.0
        for t in range(T):
            cx += pos[0][sy.track_nodes[t], b]
            cy += pos[up][sy.track_nodes[t], b]
        hx = pos[0][hn, b] - cx / T
        hy = pos[up][hn, b] - cy / T
        px = heading[0, b]
        py = heading[1, b]
        # signed angle between the previous and the new heading
        angle[b] += np.arctan2(px * hy - py * hx, px * hx + py * hy)
        heading[0, b] = hx
        heading[1, b] = hy


@njit(**_JIT)
def simulate(sy, gait, state, step0, n_steps):
    """Advance every robot of the batch by ``n_steps`` control steps, in place.

    :param sy: the :class:`System`.
    :param gait: the :class:`Gait` driving the motor channels.
    :param state: the :class:`State`, advanced in place.
    :param step0: global index of the first step (time = step * dt); drives the
        gait clock and the noise counter, so a run split into several calls is
        identical to one call.
    """
    pos, vel, rest, impulse = state.pos, state.vel, state.rest, state.impulse
    D = len(pos)
    N, B = pos[0].shape
    S = sy.spring_a.shape[0]
    C = gait.offset.shape[0]
    h = sy.dt / sy.substeps
    inv_h = 1.0 / h
    real = impulse.dtype.type      # the solver's precision (see the module docstring)
    h_real = real(h)
    has_drag = False
    for n in range(N):
        for b in range(B):
            has_drag |= sy.drag[n, b] != 1.0

    dirs = np.empty((D, S, B), impulse.dtype)
    bias = np.empty((S, B), impulse.dtype)
    channel = np.empty((C, B))
    target_vn = np.zeros((N, B), impulse.dtype)
    friction = np.zeros((N, B), impulse.dtype)
    acc_n = np.zeros((N, B), impulse.dtype)
    acc_t = np.zeros((D, N, B), impulse.dtype)

    for step in range(step0, step0 + n_steps):
        _actuate(sy, gait, rest, channel, step)
        for _ in range(sy.substeps):
            _external_forces(vel, sy, h_real, has_drag)
            _target_contacts(pos, vel, sy, h, inv_h, target_vn, friction, acc_n, acc_t)
            _prepare_springs(pos, vel, rest, impulse, sy, dirs, bias)
            # sequential impulses (Gauss-Seidel): contacts first, springs last: the
            # last word goes to the springs, which keeps rigid springs within ~2 %
            # through tentacle impacts
            for _it in range(sy.iterations):
                _solve_contacts(vel, sy, target_vn, friction, acc_n, acc_t)
                _solve_springs(vel, sy, dirs, bias, impulse, False)
            _integrate(pos, vel, sy.radius, h)
            # relax: rigid links without their position bias.  The bias that
            # corrected a rigid link's length error is a velocity with no physical
            # cause; solving the links again as pure velocity constraints after the
            # position update takes it out (Box2D v3).  Elastic springs keep their
            # soft bias: it is their force.  Contacts keep this substep's targets:
            # re-targeting them on the new gap would brake a particle before the
            # substep in which it bounces.
            for _it in range(sy.relax_iterations):
                _solve_contacts(vel, sy, target_vn, friction, acc_n, acc_t)
                _solve_springs(vel, sy, dirs, bias, impulse, True)
        _track_angle(pos, sy, state.angle, state.heading)
