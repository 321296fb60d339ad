"""ViBIT 'sync' in the lockstep engine (agent/vibit_sync.py's rule: a delta kept exact by
acknowledgements riding on the broadcasts), with its bytes and per-frame loss; world/vibit.py
dispatches on :class:`SyncState`.

The sender's marking visits only the cells that can change or be carried (:func:`_mark_sync_events`:
the cells entering its window, those that entered it after the base, found from the history of
its windows as rectangles, those its turn raised, and those in the logs of the rises of its last
sends), bit for bit agent.vibit_sync.mark_sync.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pherocom.agent.jit import njit

from pherocom.agent.vibit_sent import NEVER, note_rise, renormalised
from pherocom.agent.vibit_sync import SYNC_NEAR, fold_base, in_step_after, served, sync_carries, whole

from . import radio_link, vibit_bytes, vibit_diagnosis, vibit_loss
from .vibit_bytes import Wire
from .vibit_delta import frame_cells, incoming
from .vibit_diagnosis import Diagnosis

SYNC_LOG = 64  # the last sends of each robot whose rises the kernel keeps (_mark_sync_events)
SYNC_LOG_CELLS = 4096  # cells those logs hold, per robot (older bases: every cell that stayed since the base is visited)
SRC_MAX = (1 << 15) - 1  # robots: SyncState.src is int16
COUNTER_MAX = (1 << 31) - 1  # disseminations of a robot: stamp and rose are int32


class SyncState(NamedTuple):
    wire: Wire  # the byte count and frame loss (world/vibit_bytes.py)
    diag: Diagnosis  # opt-in (world/vibit_diagnosis.py)
    P: np.ndarray  # (N, H, W) stored values as last sent
    pscale: np.ndarray  # (N, 1) each grid's scale at its last send
    stamp: np.ndarray  # (N, H, W) int32 counter of the message that carried each cell, where a reader needs it (_carry)
    rose: np.ndarray  # (N, H, W) int32 counter of the message that carried each cell's latest rise
    src: np.ndarray  # (N, H, W) int16 the robot whose merge set each cell's stored value (-1 none; agent.vibit_sync.merge_noting)
    srcval: np.ndarray  # (N, H, W) the stored value it set
    lastfull: np.ndarray  # (N,) counter of the latest full window
    prevwin: np.ndarray  # (N, 4) window of each robot's previous message
    carried: np.ndarray  # (N, window) the cells each latest delta carries, packed (y << 16 | x: no division)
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
    echo: np.ndarray  # (N,) cells that came from a neighbour were left out of it (agent.vibit_sync.sync_excl)
    ackbytes: np.ndarray  # (N,) bytes of the latest message's base and acks
    echo1: np.ndarray  # scratch (1,): cells a message left out as echoes
    # marking by events (_mark_sync_events)
    seen: np.ndarray  # (H, W) the send that last visited each cell (token[0] = this one; token[0] + 1: raised this turn)
    token: np.ndarray  # (1,)
    lg_cells: np.ndarray  # (N, SYNC_LOG_CELLS) int32 ring: cells of the previous window that rose at a send (packed)
    lg_from: np.ndarray  # (N, SYNC_LOG) where in the ring each of the last sends' cells start (absolute)
    lg_to: np.ndarray  # (N, SYNC_LOG) and end
    lg_cnt: np.ndarray  # (N, SYNC_LOG) the counter each slot holds
    lg_pos: np.ndarray  # (N,) cells written to the ring so far
    wst_c: np.ndarray  # (N, 4, max(H, W) + 1) each robot's window history: counters of each bound's records (_push_window)
    wst_v: np.ndarray  # (N, 4, max(H, W) + 1) and their values (y0, x0, -y1, -x1)
    wst_n: np.ndarray  # (N, 4) records per bound
    raised: np.ndarray  # (H * W,) int32 the cells this turn's merges raised, each once (packed)
    ntouch: np.ndarray  # (1,) their number
    winbuf: np.ndarray  # scratch (3, 4): the window being marked, its cells that stayed since the base, and since the base without q_low (sync_excl's second)


def new_sync_state(wire: Wire, diag: Diagnosis, n: int, shape: tuple[int, int], side: int, psi_min: float) -> SyncState:
    """The rule's state before the first step (P: the grids' initial psi_min, as lockstep.new_state's).
    The per-cell grids are narrow (int32 counters, int16 robots: a send is bound by its memory traffic)."""
    if n > SRC_MAX:
        raise ValueError(f"'sync' keeps at most {SRC_MAX} robots (int16 ids per cell), got {n}")
    g, nn, i8, i4 = (n, *shape), (n, n), np.int64, np.int32
    hist = max(shape) + 1  # a bound's records have distinct values
    return SyncState(
        wire=wire, diag=diag, P=np.full(g, psi_min), pscale=np.ones((n, 1)), stamp=np.zeros(g, i4),
        rose=np.zeros(g, i4), src=np.full(g, -1, np.int16), srcval=np.zeros(g),
        lastfull=np.zeros(n, i8), prevwin=np.zeros((n, 4), i8), carried=np.zeros((n, side * side), i8),
        ncarried=np.zeros(n, i8), full=np.ones(n, np.bool_), heard=np.full(nn, NEVER, i8),
        step=np.zeros(nn, i8), took=np.zeros(nn, i8), peer_heard=np.zeros(nn, i8), peer_step=np.zeros(nn, i8),
        ack_took=np.zeros(nn, i8), ack_step=np.zeros(nn, i8), ack_served=np.zeros(nn, np.bool_),
        base=np.zeros(n, i8), echo=np.zeros(n, np.bool_), ackbytes=np.zeros(n, i8),
        echo1=np.zeros(1, i8), seen=np.zeros(shape, i8), token=np.zeros(1, i8),
        lg_cells=np.zeros((n, SYNC_LOG_CELLS), np.int32), lg_from=np.zeros((n, SYNC_LOG), i8),
        lg_to=np.zeros((n, SYNC_LOG), i8), lg_cnt=np.full((n, SYNC_LOG), -1, i8), lg_pos=np.zeros(n, i8),
        wst_c=np.zeros((n, 4, hist), i8), wst_v=np.zeros((n, 4, hist), i8),
        wst_n=np.zeros((n, 4), i8), raised=np.zeros(shape[0] * shape[1], np.int32), ntouch=np.zeros(1, i8),
        winbuf=np.zeros((3, 4), i8))


@njit(cache=True, nogil=True, inline="always")
def _uvar(v):
    """Bytes of an unsigned LEB128 varint (transport.wire's CODEC_SYNC acks)."""
    n = 1
    while v >= 128:
        v >>= 7
        n += 1
    return n


@njit(cache=True, nogil=True, inline="always")
def _inside(r, yy, xx):
    """Is cell (yy, xx) in the rectangle ``r`` (y0, x0, hh, ww)?"""
    return r[0] <= yy < r[0] + r[2] and r[1] <= xx < r[1] + r[3]


@njit(cache=True, nogil=True)
def _push_window(dx, i, c, y0, x0, hh, ww):
    """Window c of robot i onto its four stacks (each bound's records from the right: counters rising,
    values falling, so at most one per value; a robot's counters only rise: a failed one never
    sends again, a joiner is a new robot)."""
    for d in range(4):
        v = (y0, x0, -(y0 + hh), -(x0 + ww))[d]
        n = dx.wst_n[i, d]
        while n > 0 and dx.wst_v[i, d, n - 1] <= v:
            n -= 1
        dx.wst_c[i, d, n] = c
        dx.wst_v[i, d, n] = v
        dx.wst_n[i, d] = n + 1


@njit(cache=True, nogil=True, inline="always")
def _bound_since(dx, i, d, k):
    """The largest value of bound d over robot i's windows k .. (its latest): the oldest record at k or after."""
    lo, hi = 0, dx.wst_n[i, d] - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if dx.wst_c[i, d, mid] < k:
            lo = mid + 1
        else:
            hi = mid
    return dx.wst_v[i, d, lo]


@njit(cache=True, nogil=True)
def _stayed(dx, i, k, pw, q):
    """Into ``q`` (y0, x0, hh, ww): the cells of the previous window ``pw`` that were in every window of
    robot i from its message k to its latest (the rectangles' intersection): there, ``inwin`` <= k."""
    a = max(_bound_since(dx, i, 0, k), pw[0])
    b = max(_bound_since(dx, i, 1, k), pw[1])
    q[0], q[1] = a, b
    q[2] = max(0, min(-_bound_since(dx, i, 2, k), pw[0] + pw[2]) - a)
    q[3] = max(0, min(-_bound_since(dx, i, 3, k), pw[1] + pw[3]) - b)


@njit(cache=True, nogil=True, inline="always")
def _log_rise(dx, i, c, yy, xx, rose):
    """A cell of the previous window that rose at message c goes into robot i's log of that send."""
    if rose[yy, xx] == c:
        p = dx.lg_pos[i]
        dx.lg_cells[i, p % SYNC_LOG_CELLS] = (yy << 16) | xx
        dx.lg_pos[i] = p + 1


ENTERING, LEFT, STAYED = range(3)  # where a cell of the window was since the base (inwin = c, in (base, c), <= base)


@njit(cache=True, nogil=True, inline="always")
def _stay(dx, c, base, where, yy, xx):
    """A counter that compares as the cell's stay (agent.vibit_sync's ``inwin``: in every window
    since it) does against the base and the bases without each neighbour, the two values of
    agent.vibit_sync.sync_excl, the base and the larger ``second``: entering, ``c``; stayed since the base,
    ``base``; else (in ``(base, c)``) ``base + 1`` when it stayed since ``second`` (the rectangle
    ``winbuf[2]``), else ``c``."""
    if where == ENTERING:
        return c
    if where == STAYED:
        return base
    return base + 1 if _inside(dx.winbuf[2], yy, xx) else c


@njit(cache=True, nogil=True, inline="always")
def _cell(dx, i, c, base, full, yy, xx, where, S, P, rose, src, srcval, q_low, second):
    """agent.vibit_sync.sync_cell on one cell of robot i's window that message ``c`` may carry or whose
    state may change (``where``: its stay, from the window history instead of a grid), then the
    log of its rise and the carried list. Returns 1 when carried."""
    note_rise(S, P, rose, yy, xx, c)
    if where != ENTERING:
        _log_rise(dx, i, c, yy, xx, rose)
    if full:  # a whole window's list is written after (send)
        return 0
    if not sync_carries(rose[yy, xx], _stay(dx, c, base, where, yy, xx), c, base, False, S, src, srcval, yy, xx,
                        q_low, second, dx.echo1):
        return 0
    _carry(dx, i, c, yy, xx)
    return 1


@njit(cache=True, nogil=True, inline="always")
def _carry(dx, i, c, yy, xx):
    """Message c of robot i carries cell (yy, xx): its list (send stamps the list where it is read)."""
    k = dx.ncarried[i]
    dx.carried[i, k] = (yy << 16) | xx
    dx.ncarried[i] = k + 1


@njit(cache=True, nogil=True)
def _stamp(dx, j, c):
    """The stamps of sender j's latest message c, a delta (vibit_bytes.message_bytes reads the cells
    whose stamp is c: older stamps are smaller, counters only rise)."""
    for p in range(dx.ncarried[j]):
        dx.stamp[j, dx.carried[j, p] >> 16, dx.carried[j, p] & 0xFFFF] = c


@njit(cache=True, nogil=True, inline="always")
def _log_cell(dx, i, c, base, yy, xx, S, rose, src, srcval, q_low, second, tok, q):
    """A cell of the log of a send after the base (packed), in ``q`` (it stayed in the window since
    the base) and not visited yet this send (so not raised or deposited on now: its value did not
    change since the previous send, and it rose after the base): carried unless it is an echo
    (agent.vibit_sync.sync_cell's rule on such a cell). Returns 1 when carried."""
    if not _inside(q, yy, xx) or dx.seen[yy, xx] == tok:
        return 0
    dx.seen[yy, xx] = tok
    if not sync_carries(rose[yy, xx], base, c, base, False, S, src, srcval, yy, xx, q_low, second, dx.echo1):
        return 0
    _carry(dx, i, c, yy, xx)
    return 1


@njit(cache=True, nogil=True)
def _logs_walk(dx, i, base, c, cells, area):
    """Is walking the logs of robot i's sends base + 1 .. c - 1 the cheaper way to find the cells of
    ``q`` (``area`` of them) that rose after the base? They must all be in the ring, with room for
    ``cells`` more, and hold fewer cells than q (a large team raises many cells a turn: then q is
    scanned)."""
    if c - 1 - base >= SYNC_LOG:
        return False
    m = dx.ntouch[0]
    for k in range(base + 1, c):
        s = k % SYNC_LOG
        if dx.lg_cnt[i, s] != k or dx.lg_pos[i] + cells - dx.lg_from[i, s] > SYNC_LOG_CELLS:
            return False
        m += dx.lg_to[i, s] - dx.lg_from[i, s]
    return m <= area


@njit(cache=True, nogil=True)
def _outside(dx, i, c, base, full, S, P, rose, src, srcval, q_low, second, pw, win, q, plain):
    """The cells of the window ``win`` outside ``q`` (by rows): those entering it (``plain``: carried
    unless the grid must say otherwise, as a base below c and no neighbour needing base c make it)
    and those of the previous window ``pw`` that entered it after the base. Returns the number carried."""
    n = 0
    y1, x1 = win[0] + win[2], win[1] + win[3]
    for yy in range(win[0], y1):
        in_q = q[0] <= yy < q[0] + q[2]
        in_pw = pw[0] <= yy < pw[0] + pw[2]
        qa, qb = (q[1], q[1] + q[3]) if in_q else (x1, x1)
        for xx in range(win[1], x1):
            if qa <= xx < qb:
                continue
            if not (in_pw and pw[1] <= xx < pw[1] + pw[3]):
                if plain:  # _cell on an entering cell when its carry is known
                    note_rise(S, P, rose, yy, xx, c)
                    _carry(dx, i, c, yy, xx)
                    n += 1
                    continue
                n += _cell(dx, i, c, base, full, yy, xx, ENTERING, S, P, rose, src, srcval, q_low, second)
            else:
                n += _cell(dx, i, c, base, full, yy, xx, LEFT, S, P, rose, src, srcval, q_low, second)
    return n


@njit(cache=True, nogil=True)
def _inside_q(dx, i, c, base, full, scan, S, P, rose, src, srcval, q_low, second, tok, q, y, x, r_v):
    """The cells of ``q`` (they stayed in the window since the base) that can change or be carried:
    those this turn's merges raised (``raised``, marked with ``tok``), its deposit around (y, x) and,
    unless ``full``, those in the logs of sends base + 1 .. c - 1 (``scan``: every cell of q instead,
    _logs_walk). Returns the number carried."""
    n = 0
    if scan:
        for yy in range(q[0], q[0] + q[2]):
            for xx in range(q[1], q[1] + q[3]):
                n += _cell(dx, i, c, base, full, yy, xx, STAYED, S, P, rose, src, srcval, q_low, second)
        return n
    for k in range(dx.ntouch[0]):  # raised by this turn's merges (each once)
        cell = dx.raised[k]
        yy, xx = cell >> 16, cell & 0xFFFF
        if _inside(q, yy, xx):
            n += _cell(dx, i, c, base, full, yy, xx, STAYED, S, P, rose, src, srcval, q_low, second)
    for yy in range(max(q[0], y - r_v), min(q[0] + q[2], y + r_v + 1)):  # the deposit
        for xx in range(max(q[1], x - r_v), min(q[1] + q[3], x + r_v + 1)):
            if dx.seen[yy, xx] != tok:
                dx.seen[yy, xx] = tok
                n += _cell(dx, i, c, base, full, yy, xx, STAYED, S, P, rose, src, srcval, q_low, second)
    if not full:  # the cells that rose after the base
        for k in range(base + 1, c):
            s = k % SYNC_LOG
            for p in range(dx.lg_from[i, s], dx.lg_to[i, s]):
                cell = np.int64(dx.lg_cells[i, p % SYNC_LOG_CELLS])
                n += _log_cell(dx, i, c, base, cell >> 16, cell & 0xFFFF, S, rose, src, srcval, q_low, second, tok, q)
    return n


@njit(cache=True, nogil=True, inline="always")
def _mark_sync_events(dx, i, c, base, S, scale0, y, x, r_v, y0, x0, hh, ww, q_low, second):
    """agent.vibit_sync.mark_sync for robot i's message c, bit for bit, visiting only the cells that can
    change or be carried. A cell's ``inwin`` > base exactly when it left some window since the base,
    so the cells of the previous window that stayed in every window since (``q``, the intersection
    of those rectangles: _stayed) are the only ones it need not carry for their stay: there only
    those this turn raised (its deposit around (y, x), the cells its merges raised: ``raised``) and
    those that rose after the base (the logs of sends base + 1 .. c - 1, which hold rises only) can
    change or be carried; every other cell of the window is visited (the entering ones, and those
    that entered after the base). When the logs do not reach back to the base or hold more cells
    than ``q``, every cell of ``q`` is visited. No grid keeps ``inwin``: a cell's stay is where it
    lies against those rectangles (_stay). Fills the carried list; returns the number carried (the whole window
    when the base or a renormalised grid says so)."""
    P, rose, src, srcval, pw = dx.P[i], dx.rose[i], dx.src[i], dx.srcval[i], dx.prevwin[i]
    full = base <= 0
    full = renormalised(S, P, scale0, dx.pscale[i]) or full
    dx.echo1[0] = 0
    dx.ncarried[i] = 0
    dx.token[0] += 1
    tok = dx.token[0]
    _push_window(dx, i, c, y0, x0, hh, ww)
    win, q = dx.winbuf[0], dx.winbuf[1]
    win[0], win[1], win[2], win[3] = y0, x0, hh, ww
    _stayed(dx, i, c if full else base, pw, q)  # full: q is the window's part of pw (no base)
    _stayed(dx, i, max(second, 1), pw, dx.winbuf[2])
    scan = not _logs_walk(dx, i, c - 1 if full else base, c, hh * ww, q[2] * q[3])
    slot = c % SYNC_LOG
    dx.lg_from[i, slot] = dx.lg_pos[i]
    dx.lg_cnt[i, slot] = c
    plain = not full and second < c  # second: the base and every neighbour's base without it, at most
    n = _outside(dx, i, c, base, full, S, P, rose, src, srcval, q_low, second, pw, win, q, plain)
    n += _inside_q(dx, i, c, base, full, scan, S, P, rose, src, srcval, q_low, second, tok, q, y, x, r_v)
    dx.lg_to[i, slot] = dx.lg_pos[i]
    dx.ntouch[0] = 0
    return hh * ww if full else n


@njit(cache=True, nogil=True)
def send(dx, i, c, t, S, scale, free, y, x, y0, x0, hh, ww, r_v):
    """Dissemination number ``c`` of robot i at step t (after its counter moved on), its deposit of
    radius ``r_v`` this turn (cells it must look at): the acks of the message (its neighbours:
    accepted in the last SYNC_NEAR steps), its base from theirs and the base without the neighbour that
    holds it (agent.vibit_sync.sync_excl, folded into the walk of the acks), the cells it carries."""
    if c > COUNTER_MAX:
        raise OverflowError("'sync': more than 2**31 - 1 disseminations of one robot (int32 counters per cell)")
    n = dx.step.shape[0]
    m, ab = 0, 0
    a, q_low, second = c, -1, c  # sync_excl's
    for k in range(n):
        if k != i and t - dx.heard[i, k] <= SYNC_NEAR:
            ps = dx.peer_step[i, k]
            tk, sk = dx.took[i, k], dx.step[i, k]
            sv = served(c, dx.peer_heard[i, k], ps, dx.lastfull[i])
            if sv:
                a, q_low, second = fold_base(a, q_low, second, ps, k)
            dx.ack_took[i, k], dx.ack_step[i, k], dx.ack_served[i, k] = tk, sk, sv
            m += 1
            d = tk - c
            ab += _uvar(k) + _uvar(2 * d if d >= 0 else -2 * d - 1) + _uvar((tk - sk + 1 if sk > 0 else 0) * 2 + sv)
        else:
            dx.ack_took[i, k] = 0
    nc = _mark_sync_events(dx, i, c, a, S, scale[0], y, x, r_v, y0, x0, hh, ww, q_low, second)
    full = whole(nc, hh * ww)
    diag = vibit_diagnosis.enabled(dx.diag)
    if full:
        a = 0
        dx.ncarried[i] = 0  # a whole window is merged and counted whole: no list
        if diag:  # the diagnosis reads each cell's last message
            dx.stamp[i, y0:y0 + hh, x0:x0 + ww] = c
    elif diag or vibit_bytes.counted(dx.wire, i, c) or dx.wire.fopt[1] > 0.0:
        _stamp(dx, i, c)  # read by the diagnosis, or by message_bytes at a byte count or a frame loss draw
    pw = dx.prevwin[i]
    pw[0], pw[1], pw[2], pw[3] = y0, x0, hh, ww
    dx.base[i] = a
    dx.echo[i] = not full and dx.echo1[0] > 0
    dx.ackbytes[i] = _uvar(0 if full else (c - a + 1) * 2 + dx.echo[i]) + _uvar(m) + ab
    if full:
        dx.lastfull[i] = c
    dx.full[i] = full
    vibit_bytes.sent(dx.wire, i, full)


@njit(cache=True, nogil=True, inline="always")
def _raise(dx, S, src, srcval, yy, xx, nv, j, tok):
    """agent.vibit_sync.merge_noting's raise of a cell, also listed once for the receiver's send."""
    S[yy, xx] = nv
    src[yy, xx] = j
    srcval[yy, xx] = nv
    if dx.seen[yy, xx] != tok:
        dx.seen[yy, xx] = tok
        k = dx.ntouch[0]
        dx.raised[k] = (yy << 16) | xx
        dx.ntouch[0] = k + 1


@njit(cache=True, nogil=True)
def _merge_window_listing(dx, S, scale, V, v_scale, y0, x0, hh, ww, psi_min, src, srcval, j, tok):
    """agent.vibit_sync.merge_noting of j's whole window, bit for bit, listing the cells it raised."""
    inv = scale[1]
    for a in range(hh):
        yy = y0 + a
        for b in range(ww):
            xx = x0 + b
            nv = incoming(V, v_scale, yy, xx, inv, psi_min)
            if nv > S[yy, xx]:
                _raise(dx, S, src, srcval, yy, xx, nv, j, tok)


@njit(cache=True, nogil=True)
def _merge_cells_listing(dx, S, scale, V, v_scale, cells, psi_min, src, srcval, j, tok):
    """agent.vibit_sync.merge_noting on the cells of j's delta, bit for bit, listing the cells it raised."""
    inv = scale[1]
    for k in range(cells.size):
        yy, xx = cells[k] >> 16, cells[k] & 0xFFFF
        nv = incoming(V, v_scale, yy, xx, inv, psi_min)
        if nv > S[yy, xx]:
            _raise(dx, S, src, srcval, yy, xx, nv, j, tok)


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
    tok = dx.token[0] + 1  # i's send this turn: the cells raised are listed for it (_mark_sync_events)
    if dx.full[j]:
        _merge_window_listing(dx, S, scale, Sj, scale_j, y0, x0, hh, ww, psi_min, dx.src[i], dx.srcval[i], j, tok)
        got = hh * ww
    else:
        got = dx.ncarried[j]
        _merge_cells_listing(dx, S, scale, Sj, scale_j, dx.carried[j, :got], psi_min, dx.src[i], dx.srcval[i], j, tok)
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
