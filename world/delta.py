"""The lockstep engine's ViBIT variants, bytes and per-frame loss (opt-in: ``advance(..., dx)``).

Without ``dx`` the engine runs the paper's path unchanged. With a :class:`DeltaState` it also

* runs the sender's rule of the chosen variant (agent.delta): 'full' sends the whole window
  as today; 'delta' sends the cells that are new (``carried[j]`` lists the cells of ``j``'s
  latest message, which a receiver merges; ``stamp[j]`` holds the counter of the message that
  last carried each cell, for the byte count; the sender's grid does not change between its
  turns, so the values are the message's);
* counts the bytes of messages with the wire's own encoder kernels (transport.wire: the
  same codes, bit streams and header sizes as ``encode``, with the map's walls masked and no
  run id), on every dissemination or on those whose hash of (seed, sender, counter) is 0
  modulo ``bytes_every``: a rule blind to the content and to the periodic full windows
  (those fall on counters that are multiples of the period), so the sample is unbiased;
* loses messages per 100-byte radio frame (IEEE 802.15.4 carries about 100 bytes): a
  message of k frames reaches a receiver with probability (1 - loss)**k, decided by a hash
  of (seed, sender, counter, receiver), so a message the channel offers twice to the same
  receiver is lost both times, as one lost radio reception would be.

Totals per robot (``tot``): bytes counted (unsigned frames; a signed frame is exactly
transport.wire.SIGNED_EXTRA_BYTES longer), messages counted, full windows sent, receptions
lost, frames counted, and the sum of squared bytes (the sample's spread).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from pherocom.agent.delta import (DEFAULT_REPEAT, NEVER, SYNC_NEAR, _renormalised, after_send, alone, ask, catch_up,
                                  full_now, in_step_after, mark_sent, merge_cells_noting, merge_noting, since, served,
                                  sync_base, sync_cell, sync_excl, whole)
from pherocom.agent.pheromone import merge_window
from pherocom.transport.wire_bits import pack_delta_into, pack_log_into
from pherocom.transport.wire_header import SIGNED_EXTRA_BYTES, frame_bytes
from pherocom.transport.wire_quant import PSI_MIN, code, log_step

from . import radio_link

FRAME_BYTES = 100  # payload of one IEEE 802.15.4 frame, about
MODE_FULL, MODE_DELTA, MODE_SYNC = 0, 1, 2
SYNC_LOG = 64  # 'sync': the last sends of each robot whose new cells the kernel keeps (_mark_sync_events)
SYNC_LOG_CELLS = 4096  # cells those logs hold, per robot (older bases: every cell of the window is visited)
T_BYTES, T_COUNTED, T_FULL, T_LOST, T_FRAMES, T_SQ = range(6)
# opt: the integer options
O_MODE, O_PERIOD, O_GAP, O_QBITS, O_EVERY, O_SEED, O_SIGNED, O_REPEAT, O_DIAG, O_CATCH, O_ENTER, O_QUIET = range(12)
# dg (diagnosis, opt-in): per receiver, cells a full window would have raised after a delta's merge, by why
# the receiver lacked them (the message that last carried the cell: D_ORDER one missed message, D_GAP several,
# D_TAKEN one it accepted, D_OLD 64 or more messages before its latest), and their sums of ln(v_j / v_i)
# D_NEW: i had not heard j in the last 64 messages (a new contact: j's message is a delta when j has heard i).
# 'sync' counts D_TAKEN: i is in step with j after the merge (the rule's invariant: never), else D_GAP
D_RX, D_ORDER, D_GAP, D_TAKEN, D_OLD, D_NEW = range(6)
D_LOG, D_FULL = 6, 11  # D_LOG + k - 1: the log sums of category k; D_FULL: carried last by a full window


class DeltaState(NamedTuple):
    P: np.ndarray  # (N, H, W) stored values as last sent ('delta'; else (0, 0, 0))
    pscale: np.ndarray  # (N, 1) each grid's scale at its last send
    stamp: np.ndarray  # (N, H, W) counter of the message that last carried each cell ('delta')
    rose: np.ndarray  # (N, H, W) counter of the message that carried each cell's latest rise ('delta')
    look: np.ndarray  # (N, 2) messages back the next one carries again, and for how many (agent.delta.ask)
    lastfull: np.ndarray  # (N,) counter of the latest full window ('delta')
    prevwin: np.ndarray  # (N, 4) window of each robot's previous message that was not quiet
    lastany: np.ndarray  # (N,) latest step at which each robot accepted a message
    fleft: np.ndarray  # (N,) full windows still to send for a new neighbour
    carried: np.ndarray  # (N, window) flat grid index of the cells each latest delta carries ('delta')
    ncarried: np.ndarray  # (N,) their number
    full: np.ndarray  # (N,) the latest message is a whole window
    heard: np.ndarray  # (N, N) step at which i last accepted j ('delta'; NEVER = not yet)
    met: np.ndarray  # (N,) this turn's aggregation accepted a new neighbour
    nbytes: np.ndarray  # (N,) unsigned bytes of the latest message, -1 = not counted yet
    opt: np.ndarray  # int64 options (O_*)
    fopt: np.ndarray  # float64 [log step of qbits, loss per frame]
    tot: np.ndarray  # (N, 6) totals (T_*)
    present: np.ndarray  # scratch (window,)
    grid: np.ndarray  # scratch codes
    out: np.ndarray  # scratch bytes
    dg_last: np.ndarray  # (N, N) diagnosis: last counter of j that i accepted ((0, 0) when off)
    dg_hist: np.ndarray  # (N, N) uint64: bit k = i accepted j's counter dg_last - k
    dg: np.ndarray  # (N, 12) float64 diagnosis totals (D_*)
    # 'sync' (agent/delta.py's second rule; (0, ...) shapes otherwise)
    inwin: np.ndarray  # (N, H, W) counter of the message from which each cell has been in every window
    step: np.ndarray  # (N, N) j's counter i is in step at (0 = never)
    took: np.ndarray  # (N, N) j's latest counter i accepted (0 = none)
    peer_heard: np.ndarray  # (N, N) i's latest counter j took, as j's latest message i accepted says (0 = none)
    peer_step: np.ndarray  # (N, N) i's counter j is in step at, as that message says
    ack_took: np.ndarray  # (N, N) the acks in each robot's latest message: took (0 = no entry)
    ack_step: np.ndarray  # (N, N) and in step at
    base: np.ndarray  # (N,) the base of each latest message (0 = full)
    echo: np.ndarray  # (N,) cells that came from a neighbour were left out of it (agent.delta.sync_excl)
    ack_served: np.ndarray  # (N, N) its acks mark the robot served (hearing the sender)
    ackbytes: np.ndarray  # (N,) bytes of the latest message's base and acks
    src: np.ndarray  # (N, H, W) the robot whose merge set each cell's stored value (-1 none; agent.delta.merge_noting)
    srcval: np.ndarray  # (N, H, W) the stored value it set
    sbuf: np.ndarray  # scratch (4, N): neighbours' peer_heard, peer_step, the bases without each, robot ids
    echo1: np.ndarray  # scratch (1,): cells a message left out as echoes
    packbuf: np.ndarray  # scratch (2, window + 1) of the wire's packers (runs, residuals)
    # 'sync' marking by events (_mark_sync_events; (0, ...) shapes otherwise)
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


def new_delta_state(n: int, shape: tuple[int, int], radius: int, variant: str, period: int, gap: int,
                    qbits: int, bytes_every: int, loss: float, seed: int, signed: bool = True,
                    psi_min: float = PSI_MIN, repeat: int = DEFAULT_REPEAT, diagnose: bool = False,
                    catch: bool = True, enter: bool = True, quiet: bool = True) -> DeltaState:
    """The variant's state before the first step (P: the grids' initial psi_min, as new_state's);
    ``diagnose`` also counts, per receiver, what a full window would have added to a delta;
    ``catch`` / ``enter`` / ``quiet`` = False turn the catch-up / the entering cells / the
    silence of a robot alone off (ablations: agent.delta; with repeat 1, period 20 and all
    three off, the rule of before them)."""
    h, w = shape
    side = min(2 * radius + 1, max(h, w))
    d = variant in ("delta", "sync")
    sy = variant == "sync"
    g = (n, h, w) if d else (0, 0, 0)
    nn = (n, n) if sy else (0, 0)
    dn = (n, n) if d and diagnose else (0, 0)
    opt = np.array([MODE_SYNC if sy else MODE_DELTA if d else MODE_FULL, period, gap, qbits, max(1, bytes_every), seed, int(signed),
                    repeat, int(d and diagnose), int(catch), int(enter), int(quiet)], np.int64)
    return DeltaState(
        P=np.full(g, psi_min), pscale=np.ones((n, 1)), stamp=np.zeros(g, np.int64), rose=np.zeros(g, np.int64),
        look=np.zeros((n, 2), np.int64), lastfull=np.zeros(n, np.int64),
        prevwin=np.zeros((n, 4), np.int64), lastany=np.full(n, NEVER, np.int64), fleft=np.zeros(n, np.int64),
        carried=np.zeros((n, side * side) if d else (0, 0), np.int64), ncarried=np.zeros(n, np.int64), full=np.ones(n, np.bool_),
        heard=np.full((n, n) if d else (0, 0), NEVER, np.int64), met=np.zeros(n, np.bool_),
        nbytes=np.full(n, -1, np.int64), opt=opt, fopt=np.array([log_step(qbits), float(loss)]),
        tot=np.zeros((n, 6), np.int64), present=np.zeros((side, side), np.bool_),
        grid=np.zeros((side, side), np.int64), out=np.zeros(16 * side * side + 64, np.uint8),
        dg_last=np.zeros(dn, np.int64), dg_hist=np.zeros(dn, np.uint64), dg=np.zeros((n, 12)),
        inwin=np.zeros(g if sy else (0, 0, 0), np.int64), step=np.zeros(nn, np.int64), took=np.zeros(nn, np.int64),
        peer_heard=np.zeros(nn, np.int64), peer_step=np.zeros(nn, np.int64), ack_took=np.zeros(nn, np.int64),
        ack_step=np.zeros(nn, np.int64), base=np.zeros(n, np.int64), ackbytes=np.zeros(n, np.int64),
        echo=np.zeros(n, np.bool_), ack_served=np.zeros(nn, np.bool_),
        src=np.full(g if sy else (0, 0, 0), -1, np.int64), srcval=np.zeros(g if sy else (0, 0, 0)),
        sbuf=np.zeros((4, n) if sy else (4, 0), np.int64), echo1=np.zeros(1, np.int64),
        packbuf=np.zeros((2, side * side + 1), np.int64),
        seen=np.zeros((h, w) if sy else (0, 0), np.int64), token=np.zeros(1, np.int64),
        lg_cells=np.zeros((n, SYNC_LOG_CELLS) if sy else (0, 0), np.int32),
        lg_from=np.zeros((n, SYNC_LOG) if sy else (0, 0), np.int64), lg_to=np.zeros((n, SYNC_LOG) if sy else (0, 0), np.int64),
        lg_cnt=np.full((n, SYNC_LOG) if sy else (0, 0), -1, np.int64), lg_pos=np.zeros(n, np.int64),
        trect=np.zeros((n, 4), np.int64), tsend=np.zeros(n, np.int64), ntouch=np.zeros(2, np.int64),
        winbuf=np.zeros(8, np.int64))


def delta_bytes(n: int, shape: tuple[int, int], variant: str) -> int:
    """Bytes the variant's state adds to a run (grids P, stamp and rose, the n x n 'heard' table)."""
    h, w = shape
    if variant == "sync":
        return n * h * w * 48 + n * n * 56 + h * w * 8 + n * (SYNC_LOG_CELLS * 4 + SYNC_LOG * 24)
    return (n * h * w * 24 + n * n * 8) if variant == "delta" else 0


