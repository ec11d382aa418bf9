"""Analyses on synthetic records with known answers; the report on a real run; evo-devo growth."""

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from agents import analysis
from agents import cli as cli_module
from agents.cli import main as cli_main
from agents.records import load_records


def synthetic_run(condition="c", seed=1, generations=60, n=4, fitness=None):
    """A run where member g*n + i (generation g) has fitness fitness(g, i); parents are -1."""
    rows = []
    for g in range(1, generations + 1):
        for i in range(n):
            f = fitness(g, i) if fitness else float(g * 10 + i)
            rows.append(dict(condition=condition, seed=seed, generation=g, index=i, member=(g - 1) * n + i,
                             parent=-1, fitness=f, rolled=(i == n - 1), revolutions=-3.0 if i == n - 1 else 0.5,
                             genotype=[0.0] * 3))
    return pd.DataFrame(rows)


def test_final_fitness_is_the_mean_of_ten_best_in_the_last_50_generations():
    frame = synthetic_run(generations=60, n=4)
    # last 50 generations are 11..60; the ten best are generation 60 (603, 602, 601, 600),
    # 59 (593, ..., 590) and 58 (583, 582)
    expected = np.mean([603, 602, 601, 600, 593, 592, 591, 590, 583, 582])
    final = analysis.final_fitness(frame)
    assert final.final.iloc[0] == pytest.approx(expected)
    assert bool(final.rolled.iloc[0])            # the best member (index 3) rolled
    # a huge fitness before the window does not count
    frame.loc[frame.generation == 5, "fitness"] = 1e6
    assert analysis.final_fitness(frame).final.iloc[0] == pytest.approx(expected)


def _brute_force_curve(run, window=50, best=10):
    out = {}
    for g in sorted(run.generation.unique()):
        w = run[(run.generation > g - window) & (run.generation <= g)]
        out[g] = np.sort(w.fitness.to_numpy())[::-1][:best].mean()
    return out


def test_fig3b_plots_the_final_fitness_as_a_moving_window():
    rng = np.random.default_rng(3)
    noisy = rng.normal(0, 50, (130, 20))
    frame = pd.concat([synthetic_run(seed=s, generations=130, n=20, fitness=lambda g, i, s=s: g + noisy[g - 1, i] * s)
                       for s in (1, 2, 3)], ignore_index=True)
    curve = analysis.final_fitness_curve(frame)
    for seed, run in frame.groupby("seed"):
        mine = curve[curve.seed == seed].set_index("generation").final
        expected = _brute_force_curve(run)
        assert mine.index.tolist() == list(range(1, 131))
        assert np.allclose(mine.to_numpy(), [expected[g] for g in mine.index])
        # at the last generation: the run's final fitness
        assert mine.loc[130] == pytest.approx(analysis.final_fitness(run).final.iloc[0])
    # not the best of each generation (what the figure used to show)
    best = analysis.best_per_generation(frame).set_index(["seed", "generation"]).best
    assert not np.allclose(curve.set_index(["seed", "generation"]).final, best)
    # fewer than ten fitnesses so far: the mean of all of them
    tiny = synthetic_run(generations=3, n=2, fitness=lambda g, i: float(g * 10 + i))
    assert analysis.final_fitness_curve(tiny).final.tolist() == [0.5 + 10, np.mean([10, 11, 20, 21]),
                                                                   np.mean([10, 11, 20, 21, 30, 31])]
    # the report's figure: each run thin, the bold line is the mean of the runs' curves
    ax = analysis.figure_final_fitness_curves(frame).axes[0]
    bold = [line for line in ax.get_lines() if line.get_linewidth() > 1.5]
    wide = curve.pivot(index="generation", columns="seed", values="final")
    assert len(bold) == 1 and np.allclose(bold[0].get_ydata(), wide.mean(axis=1))
    assert "Final fitness" in ax.get_title() and "10 best\nof the last 50" in ax.get_ylabel()


def test_fig5d_uses_the_best_individual_and_its_rolling_flag():
    # the champion (generation 60, member index 0) rolls; the other nine of the ten best do not,
    # and its fitness stands far above the run's final fitness
    def fitness(g, i):
        return 1000.0 if (g, i) == (60, 0) else float(g * 10 + i)

    runs = []
    for seed in (1, 2, 3):
        run = synthetic_run(seed=seed, generations=60, n=4, fitness=lambda g, i, s=seed: fitness(g, i) * s)
        run["rolled"] = (run.generation == 60) & (run["index"] == 0)
        runs.append(run)
    frame = pd.concat(runs, ignore_index=True)
    summary = analysis.genealogy_summary(frame)
    assert summary.fitness.tolist() == [1000.0, 2000.0, 3000.0]
    assert summary.rolled.all() and analysis.final_fitness(frame).rolled.all()
    assert (summary.final < 0.7 * summary.fitness).all()
    # the correlation is the champion's fitness against its genealogy distance, not the final fitness
    hand = pd.DataFrame({"condition": ["c"] * 5, "seed": range(5), "genealogy_distance": [1, 2, 3, 4, 5.0],
                         "fitness": [10, 20, 30, 40, 50.0], "final": [50, 40, 30, 20, 10.0],
                         "rolled": [False, False, False, True, True]})
    assert analysis.genealogy_fitness_correlation(hand).pearson_r.iloc[0] == pytest.approx(1.0)
    ax = analysis.figure_genealogy_fitness(hand).axes[0]
    filled, hollow = ax.collections[:2]
    assert filled.get_offsets().tolist() == [[1, 10], [2, 20], [3, 30]]
    assert hollow.get_offsets().tolist() == [[4, 40], [5, 50]]
    assert "champion" in ax.get_ylabel()


def test_hand_built_genealogy():
    # 0 (root) -> 1 -> 3 ; 0 -> 2 ; 3 re-evaluated as a surviving parent in generation 4
    g = {0: [0, 0, 0], 1: [3, 4, 0], 2: [1, 0, 0], 3: [3, 4, 12]}
    rows = [
        (1, 0, 0, -1, 1.0), (2, 0, 0, 0, 1.0), (2, 1, 1, 0, 2.0), (2, 2, 2, 0, 0.5),
        (3, 0, 1, 1, 2.0), (3, 1, 3, 1, 5.0), (4, 0, 3, 3, 6.0),
    ]
    frame = pd.DataFrame([dict(condition="c", seed=1, generation=gen, index=i, member=m, parent=p,
                               fitness=f, rolled=False, genotype=g[m]) for gen, i, m, p, f in rows])
    lineage = analysis.lineage_table(frame)
    assert lineage.loc[3, "born"] == 3 and lineage.loc[3, "parent"] == 1
    assert analysis.ancestry(lineage, 3) == [0, 1, 3]
    assert analysis.genealogy_distance(lineage, 3) == pytest.approx(5.0 + 12.0)
    assert analysis.genealogy_distance(lineage, 3, since_generation=2) == pytest.approx(12.0)
    assert analysis.genealogy_distance(lineage, 2) == pytest.approx(1.0)
    assert analysis.champion(frame) == 3
    md = analysis.champion_mutation_distances(frame)
    assert md.tolist() == [0.0, 5.0, 12.0, 0.0]


def test_paired_test_detects_a_known_effect():
    rng = np.random.default_rng(0)
    a = rng.normal(100, 10, 40)
    shifted = analysis.paired_test(a, a + 15 + rng.normal(0, 3, 40))
    same = analysis.paired_test(a, a + rng.normal(0, 3, 40))
    assert shifted["wilcoxon_p"] < 1e-6 and analysis.stars(shifted["wilcoxon_p"]) == "***"
    assert same["wilcoxon_p"] > 0.01 and analysis.stars(same["wilcoxon_p"]) == "n.s."
    assert shifted["mean_difference"] == pytest.approx(15, abs=1.5)
    # pairing by seed uses the common seeds only, in seed order
    final = pd.DataFrame({"condition": ["a"] * 3 + ["b"] * 3, "seed": [1, 2, 3, 3, 2, 9],
                          "final": [1.0, 2.0, 3.0, 5.0, 4.0, 100.0]})
    assert analysis.paired_by_seed(final, "a", "b")["n"] == 2
    assert analysis.paired_by_seed(final, "a", "b")["mean_difference"] == pytest.approx(2.0)
    assert analysis.paired_by_seed(final, "a", "b")["higher"] == 2
    # any column: a genealogy summary's distances
    final["genealogy_distance"] = [3.0, 1.0, 1.0, 0.5, 2.0, 0.0]
    assert analysis.paired_by_seed(final, "a", "b", column="genealogy_distance")["higher"] == 1


