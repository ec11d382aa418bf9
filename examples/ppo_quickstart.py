"""PPO on the closed-loop starfish in a few minutes: train, evaluate, film.

    python examples/ppo_quickstart.py [--timesteps 50000] [--out runs/ppo_quickstart]

The same with the command line: ``devoevo rl train ...`` and ``devoevo rl eval ... --video``.
"""

import argparse
from pathlib import Path

from agents.rl.sb3 import evaluate, train


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=50_000)
    parser.add_argument("--schedule", default="adult", help="e.g. muscle:0.5@10 to develop while training")
    parser.add_argument("--out", default="runs/ppo_quickstart")
    args = parser.parse_args()

    run = train(args.out, algo="ppo", timesteps=args.timesteps, num_envs=8, schedule=args.schedule)
    result = evaluate(run, episodes=2, video=Path(args.out) / "ppo.mp4")
    print(f"distance {result['distance']:.2f} m, rolled in {result['rolled']}/2 episodes; "
          f"video {Path(args.out) / 'ppo.mp4'}; TensorBoard logs in {run / 'tb'}")


if __name__ == "__main__":
    main()
