"""The report's figures (matplotlib, Agg), each a function of tables of run records."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from agents.analysis.measures import (
    BEHAVIOURS, FINAL_BEST, FINAL_WINDOW, HIGH_ROLLING_BODY_LENGTHS, ROLLING_BODY_LENGTHS, _conditions, _runs_of,
    ancestry, best_per_generation, behaviour, champion_mutation_distances, clipped_at_zero, final_fitness_curve,
    genealogy_fitness_correlation, lineage_table, rolling_mean,
)
from agents.analysis.statistics import (
    bootstrap_ci, bootstrap_mean_band, bootstrap_median_ci, mean_with_ci, paired_by_seed, pca, stars,
)
from agents.records import load_records


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, out: Path, name: str, formats=("png", "svg")) -> list[Path]:
    """Write ``fig`` as ``out/name.png`` and ``.svg`` (folders made as needed), then close it."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in formats:
        path = out / f"{name}.{ext}"
        fig.savefig(path, dpi=130)
        paths.append(path)
    _plt().close(fig)
    return paths


MIN_RUNS_FOR_BAND = 5      # fewer runs than this get no confidence band: their lines are shown instead


def _runs_and_mean(ax, x, table, label, colour, confidence, min_runs: int = MIN_RUNS_FOR_BAND,
                   x_of_run=None) -> bool:
    """Each run (a column of ``table``) as a thin line, their mean in bold, and the mean's
    bootstrapped CI band if there are at least ``min_runs`` runs.  Returns whether a band was drawn.

    :param x_of_run: optional ``{run: x values}`` for runs longer than ``x`` (drawn whole).
    """
    for run in table.columns:
        rx, ry = (x, table[run].to_numpy()) if x_of_run is None else x_of_run[run]
        # rasterized: many runs' lines would make the SVG megabytes; the mean and band stay vector
        ax.plot(rx, ry, color=colour, lw=0.6, alpha=0.35, zorder=1, rasterized=True)
    values = table.to_numpy()
    ax.plot(x, values.mean(axis=1), color=colour, lw=2.2, label=label, zorder=3)
    if values.shape[1] < min_runs:
        return False
    low, high = bootstrap_mean_band(values, confidence)
    ax.fill_between(x, low, high, color=colour, alpha=0.2, linewidth=0, zorder=2)
    return True


def _band_title(what: str, banded: list[bool], confidence: float, min_runs: int = MIN_RUNS_FOR_BAND) -> str:
    if all(banded):
        return f"{what}: mean (bold), runs (thin), {confidence:.0%} bootstrapped CI of the mean"
    if any(banded):
        return (f"{what}: mean (bold), runs (thin); {confidence:.0%} bootstrapped CI of the mean "
                f"where >= {min_runs} runs")
    return f"{what}: mean (bold) and each run (thin)"


def _best_tables(frame, condition):
    """The condition's best-per-generation table (generations x seeds, up to its shortest run)
    and each run whole."""
    best = best_per_generation(frame)
    wide = best[best.condition == condition].pivot(index="generation", columns="seed", values="best")
    whole = {seed: (wide[seed].dropna().index, wide[seed].dropna().to_numpy()) for seed in wide.columns}
    return wide.dropna(), whole


