"""The lockstep mass engine: one process-local loop over global steps.

Each global step every robot takes one FSM turn (aggregate, detect, decide,
deposit, evaporate, disseminate, move) in a fresh uniformly random order; all
model decisions are the agent package's kernels. A robot's latest message
stays in the channel until it publishes again. Because a robot's grid only
changes during its own turn, its latest message equals its grid's current
window around the cell the message states, so the engine merges straight from
the sender's grid instead of copying a snapshot (same values, no copy).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pherocom.agent.decision import decide
from pherocom.agent.pheromone import accepts, deposit, evaporate, merge_window, window
from pherocom.agent.rng import randint


@njit(cache=True, nogil=True)
def run_lockstep(
    free, rooms, n_rooms, starts_yx, strategies, radius, iaca, steps, beta,
    psi_min, psi_max, gains, r_v, mu, nu, inertial_force, rng, trails,
):
    """One run. ``radius`` < 0 never happens here: unlimited range is passed as
    a radius covering the whole map. ``trails`` is int16[steps, N, 2], each robot's cell
    (x, y) after each step, or int16[0, N, 2] when not recorded.

    Returns (task_points, tp_steps, cellsteps, grids, scales, aggregations,
    cells_received, disseminations) with per-robot counters.
    """
    h, w = free.shape
    n = starts_yx.shape[0]
    n_grids = 1 if iaca else n
    S = np.full((n_grids, h, w), psi_min)
    scales = np.ones((n_grids, 2))
    pos = starts_yx.copy()
    heading = np.full((n, 2), -1, np.int64)  # up-left
    msg_pos = np.zeros((n, 2), np.int64)
    counter = np.zeros(n, np.int64)  # dissemination counter per robot (0 = never sent)
    last = np.zeros((n, n), np.int64)  # last counter accepted by i from j
    aggs = np.zeros(n, np.int64)
    cells = np.zeros(n, np.int64)
    diss = np.zeros(n, np.int64)
    claimed = np.zeros((h, w), np.bool_)
    visited = np.zeros(n_rooms + 1, np.bool_)
    n_visited = 0
    cellsteps = np.zeros((h, w), np.int64)
    tp_steps = np.empty(steps, np.int64)
    tp = 0
    order = np.arange(n)
    communicate = radius > 0 and not iaca
    record = trails.shape[0] > 0
    for t in range(steps):
        for i in range(n - 1, 0, -1):  # fresh random order (Fisher-Yates)
            k = randint(rng, i + 1)
            tmp = order[i]
            order[i] = order[k]
            order[k] = tmp
        for idx in range(n):
            i = order[idx]
            g = 0 if iaca else i
            y = pos[i, 0]
            x = pos[i, 1]
            # 1. aggregation
            if communicate:
                for j in range(n):
                    my = msg_pos[j, 0]
                    mx = msg_pos[j, 1]
                    if j == i or not accepts(radius, my, mx, y, x, counter[j], last[i, j]):
                        continue
                    last[i, j] = counter[j]
                    y0, x0, hh, ww = window(my, mx, radius, h, w)
                    merge_window(S[i], scales[i], S[j], scales[j, 0], y0, x0, y0, x0, hh, ww, psi_min)
                    aggs[i] += 1
                    cells[i] += hh * ww
            # 2-3. detection and decision
            ny, nx = decide(S[g], scales[g], psi_min, free, claimed, y, x,
                            heading[i, 0], heading[i, 1], strategies[i], rng, mu, nu, inertial_force)
            # 4. deposition around the current cell
            deposit(S[g], scales[g], free, rooms, y, x, r_v, gains, psi_min, psi_max)
            # 5. evaporation (the shared IACA map evaporates once per global step)
            if not iaca:
                evaporate(scales[i], beta, S[i], psi_min)
            # 6. dissemination
            if communicate:
                counter[i] += 1
                msg_pos[i, 0] = y
                msg_pos[i, 1] = x
                diss[i] += 1
            # 7. movement
            claimed[ny, nx] = True
            if ny != y or nx != x:
                heading[i, 0] = ny - y
                heading[i, 1] = nx - x
            pos[i, 0] = ny
            pos[i, 1] = nx
        if iaca:
            evaporate(scales[0], beta, S[0], psi_min)
        for i in range(n):
            claimed[pos[i, 0], pos[i, 1]] = False
            cellsteps[pos[i, 0], pos[i, 1]] += 1
            if record:
                trails[t, i, 0] = pos[i, 1]  # files and Python code use (x, y)
                trails[t, i, 1] = pos[i, 0]
            r = rooms[pos[i, 0], pos[i, 1]]
            if r > 0 and not visited[r]:
                visited[r] = True
                n_visited += 1
        if n_visited == n_rooms:
            tp_steps[tp] = t + 1
            tp += 1
            visited[:] = False
            n_visited = 0
    return tp, tp_steps[:tp].copy(), cellsteps, S, scales, aggs, cells, diss
