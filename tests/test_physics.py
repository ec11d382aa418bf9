"""Physical behaviour of the engine and the starfish (not array shapes)."""

import math

import numpy as np
import pytest

from devoevo_gym.robots.starfish import make_world, run_gaits
from devoevo_gym.morphology import Morphology
from devoevo_gym.robots import starfish as sf
from tests.conftest import particle_body, particle_world


def test_starfish_counts():
    body = sf.build_body(Morphology())
    assert body.positions.shape == (108, 2)
    assert len(body.springs) == 264
    assert len(body.muscle_springs) == 96
    assert len(set(sf.MUSCLE_GROUPS)) == 12
    assert body.positions[:, 1].min() == pytest.approx(sf.DROP_GAP)
    # the hexagon is regular with side 3 m
    hexagon = body.positions[:6]
    sides = np.linalg.norm(hexagon - np.roll(hexagon, -1, axis=0), axis=1)
    assert np.allclose(sides, 3.0)


def test_settled_robot_stays_put():
    """Zero command, no noise: once settled, the adult robot does not creep or sink.

    The drop makes the two upward tentacles flop over and swing; they take
    about a minute to come to rest, so the robot settles for 100 s here.
    """
    world = make_world([Morphology()], [0], noise_std=0.0)
    world.run(20_000)
    start = world.centre()[:, 0].copy()
    world.run(sf.EPISODE_STEPS)
    end = world.centre()[:, 0]
    assert np.linalg.norm(end - start) < 0.01
    assert world.pos[1, :, 0].min() >= 0.0
    assert world.pos[1, :6, 0].min() > 1.0          # the hexagon rests on its tentacles
    lengths = world.spring_lengths()[:, 0]
    assert np.abs(lengths[sf.RIGID] / world.rest[sf.RIGID, 0] - 1).max() < 0.03


def test_rigid_springs_hold_length_during_actuation(rng):
    """Random gaits (the paper's initial population): rigid springs within 3 %.

    Tentacle tips slamming into the floor give brief peaks (a few steps);
    the hexagon keeps its shape throughout.
    """
    n = 8
    genotypes = rng.random((n, sf.N_GENES))
    world = make_world([Morphology()] * n, rng.integers(0, 2**63, n))
    amplitude, phase = sf.decode(genotypes)
    world.set_gait(sf.muscle_channels(amplitude.T), sf.muscle_channels(phase.T))
    rigid, hexagon = [], []
    while world.step < sf.EPISODE_STEPS:
        world.run(10)
        strain = np.abs(world.spring_lengths() / world.rest[:, :n] - 1)
        rigid.append(strain[sf.RIGID].max(axis=0))
        hexagon.append(strain[:12].max(axis=0))
    rigid, hexagon = np.array(rigid), np.array(hexagon)
    assert np.percentile(rigid, 99.9) < 0.03
    assert np.percentile(hexagon, 99.9) < 0.03
    assert rigid.max() < 0.05


@pytest.mark.slow
def test_no_nan_at_extreme_morphologies(rng):
    extremes = [Morphology(size, stiffness, mass, gravity)
                for size in (0.25, 2.0) for stiffness in (0.25, 4.0)
                for mass in (0.125, 8.0) for gravity in (0.0, 2.0)]
    morphologies = [m for m in extremes for _ in range(13)]        # 208 gaits
    genotypes = rng.random((len(morphologies), sf.N_GENES))
    genotypes[::2, 0::2] = 1.0
    world = make_world(morphologies, rng.integers(0, 2**63, len(morphologies)))
    result = run_gaits(world, genotypes)
    assert result["finite"].all()
    assert np.isfinite(world.pos).all() and np.isfinite(world.vel).all()
    assert np.isfinite(result["fitness"]).all()