def figure_fitness_curves(frame, ax=None, confidence=0.99, min_runs: int = MIN_RUNS_FOR_BAND):
    """Best-of-generation fitness per condition (``devoevo plot``; the paper's Fig. 3B is
    :func:`figure_final_fitness_curves`): every run as a thin line, the mean over runs in bold,
    and, with at least ``min_runs`` runs, the mean's bootstrapped CI."""
    plt = _plt()
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 4.2))
    banded = []
    for i, condition in enumerate(_conditions(frame)):
        table, whole = _best_tables(frame, condition)
        banded.append(_runs_and_mean(ax, table.index, table, f"{condition} ({table.shape[1]} runs)",
                                     f"C{i % 10}", confidence, min_runs, x_of_run=whole))
    ax.set_xlabel("generation")
    ax.set_ylabel("best fitness of the generation (m)")
    ax.set_title(_band_title("Best fitness", banded, confidence, min_runs), fontsize=10)
    ax.legend(frameon=False, fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def figure_final_fitness_curves(frame, ax=None, confidence=0.99, min_runs: int = MIN_RUNS_FOR_BAND,
                                window: int = FINAL_WINDOW, best: int = FINAL_BEST, curves=None):
    """The paper's Fig. 3B: the final fitness as a moving window (:func:`final_fitness_curve`,
    the mean of the ten best of the last 50 generations) per condition; every run as a thin
    line, the mean over runs in bold and, with at least ``min_runs`` runs, its bootstrapped CI.
    ``curves``: :func:`final_fitness_curve` of ``frame``, if already computed."""
    plt = _plt()
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 4.2))
    if curves is None:
        curves = final_fitness_curve(frame, window, best)
    banded = []
    for i, condition in enumerate(_conditions(frame)):
        wide = _runs_of(curves, condition)
        whole = {seed: (wide[seed].dropna().index, wide[seed].dropna().to_numpy()) for seed in wide.columns}
        table = wide.dropna()
        banded.append(_runs_and_mean(ax, table.index, table, f"{condition} ({table.shape[1]} runs)",
                                     f"C{i % 10}", confidence, min_runs, x_of_run=whole))
    ax.set_xlabel("generation")
    ax.set_ylabel(f"final fitness (m): mean of the {best} best\nof the last {window} generations")
    ax.set_title(_band_title("Final fitness", banded, confidence, min_runs), fontsize=10)
    ax.legend(frameon=False, fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def figure_runs(frame, seed=None):
    """Every member's fitness over generations, one panel per condition, one seed (Fig. 3A)."""
    plt = _plt()
    conditions = _conditions(frame)
    seed = frame.seed.min() if seed is None else seed
    fig, axes = plt.subplots(1, len(conditions), figsize=(4.5 * len(conditions), 3.5), sharey=True, squeeze=False)
    for ax, condition in zip(axes[0], conditions):
        run = frame[(frame.condition == condition) & (frame.seed == seed)]
        shown = run[run.fitness >= 0]
        ax.scatter(shown.generation, shown.fitness, s=2, alpha=0.4, c=np.where(shown.rolled, "C3", "C0"),
                   rasterized=True)  # tens of thousands of points: vector would be megabytes
        ax.set_title(f"{condition}, seed {seed}")
        ax.set_xlabel("generation")
    axes[0, 0].set_ylabel("fitness (m); red: rolled; negative not shown")
    fig.tight_layout()
    return fig


def figure_final_boxplots(final: pd.DataFrame):
    """Final fitness per condition, significance stars against the first condition (Fig. 3C)."""
    plt = _plt()
    conditions = list(dict.fromkeys(final.condition))
    data = [final[final.condition == c].final.to_numpy() for c in conditions]
    fig, ax = plt.subplots(figsize=(max(4, 1.3 * len(conditions) + 2), 4))
    notch = all(len(d) >= 8 for d in data)
    # notches: the 99 % bootstrapped confidence interval of the median, as in the paper
    intervals = [bootstrap_median_ci(d, 0.99, 5000)[1] for d in data] if notch else None
    ax.boxplot(data, notch=notch, conf_intervals=intervals, flierprops={"marker": "D", "markersize": 4})
    ax.set_xticks(range(1, len(conditions) + 1), conditions, rotation=20)
    top = max(np.max(d) for d in data if len(d))
    for i, c in enumerate(conditions[1:], start=2):
        t = paired_by_seed(final, conditions[0], c)
        ax.text(i, top, stars(t["wilcoxon_p"]), ha="center", va="bottom")
    if len(data[0]):
        mean, half = mean_with_ci(data[0])
        if np.isfinite(half):
            ax.axhspan(mean - half, mean + half, color="C0", alpha=0.12)
        ax.axhline(mean, color="C0", ls="--", lw=0.8)
    ax.set_ylabel("final fitness (m)")
    ax.set_title(f"Final fitness; stars: paired Wilcoxon vs {conditions[0]}", fontsize=10)
    fig.tight_layout()
    return fig


def figure_paired(final: pd.DataFrame, reference: str, condition: str, groups=None, unit: str = "m"):
    """Final fitness seed by seed: a line per seed from ``reference`` to ``condition`` (left), and
    the paired differences sorted (right).  ``groups``: optional ``{label: seeds}``, each drawn in
    its own colour (e.g. a first look and its replication); ``unit``: of the fitness."""
    plt = _plt()
    table = final.pivot(index="seed", columns="condition", values="final")[[reference, condition]].dropna()
    groups = groups or {"": table.index}
    colour_of = {int(s): f"C{i}" for i, seeds in enumerate(groups.values()) for s in seeds}
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 4), gridspec_kw={"width_ratios": [1, 1.6]})
    for seed, row in table.iterrows():
        left.plot([0, 1], [row[reference], row[condition]], color=colour_of.get(int(seed), "grey"),
                  lw=0.9, alpha=0.7, marker="o", ms=3)
    left.set_xticks([0, 1], [reference, condition])
    left.set_xlim(-0.3, 1.3)
    left.set_ylabel(f"final fitness ({unit})")
    left.set_title("each seed's pair", fontsize=10)
    difference = (table[condition] - table[reference]).sort_values()
    right.bar(range(len(difference)), difference.to_numpy(),
              color=[colour_of.get(int(s), "grey") for s in difference.index])
    right.axhline(0, color="black", lw=0.8)
    right.set_xticks([])
    right.set_xlabel("pairs, sorted by the difference")
    right.set_ylabel(f"{condition} − {reference} ({unit})")
    t = paired_by_seed(final, reference, condition)
    right.set_title(f"{t['higher']} of {t['n']} pairs higher; paired Wilcoxon p = {t['wilcoxon_p']:.2g}",
                    fontsize=10)
    handles = [plt.Line2D([], [], color=f"C{i}", lw=3) for i, label in enumerate(groups) if label]
    if handles:
        right.legend(handles, [label for label in groups if label], fontsize=8, loc="upper left")
    fig.tight_layout()
    return fig


