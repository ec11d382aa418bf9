"""Schedules, their string form, and the MorphologySchedule wrappers."""

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import devoevo_gym  # noqa: F401
from devoevo_gym import Morphology
from devoevo_gym.development import (Adult, Compose, EvoDevo, Linear, MuscleModel, MusclePath, parse_generational,
                                     parse_schedule)
from devoevo_gym.wrappers import MorphologySchedule, MorphologyScheduleVector

starts = st.floats(0.1, 8.0, allow_nan=False)
lengths = st.integers(2, 5000)
characteristics = st.sampled_from(["size", "stiffness", "mass", "gravity"])


@settings(max_examples=60, deadline=None)
@given(characteristics, starts, lengths)
def test_linear_properties(name, start, length):
    s = Linear(name, start, length)
    assert getattr(s(1), name) == pytest.approx(start)
    assert getattr(s(length), name) == 1.0
    assert getattr(s(length + 1234), name) == 1.0
    values = [getattr(s(g), name) for g in np.linspace(1, length, 50).astype(int)]
    steps = np.diff(values)
    assert (steps >= 0).all() if start <= 1 else (steps <= 0).all()
    others = set(["size", "stiffness", "mass", "gravity"]) - {name}
    assert all(getattr(s(7), o) == 1.0 for o in others)
    assert s.spec.startswith(f"linear-{name}:") and s.spec.endswith(f"@{length}")
    assert parse_schedule(s.spec) == s and isinstance(parse_schedule(s.spec), Linear)


@settings(max_examples=60, deadline=None)
@given(characteristics, starts, lengths, st.integers(1, 6000))
def test_a_characteristic_alone_follows_the_muscle_model_path(name, start, length, generation):
    """Alone, size goes as s, stiffness s**2, mass and gravity s**3, s linear in generations
    (the paper's Fig. 4 and gravity supplement)."""
    power = {"size": 1, "stiffness": 2, "mass": 3, "gravity": 3}[name]
    s0 = start ** (1 / power)
    s = s0 + (1 - s0) * min(1.0, (generation - 1) / (length - 1))
    schedule = MusclePath(name, start, length)
    assert getattr(schedule(generation), name) == pytest.approx(s ** power, rel=1e-12)
    assert getattr(schedule(1), name) == start and getattr(schedule(length), name) == 1.0
    assert all(getattr(schedule(generation), o) == 1.0 for o in {"size", "stiffness", "mass", "gravity"} - {name})
    assert parse_schedule(f"{name}:{start!r}@{length}") == schedule


def test_mass_alone_is_the_muscle_models_mass():
    """mass:0.125@2000 is the mass of muscle:0.5@2000: s**3, s = 0.5 -> 1, i.e. 0.42 at
    mid-development, where a mass linear from 0.125 would be 0.56."""
    alone, muscle = parse_schedule("mass:0.125@2000"), parse_schedule("muscle:0.5@2000")
    assert isinstance(alone, MusclePath)
    for g in (1, 2, 500, 1000, 1999, 2000, 3000):
        assert alone(g).mass == pytest.approx(muscle(g).mass, rel=1e-12)
        assert alone(g).size == alone(g).stiffness == alone(g).gravity == 1.0
    assert alone(1000).mass == pytest.approx((0.5 + 0.5 * 999 / 1999) ** 3) == pytest.approx(0.4217, abs=1e-4)
    assert parse_schedule("linear-mass:0.125@2000")(1000).mass == pytest.approx(0.5623, abs=1e-4)
    # stiffness alone is the muscle model's stiffness (0.49 = 0.7**2), gravity cubic like mass
    assert parse_schedule("stiffness:0.49@2000")(1000).stiffness == pytest.approx(
        MuscleModel(0.7, 2000)(1000).stiffness, rel=1e-12)
    assert parse_schedule("stiffness:4@3")(2).stiffness == pytest.approx(1.5 ** 2)
    assert parse_schedule("gravity:0.125@3")(2).gravity == pytest.approx(0.75 ** 3)
    assert parse_schedule("gravity:0@3")(2).gravity == pytest.approx(0.5 ** 3)
    # size alone is linear either way
    assert parse_schedule("size:0.5@3")(2).size == parse_schedule("linear-size:0.5@3")(2).size == 0.75
    assert parse_schedule("size:0.5@3") != parse_schedule("linear-size:0.5@3")


