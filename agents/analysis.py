"""Analyses of run records, and the figures drawn from them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import stats

from agents.records import load_records


def best_per_generation(frame) -> "pandas.DataFrame":  # noqa: F821
    """Best fitness of each generation of each run: columns condition, seed, generation, best."""
    grouped = frame.groupby(["condition", "seed", "generation"], sort=True)["fitness"].max()
    return grouped.rename("best").reset_index()


def mean_with_ci(values: np.ndarray, confidence: float = 0.99, axis: int = 0):
    """Mean over ``axis`` and the half-width of its Student-t confidence interval."""
    values = np.asarray(values, dtype=float)
    n = values.shape[axis]
    mean = values.mean(axis=axis)
    if n < 2:
        return mean, np.zeros_like(mean)
    sem = stats.sem(values, axis=axis)
    return mean, sem * stats.t.ppf(0.5 + confidence / 2, n - 1)


def plot_fitness(condition_dirs, out, confidence: float = 0.99, title: str | None = None) -> Path:
    """Mean best-of-generation fitness over generations, one curve per condition, with CI bands."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    frame = load_records(*condition_dirs)
    best = best_per_generation(frame)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for condition, group in best.groupby("condition", sort=False):
        table = group.pivot(index="generation", columns="seed", values="best").dropna()
        mean, half = mean_with_ci(table.to_numpy(), confidence, axis=1)
        gens = table.index.to_numpy()
        line, = ax.plot(gens, mean, label=f"{condition} ({table.shape[1]} runs)")
        ax.fill_between(gens, mean - half, mean + half, color=line.get_color(), alpha=0.2, linewidth=0)
    ax.set_xlabel("generation")
    ax.set_ylabel("best fitness of the generation (m)")
    ax.set_title(title or f"Mean best fitness, {int(confidence * 100)} % CI of the mean")
    ax.legend(frameon=False)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out
