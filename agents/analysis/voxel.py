"""The voxel experiment's report (Kriegman et al. 2018's conventions).

:func:`voxel_tables` computes every number of the report from the records;
:func:`render_voxel_report` writes them as markdown; :func:`voxel_report`
does both, draws the figures and writes the files.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from agents.analysis.figures import (save_figure, figure_champions, figure_discovery, figure_median_fitness,
                                     figure_trajectories)
from agents.analysis.measures import (BEHAVIOURS, HIGH_ROLLING_BODY_LENGTHS, ROLLING_BODY_LENGTHS, _conditions,
                                      clipped_at_zero, cost_matched_generation, cumulative_evaluations,
                                      population_best, reevaluated, rolling_discovery)
from agents.analysis.statistics import (ALPHA, bootstrap_median_ci, holm, paired_test, paired_values,
                                        signed_rank_pairs_needed)
from agents.records import load_records

VOXEL_FIGURES = ("median_fitness", "trajectories", "champions", "discovery")
ROLLING_TURNS = 2.0         # a gait that turns the body over at least twice rolls (the env's ``rolled``)
POWER = 0.8                 # the power the report's pairs-needed column is for (at the paper's ALPHA)


@dataclass
class VoxelTables:
    """The voxel report's numbers, before any rendering.

    :ivar signed: :func:`population_best` of the records, fitness signed (``population_best.csv``).
    :ivar best: the same, negative fitness counted as 0 (the figures' and the table's).
    :ivar moments: ``(name, generation)`` of the table's columns: the end of development (if
        before the last generation) and the end.
    :ivar table: one row per condition and moment: ``condition, moment, generation, runs,
        median, low, high`` (the median's 95 % bootstrapped CI), ``pairs`` (seeds in common with
        the reference) and ``p`` (their paired Wilcoxon test; NaN for the reference), ``p_holm``.
    :ivar short: ``(condition, seed) -> last generation`` of the runs that stopped early.
    :ivar champions: :func:`voxel_champions`: every run's champion, its turns, and when the run
        first evaluated a rolling member.
    :ivar runs: one row per run (``runs.csv``): :func:`~agents.analysis.measures.rolling_discovery`
        (its class at the end, when its best first rolled) beside its champion.
    :ivar classes: per condition (index), the runs of each class at the end (:data:`BEHAVIOURS`).
    :ivar cost_matched: one row per comparison at equal cost: ``condition, generation,
        evaluations, other, other_generation, other_evaluations, pairs, median, other_median,
        higher`` (pairs where ``condition`` is ahead) and ``p`` (paired Wilcoxon) (``cost_matched.csv``).
    :ivar paired: one row per extra pair of conditions at the last generation, the same columns
        without the evaluations (``paired.csv``).
    :ivar compared: one row per comparison of a condition at a generation with a condition (the same
        or another) at another, the same columns (``compared.csv``).
    :ivar tests: every test of the report, one row each (``tests.csv``): ``test`` (what it compares),
        ``pairs``, ``p``, ``p_holm``, ``walsh`` and ``pairs_needed`` (:func:`signed_rank_pairs_needed`
        of its differences: the pairs that would give it :data:`POWER` at ``ALPHA`` against the effect
        seen). Every test table has the last two columns too.
    Every table's ``p_holm`` is Holm-adjusted over every test of the report together.
    """

    signed: pd.DataFrame
    best: pd.DataFrame
    conditions: list
    reference: str
    last: int
    development_end: int | None
    moments: list
    table: pd.DataFrame
    short: pd.Series
    champions: pd.DataFrame
    runs: pd.DataFrame
    classes: pd.DataFrame
    cost_matched: pd.DataFrame
    paired: pd.DataFrame
    compared: pd.DataFrame
    tests: pd.DataFrame


def population_best_at(best: pd.DataFrame, generation: int) -> pd.DataFrame:
    """Each run's population best at ``generation`` (or at its last generation before it):
    columns condition, seed, best, in seed order within each condition."""
    upto = best[best.generation <= generation].sort_values("generation")
    return upto.groupby(["condition", "seed"]).best.last().reset_index()


def _compared(best, condition, generation, other, other_generation) -> dict:
    """``condition``'s population best at ``generation`` against ``other``'s at ``other_generation``,
    paired by seed (Wilcoxon signed-rank: the seed fixes the first population, and the classes
    make the values far from normal)."""
    a = population_best_at(best, int(generation))
    b = population_best_at(best, int(other_generation))
    mine = a[a.condition == condition].set_index("seed").best
    theirs = b[b.condition == other].set_index("seed").best
    seeds = mine.index.intersection(theirs.index)
    x, y = theirs.loc[seeds].to_numpy(), mine.loc[seeds].to_numpy()
    test = paired_test(x, y)
    return {"condition": condition, "generation": int(generation), "other": other,
            "other_generation": int(other_generation), "pairs": len(seeds),
            "median": float(mine.loc[seeds].median()), "other_median": float(theirs.loc[seeds].median()),
            "higher": test["higher"], "p": test["wilcoxon_p"], **signed_rank_pairs_needed(y - x, ALPHA, POWER)}


COMPARED = ["condition", "generation", "other", "other_generation", "pairs", "median", "other_median", "higher", "p",
            "walsh", "pairs_needed"]


def cost_matched_table(frame, best, comparisons) -> pd.DataFrame:
    """Each ``(condition, generation, other)`` of ``comparisons``: ``condition``'s population best
    at ``generation`` against ``other``'s at the generation of equal cost (evaluations spent,
    :func:`~agents.analysis.measures.cost_matched_generation`), paired by seed."""
    evaluations = cumulative_evaluations(frame)
    rows = []
    for condition, generation, other in comparisons:
        cost, other_generation, other_cost = cost_matched_generation(evaluations, condition, int(generation), other)
        rows.append({**_compared(best, condition, generation, other, other_generation),
                     "evaluations": cost, "other_evaluations": other_cost})
    return pd.DataFrame(rows, columns=["condition", "generation", "evaluations", "other", "other_generation",
                                       "other_evaluations", "pairs", "median", "other_median", "higher", "p",
                                       "walsh", "pairs_needed"])


def _require_runs(best, conditions, what: str) -> None:
    """A ValueError naming ``what`` if any of ``conditions`` has no runs in ``best``."""
    present = set(best.condition)
    missing = [c for c in conditions if c not in present]
    if missing:
        raise ValueError(f"{what}: no runs of {missing} (conditions: {sorted(present)})")


def paired_table(best, pairs, generation, reference=None) -> pd.DataFrame:
    """Each ``(condition, other)`` of ``pairs`` at one ``generation``, paired by seed on the runs
    that have reached it (``--pair``: e.g. devo-evo with 15 survivors against evo-devo with 15).
    A pair with ``reference`` is refused: the report tests every condition against it already."""
    for pair in pairs:
        _require_runs(best, pair, f"--pair {':'.join(pair)}")
        if reference in pair:
            raise ValueError(f"--pair {':'.join(pair)}: the report tests every condition against {reference!r} "
                             f"already")
    reached = best[best.groupby(["condition", "seed"]).generation.transform("max") >= generation]
    return pd.DataFrame([_compared(reached, c, generation, other, generation) for c, other in pairs],
                        columns=COMPARED)


def compared_table(best, comparisons) -> pd.DataFrame:
    """Each ``(condition, generation, other, other_generation)`` of ``comparisons``: ``condition``'s
    population best at ``generation`` against ``other``'s at ``other_generation``, paired by seed on
    the runs that have reached both (``--compare``: e.g. devo-evo during development against itself
    at its end, devo-evo@30:devo-evo@120)."""
    reached = best.groupby(["condition", "seed"]).generation.transform("max")
    rows = []
    for condition, generation, other, other_generation in comparisons:
        name = f"--compare {condition}@{generation}:{other}@{other_generation}"
        _require_runs(best, (condition, other), name)
        if (condition, generation) == (other, other_generation):
            raise ValueError(f"{name}: compares a generation with itself")
        latest = max(generation, other_generation)
        for c in {condition, other}:
            if not (reached[best.condition == c] >= latest).any():
                raise ValueError(f"{name}: no run of {c!r} has reached generation {latest}")
        rows.append(_compared(best[reached >= latest], condition, generation, other, other_generation))
    return pd.DataFrame(rows, columns=COMPARED)


def voxel_tables(frame, development_end=None, reference=None, development=None, cost_matched=(),
                 pairs=(), compared=()) -> VoxelTables:
    """Every number of the voxel report, from the records ``frame`` (see :class:`VoxelTables`).

    :param development_end: the generation development ends (a column of the table if before the end).
    :param reference: the condition every other is tested against (default: the first).
    :param development: condition -> its last generation of development (default: ``development_end``
        for every condition), for when each run first rolls.
    :param cost_matched: ``(condition, generation, other)`` comparisons at equal cost.
    :param pairs: more ``(condition, other)`` comparisons, at the last generation.
    :param compared: ``(condition, generation, other, other_generation)`` comparisons.
    """
    signed = population_best(frame)
    best = clipped_at_zero(signed)                      # Kriegman's plot_main.py; the csv keeps the sign
    conditions = _conditions(best)
    reference = reference or conditions[0]
    if reference not in conditions:
        raise ValueError(f"reference condition {reference!r} is not among {conditions}")
    last = int(best.generation.max())
    moments = [("end of development", development_end)] if development_end and development_end < last else []
    moments.append(("end", last))
    rows = []
    for name, g in moments:
        values = population_best_at(best, g)
        for c in conditions:
            median, (low, high) = bootstrap_median_ci(values[values.condition == c].best.to_numpy())
            runs = int((values.condition == c).sum())
            if c == reference:                          # no test against itself
                test, need = {"n": runs, "wilcoxon_p": float("nan")}, {"walsh": float("nan"),
                                                                        "pairs_needed": float("nan")}
            else:
                a, b = paired_values(values, reference, c, column="best")
                test, need = paired_test(a, b), signed_rank_pairs_needed(b - a, ALPHA, POWER)
            rows.append({"condition": c, "moment": name, "generation": g, "runs": runs, "median": median,
                         "low": low, "high": high, "pairs": test["n"], "p": test["wilcoxon_p"], **need})
    short = best.groupby(["condition", "seed"]).generation.max()
    champions = voxel_champions(frame)
    discovery = rolling_discovery(best, development if development is not None else development_end)
    # one table per run: the champion's "generation" is the run's last, already in last_generation
    runs = discovery.merge(champions.drop(columns="generation").rename(columns={"fitness": "champion_fitness"}),
                           on=["condition", "seed"])
    classes = (runs.groupby("condition", sort=False).behaviour.value_counts().unstack(fill_value=0)
               .reindex(index=conditions, columns=list(BEHAVIOURS), fill_value=0))
    table = pd.DataFrame(rows)
    matched = cost_matched_table(frame, best, cost_matched)
    paired = paired_table(best, pairs, last, reference)
    between = compared_table(best, compared)
    # Holm over every test of the report (the table's, the cost-matched, paired and compared ones): NaN, no test
    tests = [table, matched, paired, between]
    adjusted = holm(np.concatenate([t.p.to_numpy(float) for t in tests]))
    start = 0
    for t in tests:
        t["p_holm"] = adjusted[start:start + len(t)]
        start += len(t)
    return VoxelTables(signed, best, conditions, reference, last, development_end, moments, table,
                       short[short < last], champions, runs, classes, matched, paired, between,
                       every_test(table, matched, paired, between, reference))


def every_test(table, matched, paired, between, reference) -> pd.DataFrame:
    """The report's tests in one table, those made (a p) only, in the order of the report."""
    named = [(table, lambda r: f"{r.condition} against {reference}, {r.moment} (gen {r.generation})"),
             (matched, lambda r: f"{r.condition} (gen {r.generation}) against {r.other} (gen {r.other_generation}), "
                                 f"at equal cost"),
             (paired, lambda r: f"{r.condition} against {r.other} (gen {r.generation})"),
             (between, lambda r: f"{r.condition} (gen {r.generation}) against {r.other} (gen {r.other_generation})")]
    rows = [{"test": name(r), "pairs": int(r.pairs), "p": r.p, "p_holm": r.p_holm, "walsh": r.walsh,
             "pairs_needed": r.pairs_needed}
            for t, name in named for r in t.itertuples() if np.isfinite(r.p)]
    return pd.DataFrame(rows, columns=["test", "pairs", "p", "p_holm", "walsh", "pairs_needed"])


