"""The (mu + lambda) ES, the runner's records, checkpoints and resume, executors, CLI."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from agents import experiment, migrations, records
from agents.base import mirror
from agents.cli import main as cli_main
from agents.executors import cohorts, run_many
from agents.mu_lambda import MuLambdaES
from agents.runner import RunConfig, check_folder, run_cohort, run_evolution, run_state

# short episodes (settling + 2.6 s of gait) keep these tests quick
FAST = {"episode_time": 12.0}


def fast_config(seed=1, generations=6, **kw):
    kw.setdefault("optimizer_kwargs", {"mu": 2, "lam": 3})
    return RunConfig(seed=seed, generations=generations, env_kwargs=FAST, checkpoint_every=2, **kw)


# --- the ES -------------------------------------------------------------------

def test_mirror():
    x = np.array([0.2, 1.3, -0.1, 2.4, -1.7, 0.0, 1.0])
    assert np.allclose(mirror(x), [0.2, 0.7, 0.1, 0.4, 0.3, 0.0, 1.0])


def test_es_mutation_changes_exactly_two_genes_within_bounds():
    es = MuLambdaES(mu=5, lam=15, seed=3)
    for _ in range(30):
        genotypes = es.ask()
        assert ((genotypes >= 0) & (genotypes <= 1)).all()
        if es.parents is not None:
            parents = genotypes[:5]
            for child, parent_id in zip(genotypes[5:], es.parent_ids[5:]):
                parent = parents[list(es.member_ids[:5]).index(parent_id)]
                assert (child != parent).sum() == 2
        es.tell(genotypes, es.rng.normal(size=len(genotypes)))


def test_es_parents_survive_and_are_reevaluated():
    es = MuLambdaES(mu=2, lam=5, seed=0)
    first = es.ask()
    assert first.shape == (7, 24) and (es.parent_ids == -1).all()
    fitness = np.arange(7.0)
    es.tell(first, fitness)
    second = es.ask()
    # the two best (6 and 5) come back first, as themselves, to be evaluated again
    assert np.array_equal(second[:2], first[[6, 5]])
    assert es.member_ids[:2].tolist() == [6, 5] and es.parent_ids[:2].tolist() == [6, 5]
    # 5 children dealt in rank order: 3 from the best, 2 from the second
    assert es.parent_ids[2:].tolist() == [6, 5, 6, 5, 6]
    assert len(set(es.member_ids.tolist())) == 7 and es.member_ids[2:].min() == 7
    # a child that beats its parent replaces it
    f2 = np.array([0.0, 0.0, 9.0, 0.0, 0.0, 0.0, 0.0])
    es.tell(second, f2)
    assert es.parent_member_ids[0] == es.member_ids[2]


def test_es_state_dict_round_trip_is_exact():
    a = MuLambdaES(seed=5)
    for _ in range(3):
        g = a.ask()
        a.tell(g, g.sum(axis=1))
    state = json.loads(json.dumps(a.state_dict()))       # through JSON, as checkpoints are
    b = MuLambdaES(seed=99)
    b.load_state_dict(state)
    assert np.array_equal(a.ask(), b.ask())


def test_es_rejects_bad_tells():
    es = MuLambdaES(mu=1, lam=1)
    g = es.ask()
    with pytest.raises(ValueError, match="NaN"):
        es.tell(g, [np.nan, 1.0])
    with pytest.raises(ValueError, match="fitness values"):
        es.tell(g, [1.0])


# --- records, checkpoints, resume ----------------------------------------------

def read(run_dir):
    return records.load_records(run_dir).drop(columns="condition")


def test_records_schema_and_pairing(tmp_path):
    adult = run_evolution(fast_config(seed=4, generations=3), tmp_path / "adult")
    muscle = run_evolution(fast_config(seed=4, generations=3, schedule="muscle:0.5@3"), tmp_path / "muscle")
    a, m = read(adult), read(muscle)
    assert list(a.columns) == records.SCHEMA.names
    assert len(a) == 3 * 5 and a.generation.tolist() == [1] * 5 + [2] * 5 + [3] * 5
    # paired: both conditions start from the same initial population
    first = lambda df: np.stack(df[df.generation == 1].genotype.to_numpy())
    assert np.array_equal(first(a), first(m))
    assert m[m.generation == 1]["size"].eq(0.5).all() and m[m.generation == 3]["size"].eq(1.0).all()
    assert m[m.generation == 1]["mass"].eq(0.125).all()
    # no wall-clock times in the records; the config is stored with the version
    config = json.loads((adult / records.CONFIG).read_text())
    assert config["run"]["seed"] == 4 and "devoevo_gym_version" in config
    # one-liner reads
    assert len(pd.read_parquet(adult)) == 15


def test_rerun_of_a_finished_run_changes_nothing(tmp_path):
    run = run_evolution(fast_config(), tmp_path / "r")
    before = read(run)
    run_evolution(fast_config(), run)
    pd.testing.assert_frame_equal(before, read(run))


def test_resume_after_a_death_between_records_and_checkpoint(tmp_path, monkeypatch):
    reference = read(run_evolution(fast_config(), tmp_path / "ref"))
    real = records.write_json_atomic

    def dies_at_generation_4(path, data):
        if Path(path).name == records.CHECKPOINT and data["generation"] == 4:
            # the records of 3-4 are on disk, a half-written checkpoint too
            Path(path).with_name("." + records.CHECKPOINT + ".tmp").write_text('{"generat')
            raise KeyboardInterrupt
        real(path, data)

    monkeypatch.setattr(records, "write_json_atomic", dies_at_generation_4)
    with pytest.raises(KeyboardInterrupt):
        run_evolution(fast_config(), tmp_path / "crash")
    monkeypatch.setattr(records, "write_json_atomic", real)
    assert (tmp_path / "crash" / "gen-000003-000004.parquet").exists()
    assert json.loads((tmp_path / "crash" / records.CHECKPOINT).read_text())["generation"] == 2
    run_evolution(fast_config(), tmp_path / "crash")
    pd.testing.assert_frame_equal(reference, read(tmp_path / "crash"))


def test_progress_and_status_show_the_best_fitness_so_far(tmp_path, monkeypatch):
    """Not the last generation's best: AFPO without re-evaluation keeps its champion without
    evaluating it again, so the last generation's evaluations may all be worse."""
    from agents import runner

    config = fast_config(generations=6, optimizer="afpo", optimizer_kwargs={"population": 3, "reevaluate": False})
    run = _interrupted(config, tmp_path / "cond" / "seed_0001", monkeypatch)   # checkpoint at 2
    # on resume the best so far comes back from the records the checkpoint holds
    assert runner._Run(config, run, runner.Evaluator(config).dim).best == read(run).fitness.max()
    run_evolution(config, run)
    frame = read(run)
    best, last = frame.fitness.max(), frame[frame.generation == 6].fitness.max()
    assert records.read_json(run / records.PROGRESS, "progress")["best_so_far"] == best
    assert experiment.status([tmp_path / "cond"])[0].startswith(
        f"{tmp_path / 'cond'}: 1/1 runs done, 6/6 generations checkpointed, best fitness so far {best:.2f}")
    assert best > last                    # this seed's champion is older than its last generation
    # a finished folder of 0.4, whose progress held the last generation's best: status leaves it
    # out until the runner opens the folder again (running nothing) and writes the best so far
    old = {k: v for k, v in records.read_json(run / records.PROGRESS, "progress").items() if k != "best_so_far"}
    records.write_json_atomic(run / records.PROGRESS, {**old, "best_fitness": last})
    assert experiment.status([tmp_path / "cond"])[0].endswith("6/6 generations checkpointed")
    run_evolution(config, run)
    assert records.read_json(run / records.PROGRESS, "progress")["best_so_far"] == best


