"""Physical behaviour of the Voxelyze port (devoevo_gym.physics.voxelyze)."""

import itertools
import os
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from devoevo_gym.physics import voxelyze as vz


def block(nx, ny, nz):
    return np.array([(x, y, z) for z in range(nz) for y in range(ny) for x in range(nx)])


PASSIVE = dict(temp_amplitude=0.0)


def test_constants_match_voxelyze():
    p = vz.VoxelyzeParams()
    assert p.mass == pytest.approx(1.0)                        # density 1e6 kg/m^3 x (1 cm)^3
    assert p.stable_dt() == pytest.approx(7.11762556e-4, rel=1e-8)   # what Voxelyze's CalcMaxDt prints
    assert p.dt() == pytest.approx(2.49116894e-4, rel=1e-8)
    lane = vz.lane_constants([p])[:, 0]
    L = vz._L
    assert lane[L["a1"]] == pytest.approx(5e4)                   # E A / L
    assert lane[L["b1"]] == pytest.approx(5e4)                   # 12 E I / L^3
    assert lane[L["b3"]] == pytest.approx(5e6 * 1e-8 / 12 * 2 / 0.01)
    assert lane[L["k_floor"]] == pytest.approx(1e5)


def test_lattice_bonds():
    a, b, axis, vox_bond, vox_role = vz.lattice_bonds(block(4, 4, 3))
    assert len(a) == 3 * 4 * 3 + 4 * 3 * 3 + 4 * 4 * 2 == 104
    cells = block(4, 4, 3)
    for e in range(len(a)):
        d = cells[b[e]] - cells[a[e]]
        assert d[axis[e]] == 1 and np.abs(d).sum() == 1
        assert vox_bond[a[e], 2 * axis[e]] == e and vox_bond[b[e], 2 * axis[e] + 1] == e


def test_resting_block_stays_at_rest():
    """A passive 4 x 4 x 3 block settles under gravity and then stays put: no drift, no jitter."""
    w = vz.VoxelyzeWorld(block(4, 4, 3), vz.VoxelyzeParams(**PASSIVE))
    w.run_until(1.0)
    c0 = w.centre()[:, 0].copy()
    w.run_until(2.0)
    c1 = w.centre()[:, 0]
    assert np.abs(c1[:2] - c0[:2]).max() < 1e-9                 # no lateral drift (m)
    assert abs(c1[2] - c0[2]) < 1e-8
    assert np.abs(w.velocity()).max() < 1e-6                      # residual speed (m/s)
    # the sag: bottom voxels carry two layers, the floor the whole body
    assert 0.0 < c0[2] < 0.015


def test_energy_never_grows_without_actuation():
    """Drop a passive 2 x 2 x 2 block from 5 mm: kinetic + potential + floor + bond energy
    never exceeds its initial value."""
    w = vz.VoxelyzeWorld(block(2, 2, 2), vz.VoxelyzeParams(**PASSIVE))
    w.pos[2] += 0.005
    e0 = w.energy()["total"][0]
    worst = -np.inf
    for _ in range(400):                                          # 0.5 s
        w.run(5)
        worst = max(worst, w.energy()["total"][0])
    assert worst <= e0 + 1e-12 * abs(e0)
    assert w.energy()["kinetic"][0] < 1e-6                        # and it has come to rest


def test_single_bond_frequency_matches_axial_stiffness():
    """Two free voxels on one bond, undamped: they oscillate at sqrt(2 E A / L / m)."""
    p = vz.VoxelyzeParams(gravity=0.0, floor=False, bond_damping=0.0, slow_damping=0.0, **PASSIVE)
    w = vz.VoxelyzeWorld(np.array([(0, 0, 0), (1, 0, 0)]), p)
    w.pos[0, 1] += 1e-5
    u = []
    for _ in range(4000):
        w.run(1)
        u.append(w.pos[0, 1, 0] - w.pos[0, 0, 0] - 0.01)
    u = np.array(u)
    up = np.flatnonzero((u[:-1] < 0) & (u[1:] >= 0))
    period = (up[-1] - up[0]) / (len(up) - 1) * w.dt
    omega = np.sqrt(2 * p.young * p.lattice_dim / p.mass)
    assert 2 * np.pi / period == pytest.approx(omega, rel=2e-3)
    assert np.abs(u).max() == pytest.approx(1e-5, rel=1e-3)      # no growth without damping


