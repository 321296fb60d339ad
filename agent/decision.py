"""Detection and decision (states 1 and 2): the five movement strategies.

Candidates are the free, unclaimed cells at Chebyshev distance 1, scanned in
row-major order; they are ranked by descending score ``s = 1 - psi`` with a
stable sort, so among equal cells the first in scan order wins.
"""

from __future__ import annotations

import math

import numpy as np
from pherocom.agent.jit import njit

from .pheromone import read_scaled
from .rng import randint, uniform

RANDOM, DETERMINISTIC, STOCHASTIC, ELITIST, INERTIAL = 1, 2, 3, 4, 5


@njit(cache=True, nogil=True, inline="always")
def _roulette(fscr, n, rng):
    """First index whose cumulative normalised weight (``fscr[1, :n]``) reaches u ~ U[0, 1)."""
    total = 0.0
    for i in range(n):
        total += fscr[1, i]
    if total <= 0.0:
        return 0
    u = uniform(rng) * total
    # the partial sums rise (weights >= 0), so the first one to reach u is after all that do not:
    # counting those needs no branch that a random u mispredicts
    acc = 0.0
    below = 0
    for i in range(n):
        acc += fscr[1, i]
        below += acc < u
    return min(below, n - 1)


SCRATCH_ROWS = 5  # int rows of a decision's scratch (decide_into): order, kept, rest, cy, cx
_ORDER, _KEPT, _REST, _CY, _CX = range(SCRATCH_ROWS)


def new_scratch() -> tuple[np.ndarray, np.ndarray]:
    """Scratch of ``decide_into``: int64 (SCRATCH_ROWS, 8) and float64 (2, 8) (scores, weights)."""
    return np.empty((SCRATCH_ROWS, 8), np.int64), np.empty((2, 8), np.float64)


@njit(cache=True, nogil=True, inline="always")
def _rank(m, iscr, fscr):
    """iscr[_ORDER, place of i] = i for the first m scores of fscr[0] (see choose_into)."""
    for i in range(m):
        si = fscr[0, i]
        place = 0
        for j in range(m):
            sj = fscr[0, j]
            place += (sj > si) | ((sj == si) & (j < i))
        iscr[_ORDER, place] = i


# The scratch is indexed by (row, cell), never sliced into row views: a view taken inside a
# compiled function costs two atomic reference-count updates, which cost more than the decision.
@njit(cache=True, nogil=True, inline="always")
def choose_into(n, strategy, ahead, rng, mu, nu, inertial_force, iscr, fscr):
    """``choose`` on scratch: the scores in ``fscr[0, :n]``, ``fscr[1]`` and the int64 rows order,
    kept, rest of ``iscr`` (each >= n long) overwritten, so a kernel that decides millions of
    times allocates nothing."""
    if strategy == RANDOM:
        return randint(rng, n)
    if strategy == DETERMINISTIC:  # the first of the best, kept in registers (selects, not branches on scores)
        best, top = 0, fscr[0, 0]
        for i in range(1, n):
            s = fscr[0, i]
            better = s > top
            best = i if better else best
            top = s if better else top
        return best
    # stable ranking by descending score: i's place is the count of cells that score more, or as
    # much and come first (n * n comparisons and no branch: random scores mispredicted a sort's)
    if fscr.shape[1] == 8:  # the kernels' scratch: a fixed 8 x 8 count, unrolled, its padding scored -inf
        for i in range(n, 8):  # (a finite score ranks every pad after it; pad i gets place i, past the n real ones)
            fscr[0, i] = -np.inf
        _rank(8, iscr, fscr)
    else:
        _rank(n, iscr, fscr)
    if strategy == STOCHASTIC:
        for i in range(n):
            fscr[1, i] = fscr[0, iscr[_ORDER, i]]
        return iscr[_ORDER, _roulette(fscr, n, rng)]
    # elitist and inertial
    n_elite = int(math.ceil(mu * n - 1e-9))
    n_stoch = int(math.floor(nu * n + 1e-9))
    nk = 0
    for i in range(n_elite):
        o = iscr[_ORDER, i]
        iscr[_KEPT, nk] = o
        fscr[1, nk] = fscr[0, o]
        if strategy == INERTIAL and o == ahead:
            fscr[1, nk] *= inertial_force
        nk += 1
    nr = 0
    ahead_in_rest = False
    for i in range(n_elite, n):
        o = iscr[_ORDER, i]
        if strategy == INERTIAL and o == ahead and n_stoch >= 1:
            ahead_in_rest = True
        else:
            iscr[_REST, nr] = o
            nr += 1
    if ahead_in_rest:  # the cell straight ahead takes the first stochastic slot
        iscr[_KEPT, nk] = ahead
        fscr[1, nk] = fscr[0, ahead]
        nk += 1
        n_stoch -= 1
    # uniform draws without replacement (partial Fisher-Yates)
    for s in range(min(n_stoch, nr)):
        r = s + randint(rng, nr - s)
        tmp = iscr[_REST, s]
        iscr[_REST, s] = iscr[_REST, r]
        iscr[_REST, r] = tmp
        o = iscr[_REST, s]
        iscr[_KEPT, nk] = o
        fscr[1, nk] = fscr[0, o]
        nk += 1
    return iscr[_KEPT, _roulette(fscr, nk, rng)]


@njit(cache=True, nogil=True)
def choose(scores, n, strategy, ahead, rng, mu, nu, inertial_force):
    """Index (into the scan-ordered candidates) of the chosen cell.

    ``scores`` holds s = 1 - psi for n >= 1 candidates; ``ahead`` is the index
    of the cell straight ahead or -1.
    """
    fscr = np.empty((2, n), np.float64)
    fscr[0, :] = scores[:n]
    return choose_into(n, strategy, ahead, rng, mu, nu, inertial_force, np.empty((3, n), np.int64), fscr)


@njit(cache=True, nogil=True, inline="always")
def decide_into(S, scale, psi_min, free, claimed, y, x, hy, hx, strategy, rng, mu, nu, inertial_force, iscr, fscr):
    """``decide`` on scratch (``new_scratch``): the lockstep kernel's call, allocation-free."""
    h, w = free.shape
    n = 0
    ahead = -1
    up = scale[0]  # read once: the scratch's stores could alias it as far as the compiler knows
    for dy in range(-1, 2):
        yy = y + dy
        if yy < 0 or yy >= h:
            continue
        for dx in range(-1, 2):
            xx = x + dx
            if (dy == 0 and dx == 0) or xx < 0 or xx >= w:
                continue
            if not free[yy, xx] or claimed[yy, xx]:
                continue
            if dy == hy and dx == hx:
                ahead = n
            fscr[0, n] = 1.0 - read_scaled(S, up, yy, xx, psi_min)
            iscr[_CY, n] = yy
            iscr[_CX, n] = xx
            n += 1
    if n == 0:
        return y, x
    k = choose_into(n, strategy, ahead, rng, mu, nu, inertial_force, iscr, fscr)
    return iscr[_CY, k], iscr[_CX, k]


@njit(cache=True, nogil=True)
def decide(S, scale, psi_min, free, claimed, y, x, hy, hx, strategy, rng, mu, nu, inertial_force):
    """Detect the neighbourhood, pick the next cell; returns (ny, nx), (y, x) if stuck."""
    return decide_into(S, scale, psi_min, free, claimed, y, x, hy, hx, strategy, rng, mu, nu, inertial_force,
                       np.empty((SCRATCH_ROWS, 8), np.int64), np.empty((2, 8), np.float64))
