"""The lockstep mass engine: one process-local loop over global steps.

Each global step every robot takes one FSM turn (aggregate, detect, decide,
deposit, evaporate, disseminate, move) in a fresh uniformly random order; all
model decisions are the agent package's kernels. A robot's latest message
stays in the channel until it publishes again. Because a robot's grid only
changes during its own turn, its latest message equals its grid's current
window around the cell the message states, so the engine merges straight from
the sender's grid instead of copying a snapshot (same values, no copy).

Two pieces of bookkeeping keep hundreds of robots cheap in time and memory
beyond the model's own work (the merges), without changing any result:

* Above ``SCAN_MAX_ROBOTS`` robots, senders are found through a bucket grid of
  the cells their latest messages state (``LockstepState.head``/``nxt``/``prv``/
  ``bkt``): a receiver visits the buckets that overlap its square of radius r_t
  instead of every robot. The max-merge is exact and order-independent and the
  counters are sums, so the visiting order changes nothing. Smaller teams (and
  squares that cover most of the map) scan every robot, which is cheaper there.
* Freshness needs no n x n "last counter accepted" matrix. Every robot
  publishes once per step, so a message stays in the channel from its
  sender's turn to the sender's next turn and meets a receiver's turn at most
  twice. At the receiver's turn it is stale exactly when the sender has not yet
  moved this step (the message is from the previous step), the receiver came
  after the sender in the previous step's order, and the message's cell was
  within r_t of the receiver's previous cell (the one its own latest message
  states): the receiver accepted it at that turn. Memory is linear in robots.

``run_lockstep`` runs a whole run in one call; ``new_state`` and ``advance``
run it in chunks of steps (progress, interrupts) with bit-identical results.

Faults (loss, latency, robots failing or joining: world/faults.py) are opt-in through the state's
``fx`` field; without them its arrays are empty and every fault branch below is skipped.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pherocom.agent.jit import njit

from pherocom.agent.decision import SCRATCH_ROWS, decide_into
from pherocom.agent.pheromone import accepts, deposit, evaporate, merge_ahead, merge_window, window
from pherocom.agent.rng import randint

from . import cycles, faults, radio_link, vibit


class LockstepState(NamedTuple):
    """Everything that carries from one step to the next (numba passes it as a tuple of arrays)."""

    S: np.ndarray  # (G, H, W) float64 pheromone grids (G = 1 with IACA, else N), lazy-evaporated
    scales: np.ndarray  # (G, 2) (scale, 1/scale) of each grid
    pos: np.ndarray  # (N, 2) (y, x)
    heading: np.ndarray  # (N, 2) last move (dy, dx)
    msg_pos: np.ndarray  # (N, 2) cell (y, x) the robot's latest message states
    counter: np.ndarray  # (N,) dissemination counter (0 = never sent)
    rank: np.ndarray  # (N,) position in this step's order
    prev_rank: np.ndarray  # (N,) position in the previous step's order
    order: np.ndarray  # (N,) this step's order (reshuffled in place every step)
    aggs: np.ndarray  # (N,) accepted aggregations
    cells: np.ndarray  # (N,) cells received
    diss: np.ndarray  # (N,) disseminations
    head: np.ndarray  # (BY * BX,) first sender whose message cell is in the bucket, -1 if none
    nxt: np.ndarray  # (N,) next sender in the same bucket
    prv: np.ndarray  # (N,) previous sender in the same bucket
    bkt: np.ndarray  # (N,) bucket of the sender's message cell, -1 before its first message
    brow: np.ndarray  # (H,) bucket row of each map row (y // side: a table, no division per turn)
    bcol: np.ndarray  # (W,) bucket column of each map column
    claimed: np.ndarray  # (H, W) cells claimed as destinations in this step
    visited: np.ndarray  # (rooms + 1,) rooms visited since the last task-point
    cellsteps: np.ndarray  # (H, W) robot-steps spent on each cell
    tp_steps: np.ndarray  # (steps,) step at which each task-point was scored (first tp entries)
    scalars: np.ndarray  # [task-points so far, rooms visited so far, steps done, bucket side (0: scan)]
    dscr_i: np.ndarray  # (SCRATCH_ROWS, 8) int64 scratch of the decision (agent.decision.decide_into)
    dscr_f: np.ndarray  # (2, 8) float64 scratch of the decision
    fx: faults.FaultState  # faults (world/faults.py): empty arrays when there are none


SCAN_MAX_ROBOTS = 64  # up to this many robots a receiver scans every sender (measured: buckets cost more)


def bucket_side(n: int, radius: int, shape: tuple[int, int]) -> int:
    """Side of a bucket of message cells, or 0 to scan every sender. Half the radius, so a receiver
    visits at most about 5 x 5 buckets covering about twice the cells of its square."""
    h, w = shape
    if n <= SCAN_MAX_ROBOTS or 4 * (2 * radius + 1) ** 2 >= h * w:
        return 0
    return max(1, (int(radius) + 1) // 2)


def _side(n: int, radius: int, shape: tuple[int, int], iaca: bool, bucket: int | None) -> int:
    if iaca or radius <= 0:
        return 0  # no messages
    return bucket_side(n, radius, shape) if bucket is None else int(bucket)


def state_layout(n: int, shape: tuple[int, int], n_rooms: int, steps: int, iaca: bool,
                 radius: int, bucket: int | None = None) -> dict[str, tuple[tuple[int, ...], type]]:
    """Shape and dtype of every array of a run's state (what ``new_state`` allocates); ``bucket``
    overrides the bucket side ``bucket_side`` picks (0: scan every sender)."""
    h, w = shape
    g = 1 if iaca else n
    b = _side(n, radius, shape, iaca, bucket)
    nb = -(-h // b) * -(-w // b) if b else 0
    nr = n if b else 0  # the lists exist only with buckets
    i8, f8 = np.int64, np.float64
    per_robot = dict.fromkeys(("counter", "rank", "prev_rank", "order", "aggs", "cells", "diss"), ((n,), i8))
    return {
        "S": ((g, h, w), f8), "scales": ((g, 2), f8),
        "pos": ((n, 2), i8), "heading": ((n, 2), i8), "msg_pos": ((n, 2), i8), **per_robot,
        "head": ((nb,), i8), "nxt": ((nr,), i8), "prv": ((nr,), i8), "bkt": ((nr,), i8),
        "brow": ((h if b else 0,), i8), "bcol": ((w if b else 0,), i8),
        "claimed": ((h, w), np.bool_), "visited": ((n_rooms + 1,), np.bool_),
        "cellsteps": ((h, w), i8), "tp_steps": ((steps,), i8), "scalars": ((4,), i8),
        "dscr_i": ((SCRATCH_ROWS, 8), i8), "dscr_f": ((2, 8), f8),
    }


def state_bytes(n: int, shape: tuple[int, int], n_rooms: int, steps: int, iaca: bool, radius: int,
                bucket: int | None = None) -> dict[str, int]:
    """Bytes of a run's state by kind: 'grids' (S), 'per_robot', 'per_cell' (incl. buckets and
    the task-point log), and 'total'."""
    lay = state_layout(n, shape, n_rooms, steps, iaca, radius, bucket)
    size = {k: int(np.prod(s)) * np.dtype(d).itemsize for k, (s, d) in lay.items()}
    robot_keys = {"scales", "pos", "heading", "msg_pos", "counter", "rank", "prev_rank", "order",
                  "aggs", "cells", "diss", "nxt", "prv", "bkt"}
    out = {"grids": size["S"], "per_robot": sum(size[k] for k in robot_keys)}
    out["per_cell"] = sum(size.values()) - out["grids"] - out["per_robot"]
    out["total"] = sum(size.values())
    return out


def new_state(free: np.ndarray, n_rooms: int, starts_yx: np.ndarray, steps: int, iaca: bool,
              radius: int, psi_min: float, bucket: int | None = None,
              fx: faults.FaultState | None = None) -> LockstepState:
    """A run's state before its first step: robots on their start cells, grids at psi_min.
    ``bucket`` overrides the bucket side (tests: every side gives the same run); ``fx`` brings
    faults (world.faults.new_faults; with latency every sender is scanned)."""
    n = starts_yx.shape[0]
    fx = faults.no_faults(n) if fx is None else fx
    if fx.opt[1] > 0:
        bucket = 0
    lay = state_layout(n, free.shape, n_rooms, steps, iaca, radius, bucket)
    a = {k: np.zeros(s, d) for k, (s, d) in lay.items()}
    a["S"][...] = psi_min
    a["scales"][...] = 1.0
    a["pos"][...] = starts_yx
    a["heading"][...] = -1  # up-left
    a["order"][...] = np.arange(n)
    for k in ("head", "nxt", "prv", "bkt"):
        a[k][...] = -1
    b = _side(n, radius, free.shape, iaca, bucket)
    if b:
        a["brow"][...] = np.arange(free.shape[0]) // b
        a["bcol"][...] = np.arange(free.shape[1]) // b
    a["scalars"][3] = b
    a["msg_pos"][~fx.active] = -(1 << 40)  # a robot that joins later stated no cell before: nothing is stale for it
    return LockstepState(**a, fx=fx)


@njit(cache=True, nogil=True, inline="always")
def _move_to_bucket(i, b, head, nxt, prv, bkt):
    """Put sender ``i`` in bucket ``b`` of the doubly linked bucket lists (a no-op if it is there)."""
    if b == bkt[i]:
        return
    if bkt[i] >= 0:  # unlink from the old bucket
        if prv[i] >= 0:
            nxt[prv[i]] = nxt[i]
        else:
            head[bkt[i]] = nxt[i]
        if nxt[i] >= 0:
            prv[nxt[i]] = prv[i]
    prv[i] = -1
    nxt[i] = head[b]
    if head[b] >= 0:
        prv[head[b]] = i
    head[b] = i
    bkt[i] = b


@njit(cache=True, nogil=True, inline="always")
def _end_step(t, pos, active, claimed, cellsteps, trails, rooms, n_rooms, visited, n_visited, tp_steps, tp):
    """After every robot moved: release the claims, count cellsteps, mark rooms, score a task-point
    when every room is marked. Returns (rooms visited, task-points)."""
    for i in range(pos.shape[0]):
        if trails.shape[0] > 0:
            trails[t, i, 0] = pos[i, 1]  # files and Python code use (x, y)
            trails[t, i, 1] = pos[i, 0]
        if not active[i]:  # faults: failed or not joined yet
            continue
        claimed[pos[i, 0], pos[i, 1]] = False
        cellsteps[pos[i, 0], pos[i, 1]] += 1
        r = rooms[pos[i, 0], pos[i, 1]]
        if r > 0 and not visited[r]:
            visited[r] = True
            n_visited += 1
    if n_visited == n_rooms:
        tp_steps[tp] = t + 1
        tp += 1
        visited[:] = False
        n_visited = 0
    return n_visited, tp


@njit(cache=True, nogil=True, inline="always")
def _new_order(order, rank, prev_rank, rng, communicate):
    """A fresh uniformly random turn order (Fisher-Yates); with communication, each robot's rank in it
    and in the previous step's (the freshness rule needs both)."""
    n = order.shape[0]
    for i in range(n - 1, 0, -1):
        k = randint(rng, i + 1)
        tmp = order[i]
        order[i] = order[k]
        order[k] = tmp
    if communicate:
        for i in range(n):
            prev_rank[i] = rank[i]
        for idx in range(n):
            rank[order[idx]] = idx