def test_single_bond_static_stiffness():
    """Pull the two voxels apart with +-F (damped): the bond stretches F / (E A / L)."""
    p = vz.VoxelyzeParams(gravity=0.0, floor=False, **PASSIVE)
    w = vz.VoxelyzeWorld(np.array([(0, 0, 0), (1, 0, 0)]), p)
    F = 1.0
    w.ext_force[0, 0] = -F
    w.ext_force[0, 1] = F
    w.run_until(1.0)
    rest = 0.5 * (w.scale[0, 0] + w.scale[1, 0])       # float32(0.01): Voxelyze stores sizes in float32
    stretch = w.pos[0, 1, 0] - w.pos[0, 0, 0] - rest
    assert stretch == pytest.approx(F / (p.young * p.lattice_dim), rel=1e-6)


@pytest.mark.parametrize("n", [3, 5])
def test_cantilever_tip_deflection_euler_bernoulli(n):
    """A chain of n voxels clamped at voxel 0, under its own weight: the tip deflection of
    Euler-Bernoulli beams with the voxels' weights at the nodes, sum P x_j^2 (3 x_n - x_j) / (6 E I)."""
    p = vz.VoxelyzeParams(floor=False, density=1e3, **PASSIVE)   # 1 g voxels: a small deflection
    cells = np.array([(i, 0, 0) for i in range(n)])
    fixed = np.zeros(n, bool)
    fixed[0] = True
    w = vz.VoxelyzeWorld(cells, p, fixed=fixed)
    w.run_until(3.0)
    L, E = p.lattice_dim, p.young
    EI = E * L ** 4 / 12
    P = p.mass * 9.81
    x = L * np.arange(1, n)
    expected = (P * x ** 2 * (3 * x[-1] - x)).sum() / (6 * EI)
    tip = w.pos[2, -1, 0] - 0.5 * L
    assert -tip == pytest.approx(expected, rel=0.01)
    assert np.abs(w.velocity()).max() < 1e-6


def test_friction_sticks_below_and_slides_above_mu_n():
    p = vz.VoxelyzeParams(**PASSIVE)
    w = vz.VoxelyzeWorld(np.array([(0, 0, 0)]), p, n_lanes=2)
    w.run_until(0.5)                                              # settle onto the floor
    weight = p.mass * 9.81
    w.ext_force[0, 0, 0] = 0.95 * p.mu_static * weight           # lane 0: below mu_s N
    w.ext_force[0, 0, 1] = 1.05 * p.mu_static * weight           # lane 1: above
    x0 = w.pos[0, 0].copy()
    t0 = w.t
    w.run_until(t0 + 0.2)
    moved = w.pos[0, 0] - x0
    assert moved[0] == 0.0                                        # static friction holds exactly
    # sliding: m dv/dt = F - mu_d N - c v, with Voxelyze's slow damping c = 0.01 * 2 sqrt(m E L)
    T = w.t - t0
    a = (1.05 * p.mu_static - p.mu_dynamic) * 9.81
    k = p.slow_damping * 2 * np.sqrt(p.mass * p.young * p.lattice_dim) / p.mass
    expected = a / k * (T - (1 - np.exp(-k * T)) / k)
    assert moved[1] == pytest.approx(expected, rel=0.01)


def _random_gaits(n, seed):
    rng = np.random.default_rng(seed)
    cells = block(4, 4, 3)
    sizes = np.maximum(0.25, 1 + 0.75 * rng.uniform(-1, 1, (len(cells), n)))
    phases = rng.uniform(-1, 1, (len(cells), n))
    return cells, sizes, phases


