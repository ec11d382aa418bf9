"""Age-Fitness Pareto Optimisation: Pareto selection, ages, newcomers, mutation, checkpoints."""

import json

import numpy as np
import pytest

from agents.afpo import AFPO, pareto_levels, pareto_select


def test_pareto_levels_on_a_hand_made_population():
    #            fitness  age
    pool = [(10.0, 5),    # A: the fittest
            (8.0, 0),     # B: youngest, on the front
            (9.0, 5),     # C: dominated by A only
            (7.0, 1),     # D: dominated by B only
            (6.0, 6)]     # E: dominated by A, B, C, D
    f, a = np.array([p[0] for p in pool]), np.array([p[1] for p in pool])
    assert pareto_levels(f, a).tolist() == [0, 0, 1, 1, 4]
    # the front first, then the next level cut by fitness
    assert pareto_select(f, a, ids=np.arange(5), n=3).tolist() == [0, 1, 2]
    assert pareto_select(f, a, ids=np.arange(5), n=2).tolist() == [0, 1]


def test_ages_clones_and_newcomers():
    opt = AFPO(dim=6, seed=0, population=4)
    first = opt.ask()
    assert first.shape == (4, 6) and (opt.parent_ids == -1).all()
    opt.tell(first, np.arange(4.0))
    assert opt.ages.tolist() == [1, 1, 1, 1]
    second = opt.ask()
    assert len(second) == 4 + 4 + 1                       # survivors, one clone each, one newcomer
    assert opt.parent_ids[:4].tolist() == opt.member_ids[:4].tolist()       # survivors re-evaluated
    assert opt.parent_ids[4:8].tolist() == opt.member_ids[:4].tolist()      # clone i of survivor i
    assert opt.parent_ids[8] == -1
    assert ((second >= 0) & (second <= 1)).all()
    # clones inherit their parent's age; the newcomer starts at 0; all age by one
    ids = opt.member_ids.copy()
    fitness = np.r_[np.zeros(4), np.full(4, 5.0), 9.0]     # clones beat survivors, the newcomer beats all
    opt.tell(second, fitness)
    assert set(opt.ids.tolist()) - {ids[8]} <= set(ids[4:8].tolist())      # the fitter clones replace survivors
    assert ids[8] in opt.ids and opt.ages[list(opt.ids).index(ids[8])] == 1
    assert all(opt.ages[list(opt.ids).index(i)] == 2 for i in opt.ids if i != ids[8])


def test_rates_stay_bounded_and_groups_share_them():
    opt = AFPO(dim=8, seed=1, population=5, rate_groups=[0, 0, 1, 1, 2, 2, 3, 3])
    assert opt.rates is None and opt.min_rate == 0.25
    for _ in range(30):
        g = opt.ask()
        opt.tell(g, -((g - 0.7) ** 2).sum(axis=1))
    assert ((opt.rates >= 0.25) & (opt.rates <= 1.0)).all() and opt.rates.shape == (5, 4)
    assert opt.fitness.max() > -0.5                        # it optimises


def test_exact_ties_go_to_the_newer_individual():
    """softbot.py's calc_dominance: tied on fitness and age, the newer (higher id) dominates,
    as an unmutated clone does its parent."""
    f, a, ids = np.array([5.0, 5.0, 5.0, 1.0]), np.array([3, 3, 3, 0]), np.array([7, 20, 12, 30])
    assert pareto_levels(f, a).tolist() == [0, 0, 0, 0]
    assert pareto_levels(f, a, ids).tolist() == [2, 0, 1, 0]
    assert pareto_select(f, a, ids, 2, np.random.default_rng(0)).tolist() == [1, 3]


def _one_front(n):
    """n mutually non-dominated individuals: the fitter, the older.  Sorted order: n-1, ..., 0."""
    return np.arange(n, dtype=float), np.arange(n), np.arange(n)


def test_the_last_front_is_cut_at_random_with_kriegmans_bias():
    """selection.py: the level that does not fit keeps its first, then draws member i of L with
    probability log((i + 1) / i) / log L, not the fittest."""
    f, a, ids = _one_front(10)
    rng = np.random.default_rng(0)
    counts = np.zeros(10)
    for _ in range(20_000):
        keep = pareto_select(f, a, ids, 2, rng)
        assert 9 in keep                                   # the level's first (the fittest) always stays
        counts[9 - keep[keep != 9][0]] += 1                # its position in the level
    expected = np.log(np.arange(2, 11) / np.arange(1, 10)) / np.log(10)
    assert counts[0] == 0 and np.allclose(counts[1:] / counts.sum(), expected, atol=0.01)
    # whole levels before it, in order; the survivors are distinct
    keep = pareto_select(np.r_[f, 100.0], np.r_[a, 0], np.r_[ids, 99], 6, rng)
    assert 10 in keep and 9 in keep and len(set(keep.tolist())) == 6
    # without an rng, the level is cut in order (fitness, then youth, then newness)
    assert pareto_select(f, a, ids, 3).tolist() == [7, 8, 9]


