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
    for survivor, clone in zip(second[:4], second[4:8]):
        assert (survivor != clone).sum() >= 1              # a clone always changes something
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


def test_without_reevaluation_only_new_members_are_asked():
    opt = AFPO(dim=3, seed=2, population=3, reevaluate=False)
    opt.tell(opt.ask(), [1.0, 2.0, 3.0])
    assert len(opt.ask()) == 3 + 1


def test_state_dict_round_trip():
    a = AFPO(dim=5, seed=3, population=4)
    for _ in range(4):
        g = a.ask()
        a.tell(g, g.sum(axis=1))
    b = AFPO(dim=5, seed=99, population=4)
    b.load_state_dict(json.loads(json.dumps(a.state_dict())))
    assert np.array_equal(a.ask(), b.ask()) and np.array_equal(a.member_ids, b.member_ids)


def test_afpo_in_the_runner(tmp_path):
    from agents.records import load_records
    from agents.runner import RunConfig, run_evolution

    config = RunConfig(seed=1, generations=3, optimizer="afpo", optimizer_kwargs={"population": 3},
                       env_kwargs={"episode_time": 12.0}, checkpoint_every=2)
    records = load_records(run_evolution(config, tmp_path / "afpo"))
    assert records.groupby("generation").size().tolist() == [3, 7, 7]
    with pytest.raises(ValueError):
        AFPO(dim=3, rate_groups=[0, 1])