def test_restitution():
    """A particle dropped on the floor leaves it at 0.2 of its impact speed."""
    world = particle_world(particle_body([[0.0, 5.0]]))
    vy = []
    for _ in range(400):
        world.run(1)
        vy.append(world.vel[1, 0, 0])
    vy = np.array(vy)
    impact = vy.min()
    rebound = vy[np.argmin(vy):].max()
    assert impact == pytest.approx(-math.sqrt(2 * 100 * 5), rel=0.03)
    assert rebound / -impact == pytest.approx(0.2, abs=0.02)
    # slow contacts do not bounce: the particle comes to rest on the floor
    world.run(2000)
    assert world.pos[1, 0, 0] == pytest.approx(0.0, abs=1e-9)
    assert abs(world.vel[1, 0, 0]) < 1e-9


# Resting velocities of the default (float32) solver jitter at ~1e-4 of g h, the velocity gravity
# adds every substep; the float64 solvers hold them below 1e-9.  Rest is checked on positions.
FLOAT32_JITTER = 1e-4


@pytest.mark.parametrize("mu", [0.5, 1.0])
def test_sliding_friction_deceleration(mu):
    """A block sliding on the floor decelerates at the dynamic mu * g (mu / 2)."""
    # a rigid 3 x 3 m square block, its two bottom particles on the floor
    square = [[0, 0], [3, 0], [3, 3], [0, 3]]
    springs = [(0, 1), (1, 2), (2, 3), (3, 0), (0, 2), (1, 3)]
    world = particle_world(particle_body(square, springs=springs, friction=mu))
    world.run(100)                                  # settle
    world.vel[0] += 20.0
    x0 = world.centre()[0, 0]
    world.run(40)                                    # 0.2 s of sliding
    v = world.vel[0, :, 0].mean()
    deceleration = (20.0 - v) / 0.2
    assert deceleration == pytest.approx(mu / 2 * 100, rel=0.05)
    world.run(1000)
    # static friction holds it: what is left is float32 rounding (velocities jitter by ~3e-5
    # m/s, ~2e-4 of the g h = 0.125 m/s that gravity adds every substep) and it goes nowhere
    assert abs(world.vel[0, :, 0]).max() < FLOAT32_JITTER
    expected = 20.0 ** 2 / (2 * mu / 2 * 100)
    assert world.centre()[0, 0] - x0 == pytest.approx(expected, rel=0.05)
    x1 = world.centre()[0, 0]
    world.run(1000)
    assert abs(world.centre()[0, 0] - x1) < 1e-6


def test_tips_grip_harder():
    body = sf.build_body(Morphology())
    assert np.all(body.friction[sf.TIPS] == 1.0)
    others = np.setdiff1d(np.arange(sf.N_NODES), sf.TIPS)
    assert np.all(body.friction[others] == 0.5)


def test_body_angle_unwraps_many_revolutions():
    """A spinning rigid hexagon in zero gravity: tracked angle = omega * t."""
    angles = np.deg2rad(-30 + 60 * np.arange(6))
    hexagon = 3 * np.stack([np.cos(angles), np.sin(angles)], axis=1) + [0, 50]
    springs = [(i, (i + 1) % 6) for i in range(6)] + [(i, (i + 2) % 6) for i in range(6)]
    world = particle_world(particle_body(hexagon, springs=springs), gravity=0.0)
    omega = 3.0                                       # rad/s, counter-clockwise
    rel = world.pos[:, :, 0] - world.centre()[:, :1]
    world.vel[0, :, 0] = -omega * rel[1]
    world.vel[1, :, 0] = omega * rel[0]
    world.run(2000)                                   # 10 s: 4.77 turns
    turns = world.track_angle[0] / (2 * math.pi)
    assert turns == pytest.approx(omega * 10 / (2 * math.pi), rel=0.01)


