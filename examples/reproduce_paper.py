"""A scaled reproduction of the paper's main result, with its figures.

    python examples/reproduce_paper.py [--seeds 1-8] [--generations 200] [--workers 2] [--solver paper]

Adult evolution vs. the developmental muscle model (size 0.5 -> 1, stiffness
s^2, mass s^3) with the paper's fast-development setting (population 2 + 5,
Figure 7C), development over the first half of the run, paired seeds, on the
converged solver.  The paper runs 100 seeds x 4000 generations (development
2000, population 5+15); this default took 21 minutes on 2 busy cores.  Runs
resume if interrupted.  Writes the report (figures and report.md) to
docs/reproduction/.
"""

import argparse
from pathlib import Path

from agents.analysis import report
from agents.experiment import condition_tasks, parse_seeds
from agents.executors import run_many


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1-8")
    parser.add_argument("--generations", type=int, default=200)
    parser.add_argument("--population", default="2+5")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--executor", default="local")
    parser.add_argument("--runs", default="runs/reproduction")
    parser.add_argument("--report", default="docs/reproduction")
    parser.add_argument("--solver", default=None, help="physics solver (default: converged; paper: the literal setting)")
    args = parser.parse_args()

    length = args.generations // 2
    conditions = {"adult": "adult", "muscle0.5": f"muscle:0.5@{length}"}
    tasks = []
    for name, schedule in conditions.items():
        tasks += condition_tasks(Path(args.runs) / name, schedule, args.generations, parse_seeds(args.seeds),
                                 args.population, checkpoint_every=50, condition=name, solver=args.solver)
    run_many(tasks, executor=args.executor, workers=args.workers)
    path = report([Path(args.runs) / name for name in conditions], args.report)
    print(f"report: {path}")


if __name__ == "__main__":
    main()
