"""What a generation of development costs a survivor, at our rate and at the paper's.

    python examples/development_rate.py runs/voxel-paper/devo-evo

devo-evo re-evaluates its survivors while the mass rises.  The scaled experiment
(examples/voxel_paper.toml) raises it over 120 generations, 0.75/119 a generation; the
paper over 2000, 0.75/2000: 17 times less.  For survivors drawn from every run's
development (up to ``--per-band`` in each band of the fitness they had the generation before,
seeded), this evaluates the same genes three ways:

  * at the mass they were evaluated at (it must give their recorded fitness, bit for bit);
  * one generation of ours later: the recorded re-evaluation;
  * one generation of the paper's later: the mass plus 0.75/2000.

and prints, by band, the median ratio of the later distance to the earlier one and the share
that keeps at least 90 %, and tests over the runs whether the paper's rate costs less.
Evaluations are deterministic, so a ratio below one is what the mass change alone costs a
gait.  Survivors that had moved less than a body length (``--least``) are left out: a ratio
to a distance near zero says nothing.
"""

import argparse

import numpy as np
from scipy import stats

from agents.records import load_records
from devoevo_gym import Morphology
from devoevo_gym.robots import voxel as vx

PAPER_STEP = 0.75 / 2000            # the paper: mass 0.25 -> 1 over 2000 generations
EDGES = (10, 30, 65, np.inf)        # body lengths; 30 and 65 are the paper's classes


def reevaluations(frame):
    """Each survivor re-evaluated during development, with its fitness the generation before."""
    before = frame[["seed", "generation", "member", "fitness", "mass"]].rename(
        columns={"fitness": "fitness_before", "mass": "mass_before"})
    before = before.assign(generation=before.generation + 1)
    pairs = frame.merge(before, on=["seed", "generation", "member"])
    return pairs[pairs.mass > pairs.mass_before]


def morphology(row, mass):
    return Morphology(row["size"], row["stiffness"], mass, row["gravity"])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("condition", help="a devo-evo condition folder (voxel runs)")
    parser.add_argument("--per-band", type=int, default=60, help="survivors drawn from each band")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draw")
    parser.add_argument("--least", type=float, default=1.0,
                        help="leave out survivors that had moved less (body lengths; default 1)")
    args = parser.parse_args(argv)
    if not args.least < EDGES[0]:
        parser.error(f"--least must be below {EDGES[0]} body lengths, the first band's top")

    pairs = reevaluations(load_records(args.condition))
    if pairs.empty:
        raise SystemExit(f"{args.condition}: no re-evaluations during development")
    steps = (pairs.mass - pairs.mass_before).unique()
    print(f"{args.condition}: {len(pairs)} re-evaluations in development over {pairs.seed.nunique()} runs; "
          f"our step {steps.min():.5f}-{steps.max():.5f} of the adult mass, the paper's {PAPER_STEP:.5f}")
    bands = (args.least, *EDGES)
    band = np.digitize(pairs.fitness_before, bands) - 1        # -1: below --least
    if np.all(band < 0):
        raise SystemExit(f"{args.condition}: no survivor had moved {args.least:g} body lengths before a re-evaluation")
    rng = np.random.default_rng(args.seed)
    rows = []
    for b in range(len(bands) - 1):
        members = np.flatnonzero(band == b)
        rows.extend(rng.choice(members, min(args.per_band, len(members)), replace=False))
    chosen = np.sort(rows)
    sample = pairs.iloc[chosen]
    genes = vx.decode(np.array([np.asarray(g, np.float32).astype(np.float64) for g in sample.genotype]))

    def distances(masses):
        morph = [morphology(row, m) for (_, row), m in zip(sample.iterrows(), masses)]
        return vx.run_voxelyze_gaits(morph, genes).fitness

    before = distances(sample.mass_before)
    if not np.array_equal(before, sample.fitness_before.to_numpy()):
        raise SystemExit("the earlier evaluations do not reproduce the recorded fitness")
    ours = sample.fitness.to_numpy()
    paper = distances(sample.mass_before + PAPER_STEP)
    sample_band = band[chosen]
    print("earlier evaluations reproduce the recorded fitness bit for bit")
    print(f"{'fitness before (BL)':>20} {'n':>4} {'of':>5} {'runs':>5}   {'ours: median ratio, keep 90 %':>30}"
          f"   {'paper: median ratio, keep 90 %':>30}   {'runs ahead at the paper rate, p':>32}")
    for b in range(len(bands) - 1):
        lanes = sample_band == b
        if not lanes.any():
            continue
        ratios = [later[lanes] / before[lanes] for later in (ours, paper)]
        cells = [f"{np.median(r):>19.3f} {np.mean(r >= 0.9):>10.0%}" for r in ratios]
        # survivors of one run share lineages: the run is the unit of the test
        seeds = sample.seed.to_numpy()[lanes]
        by_run = np.array([[np.median(r[seeds == s]) for r in ratios] for s in np.unique(seeds)])
        gain = by_run[:, 1] - by_run[:, 0]
        test = stats.wilcoxon(gain).pvalue if np.any(gain != 0) else float("nan")
        print(f"{f'{bands[b]:g}-{bands[b + 1]:g}':>20} {lanes.sum():>4} {np.sum(band == b):>5} {len(by_run):>5}   "
              + "   ".join(cells) + f"   {f'{np.sum(gain > 0)} of {len(gain)}, p = {test:.3g}':>32}")
    print("ratio: the later distance over the earlier; p: two-sided Wilcoxon signed-rank test over the runs "
          "of the per-run median ratios, the paper's rate against ours")


if __name__ == "__main__":
    main()
