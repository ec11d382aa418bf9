"""The pre-registered test of the paper's headline at 40 paired seeds (docs/science.md, "The headline
at 40 paired seeds: the test, fixed before the runs").

    python examples/headline_test.py runs/science            # after examples/science_headline.toml

    python examples/headline_test.py runs/science --record   # keep finished runs' values in docs/

    python examples/headline_test.py runs/science --figure docs/science/headline/pairs.png

Final fitness at generation 1000 (the mean of the ten best of generations 951-1000) of ``adult``
and ``muscle0.5``, seed by seed: from the run folders where they are on this machine, else from
the committed per-run values: seeds 1-20 in docs/science/figure3/final_fitness.csv, seeds 21-40
in docs/science/headline/final_fitness.csv.  ``--record`` adds the finished runs of seeds 21-40 to
the second file, so that a study spread over machines whose run folders do not survive keeps
them.  The runs are deterministic: where a run folder and a committed value both exist they must
agree to the last digit, and a difference is an error, not a choice.  Then

* primary: the paired Wilcoxon signed-rank test (two-sided) on all 40 pairs, significant only
  below the nominal p of O'Brien-Fleming's second look at an overall 0.01 (0.0099; the first
  look, seeds 1-20, gave p = 0.017 against its 0.00026);
* replication: the same test on seeds 21-40 alone, at 0.01.

Until all 40 pairs have reached generation 1000 it prints only how many have: looking at the
p-value part-way would be a third look that the threshold does not allow for.  ``--figure``
then draws the 40 pairs (each seed's pair, and the differences sorted).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd
from scipy import stats

from agents.analysis import figure_paired, final_fitness, save_figure
from agents.analysis.paper import as_of
from agents.analysis.statistics import ALPHA, obrien_fleming, paired_test, paired_values
from agents.records import load_records

GENERATION = 1000
SEEDS = range(1, 41)
CONDITIONS = ("adult", "muscle0.5")
DOCS = Path(__file__).resolve().parents[1] / "docs" / "science"
COMMITTED = DOCS / "figure3" / "final_fitness.csv"          # seeds 1-20, the first look
RECORDED = DOCS / "headline" / "final_fitness.csv"          # seeds 21-40, as their runs finish
COLUMNS = ["condition", "seed", "final", "rolled"]


def measured_finals(study: Path) -> pd.DataFrame:
    """``condition, seed, final, rolled`` of every run in ``study`` that has reached generation 1000."""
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
    if frame is None:
        return pd.DataFrame({"condition": pd.Series(dtype=object), "seed": pd.Series(dtype=int),
                             "final": pd.Series(dtype=float), "rolled": pd.Series(dtype=bool)})
    return final_fitness(frame)[COLUMNS].astype({"seed": int})


def committed_finals(recorded: Path) -> pd.DataFrame:
    """The committed per-run values: seeds 1-20 of the first look, and what ``--record`` kept."""
    first = pd.read_csv(COMMITTED)
    frames = [first[first.condition.isin(CONDITIONS) & first.seed.le(20)][COLUMNS]]
    if recorded.exists():
        frames.append(pd.read_csv(recorded)[COLUMNS])
    return pd.concat(frames, ignore_index=True).astype({"seed": int})


def check_agreement(measured: pd.DataFrame, committed: pd.DataFrame) -> None:
    """A run folder and a committed value of the same run must be the same number."""
    both = measured.merge(committed, on=["condition", "seed"], suffixes=("", "_committed"))
    differ = both[(both.final != both.final_committed) | (both.rolled != both.rolled_committed)]
    if len(differ):
        rows = ", ".join(f"{r.condition} seed {r.seed}: {r.final!r} against {r.final_committed!r}"
                         for r in differ.itertuples())
        raise SystemExit(f"run folders and committed values differ ({rows}): the runs are meant to be "
                         "deterministic, so this is a bug to report, not a value to choose")


def per_run_finals(study: Path, recorded: Path) -> tuple[pd.DataFrame, dict]:
    """``condition, seed, final`` of every run at generation 1000, and where each came from."""
    measured = measured_finals(study)
    committed = committed_finals(recorded)
    check_agreement(measured, committed)
    sources = {(c, int(s)): "run folder" for c, s in measured[["condition", "seed"]].itertuples(index=False)}
    fresh = [(c, int(s)) not in sources for c, s in committed[["condition", "seed"]].itertuples(index=False)]
    sources.update({(c, int(s)): "committed" for c, s in committed[fresh][["condition", "seed"]].itertuples(index=False)})
    table = pd.concat([measured, committed[fresh]], ignore_index=True)
    return table[["condition", "seed", "final"]], sources


def record(study: Path, recorded: Path) -> int:
    """Add the finished runs of seeds 21-40 in ``study`` to ``recorded``; the number added."""
    measured = measured_finals(study)
    check_agreement(measured, committed_finals(recorded))
    new = measured[measured.seed.ge(21) & measured.seed.le(40)]
    old = pd.read_csv(recorded)[COLUMNS] if recorded.exists() else measured.iloc[:0]
    keys = set(zip(old.condition, old.seed.astype(int)))
    new = new[[(c, int(s)) not in keys for c, s in zip(new.condition, new.seed)]]
    if len(new):
        recorded.parent.mkdir(parents=True, exist_ok=True)
        both = pd.concat([old, new], ignore_index=True).astype({"seed": int}).sort_values(["condition", "seed"])
        both.to_csv(recorded, index=False, float_format="%.17g")
    return len(new)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", type=Path, help="the experiment folder holding adult/ and muscle0.5/")
    parser.add_argument("--record", action="store_true",
                        help="add the finished runs of seeds 21-40 to docs/science/headline/final_fitness.csv")
    parser.add_argument("--figure", type=Path, metavar="PNG",
                        help="with all 40 pairs in, draw them here (and beside it as .svg)")
    args = parser.parse_args(argv)
    if args.record:
        print(f"recorded {record(args.study, RECORDED)} new run(s) in {RECORDED}")
    table, sources = per_run_finals(args.study, RECORDED)
    complete = [s for s in SEEDS if all(((c, s) in sources) for c in CONDITIONS)]
    print(f"pairs at generation {GENERATION}: {len(complete)} of {len(SEEDS)} "
          f"({sum(v == 'committed' for v in sources.values())} committed values, "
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
              f"{test['mean_difference']:+.1f} m ({100 * test['mean_difference'] / a.mean():+.0f} % of adult's "
              f"{a.mean():.0f} m), paired Wilcoxon p = {test['wilcoxon_p']:.3g}: {verdict} at {level:.4g}")
    if args.figure:
        figure = figure_paired(table, *CONDITIONS, groups={"seeds 1-20 (first look)": range(1, 21),
                                                           "seeds 21-40 (replication)": range(21, 41)})
        for path in save_figure(figure, args.figure.parent, args.figure.stem):
            print("figure:", path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
