"""The paper's report of 2D runs: every figure, ``report.md`` and its tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from agents.analysis.figures import (
    _save, figure_final_boxplots, figure_final_fitness_curves, figure_fitness_vs_evaluations,
    figure_genealogy_fitness, figure_genealogy_pca, figure_mutation_distance, figure_rolling_split, figure_runs,
)
from agents.analysis.measures import (
    FINAL_BEST, FINAL_WINDOW, final_fitness, final_fitness_curve, genealogy_fitness_correlation,
    genealogy_summary, mean_final_fitness_curve,
)
from agents.analysis.statistics import ALPHA, _p, mean_with_ci, paired_by_seed, paired_rolling, stars
from agents.records import load_records


def report(condition_dirs, out, at: int | None = None, pairs=()) -> Path:
    """Every figure (PNG and SVG) and ``report.md``, a table of final fitness per condition.

    :param at: report the runs as of this generation (e.g. the end of development, or a
        study still running): generations after it are left out, and so are the runs that
        have not reached it yet (the report lists them).
    :param pairs: ``(condition, reference)`` pairs to test seed by seed besides each
        condition against the first (e.g. a condition on two solvers).
    """
    out = Path(out)
    frame = load_records(*condition_dirs)
    known = list(dict.fromkeys(frame.condition))
    pairs = [tuple(pair) for pair in pairs]
    for pair in pairs:
        if len(pair) != 2 or pair[0] == pair[1] or not set(pair) <= set(known):
            raise ValueError(f"a pair is two different conditions among {known}, got {pair!r}")
    behind = []
    if at is not None:
        if isinstance(at, bool) or not isinstance(at, (int, np.integer)) or at < 1:
            raise ValueError(f"at must be a generation >= 1, got {at!r}")
        reached = frame.groupby(["condition", "seed"]).generation.transform("max") >= at
        behind = sorted({(c, int(s)) for c, s in frame.loc[~reached, ["condition", "seed"]].itertuples(index=False)})
        frame = frame[reached & (frame.generation <= at)]
        if frame.empty:
            raise ValueError(f"no run has reached generation {at} yet")
    final = final_fitness(frame)
    # evo-devo conditions: final fitness is that of their re-evaluation on the adult robot
    reevaluated = []
    for d in condition_dirs if at is None else []:       # re-evaluations are of the last generations
        try:
            adult = load_records(d, adult_reevaluation=True)
        except FileNotFoundError:
            continue
        reevaluated.append(adult.condition.iloc[0])
        final = pd.concat([final[final.condition != adult.condition.iloc[0]], final_fitness(adult)])
    order = {c: i for i, c in enumerate(dict.fromkeys(frame.condition))}
    final = final.sort_values(["condition", "seed"], key=lambda col: col.map(order) if col.name == "condition"
                              else col).reset_index(drop=True)
    summary = genealogy_summary(frame)
    corr = genealogy_fitness_correlation(summary).set_index("condition")
    curves = final_fitness_curve(frame)
    figures = {
        "fig3a_runs": figure_runs(frame),
        "fig3b_fitness": figure_final_fitness_curves(frame, curves=curves),
        "fig3c_final_fitness": figure_final_boxplots(final),
        "fig4_rolling": figure_rolling_split(final),
        "fig5a_genealogy_pca": figure_genealogy_pca(frame),
        "fig5b_mutation_distance": figure_mutation_distance(frame),
        "fig5d_genealogy_fitness": figure_genealogy_fitness(summary),
        "fig7c_fitness_vs_evaluations": figure_fitness_vs_evaluations(frame),
    }
    for name, fig in figures.items():
        _save(fig, out, name)
    conditions = list(dict.fromkeys(final.condition))
    as_of = "" if at is None else (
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
             + (f" Evo-devo conditions ({', '.join(reevaluated)}): their last {FINAL_WINDOW} generations "
                f"re-evaluated on the adult robot." if reevaluated else "") + as_of, "",
             "| condition | runs | generations | final fitness (mean ± 99 % CI) | median | p vs first | "
             "Shapiro p | rolling | genealogy distance (mean ± 99 % CI) | r (genealogy, fitness) (p) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    fitness_pairs = {c: paired_by_seed(final, conditions[0], c) for c in conditions[1:]}
    for c in conditions:
        f = final[final.condition == c]
        mean, half = mean_with_ci(f.final.to_numpy())
        gens = int(frame[frame.condition == c].generation.max())
        if c == conditions[0]:
            p = shapiro = "—"
        else:
            t = fitness_pairs[c]
            p = f"{t['wilcoxon_p']:.3g} {stars(t['wilcoxon_p'])}"
            shapiro = f"{t['shapiro_p']:.3g}"
        g_mean, g_half = mean_with_ci(summary[summary.condition == c].genealogy_distance.to_numpy())
        lines.append(f"| {c} | {len(f)} | {gens} | {mean:.2f} ± {half:.2f} | {f.final.median():.2f} | {p} | "
                     f"{shapiro} | {int(f.rolled.sum())}/{len(f)} | {g_mean:.2f} ± {g_half:.2f} | "
                     f"{corr.loc[c, 'pearson_r']:.2f} ({_p(corr.loc[c, 'p'])}) |")
    tested = list(dict.fromkeys([(c, conditions[0]) for c in conditions[1:]] + pairs))
    if tested:
        lines += ["", "## Paired, seed by seed", "",
                  "Pairs: the common seeds on which the condition's value is higher than its reference's. "
                  "Wilcoxon signed-rank p for final fitness and genealogy distance; exact McNemar p for "
                  "rolling (a two-sided binomial test on the pairs where one champion rolls and the other "
                  "does not).", "",
                  "| condition | against | seeds | final fitness higher | p | genealogy distance higher | p | "
                  "rolling (reference → condition) | McNemar p |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for c, reference in tested:
            fit = paired_by_seed(final, reference, c)
            gen = paired_by_seed(summary, reference, c, column="genealogy_distance")
            roll = paired_rolling(final, reference, c)
            lines.append(f"| {c} | {reference} | {fit['n']} | {fit['higher']}/{fit['n']} | "
                         f"{_p(fit['wilcoxon_p'])} | {gen['higher']}/{gen['n']} | {_p(gen['wilcoxon_p'])} | "
                         f"{roll['reference']} → {roll['other']} of {roll['n']} | {roll['mcnemar_p']:.3g} |")
    lines += ["", "Tables: `final_fitness.csv` (each run's final fitness and whether its champion rolled), "
              "`final_fitness_curve.csv` (Fig. 3B's bold curves: per generation, the mean over each "
              "condition's runs of the final fitness as a moving window).", "", "## Figures", ""]
    for name in figures:
        lines.append(f"![{name}]({name}.png)")
        lines.append("")
    (out / "report.md").write_text("\n".join(lines))
    final.to_csv(out / "final_fitness.csv", index=False)
    mean_final_fitness_curve(curves).to_csv(out / "final_fitness_curve.csv", index_label="generation")
    return out / "report.md"