@njit(cache=True, nogil=True, inline="always")
def _hold_cells(claimed, pos, active):
    """``exclusive``: the cells the present robots stand on count as claimed at the start of a step."""
    for j in range(pos.shape[0]):
        if active[j]:
            claimed[pos[j, 0], pos[j, 1]] = True


@njit(cache=True, nogil=True, inline="always")
def _aggregate(i, idx, y, x, t, py, px, S, scales, msg_pos, counter, rank, prev_rank, aggs, cells,
               head, nxt, brow, bcol, fx, free, radius, psi_min, dx, prof, c0, rl, ahead):
    """Aggregation (state 7) of robot i (``idx``-th in this step's order) on cell (y, x), whose
    previous message stated (py, px): every fresh message in range that the radio model ``rl``
    (world/radio_link.py; None: the disc) lets through, max-merged (``ahead``: merge_ahead). The state's
    arrays come in one by one (taking them from the state tuple on every turn costs reference
    counts). Returns the cycle counter (``prof``; 0 without)."""
    lossy, delayed = fx.opt[0] != faults.NONE, fx.opt[1] > 0
    h, w = free.shape
    n = msg_pos.shape[0]
    use_buckets = head.shape[0] > 0
    nbx = bcol[w - 1] + 1 if use_buckets else 0
    # the senders whose message cells lie in buckets overlapping the square, or (scan) all
    by0, by1, bx0, bx1 = 0, 0, 0, 0
    if use_buckets:
        by0, by1 = brow[max(0, y - radius)], brow[min(h - 1, y + radius)]
        bx0, bx1 = bcol[max(0, x - radius)], bcol[min(w - 1, x + radius)]
    for by in range(by0, by1 + 1):
        for bx in range(bx0, bx1 + 1):
            j = head[by * nbx + bx] if use_buckets else 0
            while 0 <= j < n:
                my = msg_pos[j, 0]
                mx = msg_pos[j, 1]
                c = counter[j]
                # most senders fail the range test: it goes first
                if j != i and c > 0 and max(abs(my - y), abs(mx - x)) <= radius:
                    # stale: sent in the previous step, before i's turn there, and in range of i then
                    stale = (rank[j] > idx and prev_rank[i] > prev_rank[j]
                             and max(abs(my - py), abs(mx - px)) <= radius)
                    # so the last counter i accepted from j is j's current one if stale, else older
                    if (accepts(radius, my, mx, y, x, c, c if stale else c - 1)
                            and not (lossy and faults.lost(fx, i, j, c))):
                        c0 = cycles.lap(prof, cycles.SCAN, c0)
                        y0, x0, hh, ww = window(my, mx, radius, h, w)
                        if dx is not None:  # ViBIT rule (world/vibit.py; the radio there, on the cells carried)
                            got = vibit.receive(dx, i, j, c, t, S[i], scales[i], S[j], scales[j, 0], free,
                                                my, mx, y0, x0, hh, ww, psi_min, rl, y, x)
                        elif rl is not None and not radio_link.passes(rl, free, i, j, c, my, mx, y, x, hh * ww):
                            got = -1  # the radio lost the frame (the whole window)
                        elif delayed:  # j's window as it was `latency` steps ago (MassConfig refuses a variant with latency)
                            merge_window(S[i], scales[i], fx.ring_v[j, faults.slot(fx, t, rank[j] < idx)],
                                         1.0, y0, x0, 0, 0, hh, ww, psi_min, ahead)
                            got = hh * ww
                        else:
                            merge_window(S[i], scales[i], S[j], scales[j, 0], y0, x0, y0, x0, hh, ww, psi_min, ahead)
                            got = hh * ww
                        if got >= 0:
                            aggs[i] += 1
                            cells[i] += got
                        c0 = cycles.lap(prof, cycles.MERGE, c0)
                j = nxt[j] if use_buckets else j + 1
    return cycles.lap(prof, cycles.SCAN, c0)