def voxel_champions(frame) -> pd.DataFrame:
    """One row per run: its champion (the fittest evaluation since the run last re-evaluated its
    survivors: the fittest of the last generation in a run that always does, of the whole run in
    one that never does) with its distance (``fitness``, body lengths)
    and turns (``revolutions``, negative: forward), whether it rolls (at least
    :data:`ROLLING_TURNS` turns, whatever its distance), and the run's rolling members:
    ``first_rolled``, the first generation with one (NaN: never), and their count."""
    rows = []
    for (condition, seed), run in frame.groupby(["condition", "seed"], sort=False):
        last = int(run.generation.max())
        again = reevaluated(run)
        pool = run[run.generation >= again.index[again.to_numpy()].max()] if again.any() else run
        champion = pool.loc[pool.fitness.idxmax()]
        rolled = run.revolutions.abs() >= ROLLING_TURNS
        rows.append({"condition": condition, "seed": int(seed), "generation": last,
                     "champion_generation": int(champion.generation), "fitness": float(champion.fitness),
                     "revolutions": float(champion.revolutions),
                     "rolls": bool(abs(champion.revolutions) >= ROLLING_TURNS),
                     "first_rolled": float(run.generation[rolled].min()) if rolled.any() else float("nan"),
                     "rolling_evaluations": int(rolled.sum()), "evaluations": len(run)})
    return pd.DataFrame(rows)


