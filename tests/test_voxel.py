"""The 3D voxel robot: lattice physics in the shared engine, actuation, genotypes, gait and closed-loop envs."""

import dataclasses

import numpy as np
import pytest

from devoevo_gym import Morphology
from devoevo_gym.physics import World
from devoevo_gym.robots import voxel


def settle(body, seconds=3.0):
    world = World([body], gravity=voxel.GRAVITY, noise_std=0.0, noise_keys=[0], dt=voxel.DT, restitution=0.0)
    world.set_offsets(np.ones((body.n_channels, 1)))          # every voxel at its nominal scale
    world.run(round(seconds / voxel.DT))
    return world


def test_lattice_springs():
    pairs, lengths, _ = voxel.lattice_springs((4, 4, 3))
    assert (lengths == 1).sum() == 3 * 4 * 3 + 4 * 3 * 3 + 4 * 4 * 2      # face neighbours
    assert (lengths == 2).sum() == 2 * 4 * 3 + 4 * 2 * 3 + 4 * 4 * 1      # second neighbours
    assert len(np.unique(np.sort(pairs, axis=1), axis=0)) == len(pairs)


def test_lattice_keeps_its_shape_on_the_floor():
    body = voxel.build_body()
    world = settle(body)
    strain = np.abs(world.spring_lengths()[:, 0] / world.rest[:, 0] - 1)
    assert strain.max() < 0.03
    assert np.abs(world.vel).max() < 1e-6                                   # at rest
    height = world.pos[2, :, 0].max() - world.pos[2, :, 0].min()
    assert height == pytest.approx(2 * voxel.VOXEL, rel=0.03)               # 3 layers, centre to centre
    assert world.pos[2, :, 0].min() == pytest.approx(0.5 * voxel.VOXEL, abs=1e-4)


def test_sag_is_proportional_to_mass():
    nominal = 2 * voxel.VOXEL
    sag = {}
    for mass in (1.0, 4.0):
        world = settle(voxel.build_body(Morphology(mass=mass)))
        sag[mass] = nominal - (world.pos[2, :, 0].max() - world.pos[2, :, 0].min())
    assert sag[1.0] > 0
    assert sag[4.0] / sag[1.0] == pytest.approx(4.0, rel=0.15)


def test_bad_sizes():
    with pytest.raises(ValueError, match="sizes"):
        voxel.build_body(sizes=np.zeros(48))
    with pytest.raises(ValueError, match="sizes"):
        voxel.build_body(sizes=np.ones(47))


# --- actuation and the gait environment -------------------------------------------------

import gymnasium as gym  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import devoevo_gym  # noqa: E402,F401
from devoevo_gym.robots.voxel import GROWTH_STEPS, SETTLE_STEPS, make_world, run_voxel_gaits  # noqa: E402


def genotype(size_gene=0.5, phase_gene=0.5, encoding="evo"):
    n_sizes = 24
    g = np.full(voxel.n_genes(encoding), phase_gene)
    g[:n_sizes] = size_gene
    if encoding == "evo-devo":
        g[n_sizes:2 * n_sizes] = size_gene
    return g


def voxel_scales(world):
    """Each voxel's current scale, read back from an axial spring's rest length."""
    pairs, lengths, _ = voxel.lattice_springs()
    return world.rest[(lengths == 1)[: len(pairs)], 0] / voxel.VOXEL


def test_phase_zero_voxels_pulse_as_0_14_sin_2pi_4t():
    genes = voxel.decode(genotype(0.5, 0.5))                  # size factor 1, phase 0
    world = make_world([Morphology()], genes["size_start"])
    seen = []
    run_voxel_gaits(world, genes, on_chunk=lambda w: seen.append((w.step, voxel_scales(w).mean())))
    for step, scale in seen[1:40]:
        t = (step - 1 - SETTLE_STEPS) * voxel.DT            # the rest length of the chunk's last step
        assert scale == pytest.approx(1 + 0.14 * np.sin(2 * np.pi * 4 * t), abs=1e-9)


