"""Experiments: conditions x paired seeds as runner tasks, and what the ``devoevo`` commands do with them.

The command line (:mod:`agents.cli`) only parses its arguments and calls
these; scripts use them directly::

    from agents.experiment import condition_tasks, parse_seeds
    from agents.executors import run_many

    tasks = condition_tasks("runs/muscle0.5", "muscle:0.5@200", 400, parse_seeds("1-8"), "2+5")
    run_many(tasks, workers=2)
"""

from __future__ import annotations

import inspect
import json
import numbers
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np

from agents import migrations, records
from agents.executors import COHORT_LANES, run_many
from agents.plugins import env_class, resolve_env_id
from agents.runner import RunConfig, env_options_of, resolve_optimizer, run_state
from devoevo_gym.checks import check_count, is_number
from devoevo_gym.development import parse_schedule
from devoevo_gym.envs.base import ClosedLoopEnv, ClosedLoopVectorEnv
from devoevo_gym.physics import DEFAULT_SOLVER
from devoevo_gym.registry import robot_of

DEFAULT_ENV = "DevoEvo/StarfishGait-v0"


def parse_seeds(text) -> list[int]:
    """``"1-100"``, ``"1,4,9"``, ``"7"`` or a list -> sorted unique seeds (>= 0)."""
    if isinstance(text, (list, tuple)):
        if not all(is_number(s) and isinstance(s, numbers.Integral) for s in text):
            raise ValueError(f"seeds must be integers >= 0, got {text!r}")
        seeds = [int(s) for s in text]
    else:
        seeds = []
        for part in str(text).split(","):
            part = part.strip()
            try:
                if "-" in part:
                    a, b = (int(x) for x in part.split("-"))
                    if b < a:
                        raise ValueError
                    seeds.extend(range(a, b + 1))
                else:
                    seeds.append(int(part))
            except ValueError:
                raise ValueError(f"seeds must look like 1-100 or 1,4,9, got {text!r}") from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"seeds must be integers >= 0, got {text!r}")
    if max(seeds) > MAX_SEED:
        raise ValueError(f"seeds must be at most 2**63 - 1 (the records' int64), got {max(seeds)}")
    return sorted(set(seeds))


MAX_SEED = 2 ** 63 - 1


def run_dir_name(seed: int) -> str:
    return f"seed_{seed:04d}"


DEVELOPMENT = "development"


def optimizer_options(optimizer: str, population=None, env_id: str = DEFAULT_ENV, encoding=None,
                      optimizer_kwargs=None, schedule=None) -> dict:
    """The optimiser's constructor arguments: ``optimizer_kwargs``, what the optimiser makes of
    ``population`` (its own :meth:`~agents.base.Optimizer.parse_population`; None: its default),
    and the env's gene groups (:mod:`devoevo_gym.registry`) if the optimiser takes them.

    :param schedule: the condition's schedule: its development length (generations; 0 for
        evo-devo, adult from generation to generation) replaces ``"development"`` in the
        optimiser's :attr:`~agents.base.Optimizer.development_parameter` (AFPO's ``reevaluate``)."""
    cls = resolve_optimizer(optimizer)
    kwargs = dict(optimizer_kwargs or {})
    parameter = cls.development_parameter
    if DEVELOPMENT in kwargs.values():
        name = next(k for k, v in kwargs.items() if v == DEVELOPMENT)
        if name != parameter:
            raise ValueError(f'"{DEVELOPMENT}" stands for the development length only in '
                             f"{parameter or 'no parameter'} of {optimizer!r}, not in {name}")
        if schedule is None:
            raise ValueError(f'{name} = "{DEVELOPMENT}" needs the condition\'s schedule')
        kwargs[name] = parse_schedule(schedule).across_generations.length
    kwargs.update(cls.parse_population(population))
    groups = robot_of(env_id).gene_groups(encoding)
    if groups is not None and cls.gene_groups_parameter:
        kwargs[cls.gene_groups_parameter] = groups
    try:
        inspect.signature(cls).bind_partial(**kwargs)
    except TypeError as exc:
        raise ValueError(f"optimizer {optimizer!r} does not take these arguments ({exc})") from None
    return kwargs


