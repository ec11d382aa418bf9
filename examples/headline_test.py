"""The pre-registered test of the paper's headline at 40 paired seeds (docs/science.md, "The headline
at 40 paired seeds: the test, fixed before the runs").

    python examples/headline_test.py runs/science            # after examples/science_headline.toml

Final fitness at generation 1000 (the mean of the ten best of generations 951-1000) of ``adult``
and ``muscle0.5``, seed by seed: from the run folders where they are on this machine, else, for
seeds 1-20, from the committed per-run values of docs/science/figure3/final_fitness.csv (the runs
are deterministic: a rerun gives the same values).  Then

* primary: the paired Wilcoxon signed-rank test (two-sided) on all 40 pairs, significant only
  below the nominal p of O'Brien-Fleming's second look at an overall 0.01 (0.0099; the first
  look, seeds 1-20, gave p = 0.017 against its 0.00026);
* replication: the same test on seeds 21-40 alone, at 0.01.

Until all 40 pairs have reached generation 1000 it prints only how many have: looking at the
p-value part-way would be a third look that the threshold does not allow for.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd
from scipy import stats

from agents.analysis import final_fitness
from agents.analysis.paper import as_of
from agents.analysis.statistics import ALPHA, obrien_fleming, paired_test, paired_values
from agents.records import load_records

GENERATION = 1000
SEEDS = range(1, 41)
CONDITIONS = ("adult", "muscle0.5")
COMMITTED = Path(__file__).resolve().parents[1] / "docs" / "science" / "figure3" / "final_fitness.csv"


def per_run_finals(study: Path) -> tuple[pd.DataFrame, dict]:
    """``condition, seed, final`` of every run that has reached generation 1000, and where each came from."""
    frames, sources = [], {}
    loaded = []
    for folder in (study / c for c in CONDITIONS if (study / c).is_dir()):
        try:
            loaded.append(load_records(folder))
        except FileNotFoundError:                   # no records yet
            pass
    try:
        frame = as_of(pd.concat(loaded, ignore_index=True), GENERATION)[0] if loaded else None
    except ValueError:                              # no run at generation 1000 yet
        frame = None
    if frame is not None:
        measured = final_fitness(frame)[["condition", "seed", "final"]]
        frames.append(measured)
        sources.update({(c, int(s)): "run folder" for c, s in measured[["condition", "seed"]].itertuples(index=False)})
    committed = pd.read_csv(COMMITTED)[["condition", "seed", "final"]]
    committed = committed[committed.condition.isin(CONDITIONS) & committed.seed.le(20)]
    fresh = [(c, int(s)) not in sources for c, s in committed[["condition", "seed"]].itertuples(index=False)]
    frames.append(committed[fresh])
    sources.update({(c, int(s)): "committed" for c, s in committed[fresh][["condition", "seed"]].itertuples(index=False)})
    return pd.concat(frames, ignore_index=True), sources


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", type=Path, help="the experiment folder holding adult/ and muscle0.5/")
    args = parser.parse_args(argv)
    table, sources = per_run_finals(args.study)
    complete = [s for s in SEEDS if all(((c, s) in sources) for c in CONDITIONS)]
    print(f"pairs at generation {GENERATION}: {len(complete)} of {len(SEEDS)} "
          f"({sum(v == 'committed' for v in sources.values())} values from {COMMITTED.name}, "
          f"{sum(v == 'run folder' for v in sources.values())} from run folders)")
    if len(complete) < len(SEEDS):
        print("not all 40 pairs are done: the test is made once, when they are")
        return 1
    bound = obrien_fleming(2, ALPHA)[1]
    threshold = 2 * stats.norm.sf(bound)
    for label, seeds, level in (("all 40 pairs (primary)", SEEDS, threshold), ("seeds 21-40 (replication)",
                                                                               range(21, 41), ALPHA)):
        part = table[table.seed.isin(list(seeds))]
        a, b = paired_values(part, *CONDITIONS)
        test = paired_test(a, b)
        verdict = "significant" if test["wilcoxon_p"] < level else "not significant"
        print(f"{label}: muscle0.5 above adult in {test['higher']} of {test['n']} pairs, mean difference "
              f"{test['mean_difference']:+.1f} m, paired Wilcoxon p = {test['wilcoxon_p']:.3g}: {verdict} at "
              f"{level:.4g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