@njit(cache=True, nogil=True, inline="always")
def _mix(a, b):
    """splitmix64 of a combined with b: a well-spread 64-bit hash."""
    z = (a * np.uint64(0x9E3779B97F4A7C15) + b + np.uint64(0x632BE59BD9B4E019))
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True, nogil=True)
def _hash(seed, a, b, c):
    return _mix(_mix(_mix(np.uint64(seed), np.uint64(a)), np.uint64(b)), np.uint64(c))


@njit(cache=True, nogil=True)
def sampled(seed, sender, counter, every):
    """Is this dissemination one whose bytes are counted (blind to the content)?"""
    return every <= 1 or _hash(seed, sender, counter, 0x5A) % np.uint64(every) == 0


@njit(cache=True, nogil=True)
def lost(seed, sender, counter, receiver, frames, loss):
    """Is a message of ``frames`` frames lost on the way to ``receiver``?"""
    if loss <= 0.0:
        return False
    u = (_hash(seed, sender, counter, receiver + 1) >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    return u >= (1.0 - loss) ** frames


@njit(cache=True, nogil=True)
def message_bytes(dx, j, c, S, scale0, free, my, mx, y0, x0, hh, ww):
    """Unsigned bytes of sender j's latest message (counter c, cell (my, mx), window y0, x0, hh, ww)."""
    step, qmax = dx.fopt[0], (1 << dx.opt[O_QBITS]) - 1
    grid = dx.grid[:hh, :ww]
    flags = dx.present.reshape(-1)
    full = dx.full[j]
    nf = 0
    for a in range(hh):
        for b in range(ww):
            grid[a, b] = -1
            if free[y0 + a, x0 + b]:
                on = full or dx.stamp[j, y0 + a, x0 + b] == c
                flags[nf] = on
                nf += 1
                if on:
                    v = S[y0 + a, x0 + b] * scale0
                    grid[a, b] = code(v, step, qmax)
    out = dx.out
    out[:] = 0
    runs, resid = dx.packbuf[0], dx.packbuf[1]
    used = pack_log_into(grid, out, runs, resid) if full else pack_delta_into(flags[:nf], grid, out, runs, resid)
    if dx.opt[O_MODE] == MODE_SYNC:
        used += dx.ackbytes[j]
    h, w = free.shape
    return frame_bytes(used, j, 0, c, mx, my, x0, y0, ww, hh, w, h, False)


@njit(cache=True, nogil=True)
def _frames(dx, nbytes):
    size = nbytes + (SIGNED_EXTRA_BYTES if dx.opt[O_SIGNED] else 0)
    return (size + FRAME_BYTES - 1) // FRAME_BYTES


@njit(cache=True, nogil=True)
def _note_carried(dx, i, c, pres, y0, x0, hh, ww, w):
    """Robot i's message c carries the cells ``pres`` of its window: their stamps and flat indices."""
    st, car = dx.stamp[i], dx.carried[i]
    k = 0
    for a in range(hh):
        for b in range(ww):
            if pres[a, b]:
                st[y0 + a, x0 + b] = c
                car[k] = (y0 + a) * w + x0 + b
                k += 1
    dx.ncarried[i] = k


@njit(cache=True, nogil=True)
def send(dx, i, c, t, S, scale, free, y, x, y0, x0, hh, ww, r_v=1):
    """Dissemination number ``c`` of robot i at step t (after its counter moved on); ``r_v``: the
    radius of its deposit this turn (cells 'sync' must look at)."""
    full = True
    if dx.opt[O_MODE] == MODE_SYNC:
        full = _send_sync(dx, i, c, t, S, scale, y, x, r_v, y0, x0, hh, ww)
    elif dx.opt[O_MODE] == MODE_DELTA:
        full, dx.fleft[i] = full_now(c, dx.opt[O_PERIOD], dx.met[i], dx.fleft[i], dx.opt[O_REPEAT])
        first = since(c, dx.opt[O_REPEAT], dx.look[i, 0])
        dx.met[i] = False
        dx.look[i, 0], dx.look[i, 1] = after_send(dx.look[i, 0], dx.look[i, 1])
        pres = dx.present[:hh, :ww]
        pw = dx.prevwin[i]
        if not dx.opt[O_ENTER]:
            pw[2] = 0
        quiet = dx.opt[O_QUIET] and alone(dx.lastany[i], t)
        n = mark_sent(S, dx.P[i], dx.rose[i], c, first, scale[0], dx.pscale[i], y0, x0, hh, ww, full, pres, pw, quiet)
        full = n == hh * ww
        if full or not quiet:
            pw[0], pw[1], pw[2], pw[3] = y0, x0, hh, ww
        _note_carried(dx, i, c, pres, y0, x0, hh, ww, S.shape[1])
        if full:
            dx.lastfull[i] = c
    dx.full[i] = full
    dx.tot[i, T_FULL] += full
    dx.nbytes[i] = -1


@njit(cache=True, nogil=True)
def count_bytes(dx, i, c, S, scale, free, y, x, y0, x0, hh, ww):
    """The bytes of robot i's message ``c`` (just sent), if it is one of the sampled ones."""
    if sampled(dx.opt[O_SEED], i, c, dx.opt[O_EVERY]):
        nb = message_bytes(dx, i, c, S, scale[0], free, y, x, y0, x0, hh, ww)
        dx.nbytes[i] = nb
        dx.tot[i, T_BYTES] += nb
        dx.tot[i, T_COUNTED] += 1
        dx.tot[i, T_FRAMES] += _frames(dx, nb)
        dx.tot[i, T_SQ] += nb * nb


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
def _send_sync(dx, i, c, t, S, scale, y, x, r_v, y0, x0, hh, ww):
    """'sync': the acks of robot i's message c (its neighbours: accepted in the last SYNC_NEAR
    steps), its base from theirs (agent.delta.sync_base), the cells it carries. Returns full?"""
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
        pres = dx.present[:hh, :ww]
        pres[:, :] = True
        a = 0
        _note_carried(dx, i, c, pres, y0, x0, hh, ww, S.shape[1])
    pw = dx.prevwin[i]
    pw[0], pw[1], pw[2], pw[3] = y0, x0, hh, ww
    dx.base[i] = a
    dx.echo[i] = not full and dx.echo1[0] > 0
    dx.ackbytes[i] = _uvar(0 if full else (c - a + 1) * 2 + dx.echo[i]) + _uvar(m) + ab
    if full:
        dx.lastfull[i] = c
    return full


@njit(cache=True, nogil=True)
def _receive_sync(dx, i, j, c, t, S, scale, Sj, scale_j, y0, x0, hh, ww, psi_min):
    """'sync': receiver i merges j's message c, is in step after it or not, reads j's ack of i."""
    dx.heard[i, j] = t
    dx.lastany[i] = t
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
    return got


@njit(cache=True, nogil=True)
def frame_cells(dx, j, free, hh, ww):
    """Cells of sender j's latest message on the wire: its whole window, or the free cells its delta
    carries (the wire sends no wall cell of a delta: transport.wire, as message_bytes counts)."""
    if dx.full[j]:
        return hh * ww
    ff = free.reshape(-1)
    k = 0
    for p in range(dx.ncarried[j]):
        k += ff[dx.carried[j, p]]
    return k


@njit(cache=True, nogil=True)
def receive(dx, i, j, c, t, S, scale, Sj, scale_j, free, my, mx, y0, x0, hh, ww, psi_min, rl=None, y=0, x=0):
    """Receiver i (on cell (y, x)) takes sender j's latest message (counter c) that the aggregation
    rule accepted: per-frame loss, the radio model ``rl`` (world/radio_link.py, on the cells the
    frame carries; None: the disc), the new-neighbour bookkeeping, the max-merge of the cells it
    carries. Returns the cells merged, or -1 when the message was lost."""
    if dx.fopt[1] > 0.0:
        if dx.nbytes[j] < 0:  # not counted at its send: size it now (its grid is as it sent it)
            dx.nbytes[j] = message_bytes(dx, j, c, Sj, scale_j, free, my, mx, y0, x0, hh, ww)
        if lost(dx.opt[O_SEED], j, c, i, _frames(dx, dx.nbytes[j]), dx.fopt[1]):
            dx.tot[i, T_LOST] += 1
            return -1
    if rl is not None and not radio_link.passes(rl, free, i, j, c, my, mx, y, x, frame_cells(dx, j, free, hh, ww)):
        return -1
    if dx.opt[O_MODE] == MODE_FULL:
        merge_window(S, scale, Sj, scale_j, y0, x0, y0, x0, hh, ww, psi_min)
        return hh * ww
    if dx.opt[O_MODE] == MODE_SYNC:
        got = _receive_sync(dx, i, j, c, t, S, scale, Sj, scale_j, y0, x0, hh, ww, psi_min)
        if dx.opt[O_DIAG]:
            _diagnose(dx, i, j, c, S, scale, Sj, scale_j, free, y0, x0, hh, ww, psi_min)
        return got
    k = catch_up(dx.heard[i, j], t, dx.opt[O_GAP])
    if not dx.opt[O_CATCH]:
        k = min(k, 0)
    if k < 0:
        dx.met[i] = True
    dx.look[i, 0], dx.look[i, 1] = ask(dx.look[i, 0], dx.look[i, 1], k, dx.opt[O_REPEAT])
    dx.heard[i, j] = t
    dx.lastany[i] = t
    if dx.full[j]:
        merge_window(S, scale, Sj, scale_j, y0, x0, y0, x0, hh, ww, psi_min)
        got = hh * ww
    else:
        got = _merge_cells(S, scale, Sj, scale_j, dx.carried[j, :dx.ncarried[j]], psi_min)
    if dx.opt[O_DIAG]:
        _diagnose(dx, i, j, c, S, scale, Sj, scale_j, free, y0, x0, hh, ww, psi_min)
    return got


@njit(cache=True, nogil=True)
def _diagnose(dx, i, j, c, S, scale, Sj, scale_j, free, y0, x0, hh, ww, psi_min):
    """After i merged j's message c: the cells of j's window a full window would still raise at i,
    by the message of j that last carried them (missed by turn order / out of range, accepted, old)."""
    last, hist = dx.dg_last[i, j], dx.dg_hist[i, j]
    dg = dx.dg[i]
    dg[D_RX] += 1
    f = scale[0]
    for a in range(hh):
        for b in range(ww):
            yy, xx = y0 + a, x0 + b
            if not free[yy, xx]:
                continue
            v = Sj[yy, xx] * scale_j
            u = S[yy, xx] * f
            if v <= psi_min or v <= u * 1.005:  # more than a few evaporation steps (turn timing)
                continue
            cp = dx.stamp[j, yy, xx]  # the last message of j that carried the cell
            if cp == c:  # carried now (a rounding difference)
                continue
            if dx.opt[O_MODE] == MODE_SYNC:  # in step (must not happen: the rule's invariant) or not yet
                k = D_TAKEN if dx.step[i, j] == c else D_GAP
            elif last == 0 or c - last > 64:
                k = D_NEW
            elif cp > last:
                k = D_ORDER if c - last == 2 else D_GAP
            elif last - cp < 64 and (hist >> np.uint64(last - cp)) & np.uint64(1):
                k = D_TAKEN
            elif last - cp < 64:  # missed earlier: alone (turn order) or among several
                o = np.uint64(last - cp)
                alone = (hist >> (o - np.uint64(1))) & np.uint64(1) and o < np.uint64(63) and \
                    (hist >> (o + np.uint64(1))) & np.uint64(1)
                k = D_ORDER if alone else D_GAP
            else:
                k = D_OLD
            dg[k] += 1
            dg[D_LOG + k - 1] += np.log(v / max(u, psi_min))
            dg[D_FULL] += cp == dx.lastfull[j]
    d = c - last
    dx.dg_hist[i, j] = ((hist << np.uint64(d)) if d < 64 else np.uint64(0)) | np.uint64(1)
    dx.dg_last[i, j] = c


@njit(cache=True, nogil=True)
def _merge_cells(S, scale, Sj, scale_j, cells, psi_min):
    """Max-merge of the cells (flat indices) of j's latest delta, as merge_window does on them."""
    inv = scale[1]
    sf, vf = S.reshape(-1), Sj.reshape(-1)  # flat: no division a cell
    for k in range(cells.size):
        v = vf[cells[k]] * scale_j
        nv = v * inv if v > psi_min else 0.0
        if nv > sf[cells[k]]:
            sf[cells[k]] = nv
    return cells.size