def test_actuation_is_added_in_nominal_units_and_attenuated_below_nominal_size():
    """VXS_Voxel.cpp: scale = s + 0.14 min(1, (s - 0.25) / 0.75) sin(...) in nominal units, not
    s (1 + 0.14 min(1, s) sin(...)), which made large voxels up to 75 % stronger."""
    sizes = np.array([[0.25, 0.5, 0.625, 1.0, 1.3, 1.75]])
    offset, amplitude, _ = voxel.gait_channels(sizes, np.zeros((1, 6)))
    assert offset[:, 0].tolist() == sizes[0].tolist()
    assert amplitude[:, 0] == pytest.approx([0.0, 0.14 / 3, 0.07, 0.14, 0.14, 0.14], abs=1e-15)
    genes = voxel.decode(genotype(0.7, 0.5))                  # size factor 1.3, phase 0
    assert genes["size_start"] == pytest.approx(1.3)
    world = make_world([Morphology()], genes["size_start"])
    seen = []
    run_voxel_gaits(world, genes, on_chunk=lambda w: seen.append((w.step, voxel_scales(w).mean())))
    for step, scale in seen[1:40]:
        t = (step - 1 - SETTLE_STEPS) * voxel.DT
        assert scale == pytest.approx(1.3 + 0.14 * np.sin(2 * np.pi * 4 * t), abs=1e-9)


def test_scale_limits():
    """Voxelyze keeps a voxel's previous scale past 0.25 and 1.75, the engine clamps: the lower
    limit is never reached under the amplitude law, and at the upper one the clamp and the hold
    differ by less than one step's change of the pulse."""
    s = np.linspace(0.25, 1.75, 601)
    assert (s - voxel.actuation_amplitude(s) >= voxel.SCALE_BOUNDS[0] - 1e-12).all()
    assert (s + voxel.actuation_amplitude(s) > voxel.SCALE_BOUNDS[1]).any()
    genes = voxel.decode(genotype(1.0, 0.5))                  # size factor 1.75: 1.75 + 0.14 > cap
    world = make_world([Morphology()], genes["size_start"])
    peak = []
    run_voxel_gaits(world, genes, on_chunk=lambda w: peak.append(voxel_scales(w).max()))
    assert max(peak) == pytest.approx(1.75)
    # Voxelyze's hold (VXS_Voxel.cpp, "apply limits to scale") on our 2 ms grid, against the clamp
    t = np.arange(0, 2.0, voxel.DT)
    target = 1.75 + 0.14 * np.sin(2 * np.pi * 4 * t)
    held, last = [], 1.75
    for x in target:
        if (x < last and x < 0.25) or (x > last and x > 1.75):
            x = last
        held.append(x)
        last = x
    gap = np.abs(np.array(held) - np.minimum(target, 1.75))
    assert 0 < gap.max() <= 0.14 * 2 * np.pi * 4 * voxel.DT


def test_voxels_grow_from_nominal_to_their_size_in_the_first_quarter_second():
    """VXS_Voxel.cpp, "Prenatal linear development": a voxel starts at nominal size and reaches
    its genetic size linearly at half the 0.5 s settling time."""
    from devoevo_gym.robots.voxel import grow_and_settle

    assert voxel.prenatal_sizes([1.75, 0.25], 0.0).tolist() == [1.0, 1.0]
    assert voxel.prenatal_sizes([1.75, 0.25], 0.125).tolist() == [1.375, 0.625]
    assert voxel.prenatal_sizes([1.75, 0.25], 0.25).tolist() == voxel.prenatal_sizes([1.75, 0.25], 0.4).tolist()
    g = genotype(1.0, 0.5)
    g[:12] = 0.0                                              # half the pairs at size 0.25, half at 1.75
    genes = voxel.decode(g)
    sizes = genes["size_start"][0]
    assert set(sizes) == {0.25, 1.75}
    world = make_world([Morphology()], genes["size_start"])
    half = world.radius[:, :1].copy()
    assert (world.ch_offset[:, 0] == 1.0).all() and (half == 0.5 * voxel.VOXEL).all()    # nominal at t = 0
    grow_and_settle(world, genes["size_start"], genes["phase_start"], half, until_step=63)
    ramp = 1 + 62 * voxel.DT / 0.25 * (sizes - 1)                    # the sizes of the last step run
    assert world.ch_offset[:, 0] == pytest.approx(ramp) and world.radius[:, 0] == pytest.approx(half[:, 0] * ramp)
    assert world.step < world.actuation_step                         # no pulse yet
    grow_and_settle(world, genes["size_start"], genes["phase_start"], half)
    assert world.step == SETTLE_STEPS and world.ch_offset[:, 0] == pytest.approx(sizes)
    assert world.radius[:, 0] == pytest.approx(half[:, 0] * sizes)
    # a uniformly grown lattice keeps its shape and comes to rest by 0.5 s
    genes = voxel.decode(genotype(1.0, 0.5))
    world = make_world([Morphology()], genes["size_start"])
    grow_and_settle(world, genes["size_start"], genes["phase_start"], world.radius[:, :1].copy())
    assert np.abs(world.spring_lengths()[:, 0] / world.rest[:, 0] - 1).max() < 0.03
    assert np.abs(world.vel[:, :, 0]).max() < 1e-4
    assert (world.pos[2, :, 0] - world.radius[:, 0]).min() == pytest.approx(0.0, abs=1e-5)     # on the floor