def test_paired_rolling_is_the_exact_mcnemar_test():
    seeds = list(range(1, 11))
    table = pd.DataFrame({"condition": ["a"] * 10 + ["b"] * 10, "seed": seeds + seeds,
                          "rolled": [False] * 9 + [True] + [True] * 8 + [False, True]})
    t = analysis.paired_rolling(table, "a", "b")
    # seed 10 rolls in both (concordant); 8 pairs roll in b alone, none in a alone: p = 2 / 2**8
    assert (t["n"], t["reference"], t["other"], t["only_other"], t["only_reference"]) == (10, 1, 9, 8, 0)
    assert t["mcnemar_p"] == pytest.approx(2 / 2 ** 8)
    assert analysis.paired_rolling(table, "a", "a")["mcnemar_p"] == 1.0      # no discordant pair


def test_pairs_needed_for_the_signed_rank_test():
    """Noether's (1987) N on known answers, and the power it gives, simulated: at least the 80 %
    asked for, for a shift and for a mixture of classes (a third of the pairs far apart)."""
    z2 = (stats.norm.ppf(0.995) + stats.norm.ppf(0.8)) ** 2
    # [1, 1, 1, -1]: of the 6 pair sums 3 are positive and 3 are 0 (counted 1/2): p' = 0.75
    out = analysis.signed_rank_pairs_needed([1.0, 1.0, 1.0, -1.0])
    assert out["walsh"] == 0.75 and out["pairs_needed"] == np.ceil(z2 / (3 * 0.25 ** 2)) == 63
    assert analysis.signed_rank_pairs_needed([-2.0, -1.0, -3.0])["walsh"] == 0.0      # symmetric: N as for 1
    assert analysis.signed_rank_pairs_needed([0.0, 0.0])["pairs_needed"] == np.inf
    assert np.isnan(analysis.signed_rank_pairs_needed([1.0])["pairs_needed"])
    with pytest.raises(ValueError, match="power"):
        analysis.signed_rank_pairs_needed([1.0, 2.0], power=1.0)
    rng = np.random.default_rng(0)
    shift = lambda shape: rng.normal(0.8, 1.0, shape)
    classes = lambda shape: np.where(rng.random(shape) < 0.3, rng.normal(40.0, 10.0, shape), rng.normal(0, 1, shape))
    for draw, walsh in ((shift, stats.norm.cdf(0.8 * np.sqrt(2))), (classes, None)):
        out = analysis.signed_rank_pairs_needed(draw(2000))
        if walsh is not None:
            assert out["walsh"] == pytest.approx(walsh, abs=0.01)
        power = (stats.wilcoxon(draw((1000, int(out["pairs_needed"]))), axis=1).pvalue < 0.01).mean()
        assert 0.8 <= power < 0.97


def test_confidence_intervals():
    values = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    mean, half = analysis.mean_with_ci(values, 0.99)
    assert mean == 3.0 and half == pytest.approx(4.604 * np.std(values, ddof=1) / np.sqrt(5), rel=1e-3)
    mean, half = analysis.mean_with_ci([7.0])
    assert mean == 7.0 and np.isnan(half)                  # one run: no interval, not one of width 0
    median, (lo, hi) = analysis.bootstrap_median_ci(np.arange(101.0), resamples=2000)
    assert median == 50.0 and lo < 50 < hi and hi - lo < 30


def test_genealogy_fitness_correlation_and_pca():
    summary = pd.DataFrame({"condition": ["c"] * 5, "seed": range(5), "genealogy_distance": [1, 2, 3, 4, 5.0],
                            "fitness": [10, 20, 30, 40, 50.0]})
    corr = analysis.genealogy_fitness_correlation(summary)
    assert corr.pearson_r.iloc[0] == pytest.approx(1.0)
    points = np.array([[0, 0, 1], [1, 1, 1], [2, 2, 1], [3, 3, 1.0]])
    xy = analysis.pca(points)
    assert np.allclose(np.abs(xy[:, 0]), [2.1213, 0.7071, 0.7071, 2.1213], atol=1e-3)
    assert np.allclose(xy[:, 1], 0, atol=1e-9)
    assert analysis.pca(np.array([[0.2, 0.4, 0.6]])).tolist() == [[0.0, 0.0]]    # a one-member genealogy
    assert analysis.rolling_mean(np.r_[np.zeros(50), 101.0, np.zeros(50)], 101)[50] == pytest.approx(1.0)


def _fitness_figure(offsets):
    """The fitness figure of one condition, a run per offset (its best fitness: offset + generation)."""
    frame = pd.concat([synthetic_run(seed=s, generations=30, n=2, fitness=lambda g, i, o=o: o + g + i)
                       for s, o in enumerate(offsets, start=1)], ignore_index=True)
    fig = analysis.figure_fitness_curves(frame)
    ax = fig.axes[0]
    best = analysis.best_per_generation(frame).pivot(index="generation", columns="seed", values="best")
    return ax, best


def test_fitness_figure_shows_runs_and_a_mean_and_a_band_only_for_enough_runs():
    from matplotlib.collections import PolyCollection

    ax, best = _fitness_figure([0.0, 50.0, 900.0])
    lines = ax.get_lines()
    assert len(lines) == 3 + 1                                   # every run, thin, and the mean, bold
    bold = [line for line in lines if line.get_linewidth() > 1.5]
    assert len(bold) == 1 and np.allclose(bold[0].get_ydata(), best.mean(axis=1))
    assert not [c for c in ax.collections if isinstance(c, PolyCollection)]      # 3 runs: no band
    assert "CI" not in ax.get_title()

    ax, best = _fitness_figure([0.0, 5.0, 10.0, 2.0, 7.0, 1000.0])   # one lucky run
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(bands) == 1 and "bootstrapped CI" in ax.get_title()
    # the band never leaves the data's range (a t-interval of these runs would)
    y = bands[0].get_paths()[0].vertices[:, 1]
    assert y.min() >= best.to_numpy().min() - 1e-9 and y.max() <= best.to_numpy().max() + 1e-9
    half_t = analysis.mean_with_ci(best.to_numpy(), axis=1)[1]
    assert (best.mean(axis=1) - half_t < best.min(axis=1)).any()          # what the t-interval did


def test_bootstrap_mean_band():
    rng = np.random.default_rng(0)
    values = rng.normal(10.0, 2.0, (3, 400))
    low, high = analysis.bootstrap_mean_band(values, 0.99)
    half = 2.576 * values.std(axis=1, ddof=1) / np.sqrt(400)
    assert np.allclose(low, values.mean(axis=1) - half, atol=0.05) and np.allclose(high, values.mean(axis=1) + half,
                                                                                   atol=0.05)
    skewed = np.array([[0.0, 0.0, 0.0, 0.0, 100.0]])
    low, high = analysis.bootstrap_mean_band(skewed, 0.99)
    assert 0.0 <= low[0] <= high[0] <= 100.0
    assert analysis.bootstrap_mean_band(np.full((2, 5), 3.0))[0].tolist() == [3.0, 3.0]


def test_one_bootstrap_routine():
    from scipy import stats

    # two runs, 0 and 1: the resampled means are 0, 0.5 and 1 with chances 1/4, 1/2, 1/4
    assert tuple(map(float, analysis.bootstrap_ci([0.0, 1.0], np.mean, 0.9, 4000))) == (0.0, 1.0)
    assert tuple(map(float, analysis.bootstrap_ci([0.0, 1.0], np.mean, 0.4, 4000))) == (0.5, 0.5)
    # the median CI is that routine, which is scipy's percentile bootstrap with default_rng(seed)
    v = np.random.default_rng(2).gamma(2.0, 10.0, 12)
    median, ci = analysis.bootstrap_median_ci(v, 0.99, 5000, seed=3)
    scipy_ci = stats.bootstrap((v,), np.median, n_resamples=5000, confidence_level=0.99, method="percentile",
                               random_state=np.random.default_rng(3)).confidence_interval
    assert median == np.median(v) and ci == (scipy_ci.low, scipy_ci.high)
    assert analysis.bootstrap_median_ci([4.0]) == (4.0, (4.0, 4.0))
    # so is the mean band, every row (over slices of rows too) resampling the same runs:
    # the band of 2v is twice that of v, that of v + 1 is shifted by 1
    rows = np.vstack([v, 2 * v, v + 1, np.tile(v, (600, 1))])
    low, high = analysis.bootstrap_mean_band(rows, 0.95, 1000, seed=1)
    np.testing.assert_allclose([low[1], high[1]], [2 * low[0], 2 * high[0]])
    np.testing.assert_allclose([low[2], high[2]], [low[0] + 1, high[0] + 1])
    assert (low[3:] == low[0]).all() and (high[3:] == high[0]).all()
    direct = analysis.bootstrap_ci(v, np.mean, 0.95, 1000, seed=1, batch=analysis.statistics.BOOTSTRAP_BATCH)
    assert (low[0], high[0]) == tuple(map(float, direct))


