"""Detection and decision (states 1 and 2): the five movement strategies.

Candidates are the free, unclaimed cells at Chebyshev distance 1, scanned in
row-major order; they are ranked by descending score ``s = 1 - psi`` with a
stable sort, so among equal cells the first in scan order wins.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .pheromone import read
from .rng import randint, uniform

RANDOM, DETERMINISTIC, STOCHASTIC, ELITIST, INERTIAL = 1, 2, 3, 4, 5


@njit(cache=True, nogil=True, inline="always")
def _roulette(w, n, rng):
    """First index whose cumulative normalised weight reaches u ~ U[0, 1)."""
    total = 0.0
    for i in range(n):
        total += w[i]
    if total <= 0.0:
        return 0
    u = uniform(rng) * total
    acc = 0.0
    for i in range(n):
        acc += w[i]
        if acc >= u:
            return i
    return n - 1


SCRATCH_ROWS = 5  # int rows of a decision's scratch (decide_into): order, kept, rest, cy, cx


def new_scratch() -> tuple[np.ndarray, np.ndarray]:
    """Scratch of ``decide_into``: int64 (SCRATCH_ROWS, 8) and float64 (2, 8) (scores, weights)."""
    return np.empty((SCRATCH_ROWS, 8), np.int64), np.empty((2, 8), np.float64)


@njit(cache=True, nogil=True)
def choose_into(scores, n, strategy, ahead, rng, mu, nu, inertial_force, iscr, w):
    """``choose`` on scratch rows (``iscr``: int64 rows order, kept, rest of >= n; ``w``: float64
    of >= n), so a kernel that decides millions of times allocates nothing."""
    if strategy == RANDOM:
        return randint(rng, n)
    # stable ranking by descending score (insertion sort, n <= 8)
    order = iscr[0]
    for i in range(n):
        j = i
        while j > 0 and scores[order[j - 1]] < scores[i]:
            order[j] = order[j - 1]
            j -= 1
        order[j] = i
    if strategy == DETERMINISTIC:
        return order[0]
    if strategy == STOCHASTIC:
        for i in range(n):
            w[i] = scores[order[i]]
        return order[_roulette(w, n, rng)]
    # elitist and inertial
    n_elite = int(math.ceil(mu * n - 1e-9))
    n_stoch = int(math.floor(nu * n + 1e-9))
    kept = iscr[1]
    nk = 0
    for i in range(n_elite):
        kept[nk] = order[i]
        w[nk] = scores[order[i]]
        if strategy == INERTIAL and order[i] == ahead:
            w[nk] *= inertial_force
        nk += 1
    rest = iscr[2]
    nr = 0
    ahead_in_rest = False
    for i in range(n_elite, n):
        if strategy == INERTIAL and order[i] == ahead and n_stoch >= 1:
            ahead_in_rest = True
        else:
            rest[nr] = order[i]
            nr += 1
    if ahead_in_rest:  # the cell straight ahead takes the first stochastic slot
        kept[nk] = ahead
        w[nk] = scores[ahead]
        nk += 1
        n_stoch -= 1
    # uniform draws without replacement (partial Fisher-Yates)
    for s in range(min(n_stoch, nr)):
        r = s + randint(rng, nr - s)
        tmp = rest[s]
        rest[s] = rest[r]
        rest[r] = tmp
        kept[nk] = rest[s]
        w[nk] = scores[rest[s]]
        nk += 1
    return kept[_roulette(w, nk, rng)]


@njit(cache=True, nogil=True)
def choose(scores, n, strategy, ahead, rng, mu, nu, inertial_force):
    """Index (into the scan-ordered candidates) of the chosen cell.

    ``scores`` holds s = 1 - psi for n >= 1 candidates; ``ahead`` is the index
    of the cell straight ahead or -1.
    """
    return choose_into(scores, n, strategy, ahead, rng, mu, nu, inertial_force,
                       np.empty((3, n), np.int64), np.empty(n, np.float64))


@njit(cache=True, nogil=True)
def decide_into(S, scale, psi_min, free, claimed, y, x, hy, hx, strategy, rng, mu, nu, inertial_force, iscr, fscr):
    """``decide`` on scratch (``new_scratch``): the lockstep kernel's call, allocation-free."""
    h, w = free.shape
    scores = fscr[0]
    cy = iscr[3]
    cx = iscr[4]
    n = 0
    ahead = -1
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
            scores[n] = 1.0 - read(S, scale, yy, xx, psi_min)
            cy[n] = yy
            cx[n] = xx
            n += 1
    if n == 0:
        return y, x
    k = choose_into(scores, n, strategy, ahead, rng, mu, nu, inertial_force, iscr, fscr[1])
    return cy[k], cx[k]


@njit(cache=True, nogil=True)
def decide(S, scale, psi_min, free, claimed, y, x, hy, hx, strategy, rng, mu, nu, inertial_force):
    """Detect the neighbourhood, pick the next cell; returns (ny, nx), (y, x) if stuck."""
    return decide_into(S, scale, psi_min, free, claimed, y, x, hy, hx, strategy, rng, mu, nu, inertial_force,
                       np.empty((SCRATCH_ROWS, 8), np.int64), np.empty((2, 8), np.float64))
