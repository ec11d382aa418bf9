"""Runner speed: overhead per generation, scaling with workers and Ray, projections.

    python -m devoevo_gym.benchmarks.runner

All figures are measured in this run; the projection for the paper's main
experiment (2 conditions x 100 runs x 4000 generations x 20 evaluations)
uses the measured throughput with 2 workers.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from agents.executors import run_many
from agents.records import LOG
from agents.runner import RunConfig, run_evolution

PROG = "python -m devoevo_gym.benchmarks.runner"


def overhead(tmp: Path, generations: int = 12) -> dict:
    """Share of a generation's wall time spent outside the batched evaluation."""
    config = RunConfig(seed=1, generations=generations, checkpoint_every=4)
    run_evolution(RunConfig(seed=99, generations=1), tmp / "warmup")
    start = time.perf_counter()
    run_evolution(config, tmp / "overhead")
    wall = time.perf_counter() - start
    log = [json.loads(line) for line in (tmp / "overhead" / LOG).read_text().splitlines()]
    evaluation = log[-1]["evaluation_s"]
    return {"wall_s": wall, "evaluation_s": evaluation, "overhead": (wall - evaluation) / evaluation,
            "evaluations_per_s": log[-1]["evaluations"] / wall}


def throughput(tmp: Path, name: str, executor: str, workers: int, runs: int = 4, generations: int = 6) -> dict:
    tasks = [(RunConfig(seed=s, generations=generations), tmp / name / f"seed_{s:04d}") for s in range(1, runs + 1)]
    start = time.perf_counter()
    run_many(tasks, executor=executor, workers=workers, quiet=True)
    wall = time.perf_counter() - start
    return {"wall_s": wall, "generations_per_hour": runs * generations / wall * 3600,
            "evaluations_per_s": runs * generations * 20 / wall}


def main(argv=None):
    argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0]).parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="devoevo-bench-"))
    try:
        o = overhead(tmp)
        print("devoevo-gym runner benchmark (population 5+15 = 20, 60 s episodes)")
        print(f"runner overhead: {o['overhead']:.1%} of the evaluation time "
              f"(records and checkpoints every 4 generations included; {o['evaluations_per_s']:.1f} evals/s)")
        rows = [("local, 1 worker (in-process)", "local", 1), ("local, 2 workers (process pool)", "local", 2),
                ("Ray, local cluster, 2 CPUs", "ray", 2)]
        results, ray = {}, None
        print(f"{'executor':34s} {'wall s':>8s} {'gen/hour':>10s} {'evals/s':>8s} {'speed-up':>9s}")
        for label, executor, workers in rows:
            if executor == "ray":
                # started after the local measurements: an idle Ray cluster still takes CPU
                try:
                    import ray
                except ImportError:
                    print("Ray not installed: pip install 'devoevo-gym[ray]'")
                    break
                start = time.perf_counter()
                ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _node_ip_address="127.0.0.1")
                print(f"  (Ray local cluster start-up: {time.perf_counter() - start:.1f} s, not counted)")
            r = throughput(tmp, label.split()[0] + str(workers), executor, workers)
            results[label] = r
            base = results[rows[0][0]]["wall_s"]
            print(f"{label:34s} {r['wall_s']:8.1f} {r['generations_per_hour']:10.0f} "
                  f"{r['evaluations_per_s']:8.1f} {base / r['wall_s']:8.2f}x")
        if ray is not None:
            ray.shutdown()
        print("(wall times include starting the worker processes, ~1.5 s each)")
        best = max(r["evaluations_per_s"] for r in results.values())
        evaluations = 2 * 100 * 4000 * 20
        print(f"paper's main experiment ({evaluations:,} evaluations) at {best:.1f} evals/s on this machine: "
              f"{evaluations / best / 86400:.1f} days")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