def test_resume_after_kill_9(tmp_path):
    """A real SIGKILL in the middle of a run (and of a generation), then the same command."""
    out = tmp_path / "runs"
    cmd = [sys.executable, "-m", "agents.cli", "evolve", "--schedule", "muscle:0.5@20", "--generations", "30",
           "--seeds", "3", "--population", "1+2", "--checkpoint-every", "4", "--episode-time", "12",
           "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    checkpoint = out / "seed_0003" / records.CHECKPOINT
    deadline = time.time() + 120
    while time.time() < deadline and not checkpoint.exists():
        time.sleep(0.02)
    time.sleep(0.35)                      # somewhere in a later generation
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert records.read_json(checkpoint, "checkpoint")["generation"] < 30
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    reference = tmp_path / "ref"
    subprocess.run(cmd[:-3] + ["--out", str(reference), "--quiet"], check=True, stdout=subprocess.DEVNULL)
    pd.testing.assert_frame_equal(read(out / "seed_0003"), read(reference / "seed_0003"))


def test_pool_workers_stop_when_their_parent_is_killed(tmp_path):
    """SIGKILL of the parent does not reach its pool workers: they must notice
    and stop rather than run on, unattended, in the folders."""
    out = tmp_path / "runs"
    cmd = [sys.executable, "-m", "agents.cli", "evolve", "--schedule", "adult", "--generations", "100000",
           "--seeds", "1-2", "--workers", "2", "--population", "1+2", "--episode-time", "12", "--out", str(out),
           "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runs = [out / "seed_0001", out / "seed_0002"]
    deadline = time.time() + 120
    while time.time() < deadline and not all((r / records.PROGRESS).exists() for r in runs):
        time.sleep(0.05)
    assert proc.poll() is None and all((r / records.PROGRESS).exists() for r in runs)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    time.sleep(3.0)                       # the workers' watchdogs poll every second

    def generations():
        return [run_state(r)["generation"] for r in runs]

    before = generations()
    time.sleep(2.0)
    assert generations() == before


@pytest.mark.parametrize("to_group", [True, False], ids=["ctrl-c", "kill-int-parent"])
def test_ctrl_c_stops_a_pool_of_workers_at_once(tmp_path, to_group):
    """Ctrl-C (SIGINT to the whole process group) or SIGINT to the parent alone: the
    command ends within seconds with its resume message, and no worker runs on (the
    pool used to wait for every cohort, queued ones included, to finish)."""
    out = tmp_path / "runs"
    cmd = [sys.executable, "-m", "agents.cli", "evolve", "--schedule", "adult", "--generations", "100000",
           "--seeds", "1-3", "--workers", "2", "--cohort-lanes", "1", "--population", "1+2",
           "--episode-time", "12", "--out", str(out), "--quiet"]
    # a shell's background job (CI's, say) ignores SIGINT, and so would its children
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    runs = [out / f"seed_000{seed}" for seed in (1, 2, 3)]
    deadline = time.time() + 120
    while time.time() < deadline and sum((r / records.PROGRESS).exists() for r in runs) < 2:
        time.sleep(0.05)
    assert proc.poll() is None
    if to_group:
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGINT)
    started = time.time()
    try:
        assert proc.wait(timeout=30) == 130
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert time.time() - started < 10
    assert "interrupted; rerun the same command to resume" in proc.stderr.read()

    def generations():
        return [run_state(r)["generation"] for r in runs]

    before = generations()
    time.sleep(2.0)
    assert generations() == before


def test_refuses_a_folder_of_another_config(tmp_path):
    run = run_evolution(fast_config(generations=2), tmp_path / "r")
    with pytest.raises(records.RunFolderError, match="different config.*schedule"):
        run_evolution(fast_config(generations=2, schedule="mass:0.125@2"), run)


def test_the_solver_is_part_of_a_runs_config(tmp_path):
    """A folder made with one solver is never resumed with another; folders from before
    the setting existed were simulated with the paper's and resume as such."""
    run = run_evolution(fast_config(generations=2), tmp_path / "r")
    stored = json.loads((run / records.CONFIG).read_text())
    assert stored["run"]["solver"] == "converged"
    with pytest.raises(records.RunFolderError, match="different config.*solver: 'converged' in the folder vs 'paper'"):
        run_evolution(fast_config(generations=2, solver="paper"), run)
    paper = run_evolution(fast_config(generations=2, solver="paper"), tmp_path / "p")
    old = json.loads((paper / records.CONFIG).read_text())
    del old["run"]["solver"], old["format_version"], old["solver_settings"]     # format 0
    (paper / records.CONFIG).write_text(json.dumps(old))
    run_evolution(fast_config(generations=2, solver="paper"), paper)          # resumes: the same config
    with pytest.raises(records.RunFolderError, match="solver: 'paper' in the folder vs 'converged'"):
        run_evolution(fast_config(generations=2), paper)
    assert RunConfig.from_dict(old["run"]).solver == "paper"
    # such an old folder's stiffness: schedule developed linearly: it is read as linear-stiffness:
    stiff = run_evolution(fast_config(generations=2, solver="paper", schedule="linear-stiffness:4@2"),
                          tmp_path / "s")
    old = json.loads((stiff / records.CONFIG).read_text())
    del old["run"]["solver"], old["format_version"], old["solver_settings"]
    old["run"]["schedule"] = "stiffness:4@2"
    (stiff / records.CONFIG).write_text(json.dumps(old))
    with pytest.raises(records.RunFolderError, match="schedule: 'linear-stiffness:4@2' in the folder vs "
                                                     "'stiffness:4@2' now.*older format.*solver_was_the_papers"):
        run_evolution(fast_config(generations=2, solver="paper", schedule="stiffness:4@2"), stiff)
    run_evolution(fast_config(generations=2, solver="paper", schedule="linear-stiffness:4@2"), stiff)
    # a folder whose preset has since changed settings is refused: the float64 "converged" of
    # 0.1 (format 1, no settings recorded), and 0.2's, which softened light robots' rigid links
    current = json.loads((run / records.CONFIG).read_text())
    assert current["solver_settings"] == "substeps=4,iterations=2,relax=0,max_substeps=16,cap=2,precision=float32"
    of_0_1 = {k: v for k, v in current.items() if k not in ("format_version", "solver_settings")}
    of_0_2 = dict(of_0_1, solver_settings="substeps=4,iterations=2,relax=0,cap=2,precision=float32")
    for old, match in ((of_0_1, "= 'its float64 settings of version 0.1'.*never resumed on other physics"),
                       (of_0_2, "= 'substeps=4,iterations=2,relax=0,cap=2,precision=float32'.*never resumed")):
        (run / records.CONFIG).write_text(json.dumps(old))
        with pytest.raises(records.RunFolderError, match=match):
            run_evolution(fast_config(generations=3), run)
    # the two solvers simulate different physics: the same seeds give other fitness
    a = records.load_records(run).fitness.to_numpy()
    b = records.load_records(paper).fitness.to_numpy()
    assert a.shape == b.shape and not np.array_equal(a, b)


def test_the_dynamics_version_is_part_of_a_runs_folder(tmp_path):
    """Folders record their robot's dynamics version and resume only on the same one; folders
    from before the record hold the first, which the starfish and the voxel lattice still
    simulate, and the Voxelyze port (vectorised since) does not."""
    from devoevo_gym.robots.base import FIRST_DYNAMICS
    from devoevo_gym.robots.voxel import VoxelRobot

    run = run_evolution(fast_config(generations=2), tmp_path / "r")
    stored = json.loads((run / records.CONFIG).read_text())
    assert stored["dynamics"] == FIRST_DYNAMICS
    del stored["dynamics"]                                  # a 0.4.0 folder
    (run / records.CONFIG).write_text(json.dumps(stored))
    run_evolution(fast_config(generations=2), run)          # accepted
    (run / records.CONFIG).write_text(json.dumps(dict(stored, dynamics="0")))
    with pytest.raises(records.RunFolderError, match="version '0' of .*dynamics.*never resumed on other physics"):
        run_evolution(fast_config(generations=2), run)
    assert VoxelRobot.dynamics({}) == VoxelRobot.dynamics({"model": "lattice"}) == FIRST_DYNAMICS
    assert VoxelRobot.dynamics({"model": "voxelyze"}) != FIRST_DYNAMICS
    # VoxelGait-v1's registered model (the port) counts, though the run's env kwargs leave it out
    from agents.runner import _dynamics

    v1 = RunConfig(seed=1, generations=1, env_id="DevoEvo/VoxelGait-v1", optimizer="afpo")
    assert "model" not in v1.env_kwargs and _dynamics(v1) == VoxelRobot.dynamics({"model": "voxelyze"})
    assert _dynamics(dataclasses.replace(v1, env_id="DevoEvo/VoxelGait-v0")) == FIRST_DYNAMICS


def _interrupted(config, run_dir, monkeypatch):
    """``run_dir`` as a kill leaves it just before the checkpoint of generation 4."""
    real = records.write_json_atomic

    def dies_at_generation_4(path, data):
        if Path(path).name == records.CHECKPOINT and data["generation"] == 4:
            raise KeyboardInterrupt
        real(path, data)

    monkeypatch.setattr(records, "write_json_atomic", dies_at_generation_4)
    with pytest.raises(KeyboardInterrupt):
        run_evolution(config, run_dir)
    monkeypatch.setattr(records, "write_json_atomic", real)
    assert records.read_json(run_dir / records.CHECKPOINT, "checkpoint")["generation"] == 2
    return run_dir


def _old_layout(document: dict, version: int) -> dict:
    """A current config document as a folder of ``version`` held it (see agents.migrations)."""
    old = {k: v for k, v in document.items() if k != "format_version"}
    if version <= 1:
        del old["solver_settings"]
    if version == 0:
        old["run"] = {k: v for k, v in old["run"].items() if k not in ("solver", "adult_reevaluation")}
        old["run"]["schedule"] = old["run"]["schedule"].removeprefix("linear-")   # its name then
    return old


def test_a_run_copied_elsewhere_resumes_to_the_same_records(tmp_path, monkeypatch):
    """A run killed part-way, its folder copied to another place (another machine, a commit under
    studies/), resumes there to the records of an uninterrupted run, bit for bit."""
    import shutil

    config = fast_config()
    reference = read(run_evolution(config, tmp_path / "whole" / "seed_0001"))
    first = _interrupted(config, tmp_path / "machine-1" / "seed_0001", monkeypatch)
    moved = tmp_path / "machine-2" / "seed_0001"
    shutil.copytree(first, moved)
    shutil.rmtree(tmp_path / "machine-1")
    assert check_folder(config, moved) and run_state(moved)["checkpointed"] == 2
    run_evolution(config, moved)
    pd.testing.assert_frame_equal(reference, read(moved))


@pytest.mark.parametrize("version", [0, 1, 2])
def test_a_folder_of_an_older_format_resumes_with_identical_records(tmp_path, monkeypatch, version):
    # what a folder of format 0 ran: the paper's solver, mass itself linear (then spelled mass:)
    config = fast_config(generations=6, solver="paper", schedule="linear-mass:0.125@4")
    reference = read(run_evolution(config, tmp_path / "ref"))
    run = _interrupted(config, tmp_path / "old", monkeypatch)
    document = json.loads((run / records.CONFIG).read_text())
    assert document["format_version"] == migrations.FORMAT_VERSION == 3
    old = _old_layout(document, version)
    (run / records.CONFIG).write_text(json.dumps(old))
    assert migrations.format_of(old) == version
    upgraded, applied = migrations.read_config(run)
    assert upgraded == document and len(applied) == 3 - version
    assert run_state(run)["generations"] == 6 and not run_state(run)["done"]
    run_evolution(config, run)
    pd.testing.assert_frame_equal(reference, read(run))
    assert json.loads((run / records.CONFIG).read_text()) == old          # read, never rewritten


def test_a_folder_of_a_later_format_is_refused_in_one_line(tmp_path, capsys):
    argv = ["evolve", "--schedule", "adult", "--generations", "2", "--seeds", "1", "--population", "1+1",
            "--episode-time", "12", "--out", str(tmp_path / "cond"), "--quiet"]
    assert cli_main(argv) == 0
    run = tmp_path / "cond" / "seed_0001"
    document = json.loads((run / records.CONFIG).read_text())
    (run / records.CONFIG).write_text(json.dumps(dict(document, format_version=4, devoevo_gym_version="9.0")))
    message = "a run folder of format 4, written by devoevo-gym 9.0; this one .* reads formats up to 3: upgrade"
    with pytest.raises(records.RunFolderError, match=message):
        run_evolution(fast_config(generations=2, optimizer_kwargs={"mu": 1, "lam": 1}), run)
    capsys.readouterr()
    for command in (argv, ["status", str(tmp_path / "cond")]):
        assert cli_main(command) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("devoevo: error: ") and "format 4" in err[0], err
    for bad in ("4", 2.5, True, -1):
        (run / records.CONFIG).write_text(json.dumps(dict(document, format_version=bad)))
        with pytest.raises(records.RunFolderError, match="is not a format"):
            migrations.read_config(run)


def test_migrations_are_named_and_documented_and_lead_to_the_current_format():
    assert len(migrations.MIGRATIONS) == migrations.FORMAT_VERSION
    for n, migration in enumerate(migrations.MIGRATIONS):
        assert migration.__doc__.startswith(f"Format {n} to {n + 1}: ")
    with pytest.raises(records.RunFolderError, match="not a devoevo run config"):
        migrations.upgrade({"seed": 1})
    current = {"format_version": 3, "run": {"solver": "converged"}, "solver_settings": "x"}
    assert migrations.upgrade(current) == (current, [])


def test_record_file_names_round_trip():
    assert records.parse_chunk_name(records.chunk_name(51, 100)) == (51, 100)
    assert records.parse_chunk_name("gen-1000000-1000049.parquet") == (1000000, 1000049)
    for bad in ("gen-1-2.parquet", "gen-000002-000001.parquet", "gen-000001-000002.csv", "_config.json", 7):
        with pytest.raises(ValueError, match="not a record file name such as gen-000001-000050.parquet"):
            records.parse_chunk_name(bad)


@pytest.mark.parametrize("damage", ["checkpoint", "records"])
def test_refuses_corrupt_folders(tmp_path, capsys, damage):
    argv = ["evolve", "--schedule", "adult", "--generations", "4", "--seeds", "1", "--population", "2+3",
            "--checkpoint-every", "2", "--episode-time", "12", "--out", str(tmp_path / "cond"), "--quiet"]
    assert cli_main(argv) == 0
    run = tmp_path / "cond" / "seed_0001"
    if damage == "checkpoint":
        (run / records.CHECKPOINT).write_text("{not json")
        match = "checkpoint is corrupt"
    else:
        (run / "gen-000001-000002.parquet").write_bytes(b"PAR1 garbage")
        match = "records are unreadable"
    config = RunConfig.from_dict(json.loads((run / records.CONFIG).read_text())["run"])
    with pytest.raises(records.RunFolderError, match=match):
        run_evolution(config, run)
    capsys.readouterr()
    # the command line says the same, in one line, with exit code 2
    assert cli_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0]


