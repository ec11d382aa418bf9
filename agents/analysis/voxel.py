"""The voxel experiment's report (Kriegman et al. 2018's conventions).

:func:`voxel_tables` computes every number of the report from the records;
:func:`render_voxel_report` writes them as markdown; :func:`voxel_report`
does both, draws the figures and writes the files.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from agents.analysis.figures import _save, figure_champions, figure_median_fitness, figure_trajectories
from agents.analysis.measures import (ROLLING_BODY_LENGTHS, _conditions, clipped_at_zero, population_best,
                                      reevaluated)
from agents.analysis.statistics import bootstrap_median_ci, paired_by_seed
from agents.records import load_records

VOXEL_FIGURES = ("median_fitness", "trajectories", "champions")
ROLLING_TURNS = 2.0         # a gait that turns the body over at least twice rolls (the env's ``rolled``)


@dataclass
class VoxelTables:
    """The voxel report's numbers, before any rendering.

    :ivar signed: :func:`population_best` of the records, fitness signed (``population_best.csv``).
    :ivar best: the same, negative fitness counted as 0 (the figures' and the table's).
    :ivar moments: ``(name, generation)`` of the table's columns: the end of development (if
        before the last generation) and the end.
    :ivar table: one row per condition and moment: ``condition, moment, generation, runs,
        median, low, high`` (the median's 95 % bootstrapped CI), ``pairs`` (seeds in common with
        the reference) and ``p`` (their paired Wilcoxon test; NaN for the reference).
    :ivar rolling: per condition (index): ``runs`` and ``rolling`` (runs above
        :data:`ROLLING_BODY_LENGTHS` at the end).
    :ivar short: ``(condition, seed) -> last generation`` of the runs that stopped early.
    :ivar champions: :func:`voxel_champions` (``champions.csv``): every run's champion, its
        turns, and when the run first evaluated a rolling member.
    """

    signed: pd.DataFrame
    best: pd.DataFrame
    conditions: list
    reference: str
    last: int
    development_end: int | None
    moments: list
    table: pd.DataFrame
    rolling: pd.DataFrame
    short: pd.Series
    champions: pd.DataFrame


def population_best_at(best: pd.DataFrame, generation: int) -> pd.DataFrame:
    """Each run's population best at ``generation`` (or at its last generation before it):
    columns condition, seed, best, in seed order within each condition."""
    upto = best[best.generation <= generation].sort_values("generation")
    return upto.groupby(["condition", "seed"]).best.last().reset_index()


def voxel_tables(frame, development_end=None, reference=None) -> VoxelTables:
    """Every number of the voxel report, from the records ``frame`` (see :class:`VoxelTables`).

    :param development_end: the generation development ends (a column of the table if before the end).
    :param reference: the condition every other is tested against (default: the first).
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
            test = paired_by_seed(values, reference, c, column="best") if c != reference else \
                {"n": runs, "wilcoxon_p": float("nan")}
            rows.append({"condition": c, "moment": name, "generation": g, "runs": runs, "median": median,
                         "low": low, "high": high, "pairs": test["n"], "p": test["wilcoxon_p"]})
    at_end = population_best_at(best, last).groupby("condition", sort=False).best
    rolling = pd.DataFrame({"runs": at_end.size(),
                            "rolling": at_end.apply(lambda b: int((b > ROLLING_BODY_LENGTHS).sum()))})
    short = best.groupby(["condition", "seed"]).generation.max()
    return VoxelTables(signed, best, conditions, reference, last, development_end, moments, pd.DataFrame(rows),
                       rolling, short[short < last], voxel_champions(frame))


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


