"""ViBIT 'sync' in the lockstep engine (agent.delta's second rule: a delta kept exact by
acknowledgements riding on the broadcasts), with its bytes and per-frame loss; world/vibit.py
dispatches on :class:`SyncState`.

The sender's marking visits only the cells that can change or be carried (:func:`_mark_sync_events`:
the cells entering its window, those its turn raised, and those in the logs of its last sends),
bit for bit agent.delta.mark_sync.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from pherocom.agent.delta import (NEVER, SYNC_NEAR, _renormalised, in_step_after, merge_cells_noting, merge_noting,
                                  served, sync_base, sync_cell, sync_excl, whole)

from . import radio_link, vibit_bytes, vibit_diagnosis, vibit_loss
from .vibit_bytes import Wire
from .vibit_delta import frame_cells, note_carried
from .vibit_diagnosis import Diagnosis

SYNC_LOG = 64  # the last sends of each robot whose new cells the kernel keeps (_mark_sync_events)
SYNC_LOG_CELLS = 4096  # cells those logs hold, per robot (older bases: every cell of the window is visited)


class SyncState(NamedTuple):
    wire: Wire  # the byte count and frame loss (world/vibit_bytes.py); its ``present`` is the send's scratch
    diag: Diagnosis  # opt-in (world/vibit_diagnosis.py)
    P: np.ndarray  # (N, H, W) stored values as last sent
    pscale: np.ndarray  # (N, 1) each grid's scale at its last send
    stamp: np.ndarray  # (N, H, W) counter of the message that last carried each cell
    rose: np.ndarray  # (N, H, W) counter of the message that carried each cell's latest rise
    inwin: np.ndarray  # (N, H, W) counter of the message from which each cell has been in every window
    src: np.ndarray  # (N, H, W) the robot whose merge set each cell's stored value (-1 none; agent.delta.merge_noting)
    srcval: np.ndarray  # (N, H, W) the stored value it set
    lastfull: np.ndarray  # (N,) counter of the latest full window
    prevwin: np.ndarray  # (N, 4) window of each robot's previous message
    carried: np.ndarray  # (N, window) flat grid index of the cells each latest delta carries
    ncarried: np.ndarray  # (N,) their number
    full: np.ndarray  # (N,) the latest message is a whole window
    heard: np.ndarray  # (N, N) step at which i last accepted j (NEVER = not yet)
    step: np.ndarray  # (N, N) j's counter i is in step at (0 = never)
    took: np.ndarray  # (N, N) j's latest counter i accepted (0 = none)
    peer_heard: np.ndarray  # (N, N) i's latest counter j took, as j's latest message i accepted says (0 = none)
    peer_step: np.ndarray  # (N, N) i's counter j is in step at, as that message says
    ack_took: np.ndarray  # (N, N) the acks in each robot's latest message: took (0 = no entry)
    ack_step: np.ndarray  # (N, N) and in step at
    ack_served: np.ndarray  # (N, N) its acks mark the robot served (hearing the sender)
    base: np.ndarray  # (N,) the base of each latest message (0 = full)
    echo: np.ndarray  # (N,) cells that came from a neighbour were left out of it (agent.delta.sync_excl)
    ackbytes: np.ndarray  # (N,) bytes of the latest message's base and acks
    sbuf: np.ndarray  # scratch (4, N): neighbours' peer_heard, peer_step, the bases without each, robot ids
    echo1: np.ndarray  # scratch (1,): cells a message left out as echoes
    # marking by events (_mark_sync_events)
    seen: np.ndarray  # (H, W) the send that last visited each cell (token[0] = this one)
    token: np.ndarray  # (1,)
    lg_cells: np.ndarray  # (N, SYNC_LOG_CELLS) int32 ring: cells whose rise or stay started at a send
    lg_from: np.ndarray  # (N, SYNC_LOG) where in the ring each of the last sends' cells start (absolute)
    lg_to: np.ndarray  # (N, SYNC_LOG) and end
    lg_cnt: np.ndarray  # (N, SYNC_LOG) the counter each slot holds
    lg_pos: np.ndarray  # (N,) cells written to the ring so far
    trect: np.ndarray  # (N, 4) this turn's whole windows merged (y0, x0, hh, ww)
    tsend: np.ndarray  # (N,) this turn's senders of deltas merged
    ntouch: np.ndarray  # (2,) their numbers
    winbuf: np.ndarray  # scratch (8,): the window being marked, the deposit's square


def new_sync_state(wire: Wire, diag: Diagnosis, n: int, shape: tuple[int, int], side: int, psi_min: float) -> SyncState:
    """The rule's state before the first step (P: the grids' initial psi_min, as lockstep.new_state's)."""
    g, nn, i8 = (n, *shape), (n, n), np.int64
    return SyncState(
        wire=wire, diag=diag, P=np.full(g, psi_min), pscale=np.ones((n, 1)), stamp=np.zeros(g, i8),
        rose=np.zeros(g, i8), inwin=np.zeros(g, i8), src=np.full(g, -1, i8), srcval=np.zeros(g),
        lastfull=np.zeros(n, i8), prevwin=np.zeros((n, 4), i8), carried=np.zeros((n, side * side), i8),
        ncarried=np.zeros(n, i8), full=np.ones(n, np.bool_), heard=np.full(nn, NEVER, i8),
        step=np.zeros(nn, i8), took=np.zeros(nn, i8), peer_heard=np.zeros(nn, i8), peer_step=np.zeros(nn, i8),
        ack_took=np.zeros(nn, i8), ack_step=np.zeros(nn, i8), ack_served=np.zeros(nn, np.bool_),
        base=np.zeros(n, i8), echo=np.zeros(n, np.bool_), ackbytes=np.zeros(n, i8), sbuf=np.zeros((4, n), i8),
        echo1=np.zeros(1, i8), seen=np.zeros(shape, i8), token=np.zeros(1, i8),
        lg_cells=np.zeros((n, SYNC_LOG_CELLS), np.int32), lg_from=np.zeros((n, SYNC_LOG), i8),
        lg_to=np.zeros((n, SYNC_LOG), i8), lg_cnt=np.full((n, SYNC_LOG), -1, i8), lg_pos=np.zeros(n, i8),
        trect=np.zeros((n, 4), i8), tsend=np.zeros(n, i8), ntouch=np.zeros(2, i8), winbuf=np.zeros(8, i8))


