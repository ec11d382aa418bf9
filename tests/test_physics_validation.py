"""The physics validation suite, small enough for CI (the whole of it: python -m devoevo_gym.benchmarks.physics).

Rest, energy and convergence of the default solver over the morphology range,
against a reference of the same engine at dt/4 with 20 sweeps; and the paper's
literal setting, which must show the artefact these checks exist to catch.
"""

import dataclasses

import numpy as np
import pytest
from scipy import stats

from devoevo_gym import validation as v
from devoevo_gym.physics import DEFAULT_SOLVER, Solver

SUPPORTED = [name for name in v.GRID if name not in v.UNSUPPORTED]


@pytest.fixture(scope="module")
def quiet():
    """Zero-amplitude gaits without motor noise: the default solver and the reference."""
    morphologies = [v.GRID[name] for name in SUPPORTED]
    ours = v.rest(DEFAULT_SOLVER, morphologies)
    # the reference's strain from the pose ours settled into (which pose can differ, see strain_from)
    same_pose = v.strain_from(v.REFERENCE, morphologies, ours["settled_pos"], ours["settled_vel"])
    return ours, v.rest(v.REFERENCE, morphologies), same_pose


@pytest.mark.parametrize("name", SUPPORTED)
def test_rest_without_noise_stays_put_and_never_gains_energy(quiet, name):
    ours, reference, same_pose = quiet
    i = SUPPORTED.index(name)
    assert abs(ours["distance"][i, 0]) < 0.1
    # a passive drop: total mechanical energy never above its initial value (1 % slack)
    assert ours["energy_rise"][i, 0] <= 0.01
    # the adult's upward tentacles still swing at 60 s (the reference's too): no more than it
    assert ours["kinetic"][i, 0] < max(1.0, 1.5 * reference["kinetic"][i, 0])
    # heavy robots sag for real; light ones must not stretch their rigid links.  At stiffness 4
    # ours settles into a pose with a rigid link at 1.5 % strain, which the reference holds too
    # (0.55 % in the reference's own pose): compared from the same pose
    assert ours["strain"][i, 0] <= same_pose[i] + 0.01


def test_paper_setting_creates_energy_in_light_robots():
    """The artefact the default solver removes (and what a finiteness test would miss)."""
    paper = v.rest("paper", [v.GRID["mass 1/8"], v.GRID["muscle 0.5"]], seconds=20.0)
    assert np.isfinite(paper["distance"]).all()
    assert (paper["energy_rise"] > 1.0).all()               # more than doubles its energy
    assert (paper["kinetic"] > 1e3).all()


def test_rest_with_motor_noise():
    """The paper's motor noise shakes a resting robot, but does not make it walk or turn."""
    names = ["adult", "mass 1/8", "stiffness 16", "muscle 0.5", "mass 16", "gravity 16"]
    r = v.rest(DEFAULT_SOLVER, [v.GRID[n] for n in names], seeds=range(4), noise=True)
    assert np.abs(r["distance"]).max(axis=1) == pytest.approx(0, abs=5.0)
    assert np.abs(r["turns"]).max() < 0.05


@pytest.mark.parametrize("name", ["adult", "muscle 0.5"])
def test_random_gaits_match_the_reference(name):
    """Random gaits give the reference's fitness, gait by gait (not chaotic at these morphologies)."""
    ours = v.random_gaits(DEFAULT_SOLVER, v.CONVERGENCE[name], 24, seed=3)
    reference = v.random_gaits(v.REFERENCE, v.CONVERGENCE[name], 24, seed=3)
    assert stats.spearmanr(ours["fitness"], reference["fitness"])[0] >= 0.8
    paper = v.random_gaits("paper", v.CONVERGENCE[name], 24, seed=3)
    if name == "muscle 0.5":      # the literal setting does not rank these gaits like the physics
        assert stats.spearmanr(paper["fitness"], reference["fitness"])[0] < 0.5


def test_motor_noise_shakes_light_robots_no_further_than_the_reference():
    """Light robots' rigid links are resolved, not softened: held at what dt/4 resolves, they
    let the paper's noise carry a robot of mass 1/16 5x as far as the reference (median of 32
    seeds 5.2 m against 1.0 m); resolved in 10 substeps, 1.6 m."""
    light = [v.GRID["mass 1/16"], v.GRID["mass 1/8"]]
    ours = v.rest(DEFAULT_SOLVER, light, seeds=range(8), noise=True, seconds=30.0)
    reference = v.rest(v.REFERENCE, light, seeds=range(8), noise=True, seconds=30.0)
    rms = [np.sqrt(np.mean(r["distance"] ** 2, axis=1)) for r in (ours, reference)]
    assert (rms[0] <= 2 * rms[1]).all(), rms


