"""Run evolved gaits of voxelyze-model runs in the real Voxelyze, and compare its distances with ours.

    git clone https://github.com/skriegman/how-devo-can-guide-evo ~/how-devo-can-guide-evo
    python examples/real_voxelyze.py --source ~/how-devo-can-guide-evo runs/voxelyze/adult runs/voxelyze/mass0.1

For each run of each condition folder: its champion (or, with ``--last-generation``, every
evaluation of its last recorded generation) is written as a VXA file by evosoro's own
``write_voxelyze_file`` with the settings of Kriegman's ``Evo.py`` or ``Evo_Devo.py`` (and the
morphology the gait was evaluated at), simulated by Voxelyze built from that repository
(``devoevo_gym.benchmarks.real_voxelyze``; g++ and make, a minute or two the first time, kept in
``--build-dir``), and its ``finalDistY`` / 4 set beside the fitness our port recorded in the run
folder, with their difference in full precision.  Diverged evaluations (recorded as 0) are left out
and counted.  A condition folder holds a condition's run folders (``seed_0001``, ...).
"""

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents import migrations
from agents.analysis.voxel import ROLLING_TURNS, voxel_champions
from agents.records import load_records
from devoevo_gym import Morphology
from devoevo_gym.benchmarks.real_voxelyze import DEFAULT_BUILD_DIR, build, run_gaits
from devoevo_gym.registry import registered_kwargs


@dataclass
class Gait:
    seed: int
    generation: int
    fitness: float            # what our port recorded (body lengths)
    revolutions: float
    genotype: np.ndarray      # as the env saw it (float32)
    morphology: Morphology


def condition_gaits(condition_dir: Path, last_generation: bool) -> tuple[list[Gait], str, int]:
    """The gaits to check of one condition folder, their encoding and the number of diverged ones left out."""
    run_dirs = sorted(p for p in condition_dir.glob("seed_*") if p.is_dir())
    if not run_dirs:
        raise SystemExit(f"{condition_dir}: no run folders (seed_*): pass a condition folder, "
                         "such as runs/voxelyze/adult")
    try:
        runs = [migrations.read_config(run)[0]["run"] for run in run_dirs]
    except (OSError, ValueError, KeyError) as exc:
        raise SystemExit(f"{condition_dir}: {exc}") from None
    kwargs = [{**registered_kwargs(run["env_id"]), **run["env_kwargs"]} for run in runs]
    models = sorted({k.get("model", "lattice") for k in kwargs})
    encodings = sorted({k.get("encoding", "evo") for k in kwargs})
    if models != ["voxelyze"]:
        raise SystemExit(f"{condition_dir}: runs of model {', '.join(map(repr, models))}, not 'voxelyze'")
    if len(encodings) != 1:
        raise SystemExit(f"{condition_dir}: runs of several encodings ({', '.join(encodings)})")
    frame = load_records(condition_dir)
    if frame.empty:
        raise SystemExit(f"{condition_dir}: no records yet")
    if last_generation:
        rows = frame[frame.generation == frame.groupby("seed").generation.transform("max")]
    else:
        picked = []
        for champion in voxel_champions(frame).itertuples():
            run = frame[(frame.seed == champion.seed) & (frame.generation == champion.champion_generation)]
            picked.append(run[run.fitness == champion.fitness].index[0])
        rows = frame.loc[picked]
    diverged = int(rows.diverged.sum())
    gaits = [Gait(int(r.seed), int(r.generation), float(r.fitness), float(r.revolutions),
                  np.asarray(r.genotype, np.float32).astype(np.float64),
                  Morphology(r["size"], r["stiffness"], r["mass"], r["gravity"]))
             for _, r in rows[~rows.diverged].iterrows()]
    return gaits, encodings[0], diverged


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dirs", nargs="+", type=Path, help="condition folders of runs on model='voxelyze'")
    parser.add_argument("--source", type=Path, required=True, help="a checkout of skriegman/how-devo-can-guide-evo")
    parser.add_argument("--build-dir", type=Path, default=DEFAULT_BUILD_DIR,
                        help=f"where Voxelyze is built, once per checkout (default {DEFAULT_BUILD_DIR})")
    parser.add_argument("--last-generation", action="store_true",
                        help="every evaluation of each run's last recorded generation, not only its champion")
    parser.add_argument("--jobs", type=int, default=2, help="Voxelyze processes at once (default 2)")
    args = parser.parse_args()
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")
    source = args.source.resolve()
    try:
        build(source, args.build_dir)
    except FileNotFoundError as exc:
        parser.error(str(exc))
    what = "last generation's gait" if args.last_generation else "champion"
    for condition_dir in args.dirs:
        gaits, encoding, diverged = condition_gaits(condition_dir, args.last_generation)
        left_out = f", {diverged} diverged left out" if diverged else ""
        if not gaits:
            print(f"{condition_dir}: no gaits to run{left_out}")
            continue
        theirs = run_gaits(np.array([g.genotype for g in gaits]), [g.morphology for g in gaits], source,
                           args.build_dir, encoding, args.jobs)["distance"]
        difference = theirs - np.array([g.fitness for g in gaits])
        for g, real, d in zip(gaits, theirs, difference):
            turns = 0.0 if abs(g.revolutions) < 0.05 else g.revolutions
            print(f"{condition_dir.name} seed {g.seed}, {what} of generation {g.generation}: recorded {g.fitness:.5f} "
                  f"body lengths ({turns:.1f} turns), Voxelyze {real:.5f}, Voxelyze - recorded {d:+.1e}")
        rolling = int(np.sum(np.abs([g.revolutions for g in gaits]) >= ROLLING_TURNS))
        print(f"{condition_dir}: {len(gaits)} gaits ({rolling} rolling){left_out}; |Voxelyze - recorded| at most "
              f"{np.abs(difference).max():.1e} body lengths, {int(np.sum(np.abs(difference) <= 1e-6))} within 1e-6")


if __name__ == "__main__":
    main()