def test_size_genes_are_mirror_symmetric_about_the_direction_of_travel():
    g = np.random.default_rng(0).random(72)
    sizes = voxel.decode(g)["size_start"][0].reshape(4, 4, 3)        # lattice (x forward, y lateral, z)
    assert np.array_equal(sizes, sizes[:, ::-1])                     # left-right
    assert not np.array_equal(sizes, sizes[::-1])                    # not front-back
    # in Kriegman's arrays (X lateral, Y forward, Z): networks.py's enforce_symmetry copies X >= 2 onto X < 2
    his = np.empty(48)
    his[voxel.kriegman_index()] = sizes.ravel()
    his = his.reshape(4, 4, 3)
    assert np.array_equal(his[:2], his[::-1][:2]) and not np.array_equal(his[0], his[1])
    # size gene k is written on its rate group's voxel (X >= 2) and its mirror; phase gene p is voxel p
    groups = voxel.rate_groups("evo")
    assert [len(b) for b in groups] == [24, 48] and groups[1] == list(range(48))
    base = voxel.decode(np.full(72, 0.5))
    for k in (0, 7, 23):
        h = np.full(72, 0.5)
        h[k] = 1.0
        changed = np.flatnonzero(voxel.decode(h)["size_start"][0] != base["size_start"][0])
        X, rest = divmod(groups[0][k], 12)
        assert X >= 2 and sorted(voxel.kriegman_index()[changed]) == sorted([groups[0][k], (3 - X) * 12 + rest])
        h = np.full(72, 0.5)
        h[24 + k] = 1.0
        changed = np.flatnonzero(voxel.decode(h)["phase_start"][0] != base["phase_start"][0])
        assert voxel.kriegman_index()[changed].tolist() == [k]
    assert voxel.rate_groups("evo-devo") == [groups[0], groups[0], groups[1], groups[1]]


def test_a_robot_with_mirrored_phases_moves_symmetrically_about_its_direction_of_travel():
    """Its sizes mirrored about the x-z plane (which holds the direction of travel, x), and
    its phases too: the lattice settles and starts to move as its own mirror image."""
    from devoevo_gym.robots.voxel import grow_and_settle

    rng = np.random.default_rng(5)
    his_phases = rng.random((4, 4, 3))
    his_phases[:2] = his_phases[::-1][:2]                           # Kriegman's X (our y) mirrored
    genes = voxel.decode(np.r_[rng.random(24), his_phases.ravel()])
    world = make_world([Morphology()], genes["size_start"])
    grow_and_settle(world, genes["size_start"], genes["phase_start"], world.radius[:, :1].copy())
    world.run(50)                                                    # and 0.1 s of actuation
    index = np.arange(48).reshape(4, 4, 3)

    def asymmetry(axis):
        p = world.pos[:, :, 0]
        q = p[:, index[::-1].ravel() if axis == 0 else index[:, ::-1].ravel()].copy()
        q[axis] = 2 * p[axis].mean() - q[axis]
        return np.abs(p - q).max()

    assert asymmetry(1) < 1e-3 * voxel.VOXEL                         # left-right: a mirror image
    assert asymmetry(0) > 1e-2 * voxel.VOXEL                         # front-back: not


