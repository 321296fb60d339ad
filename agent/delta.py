"""ViBIT variants that send what is new (the sender's rules; both engines call them).

Two rules live here: 'sync' (the second half of this module: a delta kept exact by
acknowledgements riding on the broadcasts, the one to use) and 'delta' (below: open loop,
the sender guesses what its neighbours missed; kept as the baseline sync is measured against).

The paper's ViBIT ('full') sends the whole window around the sender at every dissemination.
Between two of them a window changes by evaporation, which every receiver computes alike,
and by a few cells: the sender's deposit and what it merged in. With lazy evaporation
(agent.pheromone) the stored value ``S`` of a cell changes only by deposit and merge, never
by evaporation, so a sender that keeps ``P``, the stored values as it last sent them, knows
exactly which cells rose since then: ``S != P``; ``rose`` keeps the counter of the message
that carried each cell's latest rise. A delta message carries the cells of its window

* that rose in the last ``repeat`` messages (default 2). In range a receiver misses at most
  one message of a sender in a row: it takes the sender's latest message once per turn, and
  in the lockstep engine's random turn order one message in four is overwritten before a
  given neighbour's turn (in the swarm, one the receiver's slower clock skips). Carried once,
  a rise is lost to those receivers for good; carried twice, it reaches every one in range;
* that rose further back on a catch-up: when this turn's aggregation accepts a robot last
  heard 3 to ``gap`` - 1 steps ago, it was out of range (or its messages were lost) and most
  likely missed mine as well, so the next ``repeat`` messages carry every cell that rose
  since (the gap plus one messages);
* that entered the window since the previous message (the sender moved): they hold what the
  sender learnt before, which its neighbours may never have had (without them a delta only
  refreshes old knowledge through full windows).

A full window goes out

* in ``repeat`` messages in a row when this turn's aggregation accepted a robot not heard for
  ``gap`` steps or more (or never): a new neighbour gets the whole picture, and so does the
  sender, since the neighbour hears it too (and sends its own);
* every ``period`` disseminations (``counter % period == 0``; 0 = never periodically, the
  default: the entering cells do the refresh, for fewer bytes);
* after the grid was renormalised (its stored values all changed; it happens once in about
  345,000 steps at beta = 0.001).

After a dissemination ``P = S`` on the window. Receivers need nothing new: a delta is a
max-merge of part of a window (the cells not carried raise nothing), and the newer-counter
rule is unchanged. A receiver that missed messages only knows less, until a catch-up or a
full window. Why these three, measured (issue 12's diagnosis, world/vibit_diagnosis.py):
after each merge of a delta, the cells a full window would still have raised, by why the
receiver lacked them; the rule of before (``repeat`` 1, no catch-up, no entering cells, a
full window every 20) left them to messages missed by turn order, to gaps, and to knowledge
the sender had long before.

>>> import numpy as np
>>> S = np.full((4, 4), 1e-5); P = S.copy(); rose = np.zeros((4, 4), np.int64)
>>> ps = np.ones(1); out = np.zeros((3, 3), np.bool_); none = np.zeros(4, np.int64)
>>> S[1, 2] = 0.5
>>> mark_sent(S, P, rose, 1, since(1, 2, 0), 1.0, ps, 0, 1, 3, 3, False, out, none), np.argwhere(out).tolist()
(1, [[1, 1]])
>>> mark_sent(S, P, rose, 2, since(2, 2, 0), 1.0, ps, 0, 1, 3, 3, False, out, none)  # repeated once
1
>>> mark_sent(S, P, rose, 3, since(3, 2, 0), 1.0, ps, 0, 1, 3, 3, False, out, none)  # nothing new since
0
>>> mark_sent(S, P, rose, 4, since(4, 2, catch_up(0, 3, 50)), 1.0, ps, 0, 1, 3, 3, False, out, none)  # catch-up
1
>>> prev = np.array([0, 1, 3, 3])  # the window moved one column left: its left column entered
>>> mark_sent(S, P, rose, 5, since(5, 2, 0), 1.0, ps, 0, 0, 3, 3, False, out, prev), np.argwhere(out[:, 0]).ravel().tolist()
(3, [0, 1, 2])
>>> catch_up(9, 10, 50), catch_up(8, 10, 50), catch_up(5, 10, 50), catch_up(NEVER, 10, 50)
(0, 0, 6, -1)
>>> wants_full(40, 20, False), wants_full(41, 20, False), wants_full(41, 20, True)
(True, False, True)
>>> full_now(7, 0, True, 0, 2), full_now(8, 0, False, 1, 2), full_now(9, 0, False, 0, 2)  # a new neighbour
((True, 1), (True, 0), (False, 0))
"""

