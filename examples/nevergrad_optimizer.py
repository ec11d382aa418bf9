"""A nevergrad optimiser in the runner, through the ask/tell adapter.

    pip install nevergrad
    python examples/nevergrad_optimizer.py [--optimizer TwoPointsDE] [--generations 30]

From the command line the same is
``devoevo evolve --optimizer agents.adapters:NevergradOptimizer ...``.
"""

import argparse

from agents.records import load_records
from agents.runner import RunConfig, run_evolution


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--optimizer", default="TwoPointsDE", help="a nevergrad registry name")
    parser.add_argument("--generations", type=int, default=30)
    parser.add_argument("--out", default="runs/nevergrad/seed_0001")
    args = parser.parse_args()

    config = RunConfig(seed=1, generations=args.generations, schedule="adult",
                       optimizer="agents.adapters:NevergradOptimizer",
                       optimizer_kwargs={"optimizer": args.optimizer, "population": 20}, checkpoint_every=10)
    records = load_records(run_evolution(config, args.out))
    best = records.groupby("generation").fitness.max()
    print(f"{args.optimizer}: best fitness {best.iloc[0]:.1f} m (generation 1) -> {best.iloc[-1]:.1f} m "
          f"(generation {best.index[-1]})")


if __name__ == "__main__":
    main()