@settings(max_examples=60, deadline=None)
@given(starts, lengths, st.integers(1, 6000))
def test_muscle_model_is_s_s2_s3(start, length, generation):
    m = MuscleModel(start, length)(generation)
    assert m.stiffness == pytest.approx(m.size ** 2)
    assert m.mass == pytest.approx(m.size ** 3)
    assert m.gravity == 1.0


def test_paper_numbers():
    s = parse_schedule("muscle:0.5@2000")
    assert s(1) == Morphology(0.5, 0.25, 0.125)
    assert s(2000) == Morphology() and s(4000) == Morphology()
    assert s(1000).size == pytest.approx(0.5 + 0.5 * 999 / 1999)
    assert parse_schedule("adult")(1) == Morphology()
    assert parse_schedule("stiffness:4")(1).stiffness == 4.0
    assert parse_schedule("mass:0.125").length == 2000
    assert parse_schedule("mass:0.125")(1) == Morphology(mass=0.125)


def test_composition():
    s = parse_schedule("size:0.5@2000+mass:0.125@1000")
    assert isinstance(s, Compose)
    assert s(1) == Morphology(size=0.5, mass=0.125)
    assert s(1000) == Morphology(size=s(1000).size, mass=1.0)
    assert s(500).mass == pytest.approx((0.5 + 0.5 * 499 / 999) ** 3)
    assert s(2000) == Morphology()
    assert s.spec == "size:0.5@2000+mass:0.125@1000"
    assert parse_schedule(s.spec) == s


@pytest.mark.parametrize("text", ["muscle:0.5@2000", "adult", "gravity:0.125@500", "stiffness:4@2", "size:1@0",
                                  "linear-mass:0.25@2000", "LINEAR-Stiffness:4@10+mass:0.125@5",
                                  "fixed-mass:0.1", "fixed-mass:0.25+stiffness:4@10"])
def test_spec_round_trip(text):
    assert parse_schedule(text).spec == parse_schedule(parse_schedule(text).spec).spec
    assert parse_schedule(parse_schedule(text).spec) == parse_schedule(text)


def test_fixed_holds_a_characteristic_in_every_generation():
    s = parse_schedule("fixed-mass:0.1")
    assert s(1) == s(10_000) == Morphology(mass=0.1)
    assert s.length == 0 and s.spec == "fixed-mass:0.1"
    both = parse_schedule("fixed-mass:0.25+linear-stiffness:0.5@11")
    assert both(1) == Morphology(mass=0.25, stiffness=0.5) and both(11) == Morphology(mass=0.25)


def test_linear_and_paper_spellings_are_kept_apart():
    assert parse_schedule("linear-mass:0.25@2000").spec == "linear-mass:0.25@2000"
    assert parse_schedule("mass:0.25@2000").spec == "mass:0.25@2000"
    assert type(parse_schedule("linear-gravity:0.5")) is Linear and type(parse_schedule("gravity:0.5")) is MusclePath


@pytest.mark.parametrize("text, message", [
    ("", "non-empty"), ("muscel:0.5", "unknown characteristic"), ("size", "start value"),
    ("size:abc", "not a number"), ("size:0.5@x", "not an integer"), ("size:0.5@-3", "length"),
    ("size:0", "> 0"), ("mass:-1", "> 0"), ("gravity:-0.5", ">= 0"), ("adult:2", "adult"),
    ("adult+size:0.5", "adult"), ("size:0.5@@2", "not an integer"), ("size:nan", "finite"),
    ("size:0.5 mass:1", "not a number"),
    ("linear-muscle:0.5", "linear-mass:S"), ("linear-masss:0.5", "unknown characteristic 'masss'"),
    ("linear-mass", "needs a start value"), ("linear-:0.5", "unknown characteristic ''"),
    ("linear-mass:-1", "> 0"), ("linear-size:0.5@1.5", "not an integer"),
    ("fixed-mass", "fixed-CHARACTERISTIC:VALUE"), ("fixed-mass:0.1@50", "no length"),
    ("fixed-muscle:0.5", "fixed-CHARACTERISTIC"), ("fixed-mass:0", "> 0"), ("fixed-mass:x", "not a number"),
    ("muscle:0.5@0", "never shows its start 0.5"), ("mass:0.1@1", "never shows its start"),
    ("size:1e17", "too far from the adult"), ("muscle:1e20@3", "too far from the adult"),    # 1e17 + (1 - 1e17) = 0
])
def test_malformed_schedules(text, message):
    with pytest.raises(ValueError, match=message):
        parse_schedule(text)


