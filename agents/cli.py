"""The ``devoevo`` command: a thin shell over :mod:`agents.experiment`, the runner and the analyses.

    devoevo evolve --schedule muscle:0.5@2000 --generations 4000 --seeds 1-100 \\
                   --population 5+15 --out runs/muscle0.5 [--workers 2]
    devoevo evolve --config experiment.toml      # several conditions, one figure
    devoevo evolve --optimizer path/to/file.py:Class ...    # or module:Class, from the working directory
    devoevo status runs/muscle0.5
    devoevo plot runs/adult runs/muscle0.5 --out fitness.png
    devoevo report runs/adult runs/muscle0.5 --out report/
    devoevo replay runs/muscle0.5/seed_0001 --video best.mp4
    devoevo bench [--no-peers]
    devoevo rl train --algo ppo --timesteps 1e6 --schedule muscle:0.5@20 --out runs/ppo
    devoevo rl eval runs/ppo --episodes 5 --video ppo.mp4

Errors are one line, ``devoevo: error: ...``, with exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gymnasium as gym

from agents import experiment
from agents.executors import COHORT_LANES
from agents.records import RunFolderError
from devoevo_gym.development import parse_generational
from devoevo_gym.robots import starfish, voxel


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line: ``devoevo: error: ...`` and exit code 2."""

    def error(self, message):
        sys.stderr.write(f"devoevo: error: {message}\n")
        sys.exit(2)


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _pair(text):
    condition, sep, reference = text.partition(":")
    if not sep or not condition or not reference or ":" in reference:
        raise argparse.ArgumentTypeError(f"expected CONDITION:REFERENCE, got {text!r}")
    return condition, reference


def _at_generation(text):
    """(CONDITION, GENERATION) of CONDITION@GENERATION (a positive generation), or None."""
    condition, at, generation = text.rpartition("@")
    return (condition, int(generation)) if condition and at and generation.isdigit() and int(generation) >= 1 \
        else None


def _cost_matched(text):
    """CONDITION@GENERATION:OTHER, e.g. devo-evo@200:evo-devo."""
    head, sep, other = text.partition(":")
    parsed = _at_generation(head)
    if not sep or not other or parsed is None:
        raise argparse.ArgumentTypeError(f"expected CONDITION@GENERATION:OTHER, e.g. devo-evo@200:evo-devo, "
                                         f"got {text!r}")
    return *parsed, other


def _compare(text):
    """CONDITION@GENERATION:OTHER@GENERATION, e.g. devo-evo@30:devo-evo@120."""
    sides = text.split(":")
    parsed = [_at_generation(side) for side in sides] if len(sides) == 2 else [None]
    if None in parsed:
        raise argparse.ArgumentTypeError(f"expected CONDITION@GENERATION:OTHER@GENERATION, e.g. "
                                         f"devo-evo@30:devo-evo@120, got {text!r}")
    (condition, generation), (other, other_generation) = parsed
    return condition, generation, other, other_generation


# what an experiment file sets for every condition: with --config, the file's word stands
FILE_SETTINGS = (("--schedule", "schedule"), ("--generations", "generations"), ("--population", "population"),
                 ("--optimizer", "optimizer"), ("--checkpoint-every", "checkpoint_every"),
                 ("--episode-time", "episode_time"), ("--env", "env"), ("--encoding", "encoding"),
                 ("--model", "model"), ("--solver", "solver"))


