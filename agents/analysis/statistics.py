"""Statistics of per-run values: confidence intervals, the bootstrap, paired tests by seed.

Generic: nothing here knows run records.  Values come as arrays, or as tables
with columns ``condition, seed`` and the value's column.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

ALPHA = 0.01             # the paper's significance level


# --- confidence intervals -------------------------------------------------------

def mean_with_ci(values, confidence: float = 0.99, axis: int = 0):
    """Mean over ``axis`` and the half-width of its Student-t confidence interval (NaN for one
    value: no interval, rather than one of width 0)."""
    values = np.asarray(values, dtype=float)
    n = values.shape[axis]
    mean = values.mean(axis=axis)
    if n < 2:
        return mean, np.full_like(mean, np.nan)
    return mean, stats.sem(values, axis=axis) * stats.t.ppf(0.5 + confidence / 2, n - 1)


BOOTSTRAP_BATCH = 100      # resamples drawn at a time by :func:`bootstrap_mean_band` (memory: points x batch x runs)
BAND_POINTS = 500          # ... over this many points at a time, each with the same draws


def bootstrap_ci(values, statistic=np.median, confidence: float = 0.95, resamples: int = 20_000, seed: int = 0,
                 axis: int = -1, batch: int | None = None):
    """Percentile-bootstrap confidence interval of ``statistic`` along ``axis``: the package's
    one bootstrap (``scipy.stats.bootstrap``, percentile method, a fresh ``default_rng(seed)``).

    :param values: the sample (the runs along ``axis``; any other axes are independent rows).
    :param statistic: a vectorised statistic taking ``axis=`` (``np.median``, ``np.mean``).
    :param batch: resamples drawn at a time (memory); the draws depend on it, so keep it
        fixed wherever results are compared.
    :return: ``(low, high)``, arrays over the other axes (0-d for a 1-D sample).
    """
    result = stats.bootstrap((np.asarray(values, dtype=float),), statistic, axis=axis, n_resamples=resamples,
                             batch=batch, confidence_level=confidence, method="percentile",
                             random_state=np.random.default_rng(seed))
    return result.confidence_interval.low, result.confidence_interval.high


def bootstrap_median_ci(values, confidence: float = 0.95, resamples: int = 20_000, seed: int = 0):
    """Median and its percentile-bootstrap confidence interval (the 3D figures' convention):
    ``median, (low, high)``; a single value is its own interval."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2:
        m = float(np.median(values))
        return m, (m, m)
    low, high = bootstrap_ci(values, np.median, confidence, resamples, seed)
    return float(np.median(values)), (float(low), float(high))


def bootstrap_mean_band(values, confidence: float = 0.99, resamples: int = 4000, seed: int = 0):
    """Percentile-bootstrap CI of the mean over the columns of ``values`` (points x runs), per row
    (:func:`bootstrap_ci`; every row resamples the same runs).

    Returns ``(low, high)``, each within the row's [min, max] (a resampled mean
    cannot leave the data's range; clipped all the same against rounding).
    """
    values = np.asarray(values, dtype=float)
    low, high = values.mean(axis=1), values.mean(axis=1)
    if values.shape[1] >= 2:
        for start in range(0, len(values), BAND_POINTS):          # bounded memory, the same draws for each slice
            rows = slice(start, start + BAND_POINTS)
            low[rows], high[rows] = bootstrap_ci(values[rows], np.mean, confidence, resamples, seed, axis=1,
                                                 batch=BOOTSTRAP_BATCH)
    return (np.clip(low, values.min(axis=1), values.max(axis=1)),
            np.clip(high, values.min(axis=1), values.max(axis=1)))


# --- paired tests, seed by seed -------------------------------------------------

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


def signed_rank_pairs_needed(differences, alpha: float = ALPHA, power: float = 0.8) -> dict:
    """How many pairs the two-sided Wilcoxon signed-rank test at ``alpha`` needs to reach ``power``
    against the effect seen in the paired ``differences``: Noether's (1987) distribution-free
    N = (z(1 - alpha/2) + z(power))^2 / (3 (p' - 1/2)^2), where p' = P(D + D' > 0) for two
    independent differences, estimated over the distinct pairs i < j of those given (a sum of 0
    counts 1/2).  It errs large (simulated power at its N is above ``power`` for shifts and for
    mixtures of classes alike), and its effect is the one seen: a size for the next study, not a
    result of this one.

    :returns: ``walsh``: the estimate of p'; ``pairs_needed``: N, rounded up (inf when p' = 1/2,
        NaN with fewer than 2 differences).
    """
    d = np.asarray(differences, float)
    if not (0 < alpha < 1 and 0 < power < 1):
        raise ValueError(f"need 0 < alpha < 1 and 0 < power < 1, got {alpha}, {power}")
    if len(d) < 2:
        return {"walsh": float("nan"), "pairs_needed": float("nan")}
    i, j = np.triu_indices(len(d), k=1)
    sums = d[i] + d[j]
    walsh = float(((sums > 0) + 0.5 * (sums == 0)).mean())
    z = stats.norm.ppf(1 - alpha / 2) + stats.norm.ppf(power)
    needed = float(np.ceil(z ** 2 / (3 * (walsh - 0.5) ** 2))) if walsh != 0.5 else float("inf")
    return {"walsh": walsh, "pairs_needed": needed}


def paired_values(table: pd.DataFrame, reference: str, other: str, column: str = "final"):
    """The package's one seed pairing: ``column``'s values of ``reference`` and of ``other`` on
    their common seeds, as two arrays in the order of ``reference``'s rows (``table``: columns
    condition, seed and ``column``)."""
    a = table[table.condition == reference].set_index("seed")[column]
    b = table[table.condition == other].set_index("seed")[column]
    seeds = a.index.intersection(b.index)
    return a.loc[seeds].to_numpy(), b.loc[seeds].to_numpy()


def paired_by_seed(table: pd.DataFrame, reference: str, other: str, column: str = "final") -> dict:
    """:func:`paired_test` of ``other`` against ``reference`` on their common seeds, of
    ``column`` (final fitness by default; or, say, a genealogy summary's ``genealogy_distance``)."""
    return paired_test(*paired_values(table, reference, other, column))


def paired_rolling(table: pd.DataFrame, reference: str, other: str) -> dict:
    """Do ``other``'s champions roll more often than ``reference``'s on the same seeds?

    The exact McNemar test: of the discordant pairs (one champion rolls, the other does
    not), how many roll in ``other``, against a fair coin (two-sided binomial test).
    """
    a, b = (x.astype(bool) for x in paired_values(table, reference, other, "rolled"))
    only_other, only_reference = int((b & ~a).sum()), int((a & ~b).sum())
    discordant = only_other + only_reference
    p = float(stats.binomtest(only_other, discordant).pvalue) if discordant else 1.0
    return {"n": len(a), "reference": int(a.sum()), "other": int(b.sum()),
            "only_other": only_other, "only_reference": only_reference, "mcnemar_p": p}


def tost_paired(a, b, margin: float, method: str = "t", alpha: float = ALPHA) -> dict:
    """Paired equivalence test of ``b`` against ``a``: two one-sided tests (TOST, Schuirmann 1987)
    of the differences ``d = b - a`` within ``±margin``.

    The null hypothesis is a difference at least ``margin`` away from 0 (``d <= -margin`` or
    ``d >= margin``), the alternative that it lies within ``(-margin, margin)``.  Each side is a
    one-sided test at ``alpha``; ``p`` is the larger of the two one-sided p-values, and
    equivalence within the margin is claimed where ``p < alpha`` (for ``method="t"``: where the
    ``1 - 2 alpha`` confidence interval of the mean difference lies inside ``±margin``).  A
    non-significant :func:`paired_test` is not evidence of equivalence; this is.

    Use it on a report's per-run values with :func:`paired_values`, e.g.
    ``tost_paired(*paired_values(final, "adult", "muscle0.5"), margin=50)``.

    :param margin: the equivalence margin (> 0), in the values' unit, chosen before looking.
    :param method: ``"t"``: one-sided one-sample t tests of ``d + margin > 0`` and ``d - margin < 0``
        (the mean difference; normal differences); ``"wilcoxon"``: one-sided Wilcoxon signed-rank
        tests of the same shifted differences (the report's non-parametric choice; its location
        is the differences' pseudo-median).
    :return: ``n, mean_difference, margin, method, p_lower`` (null ``d <= -margin``), ``p_upper``
        (null ``d >= margin``), ``p``, ``equivalent`` (``p < alpha``) and, for ``"t"``, ``ci``:
        the ``1 - 2 alpha`` confidence interval of the mean difference.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"tost_paired takes two 1-D arrays of the same length, got shapes {a.shape} and {b.shape}")
    if not (np.isfinite(margin) and margin > 0):
        raise ValueError(f"the equivalence margin is a number > 0, got {margin!r}")
    d = b - a
    out = {"n": len(d), "mean_difference": float(d.mean()) if len(d) else float("nan"), "margin": float(margin),
           "method": method, "p_lower": float("nan"), "p_upper": float("nan")}
    if method == "t":
        if len(d) >= 2:
            out["p_lower"] = float(stats.ttest_1samp(d, -margin, alternative="greater").pvalue)
            out["p_upper"] = float(stats.ttest_1samp(d, margin, alternative="less").pvalue)
            half = stats.sem(d) * stats.t.ppf(1 - alpha, len(d) - 1)
            out["ci"] = (float(out["mean_difference"] - half), float(out["mean_difference"] + half))
    elif method == "wilcoxon":
        # a shifted difference of all zeros has no signed rank: its p stays NaN
        if len(d) >= 1 and np.any(d + margin != 0):
            out["p_lower"] = float(stats.wilcoxon(d + margin, alternative="greater").pvalue)
        if len(d) >= 1 and np.any(d - margin != 0):
            out["p_upper"] = float(stats.wilcoxon(d - margin, alternative="less").pvalue)
    else:
        raise ValueError(f"method is 't' or 'wilcoxon', got {method!r}")
    # both one-sided tests must reject: NaN (a test not made) means no equivalence
    out["p"] = (float("nan") if np.isnan(out["p_lower"]) or np.isnan(out["p_upper"])
                else max(out["p_lower"], out["p_upper"]))
    out["equivalent"] = bool(out["p"] < alpha)
    return out


# --- many tests -----------------------------------------------------------------

def holm(pvalues) -> np.ndarray:
    """Holm-Bonferroni adjusted p-values (Holm 1979), in the order given.

    With the m p-values sorted, p(1) <= ... <= p(m), the adjusted p(i) is
    max over j <= i of min(1, (m - j + 1) p(j)).  Rejecting the hypotheses whose
    adjusted p is below alpha keeps the family-wise error rate (the chance of any
    false rejection) at alpha, whatever the dependence between the tests.  NaN (no
    test) stays NaN and does not count in m.
    """
    p = np.asarray(pvalues, dtype=float)
    if np.isinf(p).any():
        raise ValueError(f"p-values lie in [0, 1], got {p[np.isinf(p)].tolist()}")
    finite = p[np.isfinite(p)]
    if ((finite < 0) | (finite > 1)).any():
        raise ValueError(f"p-values lie in [0, 1], got {finite[(finite < 0) | (finite > 1)].tolist()}")
    m = len(finite)
    order = np.argsort(finite, kind="stable")
    adjusted = np.empty(m)
    adjusted[order] = np.minimum(1.0, np.maximum.accumulate(finite[order] * (m - np.arange(m))))
    out = np.full(p.shape, np.nan)
    out[np.isfinite(p)] = adjusted
    return out


def obrien_fleming(looks: int = 2, alpha: float = ALPHA) -> np.ndarray:
    """O'Brien-Fleming boundaries for ``looks`` equally spaced looks at one question (two-sided).

    Look k of K (information k / K) rejects when |Z_k| > c sqrt(K / k), with c chosen so
    that the chance of any rejection under the null is ``alpha`` (O'Brien & Fleming 1979):
    the Z_k of accumulating data are jointly normal with corr(Z_j, Z_k) = sqrt(j / k).

    :returns: (looks,) the |Z| boundaries; ``2 * norm.sf(bound)`` are the nominal p-values.
    """
    looks = int(looks)
    if looks < 1 or not 0 < alpha < 1:
        raise ValueError(f"need looks >= 1 and 0 < alpha < 1, got {looks}, {alpha}")
    k = np.arange(1, looks + 1)
    cov = np.sqrt(np.minimum.outer(k, k) / np.maximum.outer(k, k))
    null = stats.multivariate_normal(mean=np.zeros(looks), cov=cov, allow_singular=True)

    def crossing(c):
        bound = c * np.sqrt(looks / k)
        if looks == 1:
            return 2 * stats.norm.sf(c)
        # P(|Z_k| < bound_k for every k), by inclusion-exclusion over the box's corners
        inside = 0.0
        for signs in np.ndindex(*(2,) * looks):
            corner = np.where(np.array(signs) == 1, -bound, bound)
            inside += (-1) ** sum(signs) * null.cdf(corner)
        return 1.0 - inside

    from scipy.optimize import brentq

    c = brentq(lambda c: crossing(c) - alpha, 0.5, 10.0, xtol=1e-10)
    return c * np.sqrt(looks / k)


# --- p-values in tables ---------------------------------------------------------

def _p(p: float) -> str:
    """A p-value for a table; "—" where there is none (every pair equal)."""
    return f"{p:.3g}" if np.isfinite(p) else "—"


def stars(p: float, alpha: float = ALPHA) -> str:
    """Significance stars of ``p`` at ``alpha``: ``*`` below it, ``**`` below half of it,
    ``***`` below a tenth of it; ``n.s.`` otherwise (and for no p)."""
    if not np.isfinite(p) or p >= alpha:
        return "n.s."
    return "***" if p < alpha / 10 else "**" if p < alpha / 2 else "*"


# --- genotypes ------------------------------------------------------------------

def pca(points: np.ndarray, components: int = 2) -> np.ndarray:
    """Project points (n, d) on their first principal components (centred SVD)."""
    x = np.asarray(points, dtype=float)
    x = x - x.mean(axis=0)
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    xy = x @ vt[:components].T
    # fewer points (or genes) than components: the missing components are 0
    return np.pad(xy, ((0, 0), (0, components - xy.shape[1])))
