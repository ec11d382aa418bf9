"""The paper's analyses of run records, and the figures drawn from them.

All functions take the DataFrame of :func:`agents.records.load_records`
(columns ``condition, seed, generation, member, parent, fitness, rolled,
genotype, ...``) and use scipy for the statistics.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from agents.records import load_records

FINAL_WINDOW = 50       # generations over which final fitness is taken
FINAL_BEST = 10         # ... as the mean of this many best fitnesses
ALPHA = 0.01


# --- fitness ------------------------------------------------------------------

def best_per_generation(frame) -> pd.DataFrame:
    """Best fitness of each generation of each run: columns condition, seed, generation, best."""
    grouped = frame.groupby(["condition", "seed", "generation"], sort=True)["fitness"].max()
    return grouped.rename("best").reset_index()


def _champion_row(run: pd.DataFrame, window: int = FINAL_WINDOW) -> pd.Series:
    """The record of the best individual of the run's last ``window`` generations (the first of equals)."""
    last = run[run.generation > run.generation.max() - window]
    return last.loc[last.fitness.idxmax()]


def final_fitness(frame, window: int = FINAL_WINDOW, best: int = FINAL_BEST) -> pd.DataFrame:
    """Per run: the mean of the ``best`` best fitnesses of its last ``window`` generations,
    and whether the best of them (the run's :func:`champion`) rolled.  Columns condition,
    seed, final, rolled."""
    rows = []
    for (condition, seed), run in frame.groupby(["condition", "seed"], sort=False):
        last = run[run.generation > run.generation.max() - window]
        top = last.nlargest(best, "fitness")
        rows.append({"condition": condition, "seed": seed, "final": float(top.fitness.mean()),
                     "rolled": bool(_champion_row(run, window).rolled)})
    return pd.DataFrame(rows)


def final_fitness_curve(frame, window: int = FINAL_WINDOW, best: int = FINAL_BEST) -> pd.DataFrame:
    """The final fitness as a moving window (the paper's Fig. 3B): per run and generation g,
    the mean of the ``best`` best fitnesses of generations g - window + 1 .. g (of all there
    are before generation ``window``).  At a run's last generation it is its
    :func:`final_fitness`.  Columns condition, seed, generation, final."""
    rows = []
    for (condition, seed), run in frame.groupby(["condition", "seed"], sort=False):
        first = int(run.generation.min())
        n = int(run.generation.max()) - first + 1
        # each generation's `best` best fitnesses (NaN where it has fewer), then windows of them
        top = np.full((n, best), np.nan)
        ranked = run.sort_values("fitness", ascending=False, kind="stable")
        rank = ranked.groupby("generation").cumcount().to_numpy()
        keep = rank < best
        top[ranked.generation.to_numpy()[keep] - first, rank[keep]] = ranked.fitness.to_numpy()[keep]
        padded = np.vstack([np.full((window - 1, best), np.nan), top])
        windows = np.lib.stride_tricks.sliding_window_view(padded, window, axis=0).reshape(n, -1)
        descending = -np.sort(-windows, axis=1)[:, :best]          # NaN sorts last
        rows.append(pd.DataFrame({"condition": condition, "seed": seed,
                                  "generation": np.arange(first, first + n),
                                  "final": np.nanmean(descending, axis=1)}))
    return pd.concat(rows, ignore_index=True)


def mean_with_ci(values, confidence: float = 0.99, axis: int = 0):
    """Mean over ``axis`` and the half-width of its Student-t confidence interval."""
    values = np.asarray(values, dtype=float)
    n = values.shape[axis]
    mean = values.mean(axis=axis)
    if n < 2:
        return mean, np.zeros_like(mean)
    return mean, stats.sem(values, axis=axis) * stats.t.ppf(0.5 + confidence / 2, n - 1)