# --- executors ------------------------------------------------------------------

def _tasks(root, seeds=(1, 2)):
    return [(fast_config(seed=s, generations=4, schedule="stiffness:4@4"), root / f"seed_{s:04d}") for s in seeds]


def test_threads_do_not_change_records(tmp_path):
    """20 members: three tiles of lanes, simulated in 1 or 2 threads."""
    tasks = {n: [(fast_config(generations=2, optimizer_kwargs={"mu": 5, "lam": 15}), tmp_path / f"t{n}" / "seed_0001")]
             for n in (1, 2)}
    for n, task in tasks.items():
        run_many(task, threads=n, quiet=True)
    one, two = (records.load_records(tmp_path / f"t{n}").drop(columns="condition") for n in (1, 2))
    pd.testing.assert_frame_equal(one, two)


def test_cohorts_give_each_run_its_solo_records(tmp_path):
    """Seeds evaluated together in one World (a cohort) record what they record alone, bit for
    bit, including one that resumes from a checkpoint the others are past."""
    seeds = (1, 2, 3)

    def tasks(folder):
        return [(fast_config(seed=s, generations=4), tmp_path / folder / f"seed_{s:04d}") for s in seeds]

    run_many(tasks("solo"), quiet=True, cohort_lanes=1)                    # one run a cohort
    together = tasks("together")
    run_evolution(*together[1])                                              # seed 2 done first,
    checkpoint = json.loads((together[1][1] / records.CHECKPOINT).read_text())
    assert checkpoint["generation"] == 4
    run_many(together[:1], quiet=True)                                       # seed 1 too
    assert [len(c) for c in cohorts(together)] == [3]
    run_cohort(together)                                                     # then all three
    solo, cohort = (records.load_records(tmp_path / f).drop(columns="condition") for f in ("solo", "together"))
    pd.testing.assert_frame_equal(solo, cohort)