def test_fitness_and_revolutions_match_a_hand_check(rng):
    genotype = rng.random((1, sf.N_GENES))
    key = [123]
    result = run_gaits(make_world([Morphology()], key), genotype)
    # replay, recording the trajectory every 5 steps, and recompute by hand
    world = make_world([Morphology()], key)
    amplitude, phase = sf.decode(genotype)
    world.set_gait(sf.muscle_channels(amplitude.T), sf.muscle_channels(phase.T))
    world.run(sf.SETTLE_STEPS)
    trajectory = [world.pos[:, :, 0].copy()]
    while world.step < sf.EPISODE_STEPS:
        world.run(min(5, sf.EPISODE_STEPS - world.step))
        trajectory.append(world.pos[:, :, 0].copy())
    trajectory = np.array(trajectory)                  # (T, 2, N)
    centre = trajectory[:, :, :6].mean(axis=2)
    heading = trajectory[:, :, 0] - centre
    angle = np.unwrap(np.arctan2(heading[:, 1], heading[:, 0]))
    assert result["fitness"][0] == pytest.approx(centre[-1, 0] - centre[0, 0], abs=1e-9)
    assert result["revolutions"][0] == pytest.approx((angle[-1] - angle[0]) / (2 * math.pi), abs=1e-6)
    assert result["rolled"][0] == (abs(result["revolutions"][0]) >= 2)


def test_motor_noise_statistics():
    """Counter-based motor noise: zero mean, variance 1e-4, independent lanes."""
    from devoevo_gym.physics.kernel import _unit_normal

    values = np.array([_unit_normal(np.uint64(99), np.uint64(i)) for i in range(200_000)])
    assert abs(values.mean()) < 0.01
    assert values.var() == pytest.approx(1.0, rel=0.02)
    other = np.array([_unit_normal(np.uint64(100), np.uint64(i)) for i in range(200_000)])
    assert abs(np.corrcoef(values, other)[0, 1]) < 0.01


# --- the same kernel in 3D ---------------------------------------------------------

def cube_body(size=1.0, radius=0.5, friction=1.0):
    corners = np.array([[x, y, z] for x in (0, size) for y in (0, size) for z in (0, size)], dtype=float)
    corners[:, 2] += radius
    springs = [(i, j) for i in range(8) for j in range(i + 1, 8)]          # all pairs: rigid
    body = particle_body(corners, springs=springs, friction=friction)
    body.radius = np.full(8, radius)
    return body


def test_3d_cube_rests_on_its_contact_radius():
    world = particle_world(cube_body(), gravity=9.81)
    assert world.pos.shape[0] == 3
    world.run(2000)
    assert world.pos[2, :, 0].min() == pytest.approx(0.5, abs=1e-6)       # bottom spheres touch the floor
    assert np.abs(world.vel).max() < FLOAT32_JITTER
    settled = world.pos.copy()
    world.run(2000)
    assert np.abs(world.pos - settled).max() < 1e-6                         # at rest: it goes nowhere
    assert np.abs(world.spring_lengths()[:, 0] / world.rest[:, 0] - 1).max() < 1e-3


def test_3d_friction_is_a_disc():
    """Sliding diagonally, the cube decelerates at mu_dynamic * g along its velocity."""
    world = particle_world(cube_body(friction=1.0), gravity=9.81)
    world.run(500)
    direction = np.array([3.0, 4.0]) / 5.0
    world.vel[0] += 2.0 * direction[0]
    world.vel[1] += 2.0 * direction[1]
    world.run(20)                                                          # 0.1 s
    v = world.vel[:2, :, 0].mean(axis=1)
    assert np.allclose(v / np.linalg.norm(v), direction, atol=1e-6)       # no sideways drift
    deceleration = (2.0 - np.linalg.norm(v)) / 0.1
    assert deceleration == pytest.approx(0.5 * 9.81, rel=0.05)


def test_3d_restitution_with_radius():
    body = particle_body([[0.0, 0.0, 3.0]])
    body.radius = np.array([0.25])
    world = particle_world(body, gravity=100.0)
    vz = []
    for _ in range(300):
        world.run(1)
        vz.append(world.vel[2, 0, 0])
    impact = min(vz)
    assert impact == pytest.approx(-np.sqrt(2 * 100 * 2.75), rel=0.03)
    assert max(vz[int(np.argmin(vz)):]) / -impact == pytest.approx(0.2, abs=0.02)
    assert world.pos[2, 0, 0] >= 0.25 - 1e-9


