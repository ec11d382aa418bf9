"""PPO on the closed-loop starfish: adult morphology vs. development as a curriculum.

    python examples/rl_curriculum.py [--seeds 3] [--timesteps 60000] [--out runs/rl]

Each seed trains PPO twice: on the adult robot throughout, and on a robot that
develops (muscle model, size 0.5 -> 1) during the first half of training.
Both are then evaluated on the adult robot.  Prints a table and writes a
figure; the numbers are what they are at this small scale.
"""

import argparse
from pathlib import Path

import numpy as np

from agents.rl.sb3 import evaluate, train


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--timesteps", type=int, default=60_000)
    parser.add_argument("--schedule", default="muscle:0.5@10")
    parser.add_argument("--out", default="runs/rl")
    args = parser.parse_args()

    results = {"adult": [], args.schedule: []}
    for seed in range(args.seeds):
        for schedule in results:
            run = Path(args.out) / schedule.replace(":", "").replace("@", "_") / f"seed_{seed}"
            if not (run / "policy.npz").exists():
                train(run, timesteps=args.timesteps, schedule=schedule, seed=seed)
            r = evaluate(run, episodes=3)
            results[schedule].append(r["distance"])
            print(f"seed {seed} {schedule:16s} adult-robot distance {r['distance']:8.2f} m")
    print(f"\n{'condition':18s} {'mean distance (m)':>18s}  per seed")
    for schedule, d in results.items():
        print(f"{schedule:18s} {np.mean(d):18.2f}  {', '.join(f'{x:.1f}' for x in d)}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.5, 3.5))
    for i, (schedule, d) in enumerate(results.items()):
        ax.bar(i, np.mean(d), color="C%d" % i, alpha=0.6)
        ax.scatter(np.full(len(d), i), d, color="k", zorder=3)
    ax.set_xticks(range(len(results)), list(results))
    ax.set_ylabel("distance on the adult robot (m)")
    ax.set_title(f"PPO, {args.timesteps} steps, {args.seeds} seeds")
    fig.tight_layout()
    out = Path(args.out) / "rl_curriculum.png"
    fig.savefig(out, dpi=120)
    print(f"figure: {out}")


if __name__ == "__main__":
    main()