def _median_generation(generations: pd.Series, ci: bool = False) -> str:
    """The median of the generations given (NaN: none), or a dash if there are none; with ``ci``,
    and two or more, its 95 % percentile-bootstrap CI (20 000 resamples) in brackets."""
    present = generations.dropna().to_numpy()
    if not len(present):
        return "—"
    if not ci or len(present) < 2:
        return f"{np.median(present):g}"
    median, (low, high) = bootstrap_median_ci(present)
    return f"{median:g} [{low:g}, {high:g}]"


def _p_cell(p, p_holm, pairs=2) -> str:
    """A test's p and its Holm-adjusted p; a dash where no test was made (every pair equal)."""
    return "—" if pairs < 2 or not np.isfinite(p) else f"{p:.3g} ({p_holm:.3g})"


def _or_last(tables: VoxelTables, moment: str) -> str:
    """The end column's caveat when some runs stopped early (they count at their last generation)."""
    return ", or a shorter run's last" if moment == "end" and len(tables.short) else ""


def render_voxel_report(tables: VoxelTables, figures=VOXEL_FIGURES) -> str:
    """The markdown of ``report.md`` from :func:`voxel_tables`."""
    t = tables
    lines = [f"# Voxel robots: {', '.join(t.conditions)}", "",
             f"Best fitness in the population (body lengths), median over runs with its 95 % percentile-bootstrap "
             f"CI (20 000 resamples); p: paired Wilcoxon signed-rank test of `{t.reference}` against each condition "
             f"on common seeds (a seed fixes the first population; the values are far from normal, in classes), "
             f"in brackets Holm-adjusted over every test of this report; classes at the end: shuffling up to "
             f"{ROLLING_BODY_LENGTHS:g} body lengths, low rolling to {HIGH_ROLLING_BODY_LENGTHS:g}, high rolling "
             f"above (the paper's). Negative fitness counts as 0, as in Kriegman et al.'s plots "
             f"(`population_best.csv` keeps the signed values).", "",
             "| condition | runs | " + " | ".join(f"{name} (gen {g}{_or_last(t, name)}): median [95 % CI] | p (Holm)"
                                                  for name, g in t.moments)
             + " | shuffling / low / high rolling |",
             "|---|---|" + "---|---|" * len(t.moments) + "---|"]
    for c in t.conditions:
        cells = []
        for row in t.table[t.table.condition == c].itertuples():
            p = "—" if c == t.reference else _p_cell(row.p, row.p_holm, row.pairs)
            cells.append(f"{row.median:.2f} [{row.low:.2f}, {row.high:.2f}] | {p}")
        counts = " / ".join(str(int(t.classes.loc[c, k])) for k in BEHAVIOURS)
        lines.append(f"| {c} | {int(t.classes.loc[c].sum())} | " + " | ".join(cells) + f" | {counts} |")
    if len(t.cost_matched):
        lines += ["", "## At equal cost", "",
                  "A condition at a generation against another at the generation by which its runs have spent as "
                  "many evaluations (records rows, median over runs; the paper's devo-evo at 2000 against evo-devo "
                  "at 4000): population best, median over the paired seeds; ahead: pairs where the first is "
                  "higher; p: paired Wilcoxon signed-rank (Holm-adjusted).", "",
                  "| condition (gen, evaluations) | median | against (gen, evaluations) | median | ahead | p (Holm) |",
                  "|---|---|---|---|---|---|"]
        for r in t.cost_matched.itertuples():
            lines.append(f"| {r.condition} ({r.generation}, {r.evaluations}) | {r.median:.2f} | {r.other} "
                         f"({r.other_generation}, {r.other_evaluations}) | {r.other_median:.2f} | "
                         f"{r.higher}/{r.pairs} | {_p_cell(r.p, r.p_holm, r.pairs)} |")
    if len(t.paired):
        lines += ["", f"## Pairs at generation {t.last}", "",
                  "Population best, median over the paired seeds; ahead: pairs where the first is higher; p: paired "
                  "Wilcoxon signed-rank (Holm-adjusted).", "",
                  "| condition | median | against | median | ahead | p (Holm) |", "|---|---|---|---|---|---|"]
        for r in t.paired.itertuples():
            lines.append(f"| {r.condition} | {r.median:.2f} | {r.other} | {r.other_median:.2f} | "
                         f"{r.higher}/{r.pairs} | {_p_cell(r.p, r.p_holm, r.pairs)} |")
    if len(t.compared):
        lines += ["", "## Between generations", "",
                  "A condition at a generation against a condition (the same, or another) at another generation, "
                  "on the runs that have reached both: population best, median over the paired seeds; ahead: "
                  "pairs where the first is higher; p: paired Wilcoxon signed-rank (Holm-adjusted).", "",
                  "| condition (gen) | median | against (gen) | median | ahead | p (Holm) |", "|---|---|---|---|---|---|"]
        for r in t.compared.itertuples():
            lines.append(f"| {r.condition} ({r.generation}) | {r.median:.2f} | {r.other} ({r.other_generation}) | "
                         f"{r.other_median:.2f} | {r.higher}/{r.pairs} | {_p_cell(r.p, r.p_holm, r.pairs)} |")
    runs = t.runs
    lines += ["", "## When runs discover rolling", "",
              f"A run discovers rolling at the first generation whose population best exceeds "
              f"{ROLLING_BODY_LENGTHS:g} body lengths: during its condition's development, after it (or in a "
              f"condition that does not develop), or never; lost: discovered, not rolling at the end; discovery: "
              f"among the runs that discover, with its 95 % percentile-bootstrap CI (20 000 resamples), as the "
              f"paper's starting-mass figure (`runs.csv` has every run).", "",
              "| condition | runs | during development | after it, or without development | never | lost | "
              "rolling at the end | discovery: median generation [95 % CI] |", "|---|---|---|---|---|---|---|---|"]
    for c in t.conditions:
        g = runs[runs.condition == c]
        n = {where: int((g.discovered_in == where).sum()) for where in ("development", "after", "never")}
        lines.append(f"| {c} | {len(g)} | {n['development']} | {n['after']} | {n['never']} | {int(g.lost.sum())} | "
                     f"{int(g.rolls_at_end.sum())}/{len(g)} | {_median_generation(g.discovered, ci=True)} |")
    ch = t.champions
    lines += ["", "## Champions and rolling", "",
              f"Each run's champion (its fittest evaluation): distance in body lengths and turns of the body "
              f"(rolling: at least {ROLLING_TURNS:g} turns, whatever the distance); runs that evaluated a rolling "
              f"member at all, and the generation they first did (`runs.csv`).", "",
              "| condition | runs | champion distance: median [min, max] | champions rolling | runs with a rolling "
              "member | first rolling member: median generation |", "|---|---|---|---|---|---|"]
    for c in t.conditions:
        g = ch[ch.condition == c]
        lines.append(f"| {c} | {len(g)} | {g.fitness.median():.2f} [{g.fitness.min():.2f}, {g.fitness.max():.2f}] | "
                     f"{int(g.rolls.sum())}/{len(g)} | {int(g.first_rolled.notna().sum())}/{len(g)} | "
                     f"{_median_generation(g.first_rolled)} |")
    if len(t.tests):
        lines += ["", "## Every test", "",
                  f"The {len(t.tests)} tests above, Holm-adjusted together (p in brackets). P(d + d' > 0): of two "
                  f"seeds' differences (the first minus the second), the chance their sum is positive; 1/2 is no "
                  f"effect. Pairs needed: how many the two-sided Wilcoxon signed-rank test needs for "
                  f"{POWER * 100:.0f} % power at {ALPHA:g} (before any adjustment for the other tests) against the effect "
                  f"seen here (Noether 1987, which errs large): a size for another study, estimated from this "
                  f"one's data, not a result (`tests.csv`).", "",
                  "| test | pairs | p (Holm) | P(d + d' > 0) | pairs needed |", "|---|---|---|---|---|"]
        for r in t.tests.itertuples():
            walsh = f"{r.walsh:.2f}" if np.isfinite(r.walsh) else "—"       # NaN: a single pair
            needed = "—" if np.isnan(r.pairs_needed) else "∞" if np.isinf(r.pairs_needed) else f"{r.pairs_needed:.0f}"
            lines.append(f"| {r.test} | {r.pairs} | {_p_cell(r.p, r.p_holm, r.pairs)} | {walsh} | {needed} |")
    if len(t.short):
        lines += ["", f"Runs that stopped before generation {t.last} (their last generation counts): "
                  + ", ".join(f"{c} seed {s} at {g}" for (c, s), g in t.short.items()) + "."]
    lines += ["", "## Figures", ""] + [f"![{name}]({name}.png)\n" for name in figures]
    return "\n".join(lines)


