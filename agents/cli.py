"""The ``devoevo`` command: evolve, status, plot.

    devoevo evolve --schedule muscle:0.5@2000 --generations 4000 --seeds 1-100 \\
                   --population 5+15 --out runs/muscle0.5 [--workers 2]
    devoevo evolve --config experiment.toml      # several conditions, one figure
    devoevo status runs/muscle0.5
    devoevo plot runs/adult runs/muscle0.5 --out fitness.png
    devoevo report runs/adult runs/muscle0.5 --out report/
    devoevo replay runs/muscle0.5/seed_0001 --video best.mp4
    devoevo rl train --algo ppo --timesteps 1e6 --schedule muscle:0.5@20 --out runs/ppo
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

from agents import records
from agents.records import RunFolderError
from agents.runner import RunConfig, parse_population, run_state
from devoevo_gym.development import parse_schedule


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line: ``devoevo: error: ...`` and exit code 2."""

    def error(self, message):
        sys.stderr.write(f"devoevo: error: {message}\n")
        sys.exit(2)


def parse_seeds(text) -> list[int]:
    """``"1-100"``, ``"1,4,9"``, ``"7"`` or a list -> sorted unique seeds (>= 0)."""
    if isinstance(text, (list, tuple)):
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
    return sorted(set(seeds))


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


EVO_DEVO_REEVALUATION = 50


def run_dir_name(seed: int) -> str:
    return f"seed_{seed:04d}"


def condition_tasks(out, schedule, generations, seeds, population, optimizer="mu-lambda",
                    checkpoint_every=50, condition=None, optimizer_kwargs=None, episode_time=None,
                    env_id="DevoEvo/StarfishGait-v0", encoding=None):
    """The (RunConfig, run_dir) of every seed of one condition."""
    out = Path(out)
    kwargs = dict(optimizer_kwargs or {})
    if optimizer == "mu-lambda":
        kwargs.update(parse_population(population))
    elif optimizer == "cma":
        # the same evaluation budget per generation: 5+15 -> a population of 20
        text = str(population)
        if "+" in text:
            kwargs["popsize"] = sum(parse_population(text).values())
        elif text.isdigit() and int(text) >= 2:
            kwargs["popsize"] = int(text)
        else:
            raise ValueError(f"population must be N >= 2 or PARENTS+CHILDREN such as 5+15, got {text!r}")
    elif optimizer == "afpo":
        text = str(population)
        if text == "5+15":       # the default of the paper's ES: AFPO's own default is 30
            text = "30"
        if not text.isdigit() or int(text) < 1:
            raise ValueError(f"AFPO takes --population N (survivors, Kriegman: 30), got {text!r}")
        kwargs["population"] = int(text)
    name = condition or out.name
    env_kwargs = {} if episode_time is None else {"episode_time": float(episode_time)}
    if encoding is not None:
        env_kwargs["encoding"] = encoding
    if "Voxel" in env_id:
        from devoevo_gym.robots import voxel

        if optimizer == "afpo":       # per-voxel evolved mutation rates, as Kriegman et al.
            kwargs["rate_groups"] = voxel.rate_groups(encoding or "evo")
    reevaluation = 0
    if str(schedule).startswith("evo-devo:"):
        # the paper's evo-devo: growth within episodes, none across generations,
        # the last 50 generations re-evaluated on the adult robot
        text = str(schedule)[len("evo-devo:"):]
        try:
            env_kwargs["growth_start_size"] = float(text)
        except ValueError:
            raise ValueError(f"evo-devo takes a start size, e.g. evo-devo:0.5, got {schedule!r}") from None
        if not env_kwargs["growth_start_size"] > 0:
            raise ValueError(f"evo-devo start size must be > 0, got {schedule!r}")
        schedule, reevaluation = "adult", min(EVO_DEVO_REEVALUATION, generations)
    return [(RunConfig(seed=s, generations=generations, schedule=schedule, optimizer=optimizer,
                       optimizer_kwargs=kwargs, checkpoint_every=checkpoint_every, condition=name,
                       env_id=env_id, env_kwargs=env_kwargs, adult_reevaluation=reevaluation),
             out / run_dir_name(s)) for s in seeds]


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
    if not isinstance(spec.get("conditions"), dict) or not spec["conditions"]:
        raise ValueError(f"{path}: needs a [conditions] table of name = \"schedule\"")
    known = {"out", "generations", "seeds", "population", "optimizer", "checkpoint_every", "episode_time",
             "env", "encoding", "conditions"}
    unknown = set(spec) - known
    if unknown:
        raise ValueError(f"{path}: unknown settings {sorted(unknown)}; known: {sorted(known)}")
    for key in ("out", "generations", "seeds"):
        if key not in spec:
            raise ValueError(f"{path}: missing setting {key!r}")
    return spec


