"""Faults on a real two-node Ray cluster on localhost: what the README's cluster section promises.

``ray start --head`` and a second ``ray start --address`` (its own resources and ports, standing in
for a worker node), each with ``--block`` in a session of its own, so that its processes are the
ones in that session: the tests kill those (and only those) by process id.

- A worker node dies in the middle of a cohort (every process of the node, ``SIGKILL``, once the
  run it holds has a checkpoint): Ray runs the lost task again on the head, it resumes the run
  from its checkpoint, and the command completes.
- A task Ray has given up for lost still runs (frozen with ``SIGSTOP`` while the rest of its node is
  killed, then let go): the retried task waits for the run folder's lock instead of writing
  beside it, and the command completes.
- The driver (the ``devoevo`` process) is killed with ``kill -9``: the same command, run again at
  once, resumes every run from its checkpoint.

Every time, the records equal an uninterrupted local run's, with no generation missing or twice.
The driver and both nodes import this checkout (``PYTHONPATH``), not whatever is installed.
"""

import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import pytest

pytest.importorskip("ray", reason="the Ray fault tests need ray (pip install 'devoevo-gym[ray]')")

from _ray_nodes import Node, free_port  # noqa: E402
from agents import records  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
GENERATIONS = 6
SEEDS = 4
# --cohort-lanes 1: one run a task, so that both nodes (1 CPU each) hold cohorts at once
COMMON = ["evolve", "--schedule", f"muscle:0.5@{GENERATIONS}", "--generations", str(GENERATIONS),
          "--seeds", f"1-{SEEDS}", "--population", "2+3", "--episode-time", "12", "--checkpoint-every", "1",
          "--quiet"]
ON_CLUSTER = ["--cohort-lanes", "1", "--executor", "ray"]


@pytest.fixture(scope="module")
def env():
    # Ray's token authentication: the cluster and its driver share a fresh token.  The head
    # checks its nodes every 0.5 s and declares one dead after 3 missed checks (default ~15 s);
    # the driver pings the workers of its tasks each second (a hung node's tasks are given up
    # when a ping goes unanswered: ~80 s so, over 3 minutes at Ray's defaults).
    return dict(os.environ, RAY_USAGE_STATS_ENABLED="0", MPLBACKEND="Agg", RAY_AUTH_MODE="token",
                RAY_AUTH_TOKEN=secrets.token_hex(32),
                PYTHONPATH=os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]),
                RAY_health_check_initial_delay_ms="0", RAY_health_check_period_ms="500",
                RAY_health_check_timeout_ms="500", RAY_health_check_failure_threshold="3",
                RAY_grpc_client_keepalive_time_ms="1000", RAY_grpc_client_keepalive_timeout_ms="1000",
                RAY_grpc_keepalive_time_ms="1000", RAY_grpc_keepalive_timeout_ms="1000")


@pytest.fixture(scope="module")
def head(env):
    """The head node (1 CPU), its address in ``.address``.  Shared by the tests of this module."""
    ray_dir = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))    # short: Ray's socket paths have a length limit
    port = free_port()
    node = None
    try:
        node = Node(["--head", "--port", str(port), "--num-cpus", "1", "--include-dashboard", "false",
                     "--ray-client-server-port", str(free_port()), "--temp-dir", str(ray_dir)],
                    env, ray_dir / "head.out")
        node.address = f"127.0.0.1:{port}"
        yield node
    finally:
        if node is not None:
            node.kill()
        shutil.rmtree(ray_dir, ignore_errors=True)


@pytest.fixture
def worker(head, env, tmp_path):
    """A second node (1 CPU) joined to the head; killed at the end whatever happened."""
    node = Node(["--address", head.address, "--num-cpus", "1"], env, tmp_path / "worker.out")
    try:
        yield node
    finally:
        node.kill()


@pytest.fixture(scope="module")
def local_records(env, tmp_path_factory):
    """The uninterrupted local run the cluster's records must equal (cohorts of every seed)."""
    out = tmp_path_factory.mktemp("local") / "c"
    done = subprocess.run([sys.executable, "-m", "agents.cli", *COMMON, "--out", str(out)], env=env,
                          capture_output=True, text=True, timeout=600, cwd=out.parent)
    assert done.returncode == 0, done.stderr
    return records.load_records(out).drop(columns="condition")


def _devoevo(env, out: Path, address: str):
    return subprocess.Popen([sys.executable, "-m", "agents.cli", *COMMON, *ON_CLUSTER, "--address", address,
                             "--out", str(out)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=out.parent)


def _checkpointed(run_dir: Path) -> int:
    try:
        return json.loads((run_dir / records.CHECKPOINT).read_text())["generation"]
    except (OSError, ValueError, KeyError):
        return 0


def _wait_for(condition, driver, timeout=180.0, what="the cluster"):
    deadline = time.monotonic() + timeout
    while True:
        found = condition()
        if found:
            return found
        if driver.poll() is not None:
            out, err = driver.communicate()
            pytest.fail(f"the experiment ended (exit {driver.returncode}) before {what}: {err[-3000:]}")
        if time.monotonic() > deadline:
            driver.kill()
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.1)


