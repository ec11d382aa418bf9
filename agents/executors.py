"""Running many runs (seeds x conditions): in-process, a local process pool, or Ray.

Every run is deterministic given its config, so the executor and the number
of workers change how long an experiment takes, never its records.  Progress
is read from the run folders (``_progress.json``), the same way for every
executor, including Ray workers on other machines sharing the folder.

Faults on a Ray cluster (``tests/test_ray_faults.py`` measures each on two nodes on localhost):

- a node dies (preempted, killed) in the middle of a cohort: Ray runs the lost
  task again on a node that is alive (up to :data:`RAY_TASK_RETRIES` times);
  the task resumes each of its runs from its last checkpoint and the
  experiment completes, with the records of an uninterrupted run.  When the
  retries run out, the command ends with a one-line error naming the runs;
  the same command resumes them.
- the driver (the ``devoevo`` process) dies, ``kill -9`` included: Ray stops
  its tasks (within a second, measured); the same command resumes every run
  from its checkpoint.
- a node hangs instead (frozen, cut off): Ray gives its tasks up when the
  driver's connection to them times out (over 3 minutes at Ray 2.61's
  defaults) and runs them again, while the lost task may still be running.
  The run folder's lock (``flock`` on ``_lock``) keeps the retried task out:
  it waits up to :data:`LOCK_WAIT_S` for the lock, then reports the run as
  being run by another process, and the same command, run again once the
  lost task has ended, resumes it.  This holds on a shared file system whose
  locks every node sees (NFS without ``nolock``/``local_lock``, CephFS,
  Lustre mounted with ``flock``); where ``flock`` is local to each node,
  nothing stops two writers.  NFSv4 also drops the locks of a client silent
  for longer than its lease (90 s by default): a node that hangs longer and
  then wakes writes on without its lock.
"""

from __future__ import annotations

import fcntl
import os
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path

from agents import records
from agents.records import RunFolderError
from agents.runner import Evaluator, RunConfig, cohort_key, run_cohort, run_evolution, run_state
from devoevo_gym.physics import set_threads

POLL_S = 0.5
# Runs that differ only in their seed are evaluated together, in cohorts of about this many lanes
# a World (devoevo_gym.benchmarks.engine: a batch of 64 costs ~0.7x a batch of 20 per evaluation; 256 no
# better than 64, its arrays leave L2).  Records do not depend on it.
COHORT_LANES = 64
# Ray runs a task again when its worker or node dies (not when the run fails: that is an error
# returned, not raised).  Each attempt resumes from the runs' checkpoints, so retries cost at
# most ``checkpoint_every`` generations each; a task that crashes its worker every time (out of
# memory, say) fails after this many.
RAY_TASK_RETRIES = 10
# A task waits this long for a run folder's lock: the process of a killed driver or a lost task
# may hold it until Ray (or its parent watch) stops it.
LOCK_WAIT_S = 60.0


def _init_pool_worker(parent_pid: int) -> None:
    """Pool-worker initializer.  Ctrl-C is the parent's to handle: a worker that took
    the terminal's SIGINT itself would end its cohort with an error and start the
    next one, while the parent waited for them all.  When the parent is killed
    (SIGTERM/SIGKILL do not reach the workers), stop instead of running on
    unattended; the run resumes from its last checkpoint."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Kill a pool's workers now and drop its queued cohorts (``shutdown`` alone lets
    the running ones finish).  Safe at any moment: a run killed anywhere resumes from
    its last checkpoint (``tests/test_agents.py``, kill -9)."""
    workers = list((getattr(pool, "_processes", None) or {}).values())   # no public way before 3.14
    for process in workers:
        process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)
    for process in workers:
        process.join()


def _wait_for_locks(run_dirs, timeout: float) -> None:
    """Wait up to ``timeout`` s in all for the run folders' locks to be free (a dying process of
    an earlier attempt may hold one).  Only waits: :func:`run_cohort` takes the locks, and
    reports a run whose lock is still held as being run by another process."""
    deadline = time.monotonic() + timeout
    for run_dir in run_dirs:
        path = Path(run_dir) / records.LOCK
        if not path.exists():
            continue
        with open(path, "a+") as handle:        # closing it releases the lock
            while True:
                try:
                    fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except OSError:
                    if time.monotonic() >= deadline:
                        return
                    time.sleep(0.25)


def _run_task(config_dicts: list, run_dirs: list, threads: int = 1, lock_wait: float = 0.0) -> list:
    """Run one cohort in this process; returns each run's error or None."""
    set_threads(threads)
    if lock_wait > 0:
        _wait_for_locks(run_dirs, lock_wait)
    return run_cohort([(RunConfig.from_dict(c), d) for c, d in zip(config_dicts, run_dirs)])


