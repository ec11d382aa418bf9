"""The paper's per-run measures, from the records of :func:`agents.records.load_records`
(columns ``condition, seed, generation, member, parent, fitness, rolled, genotype, ...``):
final fitness, its moving window, champions and their genealogies, the population's best.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

FINAL_WINDOW = 50       # generations over which final fitness is taken
FINAL_BEST = 10         # ... as the mean of this many best fitnesses


# --- fitness ------------------------------------------------------------------

def _conditions(frame) -> list:
    """The frame's conditions, in the order they first appear."""
    return list(dict.fromkeys(frame.condition))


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


def _runs_of(curves: pd.DataFrame, condition) -> pd.DataFrame:
    """One condition's :func:`final_fitness_curve`, a column per seed."""
    return curves[curves.condition == condition].pivot(index="generation", columns="seed", values="final")


def mean_final_fitness_curve(curves: pd.DataFrame) -> pd.DataFrame:
    """Fig. 3B's bold curves: per generation (rows) the mean over each condition's runs (columns)
    of :func:`final_fitness_curve`, at the generations all its runs have reached."""
    return pd.DataFrame({c: _runs_of(curves, c).dropna().mean(axis=1) for c in _conditions(curves)})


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


# --- the voxel robot (Kriegman et al. 2018's conventions) -----------------------------

ROLLING_BODY_LENGTHS = 30.0     # the paper's split of voxel gaits: shuffling below, rolling above
HIGH_ROLLING_BODY_LENGTHS = 65.0    # and its "high rolling" class above this
BEHAVIOURS = ("shuffling", "low rolling", "high rolling")


def behaviour(fitness) -> np.ndarray:
    """The paper's class of each fitness (body lengths): shuffling up to 30, low rolling up to
    65, high rolling above (Kriegman et al. 2018's trajectories figure)."""
    fitness = np.asarray(fitness, dtype=float)
    return np.array(BEHAVIOURS)[(fitness > ROLLING_BODY_LENGTHS).astype(int)
                                + (fitness > HIGH_ROLLING_BODY_LENGTHS).astype(int)]


def cumulative_evaluations(frame) -> pd.DataFrame:
    """Evaluations each run has spent by the end of each generation (records rows; the
    evo-devo runs' re-evaluations on the adult robot after the run are not counted): columns
    condition, seed, generation, evaluations."""
    counts = frame.groupby(["condition", "seed", "generation"], sort=False).size().rename("evaluations")
    counts = counts.reset_index().sort_values(["condition", "seed", "generation"], kind="stable")
    counts["evaluations"] = counts.groupby(["condition", "seed"]).evaluations.cumsum()
    return counts.reset_index(drop=True)


def cost_matched_generation(evaluations: pd.DataFrame, condition, generation: int, other) -> tuple[int, int, int]:
    """The generation at which ``other``'s runs have spent as many evaluations as ``condition``'s
    by ``generation`` (the nearest; a tie goes to the later), as ``(evaluations of condition,
    other's generation, its evaluations)`` (medians over runs; a :func:`cumulative_evaluations` table).

    :raises ValueError: if a condition is missing, ``condition`` has not reached ``generation``
        or ``other``'s runs stop short of that cost."""
    def median(c):
        table = evaluations[evaluations.condition == c]
        if table.empty:
            raise ValueError(f"no runs of condition {c!r} (there are {', '.join(map(str, _conditions(evaluations)))})")
        return table.groupby("generation").evaluations.median()

    mine, theirs = median(condition), median(other)
    if generation not in mine.index:
        raise ValueError(f"{condition}'s runs have not reached generation {generation} (last {mine.index.max()})")
    cost = float(mine.loc[generation])
    if theirs.max() < cost:
        raise ValueError(f"{other}'s runs spend {theirs.max():.0f} evaluations by generation {theirs.index.max()}, "
                         f"short of {condition}'s {cost:.0f} at generation {generation}")
    gap = (theirs - cost).abs().to_numpy()
    k = len(gap) - 1 - int(np.argmin(gap[::-1]))            # the nearest, the later of a tie
    return int(cost), int(theirs.index[k]), int(theirs.iloc[k])


def rolling_discovery(best: pd.DataFrame, development_end=None) -> pd.DataFrame:
    """One row per run of a :func:`population_best` table: ``best`` at its last generation and
    its ``behaviour``, ``discovered`` (the first generation the population's best rolls, above
    :data:`ROLLING_BODY_LENGTHS`; NaN: never), ``discovered_in`` ("development" up to the
    condition's last generation of development, "after" it or in a condition that does not
    develop, "never"), ``rolls_at_end`` and
    ``lost`` (discovered, not rolling at the end), and the best at the end of development
    (``best_end_of_development``; NaN for a condition that does not develop).

    :param development_end: the last generation of development, one for all conditions or a
        dict condition -> generation (0 or absent: adult throughout)."""
    rows = []
    for (condition, seed), run in best.groupby(["condition", "seed"], sort=False):
        run = run.sort_values("generation")
        end = development_end.get(condition, 0) if isinstance(development_end, dict) else development_end
        rolling = run.generation[run.best.to_numpy() > ROLLING_BODY_LENGTHS]
        first = float(rolling.min()) if len(rolling) else float("nan")
        final = float(run.best.iloc[-1])
        where = "never" if np.isnan(first) else "development" if end and first <= end else "after"
        upto = run[run.generation <= end] if end else run.iloc[:0]
        rows.append({"condition": condition, "seed": int(seed), "last_generation": int(run.generation.iloc[-1]),
                     "best": final, "behaviour": str(behaviour(final)), "discovered": first, "discovered_in": where,
                     "rolls_at_end": final > ROLLING_BODY_LENGTHS,
                     "lost": bool(not np.isnan(first) and final <= ROLLING_BODY_LENGTHS),
                     "best_end_of_development": float(upto.best.iloc[-1]) if len(upto) else float("nan")})
    return pd.DataFrame(rows)


def reevaluated(run: pd.DataFrame) -> pd.Series:
    """Per generation of one run (index, sorted): whether it evaluated its survivors again
    (recorded a member first recorded in an earlier generation)."""
    first = run.groupby("member").generation.transform("min")
    again = (run.generation > first).groupby(run.generation).any()
    return again.sort_index()


def population_best(frame) -> pd.DataFrame:
    """Fitness of the best member of the population at each generation of each run.

    A generation that re-evaluates its survivors (members recorded before) holds every
    member's current fitness.  One that does not records only its newcomers, but the
    population keeps its best member with the fitness it was told, so its best is the best
    since the last re-evaluating generation (AFPO's ``reevaluate``: always, never, or while
    the body develops).  Columns condition, seed, generation, best.
    """
    rows = []
    for (condition, seed), run in frame.groupby(["condition", "seed"], sort=False):
        maxima = run.groupby("generation")["fitness"].max().sort_index()
        fresh = reevaluated(run).reindex(maxima.index).to_numpy()
        best = maxima.to_numpy().copy()
        for k in range(1, len(best)):
            if not fresh[k]:
                best[k] = max(best[k], best[k - 1])
        rows.append(pd.DataFrame({"condition": condition, "seed": seed, "generation": maxima.index,
                                  "best": best}))
    return pd.concat(rows, ignore_index=True)


def clipped_at_zero(best: pd.DataFrame) -> pd.DataFrame:
    """A :func:`population_best` table with negative fitness set to 0, as Kriegman's
    ``plot_main.py`` plots it (``df.fitness <= 0 -> 0``); the records keep the signed values."""
    return best.assign(best=best.best.clip(lower=0.0))
