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
    _save, figure_final_boxplots, figure_final_fitness_curves, figure_fitness_vs_evaluations,
    figure_genealogy_fitness, figure_genealogy_pca, figure_mutation_distance, figure_rolling_split, figure_runs,
)
from agents.analysis.measures import (
    FINAL_BEST, FINAL_WINDOW, _conditions, final_fitness, final_fitness_curve, genealogy_fitness_correlation,
    genealogy_summary, mean_final_fitness_curve,
)
from agents.analysis.statistics import ALPHA, _p, mean_with_ci, paired_by_seed, paired_rolling, stars
from agents.records import load_records


@dataclass
class PaperTables:
    """The 2D report's numbers, before any rendering.

    :ivar frame: the records reported (as of ``at``, if given).
    :ivar at: the generation the report is made as of, or None (each run's last).
    :ivar behind: ``(condition, seed)`` of the runs left out because they have not reached ``at``.
    :ivar reevaluated: evo-devo conditions whose final fitness is that of their adult re-evaluation.
    :ivar conditions: in report order; the first is the reference.
    :ivar final: per run: ``condition, seed, final, rolled`` (``final_fitness.csv``).
    :ivar summary: per run: its champion and genealogy (:func:`genealogy_summary`).
    :ivar curves: per run and generation, the final fitness as a moving window (Fig. 3B).
    :ivar table: per condition (index): ``runs, generations, mean, half`` (99 % CI), ``median,
        p, shapiro_p`` (against the reference; NaN for it), ``rolled, genealogy_mean,
        genealogy_half, pearson_r, pearson_p``.
    :ivar paired: per tested pair: ``condition, against, seeds, final_higher, final_p,
        genealogy_higher, genealogy_n, genealogy_p, rolling_reference, rolling_other,
        rolling_n, mcnemar_p``.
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


def paper_tables(condition_dirs, at: int | None = None, pairs=()) -> PaperTables:
    """Every number of the 2D report (see :class:`PaperTables` and :func:`report`)."""
    frame = load_records(*condition_dirs)
    known = _conditions(frame)
    pairs = [tuple(pair) for pair in pairs]
    for pair in pairs:
        if len(pair) != 2 or pair[0] == pair[1] or not set(pair) <= set(known):
            raise ValueError(f"a pair is two different conditions among {known}, got {pair!r}")
    frame, behind = as_of(frame, at)
    final, reevaluated = final_fitness(frame), []
    if at is None:                                     # re-evaluations are of the last generations
        final, reevaluated = _with_adult_reevaluations(final, condition_dirs)
    order = {c: i for i, c in enumerate(_conditions(frame))}
    final = final.sort_values(["condition", "seed"], key=lambda col: col.map(order) if col.name == "condition"
                              else col).reset_index(drop=True)
    summary = genealogy_summary(frame)
    conditions = _conditions(final)
    tested = list(dict.fromkeys([(c, conditions[0]) for c in conditions[1:]] + pairs))
    return PaperTables(frame, at, behind, reevaluated, conditions, final, summary, final_fitness_curve(frame),
                       _condition_table(frame, final, summary, conditions), _paired_table(final, summary, tested))


def render_report(t: PaperTables, figures) -> str:
    """The markdown of ``report.md`` from :func:`paper_tables`; ``figures``: the figures' names."""
    at, behind, conditions = t.at, t.behind, t.conditions
    as_of_text = "" if at is None else (
        f" As of generation {at}: later generations are left out"
        + (f"; {len(behind)} runs have not reached it and are left out too "
           f"({', '.join(f'{c} seed {s}' for c, s in behind)})." if behind else "."))
    lines = ["# devoevo report" + ("" if at is None else f", generation {at}"), "",
             f"Final fitness: mean of the {FINAL_BEST} best fitnesses of the last {FINAL_WINDOW} generations "
             f"of each run; 99 % CI of the mean over runs; p: paired Wilcoxon signed-rank test against "
             f"`{conditions[0]}` on common seeds (Shapiro-Wilk p of the differences alongside); "
             f"significance at {ALPHA}. Rolling: the run's champion (the best individual of its last "
             f"{FINAL_WINDOW} generations) rolled; genealogy distance: the champion's, from the initial "
             f"population, mean ± 99 % CI over runs (the paper's Fig. 5A); r (p): Pearson correlation "
             f"of the champion's genealogy distance and its fitness over the runs (Fig. 5D)."
             + (f" Evo-devo conditions ({', '.join(t.reevaluated)}): their last {FINAL_WINDOW} generations "
                f"re-evaluated on the adult robot." if t.reevaluated else "") + as_of_text, "",
             "| condition | runs | generations | final fitness (mean ± 99 % CI) | median | p vs first | "
             "Shapiro p | rolling | genealogy distance (mean ± 99 % CI) | r (genealogy, fitness) (p) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for row in t.table.itertuples():
        c = row.Index
        if c == conditions[0]:
            p = shapiro = "—"
        else:
            p = f"{row.p:.3g} {stars(row.p)}"
            shapiro = f"{row.shapiro_p:.3g}"
        lines.append(f"| {c} | {row.runs} | {row.generations} | {row.mean:.2f} ± {row.half:.2f} | "
                     f"{row.median:.2f} | {p} | {shapiro} | {row.rolled}/{row.runs} | "
                     f"{row.genealogy_mean:.2f} ± {row.genealogy_half:.2f} | "
                     f"{row.pearson_r:.2f} ({_p(row.pearson_p)}) |")
    if len(t.paired):
        lines += ["", "## Paired, seed by seed", "",
                  "Pairs: the common seeds on which the condition's value is higher than its reference's. "
                  "Wilcoxon signed-rank p for final fitness and genealogy distance; exact McNemar p for "
                  "rolling (a two-sided binomial test on the pairs where one champion rolls and the other "
                  "does not).", "",
                  "| condition | against | seeds | final fitness higher | p | genealogy distance higher | p | "
                  "rolling (reference → condition) | McNemar p |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in t.paired.itertuples():
            lines.append(f"| {r.condition} | {r.against} | {r.seeds} | {r.final_higher}/{r.seeds} | "
                         f"{_p(r.final_p)} | {r.genealogy_higher}/{r.genealogy_n} | {_p(r.genealogy_p)} | "
                         f"{r.rolling_reference} → {r.rolling_other} of {r.rolling_n} | {r.mcnemar_p:.3g} |")
    lines += ["", "Tables: `final_fitness.csv` (each run's final fitness and whether its champion rolled), "
              "`final_fitness_curve.csv` (Fig. 3B's bold curves: per generation, the mean over each "
              "condition's runs of the final fitness as a moving window).", "", "## Figures", ""]
    for name in figures:
        lines.append(f"![{name}]({name}.png)")
        lines.append("")
    return "\n".join(lines)


def report(condition_dirs, out, at: int | None = None, pairs=()) -> Path:
    """Every figure (PNG and SVG) and ``report.md``, a table of final fitness per condition.

    :param at: report the runs as of this generation (e.g. the end of development, or a
        study still running): generations after it are left out, and so are the runs that
        have not reached it yet (the report lists them).
    :param pairs: ``(condition, reference)`` pairs to test seed by seed besides each
        condition against the first (e.g. a condition on two solvers).
    """
    out = Path(out)
    t = paper_tables(condition_dirs, at, pairs)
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
        _save(fig, out, name)
    (out / "report.md").write_text(render_report(t, figures))
    t.final.to_csv(out / "final_fitness.csv", index=False)
    mean_final_fitness_curve(t.curves).to_csv(out / "final_fitness_curve.csv", index_label="generation")
    return out / "report.md"