@njit(cache=True, nogil=True, inline="always")
def _uvar(v):
    """Bytes of an unsigned LEB128 varint (transport.wire's CODEC_SYNC acks)."""
    n = 1
    while v >= 128:
        v >>= 7
        n += 1
    return n


@njit(cache=True, nogil=True, inline="always")
def _visit(dx, i, c, base, full, yy, xx, S, P, rose, inwin, src, srcval, ids, excl, tok, pw):
    """One cell of robot i's window that message ``c`` may carry or whose state may change (each
    once a send: ``tok``): agent.delta.sync_cell, then the log of the send (its rise or stay
    started now) and the carried list. Returns 1 when carried."""
    if dx.seen[yy, xx] == tok:
        return 0
    dx.seen[yy, xx] = tok
    entering = not (pw[0] <= yy < pw[0] + pw[2] and pw[1] <= xx < pw[1] + pw[3])
    new = sync_cell(S, P, rose, inwin, c, base, full, yy, xx, entering, src, srcval, ids, excl, dx.echo1)
    w = S.shape[1]
    if entering or rose[yy, xx] == c:
        p = dx.lg_pos[i]
        dx.lg_cells[i, p % SYNC_LOG_CELLS] = yy * w + xx
        dx.lg_pos[i] = p + 1
    if new:
        k = dx.ncarried[i]
        dx.carried[i, k] = yy * w + xx
        dx.ncarried[i] = k + 1
        dx.stamp[i, yy, xx] = c
    return 1 if new else 0


@njit(cache=True, nogil=True)
def _logs_kept(dx, i, base, c, cells):
    """Are the logs of robot i's sends base + 1 .. c - 1 all in the ring, with room for ``cells`` more?"""
    if c - 1 - base >= SYNC_LOG:
        return False
    for k in range(base + 1, c):
        s = k % SYNC_LOG
        if dx.lg_cnt[i, s] != k or dx.lg_pos[i] + cells - dx.lg_from[i, s] > SYNC_LOG_CELLS:
            return False
    return True


@njit(cache=True, nogil=True, inline="always")
def _visit_flat(dx, i, c, base, full, cell, S, P, rose, inwin, src, srcval, ids, excl, tok, pw, win):
    """_visit on a cell given by its flat index, if it lies in the window ``win``."""
    w = S.shape[1]
    yy = cell // w
    xx = cell - yy * w
    if win[0] <= yy < win[0] + win[2] and win[1] <= xx < win[1] + win[3]:
        return _visit(dx, i, c, base, full, yy, xx, S, P, rose, inwin, src, srcval, ids, excl, tok, pw)
    return 0