from __future__ import annotations

from numba import njit

from .vibit_rule import DEFAULT_REPEAT, VIBIT_VARIANTS  # noqa: F401 (the rule's defaults: agent/vibit_rule.py)

NEVER = -(1 << 62)  # "last heard" of a robot never heard
ALONE_AFTER = 3  # steps without accepting any message: nobody is in range (one in range is heard every 1-2 steps)


@njit(cache=True, nogil=True, inline="always")
def wants_full(counter, period, met_new):
    """Does dissemination number ``counter`` send the whole window?"""
    return met_new or (period > 0 and counter % period == 0)


@njit(cache=True, nogil=True, inline="always")
def alone(last_any, now):
    """Nobody in range: no message accepted for ALONE_AFTER steps (``last_any``: the latest step one was)."""
    return now - last_any >= ALONE_AFTER


@njit(cache=True, nogil=True, inline="always")
def catch_up(last_heard, now, gap):
    """Messages of mine a robot heard now (last heard at ``last_heard``) probably missed and my
    next message should carry again: 0 when it was heard one or two steps ago (turn order
    alone: a robot in range misses at most one message in a row, which ``repeat`` >= 2
    covers), else the gap plus one (it was out of range or its messages were lost, so mine
    most likely were too), and -1 when it is a new neighbour (``gap`` steps or more: a full
    window)."""
    g = now - last_heard
    if g >= gap:
        return -1
    return g + 1 if g > 2 else 0


@njit(cache=True, nogil=True, inline="always")
def ask(look, left, k, repeat):
    """(look, left) after a catch-up of ``k`` messages (catch_up) was asked for: it holds for the
    next ``repeat`` messages, as a rise does, since the one that carries it can be missed too."""
    return (max(look, k), repeat) if k > 0 else (look, left)


@njit(cache=True, nogil=True, inline="always")
def after_send(look, left):
    """(look, left) for the next message: the catch-up reaches one message further back."""
    return (look + 1, left - 1) if left > 1 else (0, 0)


@njit(cache=True, nogil=True, inline="always")
def since(counter, repeat, look):
    """The first of my dissemination counters whose new cells message ``counter`` carries again:
    the last ``max(repeat, look)`` messages' (``repeat`` = 1: only the cells new now)."""
    return max(1, counter - max(repeat, look, 1) + 1)


@njit(cache=True, nogil=True)
def full_now(counter, period, met_new, fulls_left, repeat):
    """(full?, fulls still owed) for message ``counter``: a new neighbour gets ``repeat`` full windows
    in a row (a neighbour misses at most one message in a row in range), the period one."""
    full = wants_full(counter, period, met_new or fulls_left > 0)
    return full, (repeat - 1 if met_new else max(0, fulls_left - 1))


@njit(cache=True, nogil=True, inline="always")
def _note_rise(S, P, rose, yy, xx, c):
    """The stored value of a cell of message c's window; one that changed since it was last sent rose now."""
    s = S[yy, xx]
    if s != P[yy, xx]:
        rose[yy, xx] = c
        P[yy, xx] = s
    return s


@njit(cache=True, nogil=True, inline="always")
def _renormalised(S, P, scale0, pscale):
    """Was the grid renormalised since the last send (its scale grew: every stored value changed)?
    Then P becomes S everywhere and the window goes out whole."""
    grew = scale0 > pscale[0]
    if grew:
        for y in range(S.shape[0]):  # a loop: an array assignment may copy (the mass kernel allocates nothing)
            for x in range(S.shape[1]):
                P[y, x] = S[y, x]
    pscale[0] = scale0
    return grew


@njit(cache=True, nogil=True)
def mark_sent(S, P, rose, c, first, scale0, pscale, y0, x0, hh, ww, full, present, prev, quiet=False):
    """Cells of the window (y0, x0, hh, ww) message ``c`` carries, into ``present[:hh, :ww]``;
    returns their number. A cell is carried when the message is full, when it rose since it was
    last carried (``S != P``: then ``rose`` = c), when it rose in a message numbered ``first``
    or later (``rose``: the counter of the message that carried its latest rise, 0 = never), or
    when it entered the window since the previous message (``prev``: that message's window
    (y0, x0, hh, ww); hh = 0: none, or entering cells are not carried). ``quiet`` (the sender
    is alone): a delta carries nothing, the rises are only noted (a catch-up or a full window
    brings them to whoever comes; the caller keeps ``prev`` until it speaks again).
    ``P`` (the stored values as last sent) becomes ``S`` on the window; ``pscale[0]`` holds the
    grid's scale at the last send (a larger scale now = renormalised: then the whole grid is
    copied and the window goes out in full)."""
    full = _renormalised(S, P, scale0, pscale) or full
    py0, px0, phh, pww = prev[0], prev[1], prev[2], prev[3]
    n = 0
    for i in range(hh):
        yy = y0 + i
        row_in = py0 <= yy < py0 + phh
        for j in range(ww):
            xx = x0 + j
            _note_rise(S, P, rose, yy, xx, c)
            new = full or not quiet and (rose[yy, xx] >= first or (phh > 0 and not (row_in and px0 <= xx < px0 + pww)))
            present[i, j] = new
            n += new
    return n