def test_threads_do_not_change_results(rng):
    """World.run splits the lanes over threads if asked: the same bits as one pass."""
    genotypes = rng.random((20, sf.N_GENES))
    keys = rng.integers(0, 2**63, 20)
    morphologies = [Morphology(mass=0.125)] * 10 + [Morphology(stiffness=4)] * 10

    def fitness(threads):
        world = make_world(morphologies, keys)
        world.threads = threads
        return run_gaits(world, genotypes, steps=3000)["fitness"]

    one_pass = fitness(1)
    assert np.array_equal(fitness(2), one_pass)
    assert np.array_equal(fitness(3), one_pass)          # tiles of 8, 8 and 4 lanes


def test_light_robots_take_the_substeps_that_resolve_their_rigid_links():
    """The default solver takes 4 substeps, and more for a robot whose stiffest spring a
    substep of dt/4 does not resolve (2 radians a substep), up to 16; the paper's, always 1."""
    cases = {Morphology(): 4, Morphology(stiffness=4): 4, Morphology(mass=0.25): 5, Morphology(mass=0.125): 8,
             Morphology(mass=1 / 16): 10, Morphology(mass=1 / 64): 16}
    with pytest.warns(UserWarning, match="outside the range"):   # mass 1/64
        world = make_world(list(cases), np.arange(len(cases)))
    assert world.lane_substeps[:len(cases)].tolist() == list(cases.values())
    # at 16, mass 1/64's rigid links are still held at 2 radians a substep: softened, not unstable
    h = world.dt / world.lane_substeps
    w = world.inv_mass[world.spring_a] + world.inv_mass[world.spring_b]
    assert (np.sqrt(world.stiffness * w) * h).max(axis=0)[:len(cases)] == pytest.approx(
        [1.25, 1.25, 2.0, 1.77, 2.0, 2.0], abs=0.01)
    assert (make_world([Morphology(mass=0.125)], [0], solver="paper").lane_substeps == 1).all()


def test_a_robot_moves_the_same_whatever_robots_share_its_world(rng):
    """Lanes of different substep counts run as separate groups: a light robot in a World of
    heavy ones (any threads) or copied into one follows its trajectory alone, bit for bit."""
    morphologies = [Morphology(), Morphology(mass=1 / 16), Morphology(stiffness=4), Morphology(mass=0.125)]
    genotypes = rng.random((4, sf.N_GENES))
    keys = rng.integers(0, 2**63, 4)
    alone = [run_gaits(make_world([m], [k]), g[None], steps=3000)["fitness"][0]
             for m, k, g in zip(morphologies, keys, genotypes)]
    for threads in (1, 2):
        world = make_world(morphologies, keys)
        world.threads = threads
        assert np.array_equal(run_gaits(world, genotypes, steps=3000)["fitness"], alone)
    # a light robot copied into an adult World keeps its own substeps
    light = make_world([morphologies[1]], keys[1:2])
    adults = make_world([Morphology()] * 2, keys[:2])
    adults.copy_lanes(light, [0], [1])
    assert adults.lane_substeps[:2].tolist() == [4, 10]
    light.run(500)
    adults.run(500)
    assert np.array_equal(adults.pos[..., 1], light.pos[..., 0])


