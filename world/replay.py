"""Seed-exact replay of the authors' published E1 runs (``pherocom mass --replay authors``).

A second path beside the lockstep engine, not a change to it. It follows the
authors' simulator to the letter: the Microsoft C runtime's ``rand`` seeded
with the run number, one robot order shuffled in place before every step (and
once more before the first), their candidate scan, blocked-cell removal by
swap-with-last, their non-stable exchange sort, each strategy's draws, the
roulette on normalised scores, the deposit with their literal constants and
eager evaporation as ``psi - psi * beta`` on every cell. Each of those changes
the rounding or the draw sequence, so any one of them done the lockstep
engine's way breaks the agreement; what it buys is that seed j reproduces the
authors' run j number for number (``world.published_seeds`` holds theirs).

It promises that only where the authors ran: E1 with 3 robots from their start
cells; other maps, other robot counts and IACA-DI are refused (``check``).
Steps and beta are theirs to vary too, so they are allowed; fewer steps give a
prefix of the authors' run.

>>> from pherocom.world.mass import MassConfig, run_one
>>> cfg = MassConfig.of(env="E1", robots=3, strategies="222", radius=6, steps=10_000, replay="authors")
>>> run_one(cfg, 1).task_points   # the authors' run 1 of E1/3/222 at r_t = 6
100
"""

from __future__ import annotations

import math

import numpy as np
from pherocom.agent.jit import njit

from pherocom.agent.crt_rand import RAND_MAX, crt_rand, crt_shuffle, crt_state
from pherocom.agent.params import PSI_MIN, ModelError
from pherocom.agent.pheromone import merge_window, window

from .maps import load_env
from .published_seeds import comparison

MODES = ("authors",)
ROBOTS = 3
ENV = "E1"

# PSI_MIN is their 0.00001 (the same double as 1e-5). Their deposit is
# d = 0.5 * pow(0.1 * 2.718281828459045, 2 * (rho / 3.1415926535)), with PI truncated as they wrote it;
# math.pow is the C library's pow, as theirs was.
GAIN_0 = 0.5 * math.pow(0.1 * 2.718281828459045, 2 * (0.0 / 3.1415926535))
GAIN_1 = 0.5 * math.pow(0.1 * 2.718281828459045, 2 * (1.0 / 3.1415926535))
MU = 0.3  # elitist and stochastic fractions (their e = ceil(0.3 c), s = floor(0.3 c))
INERTIAL_FORCE = 2.0
RANDOM_SCORE = 0.01


def check(cfg) -> None:
    """ModelError (one line) unless ``cfg`` is a setup the authors ran: E1, 3 robots, their start cells, no IACA-DI."""
    sc = cfg.scenario
    if cfg.replay not in MODES:
        raise ModelError(f"replay mode {cfg.replay!r} is unknown; the only one is 'authors'")
    if sc.map_path or sc.env != ENV:
        where = f"--map {sc.map_path}" if sc.map_path else sc.env
        raise ModelError(f"--replay authors runs the paper's E1 only (the authors published start cells and "
                         f"rooms for no other map), not {where}")
    if (sc.robots or ROBOTS) != ROBOTS:
        raise ModelError(f"--replay authors runs 3 robots only (the authors' E1 runs), not {sc.robots}")
    if sc.radius.iaca:
        raise ModelError("--replay authors has no IACA-DI: the paper's IACA-DI column is the authors' "
                         "unlimited-range gossip, so replay radius inf instead")
    theirs = load_env(ENV).start_cells(ROBOTS)
    if sc.starts is not None and tuple(map(tuple, sc.starts)) != theirs:
        raise ModelError(f"--replay authors starts from the authors' cells (x, y) {theirs}, not {sc.starts}")


@njit(cache=True, nogil=True, inline="always")
def _swap(v, cy, cx, i, j):
    v[i], v[j] = v[j], v[i]
    cy[i], cy[j] = cy[j], cy[i]
    cx[i], cx[j] = cx[j], cx[i]


