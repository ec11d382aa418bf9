"""CMA-ES, user optimisers through the CLI, the nevergrad adapter."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from agents.cma_es import CMAES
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
