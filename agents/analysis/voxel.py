"""The voxel experiment's report (Kriegman et al. 2018's conventions)."""

from __future__ import annotations

from pathlib import Path

from agents.analysis.figures import _save, figure_median_fitness, figure_trajectories
from agents.analysis.measures import ROLLING_BODY_LENGTHS, clipped_at_zero, population_best
from agents.analysis.statistics import bootstrap_median_ci, paired_test
from agents.records import load_records


def voxel_report(condition_dirs, out, development_end=None, reference=None) -> Path:
    """The voxel experiment's figures (PNG and SVG) and ``report.md``: per condition the
    median best fitness at the end of development and at the end, with 95 % bootstrapped
    CIs, rolling runs, and paired Wilcoxon tests against ``reference`` (default: the first).
    Negative fitness counts as 0 in the figures and the table, as in Kriegman's plots."""
    out = Path(out)
    signed = population_best(load_records(*condition_dirs))
    best = clipped_at_zero(signed)                      # Kriegman's plot_main.py; the csv keeps the sign
    conditions = list(dict.fromkeys(best.condition))
    reference = reference or conditions[0]
    if reference not in conditions:
        raise ValueError(f"reference condition {reference!r} is not among {conditions}")
    figures = {"median_fitness": figure_median_fitness(best, development_end=development_end),
               "trajectories": figure_trajectories(best)}
    for name, fig in figures.items():
        _save(fig, out, name)
    last = int(best.generation.max())
    moments = [("end of development", development_end)] if development_end and development_end < last else []
    moments.append(("end", last))

    def at(condition, generation):
        """Each run's population best at ``generation`` (or its last generation before it)."""
        g = best[(best.condition == condition) & (best.generation <= generation)]
        return g.sort_values("generation").groupby("seed").best.last()

    lines = [f"# Voxel robots: {', '.join(conditions)}", "",
             f"Best fitness in the population (body lengths), median over runs with its 95 % percentile-bootstrap "
             f"CI (20 000 resamples); p: paired Wilcoxon signed-rank test of `{reference}` against each condition "
             f"on common seeds; rolling: runs above {ROLLING_BODY_LENGTHS:g} body lengths at the end. "
             f"Negative fitness counts as 0, as in Kriegman et al.'s plots (`population_best.csv` keeps "
             f"the signed values).", "",
             "| condition | runs | " + " | ".join(f"{name} (gen {g}): median [95 % CI] | p" for name, g in moments)
             + " | rolling |",
             "|---|---|" + "---|---|" * len(moments) + "---|"]
    for c in conditions:
        cells = []
        for _, g in moments:
            values = at(c, g)
            median, (low, high) = bootstrap_median_ci(values.to_numpy())
            if c == reference:
                p = "—"
            else:
                ref = at(reference, g)
                common = values.index.intersection(ref.index)
                p = f"{paired_test(ref[common].to_numpy(), values[common].to_numpy())['wilcoxon_p']:.3g}" \
                    if len(common) >= 2 else "—"
            cells.append(f"{median:.2f} [{low:.2f}, {high:.2f}] | {p}")
        runs = at(c, last)
        lines.append(f"| {c} | {len(runs)} | " + " | ".join(cells)
                     + f" | {int((runs > ROLLING_BODY_LENGTHS).sum())}/{len(runs)} |")
    short = best.groupby(["condition", "seed"]).generation.max()
    short = short[short < last]
    if len(short):
        lines += ["", f"Runs that stopped before generation {last} (their last generation counts): "
                  + ", ".join(f"{c} seed {s} at {g}" for (c, s), g in short.items()) + "."]
    lines += ["", "## Figures", ""] + [f"![{name}]({name}.png)\n" for name in figures]
    (out / "report.md").write_text("\n".join(lines))
    signed.to_csv(out / "population_best.csv", index=False)
    return out / "report.md"