def voxel_report(condition_dirs, out, development_end=None, reference=None, at=None, development=None,
                 cost_matched=(), pairs=(), compared=()) -> Path:
    """The voxel experiment's figures (PNG and SVG) and ``report.md``: per condition the
    median best fitness at the end of development and at the end, with 95 % bootstrapped
    CIs, the paper's classes, paired Wilcoxon tests against ``reference`` (default: the first),
    comparisons at equal cost (``cost_matched``: ``(condition, generation, other)``) and at the
    last generation (``pairs``: ``(condition, other)``), between generations (``compared``:
    ``(condition, generation, other, other_generation)``), when each
    run first rolls (``development``: condition -> its last generation of development), and
    every run's champion with its turns (``runs.csv``); ``at``: as of that generation, the runs
    that have reached it.  Holm adjusts every test of the report together.
    Negative fitness counts as 0 in the figures and the table, as in Kriegman's plots."""
    out = Path(out)
    frame = load_records(*condition_dirs)
    if at is not None:       # as of generation ``at`` (runs still going compare at one generation)
        reached = frame.groupby(["condition", "seed"]).generation.transform("max") >= at
        frame = frame[reached & (frame.generation <= at)]
        if frame.empty:
            raise ValueError(f"no run has reached generation {at}")
    tables = voxel_tables(frame, development_end, reference, development, cost_matched, pairs, compared)
    figures = {"median_fitness": figure_median_fitness(tables.best, development_end=development_end),
               "trajectories": figure_trajectories(tables.best),
               "champions": figure_champions(tables.champions),
               "discovery": figure_discovery(tables.runs)}
    for name, fig in figures.items():
        save_figure(fig, out, name)
    (out / "report.md").write_text(render_voxel_report(tables, figures))
    tables.signed.to_csv(out / "population_best.csv", index=False)
    tables.runs.to_csv(out / "runs.csv", index=False)
    for name, table in (("cost_matched", tables.cost_matched), ("paired", tables.paired),
                        ("compared", tables.compared), ("tests", tables.tests)):
        if len(table):
            table.to_csv(out / f"{name}.csv", index=False)
    return out / "report.md"