def cmd_evolve(args) -> int:
    if args.address is not None and args.executor != "ray":
        raise ValueError(f"--address is a Ray cluster's: it needs --executor ray (the executor is {args.executor!r})")
    if args.solver is not None and not args.solver.strip():
        raise ValueError("--solver is empty: give converged, paper or settings such as substeps=8,iterations=5")
    if args.config:
        given = [flag for flag, name in FILE_SETTINGS if getattr(args, name) is not None]
        if given:
            raise ValueError(f"{', '.join(given)} with --config: with an experiment file, these are set in the "
                             f"file for every condition (edit it, or run without --config)")
        spec = experiment.load_experiment(args.config)
        if args.seeds is not None:          # a part of the study's seeds, e.g. the ones another machine has not run
            part, study = experiment.parse_seeds(args.seeds), experiment.parse_seeds(spec["seeds"])
            outside = sorted(set(part) - set(study))
            if outside:
                raise ValueError(f"--seeds {args.seeds}: seeds {outside} are not among {args.config}'s "
                                 f"({spec['seeds']}); --seeds picks a part of them, it does not extend the study")
            spec = {**spec, "seeds": args.seeds}
        _, every_dir, _ = experiment.experiment_tasks(spec, args.out)
        if args.conditions is not None:     # a part of its conditions, e.g. the ones to finish first
            names = [n.strip() for n in args.conditions.split(",") if n.strip()]
            unknown = [n for n in names if n not in spec["conditions"]]
            if not names:
                raise ValueError(f"--conditions {args.conditions!r} names no condition (give some of "
                                 f"{', '.join(spec['conditions'])})")
            if unknown:
                raise ValueError(f"--conditions {args.conditions}: {', '.join(unknown)} is not among "
                                 f"{args.config}'s conditions ({', '.join(spec['conditions'])})")
            spec = {**spec, "conditions": {n: c for n, c in spec["conditions"].items() if n in names}}
        tasks, dirs, out = experiment.experiment_tasks(spec, args.out)
        # the figure shows the whole study: every condition of the file that has runs
        dirs = [d for d in every_dir if d in dirs or d.exists()]
    else:
        if args.conditions is not None:
            raise ValueError("--conditions picks a part of an experiment file's conditions: it needs --config")
        missing = [flag for flag, v in (("--schedule", args.schedule), ("--generations", args.generations),
                                        ("--seeds", args.seeds), ("--out", args.out)) if v is None]
        if missing:
            raise ValueError(f"evolve needs {', '.join(missing)} (or --config FILE)")
        out = Path(args.out)
        tasks = experiment.condition_tasks(out, args.schedule, args.generations, experiment.parse_seeds(args.seeds),
                                           args.population, args.optimizer or "mu-lambda", args.checkpoint_every or 50,
                                           episode_time=args.episode_time, env_id=args.env or experiment.DEFAULT_ENV,
                                           encoding=args.encoding, solver=args.solver, model=args.model)
        dirs = [out]
    figure = experiment.evolve(tasks, dirs, out, executor=args.executor, workers=args.workers,
                               address=args.address, quiet=args.quiet, threads=args.threads,
                               cohort_lanes=args.cohort_lanes)
    print(f"records: {', '.join(str(d) for d in dirs)}\nfigure: {figure}")
    return 0


def cmd_status(args) -> int:
    if bool(args.dirs) == bool(args.config):
        raise ValueError("status needs run folders or --config FILE (one of them)")
    if args.out is not None and not args.config:
        raise ValueError("--out is where an experiment file's runs were written: it needs --config")
    spec = experiment.load_experiment(args.config) if args.config else None
    print("\n".join(experiment.status(args.dirs, spec, args.out)))
    return 0


def cmd_plot(args) -> int:
    from agents.analysis import plot_fitness

    # one curve a condition folder (an experiment folder is its conditions); run folders as given
    dirs = experiment.report_conditions(args.dirs) or [Path(d) for d in args.dirs]
    print(f"figure: {plot_fitness(dirs, args.out)}")
    return 0


def cmd_report(args) -> int:
    path = experiment.report(args.dirs, args.out, at=args.at, pairs=args.pair, cost_matched=args.cost_matched,
                             compared=args.compare)
    print(f"report: {path}")
    return 0


def cmd_replay(args) -> int:
    r = experiment.replay(args.run_dir, args.video, args.generation, args.seed, args.allow_plugins)
    note = "" if r["exact"] else " (new motor noise)"
    print(f"generation {r['generation']}, member {r['member']}: recorded fitness {r['fitness']:.2f} {r['unit']}, "
          f"this replay {r['info']['distance']:.2f} {r['unit']}{note}, revolutions {r['info']['revolutions']:+.2f}\n"
          f"video: {r['video']}")
    return 0