def cmd_evolve(args) -> int:
    from agents.analysis import plot_fitness
    from agents.executors import run_many

    if args.config:
        spec = load_experiment(args.config)
        out = Path(args.out or spec["out"])
        seeds = parse_seeds(spec["seeds"])
        tasks, dirs = [], []
        for name, schedule in spec["conditions"].items():
            if not str(schedule).startswith("evo-devo:"):
                parse_schedule(schedule)
            tasks += condition_tasks(out / name, schedule, int(spec["generations"]), seeds,
                                     spec.get("population", "5+15"), spec.get("optimizer", "mu-lambda"),
                                     int(spec.get("checkpoint_every", 50)), name,
                                     episode_time=spec.get("episode_time"),
                                     env_id=spec.get("env", "DevoEvo/StarfishGait-v0"),
                                     encoding=spec.get("encoding"))
            dirs.append(out / name)
    else:
        missing = [flag for flag, v in (("--schedule", args.schedule), ("--generations", args.generations),
                                        ("--seeds", args.seeds), ("--out", args.out)) if v is None]
        if missing:
            raise ValueError(f"evolve needs {', '.join(missing)} (or --config FILE)")
        out = Path(args.out)
        tasks = condition_tasks(out, args.schedule, args.generations, parse_seeds(args.seeds),
                                args.population, args.optimizer, args.checkpoint_every,
                                episode_time=args.episode_time, env_id=args.env, encoding=args.encoding)
        dirs = [out]
    run_many(tasks, executor=args.executor, workers=args.workers, address=args.address, quiet=args.quiet)
    figure = out / "_figures" / "fitness.png"     # "_": skipped by Parquet readers
    plot_fitness(dirs, figure)
    print(f"records: {', '.join(str(d) for d in dirs)}\nfigure: {figure}")
    return 0


def _condition_dirs(path: Path):
    """A condition folder (holding seed_* runs) or an experiment folder (holding conditions)."""
    if any(p.name.startswith("seed_") for p in path.iterdir() if p.is_dir()):
        return [path]
    return sorted(p for p in path.iterdir() if p.is_dir() and any(q.name.startswith("seed_") for q in p.iterdir()))


def cmd_status(args) -> int:
    for path in map(Path, args.dirs):
        if not path.is_dir():
            raise ValueError(f"{path} is not a folder")
        conditions = _condition_dirs(path)
        if not conditions:
            print(f"{path}: no runs")
        for cond in conditions:
            runs = sorted(p for p in cond.iterdir() if p.is_dir() and p.name.startswith("seed_"))
            states = [run_state(r) for r in runs]
            finished = sum(s["done"] for s in states)
            gens = sum(s["checkpointed"] for s in states)
            total = sum(s["generations"] or 0 for s in states)
            best = [s["best_fitness"] for s in states if s["best_fitness"] is not None]
            left = [r.name for r, s in zip(runs, states) if not s["done"]]
            print(f"{cond}: {finished}/{len(runs)} runs done, {gens}/{total} generations checkpointed"
                  + (f", best fitness {max(best):.2f}" if best else "")
                  + (f"; left: {', '.join(left[:10])}{' ...' if len(left) > 10 else ''}" if left else ""))
    return 0


def cmd_plot(args) -> int:
    from agents.analysis import plot_fitness

    out = plot_fitness([Path(d) for d in args.dirs], args.out)
    print(f"figure: {out}")
    return 0


def cmd_report(args) -> int:
    from agents.analysis import report

    dirs = []
    for d in map(Path, args.dirs):
        if not d.is_dir():
            raise ValueError(f"{d} is not a folder")
        dirs += _condition_dirs(d)
    if not dirs:
        raise ValueError("no runs under " + ", ".join(args.dirs))
    configs = [records.read_json(run / records.CONFIG, "config")["run"]
               for d in dirs for run in sorted(d.glob("seed_*"))[:1] if (run / records.CONFIG).exists()]
    if any("Voxel" in c["env_id"] for c in configs):
        # Kriegman et al.'s conventions: medians, bootstrapped CIs, shuffling/rolling split
        from agents.analysis import voxel_report

        development = max(parse_schedule(c["schedule"]).length for c in configs)
        path = voxel_report(dirs, args.out, development_end=development or None)
    else:
        path = report(dirs, args.out)
    print(f"report: {path}")
    return 0


