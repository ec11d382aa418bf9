"""Statistics of per-run values: confidence intervals, the bootstrap, paired tests by seed.

Generic: nothing here knows run records.  Values come as arrays, or as tables
with columns ``condition, seed`` and the value's column.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

ALPHA = 0.01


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


def pca(points: np.ndarray, components: int = 2) -> np.ndarray:
    """Project points (n, d) on their first principal components (centred SVD)."""
    x = np.asarray(points, dtype=float)
    x = x - x.mean(axis=0)
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    xy = x @ vt[:components].T
    # fewer points (or genes) than components: the missing components are 0
    return np.pad(xy, ((0, 0), (0, components - xy.shape[1])))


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
