"""The Gymnasium environments: API conformance, seeding, morphology, bad input."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import devoevo_gym  # noqa: F401  (registers the ids)
from devoevo_gym import Morphology
from devoevo_gym.envs import StarfishGaitVectorEnv, StarfishVectorEnv
from devoevo_gym.robots.starfish import OBS_SIZE, make_world, run_gaits
from devoevo_gym.robots import starfish as sf

GAIT, CLOSED = "DevoEvo/StarfishGait-v0", "DevoEvo/Starfish-v0"


@pytest.mark.parametrize("env_id", [GAIT, CLOSED])
def test_gymnasium_env_checker(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=False)


@pytest.mark.parametrize("env_id", [GAIT, CLOSED])
def test_sb3_env_checker(env_id):
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3_env_checker.check_env(gym.make(env_id).unwrapped, warn=True)


def test_make_vec_uses_the_batched_entry_point():
    assert isinstance(gym.make_vec(GAIT, num_envs=3), StarfishGaitVectorEnv)
    assert isinstance(gym.make_vec(CLOSED, num_envs=3), StarfishVectorEnv)



def test_every_env_is_in_the_registry_with_its_robot():
    from devoevo_gym.envs.base import ClosedLoopEnv, ClosedLoopVectorEnv, GaitEnv, GaitVectorEnv
    from devoevo_gym.registry import ENVS, robot_of
    from devoevo_gym.robots import voxel
    from devoevo_gym.robots.base import GenericRobot
    from devoevo_gym.robots.starfish import StarfishRobot
    from devoevo_gym.robots.voxel import VoxelRobot

    assert {i for i in gym.registry if i.startswith("DevoEvo/")} == set(ENVS)
    assert robot_of(GAIT) is robot_of(CLOSED) is StarfishRobot and StarfishRobot.gene_groups() is None
    assert robot_of("DevoEvo/VoxelGait-v0") is VoxelRobot and VoxelRobot.distance_unit == "body lengths"
    assert VoxelRobot.gene_groups() == voxel.rate_groups()
    assert VoxelRobot.gene_groups("evo-devo") == voxel.rate_groups("evo-devo")
    assert robot_of("my_envs:MyVoxelGait-v0") is GenericRobot             # not guessed from the spelling
    assert GenericRobot.distance_unit == "m" and GenericRobot.motor_noise and GenericRobot.gene_groups() is None
    # each id is one of the four env classes, holding its registered robot
    kinds = {"DevoEvo/StarfishGait-v0": (GaitEnv, GaitVectorEnv), "DevoEvo/Starfish-v0": (ClosedLoopEnv,
             ClosedLoopVectorEnv), "DevoEvo/VoxelGait-v0": (GaitEnv, GaitVectorEnv),
             "DevoEvo/VoxelGait-v1": (GaitEnv, GaitVectorEnv), "DevoEvo/Voxel-v0": (ClosedLoopEnv, ClosedLoopVectorEnv)}
    assert set(kinds) == set(ENVS)
    for env_id, (single, vector) in kinds.items():
        env, vec = gym.make(env_id).unwrapped, gym.make_vec(env_id, num_envs=2)
        assert isinstance(env, single) and isinstance(vec, vector)
        assert type(env.robot) is type(vec.robot) is robot_of(env_id)
    # VoxelGait-v1 is Kriegman's robot on the port by default; v0 keeps the lattice, which a
    # kwarg still selects on either; the closed loop runs on the lattice
    models = {(env_id, kind): maker(env_id).robot.model for env_id in ("DevoEvo/VoxelGait-v0", "DevoEvo/VoxelGait-v1")
              for kind, maker in (("single", lambda i: gym.make(i).unwrapped),
                                  ("vector", lambda i: gym.make_vec(i, num_envs=2)))}
    assert models == {("DevoEvo/VoxelGait-v0", "single"): "lattice", ("DevoEvo/VoxelGait-v0", "vector"): "lattice",
                      ("DevoEvo/VoxelGait-v1", "single"): "voxelyze", ("DevoEvo/VoxelGait-v1", "vector"): "voxelyze"}
    assert gym.make("DevoEvo/VoxelGait-v1", model="lattice").unwrapped.robot.model == "lattice"
    assert gym.make("DevoEvo/Voxel-v0").unwrapped.robot.model == "lattice"
    with pytest.raises(ValueError, match="model='lattice'"):
        gym.make("DevoEvo/VoxelGait-v1", solver="paper")


def single_fitness(genotype, seed, morphology=None):
    env = gym.make(GAIT)
    if morphology is not None:
        env.unwrapped.set_morphology(morphology)
    env.reset(seed=seed)
    _, reward, terminated, truncated, info = env.step(genotype)
    assert terminated and not truncated
    return reward


@pytest.mark.parametrize("num_envs", [1, 20, 64])
def test_vector_env_is_bit_identical_to_single_envs(num_envs, rng):
    genotypes = rng.random((num_envs, sf.N_GENES)).astype(np.float32)
    vec = gym.make_vec(GAIT, num_envs=num_envs)
    vec.reset(seed=100)
    _, rewards, terminated, _, info = vec.step(genotypes)
    assert terminated.all() and info["finite"].all()
    for i in {0, num_envs // 2, num_envs - 1}:
        assert rewards[i] == single_fitness(genotypes[i], 100 + i)


def test_seeds_change_the_motor_noise_only(rng):
    genotype = rng.random(sf.N_GENES).astype(np.float32)
    a, b = single_fitness(genotype, 1), single_fitness(genotype, 2)
    assert a != b and a == single_fitness(genotype, 1)
    quiet = gym.make(GAIT, motor_noise=False)
    quiet.reset(seed=1)
    q1 = quiet.step(genotype)[1]
    quiet.reset(seed=2)
    assert quiet.step(genotype)[1] == q1


def test_vector_env_same_step_autoreset_draws_new_noise(rng):
    genotypes = rng.random((4, sf.N_GENES)).astype(np.float32)
    vec = gym.make_vec(GAIT, num_envs=4)
    vec.reset(seed=0)
    first = vec.step(genotypes)[1]
    second = vec.step(genotypes)[1]
    assert not np.array_equal(first, second)
    # equals a single env's second episode
    env = gym.make(GAIT)
    env.reset(seed=2)
    env.step(genotypes[2])
    env.reset()
    assert env.step(genotypes[2])[1] == second[2]


def test_set_morphology_applies_at_next_reset(rng):
    genotype = rng.random(sf.N_GENES).astype(np.float32)
    env = gym.make(GAIT)
    obs, _ = env.reset(seed=3)
    assert np.allclose(obs, [1, 1, 1, 1])
    env.unwrapped.set_morphology(Morphology(size=0.5, stiffness=0.25, mass=0.125))
    obs, _, _, _, _ = env.step(genotype)
    assert np.allclose(obs, [1, 1, 1, 1])            # not before the next reset
    obs, _ = env.reset(seed=3)
    assert np.allclose(obs, [0.5, 0.25, 0.125, 1])
    assert env.step(genotype)[1] == single_fitness(genotype, 3, Morphology(0.5, 0.25, 0.125))

    vec = gym.make_vec(GAIT, num_envs=3)
    vec.reset(seed=0)
    vec.unwrapped.set_morphology(Morphology(size=2.0), indices=[1])
    obs = vec.step(np.tile(genotype, (3, 1)))[0]
    assert obs[:, 0].tolist() == [1.0, 2.0, 1.0]


def test_a_diverged_robot_gets_a_finite_reward_and_leaves_others_alone(rng):
    genotypes = rng.random((3, sf.N_GENES))
    keys = [11, 12, 13]
    clean = run_gaits(make_world([Morphology()] * 3, keys), genotypes)
    world = make_world([Morphology()] * 3, keys)
    world.vel[0, 5, 1] = np.nan                        # robot 1 blows up
    broken = run_gaits(world, genotypes)
    assert broken["finite"].tolist() == [True, False, True]
    assert broken["fitness"][1] == 0.0 and np.isfinite(broken["fitness"]).all()
    assert broken["fitness"][0] == clean["fitness"][0]
    assert broken["fitness"][2] == clean["fitness"][2]


@pytest.mark.parametrize("bad, message", [
    (np.zeros(23), "shape"),
    (np.full(24, np.nan), "NaN"),
    (np.r_[np.zeros(23), 1.5], r"\[0, 1\]"),
    (np.r_[np.zeros(23), -0.1], r"\[0, 1\]"),
    (np.r_[np.zeros(23), np.inf], "inf"),
])
def test_gait_env_rejects_bad_actions(bad, message):
    env = gym.make(GAIT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(bad)
    vec = gym.make_vec(GAIT, num_envs=2)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        vec.step(np.stack([bad, bad]) if bad.shape == (24,) else np.zeros((2, 23)))


@pytest.mark.parametrize("kwargs, message", [
    (dict(size=0), "size"), (dict(size=-1), "size"), (dict(stiffness=0), "stiffness"),
    (dict(mass=-0.5), "mass"), (dict(mass=float("nan")), "mass"), (dict(gravity=-1), "gravity"),
    (dict(size=True), "size"), (dict(mass="1"), "mass"),
    (dict(mass=1e300), "float32"), (dict(stiffness=1e-300), "float32"),    # would observe as inf or 0
])
def test_bad_morphologies_are_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Morphology(**kwargs)
    env = gym.make(GAIT)
    with pytest.raises(ValueError):
        env.unwrapped.set_morphology(kwargs)


def test_actions_must_be_real_numbers():
    env = gym.make(GAIT, episode_time=9.5)
    env.reset(seed=0)
    for bad in (np.array(["0.5"] * 24), np.full(24, 0.5 + 0.5j), [None] * 24):
        with pytest.raises(ValueError, match="real numbers"):
            env.step(bad)
    closed = gym.make(CLOSED)
    closed.reset(seed=0)
    with pytest.raises(ValueError, match="real numbers"):
        closed.step(np.array(["0"] * 12))


def test_morphologies_are_set_as_given_or_refused():
    vec = gym.make_vec(GAIT, num_envs=4).unwrapped
    half = Morphology(size=0.5)
    vec.set_morphology(half, indices=np.array([True, False, True, False]))      # a mask, not [1, 0, 1, 0]
    assert [m.size for m in vec._pending] == [0.5, 1.0, 0.5, 1.0]
    vec.set_morphology(np.full((2, 4), 2.0), indices=[1, 3])                     # one row a sub-env
    assert [m.mass for m in vec._pending] == [1.0, 2.0, 1.0, 2.0]
    vec.set_morphology(list(half.as_array()))                                    # numpy scalars: one morphology
    assert vec._pending == [half] * 4
    vec.set_morphology(Morphology(size=2.0), indices=[])                         # a filter that matched nothing
    assert vec._pending == [half] * 4
    with pytest.raises(ValueError, match="Morphology size must be a number"):
        vec.set_morphology(["1", "1", "1", "1"])
    vec.reset(seed=range(4))
    for indices, message in (([0.9, 2.9], "integers or a boolean mask"), (np.array([True, False]), "4 values"),
                             ([4], "out of range")):
        with pytest.raises(ValueError, match=message):
            vec.set_morphology(half, indices=indices)
    for bad in ("1234", "adult", 5):
        with pytest.raises(ValueError, match="a Morphology, a dict"):
            vec.set_morphology(bad)
    with pytest.raises(ValueError, match="seed must be an integer"):
        vec.reset(seed=1.5)
    for n in (2.7, "2", True, 0):
        with pytest.raises(ValueError, match="num_envs"):
            gym.make_vec(GAIT, num_envs=n)
    with pytest.raises(ValueError, match="motor_noise"):
        gym.make(GAIT, motor_noise="False")
    # numpy scalars are numbers like any other
    assert gym.make(GAIT, episode_time=np.int64(20)).unwrapped.robot.gait_steps == 4000
    assert gym.make(GAIT, growth_start_size=np.float32(0.5)).unwrapped.robot.growth_start_size == 0.5


def test_gait_vector_env_gives_final_info_as_gymnasium_does(rng):
    vec = gym.make_vec(GAIT, num_envs=2, episode_time=9.5)
    vec.reset(seed=0)
    _, _, terminated, _, infos = vec.step(rng.random((2, sf.N_GENES)))
    assert terminated.all() and infos["_final_info"].all() and infos["_final_obs"].all()
    for key in ("distance", "revolutions", "rolled", "finite", "diverged"):
        assert np.array_equal(infos["final_info"][key], infos[key]) and infos["final_info"]["_" + key].all()


def test_envs_own_their_spaces():
    """Seeding one env's space leaves another's samples alone (Gymnasium seeds spaces per env)."""
    for env_id in (GAIT, CLOSED, "DevoEvo/VoxelGait-v1"):
        a, b = gym.make(env_id), gym.make(env_id)
        assert a.action_space is not b.action_space and a.observation_space is not b.observation_space
        a.action_space.seed(1)
        first = a.action_space.sample()
        a.action_space.seed(1)
        b.action_space.seed(2)
        b.action_space.sample()
        assert np.array_equal(a.action_space.sample(), first)
    vec = gym.make_vec(GAIT, num_envs=2)
    assert vec.single_action_space is not gym.make(GAIT).action_space


def test_gait_env_keeps_one_frame_unless_asked_for_all(rng):
    env = gym.make(GAIT, render_mode="rgb_array", episode_time=10.0)
    env.reset(seed=0)
    genotype = rng.random(sf.N_GENES).astype(np.float32)
    env.step(genotype)
    last = env.render()
    assert env.unwrapped.episode_frames == [] and last.shape == (400, 640, 3)
    env.unwrapped.keep_frames = True
    env.reset(seed=0)
    env.step(genotype)
    frames = env.unwrapped.episode_frames
    assert len(frames) > 5 and np.array_equal(frames[-1], last) and env.render() is frames[-1]


def test_closed_loop_episode(rng):
    env = gym.make(CLOSED)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (OBS_SIZE,) and obs.dtype == np.float32
    assert obs[432] ** 2 + obs[433] ** 2 == pytest.approx(1.0, abs=1e-6)
    x = env.unwrapped.state.x[0]
    total, steps = 0.0, 0
    truncated = terminated = False
    while not (truncated or terminated):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 12).astype(np.float32))
        total += reward
        steps += 1
    assert truncated and not terminated and steps == 1012
    assert total == pytest.approx(env.unwrapped.state.x[0] - x, abs=1e-6)
    assert obs[435] == pytest.approx(1.0)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(12, np.float32))
    # an episode that ended by divergence is over too
    env.reset(seed=0)
    env.unwrapped.world.vel[0, 5, 0] = np.nan
    assert env.step(np.zeros(12, np.float32))[2]
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(12, np.float32))


def test_closed_loop_rejects_nan_and_clips_out_of_box():
    env = gym.make(CLOSED)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(12, np.nan))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(13))
    a = env.unwrapped
    a.reset(seed=5)
    big = a.step(np.full(12, 5.0, dtype=np.float32))
    a.reset(seed=5)
    clipped = a.step(np.full(12, 1.0, dtype=np.float32))
    assert np.array_equal(big[0], clipped[0])


def test_closed_loop_vector_env_matches_single_envs(rng):
    n = 3
    vec = gym.make_vec(CLOSED, num_envs=n, frame_skip=500)   # short episodes: 21 steps
    singles = [gym.make(CLOSED, frame_skip=500) for _ in range(n)]
    vobs, _ = vec.reset(seed=7)
    sobs = [e.reset(seed=7 + i)[0] for i, e in enumerate(singles)]
    assert np.array_equal(vobs, np.stack(sobs))
    done = np.zeros(n, bool)
    for t in range(30):                                      # crosses an autoreset
        actions = rng.uniform(-1, 1, (n, 12)).astype(np.float32)
        vobs, vrew, vterm, vtrunc, _ = vec.step(actions)
        for i, e in enumerate(singles):
            if done[i]:
                obs, _ = e.reset()
                rew, term, trunc = 0.0, False, False
            else:
                obs, rew, term, trunc, _ = e.step(actions[i])
            assert np.array_equal(vobs[i], obs), (t, i)
            assert vrew[i] == rew and vterm[i] == term and vtrunc[i] == trunc
        done = vterm | vtrunc



@pytest.mark.parametrize("env_id, frame_skip", [(CLOSED, 5000), ("DevoEvo/Voxel-v0", 2500)])   # 3 and 2 steps
@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_closed_loop_vector_env_gives_the_single_envs_info(env_id, frame_skip, mode, rng):
    from gymnasium.vector import AutoresetMode

    n = 2
    vec = gym.make_vec(env_id, num_envs=n, frame_skip=frame_skip, autoreset_mode=AutoresetMode(mode))
    singles = [gym.make(env_id, frame_skip=frame_skip) for _ in range(n)]
    vec.reset(seed=3)
    for i, e in enumerate(singles):
        e.reset(seed=3 + i)
    done = np.zeros(n, bool)
    for _ in range(4):                                       # crosses an autoreset
        actions = rng.uniform(-1, 1, (n,) + vec.single_action_space.shape).astype(np.float32)
        _, _, vterm, vtrunc, vinfo = vec.step(actions)
        keys = {k for k in vinfo if not k.startswith("_")} - {"final_obs", "final_info"}
        assert keys == {"distance", "revolutions", "diverged"}
        ended = vterm | vtrunc
        if mode == "SameStep" and ended.any():
            # Gymnasium's layout: the ended lanes' info, masked, beside the top-level arrays
            final = vinfo["final_info"]
            assert (vinfo["_final_info"] == ended).all()
            assert all((final["_" + k] == ended).all() and (final[k] == vinfo[k]).all() for k in keys)
        else:
            assert "final_info" not in vinfo
        for i, e in enumerate(singles):
            if done[i] and mode == "NextStep":
                e.reset()                                    # the vector env's lane restarts: no step
                assert vinfo["distance"][i] == 0.0 and vinfo["revolutions"][i] == 0.0
                continue
            _, _, term, trunc, info = e.step(actions[i])
            assert set(info) == keys
            assert all(vinfo[k][i] == info[k] and vinfo["_" + k][i] for k in keys)
            if (term or trunc) and mode == "SameStep":
                e.reset()
        done = vterm | vtrunc

def test_rendering_and_video(tmp_path, rng):
    from devoevo_gym.rendering import record_gait, save_video

    env = gym.make(CLOSED, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (400, 640, 3) and frame.dtype == np.uint8
    # the robot is drawn: the frame is not just sky and ground
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 4
    info = record_gait(rng.random(sf.N_GENES), tmp_path / "gait.mp4", seed=1)
    assert (tmp_path / "gait.mp4").stat().st_size > 10_000
    assert set(info) >= {"distance", "revolutions", "rolled", "finite", "diverged"}
    save_video([frame] * 5, tmp_path / "still.gif", fps=5)
    assert (tmp_path / "still.gif").stat().st_size > 1000
    from PIL import Image

    frames = [np.full((4, 3, 3), k, np.uint8) for k in range(11)]
    save_video(frames, tmp_path / "strip.png")                   # a film strip: frames 0, 2, 4, 6, 8, 10
    strip = np.asarray(Image.open(tmp_path / "strip.png"))
    assert strip.shape == (4, 18, 3) and list(strip[0, ::3, 0]) == [0, 2, 4, 6, 8, 10]
    with pytest.raises(ValueError, match="unknown video format"):
        save_video(frames, tmp_path / "film.avi")