def _one_line(exc: BaseException) -> str:
    """An error as one line: its first line, and the kind of error when the message does not say."""
    text = next((line.strip() for line in str(exc).splitlines() if line.strip()), "")
    if isinstance(exc, RunFolderError):
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def cohorts(tasks, lanes: int = COHORT_LANES, workers: int = 1) -> list[list]:
    """Group the runs that differ only in their seed into cohorts of about ``lanes`` lanes
    (at least one run each), ordered by their first run's place in ``tasks``.  While there are
    fewer cohorts than ``workers``, the largest is cut in two: a cohort is one worker's task, and
    two runs side by side on two workers finish sooner than in one World on one (records do not
    depend on it)."""
    groups = {}
    for index, (config, run_dir) in enumerate(tasks):
        groups.setdefault(cohort_key(config), []).append((index, config, run_dir))
    out = []
    for group in groups.values():
        evaluator = Evaluator(group[0][1])
        try:
            per_run = group[0][1].make_optimizer(evaluator.dim).evaluations_per_generation
        finally:
            evaluator.close()
        size = max(1, int(lanes) // max(int(per_run), 1))
        out += [group[i:i + size] for i in range(0, len(group), size)]
    while out and len(out) < int(workers) and max(len(cohort) for cohort in out) > 1:
        largest = max(out, key=len)
        out.remove(largest)
        half = (len(largest) + 1) // 2
        out += [largest[:half], largest[half:]]
    out.sort(key=lambda cohort: cohort[0][0])
    return [[(config, run_dir) for _, config, run_dir in cohort] for cohort in out]


def _stat_key(path: Path):
    """What tells a file's versions apart without reading it (None: no file). A checkpoint or
    progress file is replaced whole (a new inode), so a rewrite within the clock's resolution shows too."""
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    return st.st_mtime_ns, st.st_size, st.st_ino


class _Progress:
    """A tqdm bar over all generations of all runs, fed by the run folders.

    The rate in evaluations/s counts each run's generations since the bar
    started at what its optimiser says a generation costs (in ``_progress.json``).
    A run counts from its checkpoint until it writes progress again: generations
    past the checkpoint that a killed run had reached are done over, and counting
    them would make the bar run backwards (a negative rate) on resume.
    """

    def __init__(self, tasks, quiet: bool):
        self.tasks = tasks
        self.start = time.perf_counter()
        self.started_at = time.time()  # wall clock, to compare with file times
        self.bar = None
        self._read = {}                # run folder -> (its files' stat, _state's answer)
        self.initial_generations = [self._state(c, d)[0] for c, d in tasks]
        self.initial = sum(self.initial_generations)
        if not quiet:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=sum(c.generations for c, _ in tasks), initial=self.initial, unit="gen",
                            dynamic_ncols=True, desc="evolve", smoothing=0.1)

    def _state(self, config, run_dir):
        """(generations done, best fitness so far or None, evaluations per generation or None) of a run.

        Read again only when one of its files has changed: parsing a run's checkpoint costs about a
        millisecond, and the bar polls every run twice a second, on the workers' cores."""
        files = [Path(run_dir) / name for name in (records.CONFIG, records.CHECKPOINT, records.PROGRESS)]
        stats = tuple(_stat_key(f) for f in files)
        if self._read.get(run_dir, (None,))[0] == stats:
            return self._read[run_dir][1]
        try:
            state = run_state(run_dir)
        except Exception:  # noqa: BLE001  (a folder being written: counted next time)
            return 0, None, None
        fresh = stats[2] is not None and stats[2][0] >= self.started_at * 1e9
        reached = state["generation"] if fresh else state["checkpointed"]
        # a run its optimiser stopped early counts as all its generations
        done = config.generations if state["stopped"] else min(reached, config.generations)
        answer = done, state["best_so_far"], state["evaluations_per_generation"]
        self._read[run_dir] = (stats, answer)
        return answer

    def update(self, runs_done: int):
        if self.bar is None:
            return
        done, best, evaluations = 0, [], 0
        for (config, run_dir), initial in zip(self.tasks, self.initial_generations):
            generations, fitness, per_generation = self._state(config, run_dir)
            done += generations
            if fitness is not None:
                best.append(fitness)
            evaluations += max(generations - initial, 0) * (per_generation or 0)
        elapsed = time.perf_counter() - self.start
        rate = evaluations / elapsed if elapsed > 0 else 0.0
        self.bar.n = done
        self.bar.set_postfix_str(f"runs {runs_done}/{len(self.tasks)}, best so far {max(best) if best else float('nan'):.1f}, "
                                 f"{rate:.0f} evals/s")
        self.bar.refresh()

    def close(self, runs_done):
        self.update(runs_done)
        if self.bar is not None:
            self.bar.close()