def figure_rolling_split(final: pd.DataFrame):
    """Final fitness split into rolling (grey) and non-rolling (colour) runs (Fig. 4D-F)."""
    plt = _plt()
    conditions = list(dict.fromkeys(final.condition))
    fig, ax = plt.subplots(figsize=(max(4, 1.3 * len(conditions) + 2), 4))
    rng = np.random.default_rng(0)
    for i, c in enumerate(conditions):
        group = final[final.condition == c]
        for rolled, colour, dx in ((False, f"C{i % 10}", -0.15), (True, "0.5", 0.15)):
            values = group[group.rolled == rolled].final.to_numpy()
            if len(values) >= 8:
                ax.boxplot([values], positions=[i + dx], widths=0.25, manage_ticks=False,
                           patch_artist=True, boxprops={"facecolor": colour, "alpha": 0.5})
            else:
                ax.scatter(i + dx + rng.uniform(-0.05, 0.05, len(values)), values, color=colour, s=18)
    for i, c in enumerate(conditions):
        group = final[final.condition == c]
        ax.text(i, 0.01, f"{int(group.rolled.sum())}/{len(group)} rolled", ha="center", va="bottom",
                fontsize=8, transform=ax.get_xaxis_transform())
    ax.set_xticks(range(len(conditions)), conditions, rotation=20)
    ax.set_xlim(-0.6, len(conditions) - 0.4)
    ax.set_ylabel("final fitness (m)")
    ax.set_title("Non-rolling (colour), rolling (grey)")
    fig.tight_layout()
    return fig


def figure_genealogy_pca(frame, seed=None):
    """PCA of the champion-of-each-generation genealogy of one run per condition (Fig. 5A)."""
    plt = _plt()
    conditions = _conditions(frame)
    seed = frame.seed.min() if seed is None else seed
    fig, axes = plt.subplots(1, len(conditions), figsize=(4.2 * len(conditions), 4), squeeze=False)
    for ax, condition in zip(axes[0], conditions):
        run = frame[(frame.condition == condition) & (frame.seed == seed)]
        lineage = lineage_table(run)
        best = run.loc[run.groupby("generation").fitness.idxmax()]
        members = set()
        for m in best.member:
            members.update(ancestry(lineage, m))
        members = sorted(members)
        xy = pca(np.stack(lineage.loc[members].genotype.to_numpy()))
        pos = dict(zip(members, xy))
        for m in members:
            p = int(lineage.at[m, "parent"])
            if p in pos and p != m:
                ax.plot(*np.stack([pos[p], pos[m]]).T, color="0.7", lw=0.5, zorder=1)
        born = lineage.loc[members].born.to_numpy()
        sc = ax.scatter(xy[:, 0], xy[:, 1], c=born, cmap="viridis", s=8, zorder=2)
        ax.set_title(f"{condition}, seed {seed}")
        ax.set_xlabel("PC 1")
        ax.set_ylabel("PC 2")
        fig.colorbar(sc, ax=ax, label="birth generation")
    fig.tight_layout()
    return fig