# -- ViBIT 'sync': a delta kept exact by acknowledgements riding on the broadcasts -----------------
# A receiver i is *in step* with sender j at j's counter s when, for every cell of j's window of
# message s, i's value is at least j's (both evaporate alike, merges only raise: it stays so until
# j's value rises or the cell enters j's window). A message of j with *base* a carries every cell
# of its window that rose since message a, or has not been in j's window in every message since
# a, so a receiver in step at s >= a is in step at the new counter after merging it, exactly as
# after a full window. Every message also carries the sender's acknowledgements: for each robot
# it accepted in the last SYNC_NEAR steps, the latest counter it accepted and the counter it is
# in step at. A sender takes as base the oldest step counter among the neighbours that hear it
# (their acks say they took one of its last SYNC_HEARS messages), or a full window when one of
# them was never in step (once: not while that window is on its way, ``served``). Nobody to keep
# in step: the message carries nothing. No echo: a cell whose value came from neighbour k is not
# sent back to k (``sync_excl``); a message that leaves such cells out says so, and only the
# receivers it marks served count themselves in step after it. Measured at E4/12/552/r_t 13
# (README): the full window's task-points over 60 + 60 seeds for 159 bytes signed, 94 unsigned.

SYNC_NEAR = 3  # a robot accepted in the last 3 steps is a neighbour, and has an entry in my acks
SYNC_HEARS = 6  # a neighbour whose acks name one of my last 6 messages hears me (turn order, staleness)
SYNC_FULL_SHARE = 0.9  # a delta carrying more of the window than this goes out whole (about as many bytes, and it brings anyone in step)


@njit(cache=True, nogil=True, inline="always")
def whole(n, cells):
    """Does a 'sync' message that would carry ``n`` of its window's ``cells`` go out whole?"""
    return n == cells or n > SYNC_FULL_SHARE * cells


@njit(cache=True, nogil=True, inline="always")
def hears(c, heard):
    """Does a neighbour whose acks say it took my counter ``heard`` (0 = none) hear my message ``c``?"""
    return heard > 0 and heard >= c - SYNC_HEARS


@njit(cache=True, nogil=True, inline="always")
def served(c, heard, step, lastfull):
    """Does my message ``c`` serve a neighbour (its acks: it took my counter ``heard``, it is in
    step at my ``step``)? Only if it hears me, and not while my latest full window (counter
    ``lastfull``) is on its way to a neighbour never in step: its ack is older than that window
    (a second full window would only repeat the first; if it missed it, its next ack says so)."""
    return hears(c, heard) and not (step <= 0 and heard < lastfull)


@njit(cache=True, nogil=True)
def sync_base(c, peer_heard, peer_step, lastfull):
    """Base of my message ``c`` from my neighbours' acks (``peer_heard[k]``: my latest counter
    neighbour k took, 0 = none; ``peer_step[k]``: my counter it is in step at, 0 = never) among
    those it serves (``served``; ``lastfull``: the counter of my latest full window, -1 = always
    send one to a neighbour never in step): 0 = a full window, ``c`` = nobody to serve (the
    message carries nothing)."""
    a = c
    for k in range(peer_heard.size):
        if not served(c, peer_heard[k], peer_step[k], lastfull):
            continue  # it does not hear me (or my full window is on its way): nothing to keep in step
        if peer_step[k] <= 0:
            return 0
        a = min(a, peer_step[k])
    return a


@njit(cache=True, nogil=True)
def sync_excl(c, peer_heard, peer_step, lastfull, out):
    """``out[k]``: the base my message ``c`` would have without neighbour k (``c``: nobody else
    needs anything). A cell whose value came from k in a merge (and has not changed since) needs
    this base only: k has it already (it told me), so it is not sent back to k. Such a message
    is complete only for the neighbours it serves (those that hear me, marked in its acks): it
    says so (``echo``), and a receiver it does not serve is not in step after it."""
    low, q_low, second = c, -1, c  # the smallest step counter below c among those served, whose, and the next
    for q in range(peer_heard.size):  # one pass (min without k = the smallest, or the second for its owner)
        if not served(c, peer_heard[q], peer_step[q], lastfull):
            continue
        v = peer_step[q]
        if v < low:
            low, q_low, second = v, q, low
        elif v < second:
            second = v
    for k in range(peer_heard.size):
        out[k] = second if k == q_low else low


