"""Engine speed: our batched kernel vs pymunk and Box2D, measured in one run.

    python -m benchmarks.engine            # everything (about a minute)
    python -m benchmarks.engine --no-peers # our engine only

Prints CPU ms per full 60 s starfish evaluation (12 000 steps) at batch sizes
1, 20 and 64, evaluations per second per core, spring updates per second, a
10.5 s voxel-robot evaluation at batch 30, the
start-up time of a fresh process (numba's on-disk cache), and each peer at its
converged setting and at one substep, as ratios against our batch-20 figure.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np

from devoevo_gym.envs.starfish import make_world, run_gaits
from devoevo_gym.morphology import Morphology
from devoevo_gym.robots import starfish as sf

AUTHORS_ENGINE_S = 0.39   # the authors' C++ engine, one episode, measured on this machine class


def ours(batch: int, repeats: int = 1, seed: int = 0) -> dict:
    """CPU seconds per evaluation of our engine at a batch size."""
    rng = np.random.default_rng(seed)
    genotypes = rng.random((batch, sf.N_GENES))
    run_gaits(make_world([Morphology()] * batch, rng.integers(0, 2**63, batch)), genotypes)  # warm-up
    best = float("inf")
    for _ in range(repeats):
        world = make_world([Morphology()] * batch, rng.integers(0, 2**63, batch))
        start = time.process_time()
        run_gaits(world, genotypes)
        best = min(best, time.process_time() - start)
    per_eval = best / batch
    updates = len(sf.SPRINGS) * world.iterations * sf.EPISODE_STEPS * batch / best
    return {"s_per_eval": per_eval, "evals_per_s": 1 / per_eval, "spring_updates_per_s": updates}


def voxel(batch: int = 30, repeats: int = 1, seed: int = 0) -> dict:
    """CPU seconds per 10.5 s voxel-robot evaluation (5 250 steps of 2 ms, 48 voxels)."""
    from devoevo_gym.envs.voxel import EPISODE_STEPS, make_world as voxel_world, run_voxel_gaits
    from devoevo_gym.robots import voxel as vx

    genes = vx.decode(np.random.default_rng(seed).random((batch, vx.n_genes("evo"))))
    run_voxel_gaits(voxel_world([Morphology()] * batch, genes["size_start"]), genes)          # warm-up
    best = float("inf")
    for _ in range(repeats):
        world = voxel_world([Morphology()] * batch, genes["size_start"])
        start = time.process_time()
        run_voxel_gaits(world, genes)
        best = min(best, time.process_time() - start)
    n_voxels = world.pos.shape[1]
    return {"s_per_eval": best / batch, "voxel_steps_per_s": EPISODE_STEPS * n_voxels * batch / best,
            "springs": len(world.spring_a), "steps": EPISODE_STEPS}


def startup_seconds() -> float:
    """Wall time for a fresh process to import the package and finish one evaluation."""
    code = ("import numpy as np, gymnasium as gym, devoevo_gym\n"
            "env = gym.make('DevoEvo/StarfishGait-v0'); env.reset(seed=0)\n"
            "env.step(np.full(24, 0.5, dtype=np.float32))\n")
    subprocess.run([sys.executable, "-c", code], check=True)       # make sure the cache is warm
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True)
    return time.perf_counter() - start


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-peers", action="store_true", help="skip pymunk and Box2D")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)

    print("devoevo-gym engine benchmark: one 60 s starfish evaluation = 12 000 steps, 5 iterations")
    print(f"{'engine':38s} {'ms CPU/eval':>12s} {'evals/s/core':>13s} {'spring upd/s':>13s} {'vs ours@20':>11s}")
    results = {b: ours(b, args.repeats) for b in (1, 20, 64)}
    reference = results[20]["s_per_eval"]
    for b, r in results.items():
        print(f"{'devoevo-gym, batch ' + str(b):38s} {r['s_per_eval'] * 1e3:12.2f} {r['evals_per_s']:13.1f} "
              f"{r['spring_updates_per_s']:13.3g} {r['s_per_eval'] / reference:10.2f}x")
    print(f"{'authors C++ engine (reported)':38s} {AUTHORS_ENGINE_S * 1e3:12.0f} {1 / AUTHORS_ENGINE_S:13.1f} "
          f"{'':13s} {AUTHORS_ENGINE_S / reference:10.1f}x")

    v = voxel(30, 1)
    print(f"{'voxel robot 4x4x3, batch 30':38s} {v['s_per_eval'] * 1e3:12.2f} {1 / v['s_per_eval']:13.1f} "
          f"{'':13s} {v['s_per_eval'] / reference:10.2f}x   {v['voxel_steps_per_s']:.3g} voxel-steps/s "
          f"({v['springs']} springs, {v['steps']} steps vs the starfish's {len(sf.SPRINGS)} and {sf.EPISODE_STEPS})")

    if not args.no_peers:
        from benchmarks import peers

        genotype = np.random.default_rng(0).random((1, sf.N_GENES))
        settings = [("pymunk", peers.run_pymunk, 3, "converged"), ("pymunk", peers.run_pymunk, 1, ""),
                    ("Box2D", peers.run_box2d, 6, "converged"), ("Box2D", peers.run_box2d, 1, "")]
        for name, run, substeps, note in settings:
            try:
                start = time.process_time()
                r = run(genotype, substeps=substeps)
                elapsed = time.process_time() - start
            except ImportError as exc:
                print(f"{name}: not installed ({exc}); pip install 'devoevo-gym[bench]'")
                continue
            state = (f"rigid strain {r['max_rigid_strain']:.1%}" if r["finite"] else "blew up (NaN)")
            label = f"{name}, {substeps} substep{'s' if substeps > 1 else ''}" + (f" ({note})" if note else "")
            print(f"{label:38s} {elapsed * 1e3:12.0f} {1 / elapsed:13.2f} {'':13s} "
                  f"{elapsed / reference:10.0f}x   {state}")

    print(f"fresh process, import + first evaluation (numba cache warm): {startup_seconds():.1f} s")


if __name__ == "__main__":
    main()
