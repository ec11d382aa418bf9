"""Studies spread over machines: run folders copied elsewhere (studies/, committed) resume there.

studies/<name>/study.json names the experiment file; its run folders sit in studies/<name>/<the
file's out folder name>/<condition>/seed_NNNN, as ``devoevo evolve`` wrote them.
"""

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from agents.experiment import experiment_tasks, load_experiment
from agents.records import load_records
from agents.runner import RunConfig, check_folder, run_evolution, run_state

ROOT = Path(__file__).resolve().parents[1]


def committed_runs():
    """``(study, config, run_dir)`` of every run folder committed under studies/."""
    for meta in sorted((ROOT / "studies").glob("*/study.json")):
        spec = load_experiment(ROOT / json.loads(meta.read_text())["experiment"])
        tasks, _, _ = experiment_tasks(spec, meta.parent / Path(spec["out"]).name)
        yield from ((meta.parent.name, config, run_dir) for config, run_dir in tasks if run_dir.exists())


def test_committed_study_folders_resume_under_their_experiment_file():
    """Every committed run folder is one its experiment file's config resumes today (same config,
    solver and dynamics), with records from generation 1 to its checkpoint at least (a kill between
    a chunk and its checkpoint leaves one more chunk, which the resume writes again, the same)."""
    runs = list(committed_runs())
    if not runs:
        pytest.skip("no study in progress is committed under studies/")
    for study, config, run_dir in runs:
        assert check_folder(config, run_dir), run_dir
        state = run_state(run_dir)
        assert 0 < state["checkpointed"] <= config.generations
        frame = load_records(run_dir)
        assert frame.generation.min() == 1 and frame.generation.max() >= state["checkpointed"], run_dir


def test_a_run_copied_elsewhere_resumes_to_the_same_records(tmp_path, monkeypatch):
    """A run killed part-way, its folder copied to another place (another machine, a commit),
    resumes there to the records of an uninterrupted run, bit for bit."""
    from agents import records

    config = RunConfig(seed=3, generations=6, checkpoint_every=2, env_kwargs={"episode_time": 12.0})
    whole = run_evolution(config, tmp_path / "whole" / "seed_0003")
    real = records.write_json_atomic

    def dies_at_generation_4(path, data):
        if Path(path).name == records.CHECKPOINT and data["generation"] == 4:
            raise KeyboardInterrupt
        real(path, data)

    monkeypatch.setattr(records, "write_json_atomic", dies_at_generation_4)
    with pytest.raises(KeyboardInterrupt):
        run_evolution(config, tmp_path / "machine-1" / "seed_0003")
    monkeypatch.setattr(records, "write_json_atomic", real)
    moved = tmp_path / "machine-2" / "seed_0003"
    shutil.copytree(tmp_path / "machine-1" / "seed_0003", moved)
    shutil.rmtree(tmp_path / "machine-1")
    assert check_folder(config, moved) and run_state(moved)["checkpointed"] == 2
    run_evolution(config, moved)
    pd.testing.assert_frame_equal(load_records(whole), load_records(moved))
