"""The paper's report of 2D runs: every figure, ``report.md`` and its tables.

:func:`paper_tables` computes every number of the report from the run folders;
:func:`render_report` writes them as markdown; :func:`report` does both, draws
the figures and writes the files.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from agents.analysis.figures import (
    save_figure, figure_final_boxplots, figure_final_fitness_curves, figure_fitness_vs_evaluations,
    figure_genealogy_fitness, figure_genealogy_pca, figure_mutation_distance, figure_rolling_split, figure_runs,
)
from agents.analysis.measures import (
    FINAL_BEST, FINAL_WINDOW, _conditions, final_fitness, final_fitness_curve, genealogy_fitness_correlation,
    genealogy_summary, mean_final_fitness_curve,
)
from agents.analysis.statistics import ALPHA, _p, holm, mean_with_ci, paired_by_seed, paired_rolling, stars
from agents.records import load_records


@dataclass
class PaperTables:
    """The 2D report's numbers, before any rendering.

    :ivar frame: the records reported (as of ``at``, if given).
    :ivar at: the generation the report is made as of, or None (each run's last).
    :ivar behind: ``(condition, seed)`` of the runs left out because they have not reached ``at``.
    :ivar reevaluated: evo-devo conditions whose final fitness is that of their adult re-evaluation.
    :ivar conditions: in report order; the first is the reference.
    :ivar final: per run: ``condition, seed, final, rolled`` and, from the genealogy summary,
        ``champion, champion_fitness, genealogy_distance``; with a window after ``at``, also
        ``final_after, rolled_after`` (``final_fitness.csv``).
    :ivar summary: per run: its champion and genealogy (:func:`genealogy_summary`).
    :ivar curves: per run and generation, the final fitness as a moving window (Fig. 3B).
    :ivar table: per condition (index): ``runs, generations, mean, half`` (99 % CI), ``median,
        p, shapiro_p, holm_p`` (against the reference; NaN for it), ``rolled, genealogy_mean,
        genealogy_half, pearson_r, pearson_p``.
    :ivar paired: per tested pair: ``condition, against, seeds, final_higher, final_p, final_holm_p,
        genealogy_higher, genealogy_n, genealogy_p, rolling_reference, rolling_other,
        rolling_n, mcnemar_p``.
    :ivar after: the first window after ``at`` (generations ``at + 1 .. at + 50``), if every run
        reported has reached its end, else None: per condition (index) ``runs, mean, half, median,
        p, holm_p, rolled``.
    :ivar after_paired: the window's paired tests of final fitness: ``condition, against, seeds,
        final_higher, final_p, final_holm_p`` (None without the window).
    :ivar family: the number of final-fitness tests the Holm adjustment is over.
    :ivar development: ``{condition: last generation of development}`` where known (0: adult throughout).
    """

    frame: pd.DataFrame
    at: int | None
    behind: list
    reevaluated: list
    conditions: list
    final: pd.DataFrame
    summary: pd.DataFrame
    curves: pd.DataFrame
    table: pd.DataFrame
    paired: pd.DataFrame
    after: pd.DataFrame | None = None
    after_paired: pd.DataFrame | None = None
    family: int = 0
    development: dict | None = None


def as_of(frame, at: int | None):
    """The records as of generation ``at``: later generations left out, and so are the runs that
    have not reached it.  Returns ``(frame, behind)``, ``behind`` the ``(condition, seed)`` left out."""
    if at is None:
        return frame, []
    if isinstance(at, bool) or not isinstance(at, (int, np.integer)) or at < 1:
        raise ValueError(f"at must be a generation >= 1, got {at!r}")
    reached = frame.groupby(["condition", "seed"]).generation.transform("max") >= at
    behind = sorted({(c, int(s)) for c, s in frame.loc[~reached, ["condition", "seed"]].itertuples(index=False)})
    frame = frame[reached & (frame.generation <= at)]
    if frame.empty:
        raise ValueError(f"no run has reached generation {at} yet")
    return frame, behind


def _with_adult_reevaluations(final: pd.DataFrame, condition_dirs) -> tuple[pd.DataFrame, list]:
    """Evo-devo conditions: their final fitness is that of their re-evaluation on the adult robot."""
    reevaluated = []
    for d in condition_dirs:
        try:
            adult = load_records(d, adult_reevaluation=True)
        except FileNotFoundError:
            continue
        reevaluated.append(adult.condition.iloc[0])
        final = pd.concat([final[final.condition != adult.condition.iloc[0]], final_fitness(adult)])
    return final, reevaluated


def window_after(frame, kept: pd.DataFrame, at: int, window: int = FINAL_WINDOW):
    """The records of the first window after generation ``at`` (generations ``at + 1 .. at + window``)
    of the runs in ``kept`` (its ``condition, seed`` pairs), or None if one of them has not reached
    ``at + window`` yet.  Its :func:`final_fitness` is the final fitness over that window."""
    runs = kept[["condition", "seed"]].drop_duplicates()
    frame = frame.merge(runs, on=["condition", "seed"])
    if frame.groupby(["condition", "seed"]).generation.max().reindex(
            pd.MultiIndex.from_frame(runs)).lt(at + window).any():
        return None
    return frame[(frame.generation > at) & (frame.generation <= at + window)]


def _mean_ci(mean: float, half: float) -> str:
    """A mean and its CI's half-width, or the mean alone where there is no interval (one run)."""
    return f"{mean:.2f} ± {half:.2f}" if np.isfinite(half) else f"{mean:.2f} (one run)"


def _window_tables(final, conditions, tested):
    """A window's per-condition final fitness and its paired tests of final fitness."""
    rows = []
    for c in conditions:
        f = final[final.condition == c]
        mean, half = mean_with_ci(f.final.to_numpy())
        p = paired_by_seed(final, conditions[0], c)["wilcoxon_p"] if c != conditions[0] else np.nan
        rows.append({"condition": c, "runs": len(f), "mean": float(mean), "half": float(half),
                     "median": f.final.median(), "p": p, "rolled": int(f.rolled.sum())})
    paired = []
    for c, reference in tested:
        fit = paired_by_seed(final, reference, c)
        paired.append({"condition": c, "against": reference, "seeds": fit["n"], "final_higher": fit["higher"],
                       "final_p": fit["wilcoxon_p"]})
    return pd.DataFrame(rows).set_index("condition"), pd.DataFrame(paired, columns=[
        "condition", "against", "seeds", "final_higher", "final_p"])


def _holm_over_final_fitness(tables: list[tuple[pd.DataFrame, pd.DataFrame]]) -> int:
    """Holm-adjust the family of the report's final-fitness tests: every paired Wilcoxon test of
    final fitness of each ``(table, paired)`` (a window's condition table and its paired table).
    A pair and its reverse are one test, and a condition's test against the reference in the
    condition table is its pair's.  Adds ``holm_p`` / ``final_holm_p``; returns the family's size."""
    tests = {}                                  # (window, unordered pair) -> p
    for i, (_, paired) in enumerate(tables):
        for r in paired.itertuples():
            if np.isfinite(r.final_p):
                tests.setdefault((i, frozenset((r.condition, r.against))), r.final_p)
    adjusted = dict(zip(tests, holm(list(tests.values()))))
    for i, (table, paired) in enumerate(tables):
        reference = table.index[0]
        paired["final_holm_p"] = [adjusted.get((i, frozenset((r.condition, r.against))), np.nan)
                                  for r in paired.itertuples()]
        table["holm_p"] = [adjusted.get((i, frozenset((c, reference))), np.nan) for c in table.index]
    return len(tests)


def _condition_table(frame, final, summary, conditions) -> pd.DataFrame:
    corr = genealogy_fitness_correlation(summary).set_index("condition")
    rows = []
    for c in conditions:
        f = final[final.condition == c]
        mean, half = mean_with_ci(f.final.to_numpy())
        test = paired_by_seed(final, conditions[0], c) if c != conditions[0] else {}
        g_mean, g_half = mean_with_ci(summary[summary.condition == c].genealogy_distance.to_numpy())
        rows.append({"condition": c, "runs": len(f), "generations": int(frame[frame.condition == c].generation.max()),
                     "mean": float(mean), "half": float(half), "median": f.final.median(),
                     "p": test.get("wilcoxon_p", np.nan), "shapiro_p": test.get("shapiro_p", np.nan),
                     "rolled": int(f.rolled.sum()), "genealogy_mean": float(g_mean), "genealogy_half": float(g_half),
                     "pearson_r": corr.loc[c, "pearson_r"], "pearson_p": corr.loc[c, "p"]})
    return pd.DataFrame(rows).set_index("condition")


def _paired_table(final, summary, tested) -> pd.DataFrame:
    rows = []
    for c, reference in tested:
        fit = paired_by_seed(final, reference, c)
        gen = paired_by_seed(summary, reference, c, column="genealogy_distance")
        roll = paired_rolling(final, reference, c)
        rows.append({"condition": c, "against": reference, "seeds": fit["n"], "final_higher": fit["higher"],
                     "final_p": fit["wilcoxon_p"], "genealogy_higher": gen["higher"], "genealogy_n": gen["n"],
                     "genealogy_p": gen["wilcoxon_p"], "rolling_reference": roll["reference"],
                     "rolling_other": roll["other"], "rolling_n": roll["n"], "mcnemar_p": roll["mcnemar_p"]})
    return pd.DataFrame(rows, columns=["condition", "against", "seeds", "final_higher", "final_p",
                                       "genealogy_higher", "genealogy_n", "genealogy_p", "rolling_reference",
                                       "rolling_other", "rolling_n", "mcnemar_p"])


def paper_tables(condition_dirs, at: int | None = None, pairs=(), development=None) -> PaperTables:
    """Every number of the 2D report (see :class:`PaperTables` and :func:`report`)."""
    records = load_records(*condition_dirs)
    known = _conditions(records)
    pairs = [tuple(pair) for pair in pairs]
    for pair in pairs:
        if len(pair) != 2 or pair[0] == pair[1] or not set(pair) <= set(known):
            raise ValueError(f"a pair is two different conditions among {known}, got {pair!r}")
    frame, behind = as_of(records, at)
    final, reevaluated = final_fitness(frame), []
    if at is None:                                     # re-evaluations are of the last generations
        final, reevaluated = _with_adult_reevaluations(final, condition_dirs)
    order = {c: i for i, c in enumerate(_conditions(frame))}
    final = final.sort_values(["condition", "seed"], key=lambda col: col.map(order) if col.name == "condition"
                              else col).reset_index(drop=True)
    summary = genealogy_summary(frame)
    conditions = _conditions(final)
    tested = list(dict.fromkeys([(c, conditions[0]) for c in conditions[1:]] + pairs))
    table, paired = _condition_table(frame, final, summary, conditions), _paired_table(final, summary, tested)
    after = after_paired = None
    window = window_after(records, frame, at) if at is not None else None
    if window is not None:
        after_final = final_fitness(window)
        after, after_paired = _window_tables(after_final, conditions, tested)
        final = final.merge(after_final.rename(columns={"final": "final_after", "rolled": "rolled_after"}),
                            on=["condition", "seed"], how="left")
    family = _holm_over_final_fitness([(table, paired)] + ([(after, after_paired)] if after is not None else []))
    # per run, every quantity the tables summarise (final_fitness.csv)
    final = final.merge(summary[["condition", "seed", "champion", "fitness", "genealogy_distance"]]
                        .rename(columns={"fitness": "champion_fitness"}), on=["condition", "seed"], how="left")
    columns = ["condition", "seed", "final", "rolled", "champion", "champion_fitness", "genealogy_distance"]
    final = final[columns + [c for c in ("final_after", "rolled_after") if c in final]]
    return PaperTables(frame, at, behind, reevaluated, conditions, final, summary, final_fitness_curve(frame),
                       table, paired, after, after_paired, family, dict(development) if development else None)


def _holm_cell(p: float) -> str:
    return f"{p:.3g} {stars(p)}" if np.isfinite(p) else "—"


def _window_section(t: PaperTables) -> list[str]:
    """The first window after ``at``: its final fitness and paired tests."""
    at, first, last = t.at, t.at + 1, t.at + FINAL_WINDOW
    if t.development:
        adult = [c for c in t.conditions if c in t.development and t.development[c] <= at]
        ends = ", ".join(f"{c} {t.development[c]}" for c in t.conditions if c in t.development)
        bodies = (f"The bodies are adult throughout it for the conditions whose development ends by generation "
                  f"{at}: {', '.join(adult) if adult else 'none'} (last generation of development, from the runs' "
                  f"schedules: {ends}; 0: adult throughout).")
    else:
        bodies = f"The bodies are adult throughout it for a condition whose development ends by generation {at}."
    lines = ["", f"## First window after generation {at}: generations {first}–{last}", "",
             f"Final fitness over the {FINAL_WINDOW} generations after generation {at}: the mean of the "
             f"{FINAL_BEST} best fitnesses of generations {first}–{last} of each run (the tables above take "
             f"generations {max(1, at - FINAL_WINDOW + 1)}–{at}, where developing bodies are not yet adult). {bodies} "
             f"Same runs, CI and tests as above; rolling: the champion of these generations rolled; Holm p: "
             f"adjusted over the report's whole family of final-fitness tests.", "",
             f"| condition | runs | final fitness {first}–{last} (mean ± 99 % CI) | median | p vs first | Holm p | "
             f"rolling |",
             "|---|---|---|---|---|---|---|"]
    for row in t.after.itertuples():
        p = "—" if row.Index == t.conditions[0] else f"{row.p:.3g} {stars(row.p)}"
        holm_p = "—" if row.Index == t.conditions[0] else _holm_cell(row.holm_p)
        lines.append(f"| {row.Index} | {row.runs} | {_mean_ci(row.mean, row.half)} | {row.median:.2f} | {p} | "
                     f"{holm_p} | {row.rolled}/{row.runs} |")
    if len(t.after_paired):
        lines += ["", "| condition | against | seeds | final fitness higher | p | Holm p |", "|---|---|---|---|---|---|"]
        for r in t.after_paired.itertuples():
            lines.append(f"| {r.condition} | {r.against} | {r.seeds} | {r.final_higher}/{r.seeds} | "
                         f"{_p(r.final_p)} | {_p(r.final_holm_p)} |")
    return lines


def render_report(t: PaperTables, figures) -> str:
    """The markdown of ``report.md`` from :func:`paper_tables`; ``figures``: the figures' names."""
    at, behind, conditions = t.at, t.behind, t.conditions
    as_of_text = "" if at is None else (
        f" As of generation {at}: later generations are left out"
        + (f"; {len(behind)} runs have not reached it and are left out too "
           f"({', '.join(f'{c} seed {s}' for c, s in behind)})." if behind else "."))
    if at is not None and t.after is None:
        as_of_text += (f" The first window after generation {at} (generations {at + 1}–{at + FINAL_WINDOW}) is "
                       f"reported once every run here has reached generation {at + FINAL_WINDOW}.")
    windows = ", in both windows of generations" if t.after is not None else ""
    holm_text = (f" Holm p: the Holm-Bonferroni adjusted p over the family of the report's {t.family} "
                 f"final-fitness test{'s' if t.family > 1 else ''} (the paired Wilcoxon tests of final fitness of each condition against "
                 f"`{conditions[0]}` and of each pair below{windows}; a pair and its reverse are one test)."
                 if t.family else "")
    lines = ["# devoevo report" + ("" if at is None else f", generation {at}"), "",
             f"Final fitness: mean of the {FINAL_BEST} best fitnesses of the last {FINAL_WINDOW} generations "
             f"of each run; 99 % CI of the mean over runs; p: paired Wilcoxon signed-rank test against "
             f"`{conditions[0]}` on common seeds (Shapiro-Wilk p of the differences alongside); "
             f"significance at {ALPHA}.{holm_text} Rolling: the run's champion (the best individual of its last "
             f"{FINAL_WINDOW} generations) rolled; genealogy distance: the champion's, from the initial "
             f"population, mean ± 99 % CI over runs (the paper's Fig. 5A); r (p): Pearson correlation "
             f"of the champion's genealogy distance and its fitness over the runs (Fig. 5D)."
             + (f" Evo-devo conditions ({', '.join(t.reevaluated)}): their last {FINAL_WINDOW} generations "
                f"re-evaluated on the adult robot." if t.reevaluated else "") + as_of_text, "",
             "| condition | runs | generations | final fitness (mean ± 99 % CI) | median | p vs first | Holm p | "
             "Shapiro p | rolling | genealogy distance (mean ± 99 % CI) | r (genealogy, fitness) (p) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in t.table.itertuples():
        c = row.Index
        if c == conditions[0]:
            p = holm_p = shapiro = "—"
        else:
            p = f"{row.p:.3g} {stars(row.p)}"
            holm_p = _holm_cell(row.holm_p)
            shapiro = f"{row.shapiro_p:.3g}"
        lines.append(f"| {c} | {row.runs} | {row.generations} | {_mean_ci(row.mean, row.half)} | "
                     f"{row.median:.2f} | {p} | {holm_p} | {shapiro} | {row.rolled}/{row.runs} | "
                     f"{_mean_ci(row.genealogy_mean, row.genealogy_half)} | "
                     f"{row.pearson_r:.2f} ({_p(row.pearson_p)}) |")
    if len(t.paired):
        lines += ["", "## Paired, seed by seed", "",
                  "Pairs: the common seeds on which the condition's value is higher than its reference's. "
                  "Wilcoxon signed-rank p for final fitness and genealogy distance; exact McNemar p for "
                  "rolling (a two-sided binomial test on the pairs where one champion rolls and the other "
                  "does not); Holm p: final fitness's, adjusted over the report's family of final-fitness "
                  "tests.", "",
                  "| condition | against | seeds | final fitness higher | p | Holm p | genealogy distance higher | p | "
                  "rolling (reference → condition) | McNemar p |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for r in t.paired.itertuples():
            lines.append(f"| {r.condition} | {r.against} | {r.seeds} | {r.final_higher}/{r.seeds} | "
                         f"{_p(r.final_p)} | {_p(r.final_holm_p)} | {r.genealogy_higher}/{r.genealogy_n} | "
                         f"{_p(r.genealogy_p)} | {r.rolling_reference} → {r.rolling_other} of {r.rolling_n} | "
                         f"{r.mcnemar_p:.3g} |")
    if t.after is not None:
        lines += _window_section(t)
    after = (f"; `final_after`, `rolled_after`: the same over generations {at + 1}–{at + FINAL_WINDOW}"
             if t.after is not None else "")
    lines += ["", "Tables: `final_fitness.csv` (per run, every number the tables summarise: its final fitness "
              "`final` and whether its champion rolled `rolled`; its champion's member id `champion`, fitness "
              f"`champion_fitness` and genealogy distance `genealogy_distance`{after}), "
              "`final_fitness_curve.csv` (Fig. 3B's bold curves: per generation, the mean over each "
              "condition's runs of the final fitness as a moving window).", "", "## Figures", ""]
    for name in figures:
        lines.append(f"![{name}]({name}.png)")
        lines.append("")
    return "\n".join(lines)


def report(condition_dirs, out, at: int | None = None, pairs=(), development=None) -> Path:
    """Every figure (PNG and SVG) and ``report.md``, a table of final fitness per condition.

    :param at: report the runs as of this generation (e.g. the end of development, or a
        study still running): generations after it are left out, and so are the runs that
        have not reached it yet (the report lists them).
    :param pairs: ``(condition, reference)`` pairs to test seed by seed besides each
        condition against the first (e.g. a condition on two solvers).
    :param development: ``{condition: last generation of development}`` (0: adult throughout),
        as the runs' schedules say; the report names the conditions adult after ``at``.

    With ``at``, once every run reported has reached ``at + 50``, the report adds the first
    window after ``at``: the final fitness over generations ``at + 1 .. at + 50`` (with ``at``
    the end of development, the first window of fully adult bodies), with the same tests.
    Holm-adjusted p-values stand beside the final-fitness tests' raw ones, over the family of
    all the report's paired final-fitness tests.
    """
    out = Path(out)
    t = paper_tables(condition_dirs, at, pairs, development)
    figures = {
        "fig3a_runs": figure_runs(t.frame),
        "fig3b_fitness": figure_final_fitness_curves(t.frame, curves=t.curves),
        "fig3c_final_fitness": figure_final_boxplots(t.final),
        "fig4_rolling": figure_rolling_split(t.final),
        "fig5a_genealogy_pca": figure_genealogy_pca(t.frame),
        "fig5b_mutation_distance": figure_mutation_distance(t.frame),
        "fig5d_genealogy_fitness": figure_genealogy_fitness(t.summary),
        "fig7c_fitness_vs_evaluations": figure_fitness_vs_evaluations(t.frame),
    }
    for name, fig in figures.items():
        save_figure(fig, out, name)
    (out / "report.md").write_text(render_report(t, figures))
    t.final.to_csv(out / "final_fitness.csv", index=False)
    mean_final_fitness_curve(t.curves).to_csv(out / "final_fitness_curve.csv", index_label="generation")
    return out / "report.md"