def test_seed_pairing_is_one_helper():
    table = pd.DataFrame({"condition": ["a"] * 4 + ["b"] * 3, "seed": [4, 1, 2, 7, 2, 9, 4],
                          "best": [40.0, 10.0, 20.0, 70.0, 2.0, 9.0, 4.0]})
    a, b = analysis.paired_values(table, "a", "b", "best")
    assert a.tolist() == [40.0, 20.0] and b.tolist() == [4.0, 2.0]        # common seeds 4, 2 (a's order)


def test_holm_adjusted_p_values():
    # by hand: sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 = 0.02, 0.03, 0.06, 0.04; running maximum
    # 0.02, 0.03, 0.06, 0.06; back in the order given:
    np.testing.assert_allclose(analysis.holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(analysis.holm([0.5, 0.9]), [1.0, 1.0])                 # capped at 1
    np.testing.assert_allclose(analysis.holm([0.02]), [0.02])                          # one test: itself
    out = analysis.holm([np.nan, 0.2, 0.01])                                           # NaN: no test, m = 2
    assert np.isnan(out[0]) and out[1:].tolist() == [0.2, 0.02]
    assert analysis.holm([]).tolist() == []
    with pytest.raises(ValueError):
        analysis.holm([0.1, 1.5])


def test_holm_and_tost_agree_with_statsmodels():
    """statsmodels is not a dependency: skipped where it is not installed."""
    multitest = pytest.importorskip("statsmodels.stats.multitest")
    weightstats = pytest.importorskip("statsmodels.stats.weightstats")
    p = np.random.default_rng(4).uniform(0, 0.2, 12)
    np.testing.assert_allclose(analysis.holm(p), multitest.multipletests(p, method="holm")[1])
    x1, x2 = np.random.default_rng(5).normal(10, 2, (2, 15))
    p, _, _ = weightstats.ttost_paired(x2, x1, -1.5, 1.5)           # statsmodels tests x2 - x1
    assert analysis.tost_paired(x1, x2, 1.5)["p"] == pytest.approx(p)


def test_paired_tost_equivalence():
    a, b = np.zeros(5), np.arange(1.0, 6.0)            # differences 1..5: mean 3, standard error 1/sqrt(2)
    t = analysis.tost_paired(a, b, margin=5)
    # t statistics (3 + 5) / se = 8 sqrt(2) and (3 - 5) / se = -2 sqrt(2), 4 degrees of freedom; the t(4)
    # CDF in closed form, F(t) = 1/2 + 3/8 u (1 - u^2 / 12) with u = t / sqrt(1 + t^2 / 4): at -2 sqrt(2),
    # u = -2 sqrt(2 / 3), so p_upper = 1/2 - 7 sqrt(6) / 36
    assert t["p_upper"] == pytest.approx(0.5 - 7 * np.sqrt(6) / 36, rel=1e-9)
    u = 8 * np.sqrt(2) / np.sqrt(33)
    assert t["p_lower"] == pytest.approx(0.5 - 3 / 8 * u * (1 - u ** 2 / 12), rel=1e-6)
    assert t["p"] == t["p_upper"] and t["mean_difference"] == 3.0 and not t["equivalent"]
    # the 98 % interval of the mean (alpha 0.01 on each side) is 3 -+ t(0.99, 4) / sqrt(2) = 3 -+ 2.6495
    assert t["ci"] == pytest.approx((3 - 3.7469 / np.sqrt(2), 3 + 3.7469 / np.sqrt(2)), abs=1e-3)
    assert analysis.tost_paired(a, b, margin=8, alpha=0.05)["equivalent"]         # ci inside -+8: p < 0.05
    # Wilcoxon: all five shifted differences on one side, the exact one-sided p of each test is 1/32
    w = analysis.tost_paired(a, b, margin=10, method="wilcoxon")
    assert (w["p_lower"], w["p_upper"], w["p"]) == (1 / 32, 1 / 32, 1 / 32)
    assert analysis.tost_paired(a, b, margin=10, method="wilcoxon", alpha=0.05)["equivalent"]
    # a margin the differences cross: no equivalence
    assert analysis.tost_paired(a, b, margin=2, method="wilcoxon")["p"] > 0.5
    for bad in (0, -1, np.nan):
        with pytest.raises(ValueError):
            analysis.tost_paired(a, b, margin=bad)
    with pytest.raises(ValueError):
        analysis.tost_paired(a, b, margin=1, method="z")


def test_report_on_a_tiny_real_run(tmp_path, capsys):
    common = ["--generations", "3", "--seeds", "1-3", "--population", "1+2", "--episode-time", "12",
              "--checkpoint-every", "3", "--quiet"]
    assert cli_main(["evolve", "--schedule", "adult", "--out", str(tmp_path / "adult")] + common) == 0
    assert cli_main(["evolve", "--schedule", "mass:0.125@3", "--out", str(tmp_path / "mass0.125")] + common) == 0
    assert cli_main(["report", str(tmp_path / "adult"), str(tmp_path / "mass0.125"),
                     "--out", str(tmp_path / "report")]) == 0
    report = (tmp_path / "report" / "report.md").read_text()
    for name in ("fig3a_runs", "fig3b_fitness", "fig3c_final_fitness", "fig4_rolling", "fig5a_genealogy_pca",
                 "fig5b_mutation_distance", "fig5d_genealogy_fitness", "fig7c_fitness_vs_evaluations"):
        for ext in ("png", "svg"):
            assert (tmp_path / "report" / f"{name}.{ext}").stat().st_size > 5_000
        assert f"({name}.png)" in report
    assert "| adult | 3 | 3 |" in report and "| mass0.125 | 3 | 3 |" in report
    main_row = next(line for line in report.splitlines() if line.startswith("| mass0.125 |")).split(" | ")
    assert " ± " in main_row[9]                                      # genealogy distance with its CI
    r, p = main_row[10].strip(" |").rstrip(")").split(" (")         # "r (p)", or nan (—) if constant
    assert r == "nan" or (-1 <= float(r) <= 1 and 0 <= float(p) <= 1)
    assert "## Paired, seed by seed" in report
    # Fig. 3B's mean curves as a table: at the last generation, the mean of the runs' final fitness
    curve = pd.read_csv(tmp_path / "report" / "final_fitness_curve.csv", index_col="generation")
    final = pd.read_csv(tmp_path / "report" / "final_fitness.csv").groupby("condition").final.mean()
    assert list(curve.columns) == ["adult", "mass0.125"] and len(curve) == 3
    np.testing.assert_allclose(curve.iloc[-1][final.index], final, rtol=1e-12)
    paired = report.split("seed by seed")[1]
    row = next(line for line in paired.splitlines() if line.startswith("| mass0.125 |")).split(" | ")
    assert row[1] == "adult" and row[2] == "3" and row[3].endswith("/3") and row[6].endswith("/3")
    assert row[8].endswith("of 3") and 0 < float(row[9].strip(" |")) <= 1         # the McNemar p
    # one final-fitness test in the family: its Holm p is its p; the main table's is the pair's
    assert row[5] == row[4] and main_row[6].split()[0] == row[4] and main_row[5].split()[0] == row[4]
    # every per-run number the tables summarise is in final_fitness.csv
    runs = pd.read_csv(tmp_path / "report" / "final_fitness.csv")
    assert list(runs.columns) == ["condition", "seed", "final", "rolled", "champion", "champion_fitness",
                                  "genealogy_distance"]
    mass = runs[runs.condition == "mass0.125"]
    mean, half = analysis.mean_with_ci(mass.genealogy_distance)
    assert f"{mean:.2f} ± {half:.2f}" == main_row[9] and f"{int(mass.rolled.sum())}/3" == main_row[8]
    assert cli_main(["report", str(tmp_path / "nothing"), "--out", str(tmp_path / "r2")]) == 2
    # more pairs, e.g. one condition on two solvers: the reverse pair is its mirror image
    assert cli_main(["report", str(tmp_path / "adult"), str(tmp_path / "mass0.125"), "--pair", "adult:mass0.125",
                     "--out", str(tmp_path / "pairs")]) == 0
    rows = [line.split(" | ") for line in (tmp_path / "pairs" / "report.md").read_text().split("seed by seed")[1]
            .splitlines() if line.startswith(("| mass0.125 | adult", "| adult | mass0.125"))]
    assert len(rows) == 2 and rows[0][4] == rows[1][4] and rows[0][7] == rows[1][7]          # same p
    assert rows[0][5] == rows[1][5] == rows[0][4]           # a pair and its reverse are one test: family of 1
    assert int(rows[0][3].split("/")[0]) + int(rows[1][3].split("/")[0]) <= 3
    for bad in ("adult:stiffness4", "adult:adult"):
        assert cli_main(["report", str(tmp_path / "adult"), "--pair", bad, "--out", str(tmp_path / "bad")]) == 2
    with pytest.raises(SystemExit):
        cli_main(["report", str(tmp_path / "adult"), "--pair", "adult", "--out", str(tmp_path / "bad")])
    for voxel_only in (["--cost-matched", "mass0.125@1:adult"], ["--compare", "mass0.125@1:adult@2"]):
        assert cli_main(["report", str(tmp_path / "adult"), str(tmp_path / "mass0.125"), "--out",
                         str(tmp_path / "bad")] + voxel_only) == 2
        assert "--cost-matched and --compare apply to voxel reports" in capsys.readouterr().err
    # as of generation 2 (the end of development): a run that has not got there is left out, and said so
    short = ["--generations", "1", "--seeds", "4", "--population", "1+2", "--episode-time", "12", "--quiet"]
    assert cli_main(["evolve", "--schedule", "adult", "--out", str(tmp_path / "adult")] + short) == 0
    assert cli_main(["report", str(tmp_path / "adult"), str(tmp_path / "mass0.125"), "--at", "2",
                     "--out", str(tmp_path / "at2")]) == 0
    at2 = (tmp_path / "at2" / "report.md").read_text()
    assert "| adult | 3 | 2 |" in at2 and "| mass0.125 | 3 | 2 |" in at2
    assert "As of generation 2" in at2 and "adult seed 4" in at2
    assert cli_main(["report", str(tmp_path / "adult"), "--at", "9", "--out", str(tmp_path / "at9")]) == 2


def _cells(report, first_cell, section=""):
    """The cells of the report's table row starting with ``first_cell`` (after ``section``, if given)."""
    text = report.split(section, 1)[1] if section else report
    row = next(line for line in text.splitlines() if line.startswith(f"| {first_cell} |"))
    return [cell.strip() for cell in row.strip("|").split("|")]


def test_report_adds_the_first_window_after_at_and_holm_p_values(tmp_path):
    """--at 2 on runs of 52 generations whose development ends at 2: the final fitness of
    generations 3-52 too, worked out from the records; Holm p over the family of both windows."""
    common = ["--generations", "52", "--seeds", "1-2", "--population", "1+2", "--episode-time", "12",
              "--checkpoint-every", "52", "--quiet"]
    assert cli_main(["evolve", "--schedule", "adult", "--out", str(tmp_path / "adult")] + common) == 0
    assert cli_main(["evolve", "--schedule", "mass:0.125@2", "--out", str(tmp_path / "mass")] + common) == 0
    assert cli_main(["report", str(tmp_path / "adult"), str(tmp_path / "mass"), "--at", "2",
                     "--out", str(tmp_path / "at2")]) == 0
    report = (tmp_path / "at2" / "report.md").read_text()
    records = load_records(tmp_path / "adult", tmp_path / "mass")
    # by hand: per run, the mean of the ten best fitnesses of generations 3..52, and whether the best rolled
    window = records[(records.generation >= 3) & (records.generation <= 52)]
    hand = {}
    for (condition, seed), run in window.groupby(["condition", "seed"]):
        ranked = run.sort_values("fitness", ascending=False)
        hand[condition, seed] = (ranked.fitness.iloc[:10].mean(), bool(ranked.rolled.iloc[0]))
    csv = pd.read_csv(tmp_path / "at2" / "final_fitness.csv").set_index(["condition", "seed"])
    for key, (final, rolled) in hand.items():
        assert csv.loc[key, "final_after"] == pytest.approx(final, rel=1e-12)
        assert bool(csv.loc[key, "rolled_after"]) == rolled
    assert "## First window after generation 2: generations 3–52" in report
    assert "adult throughout it for the conditions whose development ends by generation 2: adult, mass" in report
    for condition in ("adult", "mass"):
        row = _cells(report, condition, "## First window")
        mean = np.mean([hand[condition, s][0] for s in (1, 2)])
        assert row[1] == "2" and row[2].startswith(f"{mean:.2f} ± ")
        assert row[6] == f"{sum(hand[condition, s][1] for s in (1, 2))}/2"
    # the main table still takes generations 1-2 (as of generation 2)
    as_of = records[records.generation <= 2].groupby(["condition", "seed"]).fitness.apply(
        lambda f: f.nlargest(10).mean())
    np.testing.assert_allclose(csv.final.to_numpy(), as_of.loc[csv.index].to_numpy(), rtol=1e-12)
    # per run, every number the tables summarise, the champion's among them
    summary = analysis.genealogy_summary(records[records.generation <= 2]).set_index(["condition", "seed"])
    np.testing.assert_allclose(csv.champion_fitness, summary.loc[csv.index, "fitness"], rtol=1e-12)
    np.testing.assert_allclose(csv.genealogy_distance, summary.loc[csv.index, "genealogy_distance"], rtol=1e-12)
    assert (csv.champion == summary.loc[csv.index, "champion"]).all()
    # Holm over the family of the two final-fitness tests (mass against adult, in each window)
    p_main = float(_cells(report, "mass", "seed by seed")[4])
    p_after = float(_cells(report, "mass", "## First window")[4].split()[0])
    holm = analysis.holm([p_main, p_after])
    assert "family of the report's 2 final-fitness tests" in report
    assert float(_cells(report, "mass", "seed by seed")[5]) == pytest.approx(holm[0], rel=1e-2)
    assert float(_cells(report, "mass", "## First window")[5].split()[0]) == pytest.approx(holm[1], rel=1e-2)
    # as of generation 3, the window 4-53 is not all there: said, and no window
    assert cli_main(["report", str(tmp_path / "adult"), str(tmp_path / "mass"), "--at", "3",
                     "--out", str(tmp_path / "at3")]) == 0
    at3 = (tmp_path / "at3" / "report.md").read_text()
    assert "First window" not in at3 and "reported once every run here has reached generation 53" in at3
    assert "final_after" not in pd.read_csv(tmp_path / "at3" / "final_fitness.csv")


def test_evo_devo_growth_within_an_episode():
    from devoevo_gym import Morphology
    from devoevo_gym.robots.starfish import _gait_world, growth_size, run_gaits
    from devoevo_gym.robots import starfish as sf

    assert [float(growth_size(t, 0.5, 1.0)) for t in (0, 10, 25, 40, 60)] == [0.5, 0.5, 0.75, 1.0, 1.0]
    world, growth = _gait_world([Morphology()], [1], 0.0, 0.5)
    seen = {}

    def record(w):
        seen[round(w.step * sf.DT, 3)] = w.act_rest0[0, 0] / sf.SECTION_HEIGHT   # section height -> size

    run_gaits(world, np.full((1, 24), 0.5), on_frame=record, growth=growth)
    # sizes are set at the start of each 0.05 s chunk
    assert seen[0.0] == 0.5 and seen[10.0] == pytest.approx(0.5, abs=0.01)
    assert seen[25.0] == pytest.approx(0.75, abs=0.01)
    assert seen[40.0] == pytest.approx(1.0, abs=0.01) and seen[60.0] == 1.0


def test_population_best_without_and_with_reevaluation():
    # no re-evaluation: each member recorded once; the population keeps its best -> running maximum
    once = synthetic_run("evo", fitness=lambda g, i: float((g % 3) * 10 + i))
    best = analysis.population_best(once).set_index("generation").best
    assert best.loc[1] == 13 and best.loc[2] == 23 and best.loc[3] == 23     # gen 3 holds 3 at most
    # re-evaluated survivors: the same member in several generations -> the generation's own best
    again = once.copy()
    again["member"] = again["index"]
    best = analysis.population_best(again).set_index("generation").best
    assert best.loc[3] == 3 and best.loc[5] == 23


def test_population_best_when_survivors_are_reevaluated_only_during_development():
    """AFPO's reevaluate=5: generations 2-5 evaluate the same members again (their fitness falls
    as the body grows), 6-8 only newcomers.  After 5 the population keeps its survivors with the
    fitness told at 5: the best is 7, not the newcomers' 1 nor the run's maximum 11; the champion
    is the fittest since the last re-evaluation."""
    rows = [dict(condition="devo-evo", seed=1, generation=g, index=i, member=i, parent=-1, fitness=10.0 - g + i,
                 rolled=False, revolutions=0.0, genotype=[0.0]) for g in range(1, 6) for i in range(3)]
    rows += [dict(condition="devo-evo", seed=1, generation=g, index=0, member=100 + g, parent=-1, fitness=1.0,
                  rolled=False, revolutions=0.0, genotype=[0.0]) for g in range(6, 9)]
    frame = pd.DataFrame(rows)
    assert analysis.measures.reevaluated(frame).tolist() == [False, True, True, True, True, False, False, False]
    best = analysis.population_best(frame).set_index("generation").best
    assert best.tolist() == [11.0, 10.0, 9.0, 8.0, 7.0, 7.0, 7.0, 7.0]
    champion = analysis.voxel.voxel_champions(frame).iloc[0]
    assert (champion.fitness, champion.champion_generation) == (7.0, 5)


def test_voxel_report(tmp_path, monkeypatch):
    frames = []
    for seed in range(1, 7):
        frames.append(synthetic_run("evo", seed, 40, fitness=lambda g, i, s=seed: g * 0.5 + i + s))
        frames.append(synthetic_run("devo-evo", seed, 40, fitness=lambda g, i, s=seed: g * 1.0 + i + s))
    frame = pd.concat(frames, ignore_index=True)
    table = analysis.population_best(frame)
    bands = analysis.figures._median_bands(table, 0.95, 2000)
    x, median, low, high = bands["devo-evo"]
    assert median[-1] == pytest.approx(40 + 3 + 3.5)                    # g + best member + median seed
    assert (low <= median).all() and (median <= high).all() and (high - low).max() > 0

    monkeypatch.setattr(analysis.voxel, "load_records", lambda *dirs, **kwargs: frame)
    path = analysis.voxel_report(["evo", "devo-evo"], tmp_path, development_end=20)
    text = path.read_text()
    for name in ("median_fitness", "trajectories"):
        assert (tmp_path / f"{name}.png").stat().st_size > 5_000
    assert "| evo | 6 | 16.50 [" in text                      # gen 20: 10 + 3 + 3.5 (median seed)
    assert "| devo-evo | 6 | 26.50 [" in text
    assert "0.0312" in text or "0.031" in text                 # 6 paired seeds, all higher: exact p = 1/32
    assert "| 6 / 0 / 0 |" in text and "| 0 / 6 / 0 |" in text  # evo shuffles (24-29), devo-evo rolls low (44-49)
    # devo-evo's best first exceeds 30 at generation 28 - seed (22-27), after development (20)
    # (the median discovery among the runs that discover, with its bootstrapped CI: the paper's mass figure)
    median, (low, high) = analysis.bootstrap_median_ci(np.array([27, 26, 25, 24, 23, 22]))
    assert median == 24.5 and low < median < high
    assert f"| devo-evo | 6 | 0 | 6 | 0 | 0 | 6/6 | 24.5 [{low:g}, {high:g}] |" in text
    assert "| evo | 6 | 0 | 0 | 6 | 0 | 0/6 | — |" in text
    runs_table = analysis.measures.rolling_discovery(analysis.population_best(frame), 20)
    when = analysis.figures.figure_discovery(runs_table).axes[1]
    (bar,) = [c for c in when.containers]                              # devo-evo's only: evo never rolls
    assert bar.lines[0].get_xdata()[0] == 24.5 and when.get_xscale() == "log"
    for name in ("champions", "discovery"):
        assert (tmp_path / f"{name}.png").stat().st_size > 5_000
    runs = pd.read_csv(tmp_path / "runs.csv")
    assert len(runs) == 12 and runs.rolls.all()                  # the last member rolls, and is the best
    assert runs[runs.condition == "devo-evo"].discovered.tolist() == [27, 26, 25, 24, 23, 22]
    assert "| evo | 6 | 26.50 [24.00, 29.00] | 6/6 | 6/6 | 1 |" in text
    # as of generation 20 (runs still going compare at one generation); runs not there yet are left out
    short = synthetic_run("devo-evo", 7, 12, fitness=lambda g, i: 1000.0)
    monkeypatch.setattr(analysis.voxel, "load_records", lambda *dirs, **kwargs: pd.concat([frame, short]))
    text = analysis.voxel_report(["evo", "devo-evo"], tmp_path / "at", at=20).read_text()
    assert "end (gen 20)" in text and "| evo | 6 | 16.50 [" in text and "| devo-evo | 6 | 26.50 [" in text
    assert pd.read_csv(tmp_path / "at" / "runs.csv").last_generation.max() == 20
    # without --at, a run that stopped early counts at its last generation, and the column says so
    text = analysis.voxel_report(["evo", "devo-evo"], tmp_path / "short").read_text()
    assert "end (gen 40, or a shorter run's last)" in text and "devo-evo seed 7 at 12" in text
    with pytest.raises(ValueError, match="no run has reached generation 41"):
        analysis.voxel_report(["evo"], tmp_path / "none", at=41)


def test_cost_matched_comparison_and_classes_on_known_answers(tmp_path, monkeypatch):
    """"a" spends 6 evaluations a generation, "b" 3: a at 5 (30 evaluations) meets b at 10. a's
    best there is 10 + seed, b's 10 + seed / 2: a ahead on all 6 pairs, exact Wilcoxon p = 2/64."""
    frame = pd.concat([synthetic_run("a", s, 20, n=6, fitness=lambda g, i, s=s: 2.0 * g + s) for s in range(1, 7)]
                      + [synthetic_run("b", s, 20, n=3, fitness=lambda g, i, s=s: g + 0.5 * s) for s in range(1, 7)],
                      ignore_index=True)
    evaluations = analysis.measures.cumulative_evaluations(frame)
    assert analysis.measures.cost_matched_generation(evaluations, "a", 5, "b") == (30, 10, 30)
    assert analysis.measures.cost_matched_generation(evaluations, "b", 9, "a") == (27, 5, 30)  # 24 and 30: a tie
    with pytest.raises(ValueError, match="short of"):
        analysis.measures.cost_matched_generation(evaluations, "a", 15, "b")
    with pytest.raises(ValueError, match="no runs of condition 'c'"):
        analysis.measures.cost_matched_generation(evaluations, "a", 5, "c")
    best = analysis.population_best(frame)
    row = analysis.voxel.cost_matched_table(frame, best, [("a", 5, "b")]).iloc[0]
    assert (row.other_generation, row.pairs, row.higher, row["median"], row.other_median) == (10, 6, 6, 13.5, 11.75)
    assert row.p == pytest.approx(2 / 64)
    monkeypatch.setattr(analysis.voxel, "load_records", lambda *dirs, **kwargs: frame)
    text = analysis.voxel_report(["a", "b"], tmp_path, cost_matched=[("a", 5, "b")]).read_text()
    assert "| a (5, 30) | 13.50 | b (10, 30) | 11.75 | 6/6 | 0.0312 (" in text
    assert pd.read_csv(tmp_path / "cost_matched.csv").other_generation.tolist() == [10]
    # --pair: b against a at the last generation, 20: b's 20 + seed / 2 behind a's 40 + seed in all 6 pairs;
    # a run short of generation 20 (seed 7, both conditions) is left out of the pairs
    row = analysis.voxel.paired_table(best, [("b", "a")], 20).iloc[0]
    assert (row.pairs, row.higher, row["median"], row.other_median) == (6, 0, 21.75, 43.5)
    assert row.p == pytest.approx(2 / 64)
    short = analysis.population_best(pd.concat([synthetic_run(c, 7, 10, n=3, fitness=lambda g, i: 99.0)
                                                for c in ("a", "b")], ignore_index=True))
    assert analysis.voxel.paired_table(pd.concat([best, short]), [("b", "a")], 20).iloc[0].pairs == 6
    # a third condition c (b's fitness + 1): the pair c:b is its own test, Holm-adjusted over the report's four
    # (b and c against the reference a, a at equal cost, the pair), 4 x 2/64 at most
    third = pd.concat([synthetic_run("c", s, 20, n=3, fitness=lambda g, i, s=s: g + 0.5 * s + 1.0)
                       for s in range(1, 7)], ignore_index=True)
    monkeypatch.setattr(analysis.voxel, "load_records", lambda *dirs, **kwargs: pd.concat([frame, third]))
    text = analysis.voxel_report(["a", "b", "c"], tmp_path / "pairs", cost_matched=[("a", 5, "b")],
                                 pairs=[("c", "b")]).read_text()
    assert "## Pairs at generation 20" in text and "| c | 22.75 | b | 21.75 | 6/6 | 0.0312 (0.125) |" in text
    assert pd.read_csv(tmp_path / "pairs" / "paired.csv").other.tolist() == ["b"]
    with pytest.raises(ValueError, match=r"no runs of \['d'\]"):
        analysis.voxel.paired_table(best, [("d", "a")], 20)
    with pytest.raises(ValueError, match="against 'a' already"):
        analysis.voxel.paired_table(best, [("b", "a")], 20, reference="a")
    # the paper's classes, and discovery during a condition's own development
    assert analysis.measures.behaviour([-1, 30, 30.5, 65, 65.5]).tolist() == [
        "shuffling", "shuffling", "low rolling", "low rolling", "high rolling"]
    runs = analysis.measures.rolling_discovery(best[best.seed == 1], {"a": 16}).set_index("condition")
    assert (runs.loc["a", "discovered"], runs.loc["a", "discovered_in"]) == (15, "development")   # 2 * 15 + 1
    assert runs.loc["a", "best_end_of_development"] == 33 and runs.loc["a", "behaviour"] == "low rolling"  # 41
    assert runs.loc["b", "discovered_in"] == "never" and np.isnan(runs.loc["b", "best_end_of_development"])


def test_comparisons_between_generations_on_known_answers(tmp_path, monkeypatch):
    """--compare: "a"'s best is 2g + seed, "b"'s g + seed / 2 (six seeds). a at 10 (20 + seed) against
    itself at 5 (10 + seed): ahead on all 6 pairs, exact Wilcoxon p = 2/64; a at 5 against b at 10 is
    the cost-matched comparison's row; a run short of the later generation is left out."""
    frame = pd.concat([synthetic_run("a", s, 20, n=6, fitness=lambda g, i, s=s: 2.0 * g + s) for s in range(1, 7)]
                      + [synthetic_run("b", s, 20, n=3, fitness=lambda g, i, s=s: g + 0.5 * s) for s in range(1, 7)]
                      + [synthetic_run("a", 7, 8, n=6, fitness=lambda g, i: 1000.0)], ignore_index=True)
    best = analysis.population_best(frame)
    table = analysis.voxel.compared_table(best, [("a", 10, "a", 5), ("a", 5, "b", 10)])
    within, across = table.iloc[0], table.iloc[1]
    assert (within.pairs, within.higher, within["median"], within.other_median) == (6, 6, 23.5, 13.5)
    assert within.p == pytest.approx(2 / 64)
    assert (across.pairs, across.higher, across["median"], across.other_median) == (6, 6, 13.5, 11.75)
    with pytest.raises(ValueError, match="no run of 'a' has reached generation 21"):
        analysis.voxel.compared_table(best, [("a", 21, "a", 5)])
    with pytest.raises(ValueError, match=r"no runs of \['c'\]"):
        analysis.voxel.compared_table(best, [("c", 5, "a", 5)])
    with pytest.raises(ValueError, match="with itself"):
        analysis.voxel.compared_table(best, [("a", 5, "a", 5)])
    # in the report: its own section and csv, Holm-adjusted with the report's other tests (b against a at
    # the end, and the two comparisons: 3 tests, 3 x 2/64 at most)
    monkeypatch.setattr(analysis.voxel, "load_records", lambda *dirs, **kwargs: frame)
    text = analysis.voxel_report(["a", "b"], tmp_path, compared=[("a", 10, "a", 5), ("a", 5, "b", 10)]).read_text()
    assert "## Between generations" in text and "| a (10) | 23.50 | a (5) | 13.50 | 6/6 | 0.0312 (0.0938) |" in text
    assert pd.read_csv(tmp_path / "compared.csv").other_generation.tolist() == [5, 10]
    # every test in one table: all 6 pairs ahead, so P(d + d' > 0) = 1 and Noether's N = 3.4175^2 / 0.75 -> 16
    assert "The 3 tests above, Holm-adjusted together" in text
    assert "| a (gen 10) against a (gen 5) | 6 | 0.0312 (0.0938) | 1.00 | 16 |" in text
    tests = pd.read_csv(tmp_path / "tests.csv")
    assert tests.test.tolist()[0] == "b against a, end (gen 20)" and len(tests) == 3
    assert tests.pairs_needed.tolist() == [16.0, 16.0, 16.0]
    # the command line's form, and its errors
    assert cli_module._compare("devo-evo@30:devo-evo@120") == ("devo-evo", 30, "devo-evo", 120)
    assert cli_module._compare("mass@0.5@3:evo@4") == ("mass@0.5", 3, "evo", 4)
    for bad in ("devo-evo@30", "devo-evo@30:evo", "devo-evo@0:evo@3", "a@1:b@2:c@3", "@3:evo@4"):
        with pytest.raises(argparse.ArgumentTypeError, match="CONDITION@GENERATION:OTHER@GENERATION"):
            cli_module._compare(bad)


def test_voxel_champions_and_first_rolling_generation():
    """Known answers: a run whose rolling members appear from generation 7 on, and whose
    champion (generation 9) shuffles; a re-evaluated run's champion is in its last generation."""
    run = synthetic_run("a", 1, 10, n=3, fitness=lambda g, i: 100.0 if (g, i) == (9, 0) else g + i)
    run["revolutions"] = np.where((run.generation >= 7) & (run["index"] == 2), -2.5, 0.3)
    again = synthetic_run("b", 2, 10, n=3, fitness=lambda g, i: 100.0 if (g, i) == (9, 0) else g + i)
    again["member"] = again["index"]                               # survivors re-evaluated
    again["revolutions"] = 1.0
    champions = analysis.voxel.voxel_champions(pd.concat([run, again], ignore_index=True)).set_index("condition")
    a, b = champions.loc["a"], champions.loc["b"]
    assert (a.fitness, a.champion_generation, a.revolutions, a.rolls) == (100.0, 9, 0.3, False)
    assert a.first_rolled == 7 and a.rolling_evaluations == 4 and a.evaluations == 30
    assert (b.fitness, b.champion_generation) == (12.0, 10) and np.isnan(b.first_rolled) and not b.rolls


def test_voxel_figures_count_negative_fitness_as_zero_and_the_csv_keeps_the_sign(tmp_path, monkeypatch):
    """Kriegman's plot_main.py: df.fitness <= 0 -> 0 before the medians."""
    frames = [synthetic_run("evo", seed, 10, n=2, fitness=lambda g, i, s=seed: -5.0 + s * 0.1 + i)
              for seed in range(1, 4)]
    frame = pd.concat(frames, ignore_index=True)
    best = analysis.population_best(frame)
    assert (best.best < 0).all()
    ax = analysis.figure_median_fitness(best, resamples=200).axes[0]
    assert np.allclose(ax.get_lines()[0].get_ydata(), 0.0)
    ax = analysis.figure_trajectories(best).axes[0]
    assert all(np.allclose(line.get_ydata(), 0.0) for line in ax.get_lines() if len(line.get_ydata()) > 2)
    monkeypatch.setattr(analysis.voxel, "load_records", lambda *dirs, **kwargs: frame)
    text = analysis.voxel_report(["evo"], tmp_path).read_text()
    assert "| evo | 3 | 0.00 [0.00, 0.00] |" in text and "counts as 0" in text
    assert (pd.read_csv(tmp_path / "population_best.csv").best < 0).all()


def test_voxel_runs_get_the_voxel_report_and_replay_exactly(tmp_path, capsys):
    common = ["--env", "DevoEvo/VoxelGait-v0", "--optimizer", "afpo", "--population", "3", "--generations", "4",
              "--seeds", "1-2", "--checkpoint-every", "2", "--quiet"]
    assert cli_main(["evolve", "--schedule", "adult", "--out", str(tmp_path / "evo")] + common) == 0
    assert cli_main(["evolve", "--schedule", "linear-mass:0.25@2", "--out", str(tmp_path / "devo-evo")] + common) == 0
    assert cli_main(["report", str(tmp_path / "evo"), str(tmp_path / "devo-evo"),
                     "--out", str(tmp_path / "report"), "--cost-matched", "devo-evo@2:evo",
                     "--compare", "devo-evo@1:devo-evo@2"]) == 0
    text = (tmp_path / "report" / "report.md").read_text()
    assert "## Between generations" in text and "| devo-evo (1) |" in text and "| devo-evo (2) |" in text
    assert "end of development (gen 2)" in text and "| evo | 2 |" in text and "| devo-evo | 2 |" in text
    assert "| devo-evo (2, 10) |" in text and "| evo (2, 10) |" in text     # 3 + 7 evaluations each
    runs = pd.read_csv(tmp_path / "report" / "runs.csv").set_index("condition")
    assert np.isnan(runs.loc["evo", "best_end_of_development"]).all()          # evo never develops
    assert runs.loc["devo-evo", "best_end_of_development"].notna().all()
    for bad in ("devo-evo:evo", "devo-evo@x:evo", "devo-evo@2"):
        with pytest.raises(SystemExit):
            cli_main(["report", str(tmp_path / "evo"), "--cost-matched", bad])
    capsys.readouterr()
    assert cli_main(["report", str(tmp_path / "evo"), str(tmp_path / "devo-evo"), "--out", str(tmp_path / "r2"),
                     "--cost-matched", "devo-evo@4:evo", "--at", "3"]) == 2
    assert "devo-evo's runs have not reached generation 4" in capsys.readouterr().err
    assert cli_main(["report", str(tmp_path / "evo"), str(tmp_path / "devo-evo"), "--out", str(tmp_path / "r3"),
                     "--compare", "devo-evo@4:devo-evo@1", "--at", "3"]) == 2
    assert "no run of 'devo-evo' has reached generation 4" in capsys.readouterr().err
    assert (tmp_path / "report" / "median_fitness.png").exists() and (tmp_path / "report" / "trajectories.svg").exists()
    # no motor noise: the film of the best member reproduces its recorded fitness
    assert cli_main(["replay", str(tmp_path / "devo-evo" / "seed_0001"), "--generation", "1",
                     "--video", str(tmp_path / "best.gif")]) == 0
    out = capsys.readouterr().out
    recorded = out.split("recorded fitness ")[1].split(" body lengths")[0]
    assert out.split("this replay ")[1].split(" body lengths")[0] == recorded
    assert (tmp_path / "best.gif").stat().st_size > 10_000


def test_the_3d_population_file_shares_the_main_files_seeds_and_folder(tmp_path):
    """examples/voxel_paper_population.toml (issue 27's run 3): the conditions with 15 and 7
    survivors go beside voxel_paper.toml's, with its seeds, generations, robot and folder."""
    from agents.experiment import experiment_tasks, load_experiment

    examples = Path(__file__).resolve().parents[1] / "examples"
    main, _, out = experiment_tasks(load_experiment(examples / "voxel_paper.toml"))
    tasks, dirs, population_out = experiment_tasks(load_experiment(examples / "voxel_paper_population.toml"))
    assert population_out == out and [d.name for d in dirs] == ["devo-evo-pop15", "evo-devo-pop15", "devo-evo-pop7"]
    assert {c.seed for c, _ in tasks} == {c.seed for c, _ in main} and len(tasks) == 60
    reference = {c.condition: c for c, _ in main}
    twins = {"devo-evo-pop15": "devo-evo", "evo-devo-pop15": "evo-devo", "devo-evo-pop7": "devo-evo"}
    for config, _ in tasks:
        twin = reference[twins[config.condition]]
        assert (config.schedule, config.generations, config.env_id, config.env_kwargs) == (
            twin.schedule, twin.generations, twin.env_id, twin.env_kwargs)
        survivors = {"devo-evo-pop15": 15, "evo-devo-pop15": 15, "devo-evo-pop7": 7}[config.condition]
        assert config.optimizer_kwargs == {**twin.optimizer_kwargs, "population": survivors}


def test_the_3d_experiment_file_runs_end_to_end(tmp_path, capsys):
    """examples/voxel_paper.toml (issue 27) as a user runs it, shrunk to 1 seed x 3 generations of
    3 survivors and 2 generations of development: evolve, then the report at equal cost."""
    import re

    from agents.experiment import experiment_tasks, load_experiment

    path = Path(__file__).resolve().parents[1] / "examples" / "voxel_paper.toml"
    tasks, dirs, _ = experiment_tasks(load_experiment(path), tmp_path)
    assert len(tasks) == 100 and [d.name for d in dirs] == ["devo-evo", "evo", "evo-devo", "devo-evo-0.1",
                                                             "devo-evo-0.5"]
    configs = {c.condition: c for c, _ in tasks}
    assert {n: c.optimizer_kwargs["reevaluate"] for n, c in configs.items()} == {
        "devo-evo": 120, "evo": 0, "evo-devo": 0, "devo-evo-0.1": 120, "devo-evo-0.5": 120}
    assert configs["evo-devo"].env_kwargs == {"encoding": "evo-devo"} and configs["evo"].env_id == "DevoEvo/VoxelGait-v1"
    from agents.runner import _dynamics
    from devoevo_gym.robots.voxel import DYNAMICS
    assert {_dynamics(c) for c in configs.values()} == {DYNAMICS["voxelyze"]}
    text = path.read_text().replace('"1-20"', '"1"').replace('"30"', '"3"').replace("@120", "@2")
    text = re.sub(r"(?m)^generations = 600$", "generations = 3", text)
    small = tmp_path / "small.toml"
    small.write_text(text.replace('"runs/voxel-paper"', repr(str(tmp_path / "runs")).replace("'", '"')))
    assert cli_main(["evolve", "--config", str(small), "--quiet"]) == 0
    frame = load_records(tmp_path / "runs" / "devo-evo")
    assert frame.groupby("generation").size().tolist() == [3, 7, 4]        # re-evaluated while it develops
    assert cli_main(["report", str(tmp_path / "runs"), "--out", str(tmp_path / "report"),
                     "--cost-matched", "devo-evo@2:evo-devo", "--pair", "devo-evo-0.1:evo"]) == 0
    report = (tmp_path / "report" / "report.md").read_text()
    assert "| devo-evo (2, 10) |" in report and "| evo-devo (3, 11) |" in report   # 3+7 against 3+4+4
    assert "## Pairs at generation 3" in report and "| devo-evo-0.1 |" in report.split("## Pairs")[1]
    for condition in ("evo", "evo-devo", "devo-evo-0.1", "devo-evo-0.5"):
        assert f"| {condition} | 1 |" in report
    # examples/development_rate.py on the developing runs (it checks that the earlier evaluations reproduce)
    development_rate = _example_module("development_rate")
    folder = str(tmp_path / "runs" / "devo-evo")
    least = development_rate.reevaluations(frame).fitness_before.min()
    assert least < 1          # three random gaits at a quarter of the mass: none moves a body length
    with pytest.raises(SystemExit, match="no survivor had moved 1 body lengths"):
        development_rate.main([folder])
    capsys.readouterr()
    development_rate.main([folder, "--per-band", "2", "--least", str(least)])
    out = capsys.readouterr().out
    assert "3 re-evaluations in development over 1 runs" in out and "bit for bit" in out
    assert "our step 0.75000-0.75000" in out and f"{least:g}-10    2     3     1" in out


def _example_module(name):
    """examples/<name>.py, imported from its file (examples are not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, Path(__file__).parents[1] / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_development_rate_pairs_each_reevaluation_with_the_generation_before():
    """examples/development_rate.py: a survivor re-evaluated at a heavier mass is paired with its
    fitness the generation before; one carried at the same mass, or new, is not."""
    frame = pd.DataFrame({"seed": [1, 1, 1, 1, 1, 1, 2, 2], "generation": [1, 1, 2, 2, 3, 3, 1, 2],
                          "member": [7, 8, 7, 9, 7, 9, 7, 7], "fitness": [1.0, 2.0, 1.5, 3.0, 1.5, 3.0, 4.0, 2.0],
                          "mass": [0.25, 0.25, 0.5, 0.5, 0.5, 0.5, 0.25, 0.5]})
    pairs = _example_module("development_rate").reevaluations(frame)
    assert pairs[["seed", "generation", "member", "fitness_before", "fitness", "mass_before"]].values.tolist() == [
        [1, 2, 7, 1.0, 1.5, 0.25], [2, 2, 7, 4.0, 2.0, 0.25]]


def test_obrien_fleming_boundaries_are_the_published_ones():
    """O'Brien & Fleming's constants (e.g. Jennison & Turnbull, Table 2.3): two looks at a
    two-sided 0.05: 2.797, 1.977; three: 3.471, 2.454, 2.004.  The README's threshold for the
    40-seed headline (two looks at 0.01) is 3.648 then 2.580, nominal p 0.00026 and 0.0099."""
    from scipy import stats

    from agents.analysis.statistics import obrien_fleming

    np.testing.assert_allclose(obrien_fleming(2, 0.05), [2.797, 1.977], atol=6e-4)
    np.testing.assert_allclose(obrien_fleming(3, 0.05), [3.471, 2.454, 2.004], atol=6e-4)
    np.testing.assert_allclose(obrien_fleming(1, 0.05), [stats.norm.isf(0.025)], atol=1e-8)
    bounds = obrien_fleming(2, 0.01)
    np.testing.assert_allclose(bounds, [3.648, 2.580], atol=6e-4)
    np.testing.assert_allclose(2 * stats.norm.sf(bounds), [0.00026, 0.0099], rtol=0.02)
    with pytest.raises(ValueError):
        obrien_fleming(0, 0.01)


def _headline_module(monkeypatch, recorded):
    """examples/headline_test.py, its seeds 21-40 file at ``recorded``."""
    module = _example_module("headline_test")
    monkeypatch.setattr(module, "RECORDED", recorded)
    return module


def test_the_headline_test_waits_for_all_40_pairs(tmp_path, monkeypatch, capsys):
    """examples/headline_test.py takes seeds 1-20 from the committed per-run values and makes
    no test (prints no p) until all 40 pairs have reached generation 1000."""
    module = _headline_module(monkeypatch, tmp_path / "recorded.csv")
    assert module.main([str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "20 of 40" in out and "40 committed values" in out and "p =" not in out
    # part-way: a condition folder with runs short of generation 1000, another with no records yet
    from agents.runner import RunConfig, run_evolution

    run_evolution(RunConfig(seed=21, generations=2, env_kwargs={"episode_time": 12.0}),
                  tmp_path / "adult" / "seed_0021")
    (tmp_path / "muscle0.5" / "seed_0021").mkdir(parents=True)
    assert module.main([str(tmp_path)]) == 1
    assert "20 of 40" in capsys.readouterr().out


def test_the_headline_test_records_finished_runs_and_checks_them_against_their_folders(
        tmp_path, monkeypatch, capsys):
    """``--record`` keeps the finished runs of seeds 21-40 as committed values (a study over
    machines whose folders do not survive); later they count without their folders, a rerun must
    agree with them to the last digit, and a run short of the generation is not recorded."""
    from agents.runner import RunConfig, run_evolution

    recorded = tmp_path / "docs" / "final_fitness.csv"
    module = _headline_module(monkeypatch, recorded)
    monkeypatch.setattr(module, "GENERATION", 3)            # "finished" = 3 generations here
    study = tmp_path / "runs"
    config = {"generations": 3, "env_kwargs": {"episode_time": 12.0}}
    run_evolution(RunConfig(seed=21, schedule="adult", **config), study / "adult" / "seed_0021")
    run_evolution(RunConfig(seed=21, schedule="muscle:0.5@2", **config), study / "muscle0.5" / "seed_0021")
    run_evolution(RunConfig(seed=22, schedule="adult", generations=2, env_kwargs=config["env_kwargs"]),
                  study / "adult" / "seed_0022")
    assert module.main([str(study), "--record"]) == 1
    out = capsys.readouterr().out
    assert "recorded 2 new run(s)" in out and "21 of 40" in out and "2 from run folders" in out
    table = pd.read_csv(recorded)
    assert sorted(zip(table.condition, table.seed)) == [("adult", 21), ("muscle0.5", 21)]
    expected = module.measured_finals(study)
    # recording again adds nothing; without the folders the recorded values stand in, unchanged
    assert module.main([str(study), "--record"]) == 1
    assert "recorded 0 new run(s)" in capsys.readouterr().out
    finals, sources = module.per_run_finals(tmp_path / "elsewhere", recorded)
    assert sources[("adult", 21)] == sources[("muscle0.5", 21)] == "committed"
    got = finals[finals.seed == 21].sort_values("condition").final.to_numpy()
    np.testing.assert_array_equal(got, expected.sort_values("condition").final.to_numpy())
    # a committed value that its run folder does not reproduce is an error, not a choice
    table.loc[table.condition == "adult", "final"] += 1e-9
    table.to_csv(recorded, index=False, float_format="%.17g")
    with pytest.raises(SystemExit, match="differ.*adult seed 21"):
        module.main([str(study)])
    before = recorded.read_text()
    with pytest.raises(SystemExit, match="differ"):
        module.main([str(study), "--record"])                # and nothing is recorded beside it
    assert recorded.read_text() == before


def test_the_headline_test_on_40_pairs_applies_the_sequential_threshold(tmp_path, monkeypatch, capsys):
    """With 40 pairs in, the primary test is the paired Wilcoxon on all 40 against 0.0099, the
    replication the same on seeds 21-40 against 0.01 (known values made to fall between them)."""
    from scipy import stats

    module = _headline_module(monkeypatch, Path("unused.csv"))
    rng = np.random.default_rng(4)
    adult = rng.normal(500, 50, 40)
    muscle = adult + rng.normal(30, 60, 40)
    table = pd.DataFrame({"condition": ["adult"] * 40 + ["muscle0.5"] * 40, "seed": list(range(1, 41)) * 2,
                          "final": np.concatenate([adult, muscle])})
    sources = {(c, s): "run folder" for c, s in table[["condition", "seed"]].itertuples(index=False)}
    monkeypatch.setattr(module, "per_run_finals", lambda study, recorded: (table, sources))
    assert module.main(["unused"]) == 0
    out = capsys.readouterr().out.splitlines()
    p_all = stats.wilcoxon(adult, muscle).pvalue
    p_rep = stats.wilcoxon(adult[20:], muscle[20:]).pvalue
    assert f"p = {p_all:.3g}" in out[1] and f"p = {p_rep:.3g}" in out[2]
    gain = 100 * (muscle - adult).mean() / adult.mean()
    assert f"({gain:+.0f} % of adult's {adult.mean():.0f} m)" in out[1]
    assert ("not significant" in out[1]) == (p_all >= 0.00989) and out[1].endswith("at 0.009892")
    assert ("not significant" in out[2]) == (p_rep >= 0.01) and out[2].endswith("at 0.01")
    # --figure draws the 40 pairs, each group (first look, replication) in its colour
    figure = tmp_path / "figs" / "pairs.png"
    assert module.main(["unused", "--figure", str(figure)]) == 0
    assert figure.stat().st_size > 0 and figure.with_suffix(".svg").stat().st_size > 0


def test_paired_figure_draws_each_seed_and_the_sorted_differences():
    """figure_paired: a line per seed from reference to condition, bars of the sorted paired
    differences coloured by group, and the paired Wilcoxon test in the title."""
    from matplotlib.colors import to_rgba
    from scipy import stats

    from agents.analysis import figure_paired

    reference = np.array([500.0, 420.0, 610.0, 380.0, 450.0, 530.0])
    other = np.array([560.0, 400.0, 700.0, 455.0, 451.0, 610.0])
    final = pd.DataFrame({"condition": ["adult"] * 6 + ["muscle0.5"] * 6, "seed": list(range(1, 7)) * 2,
                          "final": np.concatenate([reference, other])})
    fig = figure_paired(final, "adult", "muscle0.5", groups={"first": range(1, 4), "second": range(4, 7)})
    left, right = fig.axes
    lines = left.get_lines()
    assert len(lines) == 6
    for line, a, b in zip(lines, reference, other):
        np.testing.assert_array_equal(line.get_ydata(), [a, b])
    bars = right.patches
    difference = other - reference
    order = np.argsort(difference, kind="stable")
    np.testing.assert_allclose([bar.get_height() for bar in bars], difference[order])
    # seeds 1-3 are the first group (C0), 4-6 the second (C1)
    expected = [to_rgba("C0") if order_i < 3 else to_rgba("C1") for order_i in order]
    assert [bar.get_facecolor() for bar in bars] == expected
    p = stats.wilcoxon(reference, other).pvalue
    assert right.get_title() == f"5 of 6 pairs higher; paired Wilcoxon p = {p:.2g}"
