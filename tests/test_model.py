"""The model core: strategies, deposit, lazy evaporation, aggregation."""

import math

import numpy as np
import pytest

from pherocom.agent.decision import choose, decide
from pherocom.agent.params import ModelError, ModelParams, Strategy, parse_strategy_code
from pherocom.agent.pheromone import (
    concentrations, deposit, evaporate, merge_window, new_grid, read, snapshot,
)
from pherocom.agent.rng import make_state, randint, uniform
from pherocom.agent.robot import RobotModel
from pherocom.agent.vibit import Message

P = ModelParams()


def _draws(scores, strategy, ahead=-1, n_draws=20000, seed=3):
    rng = make_state(seed)
    s = np.asarray(scores, dtype=np.float64)
    counts = np.zeros(len(s), int)
    for _ in range(n_draws):
        counts[choose(s, len(s), int(strategy), ahead, rng, P.mu, P.nu, P.inertial_force)] += 1
    return counts


def _within(counts, probs, k=4.5):
    n = counts.sum()
    p = np.asarray(probs, dtype=float)
    sd = np.sqrt(n * p * (1 - p)) + 1e-9
    assert np.all(np.abs(counts - n * p) <= k * sd + 1), (counts, n * p)


def test_strategy_code_cycles_over_robots():
    assert parse_strategy_code("552", 6) == (5, 5, 2, 5, 5, 2)
    assert parse_strategy_code("2", 3) == (Strategy.DETERMINISTIC,) * 3


@pytest.mark.parametrize("code", ["", "0", "6", "55a", "12.3"])
def test_strategy_code_rejects_unknown_digits(code):
    with pytest.raises(ModelError):
        parse_strategy_code(code, 3)


def test_deterministic_takes_lowest_psi_first_in_scan_order_on_ties():
    assert choose(np.array([0.2, 0.9, 0.5, 0.9]), 4, 2, -1, make_state(1), 0.3, 0.3, 2.0) == 1


def test_random_is_uniform():
    _within(_draws([0.1, 0.9, 0.5, 0.3, 0.7], Strategy.RANDOM), [0.2] * 5)


def test_stochastic_is_proportional_to_score():
    s = np.array([0.1, 0.9, 0.5, 0.3])
    _within(_draws(s, Strategy.STOCHASTIC), s / s.sum())


def test_elitist_keeps_best_and_random_extras():
    # n = 8: ceil(2.4) = 3 elites, floor(2.4) = 2 drawn from the 5 others.
    s = np.array([0.9, 0.8, 0.7, 0.1, 0.1, 0.1, 0.1, 0.1])
    counts = _draws(s, Strategy.ELITIST, n_draws=30000)
    # every kept set holds the 3 elites (sum 2.4) plus two 0.1 cells: p(elite i) = s_i / 2.6
    _within(counts, np.r_[s[:3] / 2.6, np.full(5, 2 * 0.1 / 2.6 / 5)])


def test_inertial_boosts_elite_cell_straight_ahead():
    s = np.array([0.9, 0.8, 0.7, 0.1, 0.1, 0.1, 0.1, 0.1])
    counts = _draws(s, Strategy.INERTIAL, ahead=2, n_draws=30000)
    tot = 0.9 + 0.8 + 1.4 + 0.2
    _within(counts, np.r_[0.9 / tot, 0.8 / tot, 1.4 / tot, np.full(5, 0.2 / tot / 5)])


def test_inertial_ahead_cell_among_rest_takes_a_stochastic_slot():
    s = np.array([0.9, 0.8, 0.7, 0.1, 0.1, 0.1, 0.1, 0.1])
    counts = _draws(s, Strategy.INERTIAL, ahead=7, n_draws=30000)
    # kept = 3 elites + cell 7 + one of cells 3..6
    tot = 2.4 + 0.1 + 0.1
    _within(counts, np.r_[s[:3] / tot, np.full(4, 0.1 / tot / 4), 0.1 / tot])


def _grid_with(free_rows):
    free = np.array([[c == "." for c in r] for r in free_rows])
    return free


def test_decide_skips_walls_and_claimed_cells_and_stays_when_boxed_in():
    free = _grid_with(["#####", "#...#", "#...#", "#...#", "#####"])
    S, sc = new_grid(5, 5, P.psi_min)
    claimed = np.zeros_like(free)
    rng = make_state(1)
    # deterministic, all equal: first free candidate in row-major order is (1, 1)
    assert decide(S, sc, P.psi_min, free, claimed, 2, 2, -1, -1, 2, rng, 0.3, 0.3, 2.0) == (1, 1)
    claimed[1, 1] = True
    assert decide(S, sc, P.psi_min, free, claimed, 2, 2, -1, -1, 2, rng, 0.3, 0.3, 2.0) == (1, 2)
    claimed[1:4, 1:4] = True
    assert decide(S, sc, P.psi_min, free, claimed, 2, 2, -1, -1, 2, rng, 0.3, 0.3, 2.0) == (2, 2)