def _check_env(env_id: str) -> None:
    try:
        cls = env_class(env_id)
    except gym.error.Error as exc:
        raise ValueError(f"unknown env {env_id!r}: {exc}") from None
    if cls is not None and issubclass(cls, (ClosedLoopEnv, ClosedLoopVectorEnv)):
        raise ValueError(f"{env_id} is a closed-loop env (for devoevo rl train); evolution evaluates whole "
                         f"gaits: use a gait env such as DevoEvo/StarfishGait-v0 or DevoEvo/VoxelGait-v1")


def _count(spec: dict, key: str, default=None, low: int = 1) -> int:
    """An experiment file's integer setting, refused rather than truncated (2.9, true, "4")."""
    return check_count(spec.get(key, default), key, low)


def check_condition_name(name) -> str:
    """A condition's name is its folder's, inside the experiment's ``out``: one plain folder name."""
    if (not isinstance(name, str) or not name.strip() or name in (".", "..") or name[0] in "._"
            or name.startswith("seed_") or any(c in name for c in "/\\:")):
        raise ValueError(f"condition name {name!r}: a condition is a folder of the experiment's out, so its name "
                         f"is one folder name, not empty, without /, \\ or :, not starting with . or _ or "
                         f"seed_ (a run's folder)")
    return name


def condition_tasks(out, schedule, generations, seeds, population=None, optimizer="mu-lambda",
                    checkpoint_every=50, condition=None, optimizer_kwargs=None, episode_time=None,
                    env_id=DEFAULT_ENV, encoding=None, solver=None, model=None):
    """The (RunConfig, run_dir) of every seed of one condition.

    :param population: the optimiser's ``--population`` text (mu-lambda ``5+15``, afpo ``30``,
        cma ``20``); None for the optimiser's default.
    :param solver: the physics solver (default ``"converged"``; ``"paper"`` for the literal setting).
    :param model: the voxel robot's dynamics (``"lattice"``, the default, or ``"voxelyze"``).
    :param schedule: a schedule (:mod:`devoevo_gym.development`) or its string, ``evo-devo:SIZE``
        for the paper's evo-devo included (growth within episodes, none across generations,
        the last 50 generations re-evaluated on the adult robot: see :class:`RunConfig`).
    """
    out = Path(out)
    _check_env(env_id)
    kwargs = optimizer_options(optimizer, population, env_id, encoding, optimizer_kwargs, schedule)
    name = condition or out.name
    options = robot_of(env_id).gait_options
    for option, value in (("episode_time", episode_time), ("encoding", encoding), ("model", model)):
        if value is not None and options is not None and option not in options:
            raise ValueError(f"{env_id} takes no {option} (its gait options: {', '.join(options) or 'none'})")
    env_kwargs = {} if episode_time is None else {"episode_time": float(episode_time)}
    if encoding is not None:
        env_kwargs["encoding"] = encoding
    if model is not None:
        env_kwargs["model"] = model
    return [(RunConfig(seed=s, generations=generations, schedule=schedule, optimizer=optimizer,
                       optimizer_kwargs=kwargs, checkpoint_every=checkpoint_every, condition=name,
                       env_id=env_id, env_kwargs=env_kwargs, solver=solver or DEFAULT_SOLVER),
             out / run_dir_name(s)) for s in seeds]


EXPERIMENT_SETTINGS = {"out", "generations", "seeds", "population", "optimizer", "optimizer_kwargs",
                       "checkpoint_every", "episode_time", "env", "encoding", "model", "solver", "conditions"}
CONDITION_SETTINGS = {"schedule", "solver", "optimizer_kwargs", "encoding", "population"}


