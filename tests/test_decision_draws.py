"""The decision's draws are the paper's rule step by step: a stable ranking by descending score,
the elite, the cell straight ahead, the partial Fisher-Yates and the roulette, draw for draw
against a plain-Python reading of agent/decision.py's docstring (ties included)."""

import math

import numpy as np

from pherocom.agent.decision import DETERMINISTIC, ELITIST, INERTIAL, RANDOM, STOCHASTIC, choose, choose_into, new_scratch
from pherocom.agent.rng import make_state, randint, uniform


def _roulette(w, rng):
    total = sum(w)
    if total <= 0.0:
        return 0
    u, acc = uniform(rng) * total, 0.0
    for i, v in enumerate(w):
        acc += v
        if acc >= u:
            return i
    return len(w) - 1


def _reference(s, strategy, ahead, rng, mu=0.3, nu=0.3, force=2.0):
    n = len(s)
    if strategy == RANDOM:
        return randint(rng, n)
    order = sorted(range(n), key=lambda i: -s[i])  # Python's sort is stable
    if strategy == DETERMINISTIC:
        return order[0]
    if strategy == STOCHASTIC:
        return order[_roulette([s[o] for o in order], rng)]
    n_elite, n_stoch = int(math.ceil(mu * n - 1e-9)), int(math.floor(nu * n + 1e-9))
    kept = order[:n_elite]
    w = [s[o] * (force if strategy == INERTIAL and o == ahead else 1.0) for o in kept]
    rest = [o for o in order[n_elite:] if not (strategy == INERTIAL and o == ahead and n_stoch >= 1)]
    if len(rest) < n - n_elite:  # ahead was among the rest: it takes the first stochastic slot
        kept, w, n_stoch = kept + [ahead], w + [s[ahead]], n_stoch - 1
    for k in range(min(n_stoch, len(rest))):
        r = k + randint(rng, len(rest) - k)
        rest[k], rest[r] = rest[r], rest[k]
        kept, w = kept + [rest[k]], w + [s[rest[k]]]
    return kept[_roulette(w, rng)]


def test_every_strategy_draws_as_the_reference_with_ties():
    gen = np.random.default_rng(5)
    for trial in range(4000):
        n = int(gen.integers(1, 9))
        levels = int(gen.integers(1, 4)) if trial % 2 else 1 << 20  # few levels: many ties
        s = np.round(gen.random(n) * levels) / levels
        strategy = int(gen.integers(1, 6))
        ahead = int(gen.integers(-1, n))
        a, b = make_state(trial), make_state(trial)
        got = choose(s, n, strategy, ahead, a, 0.3, 0.3, 2.0)
        assert got == _reference(list(s), strategy, ahead, b), (s, strategy, ahead)
        assert a[0] == b[0]  # the same number of draws


def test_the_kernels_8_cell_scratch_draws_as_the_reference_whatever_it_held():
    """The lockstep kernel decides on (., 8) scratch, whose cells past the n candidates hold the last
    decision's values (here NaN, 0 and big scores): the fixed-length ranking must rank them after
    the candidates and keep them out of the draws."""
    gen = np.random.default_rng(7)
    iscr, fscr = new_scratch()
    for trial in range(3000):
        n = int(gen.integers(1, 9))
        levels = int(gen.integers(1, 4)) if trial % 2 else 1 << 20
        s = np.round(gen.random(n) * levels) / levels
        strategy = int(gen.integers(2, 6))
        ahead = int(gen.integers(-1, n))
        fscr[:, :] = (np.nan, 0.0, 5.0)[trial % 3]
        iscr[:, :] = -7
        fscr[0, :n] = s
        a, b = make_state(trial), make_state(trial)
        got = choose_into(n, strategy, ahead, a, 0.3, 0.3, 2.0, iscr, fscr)
        assert got == _reference(list(s), strategy, ahead, b), (s, strategy, ahead)
        assert a[0] == b[0]


def test_elitist_and_inertial_with_zero_weights_take_the_first_kept():
    s = np.zeros(5)
    for strategy in (ELITIST, INERTIAL, STOCHASTIC):
        assert choose(s, 5, strategy, 2, make_state(1), 0.3, 0.3, 2.0) == _reference(list(s), strategy, 2, make_state(1))
