"""Engine speed: our batched kernel, both solvers, vs pymunk and Box2D, measured in one run.

    python -m devoevo_gym.benchmarks.engine              # everything (a few minutes)
    python -m devoevo_gym.benchmarks.engine --no-peers   # our engine only
    devoevo bench [--no-peers]                           # the same

Prints CPU ms per full 60 s starfish evaluation (12 000 control steps of 5 ms)
for the default solver at batch sizes 1, 20, 64 and 256 and for the paper's
literal setting at batch 20 (and the default at mass 1/8, whose rigid links
take 8 substeps, and on a batch of 20 different morphologies, which cannot share their
coefficients as a generation's robots do), spring updates per second, a 10.5 s voxel-robot
evaluation at batch 30 (both solvers) and on the port of Voxelyze (``model="voxelyze"``, batch 31;
with ``--voxelyze-source``, beside the real Voxelyze built from Kriegman's sources), the start-up time of a fresh process
(numba's on-disk cache), and each peer at its converged setting and at one
substep: all as ratios to the default solver at batch 20, medians of repeats.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from devoevo_gym.robots.starfish import make_world, run_gaits
from devoevo_gym.morphology import Morphology
from devoevo_gym.physics import DEFAULT_SOLVER, Solver
from devoevo_gym.robots import starfish as sf
from devoevo_gym.validation import random_voxel_genotypes

AUTHORS_ENGINE_S = 0.39   # the authors' C++ engine, one episode, measured on this machine class

PROG = "python -m devoevo_gym.benchmarks.engine"


def _median_cpu(run, repeats: int, clock=time.process_time) -> float:
    """Median time of ``repeats`` calls of ``run`` after a warm-up (CPU time unless ``clock`` says)."""
    run()                                                   # warm-up (compilation, caches)
    times = []
    for _ in range(repeats):
        start = clock()
        run()
        times.append(clock() - start)
    return statistics.median(times)


def ours(batch: int, repeats: int = 3, seed: int = 0, solver=DEFAULT_SOLVER, morphology=Morphology()) -> dict:
    """CPU seconds per evaluation of our engine at a batch size (median of ``repeats``).

    :param morphology: of every robot, or a list of ``batch`` morphologies (of one substep count).
    """
    solver = Solver.parse(solver)
    rng = np.random.default_rng(seed)
    genotypes = rng.random((batch, sf.N_GENES))
    keys = rng.integers(0, 2**63, batch)
    morphologies = list(morphology) if isinstance(morphology, (list, tuple)) else [morphology] * batch
    seconds = _median_cpu(lambda: run_gaits(make_world(morphologies, keys, solver=solver), genotypes), repeats)
    per_eval = seconds / batch
    substeps = int(make_world(morphologies[:1], keys[:1], solver=solver).lane_substeps[0])   # light robots take more
    sweeps = substeps * (1 + solver.iterations + solver.relax_iterations)
    updates = len(sf.SPRINGS) * sweeps * sf.EPISODE_STEPS / per_eval
    return {"s_per_eval": per_eval, "evals_per_s": 1 / per_eval, "spring_updates_per_s": updates}


def threads_speedup(batch: int = 64, threads: int = 2, repeats: int = 3, seed: int = 0) -> float:
    """Wall-time speed-up of one World split over ``threads`` threads, against one thread (medians)."""
    rng = np.random.default_rng(seed)
    genotypes = rng.random((batch, sf.N_GENES))
    keys = rng.integers(0, 2**63, batch)

    def wall(n):
        def run():
            world = make_world([Morphology()] * batch, keys)
            world.threads = n
            run_gaits(world, genotypes)

        return _median_cpu(run, repeats, clock=time.perf_counter)

    return wall(1) / wall(threads)


def voxel(batch: int = 30, repeats: int = 3, seed: int = 0, solver=DEFAULT_SOLVER) -> dict:
    """CPU seconds per 10.5 s voxel-robot evaluation (5 250 steps of 2 ms, 48 voxels), median of repeats."""
    from devoevo_gym.robots.voxel import EPISODE_STEPS, make_world as voxel_world, run_voxel_gaits
    from devoevo_gym.robots import voxel as vx

    genes = vx.decode(np.random.default_rng(seed).random((batch, vx.n_genes("evo"))))
    seconds = _median_cpu(lambda: run_voxel_gaits(voxel_world([Morphology()] * batch, genes["size_start"], solver),
                                                  genes), repeats)
    return {"s_per_eval": seconds / batch, "voxel_steps_per_s": EPISODE_STEPS * int(np.prod(vx.LATTICE)) * batch / seconds}


def voxelyze(batch: int = 31, repeats: int = 1, seed: int = 0, mass: float = 1.0) -> dict:
    """CPU seconds per 10.5 s evaluation of the voxel robot's ``model="voxelyze"`` (the port of
    Voxelyze: explicit steps at DtFrac 0.35, 42 149 of them at adult mass), median of repeats."""
    from devoevo_gym.robots import voxel as vx

    genes = vx.decode(random_voxel_genotypes("evo", batch, seed))
    seconds = _median_cpu(lambda: vx.run_voxelyze_gaits([Morphology(mass=mass)] * batch, genes), repeats)
    return {"s_per_eval": seconds / batch}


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
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--no-peers", action="store_true", help="skip pymunk and Box2D")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--voxelyze-source", type=Path, metavar="CHECKOUT",
                        help="also time the real Voxelyze, built from a checkout of skriegman/how-devo-can-guide-evo "
                             "(needs g++ and make)")
    parser.add_argument("--quick", action="store_true", help="batches 1 and 20, one repeat, no voxel or start-up "
                                                             "(a smoke test, not a measurement)")
    args = parser.parse_args(argv)
    if args.quick and args.voxelyze_source is not None:
        parser.error("--voxelyze-source times the voxel robots, which --quick leaves out")
    if args.voxelyze_source is not None:        # a wrong checkout fails now, not after the starfish rows
        from devoevo_gym.benchmarks import real_voxelyze

        try:
            real_voxelyze.build(args.voxelyze_source.resolve())
        except FileNotFoundError as exc:
            parser.error(str(exc))
    if args.quick:
        args.repeats, args.no_peers = 1, True
    batches = (1, 20) if args.quick else (1, 20, 64, 256)

    default = Solver.named(DEFAULT_SOLVER)
    print(f"devoevo-gym engine benchmark: one 60 s starfish evaluation = 12 000 control steps of 5 ms; "
          f"solver {DEFAULT_SOLVER!r} = {default.settings} ({default.sweeps} sweeps a step), "
          f"'paper' = {Solver.named('paper').settings} (6); CPU medians of {args.repeats}")
    print(f"{'engine':44s} {'ms CPU/eval':>12s} {'evals/s/core':>13s} {'spring upd/s':>13s} {'vs default@20':>14s}")
    rows = [(f"devoevo-gym, {DEFAULT_SOLVER}, batch {b}", ours(b, args.repeats)) for b in batches]
    rows.insert(2, ("devoevo-gym, paper, batch 20", ours(20, args.repeats, solver="paper")))
    if not args.quick:      # what developmental runs start from: 8 substeps resolve its rigid links
        rows.insert(3, (f"devoevo-gym, {DEFAULT_SOLVER}, mass 1/8, batch 20",
                        ours(20, args.repeats, morphology=Morphology(mass=0.125))))
        # a generation shares one morphology, and the kernel its coefficients; mixed batches do not
        rows.insert(4, (f"devoevo-gym, {DEFAULT_SOLVER}, 20 morphologies",
                        ours(20, args.repeats, morphology=[Morphology(stiffness=1 + i / 20) for i in range(20)])))
    reference = rows[1][1]["s_per_eval"]
    for label, r in rows:
        print(f"{label:44s} {r['s_per_eval'] * 1e3:12.2f} {r['evals_per_s']:13.1f} "
              f"{r['spring_updates_per_s']:13.3g} {r['s_per_eval'] / reference:13.2f}x")
    if not args.quick:
        print(f"{'devoevo-gym, converged, batch 64, 2 threads':44s} wall-time speed-up over 1 thread: "
              f"{threads_speedup(64, 2, args.repeats):.2f}x")
    print(f"{'authors C++ engine (reported)':44s} {AUTHORS_ENGINE_S * 1e3:12.0f} {1 / AUTHORS_ENGINE_S:13.1f} "
          f"{'':13s} {AUTHORS_ENGINE_S / reference:13.1f}x")
    for solver in () if args.quick else (DEFAULT_SOLVER, "paper"):
        v = voxel(30, args.repeats, solver=solver)
        print(f"{'voxel robot 4x4x3, ' + solver + ', batch 30':44s} {v['s_per_eval'] * 1e3:12.2f} "
              f"{1 / v['s_per_eval']:13.1f} {'':13s} {v['s_per_eval'] / reference:13.2f}x   "
              f"{v['voxel_steps_per_s']:.3g} voxel-steps/s")
    if not args.quick:          # Kriegman's own dynamics, ported (issue 26's target: 15 ms at batch 31)
        for mass in (1.0, 0.25, 0.1):      # Voxelyze's step shrinks as sqrt(mass): light robots cost more
            v = voxelyze(31, mass=mass)
            label = "voxel robot, model=voxelyze, batch 31" + ("" if mass == 1 else f", mass {mass:g}")
            print(f"{label:44s} {v['s_per_eval'] * 1e3:12.2f} {1 / v['s_per_eval']:13.1f} {'':13s} "
                  f"{v['s_per_eval'] / reference:13.2f}x")
            if args.voxelyze_source is not None:
                n = 2                       # the port's first gaits, one Voxelyze process each, in turn
                genotypes = random_voxel_genotypes("evo", 31)[:n]
                real = real_voxelyze.run_gaits(genotypes, mass, args.voxelyze_source)["cpu_s"] / n
                print(f"{'  Voxelyze 0.9 itself (g++ -O2), one gait':44s} {real * 1e3:12.2f} {1 / real:13.1f} "
                      f"{'':13s} {real / reference:13.2f}x   the port: {real / v['s_per_eval']:.1f}x less CPU")

    if not args.no_peers:
        from devoevo_gym.benchmarks import peers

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
            print(f"{label:44s} {elapsed * 1e3:12.0f} {1 / elapsed:13.2f} {'':13s} "
                  f"{elapsed / reference:13.0f}x   {state}")

    if not args.quick:
        print(f"fresh process, import + first evaluation (numba cache warm): {startup_seconds():.1f} s")


if __name__ == "__main__":
    main()