def load_experiment(path) -> dict:
    """An experiment file (TOML or JSON): shared settings and ``[conditions] name = "schedule"``."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"cannot read experiment file {path}: {exc.strerror}") from None
    try:
        spec = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    if not isinstance(spec, dict):
        raise ValueError(f"{path}: an experiment file is a table of settings, got a {type(spec).__name__}")
    if not isinstance(spec.get("conditions"), dict) or not spec["conditions"]:
        raise ValueError(f"{path}: needs a [conditions] table of name = \"schedule\"")
    unknown = set(spec) - EXPERIMENT_SETTINGS
    if unknown:
        raise ValueError(f"{path}: unknown settings {sorted(unknown)}; known: {sorted(EXPERIMENT_SETTINGS)}")
    for key in ("out", "generations", "seeds"):
        if key not in spec:
            raise ValueError(f"{path}: missing setting {key!r}")
    if not isinstance(spec["out"], str) or not spec["out"].strip():
        raise ValueError(f"{path}: out is the experiment's folder, a path string, got {spec['out']!r}")
    if "episode_time" in spec and not is_number(spec["episode_time"]):
        raise ValueError(f"{path}: episode_time must be a number, got {spec['episode_time']!r}")
    try:
        for key, low in (("generations", 1), ("checkpoint_every", 1)):
            _count(spec, key, 50, low)
        parse_seeds(spec["seeds"])
        for name in spec["conditions"]:
            check_condition_name(name)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return spec


def _table(value, what: str) -> dict:
    if not isinstance(value, dict):
        raise ValueError(f"{what} is a table of the optimiser's arguments, e.g. {{reevaluate = false}}; "
                         f"got {value!r}")
    return value


def experiment_tasks(spec: dict, out=None):
    """The tasks of an experiment file's every condition: ``(tasks, condition folders, out)``."""
    out = Path(out or spec["out"])
    seeds = parse_seeds(spec["seeds"])
    tasks, dirs = [], []
    for name, condition in spec["conditions"].items():
        # a condition is a schedule string, or a table {schedule = "...", solver = "paper",
        # encoding = "evo-devo", population = "15", optimizer_kwargs = {reevaluate = true}}
        # (its optimizer_kwargs update the file's, its other settings replace them)
        schedule, solver, encoding = condition, spec.get("solver"), spec.get("encoding")
        population = spec.get("population")
        optimizer_kwargs = dict(_table(spec.get("optimizer_kwargs", {}), "optimizer_kwargs"))
        if isinstance(condition, dict):
            unknown = set(condition) - CONDITION_SETTINGS
            if "schedule" not in condition or unknown:
                raise ValueError(f"condition {name!r}: a table takes 'schedule' and optionally 'solver', "
                                 f"'encoding', 'population' and 'optimizer_kwargs', got {sorted(condition)}")
            schedule, solver = condition["schedule"], condition.get("solver", solver)
            encoding = condition.get("encoding", encoding)
            population = condition.get("population", population)
            optimizer_kwargs.update(_table(condition.get("optimizer_kwargs", {}), f"condition {name!r}'s "
                                                                                  f"optimizer_kwargs"))
        check_condition_name(name)
        tasks += condition_tasks(out / name, schedule, _count(spec, "generations"), seeds, population,
                                 spec.get("optimizer", "mu-lambda"), _count(spec, "checkpoint_every", 50), name,
                                 optimizer_kwargs=optimizer_kwargs or None,
                                 episode_time=spec.get("episode_time"), env_id=spec.get("env", DEFAULT_ENV),
                                 encoding=encoding, solver=solver, model=spec.get("model"))
        dirs.append(out / name)
    # seed by seed (conditions in file order within a seed): an experiment stopped part-way
    # holds complete paired seeds rather than all of one condition and none of the other
    tasks.sort(key=lambda task: task[0].seed)
    return tasks, dirs, out


def evolve(tasks, dirs, out, executor: str = "local", workers: int = 1, address=None, quiet: bool = False,
           threads: int = 1, cohort_lanes: int = COHORT_LANES) -> Path:
    """Run (or resume) the tasks, then draw every condition's fitness into ``out/_figures/fitness.png``."""
    from agents.analysis import plot_fitness

    run_many(tasks, executor=executor, workers=workers, address=address, quiet=quiet, threads=threads,
             cohort_lanes=cohort_lanes)
    return plot_fitness(dirs, Path(out) / "_figures" / "fitness.png")     # "_": skipped by Parquet readers


def _run_folders(path: Path):
    return sorted(p for p in path.iterdir() if p.is_dir() and p.name.startswith("seed_"))


def condition_dirs(path) -> list[Path]:
    """A condition folder (holding seed_* runs) as itself, an experiment folder as its conditions."""
    path = Path(path)
    if not path.is_dir():
        raise ValueError(f"{path} is not a folder")
    if _run_folders(path):
        return [path]
    return sorted(p for p in path.iterdir() if p.is_dir() and _run_folders(p))


def report_conditions(paths) -> list[Path]:
    """The condition folders of ``paths``, for a report or a figure, which name conditions by their folders'
    names: two folders of one name would be read as one condition, so they are refused."""
    dirs = [d for p in paths for d in condition_dirs(p)]
    seen = {}
    for d in dirs:
        if d.name in seen:
            same = "twice" if d.resolve() == seen[d.name].resolve() else f"as {seen[d.name]} and {d}"
            raise ValueError(f"condition {d.name!r} is given {same}: a report names conditions by their folders, "
                             f"so each must have its own name")
        seen[d.name] = d
    return dirs