def test_evo_devo_interpolates_size_and_phase():
    g = genotype(0.5, 0.5, "evo-devo")
    g[24:48] = 1.0                                            # end size 1.75
    g[-48:] = 0.75                                            # end phase 0.5 cycles
    genes = voxel.decode(g, "evo-devo")
    world = make_world([Morphology()], genes["size_start"])
    offsets = {}
    run_voxel_gaits(world, genes, on_chunk=lambda w: offsets.setdefault(w.step, (w.ch_offset[0, 0],
                                                                                   w.ch_sin[0, 0],
                                                                                   w.radius[0, 0])))
    start, end = SETTLE_STEPS, round(10.5 / voxel.DT)
    mid = start + (end - start) // 2
    assert offsets[start][0] == 1.0                          # 0.5 s: the start size
    assert offsets[mid + GROWTH_STEPS][0] == pytest.approx(1.375, abs=1e-3)   # 5.5 s: halfway
    assert offsets[end][0] == pytest.approx(1.75, abs=2e-3)         # 10.5 s: the end size
    assert offsets[mid + GROWTH_STEPS][1] == pytest.approx(np.sin(2 * np.pi * 0.25), abs=1e-2)
    # the floor contact follows the voxel's size: radius half its side
    assert offsets[start][2] == 0.5 * voxel.VOXEL
    assert offsets[mid + GROWTH_STEPS][2] == pytest.approx(0.5 * voxel.VOXEL * 1.375, rel=1e-3)


def test_a_lighter_robot_follows_its_actuation_faster():
    """A step in every voxel's scale, in free fall: the lattice reaches half its
    new length after a time proportional to sqrt(mass) (the springs' natural
    period), a quarter of the mass in half the time."""
    dt = 0.00025                                             # fine steps: the physics, not the discretisation
    half_time = {}
    for mass in (0.25, 1.0):
        world = World([voxel.build_body(Morphology(mass=mass))], gravity=0.0, noise_std=0.0, noise_keys=[0],
                      dt=dt, restitution=0.0)
        world.pos[2] += 0.05                                 # off the floor
        world.set_offsets(np.full((48, 1), 1.1))             # every voxel 10 % larger: 3 cm -> 3.3 cm
        steps = 0
        while world.pos[0, :, 0].max() - world.pos[0, :, 0].min() < 0.0315:
            world.run(1)
            steps += 1
        half_time[mass] = steps * dt
    assert half_time[1.0] / half_time[0.25] == pytest.approx(2.0, rel=0.1)


@pytest.mark.parametrize("encoding", ["evo", "evo-devo"])
def test_voxel_env_checker_and_batch_identity(encoding):
    env = gym.make("DevoEvo/VoxelGait-v0", encoding=encoding)
    check_env(env.unwrapped, skip_render_check=True)
    genotypes = np.random.default_rng(1).random((3, voxel.n_genes(encoding))).astype(np.float32)
    vec = gym.make_vec("DevoEvo/VoxelGait-v0", num_envs=3, encoding=encoding)
    vec.reset(seed=0)
    rewards = vec.step(genotypes)[1]
    env.reset(seed=2)
    assert env.step(genotypes[2])[1] == rewards[2]


def test_bad_voxel_genotypes():
    env = gym.make("DevoEvo/VoxelGait-v0")
    env.reset(seed=0)
    for bad, message in ((np.zeros(71), "shape"), (np.full(72, np.nan), "NaN"), (np.full(72, 1.2), r"\[0, 1\]")):
        with pytest.raises(ValueError, match=message):
            env.step(bad)
    with pytest.raises(ValueError, match="encoding"):
        gym.make("DevoEvo/VoxelGait-v0", encoding="devo")