def test_bit_identical_across_batch_sizes():
    cells, sizes, phases = _random_gaits(7, 3)
    dt = vz.VoxelyzeParams().dt()
    results = {}
    for lanes in ([0], [0, 1, 2], list(range(7))):
        w = vz.VoxelyzeWorld(cells, vz.VoxelyzeParams(), n_lanes=len(lanes), sizes=sizes[:, lanes],
                             phases=phases[:, lanes], dt=dt)
        w.run(2500)                                               # past the start of actuation
        results[len(lanes)] = (w.pos.copy(), w.quat.copy(), w.linmom.copy())
    for k in (3, 7):
        for a, b in zip(results[1], results[k]):
            assert np.array_equal(a[..., 0], b[..., 0])
    for a, b in zip(results[3], results[7]):
        assert np.array_equal(a, b[..., :3])


def test_lanes_with_different_mass_are_independent():
    """A lane's result does not depend on the other lanes' morphology (same dt)."""
    cells, sizes, phases = _random_gaits(2, 4)
    dt = vz.VoxelyzeParams(mass_factor=0.1).dt()
    heavy = vz.VoxelyzeWorld(cells, [vz.VoxelyzeParams(), vz.VoxelyzeParams(mass_factor=0.1)], sizes=sizes,
                             phases=phases, dt=dt)
    alone = vz.VoxelyzeWorld(cells, vz.VoxelyzeParams(), sizes=sizes[:, :1], phases=phases[:, :1], dt=dt)
    heavy.run(500)
    alone.run(500)
    assert np.array_equal(heavy.pos[..., 0], alone.pos[..., 0])


def test_self_collision_repels_with_axial_stiffness():
    """Two unbonded voxels 1.4 L apart overlap their 0.75 (s1 + s2) spheres by 0.1 L: E L x 0.1 L apart."""
    p = vz.VoxelyzeParams(gravity=0.0, floor=False, **PASSIVE)
    w = vz.VoxelyzeWorld(np.array([(0, 0, 0), (2, 0, 0)]), p)
    assert list(zip(w.col_a, w.col_b)) == [(0, 1)]
    w.pos[0, 1] = w.pos[0, 0] + 1.4 * p.lattice_dim
    w.run(1)
    f = p.young * p.lattice_dim * 0.1 * p.lattice_dim
    assert w.col_force[0, 1, 0] == pytest.approx(f, rel=1e-9)
    assert w.col_force[0, 0, 0] == pytest.approx(-f, rel=1e-9)
    off = vz.VoxelyzeWorld(np.array([(0, 0, 0), (2, 0, 0)]), replace_params(p, self_collisions=False))
    off.pos[0, 1] = off.pos[0, 0] + 1.4 * p.lattice_dim
    off.run(1)
    assert np.abs(off.linmom).max() == 0.0


def replace_params(p, **kw):
    from dataclasses import replace
    return replace(p, **kw)


def test_collision_candidates_of_the_robot():
    """4 x 4 x 3: the 44 surface voxels, pairs more than 3 bonds apart."""
    cells = block(4, 4, 3)
    a, b, axis, vox_bond, vox_role = vz.lattice_bonds(cells)
    ca, cb = vz.collision_pairs(vox_bond, a, b)
    surface = (vox_bond < 0).any(axis=1)
    assert surface.sum() == 44
    manhattan = np.abs(cells[ca] - cells[cb]).sum(axis=1)
    expected = sum(1 for i, j in itertools.combinations(np.flatnonzero(surface), 2)
                   if np.abs(cells[i] - cells[j]).sum() > 3)
    assert (manhattan > 3).all() and len(ca) == expected