@njit(cache=True, nogil=True)
def merge_noting(S, scale, V, v_scale, y0, x0, vy0, vx0, hh, ww, psi_min, src, srcval, j):
    """agent.pheromone.merge_window's max-merge, bit for bit, that also notes the cells it raised:
    ``src`` = sender j, ``srcval`` = the stored value it set (the cell's value came from j while
    the two stay equal)."""
    inv = scale[1]
    for i in range(hh):
        for q in range(ww):
            v = V[vy0 + i, vx0 + q] * v_scale
            nv = v * inv if v > psi_min else 0.0
            if nv > S[y0 + i, x0 + q]:
                S[y0 + i, x0 + q] = nv
                src[y0 + i, x0 + q] = j
                srcval[y0 + i, x0 + q] = nv


@njit(cache=True, nogil=True, inline="always")
def in_step_after(base, full, step, echo, served):
    """A receiver in step at ``step`` (0 = never) that merged a message of base ``base`` (``echo``:
    it left out cells that came from a neighbour; ``served``: its acks mark this receiver as one
    that hears the sender): is it in step now?"""
    return full or (0 < base <= step and (served or not echo))


@njit(cache=True, nogil=True, inline="always")
def _slot_of(ids, k):
    """The index q with ids[q] == k in ascending unique ``ids`` (-1: none); O(1) when ids[k] == k."""
    if k < ids.size and ids[k] == k:
        return k
    lo, hi = 0, ids.size
    while lo < hi:
        mid = (lo + hi) // 2
        if ids[mid] < k:
            lo = mid + 1
        else:
            hi = mid
    return lo if lo < ids.size and ids[lo] == k else -1


@njit(cache=True, nogil=True, inline="always")
def sync_cell(S, P, rose, inwin, c, base, full, yy, xx, entering, src, srcval, ids, excl, echo):
    """mark_sync's rule on one cell of the window (``entering``: not in the previous message's
    window): notes a rise and the start of its stay, and says whether message ``c`` of base
    ``base`` carries it. A cell whose value came from neighbour ``ids[q]`` needs only base
    ``excl[q]`` (no echo; ``echo[0]`` counts the cells left out so)."""
    s = _note_rise(S, P, rose, yy, xx, c)
    if entering:
        inwin[yy, xx] = c
    r, e = rose[yy, xx], inwin[yy, xx]
    new = full or r > base or e > base
    k = src[yy, xx]
    if new and not full and k >= 0 and srcval[yy, xx] == s:
        q = _slot_of(ids, k)
        if q >= 0 and r <= excl[q] and e <= excl[q]:
            new = False
            echo[0] += 1
    return new


@njit(cache=True, nogil=True)
def mark_sync(S, P, rose, inwin, c, base, scale0, pscale, y0, x0, hh, ww, present, prev, src, srcval, ids, excl,
              echo):
    """Cells of the window (y0, x0, hh, ww) message ``c`` of base ``base`` carries, into
    ``present[:hh, :ww]``; returns their number (base 0: all). ``rose`` as mark_sent's; ``inwin``:
    the counter of the message from which each cell has been in every window (``prev``: the
    previous message's window, hh = 0 none). A cell whose value came from neighbour ``ids[q]``
    (``src``/``srcval``, merge_noting; ``ids`` ascending, each once) needs only base ``excl[q]``
    (sync_excl): no echo; ``echo[0]`` counts the cells left out so. A renormalised grid sends
    the whole window. (The lockstep kernel visits only the cells that can change or be carried,
    with the same sync_cell: world/vibit_sync.py.)"""
    full = base <= 0
    full = _renormalised(S, P, scale0, pscale) or full
    py0, px0, phh, pww = prev[0], prev[1], prev[2], prev[3]
    n = 0
    echo[0] = 0
    for i in range(hh):
        yy = y0 + i
        row_in = py0 <= yy < py0 + phh
        for j in range(ww):
            xx = x0 + j
            new = sync_cell(S, P, rose, inwin, c, base, full, yy, xx, not (row_in and px0 <= xx < px0 + pww),
                            src, srcval, ids, excl, echo)
            present[i, j] = new
            n += new
    return n
