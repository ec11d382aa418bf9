"""The evolution runner: one run = one seed of one condition, resumable at any moment.

The runner owns the generation loop: set the generation on the schedule,
ask the optimiser, evaluate the whole population in one batched vector-env
call, tell, record.  Records and checkpoints go to the run folder (see
:mod:`agents.records`); rerunning the same config on the same folder resumes
from the last checkpoint and produces records identical to an uninterrupted
run.

The optimiser may end a run early: when its ``stop()`` (pycma's convention)
returns termination conditions, the run is checkpointed there, the
conditions are stored in the checkpoint, and the run counts as done.

Seeding (paired experiments as in the paper): the optimiser of run ``r`` is
seeded with ``r``, so every condition starts from the same initial
population; the motor noise of generation ``g`` comes from
``SeedSequence([r, g])``, so it is the same in every condition and whatever
the executor, worker count or resume point.
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np

import devoevo_gym
from agents import migrations, records
from agents.base import Optimizer
from agents.plugins import load_attribute, resolve_env_id
from devoevo_gym.development import EPISODE_KWARGS, parse_schedule
from devoevo_gym.physics import DEFAULT_SOLVER, Solver
from devoevo_gym.registry import registered_kwargs, robot_of
from devoevo_gym.robots.base import FIRST_DYNAMICS
from devoevo_gym.wrappers import MorphologyScheduleVector

PROGRESS_EVERY_S = 1.0


def optimizer_registry() -> dict:
    """Built-in optimisers by name."""
    from agents.afpo import AFPO
    from agents.cma_es import CMAES
    from agents.mu_lambda import MuLambdaES

    return {"mu-lambda": MuLambdaES, "afpo": AFPO, "cma": CMAES}


def resolve_optimizer(name: str) -> type[Optimizer]:
    """A built-in name (``mu-lambda``), ``module:Class`` (importable, or in the working
    directory) or ``path/to/file.py:Class`` for your own optimiser."""
    registry = optimizer_registry()
    if name in registry:
        return registry[name]
    if ":" not in str(name):
        raise ValueError(f"unknown optimizer {name!r}; use one of {', '.join(registry)}, module:Class "
                         f"or path/to/file.py:Class")
    cls = load_attribute(name, "optimiser")
    if not (isinstance(cls, type) and issubclass(cls, Optimizer)):
        raise ValueError(f"optimiser {name!r} is not a subclass of agents.base.Optimizer "
                         f"(the ask/tell protocol), but {cls!r}")
    return cls


@dataclass
class RunConfig:
    """Everything that determines a run's records.

    :param seed: the run's seed (paired across conditions).
    :param generations: generations to run.
    :param schedule: developmental schedule, compact string form (or a
        :class:`~devoevo_gym.development.Schedule`).  One that develops within
        episodes (``evo-devo:0.5``) is stored as its three parts: the schedule
        across generations (``adult``), its env kwargs added to ``env_kwargs``
        and, unless given, its ``adult_reevaluation`` (at most ``generations``).
    :param optimizer: built-in name, ``module:Class`` or ``path/to/file.py:Class``.
    :param optimizer_kwargs: passed to the optimiser (e.g. ``{"mu": 5, "lam": 15}``).
    :param env_id: a gait environment (one step = one episode per member); ``module:ID`` or
        ``path/to/file.py:ID`` imports the module that registers it first.
    :param env_kwargs: passed to ``gym.make_vec``.
    :param checkpoint_every: generations between checkpoints (records are
        written with each checkpoint; a kill loses at most this many).
    :param condition: a name for the condition (recorded in the config, so a folder resumes only
        under the condition name that made it; reports name conditions by their folders).
    :param adult_reevaluation: after the last generation, evaluate the members
        of this many last generations again on the adult robot without
        within-episode growth (the paper's evo-devo comparison), into
        ``_adult_reevaluation.parquet``.
    :param solver: the physics solver of the ``DevoEvo/`` envs: ``"converged"``
        (default) or ``"paper"`` (the authors' literal setting), or a spec.
    """

    seed: int
    generations: int
    schedule: str = "adult"
    optimizer: str = "mu-lambda"
    optimizer_kwargs: dict = field(default_factory=lambda: {"mu": 5, "lam": 15})
    env_id: str = "DevoEvo/StarfishGait-v0"
    env_kwargs: dict = field(default_factory=dict)
    checkpoint_every: int = 50
    condition: str = ""
    adult_reevaluation: int = 0
    solver: str = DEFAULT_SOLVER

    def __post_init__(self):
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        if (isinstance(self.generations, bool) or not isinstance(self.generations, (int, np.integer))
                or self.generations < 1):
            raise ValueError(f"generations must be an integer >= 1, got {self.generations!r}")
        if (isinstance(self.checkpoint_every, bool) or not isinstance(self.checkpoint_every, (int, np.integer))
                or self.checkpoint_every < 1):
            raise ValueError(f"checkpoint_every must be an integer >= 1, got {self.checkpoint_every!r}")
        self.seed, self.generations, self.checkpoint_every = int(self.seed), int(self.generations), int(self.checkpoint_every)
        schedule = parse_schedule(self.schedule)                 # raises on bad input
        self.schedule = schedule.across_generations.spec         # canonical form
        if schedule.env_kwargs:
            self.env_kwargs = {**self.env_kwargs, **schedule.env_kwargs}
        if schedule.adult_reevaluation and not self.adult_reevaluation:
            self.adult_reevaluation = min(schedule.adult_reevaluation, self.generations)
        if (isinstance(self.adult_reevaluation, bool) or not isinstance(self.adult_reevaluation, (int, np.integer))
                or self.adult_reevaluation < 0):
            raise ValueError(f"adult_reevaluation must be an integer >= 0, got {self.adult_reevaluation!r}")
        resolve_optimizer(self.optimizer)
        self.solver = Solver.parse(self.solver).spec
        if self.solver != DEFAULT_SOLVER and not self.env_id.startswith("DevoEvo/"):
            raise ValueError(f"solver {self.solver!r} applies to the DevoEvo/ envs, not to {self.env_id!r}")

    @property
    def env_options(self) -> dict:
        """The keyword arguments of the run's env: ``env_kwargs`` and, for our envs, the solver."""
        return env_options_of(self.env_id, self.env_kwargs, self.solver)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "RunConfig":
        """The config of :meth:`to_dict`'s dict, or of the ``run`` section of a folder's config
        (read it with :func:`agents.migrations.read_config`, which upgrades older formats; a bare
        format-0 section gets the defaults of its time, :data:`~agents.migrations.FORMAT_0_RUN_DEFAULTS`)."""
        names = {f.name for f in dataclasses.fields(cls)}
        data = {**migrations.FORMAT_0_RUN_DEFAULTS, **data}
        return cls(**{k: v for k, v in data.items() if k in names})

    def make_optimizer(self, dim: int) -> Optimizer:
        cls = resolve_optimizer(self.optimizer)
        return cls(dim=dim, seed=self.seed, **self.optimizer_kwargs)


def env_options_of(env_id: str, env_kwargs: dict, solver: str) -> dict:
    """A run's env keyword arguments (:attr:`RunConfig.env_options`) from its config's fields."""
    if not str(env_id).startswith("DevoEvo/"):
        return dict(env_kwargs)
    return {**env_kwargs, "solver": solver}


def noise_seed(run_seed: int, generation: int) -> int:
    """The vector env's reset seed for a generation: a function of (run seed, generation) only."""
    return int(np.random.SeedSequence([run_seed, generation]).generate_state(1, np.uint32)[0])


class Evaluator:
    """Evaluates a population on a generation's morphology in one batched call."""

    def __init__(self, config: RunConfig):
        self.config = config
        self.schedule = parse_schedule(config.schedule)
        self._envs = {}

    def _env(self, n: int):
        if n not in self._envs:
            vec = gym.make_vec(resolve_env_id(self.config.env_id), num_envs=n, **self.config.env_options)
            if not hasattr(vec.unwrapped, "set_morphology"):
                vec.close()
                raise ValueError(f"{self.config.env_id} is not a gait env: evolution needs a vector env whose "
                                 f"step evaluates whole gaits and that takes set_morphology (see "
                                 f"devoevo_gym.envs.base.GaitVectorEnv)")
            self._envs[n] = MorphologyScheduleVector(vec, self.schedule)
        return self._envs[n]

    @property
    def dim(self) -> int:
        return int(np.prod(self._env(1).single_action_space.shape))

    def evaluate(self, genotypes: np.ndarray, generation: int, seed: int):
        env = self._env(len(genotypes))
        env.set_generation(generation)
        env.reset(seed=seed)
        _, fitness, _, _, info = env.step(genotypes.astype(np.float32))
        missing = [name for name, _ in records.INFO_COLUMNS if name not in info]
        if missing:
            raise ValueError(f"{self.config.env_id}: the gait env's info lacks {missing}, which the records "
                             f"hold for every member (a gait env's robot declares them in gait_info_keys)")
        info = {name: info[name] for name, _ in records.INFO_COLUMNS}     # the per-member arrays
        return np.asarray(fitness, dtype=np.float64), info, env.morphology

    def close(self):
        for env in self._envs.values():
            env.close()


def run_evolution(config: RunConfig, run_dir, on_generation=None) -> Path:
    """Run (or resume) one evolutionary run in ``run_dir``.

    :param on_generation: optional callback ``(generation, best fitness so far, evaluations)``.
    :raises RunFolderError: if the folder holds another config or corrupt files.
    """
    error = run_cohort([(config, run_dir)], on_generation)[0]
    if error is not None:
        raise error
    return Path(run_dir)


def cohort_key(config: RunConfig) -> str:
    """Runs with the same key differ only in their seed: they can share one batched evaluation."""
    return json.dumps({**config.to_dict(), "seed": None}, sort_keys=True)


def run_cohort(tasks, on_generation=None) -> list:
    """Run (or resume) several runs that differ only in their seed, in lockstep.

    Each generation, the populations of every run at that generation are
    evaluated in one batched call (one World of all their lanes: 3 runs of
    5 + 15 measured 1.3x faster per evaluation than one).  Lanes never
    interact and each run keeps its own motor-noise seeds, so every run's
    records are the same, bit for bit, as when it runs alone.  Each run has its
    own folder, lock, checkpoints and records.

    :param tasks: ``(RunConfig, run_dir)`` pairs with one :func:`cohort_key`.
    :param on_generation: optional callback ``(generation, best fitness so far, evaluations)``
        after each run's generation.
    :returns: for each task, None or the :class:`RunFolderError` that stopped it (the
        others run on).
    """
    tasks = [(config, Path(run_dir)) for config, run_dir in tasks]
    if not tasks:
        return []
    if len({cohort_key(config) for config, _ in tasks}) > 1:
        raise ValueError("the runs of a cohort must differ only in their seed")
    errors, runs, locks = [None] * len(tasks), [], []
    evaluator = Evaluator(tasks[0][0])
    try:
        for i, (config, run_dir) in enumerate(tasks):
            try:
                run_dir.mkdir(parents=True, exist_ok=True)
                # held until the run returns; if the process dies, the kernel releases it with the file
                locks.append(_lock(run_dir))
                runs.append(_Run(config, run_dir, evaluator.dim))
            except records.RunFolderError as exc:
                errors[i] = exc
        while True:
            active = [run for run in runs if run.active]
            if not active:
                break
            generation = min(run.generation for run in active)
            group = [run for run in active if run.generation == generation]
            genotypes = [run.optimizer.ask() for run in group]
            # each run's lanes get the noise seeds they would get alone (the vector env seeds lane j
            # of a run with its generation's noise seed + j)
            seeds = [noise_seed(run.config.seed, generation) + j for run, g in zip(group, genotypes)
                     for j in range(len(g))]
            t0 = time.perf_counter()
            fitness, info, morphology = evaluator.evaluate(np.concatenate(genotypes), generation, seeds)
            seconds = time.perf_counter() - t0
            lanes = np.cumsum([0] + [len(g) for g in genotypes])
            for k, run in enumerate(group):
                part = slice(lanes[k], lanes[k + 1])
                run.tell(genotypes[k], fitness[part], {key: np.asarray(v)[part] for key, v in info.items()},
                         morphology, seconds * len(genotypes[k]) / lanes[-1])
                if on_generation is not None:
                    on_generation(generation, run.best, run.evaluations)
        for run in runs:
            if run.config.adult_reevaluation and not (run.run_dir / records.ADULT_REEVALUATION).exists():
                _reevaluate_on_adult(run.config, run.run_dir)
    finally:
        evaluator.close()
        for lock in locks:
            lock.close()
    return errors


def _lock(run_dir: Path):
    """An exclusive lock on the run folder: two processes must never write one run."""
    handle = open(run_dir / records.LOCK, "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        raise records.RunFolderError(f"{run_dir} is being run by another process; "
                                     f"wait for it to finish or stop it first") from None
    return handle


class _Run:
    """One run in the generation loop: its optimiser, and its records, progress and checkpoints."""

    def __init__(self, config: RunConfig, run_dir: Path, dim: int):
        self.config, self.run_dir = config, run_dir
        # best: the best fitness of all the run's evaluations so far.  Not the last generation's:
        # AFPO does not evaluate its survivors again, so a champion may be many generations old.
        self.generation, self.optimizer, self.chunks, self.stopped, self.best = _prepare(config, run_dir, dim)
        self.rows, self.first = records.empty_rows(), self.generation
        self.eval_time, self.wall_start, self.last_progress = 0.0, time.perf_counter(), 0.0
        self.evaluations = 0
        progress = run_dir / records.PROGRESS
        if not self.active and progress.exists() and np.isfinite(self.best):
            # a finished run's progress file from before 0.5 gets its best so far
            document = records.read_json(progress, "progress file")
            if isinstance(document, dict) and "best_so_far" not in document:
                records.write_json_atomic(progress, {**document, "best_so_far": self.best})

    @property
    def active(self) -> bool:
        return not self.stopped and self.generation <= self.config.generations

    def tell(self, genotypes, fitness, info, morphology, eval_seconds: float):
        """Record this generation's evaluation; checkpoint when it is time; move to the next."""
        config, optimizer, generation = self.config, self.optimizer, self.generation
        self.eval_time += eval_seconds
        optimizer.tell(genotypes, fitness)
        self.evaluations += len(genotypes)
        self.best = max(self.best, records.best_of(fitness))
        self.stopped = _jsonable(optimizer.stop())
        _append_rows(self.rows, config.seed, generation, optimizer.member_ids, optimizer.parent_ids,
                     genotypes, fitness, info, morphology)
        now = time.perf_counter()
        last = generation == config.generations or bool(self.stopped)
        if now - self.last_progress > PROGRESS_EVERY_S or last:
            records.write_json_atomic(self.run_dir / records.PROGRESS, {
                "generation": generation, "generations": config.generations,
                "best_so_far": self.best if np.isfinite(self.best) else None, "evaluations": self.evaluations,
                "evaluations_per_generation": int(optimizer.evaluations_per_generation)})
            self.last_progress = now
        if generation % config.checkpoint_every == 0 or last:
            self.chunks.append(records.write_chunk(self.run_dir, self.rows, self.first, generation))
            checkpoint = {"generation": generation, "optimizer": optimizer.state_dict(), "records": self.chunks}
            if self.stopped:
                checkpoint["stopped"] = self.stopped
            records.write_json_atomic(self.run_dir / records.CHECKPOINT, checkpoint)
            wall = time.perf_counter() - self.wall_start
            records.append_log(self.run_dir, {"generation": generation, "wall_s": round(wall, 4),
                                              "evaluation_s": round(self.eval_time, 4),
                                              "evaluations": self.evaluations, "time": time.time()})
            self.rows, self.first = records.empty_rows(), generation + 1
        self.generation += 1


def _reevaluate_on_adult(config: RunConfig, run_dir: Path) -> None:
    """Evaluate the last generations' members again on the adult robot, no growth."""
    adult = dataclasses.replace(config, schedule="adult",
                                env_kwargs={k: v for k, v in config.env_kwargs.items() if k not in EPISODE_KWARGS})
    evaluator = Evaluator(adult)
    frame = records.load_records(run_dir)
    first = int(frame.generation.max()) - config.adult_reevaluation + 1     # a run may have stopped early
    rows = records.empty_rows()
    try:
        for generation, group in frame[frame.generation >= first].groupby("generation", sort=True):
            genotypes = np.stack(group.genotype.to_numpy())
            seed = int(np.random.SeedSequence([config.seed, generation, 1]).generate_state(1, np.uint32)[0])
            fitness, info, morphology = evaluator.evaluate(genotypes, int(generation), seed)
            _append_rows(rows, config.seed, int(generation), group.member.to_numpy(), group.parent.to_numpy(),
                         genotypes, fitness, info, morphology)
    finally:
        evaluator.close()
    records.write_table_atomic(run_dir / records.ADULT_REEVALUATION, rows)


def _append_rows(rows, seed, generation, member_ids, parent_ids, genotypes, fitness, info, morphology):
    n = len(genotypes)
    rows["seed"].extend([seed] * n)
    rows["generation"].extend([generation] * n)
    rows["index"].extend(range(n))
    rows["member"].extend(np.asarray(member_ids).tolist())
    rows["parent"].extend(np.asarray(parent_ids).tolist())
    rows["fitness"].extend(fitness.tolist())
    for name, kind in records.INFO_COLUMNS:
        rows[name].extend(np.asarray(info[name], dtype=kind.to_pandas_dtype()).tolist())
    for name in ("size", "stiffness", "mass", "gravity"):
        rows[name].extend([getattr(morphology, name)] * n)
    rows["genotype"].extend(np.asarray(genotypes, dtype=np.float64).tolist())


def _jsonable(conditions) -> dict:
    """An optimiser's termination conditions as JSON values."""
    if not conditions:
        return {}
    if not isinstance(conditions, Mapping):
        conditions = {"stop": conditions}
    out = {}
    for key, value in conditions.items():
        try:
            value = json.loads(json.dumps(value, default=lambda v: v.tolist() if hasattr(v, "tolist") else str(v)))
        except (TypeError, ValueError):
            value = str(value)
        out[str(key)] = value
    return out


def run_state(run_dir) -> dict:
    """What a run folder holds: generation reached, total, whether it is done (all its
    generations, or stopped early by its optimiser: ``stopped`` holds the conditions)."""
    run_dir = Path(run_dir)
    config = migrations.read_config(run_dir)[0] if (run_dir / records.CONFIG).exists() else None
    checkpoint = (records.read_json(run_dir / records.CHECKPOINT, "checkpoint")
                  if (run_dir / records.CHECKPOINT).exists() else None)
    progress = (records.read_json(run_dir / records.PROGRESS, "progress file")
                if (run_dir / records.PROGRESS).exists() else None)
    total = config["run"]["generations"] if config else None
    if config and not _is_count(total):
        raise records.RunFolderError(f"{run_dir / records.CONFIG}: run.generations is {total!r}, not a count; "
                                     f"the config is corrupt")
    done = checkpoint_generation(checkpoint, run_dir / records.CHECKPOINT) if checkpoint is not None else 0
    stopped = (checkpoint.get("stopped") if isinstance(checkpoint, dict) else None) or None
    return {"checkpointed": done, "generations": total,
            "done": bool(total and (done >= total or stopped)), "stopped": stopped,
            "generation": max(done, progress["generation"] if progress else 0),
            # None in a progress file of version 0.4 or before, which held its last generation's best
            "best_so_far": progress.get("best_so_far") if progress else None,
            "evaluations_per_generation": progress.get("evaluations_per_generation") if progress else None}


def _is_count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def checkpoint_generation(checkpoint, path) -> int:
    """The generation a checkpoint document holds, or a RunFolderError naming ``path``."""
    generation = checkpoint.get("generation") if isinstance(checkpoint, dict) else None
    if not _is_count(generation):
        raise records.RunFolderError(f"{path}: the checkpoint is corrupt (its generation is {generation!r}); "
                                     f"delete the run folder to start it over")
    return generation


def _dynamics(config: RunConfig) -> str:
    """The version of the dynamics the run's env simulates (its registered kwargs, then the run's)."""
    return robot_of(config.env_id).dynamics({**registered_kwargs(config.env_id), **config.env_kwargs})


def _config_document(config: RunConfig) -> dict:
    # the solver spelled out: a preset's settings may change between versions (as "converged" did)
    return {"format_version": migrations.FORMAT_VERSION, "run": config.to_dict(),
            "solver_settings": robot_of(config.env_id).resolve_solver(config.solver).settings,
            "dynamics": _dynamics(config),
            "devoevo_gym_version": devoevo_gym.__version__}


def check_folder(config: RunConfig, run_dir) -> bool:
    """Whether ``run_dir`` holds a run (False: none yet); raises :class:`~agents.records.RunFolderError`
    if it holds one that ``config`` may not resume (another config, solver or dynamics).  Reads only."""
    run_dir = Path(run_dir)
    if not (run_dir / records.CONFIG).exists():
        held = sorted(p.name for p in run_dir.glob("*") if p.name == records.CHECKPOINT or p.suffix == ".parquet")
        if held:
            raise records.RunFolderError(
                f"{run_dir} holds {', '.join(held[:3])}{' ...' if len(held) > 3 else ''} but no {records.CONFIG}: "
                f"what made them is not known, so it is not resumed; restore its {records.CONFIG} or delete "
                f"the folder")
        return False
    stored, migrated = migrations.read_config(run_dir)      # any older format, as today's
    older = (f" (the folder is of an older format, read as today's by {', '.join(migrated)}: "
             f"see agents.migrations)" if migrated else "")
    settings = robot_of(config.env_id).resolve_solver(config.solver).settings
    recorded = stored.get("solver_settings")
    if stored["run"]["solver"] == config.solver and recorded != settings:
        raise records.RunFolderError(
            f"{run_dir} was simulated with solver {config.solver!r} = {recorded!r}; {config.solver!r} is "
            f"now {settings!r}, and a run is never resumed on other physics: start a new folder{older}")
    dynamics = _dynamics(config)
    recorded_dynamics = stored.get("dynamics", FIRST_DYNAMICS)      # folders before the record: the first
    if recorded_dynamics != dynamics:
        raise records.RunFolderError(
            f"{run_dir} was simulated with version {recorded_dynamics!r} of {config.env_id}'s dynamics "
            f"(env kwargs {config.env_kwargs}); this version simulates {dynamics!r}, and a run is never "
            f"resumed on other physics: start a new folder{older}")
    if stored["run"] != json.loads(json.dumps(config.to_dict())):
        diffs = [f"{k}: {stored['run'].get(k)!r} in the folder vs {v!r} now"
                 for k, v in config.to_dict().items() if stored["run"].get(k) != v]
        raise records.RunFolderError(
            f"{run_dir} holds a run with a different config ({'; '.join(diffs)}); "
            f"use another --out folder or delete this one{older}")
    return True


def _prepare(config: RunConfig, run_dir: Path, dim: int):
    """Check the folder, write or compare the config, load the checkpoint and drop stale records."""
    if not check_folder(config, run_dir):
        records.write_json_atomic(run_dir / records.CONFIG, _config_document(config))

    optimizer = config.make_optimizer(dim)
    checkpoint_path = run_dir / records.CHECKPOINT
    chunks, start, stopped, best = [], 1, {}, -np.inf
    if checkpoint_path.exists():
        checkpoint = records.read_json(checkpoint_path, "checkpoint")
        generation = checkpoint_generation(checkpoint, checkpoint_path)
        try:
            chunks = list(checkpoint["records"])
            stopped = dict(checkpoint.get("stopped") or {})
            optimizer.load_state_dict(checkpoint["optimizer"])
        except (KeyError, TypeError, ValueError) as exc:
            raise records.RunFolderError(f"{checkpoint_path}: the checkpoint is corrupt ({exc!r}); "
                                         f"delete the run folder to start it over") from None
        first = 1
        for name in chunks:
            try:
                a, b = records.parse_chunk_name(name)
            except ValueError:
                raise records.RunFolderError(f"{checkpoint_path}: unexpected record file name {name!r}") from None
            if a != first:
                raise records.RunFolderError(f"{run_dir}: record files do not follow each other ({name})")
            best = max(best, records.check_chunk(run_dir, name, a, b))
            first = b + 1
        if first != generation + 1:
            raise records.RunFolderError(f"{run_dir}: records end at generation {first - 1}, "
                                         f"the checkpoint at {generation}")
        start = generation + 1
    # records written after the last checkpoint (a kill in between) are redone identically
    for stale in run_dir.glob(records.CHUNK_GLOB):
        if stale.name not in chunks:
            stale.unlink()
    for tmp in run_dir.glob(".*.tmp"):
        tmp.unlink()
    return start, optimizer, chunks, stopped, best
