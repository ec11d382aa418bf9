"""CMA-ES and the paper's (mu + lambda) ES on the same paired seeds, with development.

    python examples/cma_vs_es.py [--generations 40] [--seeds 1-2] [--workers 2]

Both optimisers get 20 evaluations per generation and the muscle-model
schedule; the runner gives them the same records, resume and report.
"""

import argparse
from pathlib import Path

from agents.analysis import report
from agents.experiment import condition_tasks, parse_seeds
from agents.executors import run_many


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=40)
    parser.add_argument("--seeds", default="1-2")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="runs/cma_vs_es")
    args = parser.parse_args()

    schedule = f"muscle:0.5@{args.generations // 2}"
    tasks = []
    for optimizer in ("mu-lambda", "cma"):
        tasks += condition_tasks(Path(args.out) / optimizer, schedule, args.generations, parse_seeds(args.seeds),
                                 "5+15", optimizer=optimizer, checkpoint_every=10)
    run_many(tasks, workers=args.workers)
    print(f"report: {report([Path(args.out) / 'mu-lambda', Path(args.out) / 'cma'], Path(args.out) / 'report')}")


if __name__ == "__main__":
    main()