def run_many(tasks, executor: str = "local", workers: int = 1, address: str | None = None,
             quiet: bool = False, threads: int = 1, cohort_lanes: int = COHORT_LANES) -> list[Path]:
    """Run every (RunConfig, run_dir) task; resumes those already started.

    Runs that differ only in their seed go in cohorts of about ``cohort_lanes``
    lanes, at least ``workers`` cohorts where there are as many runs (:func:`cohorts`),
    each cohort one task of the executor.

    :param threads: threads each cohort simulates its batch in (records do not depend on it).
    :param executor: ``"local"`` (process pool; in-process for 1 worker) or ``"ray"``.
    :param workers: parallel runs (local), or CPUs of a new local Ray cluster.
    :param address: Ray cluster address (``ray.init(address=...)``); None
        starts a local cluster bound to this machine.
    """
    tasks = [(c, str(d)) for c, d in tasks]
    if int(workers) < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if executor not in ("local", "ray"):
        raise ValueError(f"unknown executor {executor!r}; use 'local' or 'ray'")
    set_threads(threads)
    pending, failures = [], []
    for config, run_dir in tasks:
        if run_state(run_dir)["done"]:
            try:
                run_evolution(config, run_dir)      # checks config and records; nothing left to run
            except RunFolderError as exc:
                failures.append((run_dir, exc))
        else:
            pending.append((config, run_dir))
    progress = _Progress(tasks, quiet)
    done = len(tasks) - len(pending) - len(failures)
    groups = cohorts(pending, cohort_lanes, workers) if pending else []

    def finished_cohort(run_dirs, errors):
        """Count a cohort's runs; a failed run does not stop the others (all are reported at the end)."""
        nonlocal done
        for run_dir, error in zip(run_dirs, errors):
            if error is None:
                done += 1
            else:
                failures.append((run_dir, error))

    try:
        if executor == "local" and workers == 1:
            for cohort in groups:
                last = [0.0]

                def tick(*_):
                    if time.perf_counter() - last[0] > POLL_S:
                        last[0] = time.perf_counter()
                        progress.update(done)
                finished_cohort([d for _, d in cohort], run_cohort(cohort, on_generation=tick))
        elif executor == "local":
            with ProcessPoolExecutor(max_workers=int(workers), mp_context=get_context("spawn"),
                                     initializer=_init_pool_worker, initargs=(os.getpid(),)) as pool:
                futures = {pool.submit(_run_task, [c.to_dict() for c, _ in cohort], [d for _, d in cohort], threads):
                           [d for _, d in cohort] for cohort in groups}
                waiting = set(futures)
                try:
                    while waiting:
                        finished, waiting = wait(waiting, timeout=POLL_S, return_when=FIRST_COMPLETED)
                        for f in finished:
                            if f.exception() is not None:
                                finished_cohort(futures[f], [f.exception()] * len(futures[f]))
                            else:
                                finished_cohort(futures[f], f.result())
                        progress.update(done)
                except BaseException:
                    _stop_workers(pool)     # Ctrl-C: leaving the block would wait for every cohort
                    raise
        else:
            _run_ray(groups, workers, address, finished_cohort, lambda: progress.update(done), threads)
    finally:
        progress.close(done)
    if failures:
        lines = "; ".join(f"{d}: {_one_line(e)}" for d, e in failures)
        raise RunFolderError(f"{len(failures)} of {len(tasks)} runs failed: {lines} "
                             f"(the others are done; run the same command again to resume these)")
    return [Path(d) for _, d in tasks]


def _run_ray(groups, workers, address, on_finished, on_poll, threads=1):
    """Run the cohorts on Ray; ``on_finished(run_dirs, errors)`` as each ends."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("the Ray executor needs ray: pip install 'devoevo-gym[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            # a private local cluster: dashboard off, services on localhost only
            ray.init(num_cpus=int(workers), include_dashboard=False, log_to_driver=False,
                     _node_ip_address="127.0.0.1")
    try:
        # a lost task (its worker or node died) runs again and resumes from the runs' checkpoints
        remote = ray.remote(num_cpus=threads, max_retries=RAY_TASK_RETRIES, retry_exceptions=False)(_run_task)
        refs = {remote.remote([c.to_dict() for c, _ in cohort], [d for _, d in cohort], threads, LOCK_WAIT_S):
                [d for _, d in cohort] for cohort in groups}
        waiting = list(refs)
        while waiting:
            ready, waiting = ray.wait(waiting, num_returns=len(waiting), timeout=POLL_S)
            for r in ready:
                try:
                    errors = ray.get(r)
                except Exception as exc:  # noqa: BLE001  (RayTaskError wraps the run's own error)
                    errors = [getattr(exc, "cause", None) or exc] * len(refs[r])
                on_finished(refs[r], errors)
            on_poll()
    finally:
        if started_here:
            ray.shutdown()
