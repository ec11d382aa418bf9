"""Evaluate a generation of random gaits in one batched call; film the best.

    python examples/random_gaits.py [--num 20] [--out out/best_gait.mp4]
"""

import argparse
import time

import gymnasium as gym
import numpy as np

import devoevo_gym  # noqa: F401  (registers DevoEvo/...)
from devoevo_gym.rendering import record_gait


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num", type=int, default=20, help="gaits to evaluate")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="out/best_gait.mp4", help=".mp4 or .gif")
    args = parser.parse_args()

    vec = gym.make_vec("DevoEvo/StarfishGait-v0", num_envs=args.num)
    vec.reset(seed=args.seed)
    genotypes = np.random.default_rng(args.seed).random((args.num, 24)).astype(np.float32)
    start = time.perf_counter()
    _, fitness, _, _, info = vec.step(genotypes)
    elapsed = time.perf_counter() - start
    print(f"{args.num} gaits x 60 s simulated in {elapsed:.2f} s "
          f"({elapsed / args.num * 1e3:.1f} ms per evaluation, compilation included on a first run)")
    for rank, i in enumerate(np.argsort(fitness)[::-1][:5], 1):
        print(f"  #{rank}: gait {i:3d}  distance {fitness[i]:8.2f} m  revolutions {info['revolutions'][i]:+.2f}")
    best = int(np.argmax(fitness))
    record_gait(genotypes[best], args.out, seed=args.seed + best)
    print(f"video of the best gait: {args.out}")


if __name__ == "__main__":
    main()