def status(paths=(), spec=None, out=None) -> list[str]:
    """One line per condition: runs done, generations checkpointed, best fitness so far, runs left and
    the evaluation time they need at the pace the condition's runs last ran.  ``paths``:
    condition or experiment folders (the runs they hold); ``spec``: an experiment file's
    settings (every run it asks for, started or not), written to ``out`` (default: its own).

    The time left is an estimate: a run's remaining generations cost what its condition's last
    ones did (not so where the evaluation's cost changes with development, as a voxelyze
    robot's does with its mass, nor where cohorts of another size share a batch)."""
    conditions = []                      # (condition folder, [(run folder, its generations)])
    lines = []
    if spec is not None:
        tasks, dirs, _ = experiment_tasks(spec, out)
        for d in dirs:
            conditions.append((d, [(run_dir, config.generations) for config, run_dir in tasks
                                   if run_dir.parent == d]))
    for path in map(Path, paths):
        found = condition_dirs(path)
        if not found:
            lines.append(f"{path}: no runs")
        conditions += [(cond, [(run, None) for run in _run_folders(cond)]) for cond in found]
    for cond, runs in conditions:
        states = [run_state(r) if r.exists() else {"done": False, "checkpointed": 0, "generations": g,
                                                    "stopped": None, "best_so_far": None}
                  for r, g in runs]
        finished = sum(s["done"] for s in states)
        gens = sum(s["checkpointed"] for s in states)
        total = sum(s["generations"] or g or 0 for s, (_, g) in zip(states, runs))
        stopped = sum(bool(s["stopped"]) for s in states)
        best = [s["best_so_far"] for s in states if s["best_so_far"] is not None]
        left = [r.name for (r, _), s in zip(runs, states) if not s["done"]]
        paces = [p for p in (evaluation_pace(r) for r, _ in runs if r.exists()) if p is not None]
        line = (f"{cond}: {finished}/{len(runs)} runs done, {gens}/{total} generations checkpointed"
                + (f" ({stopped} stopped early by their optimiser)" if stopped else "")
                + (f", best fitness so far {max(best):.2f}" if best else "")
                + (f"; left: {', '.join(left[:10])}{' ...' if len(left) > 10 else ''}" if left else ""))
        if left:
            if paces:
                pace = float(np.median(paces))
                # a folder begun without its config yet counts the generations the file asks for
                remaining = sum((s["generations"] or g or 0) - s["checkpointed"]
                                for s, (_, g) in zip(states, runs) if not s["done"])
                hours = remaining * pace / 3600
                amount = f"{hours:.1f} worker-hours" if hours >= 1 else f"{hours * 60:.0f} worker-minutes"
                line += (f" (about {amount} of evaluation at {pace:.3g} s a generation a run, the median "
                         f"pace of its runs' last checkpoint intervals)")
            else:
                line += " (pace not measured yet)"
        lines.append(line)
    return lines


def evaluation_pace(run_dir) -> float | None:
    """Seconds of evaluation a generation, the median over the run's last three checkpoint
    intervals (its ``_log.jsonl``), or None.  Each process counts its time from its own start,
    so an interval that a new process began (told by its clock) counts from its start, and
    intervals within one process are preferred: a process's first one also loads the kernels."""
    try:
        text = (Path(run_dir) / records.LOG).read_text()
    except (OSError, UnicodeDecodeError):
        return None                       # no log, or not one: the pace is not known
    within, first = [], []
    previous = {"generation": 0, "wall_s": 0.0, "evaluation_s": 0.0, "time": None}
    for line in text.splitlines():
        try:
            entry = json.loads(line)
            entry = {k: float(entry[k]) for k in ("generation", "wall_s", "evaluation_s", "time")}
        except (ValueError, KeyError, TypeError):
            continue                      # the log only informs: a line cut by a kill is skipped
        generations = entry["generation"] - previous["generation"]
        if generations > 0:
            wall, clock = entry["wall_s"] - previous["wall_s"], (entry["time"] - previous["time"]
                                                                  if previous["time"] is not None else None)
            same = clock is not None and wall >= 0 and abs(wall - clock) < max(1.0, 0.01 * clock)
            seconds = entry["evaluation_s"] - (previous["evaluation_s"] if same else 0.0)
            (within if same else first).append(seconds / generations)
        previous = entry
    paces = (within or first)[-3:]
    return float(np.median(paces)) if paces else None