@njit(cache=True, nogil=True, inline="always")
def _disseminate(i, t, y, x, S, scales, msg_pos, counter, diss, head, nxt, prv, bkt, brow, bcol, fx,
                 free, radius, r_v, psi_min, dx, prof, c0):
    """Dissemination (state 6) of robot i on cell (y, x): its counter, the cell its message
    states, the variant's rule and byte count, its bucket. Returns the cycle counter."""
    h, w = free.shape
    counter[i] += 1
    msg_pos[i, 0] = y
    msg_pos[i, 1] = x
    diss[i] += 1
    if fx.opt[1] > 0:  # others see i's channel as it was `latency` steps ago
        faults.send_delayed(fx, i, t, y, x, counter, msg_pos, S[i], scales[i], radius, psi_min, True)
    if dx is not None:  # ViBIT rule (world/vibit.py)
        c0 = cycles.lap(prof, cycles.BOOK, c0)
        y0, x0, hh, ww = window(y, x, radius, h, w)
        vibit.send(dx, i, counter[i], t, S[i], scales[i], free, y, x, y0, x0, hh, ww, r_v)
        c0 = cycles.lap(prof, cycles.RULE, c0)
        vibit.count_bytes(dx, i, counter[i], S[i], scales[i], free, y, x, y0, x0, hh, ww)
        c0 = cycles.lap(prof, cycles.BYTES, c0)
    if head.shape[0] > 0:  # buckets: the message's cell moves i to its bucket
        _move_to_bucket(i, brow[y] * (bcol[w - 1] + 1) + bcol[x], head, nxt, prv, bkt)
    return c0


