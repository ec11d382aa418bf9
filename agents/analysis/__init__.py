"""The paper's analyses of run records, their figures and the reports.

All functions take the DataFrame of :func:`agents.records.load_records`
(columns ``condition, seed, generation, member, parent, fitness, rolled,
genotype, ...``) or tables made from it, and use scipy for the statistics.

Modules:

- :mod:`~agents.analysis.statistics`: confidence intervals, the bootstrap, paired tests by seed;
- :mod:`~agents.analysis.measures`: final fitness, champions, genealogies, the population's best;
- :mod:`~agents.analysis.figures`: the paper's and Kriegman et al.'s figures;
- :mod:`~agents.analysis.paper`: the 2D report (:func:`report`);
- :mod:`~agents.analysis.voxel`: the voxel report (:func:`voxel_report`).

Every public name is importable from ``agents.analysis`` itself.
"""

from agents.analysis.figures import (
    MIN_RUNS_FOR_BAND, figure_final_boxplots, figure_final_fitness_curves, figure_fitness_curves,
    figure_fitness_vs_evaluations, figure_genealogy_fitness, figure_genealogy_pca, figure_median_fitness,
    figure_mutation_distance, figure_paired, figure_rolling_split, figure_runs, figure_trajectories,
    plot_fitness, save_figure,
)
from agents.analysis.measures import (
    FINAL_BEST, FINAL_WINDOW, ROLLING_BODY_LENGTHS, ancestry, best_per_generation, champion,
    champion_mutation_distances, clipped_at_zero, final_fitness, final_fitness_curve, genealogy_distance,
    genealogy_fitness_correlation, genealogy_summary, lineage_table, mean_final_fitness_curve, population_best,
    rolling_mean,
)
from agents.analysis.paper import PaperTables, as_of, paper_tables, render_report, report
from agents.analysis.statistics import (
    ALPHA, bootstrap_ci, bootstrap_mean_band, bootstrap_median_ci, mean_with_ci, paired_by_seed, paired_rolling,
    holm, paired_test, paired_values, pca, signed_rank_pairs_needed, stars, tost_paired,
)
from agents.analysis.voxel import (
    VoxelTables, population_best_at, render_voxel_report, voxel_report, voxel_tables,
)

__all__ = [
    "ALPHA", "FINAL_BEST", "FINAL_WINDOW", "MIN_RUNS_FOR_BAND", "ROLLING_BODY_LENGTHS", "ancestry", "as_of",
    "best_per_generation", "bootstrap_ci", "bootstrap_mean_band", "bootstrap_median_ci", "champion",
    "champion_mutation_distances", "clipped_at_zero", "figure_final_boxplots", "figure_final_fitness_curves",
    "figure_fitness_curves", "figure_fitness_vs_evaluations", "figure_genealogy_fitness", "figure_genealogy_pca",
    "figure_median_fitness", "figure_mutation_distance", "figure_paired", "figure_rolling_split", "figure_runs",
    "figure_trajectories", "final_fitness", "final_fitness_curve", "genealogy_distance",
    "genealogy_fitness_correlation", "genealogy_summary", "holm", "lineage_table", "mean_final_fitness_curve",
    "mean_with_ci", "paired_by_seed", "paired_rolling", "paired_test", "paired_values", "paper_tables",
    "PaperTables", "pca", "plot_fitness", "population_best", "population_best_at", "render_report",
    "render_voxel_report", "report", "rolling_mean", "save_figure", "signed_rank_pairs_needed", "stars",
    "tost_paired", "voxel_report", "voxel_tables", "VoxelTables",
]