def test_cohorts_group_runs_that_differ_only_in_their_seed(tmp_path):
    a = [(fast_config(seed=s), tmp_path / "a" / f"seed_{s:04d}") for s in range(1, 6)]
    b = [(fast_config(seed=s, schedule="mass:0.5@2"), tmp_path / "b" / f"seed_{s:04d}") for s in range(1, 6)]
    tasks = [t for pair in zip(a, b) for t in pair]                      # seed by seed, as experiment files
    groups = cohorts(tasks, lanes=10)                                    # 2+3: 5 lanes a run, 2 runs a cohort
    assert [[c.seed for c, _ in g] for g in groups] == [[1, 2], [1, 2], [3, 4], [3, 4], [5], [5]]
    assert [g[0][0].schedule for g in groups[:2]] == ["adult", "mass:0.5@2"]
    with pytest.raises(ValueError, match="differ only in their seed"):
        run_cohort([a[0], b[1]])


def test_cohorts_leave_no_worker_idle(tmp_path):
    """Fewer cohorts than workers: the largest is cut in two until every worker has one (or each
    run is alone); runs keep their order.  Records do not depend on the cut
    (test_cohorts_give_each_run_its_solo_records)."""
    tasks = [(fast_config(seed=s), tmp_path / f"seed_{s:04d}") for s in range(1, 6)]
    seeds = lambda groups: [[c.seed for c, _ in g] for g in groups]          # noqa: E731
    assert seeds(cohorts(tasks[:2])) == [[1, 2]]                              # one worker: one World
    assert seeds(cohorts(tasks[:2], workers=2)) == [[1], [2]]
    assert seeds(cohorts(tasks, workers=3)) == [[1, 2], [3], [4, 5]]
    assert seeds(cohorts(tasks, workers=8)) == [[1], [2], [3], [4], [5]]
    assert seeds(cohorts(tasks, lanes=10, workers=2)) == [[1, 2], [3, 4], [5]]   # enough already
    assert cohorts([], workers=2) == []


@pytest.mark.slow
def test_identical_records_across_executors(tmp_path):
    run_many(_tasks(tmp_path / "inline"), workers=1, quiet=True)
    run_many(_tasks(tmp_path / "pool"), workers=2, quiet=True)
    pytest.importorskip("ray")
    run_many(_tasks(tmp_path / "ray"), executor="ray", workers=2, quiet=True)
    inline = records.load_records(tmp_path / "inline").drop(columns="condition")
    for other in ("pool", "ray"):
        pd.testing.assert_frame_equal(inline, records.load_records(tmp_path / other).drop(columns="condition"))


# --- the command line -------------------------------------------------------------