@njit(cache=True, nogil=True, _nrt=False)
def advance(
    st, free, rooms, n_rooms, strategies, radius, iaca, t1, beta,
    psi_min, psi_max, gains, r_v, mu, nu, inertial_force, rng, trails, dx=None, exclusive=False, prof=None,
    radio=None,
):
    """Run steps ``st.scalars[2]`` .. ``t1 - 1`` of a run on its state ``st``. ``radius`` < 0 never
    happens here: unlimited range is passed as a radius covering the whole map. ``trails`` is
    int16[steps, N, 2], each robot's cell (x, y) after each step, or int16[0, N, 2] when not recorded.
    ``dx`` (a rule's state of world/vibit.py, opt-in) runs a ViBIT rule with bytes and per-frame loss;
    None compiles the paper's path alone. ``exclusive`` (opt-in) also keeps robots off the cells
    other robots stand on, as physical robots: the paper's rule excludes only the cells claimed
    earlier in the step, so robots may swap cells or step onto one about to be left. ``prof``
    (world/cycles.py, opt-in) adds each phase's cycles; None compiles no counter. ``radio``
    (world.radio_link.RadioLink, opt-in) runs a radio model after the range and loss checks;
    None compiles the disc (the paper's) alone."""
    S, scales, pos, heading, msg_pos = st.S, st.scales, st.pos, st.heading, st.msg_pos
    counter, rank, prev_rank, order = st.counter, st.rank, st.prev_rank, st.order
    aggs, cells, diss, head, nxt, prv, bkt = st.aggs, st.cells, st.diss, st.head, st.nxt, st.prv, st.bkt
    brow, bcol = st.brow, st.bcol
    claimed, visited, cellsteps, tp_steps, sc = st.claimed, st.visited, st.cellsteps, st.tp_steps, st.scalars
    fx, active = st.fx, st.fx.active  # faults: see world/faults.py
    dscr_i, dscr_f = st.dscr_i, st.dscr_f
    delayed = fx.opt[1] > 0
    own = fx.own_pos if delayed else msg_pos  # each robot's own latest cell (msg_pos: what others see)
    tp = sc[0]
    n_visited = sc[1]
    communicate = radius > 0 and not iaca
    ahead = merge_ahead(S.shape[0], S[0])
    c0 = cycles.start(prof)
    for t in range(sc[2], t1):
        faults.apply_events(fx, t, counter)
        _new_order(order, rank, prev_rank, rng, communicate)
        if exclusive:  # every robot holds its cell until its turn moves it (the swarm's discs)
            _hold_cells(claimed, pos, active)
        for idx in range(pos.shape[0]):
            i = order[idx]
            if not active[i]:  # faults: failed or not joined yet
                if delayed and communicate:
                    faults.send_delayed(fx, i, t, 0, 0, counter, msg_pos, S[i], scales[i], radius, psi_min, False)
                continue
            g = 0 if iaca else i
            y = pos[i, 0]
            x = pos[i, 1]
            c0 = cycles.lap(prof, cycles.BOOK, c0)
            if communicate:  # 1. aggregation
                c0 = _aggregate(i, idx, y, x, t, own[i, 0], own[i, 1], S, scales, msg_pos, counter, rank, prev_rank,
                                aggs, cells, head, nxt, brow, bcol, fx, free, radius, psi_min, dx, prof, c0, radio, ahead)
            # 2-3. detection and decision
            if exclusive:
                claimed[y, x] = False  # released for others once i leaves it (claimed again below if i stays)
            ny, nx = decide_into(S[g], scales[g], psi_min, free, claimed, y, x, heading[i, 0], heading[i, 1],
                                 strategies[i], rng, mu, nu, inertial_force, dscr_i, dscr_f)
            c0 = cycles.lap(prof, cycles.DECIDE, c0)
            # 4. deposition around the current cell
            deposit(S[g], scales[g], free, rooms, y, x, r_v, gains, psi_min, psi_max)
            c0 = cycles.lap(prof, cycles.DEPOSIT, c0)
            # 5. evaporation (the shared IACA map evaporates once per global step)
            if not iaca:
                evaporate(scales[i], beta, S[i], psi_min)
            if communicate:  # 6. dissemination
                c0 = _disseminate(i, t, y, x, S, scales, msg_pos, counter, diss, head, nxt, prv, bkt, brow, bcol, fx,
                                  free, radius, r_v, psi_min, dx, prof, c0)
            # 7. movement
            claimed[ny, nx] = True
            if ny != y or nx != x:
                heading[i, 0] = ny - y
                heading[i, 1] = nx - x
            pos[i, 0] = ny
            pos[i, 1] = nx
        if iaca:
            evaporate(scales[0], beta, S[0], psi_min)
        n_visited, tp = _end_step(t, pos, active, claimed, cellsteps, trails, rooms, n_rooms, visited, n_visited,
                                  tp_steps, tp)
    cycles.lap(prof, cycles.BOOK, c0)
    sc[0] = tp
    sc[1] = n_visited
    sc[2] = max(sc[2], t1)


def run_lockstep(
    free, rooms, n_rooms, starts_yx, strategies, radius, iaca, steps, beta,
    psi_min, psi_max, gains, r_v, mu, nu, inertial_force, rng, trails,
):
    """One whole run. Returns (task_points, tp_steps, cellsteps, grids, scales, aggregations,
    cells_received, disseminations) with per-robot counters."""
    st = new_state(free, n_rooms, starts_yx, steps, iaca, radius, psi_min)
    # the optionals as world/mass_run.py passes them: omitted, numba would compile a signature of their own
    advance(st, free, rooms, n_rooms, strategies, radius, iaca, steps, beta,
            psi_min, psi_max, gains, r_v, mu, nu, inertial_force, rng, trails, None, False, None, None)
    return outputs(st)


def outputs(st: LockstepState):
    """(task_points, tp_steps, cellsteps, grids, scales, aggregations, cells_received, disseminations)."""
    tp = int(st.scalars[0])
    return tp, st.tp_steps[:tp].copy(), st.cellsteps, st.S, st.scales, st.aggs, st.cells, st.diss
