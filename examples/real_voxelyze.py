"""Run evolved gaits of voxelyze-model runs in the real Voxelyze, and compare its distances with ours.

    git clone https://github.com/skriegman/how-devo-can-guide-evo ~/how-devo-can-guide-evo
    python examples/real_voxelyze.py --source ~/how-devo-can-guide-evo runs/voxelyze/adult runs/voxelyze/mass0.1

For each run of each condition folder: its champion (or, with ``--last-generation``, every
evaluation of its last recorded generation) is written as a VXA file by evosoro's own
``write_voxelyze_file`` with the settings of Kriegman's ``Evo.py`` or ``Evo_Devo.py`` (density
scaled by the mass the gait was evaluated at), simulated by Voxelyze built from that repository, and its ``finalDistY`` / 4 (in full
precision) set beside the fitness our port recorded (``devoevo_gym.benchmarks.real_voxelyze``).
Needs g++ and make.
"""

import argparse
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from agents import migrations
from agents.analysis.voxel import voxel_champions
from agents.records import load_records
from devoevo_gym.benchmarks.real_voxelyze import DEFAULT_BUILD_DIR, build, final_dist_y, write_vxa
from devoevo_gym.registry import registered_kwargs


def gaits(condition_dir, last_generation: bool):
    """(seed, generation, recorded fitness, turns, genotype as the env saw it, mass, encoding) of the
    runs' gaits."""
    runs = [migrations.read_config(run)[0]["run"] for run in sorted(Path(condition_dir).glob("seed_*"))]
    kwargs = [{**registered_kwargs(run["env_id"]), **run["env_kwargs"]} for run in runs]
    encodings = {k.get("encoding", "evo") for k in kwargs}
    if not runs or any(k.get("model", "lattice") != "voxelyze" for k in kwargs) or len(encodings) != 1:
        raise SystemExit(f"{condition_dir}: not a folder of runs on model='voxelyze' of one encoding")
    encoding = encodings.pop()
    frame = load_records(condition_dir)
    if last_generation:
        last = frame[frame.generation == frame.groupby("seed").generation.transform("max")]
        rows = [row for _, row in last.iterrows()]
    else:
        rows = []
        for champion in voxel_champions(frame).itertuples():
            run = frame[(frame.seed == champion.seed) & (frame.generation == champion.champion_generation)]
            rows.append(run[run.fitness == champion.fitness].iloc[0])
    for row in rows:
        genotype = np.asarray(row.genotype, np.float32).astype(np.float64)      # float32, as the env saw it
        yield (int(row.seed), int(row.generation), float(row.fitness), float(row.revolutions), genotype,
               float(row.mass), encoding)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="+", help="condition folders of runs on model='voxelyze'")
    parser.add_argument("--source", type=Path, required=True, help="a checkout of skriegman/how-devo-can-guide-evo")
    parser.add_argument("--build-dir", type=Path, default=DEFAULT_BUILD_DIR)
    parser.add_argument("--last-generation", action="store_true",
                        help="every evaluation of each run's last recorded generation, not only its champion")
    parser.add_argument("--jobs", type=int, default=2, help="Voxelyze processes at once")
    args = parser.parse_args()
    source = args.source.resolve()
    try:
        driver = build(source, args.build_dir)
    except FileNotFoundError as exc:
        raise SystemExit(str(exc)) from None
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(args.jobs) as pool:
        folder = Path(tmp)
        for d in args.dirs:
            todo = list(gaits(d, args.last_generation))
            vxas = [write_vxa(source, folder, i, *g[4:]) for i, g in enumerate(todo)]
            theirs = np.array(list(pool.map(lambda vxa: final_dist_y(driver, vxa), vxas))) / 4.0
            ours = np.array([g[2] for g in todo])
            for (seed, generation, fitness, turns, *_), real in zip(todo, theirs):
                print(f"{Path(d).name} seed {seed} generation {generation}: ours {fitness:.5f} body lengths "
                      f"({turns:.1f} turns), Voxelyze {real:.5f}")
            worst = np.abs(theirs - ours)
            print(f"{d}: {len(todo)} gaits; |Voxelyze - ours| at most {worst.max():.2e} body lengths, "
                  f"relative {np.max(worst / np.maximum(np.abs(ours), 1e-12)):.2e}")
            shutil.rmtree(folder / "voxelyzeFiles")      # the next folder's gaits reuse the identifiers


if __name__ == "__main__":
    main()