def test_evo_devo_is_a_schedule_that_develops_within_episodes():
    s = parse_schedule("evo-devo:0.5")
    assert s == EvoDevo(0.5) and s.spec == "evo-devo:0.5" and parse_schedule(s.spec) == s
    assert s(1) == s(4000) == Morphology() and s.length == 0          # adult at every generation
    assert s.across_generations == Adult()
    assert s.env_kwargs == {"growth_start_size": 0.5} and s.adult_reevaluation == 50
    plain = parse_schedule("muscle:0.5@20")
    assert plain.across_generations is plain and plain.env_kwargs == {} and plain.adult_reevaluation == 0
    assert parse_generational("muscle:0.5@20") == plain
    with pytest.raises(ValueError, match="develops within episodes, which a wrapper cannot do"):
        parse_generational(s, "a wrapper")
    with pytest.raises(ValueError, match="within episodes"):
        MorphologySchedule(gym.make("DevoEvo/StarfishGait-v0"), "evo-devo:0.5")
    with pytest.raises(ValueError, match="within episodes"):
        Compose(EvoDevo(0.5), MuscleModel(0.5))


@pytest.mark.parametrize("text, message", [
    ("evo-devo", "start size"), ("evo-devo:abc", "start size > 0"), ("evo-devo:0", "start size > 0"),
    ("evo-devo:-1", "> 0"), ("evo-devo:inf", "> 0"), ("evo-devo:0.5@100", "no length"),
    ("evo-devo:0.5+mass:0.125", "within episodes"),
])
def test_malformed_evo_devo(text, message):
    with pytest.raises(ValueError, match=message):
        parse_schedule(text)


def test_bad_generations():
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError):
            Adult()(bad)


def test_numbers_of_numpy_are_numbers_and_nothing_is_rounded():
    model = MuscleModel(np.float32(0.5), np.int64(10))
    assert model == MuscleModel(0.5, 10) and type(model.start_size) is float and type(model.length) is int
    linear = Linear("size", np.float64(0.5), np.int32(10))
    assert linear.spec == "linear-size:0.5@10" and type(linear.start) is float and type(linear.length) is int
    for text in ("fixed-mass:1e39", "muscle:1e-13"):        # a generation-1 body float32 cannot hold
        with pytest.raises(ValueError, match="float32"):
            parse_schedule(text)
    for bad in (dict(start_size=True), dict(start_size=0.5, length=2.5), dict(start_size=0.5, length=True)):
        with pytest.raises(ValueError):
            MuscleModel(**bad)
    env = gym.make("DevoEvo/StarfishGait-v0")
    for bad in (1.5, 0, "2", True):
        with pytest.raises(ValueError, match="episodes_per_generation"):
            MorphologySchedule(env, "muscle:0.5@10", episodes_per_generation=bad)


def test_wrapper_inside_a_gym_make_stack():
    env = gym.make("DevoEvo/StarfishGait-v0")              # OrderEnforcing, PassiveEnvChecker, ...
    env = gym.wrappers.RecordEpisodeStatistics(env)
    env = MorphologySchedule(env, "muscle:0.5@11")
    obs, _ = env.reset(seed=0)
    assert np.allclose(obs, [0.5, 0.25, 0.125, 1.0])
    env.set_generation(11)
    obs, _ = env.reset()
    assert np.allclose(obs, [1, 1, 1, 1])
    # reachable from outside a further wrapper through the stack
    outer = gym.wrappers.ClipReward(env, -1000, 1000)
    outer.get_wrapper_attr("set_generation")(1)
    assert np.allclose(outer.reset()[0], [0.5, 0.25, 0.125, 1.0])


def test_wrapper_advances_by_itself():
    env = MorphologySchedule(gym.make("DevoEvo/StarfishGait-v0"), "size:0.5@3", episodes_per_generation=2)
    sizes = [env.reset(seed=i)[0][0] for i in range(6)]
    assert sizes == [0.5, 0.5, 0.75, 0.75, 1.0, 1.0]


def test_vector_wrapper():
    vec = MorphologyScheduleVector(gym.make_vec("DevoEvo/StarfishGait-v0", num_envs=3), "mass:0.125@5",
                                   episodes_per_generation=6)
    obs, _ = vec.reset(seed=0)
    assert np.allclose(obs[:, 2], 0.125)
    genotypes = np.full((3, 24), 0.5, np.float32)
    obs = vec.step(genotypes)[0]           # 3 episodes ended: still generation 1
    assert vec.generation == 1
    vec.step(genotypes)                    # 6 episodes: generation 2 from the next reset
    assert vec.generation == 2
    vec.set_generation(5)
    assert np.allclose(vec.step(genotypes)[0][:, 2], 1.0)