def test_one_morphology_takes_the_shared_coefficient_path_bit_for_bit(rng):
    """A batch of one morphology (a generation) loads its masses and spring coefficients once a
    particle or spring instead of once a lane; beside a robot of another morphology the same robots
    take the general path, and move the same, bit for bit.  copy_lanes keeps the flag true."""
    genotypes = rng.random((9, sf.N_GENES))
    keys = rng.integers(0, 2**63, 9)
    shared = make_world([Morphology()] * 8, keys[:8])
    mixed = make_world([Morphology()] * 8 + [Morphology(stiffness=2)], keys)
    assert shared.system.uniform and not mixed.system.uniform
    assert mixed.lane_substeps.tolist() == [4] * len(mixed.lane_substeps)     # one group, one kernel call
    assert np.array_equal(run_gaits(shared, genotypes[:8], steps=2000)["fitness"],
                          run_gaits(mixed, genotypes, steps=2000)["fitness"][:8])
    shared.copy_lanes(mixed, [8], [0])
    assert not shared.system.uniform
    shared.copy_lanes(mixed, [1], [0])
    assert shared.system.uniform


def test_libm_functions_are_the_c_librarys_value_by_value():
    """devoevo_gym.physics.libm: numpy's shapes (broadcasting atan2), the C library's values,
    which do not depend on the CPU's vector extensions as numpy's own do."""
    from devoevo_gym.physics import libm

    x = np.random.default_rng(3).uniform(-10.0, 10.0, (3, 5))
    for ours, theirs in ((libm.sin, math.sin), (libm.cos, math.cos), (libm.exp, math.exp)):
        out = ours(x)
        assert out.shape == x.shape and out.dtype == np.float64
        assert [theirs(v) for v in x.ravel().tolist()] == out.ravel().tolist()
    assert libm.log(np.arange(1, 5)).tolist() == [math.log(k) for k in range(1, 5)]
    y = x[:, :1]
    out = libm.atan2(y, x[0])
    assert out.shape == (3, 5)
    assert out.tolist() == [[math.atan2(y[i, 0], x[0, j]) for j in range(5)] for i in range(3)]
    edges = [0.0, -0.0, 1.0, -1.0, math.inf, -math.inf]
    grid = np.array([(a, b) for a in edges for b in edges])
    got = libm.atan2(grid[:, 0], grid[:, 1])
    want = [math.atan2(a, b) for a, b in grid.tolist()]
    assert [math.copysign(1.0, v) for v in got] == [math.copysign(1.0, v) for v in want] and got.tolist() == want
    assert libm.cos(0.0).shape == () and libm.sin(np.zeros((0, 3))).shape == (0, 3)


def test_what_feeds_the_kernels_takes_libm_not_numpys_dispatched_functions():
    """numpy's transcendental ufuncs take their own code on AVX-512 CPUs; host code that feeds a
    simulation or a record calls devoevo_gym.physics.libm (or math) instead.  Compiled kernels
    call libm themselves; drawing and RL observations are not records."""
    import ast
    from pathlib import Path

    dispatched = {"sin", "cos", "tan", "exp", "exp2", "expm1", "log", "log2", "log10", "log1p", "arctan2",
                  "arctan", "arcsin", "arccos", "power", "sinh", "cosh", "tanh", "cbrt"}
    allowed = {"observe", "draw", "draw_voxel_robot", "draw_voxelyze_robot", "draw_closed_loop"}
    root = Path(__file__).resolve().parents[1]
    files = [*(root / "devoevo_gym" / "physics").glob("*.py"), *(root / "devoevo_gym" / "robots").glob("*.py"),
             root / "devoevo_gym" / "development.py", root / "devoevo_gym" / "morphology.py",
             *(root / "agents").glob("*.py")]
    found = []
    for path in files:
        tree = ast.parse(path.read_text())

        def visit(node, where):
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
                compiled = any("njit" in ast.unparse(d) or "vectorize" in ast.unparse(d)
                               for d in getattr(node, "decorator_list", []))
                if compiled or node.name in allowed:
                    return
                where = node.name
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in dispatched
                    and isinstance(node.func.value, ast.Name) and node.func.value.id == "np"):
                found.append(f"{path.relative_to(root)}:{node.lineno} np.{node.func.attr} in {where}")
            for child in ast.iter_child_nodes(node):
                visit(child, where)

        visit(tree, "<module>")
    assert not found, found