def figure_mutation_distance(frame, window: int = 101):
    """Rolling average (101 generations) of the champion ancestry's mutation distance (Fig. 5B)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    for condition in _conditions(frame):
        runs = [champion_mutation_distances(run) for _, run in frame[frame.condition == condition].groupby("seed")]
        length = min(len(r) for r in runs)
        curve = rolling_mean(np.mean([r[:length] for r in runs], axis=0), window)
        ax.plot(np.arange(1, length + 1), curve, label=condition)
    ax.set_xlabel("generation")
    ax.set_ylabel(f"mutation distance, {window}-gen. rolling mean")
    ax.set_title("Exploration along the champion's ancestry")
    ax.legend(frameon=False, fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def figure_genealogy_fitness(summary: pd.DataFrame):
    """The champion's fitness against its genealogy distance, per condition (Fig. 5D); rolling
    champions as open circles."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4.2))
    corr = genealogy_fitness_correlation(summary).set_index("condition")
    for i, (condition, group) in enumerate(summary.groupby("condition", sort=False)):
        r = corr.loc[condition, "pearson_r"]
        colour = f"C{i % 10}"
        rolled = group.rolled.to_numpy(bool)
        ax.scatter(group.genealogy_distance[~rolled], group.fitness[~rolled], s=14, color=colour,
                   label=f"{condition} (r = {r:.2f})")
        if rolled.any():
            ax.scatter(group.genealogy_distance[rolled], group.fitness[rolled], s=18, facecolors="none",
                       edgecolors=colour, label=f"{condition}, rolled")
    ax.set_xlabel("genealogy distance of the champion")
    ax.set_ylabel("fitness of the champion (m)")
    ax.set_title("Best individual of the last 50 generations of each run", fontsize=10)
    ax.legend(frameon=False, fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def figure_fitness_vs_evaluations(frame, confidence=0.99):
    """Mean best fitness against the number of evaluations so far (Fig. 7C)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    sizes = frame.groupby(["condition", "seed", "generation"]).size().rename("n").reset_index()
    best = best_per_generation(frame).merge(sizes, on=["condition", "seed", "generation"])
    banded = []
    for i, condition in enumerate(_conditions(frame)):
        b = best[best.condition == condition]
        table = b.pivot(index="generation", columns="seed", values="best").dropna()
        evals = b.groupby("generation").n.first().cumsum().loc[table.index]
        banded.append(_runs_and_mean(ax, evals.to_numpy(), table, condition, f"C{i % 10}", confidence))
    ax.set_title(_band_title("Best fitness", banded, confidence), fontsize=10)
    ax.set_xlabel("fitness evaluations")
    ax.set_ylabel("best fitness of the generation (m)")
    ax.legend(frameon=False, fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_fitness(condition_dirs, out, confidence: float = 0.99) -> Path:
    """Best-of-generation fitness over generations (:func:`figure_fitness_curves`): each run
    thin, each condition's mean bold, a bootstrapped CI band for conditions of >= 5 runs."""
    fig = figure_fitness_curves(load_records(*condition_dirs), confidence=confidence)
    fig.tight_layout()
    out = Path(out)
    if not out.suffix:
        out = out.with_name(out.name + ".png")           # what matplotlib writes: say it
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    _plt().close(fig)
    return out


# --- the voxel robot's figures (Kriegman et al. 2018's conventions) ----------------------

def _median_bands(best: pd.DataFrame, confidence: float, resamples: int, points: int = 400) -> dict:
    """Per condition: (generations, median over runs, CI low, CI high), at most ``points`` generations
    (up to the shortest run: a median needs every run)."""
    bands = {}
    for condition in dict.fromkeys(best.condition):
        table = best[best.condition == condition].pivot(index="generation", columns="seed", values="best").dropna()
        index = table.index[np.unique(np.linspace(0, len(table) - 1, min(points, len(table))).round().astype(int))]
        values = table.loc[index].to_numpy()
        if values.shape[1] < 2:
            median = np.median(values, axis=1)
            bands[condition] = (index.to_numpy(), median, median, median)
            continue
        # batch: resamples in slices, not one (points x resamples x runs) array
        low, high = bootstrap_ci(values, np.median, confidence, resamples, seed=0, axis=1, batch=1000)
        bands[condition] = (index.to_numpy(), np.median(values, axis=1), low, high)
    return bands


def figure_median_fitness(best, confidence: float = 0.95, resamples: int = 20_000, development_end=None,
                          unit: str = "body lengths"):
    """Median over runs of the population's best fitness (a :func:`population_best` table),
    with its bootstrapped CI (Kriegman Fig. 2); negative fitness counts as 0, as in his plots."""
    plt = _plt()
    best = clipped_at_zero(best)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for condition, (x, median, low, high) in _median_bands(best, confidence, resamples).items():
        runs = best[best.condition == condition].seed.nunique()
        line, = ax.plot(x, median, label=f"{condition} ({runs} runs)")
        ax.fill_between(x, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
    if development_end and development_end < best.generation.max():
        ax.axvline(development_end, color="0.4", ls=":", lw=1)
        ax.text(development_end, 0.98, " end of development", transform=ax.get_xaxis_transform(),
                va="top", fontsize=8, color="0.3")
    ax.set_xlabel("generation")
    ax.set_ylabel(f"best fitness in the population ({unit})")
    ax.set_title(f"Median of runs, {confidence:.0%} bootstrapped CI ({resamples} resamples)", fontsize=10)
    ax.legend(frameon=False, fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


BEHAVIOUR_COLOURS = {"shuffling": "C0", "low rolling": "C1", "high rolling": "C3"}


def figure_trajectories(best, unit: str = "body lengths"):
    """Every run's best fitness over generations (a :func:`population_best` table), one panel
    per condition, coloured by the paper's class it ends in (shuffling up to 30 body lengths,
    low rolling to 65, high rolling above), with the counts per class on the right (Kriegman et
    al.'s trajectories figure); negative fitness drawn as 0, as in his plots."""
    plt = _plt()
    best = clipped_at_zero(best)
    conditions = list(dict.fromkeys(best.condition))
    fig, axes = plt.subplots(1, len(conditions), figsize=(4.6 * len(conditions), 3.6), sharey=True, squeeze=False)
    for ax, condition in zip(axes[0], conditions):
        group = best[best.condition == condition]
        counts = dict.fromkeys(BEHAVIOURS, 0)
        for _, run in group.groupby("seed"):
            kind = str(behaviour(run.best.iloc[-1]))
            counts[kind] += 1
            ax.plot(run.generation, run.best, color=BEHAVIOUR_COLOURS[kind], lw=0.8, alpha=0.7)
        for threshold in (ROLLING_BODY_LENGTHS, HIGH_ROLLING_BODY_LENGTHS):
            ax.axhline(threshold, color="0.5", ls="--", lw=0.8)
        text = "\n".join(f"{counts[kind]} {kind}" for kind in reversed(BEHAVIOURS))
        ax.text(1.02, 0.5, text, transform=ax.transAxes, fontsize=8, va="center")
        ax.set_title(condition, fontsize=10)
        ax.set_xlabel("generation")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel(f"best fitness ({unit})")
    fig.tight_layout()
    return fig


def figure_discovery(runs):
    """When the runs discover rolling (a :func:`~agents.analysis.measures.rolling_discovery`
    table): per condition, the runs whose best first rolls during development, after it (or in
    a condition that does not develop), or never, and how many of them roll at the end; beside
    it, the median generation of discovery among the runs that discover, with its 95 %
    bootstrapped CI (20 000 resamples) (the paper's starting-mass figure)."""
    plt = _plt()
    conditions = list(dict.fromkeys(runs.condition))
    fig, (ax, when) = plt.subplots(1, 2, sharey=True, figsize=(9.6, 0.8 + 0.55 * len(conditions)),
                                   gridspec_kw={"width_ratios": (3, 2)})
    parts = (("development", "C2", "during development"), ("after", "C4", "after it, or without development"),
             ("never", "0.8", "never"))
    for k, condition in enumerate(conditions):
        g = runs[runs.condition == condition]
        left = 0
        for where, colour, label in parts:
            n = int((g.discovered_in == where).sum())
            ax.barh(k, n, left=left, color=colour, label=label if k == 0 else None)
            if n:
                ax.text(left + n / 2, k, str(n), ha="center", va="center", fontsize=8)
            left += n
        ax.text(left + 0.2, k, f"{int(g.rolls_at_end.sum())}/{len(g)} roll at the end", va="center", fontsize=8)
        found = g.discovered.dropna().to_numpy()
        if len(found) > 1:
            median, (low, high) = bootstrap_median_ci(found)
            when.errorbar(median, k, xerr=[[median - low], [high - median]], fmt="o", color="k", capsize=3)
            when.text(median, k - 0.3, f"{median:g} [{low:g}, {high:g}] of {len(found)}", ha="center", fontsize=7)
        elif len(found):                                    # one run: no interval
            when.plot(found, [k], "o", color="k")
            when.text(found[0], k - 0.3, f"{found[0]:g}, one run", ha="center", fontsize=7)
    ax.set_yticks(range(len(conditions)), conditions)
    ax.invert_yaxis()
    ax.set_xlabel(f"runs: first generation whose best rolls (> {ROLLING_BODY_LENGTHS:g} body lengths)")
    ax.set_xlim(0, max(runs.groupby("condition").size().max() * 1.45, 1))
    ax.legend(fontsize=8, frameon=False, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=3)
    when.set_xscale("log")
    when.set_xlim(0.8, max(float(runs.last_generation.max()), 10.0) * 1.25)
    when.set_xlabel("discovery generation: median [95 % CI]")
    fig.tight_layout()
    return fig


def figure_champions(champions, unit: str = "body lengths"):
    """Every run's champion (a :func:`~agents.analysis.voxel.voxel_champions` table): its distance
    per condition, filled where it rolls (2 turns or more), beside the paper's classes
    (shuffling below 30 body lengths, low rolling to 65, high rolling above)."""
    plt = _plt()
    conditions = list(dict.fromkeys(champions.condition))
    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(conditions), 3.8))
    top = max(float(champions.fitness.max()), HIGH_ROLLING_BODY_LENGTHS) * 1.08
    ax.axhspan(ROLLING_BODY_LENGTHS, HIGH_ROLLING_BODY_LENGTHS, color="C3", alpha=0.07, lw=0)
    ax.axhspan(HIGH_ROLLING_BODY_LENGTHS, top, color="C3", alpha=0.15, lw=0)
    classes = ((ROLLING_BODY_LENGTHS / 2, "paper: shuffling"),
               ((ROLLING_BODY_LENGTHS + HIGH_ROLLING_BODY_LENGTHS) / 2, "low rolling"),
               ((HIGH_ROLLING_BODY_LENGTHS + top) / 2, "high rolling"))
    for y, label in classes:
        ax.text(len(conditions) - 0.45, y, label, fontsize=8, color="0.35", va="center", ha="right")
    rng = np.random.default_rng(0)
    for k, condition in enumerate(conditions):
        g = champions[champions.condition == condition]
        x = k + rng.uniform(-0.12, 0.12, len(g))
        rolls = g.rolls.to_numpy(bool)
        ax.scatter(x[~rolls], g.fitness[~rolls], facecolors="none", edgecolors="C0", label=None if k else "shuffles")
        ax.scatter(x[rolls], g.fitness[rolls], color="C3", label=None if k else "rolls (2 turns or more)")
    ax.set_xticks(range(len(conditions)), conditions)
    ax.set_xlim(-0.5, len(conditions) - 0.4)
    ax.set_ylim(min(0.0, float(champions.fitness.min()) * 1.1), top)
    ax.set_ylabel(f"champion's distance ({unit})")
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig
