"""CMA-ES, the optimiser protocol (populations, best, stop), plug-ins, the nevergrad adapter."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from agents.adapters import AskTellAdapter
from agents.afpo import AFPO
from agents.base import Optimizer
from agents.cma_es import CMAES
from agents.mu_lambda import MuLambdaES
from agents.records import load_records
from agents.runner import RunConfig, run_evolution

TARGET = np.linspace(0.1, 0.9, 24)


def sphere(genotypes):
    return -((genotypes - TARGET) ** 2).sum(axis=1)


def test_cma_improves_and_stays_in_bounds():
    es = CMAES(seed=1, popsize=12)
    first = None
    for _ in range(60):
        g = es.ask()
        assert g.shape == (12, 24) and ((g >= 0) & (g <= 1)).all()
        f = sphere(g)
        first = f.max() if first is None else first
        es.tell(g, f)
    assert f.max() > first + 1.0 and f.max() > -0.1


def test_cma_leaves_numpys_global_rng_alone():
    np.random.seed(123)
    expected = np.random.rand(3)
    np.random.seed(123)
    es = CMAES(seed=2)
    g = es.ask()
    es.tell(g, sphere(g))
    assert np.array_equal(np.random.rand(3), expected)


def test_cma_checkpoint_replays_exactly():
    a = CMAES(seed=7)
    for _ in range(15):
        g = a.ask()
        a.tell(g, sphere(g))
    b = CMAES(seed=7)
    b.load_state_dict(json.loads(json.dumps(a.state_dict())))
    assert np.array_equal(a.ask(), b.ask())
    assert np.array_equal(a.member_ids, b.member_ids)


def test_cma_in_the_runner_resumes_identically(tmp_path, monkeypatch):
    from agents import records

    config = RunConfig(seed=3, generations=6, optimizer="cma", optimizer_kwargs={"popsize": 4},
                       env_kwargs={"episode_time": 12.0}, checkpoint_every=2, schedule="muscle:0.5@6")
    full = load_records(run_evolution(config, tmp_path / "full"))
    real = records.write_json_atomic

    def dies_after_generation_4(path, data):
        real(path, data)
        if path.name == records.CHECKPOINT and data["generation"] == 4:
            raise KeyboardInterrupt

    monkeypatch.setattr(records, "write_json_atomic", dies_after_generation_4)
    with pytest.raises(KeyboardInterrupt):
        run_evolution(config, tmp_path / "part")
    monkeypatch.setattr(records, "write_json_atomic", real)
    resumed = load_records(run_evolution(config, tmp_path / "part"))
    pd.testing.assert_frame_equal(full.drop(columns="condition"), resumed.drop(columns="condition"))


def test_user_optimizer_through_the_cli(tmp_path):
    out = tmp_path / "openai"
    proc = subprocess.run([sys.executable, "-m", "agents.cli", "evolve", "--optimizer",
                           "examples.my_optimizer:OpenAIES", "--schedule", "adult", "--generations", "3",
                           "--seeds", "1", "--episode-time", "12", "--out", str(out), "--quiet"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    records = load_records(out)
    assert len(records) == 3 * 20 and records.generation.max() == 3
    proc = subprocess.run([sys.executable, "-m", "agents.cli", "evolve", "--optimizer", "nosuchmodule:X",
                           "--schedule", "adult", "--generations", "1", "--seeds", "1", "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "cannot import optimiser module" in proc.stderr


def test_nevergrad_adapter_improves_and_replays():
    pytest.importorskip("nevergrad")
    from agents.adapters import NevergradOptimizer

    a = NevergradOptimizer(seed=4, population=8)
    fits = []
    for _ in range(12):
        g = a.ask()
        fits.append(sphere(g).max())
        a.tell(g, sphere(g))
    assert max(fits[-3:]) > fits[0]
    b = NevergradOptimizer(seed=4, population=8)
    b.load_state_dict(json.loads(json.dumps(a.state_dict())))
    assert np.array_equal(a.ask(), b.ask())


# --- the protocol: populations, evaluations per generation, best, stop ----------------------

class _RandomSearch:
    """A minimal one-candidate-at-a-time minimiser for the adapter."""

    def __init__(self, dim, seed):
        self.rng = np.random.default_rng(seed)
        self.dim = dim

    def ask(self):
        return self.rng.random(self.dim)

    def tell(self, candidate, loss):
        pass


@pytest.mark.parametrize("cls, text, expected", [
    (MuLambdaES, None, {"mu": 5, "lam": 15}),
    (MuLambdaES, "2+5", {"mu": 2, "lam": 5}),
    (AFPO, None, {"population": 30}),
    (AFPO, "12", {"population": 12}),
    (CMAES, None, {"popsize": 20}),
    (CMAES, "12", {"popsize": 12}),
    (CMAES, "5+15", {"popsize": 20}),          # the paper's ES's budget
    (AskTellAdapter, "8", {"population": 8}),  # the default: population=N for a constructor that takes it
    (AskTellAdapter, None, {}),
])
def test_each_optimizer_parses_its_population(cls, text, expected):
    assert cls.parse_population(text) == expected


@pytest.mark.parametrize("cls, text, message", [
    (AFPO, "5+15", "afpo takes --population as the number of survivors"),
    (AFPO, "0", "survivors"),
    (MuLambdaES, "20", "PARENTS\\+CHILDREN"),
    (MuLambdaES, "0+3", "at least 1 parent"),
    (CMAES, "1", "population size N >= 2"),
    (CMAES, "big", "population size"),
    (AskTellAdapter, "2+3", "population size N >= 1"),
])
def test_populations_an_optimizer_cannot_mean_are_refused(cls, text, message):
    with pytest.raises(ValueError, match=message):
        cls.parse_population(text)


def test_an_optimizer_without_a_population_refuses_one():
    class Fixed(Optimizer):
        def ask(self):
            return np.zeros((1, self.dim))

        def tell(self, genotypes, fitness):
            pass

    assert Fixed.parse_population(None) == {}
    with pytest.raises(ValueError, match="Fixed takes no --population"):
        Fixed.parse_population("20")


def _optimizers():
    return [MuLambdaES(mu=2, lam=5, seed=1), AFPO(dim=24, seed=1, population=4),
            AFPO(dim=24, seed=1, population=4, reevaluate=False), CMAES(seed=1, popsize=6),
            AskTellAdapter(_RandomSearch, seed=1, population=5)]


@pytest.mark.parametrize("index", range(5))
def test_evaluations_per_generation_best_and_ids(index):
    opt = _optimizers()[index]
    told, ids = [], []
    for generation in range(4):
        g = opt.ask()
        if generation:
            assert len(g) == opt.evaluations_per_generation       # what a generation costs, as said
        f = sphere(g)
        told += list(zip(f, g, opt.member_ids))
        ids += opt.member_ids.tolist()
        opt.tell(g, f)
    best_f, best_g, best_id = max(told, key=lambda t: t[0])
    assert opt.best.fitness == best_f and np.array_equal(opt.best.genotype, best_g) and opt.best.member == best_id
    assert opt.next_id == max(ids) + 1                     # one id counter, in the base class
    # best, ids and the rest survive a checkpoint through JSON
    again = _optimizers()[index]
    again.load_state_dict(json.loads(json.dumps(opt.state_dict())))
    assert again.best.fitness == opt.best.fitness and np.array_equal(again.best.genotype, opt.best.genotype)
    assert np.array_equal(again.ask(), opt.ask()) and np.array_equal(again.member_ids, opt.member_ids)
    assert opt.stop() == {} or isinstance(opt, CMAES)


class _Uniform(Optimizer):
    """The smallest optimiser of the template protocol: _ask and _tell only."""

    def __init__(self, dim=3, seed=0, n=4, returns=None):
        super().__init__(dim, seed)
        self.n, self.returns, self.told = n, returns, []

    def _ask(self):
        return self.rng.random((self.n, self.dim)) if self.returns is None else self.returns

    def _tell(self, genotypes, fitness):
        self.told.append((genotypes, fitness))


def test_the_template_checks_what_is_asked():
    assert _Uniform().ask().shape == (4, 3)
    for returns, message in ((np.zeros((4, 2)), r"shape \(4, 2\), expected \(n, 3\)"),
                             (np.zeros(3), r"shape \(3,\)"), (np.zeros((0, 3)), "n >= 1"),
                             (np.full((2, 3), np.nan), "non-finite genes")):
        with pytest.raises(ValueError, match=message):
            _Uniform(returns=returns).ask()


@pytest.mark.parametrize("fitness, message", [
    ([1.0, np.nan, 2.0, 3.0], "fitness must be finite, got NaN for genotype 1"),
    ([1.0, 2.0, np.inf, -np.inf], "got inf for genotype 2 \\(2 non-finite values\\)"),
    ([1.0, 2.0], "4 genotypes but 2 fitness values"),
])
def test_the_template_refuses_bad_fitness_before_the_optimiser_sees_it(fitness, message):
    opt = _Uniform()
    g = opt.ask()
    with pytest.raises(ValueError, match=message):
        opt.tell(g, fitness)
    assert opt.told == [] and opt.best is None
    opt.tell(g, np.arange(4.0))                            # the ask still stands
    assert len(opt.told) == 1


def test_the_template_refuses_tells_that_answer_no_ask():
    opt = _Uniform()
    with pytest.raises(ValueError, match="nothing to tell: call ask"):
        opt.tell(np.zeros((4, 3)), np.zeros(4))
    g = opt.ask()
    with pytest.raises(ValueError, match=r"shape \(n, 3\), got \(4, 2\)"):
        opt.tell(g[:, :2], np.zeros(4))
    with pytest.raises(ValueError, match=r"genotypes of the last ask\(\) \(shape \(4, 3\)\), got shape \(3, 3\)"):
        opt.tell(g[:3], np.zeros(3))
    opt.tell(g, np.zeros(4))
    with pytest.raises(ValueError, match="each ask is told once"):
        opt.tell(g, np.zeros(4))


def test_the_template_tracks_the_best_and_numbers_new_members():
    opt = _Uniform()
    g1 = opt.ask()
    assert opt.member_ids.tolist() == [0, 1, 2, 3] and opt.parent_ids.tolist() == [-1] * 4
    opt.tell(g1, [1.0, 5.0, 5.0, 2.0])
    assert opt.best.fitness == 5.0 and opt.best.member == 1 and np.array_equal(opt.best.genotype, g1[1])
    g2 = opt.ask()
    assert opt.member_ids.tolist() == [4, 5, 6, 7]
    opt.tell(g2, [5.0, 0.0, 0.0, 0.0])                       # a tie keeps the first
    assert opt.best.member == 1
    opt.tell(opt.ask(), [0.0, 0.0, 7.0, 0.0])
    assert opt.best.fitness == 7.0 and opt.best.member == 10
    g = opt.told[-1][0]
    assert g.dtype == np.float64 and opt.best.genotype is not g   # a copy: the optimiser may reuse its arrays


def test_an_optimizer_of_the_old_protocol_overriding_ask_and_tell_still_works():
    class Old(Optimizer):
        """ask and tell overridden whole, as before the template (0.3)."""

        def ask(self):
            self.member_ids, self.parent_ids = self._new_ids(2), np.full(2, -1)
            return np.full((2, self.dim), 0.5)

        def tell(self, genotypes, fitness):
            genotypes, fitness = self._check_tell(genotypes, fitness)
            self._update_best(genotypes, fitness)

    opt = Old(dim=2)
    opt.tell(opt.ask(), [1.0, 3.0])
    assert opt.best.fitness == 3.0 and opt.best.member == 1
    with pytest.raises(TypeError, match="overrides ask"):
        opt._ask()

    class Neither(Optimizer):
        pass

    with pytest.raises(TypeError, match="abstract"):
        Neither(dim=2)


def test_cma_stop_is_pycmas():
    es = CMAES(seed=4, popsize=6)
    for _ in range(200):
        if es.stop():
            break
        g = es.ask()
        es.tell(g, np.zeros(len(g)))                        # a flat fitness: pycma gives up
    conditions = es.stop()
    assert conditions and set(conditions) & {"tolflatfitness", "tolfun", "tolfunhist"}, conditions


def test_history_replay_restores_the_history_once():
    a = CMAES(seed=5, popsize=4)
    for _ in range(3):
        g = a.ask()
        a.tell(g, sphere(g))
    b = CMAES(seed=5, popsize=4)
    b.load_state_dict(a.state_dict())
    assert b.state_dict()["history"] == a.state_dict()["history"] and len(b.state_dict()["history"]) == 3
    assert b.next_id == a.next_id == 12


# --- plug-ins: module:Class from the working directory, path/to/file.py:Class -------------------

STOPPING = '''
import numpy as np
from agents.mu_lambda import MuLambdaES


class StopAfter(MuLambdaES):
    """The paper's ES that asks to stop after `generations` generations."""

    def __init__(self, generations=3, **kwargs):
        super().__init__(**kwargs)
        self.generations, self.told = generations, 0

    def tell(self, genotypes, fitness):
        super().tell(genotypes, fitness)
        self.told += 1

    def stop(self):
        return {"generations": np.int64(self.told)} if self.told >= self.generations else {}

    def state_dict(self):
        return dict(super().state_dict(), told=self.told)

    def load_state_dict(self, state):
        super().load_state_dict(state)
        self.told = state["told"]