def test_voxel_rendering_and_video(tmp_path):
    from devoevo_gym.rendering import record_gait

    env = gym.make("DevoEvo/VoxelGait-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (400, 640, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 5          # cubes, shaded, over a grid
    info = record_gait(np.random.default_rng(2).random(72), tmp_path / "voxel.gif", env_id="DevoEvo/VoxelGait-v0")
    assert (tmp_path / "voxel.gif").stat().st_size > 10_000 and info["finite"]


def test_global_damping_slows_a_free_lattice_exponentially():
    """Voxelyze's SlowDampingZ: a lattice coasting in zero gravity loses speed as
    exp(-c t / m) with c = 2 * 0.01 * sqrt(m E s)."""
    body = voxel.build_body()
    world = World([body], gravity=0.0, noise_std=0.0, noise_keys=[0], dt=voxel.DT, restitution=0.0)
    world.set_offsets(np.ones((48, 1)))
    world.pos[2] += 0.05
    world.vel[0] = 1.0
    world.run(round(0.5 / voxel.DT))
    rate = 2 * voxel.GLOBAL_DAMPING * np.sqrt(voxel.YOUNG * voxel.VOXEL / voxel.VOXEL_MASS)
    # float32 velocities: 1000 substeps of rounding (7e-6 measured; float64 is exact to 1e-15)
    assert world.vel[0, :, 0].mean() == pytest.approx(np.exp(-rate * 0.5), rel=3e-5)


# --- the closed-loop environment ---------------------------------------------------------

from devoevo_gym.envs.voxel import VoxelVectorEnv  # noqa: E402
from devoevo_gym.robots.voxel import OBS_SIZE as VOXEL_OBS_SIZE  # noqa: E402

CLOSED = "DevoEvo/Voxel-v0"


def test_closed_loop_voxel_env_checkers():
    check_env(gym.make(CLOSED).unwrapped, skip_render_check=False)
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3_env_checker.check_env(gym.make(CLOSED).unwrapped, warn=True)
    assert isinstance(gym.make_vec(CLOSED, num_envs=2), VoxelVectorEnv)


def test_closed_loop_voxel_episode_rests_when_idle_and_moves_when_pulsed():
    env = gym.make(CLOSED)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (VOXEL_OBS_SIZE,) and obs.dtype == np.float32
    assert np.abs(obs[144:288]).max() < 1e-3                      # settled: every voxel at rest
    total, steps, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(np.zeros(48, np.float32))
        total, steps, done = total + reward, steps + 1, terminated or truncated
    assert truncated and not terminated and steps == 500 and obs[291] == pytest.approx(1.0)
    assert abs(info["distance"]) < 1e-3 and total == pytest.approx(info["distance"], abs=1e-9)
    # a travelling wave of scale commands through the closed loop moves the robot
    env.reset(seed=0)
    phase = np.arange(4).repeat(12) / 4                           # one phase per x slice
    for k in range(500):
        info = env.step(np.sin(2 * np.pi * (4 * k * 0.02 - phase)).astype(np.float32))[4]
    assert abs(info["distance"]) > 0.1


def test_closed_loop_voxel_commands_set_scales_clip_and_reject_nan():
    env = gym.make(CLOSED)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(48, np.nan))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(47))
    a = env.unwrapped
    a.reset()
    big = a.step(np.full(48, 5.0, dtype=np.float32))[0]
    assert voxel_scales(a.world) == pytest.approx(1.14)
    a.reset()
    assert np.array_equal(big, a.step(np.full(48, 1.0, dtype=np.float32))[0])


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_closed_loop_voxel_vector_env_matches_single_envs(mode):
    from gymnasium.vector import AutoresetMode

    n, rng = 3, np.random.default_rng(4)
    vec = gym.make_vec(CLOSED, num_envs=n, frame_skip=250, autoreset_mode=AutoresetMode(mode))  # 20 steps
    singles = [gym.make(CLOSED, frame_skip=250, morphology={"mass": 0.25 + 0.25 * i}) for i in range(n)]
    vec.unwrapped.set_morphology([{"mass": 0.25 + 0.25 * i} for i in range(n)])
    vobs, _ = vec.reset(seed=0)
    assert np.array_equal(vobs, np.stack([e.reset(seed=i)[0] for i, e in enumerate(singles)]))
    done = np.zeros(n, bool)
    for t in range(24):                                           # crosses an autoreset
        actions = rng.uniform(-1, 1, (n, 48)).astype(np.float32)
        vobs, vrew, vterm, vtrunc, vinfo = vec.step(actions)
        for i, e in enumerate(singles):
            if done[i] and mode == "NextStep":
                obs, rew, term, trunc = e.reset()[0], 0.0, False, False
            else:
                obs, rew, term, trunc, _ = e.step(actions[i])
                if (term or trunc) and mode == "SameStep":
                    assert np.array_equal(vinfo["final_obs"][i], obs)
                    obs = e.reset()[0]
            assert np.array_equal(vobs[i], obs), (t, i)
            assert vrew[i] == rew and vterm[i] == term and vtrunc[i] == trunc
        done = vterm | vtrunc


