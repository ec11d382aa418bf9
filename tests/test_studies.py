"""Studies spread over machines: the run folders committed under studies/ resume there (a folder
copied to another place resumes to the same records: tests/test_agents.py).

studies/<name>/study.json names the experiment file; its run folders sit in studies/<name>/<the
file's out folder name>/<condition>/seed_NNNN, as ``devoevo evolve`` wrote them.
"""

import json
from pathlib import Path

import pytest

from agents.experiment import experiment_tasks, load_experiment
from agents.records import load_records
from agents.runner import check_folder, run_state

ROOT = Path(__file__).resolve().parents[1]


def committed_runs():
    """``(config, run_dir)`` of every run folder committed under studies/."""
    for meta in sorted((ROOT / "studies").glob("*/study.json")):
        spec = load_experiment(ROOT / json.loads(meta.read_text())["experiment"])
        tasks, _, _ = experiment_tasks(spec, meta.parent / Path(spec["out"]).name)
        yield from ((config, run_dir) for config, run_dir in tasks if run_dir.exists())


def test_committed_study_folders_resume_under_their_experiment_file():
    """Every committed run folder is one its experiment file's config resumes today (same config,
    solver and dynamics), with records from generation 1 to its checkpoint at least (a kill between
    a chunk and its checkpoint leaves one more chunk, which the resume writes again, the same)."""
    runs = list(committed_runs())
    if not runs:
        pytest.skip("no study in progress is committed under studies/")
    for config, run_dir in runs:
        assert check_folder(config, run_dir), run_dir
        state = run_state(run_dir)
        assert 0 < state["checkpointed"] <= config.generations
        frame = load_records(run_dir)
        assert frame.generation.min() == 1 and frame.generation.max() >= state["checkpointed"], run_dir