'''


@pytest.fixture
def clean_imports(monkeypatch):
    """Undo what resolving plug-ins does to sys.path and sys.modules."""
    monkeypatch.setattr(sys, "path", list(sys.path))
    before = set(sys.modules)
    yield
    for name in set(sys.modules) - before:
        del sys.modules[name]


def test_plugins_resolve_from_the_working_directory_and_from_files(tmp_path, monkeypatch, clean_imports):
    from agents.plugins import load_attribute
    from agents.runner import resolve_optimizer

    pkg = tmp_path / "my_plugins_pkg"
    pkg.mkdir()
    (pkg / "stopping.py").write_text(STOPPING)
    monkeypatch.chdir(tmp_path)
    assert str(tmp_path) not in sys.path
    by_module = resolve_optimizer("my_plugins_pkg.stopping:StopAfter")      # a namespace package in the cwd
    by_file = resolve_optimizer("my_plugins_pkg/stopping.py:StopAfter")     # relative to the cwd
    by_path = resolve_optimizer(f"{pkg / 'stopping.py'}:StopAfter")          # absolute
    assert by_module.__name__ == by_file.__name__ == "StopAfter" and by_file is by_path
    assert issubclass(by_module, Optimizer)
    assert load_attribute("my_plugins_pkg.stopping:StopAfter.stop", "x") is by_module.stop


@pytest.mark.parametrize("spec, message", [
    ("nosuchmodule_xyz:Opt", "cannot import optimiser module 'nosuchmodule_xyz': no module named "
                             "'nosuchmodule_xyz' on the Python path or in the working directory"),
    ("missing/file.py:Opt", "optimiser file 'missing/file.py' does not exist"),
    ("plug.py:Nope", "'plug.py' has no 'Nope' \\(its classes: Broken, Good\\)"),
    ("plug.py:Broken", "not a subclass of agents.base.Optimizer"),
    ("crash.py:X", "cannot import optimiser file 'crash.py': ZeroDivisionError"),
    ("needs.py:X", "cannot import optimiser file 'needs.py': ModuleNotFoundError.*not_installed_anywhere"),
    ("plug.py:", "expected module:NAME or path/to/file.py:NAME"),
    ("nosuch-optimizer", "unknown optimizer 'nosuch-optimizer'; use one of mu-lambda, afpo, cma"),
])
def test_plugin_errors_say_what_was_looked_for(tmp_path, monkeypatch, clean_imports, spec, message):
    from agents.runner import resolve_optimizer

    (tmp_path / "plug.py").write_text("from agents.mu_lambda import MuLambdaES\n"
                                      "class Good(MuLambdaES):\n    pass\nclass Broken:\n    pass\n")
    (tmp_path / "crash.py").write_text("1 / 0\n")
    (tmp_path / "needs.py").write_text("import not_installed_anywhere\n")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=message):
        resolve_optimizer(spec)


def test_env_plugins_register_from_a_file(tmp_path, monkeypatch, clean_imports):
    import gymnasium as gym

    from agents.plugins import resolve_env_id

    (tmp_path / "my_envs.py").write_text(
        "import gymnasium as gym\n"
        "gym.register(id='PluginGait-v0', entry_point='devoevo_gym.envs:StarfishGaitEnv',\n"
        "             vector_entry_point='devoevo_gym.envs:StarfishGaitVectorEnv')\n")
    monkeypatch.chdir(tmp_path)
    assert resolve_env_id("DevoEvo/StarfishGait-v0") == "DevoEvo/StarfishGait-v0"
    assert resolve_env_id("my_envs.py:PluginGait-v0") == "PluginGait-v0"
    assert gym.spec("PluginGait-v0").entry_point == "devoevo_gym.envs:StarfishGaitEnv"
    with pytest.raises(ValueError, match="cannot import env module 'no_envs_here'"):
        resolve_env_id("no_envs_here:X-v0")


def test_the_runner_honours_stop(tmp_path, monkeypatch, clean_imports):
    from agents import records
    from agents.experiment import status
    from agents.runner import run_state

    (tmp_path / "stopping.py").write_text(STOPPING)
    monkeypatch.chdir(tmp_path)
    config = RunConfig(seed=1, generations=10, optimizer="stopping.py:StopAfter",
                       optimizer_kwargs={"generations": 3, "mu": 1, "lam": 2}, env_kwargs={"episode_time": 12.0},
                       checkpoint_every=2)
    run = run_evolution(config, tmp_path / "cond" / "seed_0001")
    frame = load_records(run)
    assert frame.generation.max() == 3 and len(frame) == 3 * 3       # stopped mid-chunk: checkpointed there
    checkpoint = records.read_json(run / records.CHECKPOINT, "checkpoint")
    assert checkpoint["generation"] == 3 and checkpoint["stopped"] == {"generations": 3}
    state = run_state(run)
    assert state["done"] and state["stopped"] == {"generations": 3}
    assert "1/1 runs done, 3/10 generations checkpointed (1 stopped early by their optimiser)" in status(
        [tmp_path / "cond"])[0]
    run_evolution(config, run)                                      # a rerun does nothing more
    pd.testing.assert_frame_equal(frame, load_records(run))