def _finish(driver, timeout=300):
    try:
        out, err = driver.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        driver.kill()
        out, err = driver.communicate()
        pytest.fail(f"the experiment did not end in {timeout} s: {err[-3000:]}")
    return driver.returncode, err


def _log(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / records.LOG).read_text().splitlines()]


def _starts(run_dir: Path) -> list[int]:
    """The first generation each attempt at a run logged (an attempt counts its evaluations from 0)."""
    log = _log(run_dir)
    return [log[0]["generation"]] + [b["generation"] for a, b in zip(log, log[1:])
                                     if b["evaluations"] <= a["evaluations"]]


def _check_records(out: Path, local_records):
    frame = records.load_records(out).drop(columns="condition")
    # every generation of every run, once
    assert not frame.duplicated(["seed", "generation", "index"]).any()
    assert sorted(set(zip(frame.seed, frame.generation))) == [(s, g) for s in range(1, SEEDS + 1)
                                                                for g in range(1, GENERATIONS + 1)]
    pd.testing.assert_frame_equal(frame, local_records)


def _a_run_on(worker, out: Path, driver):
    """(run folder, pid) of a run the worker node holds that has a checkpoint and generations left."""
    def ready():
        for run_dir, pid in worker.holding(out).items():
            if 1 <= _checkpointed(run_dir) < GENERATIONS - 1:
                return run_dir, pid
    return _wait_for(ready, driver, what="a run on the worker node had a checkpoint")


@pytest.mark.slow
def test_a_worker_node_killed_mid_cohort_its_task_is_retried_and_resumes(head, worker, env, tmp_path,
                                                                          local_records):
    out = tmp_path / "cluster" / "c"
    out.parent.mkdir()
    driver = _devoevo(env, out, head.address)
    run_dir, _ = _a_run_on(worker, out, driver)
    at_kill = _checkpointed(run_dir)
    worker.kill()
    code, err = _finish(driver)
    assert code == 0, err
    _check_records(out, local_records)
    # the lost run went on from its checkpoint (not from generation 1) on the head
    starts = _starts(run_dir)
    assert len(starts) == 2 and starts[1] > at_kill, starts


@pytest.mark.slow
def test_a_lost_task_still_running_does_not_write_beside_its_retry(head, worker, env, tmp_path, local_records):
    out = tmp_path / "cluster" / "c"
    out.parent.mkdir()
    driver = _devoevo(env, out, head.address)
    run_dir, stale = _a_run_on(worker, out, driver)
    # the worker node hangs (a machine cut off from the cluster): the head declares it dead and
    # Ray retries its task on the head, which waits for the run folder's lock ...
    node = worker.pids()
    for pid in node:
        os.kill(pid, signal.SIGSTOP)
    _wait_for(lambda: run_dir in head.holding(out), driver, what="the retried task waited for the lock")
    retried_at = _checkpointed(run_dir)
    # ... while the lost task comes back to life and goes on writing the run (its raylet stays
    # frozen: Ray's workers die with their raylet, so a live stale task is one whose node is cut off)
    os.kill(stale, signal.SIGCONT)
    code, err = _finish(driver)
    assert code == 0, err
    _check_records(out, local_records)
    # the stale task wrote on after its retry had started (which went on after it, from its checkpoint)
    log = _log(run_dir)
    first_attempt = next((log[:i] for i in range(1, len(log)) if log[i]["evaluations"] <= log[i - 1]["evaluations"]),
                         log)
    assert first_attempt[-1]["generation"] > retried_at, (retried_at, log)


@pytest.mark.slow
def test_the_driver_killed_the_same_command_resumes_every_run(head, worker, env, tmp_path, local_records):
    out = tmp_path / "cluster" / "c"
    out.parent.mkdir()
    driver = _devoevo(env, out, head.address)
    _a_run_on(worker, out, driver)                   # both nodes at work
    driver.send_signal(signal.SIGKILL)
    driver.communicate()
    at_kill = {d: _checkpointed(d) for d in out.glob("seed_*")}
    again = _devoevo(env, out, head.address)                 # at once: the killed driver's tasks may still hold locks
    code, err = _finish(again)
    assert code == 0, err
    _check_records(out, local_records)
    # each run the driver left unfinished went on from its checkpoint (not from generation 1)
    unfinished = {d: g for d, g in at_kill.items() if 1 <= g < GENERATIONS}
    assert unfinished
    for run_dir, generation in unfinished.items():
        assert len(_starts(run_dir)) == 2 and _starts(run_dir)[-1] > generation, (run_dir, _starts(run_dir), generation)


def test_a_lost_task_is_reported_on_one_line():
    from ray.exceptions import WorkerCrashedError

    from agents.executors import _one_line

    line = _one_line(WorkerCrashedError())
    assert "\n" not in line and line.startswith("WorkerCrashedError: ")
    assert _one_line(RuntimeError("first\nsecond")) == "RuntimeError: first"
    assert _one_line(records.RunFolderError("runs/seed_0001 is being run by another process")) == \
        "runs/seed_0001 is being run by another process"