def bootstrap_median_ci(values, confidence: float = 0.95, resamples: int = 20_000, seed: int = 0):
    """Median and its percentile-bootstrap confidence interval (the 3D figures' convention)."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2:
        m = float(np.median(values))
        return m, (m, m)
    result = stats.bootstrap((values,), np.median, n_resamples=resamples, confidence_level=confidence,
                             method="percentile", random_state=np.random.default_rng(seed))
    return float(np.median(values)), (float(result.confidence_interval.low), float(result.confidence_interval.high))


def paired_test(a, b) -> dict:
    """Paired comparison of two conditions' per-seed values (b - a).

    Shapiro-Wilk on the differences, then the Wilcoxon signed-rank test (the
    paper's choice, since differences are often not normal).
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    out = {"n": len(d), "higher": int((d > 0).sum()),
           "mean_difference": float(d.mean()) if len(d) else float("nan"),
           "shapiro_p": float("nan"), "wilcoxon_p": float("nan")}
    if len(d) >= 3:
        out["shapiro_p"] = float(stats.shapiro(d).pvalue)
    if len(d) >= 1 and np.any(d != 0):
        out["wilcoxon_p"] = float(stats.wilcoxon(a, b).pvalue)
    return out


def _common_seeds(table: pd.DataFrame, reference: str, other: str, column: str):
    a = table[table.condition == reference].set_index("seed")[column]
    b = table[table.condition == other].set_index("seed")[column]
    seeds = a.index.intersection(b.index)
    return a.loc[seeds].to_numpy(), b.loc[seeds].to_numpy()


def paired_by_seed(table: pd.DataFrame, reference: str, other: str, column: str = "final") -> dict:
    """:func:`paired_test` of ``other`` against ``reference`` on their common seeds, of
    ``column`` (final fitness by default; or, say, a genealogy summary's ``genealogy_distance``)."""
    return paired_test(*_common_seeds(table, reference, other, column))


def paired_rolling(table: pd.DataFrame, reference: str, other: str) -> dict:
    """Do ``other``'s champions roll more often than ``reference``'s on the same seeds?

    The exact McNemar test: of the discordant pairs (one champion rolls, the other does
    not), how many roll in ``other``, against a fair coin (two-sided binomial test).
    """
    a, b = (x.astype(bool) for x in _common_seeds(table, reference, other, "rolled"))
    only_other, only_reference = int((b & ~a).sum()), int((a & ~b).sum())
    discordant = only_other + only_reference
    p = float(stats.binomtest(only_other, discordant).pvalue) if discordant else 1.0
    return {"n": len(a), "reference": int(a.sum()), "other": int(b.sum()),
            "only_other": only_other, "only_reference": only_reference, "mcnemar_p": p}


def _p(p: float) -> str:
    """A p-value for a table; "—" where there is none (every pair equal)."""
    return f"{p:.3g}" if np.isfinite(p) else "—"


def stars(p: float, alpha: float = ALPHA) -> str:
    if not np.isfinite(p) or p >= alpha:
        return "n.s."
    return "***" if p < alpha / 10 else "**" if p < alpha / 2 else "*"


# --- genealogies ----------------------------------------------------------------

def lineage_table(run: pd.DataFrame) -> pd.DataFrame:
    """One row per individual of a run: member, parent, birth generation, genotype, mutation distance.

    An individual's birth is its first record; later records with
    ``parent == member`` are re-evaluations of a surviving parent.
    """
    births = run.sort_values(["generation", "index"]).drop_duplicates("member", keep="first")
    births = births.set_index("member")
    genotypes = {m: np.asarray(g, dtype=float) for m, g in births.genotype.items()}
    distance = {}
    for m, p in births.parent.items():
        distance[m] = float(np.linalg.norm(genotypes[m] - genotypes[p])) if p >= 0 and p in genotypes else 0.0
    table = births[["parent", "generation"]].rename(columns={"generation": "born"}).copy()
    table["mutation_distance"] = pd.Series(distance)
    table["genotype"] = pd.Series(genotypes)
    return table


def ancestry(lineage: pd.DataFrame, member: int) -> list[int]:
    """Member ids from the initial ancestor down to ``member``."""
    chain = [int(member)]
    seen = {int(member)}
    while True:
        parent = int(lineage.at[chain[-1], "parent"])
        if parent < 0 or parent == chain[-1] or parent not in lineage.index or parent in seen:
            break
        chain.append(parent)
        seen.add(parent)
    return chain[::-1]


def genealogy_distance(lineage: pd.DataFrame, member: int, since_generation: int = 0) -> float:
    """Sum of the mutation distances along ``member``'s ancestry (births after ``since_generation``)."""
    chain = ancestry(lineage, member)
    return float(sum(lineage.at[m, "mutation_distance"] for m in chain if lineage.at[m, "born"] > since_generation))


def champion(run: pd.DataFrame, window: int = FINAL_WINDOW) -> int:
    """The member with the best fitness in the run's last ``window`` generations."""
    return int(_champion_row(run, window).member)


def champion_mutation_distances(run: pd.DataFrame) -> np.ndarray:
    """Per generation (1..G): the mutation distance of the champion's ancestor born then (0 if none)."""
    lineage = lineage_table(run)
    out = np.zeros(int(run.generation.max()))
    for m in ancestry(lineage, champion(run)):
        born = int(lineage.at[m, "born"])
        out[born - 1] += lineage.at[m, "mutation_distance"]
    return out


def rolling_mean(values, window: int = 101) -> np.ndarray:
    """Centred moving average (shorter windows at the ends)."""
    return pd.Series(values).rolling(window, center=True, min_periods=1).mean().to_numpy()


def genealogy_summary(frame) -> pd.DataFrame:
    """Per run: its champion (the best individual of the last 50 generations), the champion's
    fitness, whether it rolled, its genealogy distance from the initial population, and the
    run's final fitness.  Columns condition, seed, champion, fitness, rolled,
    genealogy_distance, final."""
    final = final_fitness(frame).set_index(["condition", "seed"])
    rows = []
    for (condition, seed), run in frame.groupby(["condition", "seed"], sort=False):
        lineage = lineage_table(run)
        best = _champion_row(run)
        c = int(best.member)
        rows.append({"condition": condition, "seed": seed, "champion": c, "fitness": float(best.fitness),
                     "rolled": bool(best.rolled), "genealogy_distance": genealogy_distance(lineage, c),
                     "final": final.loc[(condition, seed), "final"]})
    return pd.DataFrame(rows)


def genealogy_fitness_correlation(summary: pd.DataFrame) -> pd.DataFrame:
    """Pearson r (and p) between the champion's genealogy distance and its fitness, within each
    condition (the paper's Fig. 5D: "the fitness of the best individual ... (chosen within the
    last 50 generations) to its genealogy distance to its ancestor in the initial population")."""
    rows = []
    for condition, group in summary.groupby("condition", sort=False):
        if len(group) >= 3 and group.genealogy_distance.std() > 0 and group.fitness.std() > 0:
            r = stats.pearsonr(group.genealogy_distance, group.fitness)
            rows.append({"condition": condition, "pearson_r": float(r.statistic), "p": float(r.pvalue)})
        else:
            rows.append({"condition": condition, "pearson_r": float("nan"), "p": float("nan")})
    return pd.DataFrame(rows)


def pca(points: np.ndarray, components: int = 2) -> np.ndarray:
    """Project points (n, d) on their first principal components (centred SVD)."""
    x = np.asarray(points, dtype=float)
    x = x - x.mean(axis=0)
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    xy = x @ vt[:components].T
    # fewer points (or genes) than components: the missing components are 0
    return np.pad(xy, ((0, 0), (0, components - xy.shape[1])))


# --- figures ------------------------------------------------------------------------

def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out: Path, name: str, formats=("png", "svg")) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in formats:
        path = out / f"{name}.{ext}"
        fig.savefig(path, dpi=130)
        paths.append(path)
    _plt().close(fig)
    return paths