def cmd_replay(args) -> int:
    """Film a run's best member of a generation (default: its last generation)."""
    import numpy as np

    from agents.records import CONFIG, load_records, read_json
    from devoevo_gym import Morphology
    from devoevo_gym.rendering import record_gait

    run = Path(args.run_dir)
    if not (run / CONFIG).exists():
        raise ValueError(f"{run} is not a run folder (no {CONFIG}); give one such as runs/adult/seed_0001")
    config = RunConfig.from_dict(read_json(run / CONFIG, "config")["run"])
    frame = load_records(run)
    generation = frame.generation.max() if args.generation is None else args.generation
    rows = frame[frame.generation == generation]
    if rows.empty:
        raise ValueError(f"{run} has no records of generation {generation}")
    best = rows.loc[rows.fitness.idxmax()]
    morphology = Morphology(best["size"], best["stiffness"], best["mass"], best["gravity"])
    info = record_gait(np.asarray(best.genotype, dtype=np.float32), args.video, morphology=morphology,
                       seed=args.seed, env_id=config.env_id, **config.env_kwargs)
    # the voxel robot has no motor noise: its replay is exact
    unit, note = ("body lengths", "") if "Voxel" in config.env_id else ("m", " (new motor noise)")
    print(f"generation {generation}, member {best.member}: recorded fitness {best.fitness:.2f} {unit}, "
          f"this replay {info['distance']:.2f} {unit}{note}, revolutions {info['revolutions']:+.2f}\n"
          f"video: {args.video}")
    return 0


def cmd_bench(args) -> int:
    try:
        from benchmarks import engine
    except ImportError:
        raise ValueError("the benchmarks live in the source tree: run this from a checkout of the repository") from None

    engine.main(["--no-peers"] if args.no_peers else [])
    return 0


def _rl():
    try:
        from agents.rl import sb3
    except ImportError as exc:
        raise ValueError(f"RL needs the [rl] extra (pip install torch==2.13.0 'devoevo-gym[rl]'): {exc}") from None
    return sb3


def cmd_rl_train(args) -> int:
    sb3 = _rl()
    if args.algo not in sb3.ALGORITHMS:
        raise ValueError(f"unknown algorithm {args.algo!r}; use one of {sb3.ALGORITHMS}")
    parse_schedule(args.schedule)
    out = sb3.train(args.out, algo=args.algo, env_id=args.env, timesteps=int(args.timesteps),
                    num_envs=args.num_envs, schedule=args.schedule, steps_per_generation=args.generation_steps,
                    seed=args.seed, frame_skip=args.frame_skip, verbose=0 if args.quiet else 1)
    print(f"policy: {out / 'policy.npz'}\nTensorBoard: tensorboard --logdir {out / 'tb'}")
    return 0


def cmd_rl_eval(args) -> int:
    sb3 = _rl()
    if not (Path(args.run_dir) / "policy.npz").exists():
        raise ValueError(f"{args.run_dir} holds no trained policy (policy.npz)")
    result = sb3.evaluate(args.run_dir, episodes=args.episodes, seed=args.seed, video=args.video)
    print(f"distance {result['distance']:.2f} m over {result['episodes']} episode(s), "
          f"rolled in {result['rolled']}, revolutions {', '.join(f'{r:+.2f}' for r in result['revolutions'])}")
    if args.video:
        print(f"video: {args.video}")
    return 0