def test_envs_warn_outside_the_validated_range():
    from devoevo_gym.robots.starfish import make_world

    with pytest.warns(UserWarning, match="mass below 0.0625 lies outside the range"):
        make_world([v.GRID["muscle 0.25"]], [0])


def test_solver_specs_round_trip_and_bad_ones_are_refused():
    assert Solver.parse("paper").spec == "paper"
    assert Solver.parse(DEFAULT_SOLVER).name == DEFAULT_SOLVER
    custom = Solver.parse("substeps=3,iterations=2,relax=1,cap=1.5")
    assert (custom.substeps, custom.iterations, custom.relax_iterations, custom.max_omega_h) == (3, 2, 1, 1.5)
    assert Solver.parse(custom.spec) == custom
    assert Solver.parse("substeps=1,iterations=5,relax=0") is Solver.named("paper")
    assert Solver.parse("substeps=4,iterations=2,relax=0,max_substeps=16,cap=2,precision=float32") is Solver.named(
        "converged")
    # the 0.2 default, which softened the rigid links of light robots instead of resolving them
    assert Solver.parse("substeps=4,iterations=2,relax=0,cap=2,precision=float32").name is None
    assert Solver.parse("substeps=2,max_substeps=6").substeps_for([1.0, 7.0, 30.0]).tolist() == [2, 2, 2]  # no cap
    adaptive = Solver.parse("substeps=2,max_substeps=6,cap=1")
    assert adaptive.substeps_for([1.0, 2.0, 2.5, 30.0]).tolist() == [2, 2, 3, 6]
    assert Solver.parse("precision=float32").precision == "float32"
    for bad in ("fast", "substeps=0", "substeps=two", "sweeps=3", "cap=-1", "cap=nan", "precision=float16",
                "precision=half", "substeps=4,max_substeps=2", "max_substeps=1.5"):
        with pytest.raises(ValueError):
            Solver.parse(bad)


def test_float32_solves_what_float64_does():
    """The default solver's float32 velocities and impulses against the same scheme in float64
    (positions are float64 in both): the same gaits go the same way, to well within a metre."""
    f64 = dataclasses.replace(Solver.named(DEFAULT_SOLVER), precision="float64", name=None)
    for name in ("adult", "muscle 0.5"):
        ours = v.random_gaits(DEFAULT_SOLVER, v.CONVERGENCE[name], 16, seed=5)
        wide = v.random_gaits(f64, v.CONVERGENCE[name], 16, seed=5)
        assert stats.spearmanr(ours["fitness"], wide["fitness"])[0] >= 0.95
        assert np.median(np.abs(ours["fitness"] - wide["fitness"])) < 0.5


def test_convergence_criteria_count_rolling_within_three_points_inclusive():
    row = {"ks_p": 0.5, "p90_error": 0.02, "spearman": 0.9, "rolling": 10 / 200, "rolling_reference": 4 / 200}
    assert v.convergence_passes(row, reference_agreement=0.9)          # 3 points (in floats, a hair over)
    assert not v.convergence_passes(dict(row, rolling=11 / 200), reference_agreement=0.9)
    assert not v.convergence_passes(dict(row, p90_error=0.11), reference_agreement=0.9)
    assert v.convergence_passes(dict(row, spearman=0.55), reference_agreement=0.59)   # chaotic: the references' bar
    assert not v.convergence_passes(dict(row, spearman=0.53), reference_agreement=0.59)


def test_cached_references_are_keyed_by_what_the_engine_computes(tmp_path, monkeypatch):
    """devoevo_gym.benchmarks.physics caches its references under a fingerprint of the engine's numerics:
    the same engine finds them, an engine that computes other numbers recomputes them."""
    from devoevo_gym.benchmarks import physics

    paper = Solver.parse("paper")
    assert physics.engine_fingerprint.__wrapped__(paper) == physics.engine_fingerprint(paper)   # deterministic
    assert physics.engine_fingerprint(paper) != physics.engine_fingerprint(Solver.parse(DEFAULT_SOLVER))
    calls = []

    def compute():
        calls.append(1)
        return {"x": np.arange(3)}

    physics._cached(tmp_path, physics._key("rest", paper), compute)
    physics._cached(tmp_path, physics._key("rest", paper), compute)
    assert len(calls) == 1
    monkeypatch.setattr(physics, "engine_fingerprint", lambda solver, robot="starfish": "another engine")
    physics._cached(tmp_path, physics._key("rest", paper), compute)
    assert len(calls) == 2