def _kriegman_random_gait(rng):
    """A random evo genotype as evosoro draws it (DirectEncoding, uniform in [-1, 1], sizes
    mirrored by enforce_symmetry), as Kriegman's (X, Y, Z) arrays."""
    s = rng.uniform(-1, 1, (4, 4, 3))
    s[:2] = s[::-1][:2]
    p = rng.uniform(-1, 1, (4, 4, 3))
    return s, p


def test_reproduces_voxelyze_final_dist_y():
    """Two random evo gaits through the real Voxelyze 0.9 (built from Kriegman's sources, fed the
    VXA evosoro writes for Evo.py) printed finalDistY -0.0764827 and 0.708775 voxels (the second
    folds the body and needs self-collision).  Our port reproduces both to their printed digits."""
    g0 = _kriegman_random_gait(np.random.default_rng(0))
    rng = np.random.default_rng(1)
    for _ in range(8):
        g7 = _kriegman_random_gait(rng)
    sizes, phases = [], []
    for s, p in (g0, g7):
        sizes.append(np.maximum(0.25, 1 + 0.75 * s).transpose(2, 1, 0).ravel())
        phases.append(p.transpose(2, 1, 0).ravel())
    out = vz.run_evo_gaits(np.array(sizes).T, np.array(phases).T)
    assert out["steps"] == 42149
    final_dist_y = out["distance"] * 4
    assert final_dist_y[0] == pytest.approx(-0.0764827, abs=1e-6)
    assert final_dist_y[1] == pytest.approx(0.708775, abs=1e-5)
    assert not out["rolled"].any()


def test_from_lattice_order_is_kriegmans_frame():
    lattice = np.array(list(itertools.product(range(4), range(4), range(3))))   # (x fwd, y lat, z)
    his = vz.from_lattice_order(lattice.T).T
    assert np.array_equal(his[:, [1, 0, 2]], vz.kriegman_cells())


def test_reproduces_voxelyze_evo_devo():
    """An evo-devo gait (start and end sizes and phases, interpolated over 0.5-10.5 s): the real
    Voxelyze printed finalDistY -0.784069 voxels."""
    rng = np.random.default_rng(11)
    s0, s1, p0, p1 = (rng.uniform(-1, 1, (4, 4, 3)) for _ in range(4))
    s0[:2] = s0[::-1][:2]
    s1[:2] = s1[::-1][:2]
    order = lambda a: a.transpose(2, 1, 0).ravel()[:, None]        # noqa: E731
    size = lambda v: np.maximum(0.25, 1 + 0.75 * order(v))          # noqa: E731
    out = vz.run_evo_gaits(size(s0), order(p0), final_sizes=size(s1), final_phases=order(p1))
    assert out["distance"][0] * 4 == pytest.approx(-0.784069, abs=1e-5)


# the branch-free scalar functions that let the lane loops vectorise, against libm

@njit(error_model="numpy")
def _rotvecs(q):
    out = np.empty((len(q), 3))
    for k in range(len(q)):
        out[k] = vz._rotvec(q[k, 0], q[k, 1], q[k, 2], q[k, 3])
    return out


@njit(error_model="numpy")
def _sines(x):
    out = np.empty_like(x)
    for k in range(len(x)):
        out[k] = vz._sin(x[k])
    return out