def render_voxel_report(tables: VoxelTables, figures=VOXEL_FIGURES) -> str:
    """The markdown of ``report.md`` from :func:`voxel_tables`."""
    t = tables
    lines = [f"# Voxel robots: {', '.join(t.conditions)}", "",
             f"Best fitness in the population (body lengths), median over runs with its 95 % percentile-bootstrap "
             f"CI (20 000 resamples); p: paired Wilcoxon signed-rank test of `{t.reference}` against each condition "
             f"on common seeds; rolling: runs above {ROLLING_BODY_LENGTHS:g} body lengths at the end. "
             f"Negative fitness counts as 0, as in Kriegman et al.'s plots (`population_best.csv` keeps "
             f"the signed values).", "",
             "| condition | runs | " + " | ".join(f"{name} (gen {g}): median [95 % CI] | p" for name, g in t.moments)
             + " | rolling |",
             "|---|---|" + "---|---|" * len(t.moments) + "---|"]
    for c in t.conditions:
        cells = []
        for row in t.table[t.table.condition == c].itertuples():
            p = "—" if c == t.reference or row.pairs < 2 else f"{row.p:.3g}"      # "nan": every pair equal
            cells.append(f"{row.median:.2f} [{row.low:.2f}, {row.high:.2f}] | {p}")
        runs, rolling = t.rolling.loc[c, "runs"], t.rolling.loc[c, "rolling"]
        lines.append(f"| {c} | {runs} | " + " | ".join(cells) + f" | {rolling}/{runs} |")
    ch = t.champions
    lines += ["", "## Champions and rolling", "",
              f"Each run's champion (its fittest evaluation): distance in body lengths and turns of the body "
              f"(rolling: at least {ROLLING_TURNS:g} turns, whatever the distance); runs that evaluated a rolling "
              f"member at all, and the generation they first did (`champions.csv` has every run).", "",
              "| condition | runs | champion distance: median [min, max] | champions rolling | runs with a rolling "
              "member | first rolling member: median generation |", "|---|---|---|---|---|---|"]
    for c in t.conditions:
        g = ch[ch.condition == c]
        first = g.first_rolled.dropna()
        lines.append(f"| {c} | {len(g)} | {g.fitness.median():.2f} [{g.fitness.min():.2f}, {g.fitness.max():.2f}] | "
                     f"{int(g.rolls.sum())}/{len(g)} | {len(first)}/{len(g)} | "
                     + (f"{first.median():g}" if len(first) else "—") + " |")
    if len(t.short):
        lines += ["", f"Runs that stopped before generation {t.last} (their last generation counts): "
                  + ", ".join(f"{c} seed {s} at {g}" for (c, s), g in t.short.items()) + "."]
    lines += ["", "## Figures", ""] + [f"![{name}]({name}.png)\n" for name in figures]
    return "\n".join(lines)


def voxel_report(condition_dirs, out, development_end=None, reference=None, at=None) -> Path:
    """The voxel experiment's figures (PNG and SVG) and ``report.md``: per condition the
    median best fitness at the end of development and at the end, with 95 % bootstrapped
    CIs, rolling runs, paired Wilcoxon tests against ``reference`` (default: the first), and
    every run's champion with its turns (``champions.csv``); ``at``: as of that generation, the
    runs that have reached it.
    Negative fitness counts as 0 in the figures and the table, as in Kriegman's plots."""
    out = Path(out)
    frame = load_records(*condition_dirs)
    if at is not None:       # as of generation ``at`` (runs still going compare at one generation)
        reached = frame.groupby(["condition", "seed"]).generation.transform("max") >= at
        frame = frame[reached & (frame.generation <= at)]
        if frame.empty:
            raise ValueError(f"no run has reached generation {at}")
    tables = voxel_tables(frame, development_end, reference)
    figures = {"median_fitness": figure_median_fitness(tables.best, development_end=development_end),
               "trajectories": figure_trajectories(tables.best),
               "champions": figure_champions(tables.champions)}
    for name, fig in figures.items():
        _save(fig, out, name)
    (out / "report.md").write_text(render_voxel_report(tables, figures))
    tables.signed.to_csv(out / "population_best.csv", index=False)
    tables.champions.to_csv(out / "champions.csv", index=False)
    return out / "report.md"