def _run_configs(dirs) -> list[dict]:
    return [migrations.read_config(run)[0]["run"]
            for d in dirs for run in _run_folders(d)[:1] if (run / records.CONFIG).exists()]


def report(paths, out, at: int | None = None, pairs=(), cost_matched=(), compared=()) -> Path:
    """The report of condition or experiment folders (the first condition is the reference):
    the paper's, or Kriegman et al.'s for voxel runs; ``at``: as of that generation (starfish:
    and the first 50 generations after it, once every run has reached them; voxel: the runs that
    have reached it, up to it, so that runs still going compare at one generation), ``pairs``: more
    ``(condition, reference)`` pairs to test (voxel: at the last generation) and ``cost_matched``: ``(condition,
    generation, other)`` comparisons at equal cost and ``compared``: ``(condition, generation, other,
    other_generation)`` comparisons between generations (voxel)."""
    from agents import analysis

    dirs = report_conditions(paths)
    if not dirs:
        raise ValueError("no runs under " + ", ".join(map(str, paths)))
    configs = _run_configs(dirs)
    if any(robot_of(c["env_id"]).report == "voxel" for c in configs):
        # Kriegman et al.'s conventions: medians, bootstrapped CIs, shuffling/rolling split
        development = {d.name: max((parse_schedule(c["schedule"]).length for c in _run_configs([d])), default=0)
                       for d in dirs}
        return analysis.voxel_report(dirs, out, development_end=max(development.values()) or None, at=at,
                                     development=development, cost_matched=cost_matched, pairs=pairs,
                                     compared=compared)
    if cost_matched or compared:
        raise ValueError("--cost-matched and --compare apply to voxel reports")
    # each condition's last generation of development across generations (records name conditions
    # by folder); evo-devo grows within every episode, so its bodies are never adult in its records
    development = {d.name: schedule.length for d in dirs for c in _run_configs([d])
                   if not (schedule := parse_schedule(c["schedule"])).env_kwargs}
    return analysis.report(dirs, out, at=at, pairs=pairs, development=development)


def replay(run_dir, video, generation=None, seed: int = 0, allow_plugins: bool = False) -> dict:
    """Film a run's best member of a generation (default: its last generation).

    A folder whose config names a plug-in env (``module:ID``, ``file.py:ID``) is replayed only with
    ``allow_plugins``: replaying imports that code, and run folders come from other people.

    Returns the generation, member, recorded fitness, the replay's ``info``, the
    unit and whether the replay is exact (a robot without motor noise, as the voxel robot).
    """
    import numpy as np

    from devoevo_gym import Morphology
    from devoevo_gym.rendering import record_gait

    run = Path(run_dir)
    if not (run / records.CONFIG).exists():
        raise ValueError(f"{run} is not a run folder (no {records.CONFIG}); give one such as runs/adult/seed_0001")
    section = {**migrations.FORMAT_0_RUN_DEFAULTS, **migrations.read_config(run)[0]["run"]}
    env_id = str(section["env_id"])
    if ":" in env_id and not allow_plugins:
        raise ValueError(f"{run} was run on the plug-in env {env_id!r}: replaying it imports and runs that code; "
                         f"pass --allow-plugins if you trust the folder and the code")
    # not a RunConfig: that would import the folder's optimiser, which a replay does not need
    env_options = env_options_of(env_id, section["env_kwargs"], section["solver"])
    frame = records.load_records(run)
    generation = int(frame.generation.max() if generation is None else generation)
    rows = frame[frame.generation == generation]
    if rows.empty:
        raise ValueError(f"{run} has no records of generation {generation}")
    best = rows.loc[rows.fitness.idxmax()]
    morphology = Morphology(best["size"], best["stiffness"], best["mass"], best["gravity"])
    info = record_gait(np.asarray(best.genotype, dtype=np.float32), video, morphology=morphology,
                       seed=seed, env_id=resolve_env_id(env_id), **env_options)
    robot = robot_of(env_id)
    return {"generation": generation, "member": int(best.member), "fitness": float(best.fitness), "info": info,
            "unit": robot.distance_unit, "exact": not robot.motor_noise, "video": video}