def _voxelyze_rotvec(q):
    """Vec3D.h ToRotationVector with libm's acos; its small-angle form 2 sqrt((2 - 2w) / (1 - w^2))
    written as 2 sqrt(2 / (1 + w)), the same function without the cancellation."""
    w = q[:, 0]
    sl = 1.0 - w * w
    wc = np.minimum(w, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(sl < vz.SLTHRESH_ACOS2SQRT, 2.0 * np.sqrt(2.0 / (1.0 + wc)), 2.0 * np.arccos(wc) / np.sqrt(sl))
    return np.where((sl <= 0.0)[:, None], 0.0, q[:, 1:] * f[:, None])


def test_rotation_vector_is_voxelyzes():
    """Every range of w: random rotations (w < 0 included), small angles on both sides of the
    5.6 degree switch, the identity and a half turn."""
    rng = np.random.default_rng(0)
    angle = np.concatenate([rng.uniform(0, 2 * np.pi, 20000), rng.uniform(0, 0.2, 20000), [0.0, np.pi, 1e-9]])
    axis = rng.normal(size=(len(angle), 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    q = np.column_stack([np.cos(angle / 2), axis * np.sin(angle / 2)[:, None]])
    ours, ref = _rotvecs(q), _voxelyze_rotvec(q)
    scale = np.maximum(np.abs(ref).max(axis=1), 1e-300)
    assert (np.abs(ours - ref).max(axis=1) / scale).max() < 1e-13
    assert np.array_equal(ours[angle == 0.0], np.zeros((1, 3)))
    moved = q[:, 0] < 1.0                         # at 1e-9 rad, w rounds to 1: no rotation, as in Voxelyze
    assert np.array_equal(ours[~moved], np.zeros(((~moved).sum(), 3)))
    # |rotation vector| = angle, to the 5.6 degree form's 2e-4 (which Voxelyze also applies near
    # w = -1, an angle near 2 pi, where it is wrong; bonds never turn that far)
    moved &= q[:, 0] > -0.99
    assert np.allclose(np.linalg.norm(ours[moved], axis=1), angle[moved], rtol=2e-4)


def test_sine_within_two_ulp_over_the_actuation_range():
    """The actuation's argument, 2 pi (t / T + phase), spans 0 to ~300 over a 10.5 s run."""
    rng = np.random.default_rng(1)
    x = np.concatenate([vz.TWO_PI_F * rng.uniform(-2, 50, 200000), np.arange(-8, 400) * np.pi / 4,
                        rng.uniform(-1, 1, 10000)])
    ours, ref = _sines(x), np.sin(x)
    assert (np.abs(ours - ref) <= 2 * np.spacing(np.maximum(np.abs(ref), 1e-3))).all()


def test_padded_batches_give_each_lane_its_own_result():
    """run_evo_gaits pads 5 lanes to 8 (whole registers); lanes 0 and 4 equal their runs alone."""
    cells, sizes, phases = _random_gaits(5, 5)
    order = vz.kriegman_cells()
    assert np.array_equal(cells, order)
    together = vz.run_evo_gaits(sizes, phases)
    for k in (0, 4):
        alone = vz.run_evo_gaits(sizes[:, k:k + 1], phases[:, k:k + 1])
        assert together["distance"][k] == alone["distance"][0]
        assert together["revolutions"][k] == alone["revolutions"][0]
    assert together["distance"].shape == (5,)


def test_a_light_robot_rolls_as_in_voxelyze():
    """The behaviour the paper's 3D story rests on: at 10 % of the adult mass a random gait
    (numpy seed 2, the second drawn) rolls 9.7 turns forward.  The real Voxelyze, fed the VXA
    evosoro writes at density 1e5, printed finalDistY 78.8605 voxels (19.7 body lengths)."""
    rng = np.random.default_rng(2)
    for _ in range(2):
        s, p = _kriegman_random_gait(rng)
    sizes = np.maximum(0.25, 1 + 0.75 * s).transpose(2, 1, 0).ravel()[:, None]
    out = vz.run_evo_gaits(sizes, p.transpose(2, 1, 0).ravel()[:, None], params=vz.VoxelyzeParams(mass_factor=0.1))
    assert out["steps"] == 133287
    assert out["distance"][0] * 4 == pytest.approx(78.8605, abs=1e-3)
    assert out["rolled"][0] and 9 < abs(out["revolutions"][0]) < 10.5


@pytest.mark.slow
def test_halving_voxelyzes_step_keeps_random_gaits():
    """The small version of the port's convergence check (python -m devoevo_gym.benchmarks.physics
    --voxelyze-gaits 20): 8 random adult evo gaits at half of Voxelyze's step rank as at its own
    (Spearman 0.98 measured) and move by at most 0.052 body lengths (0.1 allowed)."""
    from scipy import stats

    from devoevo_gym import validation as v
    from devoevo_gym.morphology import Morphology

    own = v.random_voxelyze_gaits(Morphology(), "evo", 8, seed=0)
    half = v.random_voxelyze_gaits(Morphology(), "evo", 8, seed=0, dt_factor=0.5)
    assert stats.spearmanr(own["fitness"], half["fitness"])[0] >= 0.9
    assert np.abs(own["fitness"] - half["fitness"]).max() < 0.1
    assert not own["rolled"].any() and not half["rolled"].any()


def test_voxelgait_v1_is_the_port_and_passes_the_env_checkers():
    """DevoEvo/VoxelGait-v1: Kriegman's robot on the port by default, for Gymnasium's and SB3's checkers."""
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    env = gym.make("DevoEvo/VoxelGait-v1", render_mode="rgb_array")
    assert env.unwrapped.robot.model == "voxelyze"
    check_env(env.unwrapped, skip_render_check=False)
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")    # the [rl] extra
    sb3_env_checker.check_env(gym.make("DevoEvo/VoxelGait-v1").unwrapped, warn=True)


@pytest.mark.parametrize("encoding", ["evo", "evo-devo"])
def test_the_vxa_genes_are_the_ports_gait(encoding):
    """The gene values written into VXA files for the real Voxelyze (benchmarks.real_voxelyze),
    sized by its max(MinTempFact, 1 + GrowthAmplitude v) on each of Kriegman's cells [X, Y, Z],
    are the start and end sizes and phases that the voxel robot gives the port, voxel by voxel."""
    from devoevo_gym.benchmarks import real_voxelyze as rv
    from devoevo_gym.robots import voxel as vx

    genotype = np.random.default_rng(3).uniform(0, 1, vx.n_genes(encoding))
    layers = rv.vxa_layers(genotype, encoding)
    tags = {"evo": ["InitialVoxelSize", "PhaseOffset"],
            "evo-devo": ["InitialVoxelSize", "FinalVoxelSize", "PhaseOffset", "FinalPhaseOffset"]}[encoding]
    assert list(layers) == tags
    genes = {k: vz.from_lattice_order(v)[0] for k, v in vx.decode(genotype, encoding).items()}   # Voxelyze's order
    start_size, start_phase = layers["InitialVoxelSize"], layers["PhaseOffset"]
    end_size = layers.get("FinalVoxelSize", start_size)
    end_phase = layers.get("FinalPhaseOffset", start_phase)
    for i, (X, Y, Z) in enumerate(vz.kriegman_cells()):
        assert max(0.25, 1 + 0.75 * start_size[X, Y, Z]) == genes["size_start"][i]
        assert max(0.25, 1 + 0.75 * end_size[X, Y, Z]) == genes["size_end"][i]
        assert start_phase[X, Y, Z] == genes["phase_start"][i]
        assert end_phase[X, Y, Z] == genes["phase_end"][i]
    for layer in layers.values():
        assert layer.shape == vz.KRIEGMAN_SHAPE
    assert np.array_equal(start_size, start_size[::-1]) and np.array_equal(end_size, end_size[::-1])   # mirrored
    assert len(np.unique(start_phase)) == start_phase.size                                           # one per voxel
    with pytest.raises(ValueError, match="genes"):
        rv.vxa_layers(genotype[:-1], encoding)


def test_the_real_voxelyze_asks_for_kriegmans_checkout(tmp_path):
    """A folder that is not a checkout of his repository, or no process to run, is a clear error."""
    from devoevo_gym.benchmarks import real_voxelyze as rv
    from devoevo_gym.robots import voxel as vx

    with pytest.raises(FileNotFoundError, match="checkout of skriegman/how-devo-can-guide-evo"):
        rv.build(tmp_path, tmp_path / "build")
    with pytest.raises(FileNotFoundError, match="checkout"):
        rv.write_vxa(tmp_path, tmp_path, 0, np.full(vx.n_genes("evo"), 0.5), 1.0)
    with pytest.raises(ValueError, match="jobs"):
        rv.run_gaits(np.full((1, vx.n_genes("evo")), 0.5), 1.0, tmp_path, jobs=0)


@pytest.mark.skipif("DEVOEVO_VOXELYZE_SOURCE" not in os.environ,
                    reason="set DEVOEVO_VOXELYZE_SOURCE to a checkout of skriegman/how-devo-can-guide-evo")
def test_a_rolling_gait_travels_as_far_in_the_real_voxelyze(tmp_path):
    """Gaits at mass 0.1, one of them rolling (seed 3's sixth: 23 turns, 32.8 body lengths), and an
    adult evo-devo gait, in the real Voxelyze built from Kriegman's sources travel what the port
    says, to 1e-9 body lengths (needs g++, make and the sources)."""
    from devoevo_gym import Morphology
    from devoevo_gym.benchmarks import real_voxelyze as rv
    from devoevo_gym.robots import voxel as vx

    source = Path(os.environ["DEVOEVO_VOXELYZE_SOURCE"])
    driver = rv.build(source, tmp_path)
    genotypes = np.random.default_rng(3).uniform(0, 1, (8, vx.n_genes("evo"))).astype(np.float32).astype(float)
    ours = vx.run_voxelyze_gaits([Morphology(mass=0.1)] * 8, vx.decode(genotypes))
    assert ours.rolled[5] and not ours.rolled[0]
    for i in (0, 5):
        real = rv.final_dist_y(driver, rv.write_vxa(source, tmp_path, i, genotypes[i], 0.1)) / vz.BODY_LENGTH_VOXELS
        assert real == pytest.approx(ours.distance[i], abs=1e-9)
    # and an evo-devo gait, grown within its episode
    genotype = np.random.default_rng(4).uniform(0, 1, (1, vx.n_genes("evo-devo"))).astype(np.float32).astype(float)
    ours = vx.run_voxelyze_gaits([Morphology()], vx.decode(genotype, "evo-devo"))
    real = rv.run_gaits(genotype, 1.0, source, build_dir=tmp_path, encoding="evo-devo")["distance"]
    assert real[0] == pytest.approx(ours.distance[0], abs=1e-9)


def test_recorded_gaits_give_their_recorded_fitness_on_this_machine():
    """Three gaits whose fitness a run recorded on another machine (an AVX-512 Zen 4, where LLVM's
    loops run on 8-double registers) travel what it recorded, to the last bit, on this one: a
    shuffler, and rollers of 52 and 63 turns at mass 0.25 and 0.1, which amplify any rounding
    difference (a study spread over machines resumes to the records of one run).  Their turns
    were recorded on an AVX2 machine after the turns took libm's atan2 (numpy's differs between
    CPUs), so for turns this checks other machines against that one.  A change of the model
    that moves the last bits fails here: bump its dynamics version and record them again."""
    import json

    import gymnasium as gym

    from devoevo_gym import Morphology
    from devoevo_gym.robots.voxel import DYNAMICS

    recorded = json.loads((Path(__file__).parent / "data" / "voxelyze_recorded_gaits.json").read_text())
    assert recorded["dynamics"] == DYNAMICS["voxelyze"], "the model changed: record these gaits again"
    for gait in recorded["gaits"]:
        env = gym.make(recorded["env"], morphology=Morphology(mass=gait["mass"]))
        env.reset(seed=0)
        _, fitness, _, _, info = env.step(np.array(gait["genotype"], dtype=np.float32))
        assert fitness == gait["fitness"], (gait["run"], fitness - gait["fitness"])
        assert info["revolutions"] == gait["revolutions"], gait["run"]
