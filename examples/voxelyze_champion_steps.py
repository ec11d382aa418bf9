"""Are evolved champions converged at Voxelyze's step?  Each run's champion again at half and
twice the step (the port's references are the same model at finer steps).

    python examples/voxelyze_champion_steps.py runs/voxelyze/adult runs/voxelyze/mass0.1

For each condition folder (voxel runs on ``model="voxelyze"``): the champions' distances (body
lengths) and turns at 0.5x, 1x and 2x Voxelyze's step, and the median and largest relative
change against 1x.  The 1x distances must equal the recorded fitness bit for bit (the same
genes, as float32, as the env saw them; another batch).
"""

import argparse
from pathlib import Path

import numpy as np

from agents import migrations
from agents.analysis.voxel import voxel_champions
from agents.records import load_records
from devoevo_gym import Morphology
from devoevo_gym.physics import voxelyze as vz
from devoevo_gym.registry import registered_kwargs
from devoevo_gym.robots import voxel as vx

FACTORS = (0.5, 1.0, 2.0)


def champion_steps(condition_dir) -> dict:
    frame = load_records(condition_dir)
    runs = [migrations.read_config(run)[0]["run"] for run in sorted(Path(condition_dir).glob("seed_*"))]
    # the env's registered kwargs count (VoxelGait-v1 is the port without saying so)
    models = tuple(sorted({{**registered_kwargs(run["env_id"]), **run["env_kwargs"]}.get("model", "lattice")
                           for run in runs}))
    genotypes, recorded, morphologies = [], [], set()
    for row in voxel_champions(frame).itertuples():
        run = frame[(frame.seed == row.seed) & (frame.generation == row.champion_generation)]
        best = run[run.fitness == row.fitness].iloc[0]           # the champion voxel_champions chose
        genotypes.append(np.asarray(best.genotype, np.float32).astype(np.float64))
        recorded.append(best.fitness)
        morphologies.add(Morphology(best["size"], best["stiffness"], best["mass"], best["gravity"]))
    if len(morphologies) != 1:
        raise ValueError(f"{condition_dir}: champions of several morphologies {sorted(map(str, morphologies))}")
    genes = vx.decode(np.array(genotypes))
    params = vx.voxelyze_params(morphologies.pop())
    order = vz.from_lattice_order
    out = {f: vz.run_evo_gaits(order(genes["size_start"]).T, order(genes["phase_start"]).T, params=params,
                               dt=params.dt() * f) for f in FACTORS}
    return {"recorded": np.array(recorded), "runs": out, "model": models}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="+", help="condition folders of evo runs on model='voxelyze'")
    args = parser.parse_args()
    for d in args.dirs:
        r = champion_steps(d)
        if r["model"] != ("voxelyze",):
            raise SystemExit(f"{d}: not runs of model='voxelyze' ({r['model']})")
        base = r["runs"][1.0]["distance"]
        print(f"{d}: recorded fitness reproduced bit for bit: {np.array_equal(base, r['recorded'])}")
        for f in FACTORS:
            run = r["runs"][f]
            change = np.abs(run["distance"] - base) / np.abs(base)
            print(f"  {f:g} x step: distance {np.round(run['distance'], 2)}, turns {np.round(run['revolutions'], 1)}"
                  + ("" if f == 1.0 else f"; relative change median {np.median(change):.3f}, max {change.max():.3f}"))


if __name__ == "__main__":
    main()