def test_mutation_as_kriegman_runs_it():
    groups = [list(range(24, 48)), list(range(48))]          # the voxel robot's: sizes, phases
    opt = AFPO(dim=72, seed=4, population=30, rate_groups=groups)
    assert opt.min_rate == 1 / 48 and opt.rate_sigma == pytest.approx(4 / 48) and opt.networks == [(0, 24), (24, 72)]
    first = opt.ask()
    # the first rates are already mutated: 1/48 + N(0, 4/48), clipped to [1/48, 1]
    fresh = opt._pool[0]["rates"]
    at_floor = (fresh == 1 / 48).mean()
    assert 0.35 < at_floor < 0.65 and ((fresh >= 1 / 48) & (fresh <= 1)).all()
    opt.tell(first, np.arange(30.0))
    # every child mutates all its rates additively
    opt.rates[:] = 0.5
    opt.ask()
    pool = opt._pool[0]
    steps = pool["rates"][30:60] - 0.5
    assert (steps != 0).all() and steps.std() == pytest.approx(4 / 48, rel=0.05) and abs(steps.mean()) < 0.005
    assert pool["rates"][60].shape == (48,) and (pool["rates"][60] >= 1 / 48).all()
    # sizes, phases or both, each a third of the time; a chosen network mutates at its clone's rates
    outcomes = {"sizes": 0, "phases": 0, "both": 0, "none": 0}
    opt.genotypes[:] = 0.5
    for _ in range(60):
        opt.rates[:] = 1.0                                  # every gene of a chosen network changes
        g = opt.ask()
        for clone in g[30:60]:
            s, p = (clone[:24] != 0.5).any(), (clone[24:] != 0.5).any()
            outcomes["both" if s and p else "sizes" if s else "phases" if p else "none"] += 1
    total = sum(outcomes.values())
    assert outcomes["none"] == 0
    for k in ("sizes", "phases", "both"):
        assert outcomes[k] / total == pytest.approx(1 / 3, abs=0.04)


def test_no_gene_change_is_forced_and_the_new_rates_are_used():
    opt = AFPO(dim=72, seed=5, population=30, rate_groups=[list(range(24, 48)), list(range(48))])
    opt.tell(opt.ask(), np.zeros(30))
    g = opt.ask()
    assert (g[:30] == g[30:60]).all(axis=1).any()           # some clones are their parent's copy
    # parent rates at the floor (1/48 of the genes), but the clone's rates, mutated with a huge step,
    # are 1 for about half of them: about half the genes change
    opt = AFPO(dim=48, seed=6, population=20, rate_groups=[list(range(48))], rate_sigma=10.0)
    opt.tell(opt.ask(), np.zeros(20))
    opt.rates[:] = opt.min_rate
    g = opt.ask()
    changed = (g[:20] != g[20:40]).mean()
    assert 0.35 < changed < 0.65


def test_without_reevaluation_only_new_members_are_asked():
    opt = AFPO(dim=3, seed=2, population=3, reevaluate=False)
    opt.tell(opt.ask(), [1.0, 2.0, 3.0])
    assert len(opt.ask()) == 3 + 1


def test_reevaluation_for_a_number_of_generations():
    """reevaluate=N: survivors evaluated again in generations 2..N (the paper's devo-evo, while the
    body develops), then they keep the fitness they were last told; a checkpoint resumes it."""
    opt = AFPO(dim=3, seed=2, population=3, reevaluate=3)
    asked = []
    for generation in range(1, 7):
        if generation == 4:                                   # resume from a checkpoint
            state = json.loads(json.dumps(opt.state_dict()))
            opt = AFPO(dim=3, seed=0, population=3, reevaluate=3)
            opt.load_state_dict(state)
        g = opt.ask()
        asked.append(len(g))
        opt.tell(g, np.arange(len(g), dtype=float) + generation)
    assert asked == [3, 7, 7, 4, 4, 4]
    told = opt.fitness.copy()
    opt.tell(opt.ask(), np.zeros(4))
    survivors = np.isin(opt.ids, np.arange(opt.next_id - 4))   # kept from before: their old fitness
    assert survivors.any() and set(opt.fitness[survivors]) <= set(told)
    assert AFPO(dim=3, population=3, reevaluate=1).evaluations_per_generation == 4
    assert AFPO(dim=3, population=3, reevaluate=2).evaluations_per_generation == 7
    for bad in (-1, 2.5, "development", None):
        with pytest.raises(ValueError, match="reevaluate"):
            AFPO(dim=3, reevaluate=bad)


@pytest.mark.parametrize("groups", [None, [[0, 1], [0, 1, 2]]])
def test_state_dict_round_trip(groups):
    a = AFPO(dim=5, seed=3, population=4, rate_groups=groups)
    rng = np.random.default_rng(0)
    for _ in range(4):
        g = a.ask()
        a.tell(g, rng.random(len(g)).round(1))               # ties and random cuts of the last front
    b = AFPO(dim=5, seed=99, population=4, rate_groups=groups)
    b.load_state_dict(json.loads(json.dumps(a.state_dict())))
    for _ in range(3):
        ga, gb = a.ask(), b.ask()
        assert np.array_equal(ga, gb) and np.array_equal(a.member_ids, b.member_ids)
        f = rng.random(len(ga)).round(1)
        a.tell(ga, f)
        b.tell(gb, f)
        assert np.array_equal(a.ids, b.ids) and np.array_equal(a.rates, b.rates)


def test_afpo_in_the_runner(tmp_path):
    from agents.records import load_records
    from agents.runner import RunConfig, run_evolution

    config = RunConfig(seed=1, generations=3, optimizer="afpo", optimizer_kwargs={"population": 3},
                       env_kwargs={"episode_time": 12.0}, checkpoint_every=2)
    records = load_records(run_evolution(config, tmp_path / "afpo"))
    assert records.groupby("generation").size().tolist() == [3, 7, 7]
    for bad in ([0, 1], [[0, 1], [2, 3]], [[0, 1, 2], []], [0, -1, 2], [[0], [1, "x"]]):
        with pytest.raises(ValueError, match="rate_groups"):
            AFPO(dim=3, rate_groups=bad)