@njit(cache=True, nogil=True, error_model="numpy")
def _decide(psi, free, blocked, y, x, hy, hx, strategy, state):
    """Their states 1-2: the chosen neighbour (ny, nx). Draws exactly as they do.

    ``error_model="numpy"``: a zero score sum divides as C does (NaN, so the
    roulette falls through to the last candidate) instead of raising.
    """
    h, w = free.shape
    v = np.empty(8, np.float64)
    cy = np.empty(8, np.int64)
    cx = np.empty(8, np.int64)
    c = 0
    for yy in range(max(0, y - 1), min(h, y + 2)):  # scan order: rows top down, then left to right
        for xx in range(max(0, x - 1), min(w, x + 2)):
            if free[yy, xx] and (yy != y or xx != x):
                v[c] = 1.0 - psi[yy, xx]
                cy[c] = yy
                cx[c] = xx
                c += 1
    i = 0
    while i < c:  # blocked cells: overwrite with the last candidate and test the same index again
        if blocked[cy[i], cx[i]]:
            v[i] = v[c - 1]
            cy[i] = cy[c - 1]
            cx[i] = cx[c - 1]
            c -= 1
        else:
            i += 1
    for i in range(c):  # their exchange sort, descending and not stable
        for j in range(i + 1, c):
            if v[i] < v[j]:
                _swap(v, cy, cx, i, j)
    e = int(math.ceil(MU * c))
    s = int(math.floor(MU * c))
    if strategy == 1:
        for i in range(c):
            v[i] = RANDOM_SCORE
    elif strategy == 2:
        c = min(c, 1)
    elif strategy == 4:
        for i in range(e, e + s):
            d = crt_rand(state) % (c - i) + i
            if d > i:
                _swap(v, cy, cx, i, d)
        c = e + s
    elif strategy == 5:
        flag = 0
        for i in range(e):
            if cy[i] - y == hy and cx[i] - x == hx:
                v[i] = v[i] * INERTIAL_FORCE
                flag = 1
        if flag == 0 and s > 0:
            for i in range(e, c):
                if cy[i] - y == hy and cx[i] - x == hx:
                    _swap(v, cy, cx, i, e)
                    flag = 2
                    break
        for i in range(e + 1 if flag == 2 else e, e + s):
            d = crt_rand(state) % (c - i) + i
            if d > i:
                _swap(v, cy, cx, i, d)
        c = e + s
    # roulette: normalise first, then walk the running sum (their rounding, not u * total)
    total = 0.0
    for i in range(c):
        total += v[i]
    for i in range(c):
        v[i] = v[i] / total
    u = crt_rand(state) / float(RAND_MAX)
    k = c - 1
    acc = 0.0
    for i in range(c):
        acc += v[i]
        if acc >= u:
            k = i
            break
    return cy[k], cx[k]


@njit(cache=True, nogil=True)
def _deposit(psi, free, y, x):
    """Their state 3 on the non-wall cells of the 3x3 square (own cell included)."""
    h, w = free.shape
    for yy in range(max(0, y - 1), min(h, y + 2)):
        for xx in range(max(0, x - 1), min(w, x + 2)):
            if free[yy, xx]:
                d = GAIN_0 if (yy == y and xx == x) else GAIN_1
                p = psi[yy, xx]
                p = p + (1.0 - p) * d
                psi[yy, xx] = p if p <= 1.0 else 1.0


@njit(cache=True, nogil=True)
def _evaporate(psi, beta):
    """Their state 4 on every cell, walls included: psi - psi * beta (not psi * (1 - beta)), floored."""
    flat = psi.reshape(-1)
    for k in range(flat.shape[0]):
        p = flat[k] - flat[k] * beta
        flat[k] = p if p >= PSI_MIN else PSI_MIN


@njit(cache=True, nogil=True)
def _receive(psi, r, y, x, radius, counter, last, msg_pos, aggs, cells, unit):
    """Robot ``r`` at (y, x) takes every newer message within ``radius``. Max-merge commutes, so the
    order of the senders does not matter; a sender's grid only changes in its own turn, so its last
    message is its grid's window now. The grids are true concentrations: merge_window's scales are
    ``unit`` ([1, 1]), and as no value is below PSI_MIN its floor changes nothing (max(a, b) as theirs)."""
    n, h, w = psi.shape
    for s in range(n):
        if s == r or counter[s] == 0 or counter[s] <= last[r, s]:
            continue
        my = msg_pos[s, 0]
        mx = msg_pos[s, 1]
        if max(abs(my - y), abs(mx - x)) > radius:
            continue
        last[r, s] = counter[s]
        y0, x0, hh, ww = window(my, mx, radius, h, w)
        merge_window(psi[r], unit, psi[s], 1.0, y0, x0, y0, x0, hh, ww, PSI_MIN)
        aggs[r] += 1
        cells[r] += hh * ww


