"""A scaled reproduction of the paper's 3D result: evo, evo-devo and devo-evo on the voxel robot.

    python examples/reproduce_voxel.py [--seeds 1-8] [--generations 400] [--workers 2]

Kriegman, Cheney & Bongard 2018's voxel robots evolved with AFPO (30
survivors), paired seeds across three conditions:

* ``evo``: one size and one phase per voxel;
* ``evo-devo``: start and end size and phase per voxel, interpolated within
  the 10 s of each episode;
* ``devo-evo``: the evo genotype, and the voxels' mass develops linearly
  across generations from 0.25 of adult to adult over the first half of the run
  (the paper: over 2000 of 10 000 generations), parents re-evaluated.

The paper runs 30 seeds x 10 000 generations.  The default here (8 seeds x
400 generations, development 200) took 85 minutes on this project's 2-core machine
with the voxel model before issue 12's corrections.  Runs
resume if interrupted; run again once finished to redraw the figures.
Writes the median fitness with its 95 % bootstrapped CI (20 000 resamples),
the per-run trajectories split into shuffling (< 30 body lengths) and
rolling (> 30), and report.md to docs/voxel/.
"""

import argparse
from pathlib import Path

from agents.analysis import voxel_report
from agents.experiment import condition_tasks, parse_seeds
from agents.executors import run_many

ENV = "DevoEvo/VoxelGait-v0"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1-8")
    parser.add_argument("--generations", type=int, default=400)
    parser.add_argument("--development", type=int, default=None,
                        help="generations over which mass develops (default: half the run)")
    parser.add_argument("--start-mass", type=float, default=0.25, help="the paper also studies 0.1 and 0.5")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--executor", default="local")
    parser.add_argument("--runs", default="runs/voxel")
    parser.add_argument("--report", default="docs/voxel")
    args = parser.parse_args()

    development = args.generations // 2 if args.development is None else args.development
    # evo and evo-devo are deterministic and do not develop: survivors keep their fitness
    devo_evo = "devo-evo" if args.start_mass == 0.25 else f"devo-evo-{args.start_mass:g}"
    conditions = {"evo": ("evo", "adult", False),
                  "evo-devo": ("evo-devo", "adult", False),
                  # the paper's 3D devo-evo: "The mass then increases linearly with each generation"
                  devo_evo: ("evo", f"linear-mass:{args.start_mass}@{development}", True)}
    by_condition = {}
    for name, (encoding, schedule, reevaluate) in conditions.items():
        by_condition[name] = condition_tasks(Path(args.runs) / name, schedule, args.generations,
                                             parse_seeds(args.seeds), 30, optimizer="afpo", checkpoint_every=25,
                                             condition=name, optimizer_kwargs={"reevaluate": reevaluate},
                                             env_id=ENV, encoding=encoding)
    # seed by seed, so that a run cut short still holds paired seeds
    tasks = [task for seed_tasks in zip(*by_condition.values()) for task in seed_tasks]
    run_many(tasks, executor=args.executor, workers=args.workers)
    path = voxel_report([Path(args.runs) / name for name in conditions], args.report,
                        development_end=development, reference=devo_evo)
    print(f"report: {path}")


if __name__ == "__main__":
    main()