def test_closed_loop_voxel_rendering_shows_the_commands_and_the_episode_end_is_enforced():
    env = gym.make(CLOSED, render_mode="rgb_array", frame_skip=2500)      # 2 steps an episode
    env.reset(seed=0)
    env.step(np.ones(48, np.float32))
    grown = env.render()
    env.step(-np.ones(48, np.float32))
    shrunk = env.render()
    assert grown.shape == (400, 640, 3)

    def blue_and_red(frame):
        f = frame.astype(int)
        return ((f[..., 2] - f[..., 0]) > 60).mean(), ((f[..., 0] - f[..., 2]) > 60).mean()

    blue, red = blue_and_red(grown)                                         # expanded voxels are blue
    assert blue > 0.01 and red < blue / 10
    blue, red = blue_and_red(shrunk)                                        # contracted ones red
    assert red > 0.01 and blue < red / 10
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(48, np.float32))
    for bad in (0, 2.5, None, "10"):
        with pytest.raises(ValueError, match="frame_skip"):
            gym.make(CLOSED, frame_skip=bad)


def test_bad_drag_coefficients():
    body = voxel.build_body()
    for bad in (np.full(48, -1.0), np.zeros(47), np.full(48, np.nan)):
        with pytest.raises(ValueError, match="drag"):
            dataclasses.replace(body, drag=bad)


def test_converged_means_the_voxel_robots_own_setting_everywhere(tmp_path):
    """The voxel robot's lattice needs 8 substeps of 5 sweeps to rank random gaits as the
    references do (python -m devoevo_gym.benchmarks.physics --voxel-gaits 200): "converged" means that
    for its envs, its Worlds and its run folders; "paper" and spelled-out settings do not change."""
    import json

    import gymnasium as gym

    from agents import records
    from agents.runner import RunConfig, run_evolution
    from devoevo_gym.robots.voxel import N_VOXELS
    from devoevo_gym.physics import Solver

    own = voxel.CONVERGED_SOLVER
    assert (own.substeps, own.iterations, own.precision) == (8, 5, "float32")
    assert voxel.solver() is own and voxel.solver("converged") is own and voxel.solver(Solver.named("converged")) is own
    assert voxel.solver("paper") is Solver.named("paper")
    assert voxel.solver("substeps=4,iterations=2").settings == "substeps=4,iterations=2,relax=0"
    assert gym.make("DevoEvo/VoxelGait-v0").unwrapped.solver is own
    assert gym.make("DevoEvo/Voxel-v0", solver="paper").unwrapped.solver is Solver.named("paper")
    assert make_world([Morphology()], [np.ones(N_VOXELS)]).solver is own
    config = RunConfig(seed=1, generations=1, env_id="DevoEvo/VoxelGait-v0", optimizer="mu-lambda",
                       optimizer_kwargs={"mu": 1, "lam": 2})
    run = run_evolution(config, tmp_path / "run")
    assert json.loads((run / records.CONFIG).read_text())["solver_settings"] == own.settings


def test_random_voxel_gaits_rank_as_the_reference_does():
    """The small version of the voxel convergence check (the whole: python -m devoevo_gym.benchmarks.physics
    --voxel-gaits 200): at mass 0.25 its converged setting ranks 24 random gaits as the dt/8
    reference does (0.93); the starfish's 4 x 2, which it ran until 0.3, did not (0.70)."""
    from scipy import stats

    from devoevo_gym import validation as v

    light = Morphology(mass=0.25)
    reference = v.random_voxel_gaits(v.VOXEL_REFERENCE, light, "evo", 24, seed=4)["fitness"]
    ours = v.random_voxel_gaits("converged", light, "evo", 24, seed=4)["fitness"]
    assert stats.spearmanr(ours, reference)[0] >= 0.8