def test_deposit_matches_formula_and_spares_walls():
    free = _grid_with(["###", "#..", "#.."])
    rooms = free.astype(np.int32)
    S, sc = new_grid(3, 3, P.psi_min)
    deposit(S, sc, free, rooms, 1, 1, 1, P.gains(), P.psi_min, P.psi_max)
    psi = concentrations(S, sc, P.psi_min)
    g1 = 0.5 * (0.1 * math.e) ** (2.0 / math.pi)
    assert psi[1, 1] == pytest.approx(P.psi_min + 0.5 * (1 - P.psi_min))
    assert psi[2, 2] == pytest.approx(P.psi_min + g1 * (1 - P.psi_min))
    assert psi[0, 0] == P.psi_min and psi[1, 0] == P.psi_min


def test_lazy_evaporation_equals_eager_evaporation():
    rng = np.random.default_rng(0)
    beta = 0.01
    free = np.ones((6, 6), bool)
    rooms = np.ones((6, 6), np.int32)
    S, sc = new_grid(6, 6, P.psi_min)
    eager = np.full((6, 6), P.psi_min)
    gains = P.gains()
    for t in range(3000):  # deposits interleaved with 3000 evaporations
        y, x = rng.integers(1, 5, 2)
        if t % 7 == 0:
            deposit(S, sc, free, rooms, y, x, 1, gains, P.psi_min, P.psi_max)
            for yy in range(y - 1, y + 2):
                for xx in range(x - 1, x + 2):
                    rho = max(abs(yy - y), abs(xx - x))
                    eager[yy, xx] = min(eager[yy, xx] + (1 - eager[yy, xx]) * gains[rho], 1.0)
        evaporate(sc, beta, S, P.psi_min)
        eager = np.maximum(eager * (1 - beta), P.psi_min)
    np.testing.assert_allclose(concentrations(S, sc, P.psi_min), eager, rtol=1e-9)


def test_renormalisation_keeps_values():
    S, sc = new_grid(2, 2, P.psi_min)
    S[0, 0] = 0.5
    eager = 0.5
    for _ in range(80000):  # 0.995^80000 far below the renormalisation threshold
        evaporate(sc, 0.005, S, P.psi_min)
        eager = max(eager * 0.995, P.psi_min)
    assert sc[0] > 1e-150 and read(S, sc, 0, 0, P.psi_min) == pytest.approx(eager)


def test_merge_keeps_the_higher_concentration():
    S, sc = new_grid(4, 4, P.psi_min)
    S[1, 1] = 0.9
    for _ in range(10):
        evaporate(sc, 0.1, S, P.psi_min)
    before = concentrations(S, sc, P.psi_min)
    msg = np.full((2, 2), 0.2)
    merge_window(S, sc, msg, 1.0, 1, 1, 0, 0, 2, 2, P.psi_min)
    after = concentrations(S, sc, P.psi_min)
    np.testing.assert_allclose(after[1:3, 1:3], np.maximum(before[1:3, 1:3], 0.2))
    assert after[0, 0] == P.psi_min
    out = np.empty((2, 2))
    snapshot(S, sc, 1, 1, 2, 2, P.psi_min, out)
    np.testing.assert_allclose(out, after[1:3, 1:3])


def test_rng_streams_are_reproducible_and_uniform():
    a, b = make_state(5), make_state(5)
    xs = [uniform(a) for _ in range(1000)]
    assert xs == [uniform(b) for _ in range(1000)]
    assert 0.45 < np.mean(xs) < 0.55
    ks = [randint(a, 3) for _ in range(3000)]
    assert set(ks) == {0, 1, 2}


@pytest.mark.parametrize("kw", [{"beta": float("nan")}, {"beta": -0.1}, {"alpha": 2}, {"r_v": 0}])
def test_params_reject_bad_rates(kw):
    with pytest.raises(ModelError):
        ModelParams(**kw)


def test_the_model_is_the_only_judge_of_what_it_aggregates():
    """RobotModel.aggregate keeps each message's verdict (what a robot process counts), skips its own,
    and forget() lets a restarted sender's counter begin again."""
    free = np.ones((12, 12), np.bool_)
    me = RobotModel(0, free, free.astype(np.int32), P, Strategy.INERTIAL, radius=2, cell=(5, 5), seed=1)

    def msg(sender, counter, cell):
        return Message(sender, counter, cell, cell[0] - 1, cell[1] - 1, np.full((3, 3), 0.5))

    batch = [msg(0, 9, (5, 5)), msg(1, 7, (6, 5)), msg(2, 3, (9, 9))]
    assert me.aggregate(batch) == {"accept": 1, "range": 1, "stale": 0}
    assert [(m.sender, v) for m, v in me.verdicts] == [(1, "accept"), (2, "range")]  # its own: skipped
    assert me.aggregate([msg(1, 1, (6, 5))])["stale"] == 1 and me.verdicts[0][1] == "stale"
    me.forget(1)  # robot 1 restarted: its counter began again
    assert me.aggregate([msg(1, 1, (6, 5))])["accept"] == 1 and me.aggregations == 2
    assert me.aggregate([]) == {"accept": 0, "range": 0, "stale": 0} and me.verdicts == []