@njit(cache=True, nogil=True, inline="always")
def _visit_candidates(dx, i, c, base, full, S, P, rose, inwin, src, srcval, ids, excl, tok, pw, win, y, x, r_v):
    """_visit on the cells entering the window ``win``, those this turn may have raised (the deposit
    around (y, x), the whole windows and the deltas merged) and, unless ``full``, those in the
    logs of sends base + 1 .. c - 1. Returns the number carried."""
    y0, x0, hh, ww = win[0], win[1], win[2], win[3]
    y1, x1 = y0 + hh, x0 + ww
    n = 0
    for yy in range(y0, y1):  # entering: the cells of each row outside the previous window
        inside = pw[0] <= yy < pw[0] + pw[2]
        for xx in range(x0, min(x1, pw[1]) if inside else x1):
            n += _visit(dx, i, c, base, full, yy, xx, S, P, rose, inwin, src, srcval, ids, excl, tok, pw)
        for xx in range(max(x0, pw[1] + pw[3]) if inside else x1, x1):
            n += _visit(dx, i, c, base, full, yy, xx, S, P, rose, inwin, src, srcval, ids, excl, tok, pw)
    for k in range(-1, dx.ntouch[0]):  # the deposit (k = -1), then the whole windows merged
        r = dx.trect[k] if k >= 0 else dx.winbuf[4:]
        if k < 0:
            r[0], r[1], r[2], r[3] = y - r_v, x - r_v, 2 * r_v + 1, 2 * r_v + 1
        for yy in range(max(y0, r[0]), min(y1, r[0] + r[2])):
            for xx in range(max(x0, r[1]), min(x1, r[1] + r[3])):
                n += _visit(dx, i, c, base, full, yy, xx, S, P, rose, inwin, src, srcval, ids, excl, tok, pw)
    for k in range(dx.ntouch[1]):  # the deltas merged
        j = dx.tsend[k]
        for p in range(dx.ncarried[j]):
            n += _visit_flat(dx, i, c, base, full, dx.carried[j, p], S, P, rose, inwin, src, srcval, ids, excl, tok, pw, win)
    if not full:  # the cells whose rise or stay started after the base
        for k in range(base + 1, c):
            s = k % SYNC_LOG
            for p in range(dx.lg_from[i, s], dx.lg_to[i, s]):
                n += _visit_flat(dx, i, c, base, full, np.int64(dx.lg_cells[i, p % SYNC_LOG_CELLS]), S, P, rose, inwin,
                                 src, srcval, ids, excl, tok, pw, win)
    return n


@njit(cache=True, nogil=True, inline="always")
def _mark_sync_events(dx, i, c, base, S, scale0, y, x, r_v, y0, x0, hh, ww, ids, excl):
    """agent.delta.mark_sync for robot i's message c, bit for bit, visiting only the cells that can
    change or be carried: those entering the window, those this turn may have raised (its deposit
    around (y, x), the windows and deltas it merged: ``trect``, ``tsend``) and those whose rise or
    stay started after the base (the logs of sends base + 1 .. c - 1). Every other cell of the
    window was in the previous one and kept its value, so it neither rose nor started a stay, and
    its rise and stay are not newer than the base: not carried. When the logs do not reach back to
    the base, every cell is visited. Fills the carried list and stamps; returns the number carried
    (the whole window when the base or a renormalised grid says so)."""
    P, rose, inwin, src, srcval, pw = dx.P[i], dx.rose[i], dx.inwin[i], dx.src[i], dx.srcval[i], dx.prevwin[i]
    full = base <= 0
    full = _renormalised(S, P, scale0, dx.pscale[i]) or full
    dx.echo1[0] = 0
    dx.ncarried[i] = 0
    dx.token[0] += 1
    tok = dx.token[0]
    scan = not full and not _logs_kept(dx, i, base, c, hh * ww)
    slot = c % SYNC_LOG
    dx.lg_from[i, slot] = dx.lg_pos[i]
    dx.lg_cnt[i, slot] = c
    win = dx.winbuf
    win[0], win[1], win[2], win[3] = y0, x0, hh, ww
    if scan:
        n = 0
        for yy in range(y0, y0 + hh):
            for xx in range(x0, x0 + ww):
                n += _visit(dx, i, c, base, full, yy, xx, S, P, rose, inwin, src, srcval, ids, excl, tok, pw)
    else:
        n = _visit_candidates(dx, i, c, base, full, S, P, rose, inwin, src, srcval, ids, excl, tok, pw, win, y, x, r_v)
    dx.lg_to[i, slot] = dx.lg_pos[i]
    dx.ntouch[0] = 0
    dx.ntouch[1] = 0
    return hh * ww if full else n