def cmd_bench(args) -> int:
    from devoevo_gym.benchmarks import engine, physics

    if args.physics:
        return physics.main([] if args.out is None else ["--out", args.out])
    engine.main(["--no-peers"] * args.no_peers + ["--quick"] * args.quick)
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
    parse_generational(args.schedule, "an RL curriculum")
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
    evolve.add_argument("--seeds", help="e.g. 1-100 or 1,4,9 (paired across conditions; with --config, a part "
                                        "of the file's seeds)")
    evolve.add_argument("--conditions", help="with --config, a part of the file's conditions, e.g. adult,mass0.25 "
                                             "(comma-separated names)")
    evolve.add_argument("--population", help="what the optimiser makes of it: mu-lambda PARENTS+CHILDREN "
                                             "(default 5+15), afpo N survivors (default 30), cma N (default 20)")
    evolve.add_argument("--optimizer",
                        help="mu-lambda (default), cma, afpo, or your own: module:Class (importable or in the working "
                             "directory) or path/to/file.py:Class")
    evolve.add_argument("--out", help="condition folder (a run folder seed_0001, seed_0002, ... per seed)")
    evolve.add_argument("--checkpoint-every", type=_positive_int, help="generations (default 50)")
    evolve.add_argument("--episode-time", type=float,
                        help=f"the starfish's episode length in s, settling included (default "
                             f"{starfish.EPISODE_TIME:g}, as the paper); the voxel robot's is Kriegman et al.'s "
                             f"{voxel.EPISODE_TIME:g} s, fixed")
    evolve.add_argument("--env",
                        help=f"a gait env ({experiment.DEFAULT_ENV} by default), DevoEvo/VoxelGait-v1, or module:ID / "
                             "path/to/file.py:ID for one that module registers")
    evolve.add_argument("--encoding", choices=["evo", "evo-devo"], help="voxel genotype encoding")
    evolve.add_argument("--model", choices=["lattice", "voxelyze"],
                        help="voxel robot dynamics: lattice (default, fast) or voxelyze (Kriegman's Voxelyze, "
                             "ported; 2x the lattice's cost, more when light)")
    evolve.add_argument("--solver", help="physics solver: converged (default) or paper (the authors' literal "
                                         "5 ms step of 5 sweeps, which creates energy in light and stiff robots)")
    evolve.add_argument("--workers", type=_positive_int, default=1, help="parallel runs")
    evolve.add_argument("--threads", type=_positive_int, default=1,
                        help="threads per run, over tiles of its batch (same records whatever the number)")
    evolve.add_argument("--cohort-lanes", type=_positive_int, default=COHORT_LANES,
                        help=f"runs differing only in their seed are evaluated together, about this many "
                             f"lanes a batch (default {COHORT_LANES}; 1 = each run alone); cut further while there "
                             f"are fewer cohorts than workers; same records whatever the number")
    evolve.add_argument("--executor", choices=["local", "ray"], default="local")
    evolve.add_argument("--address", help="Ray cluster address (default: start a local one)")
    evolve.add_argument("--quiet", action="store_true", help="no progress bar")
    evolve.set_defaults(func=cmd_evolve)

    status = sub.add_parser("status", help="what is done and what is left")
    status.add_argument("dirs", nargs="*", help="condition or experiment folders")
    status.add_argument("--config", help="an experiment file: every run it asks for, started or not")
    status.add_argument("--out", help="with --config: where its runs were written, if not the file's out")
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
    rep.add_argument("--at", type=_positive_int, default=None, metavar="GENERATION",
                     help="as of this generation (the end of development, or a study still running): later "
                          "generations and the runs not there yet are left out; once every run has reached "
                          "GENERATION + 50, the final fitness of generations GENERATION+1 to +50 (the first "
                          "window of adult bodies when development ends at GENERATION) is reported too (starfish)")
    rep.add_argument("--pair", type=_pair, action="append", default=[], metavar="CONDITION:REFERENCE",
                     help="also test CONDITION against REFERENCE seed by seed, besides every condition "
                          "against the first (repeatable; voxel runs: at the last generation), e.g. "
                          "mass0.125:paper-mass0.125")
    rep.add_argument("--cost-matched", type=_cost_matched, action="append", default=[],
                     metavar="CONDITION@GENERATION:OTHER",
                     help="voxel runs: CONDITION at GENERATION against OTHER at the generation of the same number "
                          "of evaluations, seed by seed (repeatable), e.g. devo-evo@200:evo-devo")
    rep.add_argument("--compare", type=_compare, action="append", default=[],
                     metavar="CONDITION@GENERATION:OTHER@GENERATION",
                     help="voxel runs: CONDITION at one generation against OTHER (or itself) at another, seed by "
                          "seed on the runs that have reached both (repeatable), e.g. devo-evo@30:devo-evo@120")
    rep.set_defaults(func=cmd_report)

    replay = sub.add_parser("replay", help="film the best member of a run's generation")
    replay.add_argument("run_dir", help="a run folder (seed_0001, ...)")
    replay.add_argument("--generation", type=_positive_int, help="default: the last")
    replay.add_argument("--video", default="replay.mp4", help=".mp4, .gif, or .png (a film strip of 6 frames)")
    replay.add_argument("--seed", type=int, default=0, help="motor-noise seed of the replay")
    replay.add_argument("--allow-plugins", action="store_true",
                        help="replay a run of a plug-in env (imports the code its folder names)")
    replay.set_defaults(func=cmd_replay)

    bench_help = ("engine speed against pymunk and Box2D (python -m devoevo_gym.benchmarks.engine), or "
                  "--physics: the physics validation (python -m devoevo_gym.benchmarks.physics)")
    bench = sub.add_parser("bench", help=bench_help,
                           description=f"{bench_help[0].upper()}{bench_help[1:]}. The other benchmarks run as "
                                       f"python -m devoevo_gym.benchmarks.peers, .runner and .rl.")
    bench.add_argument("--no-peers", action="store_true")
    bench.add_argument("--quick", action="store_true", help="a smoke test of the speed benchmark, not a measurement")
    bench.add_argument("--physics", action="store_true", help="the physics validation tables instead of speed")
    bench.add_argument("--out", help="--physics: also write validation.md and the energy figure here")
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
    except (ValueError, RunFolderError, gym.error.Error, OSError) as exc:
        sys.stderr.write(f"devoevo: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("devoevo: interrupted; rerun the same command to resume\n")
        return 130


if __name__ == "__main__":
    sys.exit(main())