def _conditions(frame):
    return list(dict.fromkeys(frame.condition))


MIN_RUNS_FOR_BAND = 5      # fewer runs than this get no confidence band: their lines are shown instead


def bootstrap_mean_band(values, confidence: float = 0.99, resamples: int = 4000, seed: int = 0):
    """Percentile-bootstrap CI of the mean over the columns of ``values`` (points x runs), per row.

    Returns ``(low, high)``, each within the row's [min, max] (a resampled mean
    cannot leave the data's range; clipped all the same against rounding).
    """
    values = np.asarray(values, dtype=float)
    n = values.shape[1]
    rng = np.random.default_rng(seed)
    # each resample as how often it draws each run: means = values @ counts / n, no (points x resamples x runs) array
    counts = rng.multinomial(n, np.full(n, 1.0 / n), size=resamples).T          # (runs, resamples)
    tail = (1.0 - confidence) / 2
    low, high = np.empty(len(values)), np.empty(len(values))
    for start in range(0, len(values), 500):                                     # 500 points at a time
        means = values[start:start + 500] @ counts / n                           # (points, resamples)
        low[start:start + 500], high[start:start + 500] = np.quantile(means, [tail, 1.0 - tail], axis=1)
    return (np.clip(low, values.min(axis=1), values.max(axis=1)),
            np.clip(high, values.min(axis=1), values.max(axis=1)))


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