@pytest.mark.slow
def test_the_voxelyze_model_through_the_gait_envs_and_the_runner(tmp_path):
    """model="voxelyze": the env gives the port's own result lane by lane (and a single env the
    vector's), maps mass, stiffness and gravity onto Voxelyze's settings, refuses what it cannot
    mean, and a short AFPO run on it resumes with identical records."""
    import gymnasium as gym
    import pandas as pd

    from agents import records
    from agents.runner import RunConfig, run_evolution
    from devoevo_gym.physics import voxelyze as vz

    g = np.random.default_rng(3).random((2, 72)).astype(np.float32)
    vec = gym.make_vec("DevoEvo/VoxelGait-v0", num_envs=2, model="voxelyze")
    vec.unwrapped.set_morphology(Morphology(mass=0.5), indices=[1])
    vec.reset(seed=0)
    _, fitness, _, _, info = vec.step(g)
    genes = voxel.decode(g.astype(np.float64))
    sizes, phases = (vz.from_lattice_order(genes[k]).T for k in ("size_start", "phase_start"))
    for lane, params in ((0, vz.VoxelyzeParams()), (1, vz.VoxelyzeParams(mass_factor=0.5))):
        # each lane as the port runs it alone, at its own mass's step (not the batch's smallest)
        direct = vz.run_evo_gaits(sizes[:, [lane]], phases[:, [lane]], params=params)
        assert fitness[lane] == direct["fitness"][0] and info["revolutions"][lane] == direct["revolutions"][0]
    # rendered: a frame every 50 ms of the 10 s after settling, and the same fitness
    single = gym.make("DevoEvo/VoxelGait-v0", model="voxelyze", render_mode="rgb_array")
    single.unwrapped.keep_frames = True
    single.reset(seed=0)
    rest = single.render()
    assert single.step(g[0])[1] == fitness[0]
    frames = single.unwrapped.episode_frames
    assert len(frames) == 201 and frames[0].shape == rest.shape == (400, 640, 3)
    assert not np.array_equal(frames[0], frames[-1]) and not np.array_equal(rest, frames[0])
    # the morphology's meaning, and what the model refuses
    p = voxel.voxelyze_params(Morphology(mass=0.1, stiffness=2.0, gravity=0.5))
    assert (p.mass_factor, p.young, p.gravity) == (0.1, 1e7, -9.81 * 0.5)
    with pytest.raises(ValueError, match="not size"):
        voxel.voxelyze_params(Morphology(size=0.5))
    # ... refused where it is set, not at the next step; and an episode of hours is refused
    with pytest.raises(ValueError, match="not size"):
        gym.make("DevoEvo/VoxelGait-v1", morphology=Morphology(size=0.5))
    with pytest.raises(ValueError, match="not size"):
        gym.make_vec("DevoEvo/VoxelGait-v1", num_envs=2).unwrapped.set_morphology(Morphology(size=0.5), indices=[1])
    with pytest.raises(ValueError, match="voxelyze steps an episode"):
        single.unwrapped.set_morphology(Morphology(mass=1e-6))
    single.unwrapped.set_morphology(Morphology(mass=1e-3))                # slow (1.3 M steps), allowed
    lattice = gym.make("DevoEvo/VoxelGait-v0", morphology=Morphology(mass=0.05))
    lattice.reset(seed=0)
    with pytest.warns(UserWarning, match="mass below 0.1 lies outside"):
        lattice.step(g[0])
    with pytest.raises(ValueError, match="lattice model only"):
        gym.make("DevoEvo/VoxelGait-v0", model="voxelyze", solver="paper")
    with pytest.raises(ValueError, match="unknown voxel model"):
        gym.make("DevoEvo/VoxelGait-v0", model="beams", render_mode="rgb_array")
    gym.make("DevoEvo/VoxelGait-v0", model="voxelyze", solver=voxel.CONVERGED_SOLVER.settings)    # spelled out
    # a run on it: killed at generation 2, after generation 1's checkpoint, resumed: the same records
    config = RunConfig(seed=1, generations=2, env_id="DevoEvo/VoxelGait-v0", optimizer="afpo",
                       optimizer_kwargs={"population": 2, "rate_groups": voxel.rate_groups()},
                       env_kwargs={"model": "voxelyze"}, checkpoint_every=1, schedule="mass:0.25@2")
    whole = records.load_records(run_evolution(config, tmp_path / "whole"))

    def killed(generation, best, evaluations):
        if generation == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_evolution(config, tmp_path / "killed", on_generation=killed)
    resumed = records.load_records(run_evolution(config, tmp_path / "killed"))
    assert whole.groupby("generation").size().tolist() == [2, 5]           # AFPO: 2, then 2 N + 1
    assert set(whole["mass"]) == {0.25, 1.0}
    pd.testing.assert_frame_equal(whole.drop(columns="condition"), resumed.drop(columns="condition"))