@pytest.mark.parametrize("args, message", [
    (["--schedule", "muscel:0.5"], "unknown characteristic"),
    (["--schedule", "size:0.5@x"], "not an integer"),
    (["--seeds", "5-1"], "seeds"),
    (["--seeds", "a"], "seeds"),
    (["--population", "5x15"], "PARENTS\\+CHILDREN"),
    (["--population", "0+15"], "at least 1 parent"),
    (["--generations", "-3"], "positive integer"),
    (["--cohort-lanes", "0"], "positive integer"),
    (["--executor", "slurm"], "invalid choice"),
    # each optimiser says what it cannot mean by --population
    (["--optimizer", "afpo", "--population", "5+15"], "afpo takes --population as the number of survivors"),
    (["--optimizer", "cma", "--population", "1"], "population size N >= 2"),
    (["--optimizer", "examples/my_optimizer.py:OpenAIES", "--population", "7"], "OpenAIES.*even size"),
    (["--optimizer", "agents.adapters:AskTellAdapter", "--population", "5+15"], "population size N >= 1"),
    (["--optimizer", "no/such.py:X"], "optimiser file 'no/such.py' does not exist"),
    (["--env", "DevoEvo/Nope-v0"], "unknown env 'DevoEvo/Nope-v0'"),
    (["--solver", "fast"], "unknown solver 'fast'; use one of \\['converged', 'paper'\\]"),
    (["--solver", "substeps=0"], "substeps must be an integer >= 1"),
    (["--solver", ""], "--solver is empty"),
    (["--address", "1.2.3.4:5"], "--address is a Ray cluster's"),
])
def test_bad_cli_arguments(tmp_path, args, message):
    base = {"--schedule": "adult", "--generations": "2", "--seeds": "1", "--out": str(tmp_path / "o")}
    for i in range(0, len(args), 2):
        base[args[i]] = args[i + 1]
    argv = [sys.executable, "-m", "agents.cli", "evolve", "--quiet"] + [x for kv in base.items() for x in kv]
    proc = subprocess.run(argv, capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("devoevo: error:"), proc.stderr
    assert __import__("re").search(message, lines[0]), lines[0]
    assert not (tmp_path / "o").exists()


def test_cli_evolve_status_and_plot(tmp_path, capsys, monkeypatch):
    exp = tmp_path / "exp.toml"
    exp.write_text(f'out = "{tmp_path / "demo"}"\ngenerations = 3\nseeds = "1-2"\npopulation = "1+2"\n'
                   'episode_time = 12\n'
                   '[conditions]\nadult = "adult"\n"muscle0.5" = "muscle:0.5@3"\n')
    assert cli_main(["evolve", "--config", str(exp), "--quiet"]) == 0
    assert (tmp_path / "demo" / "_figures" / "fitness.png").stat().st_size > 10_000
    assert cli_main(["status", str(tmp_path / "demo")]) == 0
    out = capsys.readouterr().out
    assert "adult: 2/2 runs done" in out and "muscle0.5: 2/2 runs done" in out
    assert len(pd.read_parquet(tmp_path / "demo")) == 2 * 2 * 3 * 3
    # --seeds: a part of the file's seeds (as one machine of several runs them), not more
    other = tmp_path / "other.toml"
    other.write_text(exp.read_text().replace(str(tmp_path / "demo"), str(tmp_path / "part")))
    assert cli_main(["evolve", "--config", str(other), "--seeds", "2", "--quiet"]) == 0
    assert [p.name for p in (tmp_path / "part" / "adult").glob("seed_*")] == ["seed_0002"]
    assert cli_main(["evolve", "--config", str(other), "--seeds", "2-3", "--quiet"]) == 2
    assert "seeds [3] are not among" in capsys.readouterr().err
    # --conditions: a part of the file's conditions, in the folders the whole file writes
    assert cli_main(["evolve", "--config", str(other), "--conditions", "muscle0.5", "--seeds", "1", "--quiet"]) == 0
    assert sorted(p.name for p in (tmp_path / "part" / "muscle0.5").glob("seed_*")) == ["seed_0001", "seed_0002"]
    assert [p.name for p in (tmp_path / "part" / "adult").glob("seed_*")] == ["seed_0002"]
    assert cli_main(["evolve", "--config", str(other), "--conditions", "adult,muscle", "--quiet"]) == 2
    assert "muscle is not among" in capsys.readouterr().err and not (tmp_path / "part" / "muscle").exists()
    assert cli_main(["evolve", "--schedule", "adult", "--generations", "1", "--seeds", "1", "--out",
                     str(tmp_path / "o"), "--conditions", "adult", "--quiet"]) == 2
    assert "it needs --config" in capsys.readouterr().err
    assert cli_main(["evolve", "--config", str(other), "--conditions", " , ", "--quiet"]) == 2
    assert "names no condition" in capsys.readouterr().err
    # status --config: every run the file asks for, started or not, and the time the rest needs at
    # the pace the condition's runs last ran (here 36 s a generation: 3 generations left)
    (tmp_path / "part" / "adult" / "seed_0002" / "_log.jsonl").write_text(
        '{"generation": 3, "wall_s": 110.0, "evaluation_s": 108.0, "time": 2000.0}\n')
    more = tmp_path / "more.toml"
    more.write_text(other.read_text() + '"muscle0.25" = "muscle:0.25@3"\n')
    assert cli_main(["status", "--config", str(more)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "adult: 1/2 runs done, 3/6 generations checkpointed" in out[0]
    assert "left: seed_0001 (about 2 worker-minutes of evaluation at 36 s a generation a run" in out[0]
    assert "muscle0.5: 2/2 runs done, 6/6 generations checkpointed" in out[1] and "left" not in out[1]
    assert out[2].endswith("muscle0.25: 0/2 runs done, 0/6 generations checkpointed; left: seed_0001, seed_0002 "
                           "(pace not measured yet)")
    for args, message in ((["status"], "needs run folders or --config"),
                          (["status", str(tmp_path / "part"), "--config", str(other)], "(one of them)"),
                          (["status", str(tmp_path / "part"), "--out", "x"], "it needs --config")):
        assert cli_main(args) == 2 and message in capsys.readouterr().err
    # the figure of a part of the conditions is the whole study's: every condition with runs
    drawn = []
    monkeypatch.setattr(experiment, "evolve", lambda tasks, dirs, out, **kw: drawn.append(dirs) or out / "f.png")
    assert cli_main(["evolve", "--config", str(more), "--conditions", "muscle0.25", "--quiet"]) == 0
    assert [d.name for d in drawn[0]] == ["adult", "muscle0.5", "muscle0.25"]
    # the file's settings are the file's: given again on the command line they are refused, not ignored
    from agents.cli import FILE_SETTINGS

    values = {"--schedule": "adult", "--population": "2+4", "--optimizer": "cma", "--episode-time": "12",
              "--env": "x", "--encoding": "evo", "--model": "lattice", "--solver": "paper"}
    for flag, _ in FILE_SETTINGS:
        assert cli_main(["evolve", "--config", str(exp), "--quiet", flag, values.get(flag, "5")]) == 2
        assert f"{flag} with --config: with an experiment file, these are set in the file" in capsys.readouterr().err


def test_a_run_folder_is_locked_while_it_runs(tmp_path):
    from agents.runner import _lock

    run = tmp_path / "r"
    run.mkdir()
    held = _lock(run)
    try:
        with pytest.raises(records.RunFolderError, match="another process"):
            run_evolution(fast_config(generations=1), run)
    finally:
        held.close()
    run_evolution(fast_config(generations=1), run)          # free again


def test_one_failing_run_does_not_stop_the_others(tmp_path):
    tasks = _tasks(tmp_path / "exp", seeds=(1, 2))
    # seed 2's folder was made by another config: refused, while seed 1 runs to the end
    other = fast_config(seed=2, generations=1, schedule="mass:0.5@2")
    run_evolution(other, tasks[1][1])
    with pytest.raises(records.RunFolderError, match="1 of 2 runs failed.*seed_0002.*different config"):
        run_many(tasks, workers=2, quiet=True)
    assert json.loads((tasks[0][1] / records.CHECKPOINT).read_text())["generation"] == 4


def test_replay_films_the_best_member(tmp_path, capsys):
    run = run_evolution(fast_config(generations=2, schedule="muscle:0.5@2"), tmp_path / "r")
    assert cli_main(["replay", str(run), "--generation", "1", "--video", str(tmp_path / "best.gif")]) == 0
    assert (tmp_path / "best.gif").stat().st_size > 10_000
    assert "generation 1" in capsys.readouterr().out
    assert cli_main(["replay", str(tmp_path), "--video", str(tmp_path / "x.gif")]) == 2


def test_what_a_folder_or_a_file_cannot_mean_is_refused(tmp_path, capsys):
    """Found by an adversarial pass over the CLI: each of these ran, or crashed, before."""
    from agents.experiment import experiment_tasks, load_experiment, parse_seeds, report_conditions

    run = run_evolution(fast_config(generations=2), tmp_path / "a" / "adult" / "seed_0001")
    # records without the config that made them are not taken over by the next command
    orphan = tmp_path / "orphan" / "seed_0001"
    orphan.mkdir(parents=True)
    for name in (records.CHECKPOINT, "gen-000001-000002.parquet"):
        (orphan / name).write_bytes((run / name).read_bytes())
    with pytest.raises(records.RunFolderError, match="but no _config.json"):
        run_evolution(fast_config(generations=2), orphan)
    # a checkpoint of the wrong type is corrupt for status as for evolve
    bad = tmp_path / "bad" / "adult" / "seed_0001"
    bad.parent.mkdir(parents=True)
    __import__("shutil").copytree(run, bad)
    document = json.loads((bad / records.CHECKPOINT).read_text())
    (bad / records.CHECKPOINT).write_text(json.dumps({**document, "generation": "2"}))
    for check in (lambda: run_state(bad), lambda: run_evolution(fast_config(generations=2), bad)):
        with pytest.raises(records.RunFolderError, match="checkpoint is corrupt"):
            check()
    assert cli_main(["status", str(bad.parent)]) == 2
    # two condition folders of one name would be pooled into one condition
    twin = tmp_path / "b" / "adult" / "seed_0001"
    twin.parent.mkdir(parents=True)
    __import__("shutil").copytree(run, twin)
    for paths in ([tmp_path / "a" / "adult", twin.parent], [twin.parent, twin.parent]):
        with pytest.raises(ValueError, match="condition 'adult' is given"):
            report_conditions(paths)
    assert cli_main(["plot", str(tmp_path / "a" / "adult"), str(twin.parent), "--out", str(tmp_path / "f")]) == 2
    assert cli_main(["plot", str(tmp_path / "a" / "adult"), "--out", str(tmp_path / "f")]) == 0
    assert f"figure: {tmp_path / 'f.png'}" in capsys.readouterr().out and (tmp_path / "f.png").exists()
    # a Parquet file that is not a run's records
    stray = tmp_path / "stray" / "c" / "seed_0001"
    stray.mkdir(parents=True)
    pd.DataFrame({"x": [1]}).to_parquet(stray / "gen-000001-000001.parquet")
    with pytest.raises(records.RunFolderError, match="not a run's records"):
        records.load_records(stray.parent)
    # experiment files: numbers are not truncated, condition names stay inside out
    base = {"out": str(tmp_path / "e"), "generations": 2, "seeds": "1", "conditions": {"adult": "adult"}}
    for change, message in (({"generations": 2.9}, "generations must be an integer"),
                            ({"generations": True}, "generations must be an integer"),
                            ({"seeds": [1.9]}, "seeds must be integers"),
                            ({"out": 5}, "out is the experiment's folder"),
                            ({"episode_time": "long"}, "episode_time must be a number"),
                            ({"conditions": {"../escape": "adult"}}, "condition name '../escape'"),
                            ({"conditions": {"": "adult"}}, "condition name ''"),
                            ({"conditions": {"_figures": "adult"}}, "starting with . or _"),
                            ({"conditions": {"seed_x": "adult"}}, "seed_ \\(a run's folder\\)")):
        path = tmp_path / "e.json"
        path.write_text(json.dumps({**base, **change}))
        with pytest.raises(ValueError, match=message):
            experiment_tasks(load_experiment(path))
    path.write_text("[1, 2]")
    with pytest.raises(ValueError, match="a table of settings"):
        load_experiment(path)
    with pytest.raises(ValueError, match="at most 2\\*\\*63 - 1"):
        parse_seeds(str(2 ** 63))
    assert parse_seeds(list(np.arange(1, 4))) == [1, 2, 3]
    with pytest.raises(ValueError, match="checkpoint_every"):
        RunConfig(seed=1, generations=2, checkpoint_every=True)
    assert cli_main(["evolve", "--env", "DevoEvo/Starfish-v0", "--schedule", "adult", "--generations", "2",
                     "--seeds", "1", "--out", str(tmp_path / "closed"), "--quiet"]) == 2
    assert "is a closed-loop env" in capsys.readouterr().err
    assert cli_main(["evolve", "--schedule", "adult", "--generations", "2", "--seeds", "1", "--quiet",
                     "--out", str(tmp_path / "e.json")]) == 2                      # a file, not a folder
    assert "devoevo: error:" in capsys.readouterr().err
    # replaying a plug-in env's run imports its code: only when asked
    plugin = tmp_path / "my_envs.py"
    plugin.write_text(f"open({str(tmp_path / 'ran')!r}, 'w').close()\n")
    config = json.loads((twin / records.CONFIG).read_text())
    config["run"]["env_id"] = f"{plugin}:DevoEvo/StarfishGait-v0"
    (twin / records.CONFIG).write_text(json.dumps(config))
    assert cli_main(["replay", str(twin), "--video", str(tmp_path / "r.png")]) == 2
    assert "--allow-plugins" in capsys.readouterr().err and not (tmp_path / "ran").exists()
    assert cli_main(["replay", str(twin), "--video", str(tmp_path / "r.png"), "--allow-plugins"]) == 0
    assert (tmp_path / "ran").exists() and (tmp_path / "r.png").exists()


def test_atomic_write_keeps_the_old_file_on_failure_and_syncs(tmp_path, monkeypatch):
    target = tmp_path / "state.json"
    records.write_json_atomic(target, {"a": 1})
    synced = []
    real_fsync = records.os.fsync
    monkeypatch.setattr(records.os, "fsync", lambda fd: synced.append(fd) or real_fsync(fd))
    with pytest.raises(RuntimeError):
        with records.atomic_write(target) as f:
            f.write('{"a": 2, "half')
            raise RuntimeError("killed halfway")
    assert json.loads(target.read_text()) == {"a": 1} and list(tmp_path.iterdir()) == [target]
    records.write_json_atomic(target, {"a": 3})
    records.write_table_atomic(tmp_path / "t.parquet", records.empty_rows())
    assert json.loads(target.read_text()) == {"a": 3} and len(synced) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.json", "t.parquet"]


def test_progress_rate_uses_what_the_optimizer_says_a_generation_costs(tmp_path, monkeypatch):
    from agents import executors

    run = tmp_path / "seed_0001"
    run.mkdir()
    config = fast_config(generations=10)
    records.write_json_atomic(run / records.CONFIG, {"run": config.to_dict()})
    records.write_json_atomic(run / records.CHECKPOINT, {"generation": 2})

    def progress(generation, written_at):
        records.write_json_atomic(run / records.PROGRESS, {"generation": generation, "generations": 10,
                                                           "best_so_far": 1.5, "evaluations": 0,
                                                           "evaluations_per_generation": 7})
        os.utime(run / records.PROGRESS, (written_at, written_at))
    progress(4, written_at=50.0)          # killed at generation 4, past its checkpoint at 2
    clock = iter([100.0, 103.0, 104.0])
    monkeypatch.setattr(executors.time, "perf_counter", lambda: next(clock))
    monkeypatch.setattr(executors.time, "time", lambda: 1000.0)
    bar = executors._Progress([(config, run)], quiet=False)
    assert bar.bar.n == 2                 # it resumes from its checkpoint: 3 and 4 are done over
    progress(3, written_at=1003.0)
    bar.update(0)
    assert bar.bar.n == 3 and bar.bar.postfix.endswith("best so far 1.5, 2 evals/s")  # never backwards
    progress(6, written_at=1004.0)        # 4 generations of 7 evaluations in 4 s
    bar.update(0)
    assert bar.bar.n == 6 and bar.bar.postfix.endswith("best so far 1.5, 7 evals/s")
    # a run folder is read again only when one of its files has changed (parsing a checkpoint costs about
    # a millisecond, and the bar polls every run twice a second)
    reads = []
    monkeypatch.setattr(executors, "run_state", lambda d: reads.append(d) or run_state(d))
    monkeypatch.setattr(executors.time, "perf_counter", lambda: 105.0)
    bar.update(0)
    assert reads == [] and bar.bar.n == 6
    progress(8, written_at=1005.0)
    bar.update(0)
    assert reads == [run] and bar.bar.n == 8
    records.write_json_atomic(run / records.CHECKPOINT, {"generation": 9, "stopped": ["target"]})
    bar.update(0)
    assert len(reads) == 2 and bar.bar.n == 10          # stopped by its optimiser: all its generations
    bar.bar.close()


# --- evo-devo, a schedule that develops within episodes ----------------------------------

def test_evo_devo_runs_adult_with_growth_and_reevaluates_on_the_adult(tmp_path):
    from agents.experiment import condition_tasks
    from devoevo_gym.development import EvoDevo

    (config, _), = condition_tasks(tmp_path / "ed", "evo-devo:0.5", 400, [1], episode_time=12)
    # stored as before evo-devo was a schedule: adult, the env's growth, 50 generations re-evaluated
    assert config.schedule == "adult" and config.adult_reevaluation == 50
    assert config.env_kwargs == {"episode_time": 12.0, "growth_start_size": 0.5}
    assert condition_tasks(tmp_path / "ed", EvoDevo(0.5), 20, [1])[0][0].adult_reevaluation == 20
    # from Python, RunConfig takes the schedule itself; a stored config reads back the same
    direct = RunConfig(seed=1, generations=400, schedule="evo-devo:0.5", env_kwargs={"episode_time": 12.0},
                       condition="ed")
    assert direct.to_dict() == config.to_dict() == RunConfig.from_dict(config.to_dict()).to_dict()

    run = run_evolution(fast_config(generations=2, schedule="evo-devo:0.5"), tmp_path / "r")
    stored = json.loads((run / records.CONFIG).read_text())["run"]
    assert stored["schedule"] == "adult" and stored["env_kwargs"]["growth_start_size"] == 0.5
    grown, adult = records.load_records(run), pd.read_parquet(run / records.ADULT_REEVALUATION)
    assert sorted(set(adult.generation)) == [1, 2] and len(adult) == len(grown)
    assert (adult["size"] == 1.0).all() and np.isfinite(adult.fitness).all()


def test_the_full_scale_experiment_file_reads_as_the_paper(tmp_path):
    from agents.experiment import experiment_tasks, load_experiment

    tasks, dirs, _ = experiment_tasks(load_experiment(Path(__file__).parents[1] / "examples" / "paper_full.toml"),
                                      tmp_path)
    assert len(tasks) == 200 and [d.name for d in dirs] == ["adult", "muscle0.5"]
    configs = [c for c, _ in tasks]
    assert {c.generations for c in configs} == {4000} and {c.solver for c in configs} == {"converged"}
    assert {c.optimizer_kwargs["mu"] for c in configs} == {5} and {c.optimizer_kwargs["lam"] for c in configs} == {15}
    assert sorted({c.seed for c in configs}) == list(range(1, 101))


def test_the_science_study_file_is_issue_14s_design(tmp_path):
    """examples/science.toml: 7 conditions on 20 paired seeds, the paper's solver side by side,
    taken seed by seed so a study stopped part-way holds complete pairs."""
    from agents.experiment import experiment_tasks, load_experiment

    tasks, dirs, _ = experiment_tasks(load_experiment(Path(__file__).parents[1] / "examples" / "science.toml"),
                                      tmp_path)
    assert [d.name for d in dirs] == ["adult", "muscle0.5", "mass0.125", "stiffness4", "paper-adult",
                                      "paper-muscle0.5", "paper-mass0.125"]
    assert len(tasks) == 140 and {c.generations for c, _ in tasks} == {1000}
    solvers = {d.parent.name: c.solver for c, d in tasks}
    assert solvers["muscle0.5"] == "converged" and solvers["paper-muscle0.5"] == "paper"
    schedules = {d.parent.name: c.schedule for c, d in tasks}
    assert schedules["paper-muscle0.5"] == schedules["muscle0.5"] == "muscle:0.5@500"
    assert [c.seed for c, _ in tasks[:7]] == [1] * 7 and [c.seed for c, _ in tasks[7:14]] == [2] * 7
    # cohorts of 3 seeds of one condition, still seed by seed
    groups = cohorts(tasks)
    assert [len(g) for g in groups[:7]] == [3] * 7 and [c.seed for c, _ in groups[0]] == [1, 2, 3]


def test_the_figure_3_file_runs_the_same_runs_as_the_study(tmp_path):
    """examples/science_figure3.toml is the study's Figure 3B/C conditions alone: the same run
    configurations in the same folders, so either file resumes the other's runs."""
    from agents.experiment import experiment_tasks, load_experiment

    examples = Path(__file__).parents[1] / "examples"
    study, _, _ = experiment_tasks(load_experiment(examples / "science.toml"), tmp_path)
    figure3, dirs, _ = experiment_tasks(load_experiment(examples / "science_figure3.toml"), tmp_path)
    assert [d.name for d in dirs] == ["adult", "muscle0.5"]
    same = {str(d): c for c, d in study if d.parent.name in ("adult", "muscle0.5")}
    assert len(figure3) == len(same) == 40
    assert all(same[str(d)] == c for c, d in figure3)


def test_the_headline_file_extends_the_figure_3_runs_to_40_seeds(tmp_path):
    """examples/science_headline.toml (issue 28): seeds 21-40 of the Figure 3B/C conditions, in the
    same folders and with the same configuration as seeds 1-20 apart from the seed."""
    import dataclasses

    from agents.experiment import experiment_tasks, load_experiment

    examples = Path(__file__).parents[1] / "examples"
    figure3, _, _ = experiment_tasks(load_experiment(examples / "science_figure3.toml"), tmp_path)
    headline, dirs, _ = experiment_tasks(load_experiment(examples / "science_headline.toml"), tmp_path)
    assert [d.name for d in dirs] == ["adult", "muscle0.5"]
    assert sorted({c.seed for c, _ in headline}) == list(range(21, 41)) and len(headline) == 40
    first = {d.parent.name: c for c, d in figure3}
    for config, run_dir in headline:
        assert run_dir.parent.name in first and run_dir.name == f"seed_{config.seed:04d}"
        assert config.condition == run_dir.parent.name                      # what the folders recorded
        assert dataclasses.replace(config, seed=1) == dataclasses.replace(first[run_dir.parent.name], seed=1)


def test_experiment_files_pass_optimizer_arguments(tmp_path):
    """``optimizer_kwargs`` in a file and in a condition's table (which wins); unknown ones get a
    clear error.  examples/voxelyze_evo.toml: AFPO without re-evaluating deterministic survivors."""
    from agents.experiment import experiment_tasks, load_experiment

    spec = {"out": str(tmp_path), "generations": 3, "seeds": "1-2", "optimizer": "afpo", "population": "30",
            "env": "DevoEvo/VoxelGait-v0", "optimizer_kwargs": {"reevaluate": False},
            "conditions": {"evo": "adult",
                           "devo-evo": {"schedule": "linear-mass:0.25@2", "optimizer_kwargs": {"reevaluate": True}}}}
    tasks, _, _ = experiment_tasks(spec)
    per_generation = {c.condition: c.make_optimizer(72).evaluations_per_generation for c, _ in tasks}
    assert per_generation == {"evo": 31, "devo-evo": 61}
    # "development": AFPO re-evaluates while each condition's body develops (none for the adult)
    spec_dev = {**spec, "optimizer_kwargs": {"reevaluate": "development"},
                "conditions": {"evo": "adult", "devo-evo": "linear-mass:0.25@2", "evo-devo": "evo-devo:0.5"}}
    resolved = {c.condition: c.optimizer_kwargs["reevaluate"] for c, _ in experiment_tasks(spec_dev)[0]}
    assert resolved == {"evo": 0, "devo-evo": 2, "evo-devo": 0}
    # a condition's own encoding (Kriegman's evo-devo genotype beside evo in one file)
    spec_enc = {**spec, "encoding": "evo", "conditions": {"evo": "adult",
                                                          "evo-devo": {"schedule": "adult", "encoding": "evo-devo"}}}
    encodings = {c.condition: c.env_kwargs["encoding"] for c, _ in experiment_tasks(spec_enc)[0]}
    assert encodings == {"evo": "evo", "evo-devo": "evo-devo"}
    # a condition's own population (the paper's devo-evo at 15 survivors beside evo-devo at 30)
    spec_pop = {**spec, "conditions": {"evo-devo": "adult", "devo-evo-15": {"schedule": "adult", "population": "15"}}}
    sizes = {c.condition: c.make_optimizer(72).evaluations_per_generation for c, _ in experiment_tasks(spec_pop)[0]}
    assert sizes == {"evo-devo": 31, "devo-evo-15": 16}
    for bad, message in (({"optimizer_kwargs": 3}, "is a table"), ({"optimizer_kwargs": {"bogus": 1}}, "bogus"),
                         ({"optimizer_kwargs": {"mu": "development"}, "optimizer": "mu-lambda",
                           "population": None}, "development length only"),
                         ({"conditions": {"a": {"schedule": "adult", "seed": 1}}}, "optionally 'solver'")):
        with pytest.raises(ValueError, match=message):
            experiment_tasks({**spec, **bad})
    voxelyze, dirs, _ = experiment_tasks(load_experiment(Path(__file__).parents[1] / "examples" /
                                                         "voxelyze_evo.toml"), tmp_path)
    assert [d.name for d in dirs] == ["adult", "mass0.25", "mass0.1"] and len(voxelyze) == 24
    for config, _ in voxelyze:
        assert config.make_optimizer(72).evaluations_per_generation == 31
        assert config.env_kwargs == {"encoding": "evo", "model": "voxelyze"}


def test_records_take_their_info_columns_from_the_declared_keys(monkeypatch):
    """The runner records the info keys that agents.records.INFO_COLUMNS names, which every robot
    declares among its gait_info_keys; a plug-in env whose info lacks one is told which."""
    from agents import records
    from agents.runner import Evaluator, RunConfig
    from devoevo_gym.registry import ENVS, robot_of

    names = [name for name, _ in records.INFO_COLUMNS]
    assert records.SCHEMA.names[6:6 + len(names)] == names
    for env_id in ENVS:
        assert set(names) <= set(robot_of(env_id).gait_info_keys)

    class Lacking:
        morphology = None

        def set_generation(self, g):
            pass

        def reset(self, seed=None):
            pass

        def step(self, genotypes):
            n = len(genotypes)
            return None, np.zeros(n), None, None, {"rolled": np.zeros(n, bool), "diverged": np.zeros(n, bool)}

    evaluator = Evaluator(RunConfig(seed=1, generations=1))
    monkeypatch.setattr(evaluator, "_env", lambda n: Lacking())
    with pytest.raises(ValueError, match=r"lacks \['revolutions'\]"):
        evaluator.evaluate(np.zeros((2, 24)), 1, 0)


def test_a_condition_refuses_options_its_robot_does_not_take(tmp_path):
    """--episode-time is the starfish's (the voxel robot's episode is Kriegman's fixed 10.5 s),
    --encoding and --model the voxel robot's: each elsewhere is a one-line error, not a TypeError
    deep in gym.make_vec.  A plug-in env's options are not known, so they pass through."""
    from agents.experiment import condition_tasks

    with pytest.raises(ValueError, match="VoxelGait-v0 takes no episode_time"):
        condition_tasks(tmp_path, "adult", 1, [1], env_id="DevoEvo/VoxelGait-v0", episode_time=5.0)
    with pytest.raises(ValueError, match="StarfishGait-v0 takes no model"):
        condition_tasks(tmp_path, "adult", 1, [1], model="voxelyze")
    (config, _), = condition_tasks(tmp_path, "adult", 1, [1], env_id="DevoEvo/VoxelGait-v0", model="voxelyze",
                                   encoding="evo-devo", optimizer="afpo")
    assert config.env_kwargs == {"encoding": "evo-devo", "model": "voxelyze"}


def test_evaluation_pace_reads_each_process_from_its_start(tmp_path):
    """A run's pace: seconds of evaluation a generation over its last checkpoint intervals, each
    process's clock from its own start (told apart by the wall clock), within-process intervals
    first; a line cut by a kill is skipped."""
    from agents.experiment import evaluation_pace

    assert evaluation_pace(tmp_path) is None
    lines = [{"generation": 10, "wall_s": 100.0, "evaluation_s": 50.0, "time": 1000.0},
             {"generation": 20, "wall_s": 200.0, "evaluation_s": 100.0, "time": 1100.0},     # 5 s a generation
             {"generation": 25, "wall_s": 30.0, "evaluation_s": 20.0, "time": 5000.0},      # a new process
             {"generation": 30, "wall_s": 60.0, "evaluation_s": 44.0, "time": 5030.0}]      # 4.8
    text = "\n".join(json.dumps(x) for x in lines) + '\n{"generation": 40, "wall'
    (tmp_path / "_log.jsonl").write_text(text)
    assert evaluation_pace(tmp_path) == pytest.approx(4.9)
    (tmp_path / "_log.jsonl").write_text(json.dumps(lines[0]) + "\n")      # one interval, a process's first
    assert evaluation_pace(tmp_path) == pytest.approx(5.0)