def _runs_of(curves: pd.DataFrame, condition) -> pd.DataFrame:
    """One condition's :func:`final_fitness_curve`, a column per seed."""
    return curves[curves.condition == condition].pivot(index="generation", columns="seed", values="final")


def mean_final_fitness_curve(curves: pd.DataFrame) -> pd.DataFrame:
    """Fig. 3B's bold curves: per generation (rows) the mean over each condition's runs (columns)
    of :func:`final_fitness_curve`, at the generations all its runs have reached."""
    return pd.DataFrame({c: _runs_of(curves, c).dropna().mean(axis=1) for c in _conditions(curves)})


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
        ax.axhspan(mean - half, mean + half, color="C0", alpha=0.12)
        ax.axhline(mean, color="C0", ls="--", lw=0.8)
    ax.set_ylabel("final fitness (m)")
    ax.set_title(f"Final fitness; stars: paired Wilcoxon vs {conditions[0]}", fontsize=10)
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
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    _plt().close(fig)
    return out


# --- the voxel robot's figures (Kriegman et al. 2018's conventions) ----------------------

ROLLING_BODY_LENGTHS = 30.0     # the paper's split of voxel gaits: shuffling below, rolling above


def population_best(frame) -> pd.DataFrame:
    """Fitness of the best member of the population at each generation of each run.

    Runs that re-evaluate their survivors (a member id recorded in several
    generations) hold every member's current fitness in each generation.  Runs
    that do not re-evaluate record only the newcomers, but always keep their
    best member, so the population's best is the best found so far.  Columns
    condition, seed, generation, best.
    """
    rows = []
    for (condition, seed), run in frame.groupby(["condition", "seed"], sort=False):
        best = run.groupby("generation")["fitness"].max().sort_index()
        if not run.member.duplicated().any():
            best = best.cummax()
        rows.append(pd.DataFrame({"condition": condition, "seed": seed, "generation": best.index,
                                  "best": best.to_numpy()}))
    return pd.concat(rows, ignore_index=True)


def clipped_at_zero(best: pd.DataFrame) -> pd.DataFrame:
    """A :func:`population_best` table with negative fitness set to 0, as Kriegman's
    ``plot_main.py`` plots it (``df.fitness <= 0 -> 0``); the records keep the signed values."""
    return best.assign(best=best.best.clip(lower=0.0))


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
        ci = stats.bootstrap((values,), np.median, axis=1, n_resamples=resamples, batch=1000,
                             confidence_level=confidence, method="percentile",
                             random_state=np.random.default_rng(0)).confidence_interval
        bands[condition] = (index.to_numpy(), np.median(values, axis=1), ci.low, ci.high)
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


def figure_trajectories(best, threshold: float = ROLLING_BODY_LENGTHS, unit: str = "body lengths"):
    """Every run's best fitness over generations (a :func:`population_best` table), one panel
    per condition, coloured by where it ends: shuffling (below ``threshold``) or rolling (above);
    negative fitness drawn as 0, as in Kriegman's plots."""
    plt = _plt()
    best = clipped_at_zero(best)
    conditions = list(dict.fromkeys(best.condition))
    fig, axes = plt.subplots(1, len(conditions), figsize=(4.2 * len(conditions), 3.6), sharey=True, squeeze=False)
    for ax, condition in zip(axes[0], conditions):
        group = best[best.condition == condition]
        counts = {False: 0, True: 0}
        for _, run in group.groupby("seed"):
            rolls = bool(run.best.iloc[-1] > threshold)
            counts[rolls] += 1
            ax.plot(run.generation, run.best, color="C3" if rolls else "C0", lw=0.8, alpha=0.7)
        ax.axhline(threshold, color="0.5", ls="--", lw=0.8)
        ax.set_title(f"{condition}: {counts[False]} shuffling, {counts[True]} rolling", fontsize=10)
        ax.set_xlabel("generation")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel(f"best fitness ({unit}); blue < {threshold:g} < red")
    fig.tight_layout()
    return fig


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


# --- the report ------------------------------------------------------------------------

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