def _timesteps(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of timesteps such as 1e6, got {text!r}") from None
    if not value >= 1 or value != int(value):
        raise argparse.ArgumentTypeError(f"expected a whole number of timesteps >= 1, got {text!r}")
    return int(value)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="devoevo", description="Developmental evolution of soft robots.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    evolve = sub.add_parser("evolve", help="run (or resume) evolutionary runs")
    evolve.add_argument("--config", help="experiment file (TOML/JSON) with several conditions")
    evolve.add_argument("--schedule", help="developmental schedule, e.g. adult, muscle:0.5@2000, "
                                           "or evo-devo:SIZE (growth within episodes)")
    evolve.add_argument("--generations", type=_positive_int)
    evolve.add_argument("--seeds", help="e.g. 1-100 or 1,4,9 (paired across conditions)")
    evolve.add_argument("--population", default="5+15", help="PARENTS+CHILDREN (default 5+15)")
    evolve.add_argument("--optimizer", default="mu-lambda", help="mu-lambda, cma, afpo, or module:Class")
    evolve.add_argument("--out", help="condition folder (a run folder seed_0001, seed_0002, ... per seed)")
    evolve.add_argument("--checkpoint-every", type=_positive_int, default=50)
    evolve.add_argument("--episode-time", type=float, help="episode length in s (default 60, as the paper)")
    evolve.add_argument("--env", default="DevoEvo/StarfishGait-v0", help="a gait env: DevoEvo/StarfishGait-v0 "
                                                                          "or DevoEvo/VoxelGait-v0")
    evolve.add_argument("--encoding", choices=["evo", "evo-devo"], help="voxel genotype encoding")
    evolve.add_argument("--workers", type=_positive_int, default=1, help="parallel runs")
    evolve.add_argument("--executor", choices=["local", "ray"], default="local")
    evolve.add_argument("--address", help="Ray cluster address (default: start a local one)")
    evolve.add_argument("--quiet", action="store_true", help="no progress bar")
    evolve.set_defaults(func=cmd_evolve)

    status = sub.add_parser("status", help="what is done and what is left")
    status.add_argument("dirs", nargs="+")
    status.set_defaults(func=cmd_status)

    plot = sub.add_parser("plot", help="mean best fitness over generations, one curve per condition")
    plot.add_argument("dirs", nargs="+", help="condition folders")
    plot.add_argument("--out", default="fitness.png")
    plot.set_defaults(func=cmd_plot)

    rep = sub.add_parser("report", help="the paper's figures and a table of final fitness per condition "
                                        "(voxel runs: Kriegman et al.'s median fitness and rolling split)")
    rep.add_argument("dirs", nargs="+", help="condition folders (as evolve --out wrote them) or an experiment folder; "
                                             "the first condition is the reference of the paired tests")
    rep.add_argument("--out", default="report")
    rep.set_defaults(func=cmd_report)

    replay = sub.add_parser("replay", help="film the best member of a run's generation")
    replay.add_argument("run_dir", help="a run folder (seed_0001, ...)")
    replay.add_argument("--generation", type=_positive_int, help="default: the last")
    replay.add_argument("--video", default="replay.mp4", help=".mp4 or .gif")
    replay.add_argument("--seed", type=int, default=0, help="motor-noise seed of the replay")
    replay.set_defaults(func=cmd_replay)

    bench = sub.add_parser("bench", help="engine speed against pymunk and Box2D (python -m benchmarks.engine)")
    bench.add_argument("--no-peers", action="store_true")
    bench.set_defaults(func=cmd_bench)

    rl = sub.add_parser("rl", help="reinforcement learning with Stable-Baselines3")
    rl_sub = rl.add_subparsers(dest="rl_command", required=True, parser_class=_Parser)
    train = rl_sub.add_parser("train", help="train PPO or SAC, optionally on a developing morphology")
    train.add_argument("--algo", default="ppo", help="ppo or sac")
    train.add_argument("--env", default="DevoEvo/Starfish-v0")
    train.add_argument("--timesteps", type=_timesteps, default=100_000)
    train.add_argument("--num-envs", type=_positive_int, default=8)
    train.add_argument("--schedule", default="adult", help="development as a curriculum, e.g. muscle:0.5@20")
    train.add_argument("--generation-steps", type=_positive_int,
                       help="timesteps per generation of the schedule (default: development ends halfway)")
    train.add_argument("--frame-skip", type=_positive_int, default=10)
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--out", required=True)
    train.add_argument("--quiet", action="store_true")
    train.set_defaults(func=cmd_rl_train)
    ev = rl_sub.add_parser("eval", help="distance and rolling of a trained policy; optional video")
    ev.add_argument("run_dir")
    ev.add_argument("--episodes", type=_positive_int, default=1)
    ev.add_argument("--seed", type=int, default=1000)
    ev.add_argument("--video", help="write the first episode to this .mp4 or .gif")
    ev.set_defaults(func=cmd_rl_eval)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, RunFolderError, FileNotFoundError) as exc:
        sys.stderr.write(f"devoevo: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("devoevo: interrupted; rerun the same command to resume\n")
        return 130


if __name__ == "__main__":
    sys.exit(main())