@njit(cache=True, nogil=True)
def send(dx, i, c, t, S, scale, free, y, x, y0, x0, hh, ww, r_v):
    """Dissemination number ``c`` of robot i at step t (after its counter moved on), its deposit of
    radius ``r_v`` this turn (cells it must look at): the acks of the message (its neighbours:
    accepted in the last SYNC_NEAR steps), its base from theirs (agent.delta.sync_base), the cells
    it carries."""
    n = dx.step.shape[0]
    ph, ps, excl, ids = dx.sbuf[0], dx.sbuf[1], dx.sbuf[2], dx.sbuf[3]
    m, ab = 0, 0
    for k in range(n):
        if k != i and t - dx.heard[i, k] <= SYNC_NEAR:
            ph[k], ps[k] = dx.peer_heard[i, k], dx.peer_step[i, k]
            tk, sk = dx.took[i, k], dx.step[i, k]
            sv = served(c, ph[k], ps[k], dx.lastfull[i])
            dx.ack_took[i, k], dx.ack_step[i, k], dx.ack_served[i, k] = tk, sk, sv
            m += 1
            d = tk - c
            ab += _uvar(k) + _uvar(2 * d if d >= 0 else -2 * d - 1) + _uvar((tk - sk + 1 if sk > 0 else 0) * 2 + sv)
        else:
            ph[k] = ps[k] = 0
            dx.ack_took[i, k] = 0
        ids[k] = k
    a = sync_base(c, ph, ps, dx.lastfull[i])
    sync_excl(c, ph, ps, dx.lastfull[i], excl)
    nc = _mark_sync_events(dx, i, c, a, S, scale[0], y, x, r_v, y0, x0, hh, ww, ids, excl)
    full = whole(nc, hh * ww)
    if full:
        pres = dx.wire.present[:hh, :ww]
        pres[:, :] = True
        a = 0
        dx.ncarried[i] = note_carried(dx.stamp[i], dx.carried[i], c, pres, y0, x0, hh, ww, S.shape[1])
    pw = dx.prevwin[i]
    pw[0], pw[1], pw[2], pw[3] = y0, x0, hh, ww
    dx.base[i] = a
    dx.echo[i] = not full and dx.echo1[0] > 0
    dx.ackbytes[i] = _uvar(0 if full else (c - a + 1) * 2 + dx.echo[i]) + _uvar(m) + ab
    if full:
        dx.lastfull[i] = c
    dx.full[i] = full
    vibit_bytes.sent(dx.wire, i, full)


@njit(cache=True, nogil=True)
def receive(dx, i, j, c, t, S, scale, Sj, scale_j, free, my, mx, y0, x0, hh, ww, psi_min, rl, y, x):
    """Receiver i (on cell (y, x)) takes sender j's latest message (counter c) that the aggregation
    rule accepted: per-frame loss, the radio model ``rl`` (world/radio_link.py, on the cells the
    frame carries; None: the disc), the merge, noting which cells came from j; i is in step with j
    after it or not; it reads j's ack of i. Returns the cells merged, or -1 when the message was lost."""
    if vibit_loss.frame_lost(dx.wire, i, j, c, Sj, scale_j, free, my, mx, y0, x0, hh, ww, dx.full[j], dx.stamp,
                             dx.ackbytes[j]):
        return -1
    if rl is not None and not radio_link.passes(rl, free, i, j, c, my, mx, y, x,
                                                frame_cells(dx.full[j], dx.carried[j, :dx.ncarried[j]], free, hh, ww)):
        return -1
    dx.heard[i, j] = t
    if dx.full[j]:
        merge_noting(S, scale, Sj, scale_j, y0, x0, y0, x0, hh, ww, psi_min, dx.src[i], dx.srcval[i], j)
        got = hh * ww
        r = dx.trect[dx.ntouch[0]]  # cells this turn may have raised, for i's send (_mark_sync_events)
        r[0], r[1], r[2], r[3] = y0, x0, hh, ww
        dx.ntouch[0] += 1
    else:
        got = dx.ncarried[j]
        dx.tsend[dx.ntouch[1]] = j
        dx.ntouch[1] += 1
        merge_cells_noting(S, scale, Sj, scale_j, dx.carried[j, :got], psi_min, dx.src[i], dx.srcval[i], j)
    served = dx.ack_took[j, i] > 0 and dx.ack_served[j, i]
    if in_step_after(dx.base[j], dx.full[j], dx.step[i, j], dx.echo[j], served):
        dx.step[i, j] = c
    dx.took[i, j] = c
    dx.peer_heard[i, j], dx.peer_step[i, j] = dx.ack_took[j, i], dx.ack_step[j, i]
    if vibit_diagnosis.enabled(dx.diag):
        vibit_diagnosis.diagnose(dx.diag, i, j, c, S, scale, Sj, scale_j, free, y0, x0, hh, ww, psi_min, dx.stamp[j],
                                 dx.lastfull[j], True, dx.step[i, j] == c)
    return got


@njit(cache=True, nogil=True)
def count_bytes(dx, i, c, S, scale, free, y, x, y0, x0, hh, ww):
    vibit_bytes.count_bytes(dx.wire, i, c, S, scale, free, y, x, y0, x0, hh, ww, dx.full[i], dx.stamp, dx.ackbytes[i])