@njit(cache=True, nogil=True)
def run_replay(free, rooms, n_rooms, starts_yx, strategies, radius, steps, beta, state, trails):
    """One of the authors' runs. ``radius`` is 0..20 or one covering the map (unlimited range);
    ``state`` is the generator seeded with the run number. Returns what ``run_lockstep`` returns
    (the grids are true concentrations, so their scales are 1)."""
    h, w = free.shape
    n = starts_yx.shape[0]
    psi = np.full((n, h, w), PSI_MIN)
    pos = starts_yx.copy()
    heading = np.full((n, 2), -1, np.int64)  # their heading code 1: up-left
    msg_pos = np.zeros((n, 2), np.int64)
    counter = np.zeros(n, np.int64)  # broadcasts so far (their timestamp); 0 = never broadcast
    last = np.zeros((n, n), np.int64)
    aggs = np.zeros(n, np.int64)
    cells = np.zeros(n, np.int64)
    diss = np.zeros(n, np.int64)
    blocked = np.zeros((h, w), np.bool_)
    marked = np.zeros(n_rooms + 1, np.bool_)
    n_marked = 0
    cellsteps = np.zeros((h, w), np.int64)
    tp_steps = np.empty(steps, np.int64)
    tp = 0
    record = trails.shape[0] > 0
    unit = np.ones(2)  # the scales of true concentrations (merge_window)
    order = np.arange(n)
    crt_shuffle(order, state)  # once before the run; the permutation carries over step to step
    for t in range(steps):
        crt_shuffle(order, state)
        for idx in range(n):
            r = order[idx]
            y = pos[r, 0]
            x = pos[r, 1]
            # 1. receive
            if radius > 0:
                _receive(psi, r, y, x, radius, counter, last, msg_pos, aggs, cells, unit)
            # 2-3. detect and decide
            ny, nx = _decide(psi[r], free, blocked, y, x, heading[r, 0], heading[r, 1], strategies[r], state)
            # 4-5. deposit, evaporate
            _deposit(psi[r], free, y, x)
            _evaporate(psi[r], beta)
            # 6. broadcast; with r_t = 0 nobody accepts, so (as in the lockstep engine) nothing is counted
            if radius > 0:
                counter[r] += 1
                msg_pos[r, 0] = y
                msg_pos[r, 1] = x
                diss[r] += 1
            # 7. move
            blocked[ny, nx] = True
            heading[r, 0] = ny - y
            heading[r, 1] = nx - x
            pos[r, 0] = ny
            pos[r, 1] = nx
        for r in range(n):
            blocked[pos[r, 0], pos[r, 1]] = False
            cellsteps[pos[r, 0], pos[r, 1]] += 1
            if record:
                trails[t, r, 0] = pos[r, 0]
                trails[t, r, 1] = pos[r, 1]
        if t == steps - 1:  # the published data: the very last step's rooms are never marked
            break
        for r in range(n):
            room = rooms[pos[r, 0], pos[r, 1]]
            if room > 0 and not marked[room]:
                marked[room] = True
                n_marked += 1
        if n_marked == n_rooms:
            tp_steps[tp] = t + 1
            tp += 1
            marked[:] = False
            n_marked = 0
    return tp, tp_steps[:tp].copy(), cellsteps, psi, np.ones((n, 2)), aggs, cells, diss


def run(cfg, seed: int, strategies: np.ndarray, starts_yx: np.ndarray, radius: int, trails: np.ndarray):
    """The authors' run ``seed`` of ``cfg`` (checked by ``check``); the tuple ``run_lockstep`` returns."""
    m = cfg.gridmap
    return run_replay(m.free, m.rooms, m.n_rooms, starts_yx, strategies, radius, cfg.n_steps,
                      cfg.params.beta, crt_state(seed), trails)


def summary_fields(cfg, results) -> dict:
    """Extra keys of the JSON summary: the mode and how the runs compare with the authors' published ones."""
    return {"replay": cfg.replay,
            "published": comparison(cfg.scenario.strategies, cfg.scenario.radius.cells, cfg.n_steps, cfg.params.beta,
                                    [r.seed for r in results], [r.task_points for r in results])}
