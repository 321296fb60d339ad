"""ViBIT 'sync': a delta kept exact by acknowledgements riding on the broadcasts (the rule to use;
agent/vibit_delta.py is the open-loop baseline). Both engines call these kernels; the robot
process's model sends by :class:`SyncSender`, the lockstep engine by world/vibit_sync.py.

A receiver i is *in step* with sender j at j's counter s when, for every cell of j's window of
message s, i's value is at least j's (both evaporate alike, merges only raise: it stays so until
j's value rises or the cell enters j's window). A message of j with *base* a carries every cell
of its window that rose since message a, or has not been in j's window in every message since
a, so a receiver in step at s >= a is in step at the new counter after merging it, exactly as
after a full window. Every message also carries the sender's acknowledgements: for each robot
it accepted in the last SYNC_NEAR steps, the latest counter it accepted and the counter it is
in step at. A sender takes as base the oldest step counter among the neighbours that hear it
(their acks say they took one of its last SYNC_HEARS messages), or a full window when one of
them was never in step (once: not while that window is on its way, ``served``). Nobody to keep
in step: the message carries nothing. No echo: a cell whose value came from neighbour k is not
sent back to k (``sync_excl``: without k the base is one of two values); a message that leaves
such cells out says so, and only the receivers it marks served count themselves in step after it. Measured at E4/12/552/r_t 13
(README): the full window's task-points over 60 + 60 seeds for 159 bytes signed, 94 unsigned.

>>> import numpy as np
>>> sync_base(10, np.array([9, 8]), np.array([7, 5]), 0)  # both hear me: the older step
5
>>> sync_base(10, np.array([9, 2]), np.array([7, 5]), 0)  # the second's ack is too old: it does not hear me
7
>>> sync_base(10, np.array([9]), np.array([0]), 0), sync_base(10, np.array([8]), np.array([0]), 9)  # never in step
(0, 10)
>>> sync_excl(10, np.array([9, 8]), np.array([7, 5]), 0)  # base 5, neighbour 1's; without it: 7
(5, 1, 7)
>>> sync_excl(10, np.array([9, 8]), np.array([5, 5]), 0), sync_excl(10, np.array([9]), np.array([7]), 0)  # a tie; alone
((5, 0, 5), (7, 0, 10))
"""

from __future__ import annotations

import numpy as np
from pherocom.agent.jit import njit

from .vibit import Message
from .vibit_full import FullSender
from .vibit_rule import VibitRule
from .vibit_sent import note_rise, renormalised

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


@njit(cache=True, nogil=True, inline="always")
def fold_base(low, q_low, second, v, q):
    """Neighbour q, in step at ``v``, into (the smallest step counter so far, whose, the next)."""
    if v < low:
        return v, q, low
    if v < second:
        return low, q_low, v
    return low, q_low, second


@njit(cache=True, nogil=True)
def sync_excl(c, peer_heard, peer_step, lastfull):
    """(base, q, second) of my message ``c`` from my neighbours' acks (``peer_heard[k]``: my latest
    counter neighbour k took, 0 = none; ``peer_step[k]``: my counter it is in step at, 0 = never)
    among those it serves (``served``; ``lastfull``: the counter of my latest full window, -1 =
    always send one to a neighbour never in step). ``base``: 0 = a full window, ``c`` = nobody to
    serve (the message carries nothing). Without neighbour k the base would be ``second`` for
    ``k == q`` (the one in step at the smallest counter, alone; -1 = none) and ``base`` for every
    other: the only two values there are. A cell whose value came from q in a merge (and has not
    changed since) needs base ``second`` only: q has it already (it told me), so it is not sent
    back to q (no echo; no other neighbour's cell can be left out, its base being the message's).
    Such a message is complete only for the neighbours it serves (those that hear me, marked in
    its acks): it says so (``echo``), and a receiver it does not serve is not in step after it."""
    low, q_low, second = c, -1, c
    for q in range(peer_heard.size):
        if served(c, peer_heard[q], peer_step[q], lastfull):
            low, q_low, second = fold_base(low, q_low, second, peer_step[q], q)
    return low, q_low, second


@njit(cache=True, nogil=True)
def sync_base(c, peer_heard, peer_step, lastfull):
    """The base of my message ``c`` (sync_excl's first value): 0 = a full window, ``c`` = nobody
    to serve."""
    return sync_excl(c, peer_heard, peer_step, lastfull)[0]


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
def sync_carries(r, e, c, base, full, S, src, srcval, yy, xx, q, second, echo):
    """Does message ``c`` of base ``base`` carry cell (yy, xx) of the stored values ``S``, that rose at
    message ``r`` and has been in every window since message ``e`` (``c``: it enters now)? Not when
    its value came from neighbour ``q`` (``src``, and ``srcval`` is still the value q's merge set)
    whose base ``second`` (sync_excl) is not older than the rise and the stay (no echo; ``echo[0]``
    counts them). The grids are read only when the answer depends on them."""
    new = full or r > base or e > base
    if (new and not full and q >= 0 and r <= second and e <= second and src[yy, xx] == q
            and srcval[yy, xx] == S[yy, xx]):
        new = False
        echo[0] += 1
    return new


@njit(cache=True, nogil=True, inline="always")
def sync_cell(S, P, rose, inwin, c, base, full, yy, xx, entering, src, srcval, q, second, echo):
    """mark_sync's rule on one cell of the window (``entering``: not in the previous message's
    window): notes a rise and the start of its stay, and says whether message ``c`` of base
    ``base`` carries it (sync_carries)."""
    note_rise(S, P, rose, yy, xx, c)
    if entering:
        inwin[yy, xx] = c
    return sync_carries(rose[yy, xx], inwin[yy, xx], c, base, full, S, src, srcval, yy, xx, q, second, echo)


@njit(cache=True, nogil=True)
def mark_sync(S, P, rose, inwin, c, base, scale0, pscale, y0, x0, hh, ww, present, prev, src, srcval, q, second,
              echo):
    """Cells of the window (y0, x0, hh, ww) message ``c`` of base ``base`` carries, into
    ``present[:hh, :ww]``; returns their number (base 0: all). ``rose`` as mark_sent's; ``inwin``:
    the counter of the message from which each cell has been in every window (``prev``: the
    previous message's window, hh = 0 none). A cell whose value came from neighbour ``q``
    (``src``/``srcval``, merge_noting) needs only base ``second`` (sync_excl): no echo; ``echo[0]``
    counts the cells left out so. A renormalised grid sends
    the whole window. (The lockstep kernel visits only the cells that can change or be carried, and
    decides each with the same sync_carries: world/vibit_sync.py.)"""
    full = base <= 0
    full = renormalised(S, P, scale0, pscale) or full
    py0, px0, phh, pww = prev[0], prev[1], prev[2], prev[3]
    n = 0
    echo[0] = 0
    for i in range(hh):
        yy = y0 + i
        row_in = py0 <= yy < py0 + phh
        for j in range(ww):
            xx = x0 + j
            new = sync_cell(S, P, rose, inwin, c, base, full, yy, xx, not (row_in and px0 <= xx < px0 + pww),
                            src, srcval, q, second, echo)
            present[i, j] = new
            n += new
    return n


class SyncSender(FullSender):
    """A robot's 'sync' rule, as the kernel's world/vibit_sync.py keeps it: the stored values as
    last sent, rises, window stretches, whose merge set each cell, and the acks of its neighbours."""

    def __init__(self, rule: VibitRule, me: int, S: np.ndarray, scale: np.ndarray) -> None:
        super().__init__(rule, me, S, scale)
        self.sent_S, self.sent_scale = S.copy(), scale[:1].copy()
        self.rose = np.zeros(S.shape, np.int64)
        self.inwin = np.zeros(S.shape, np.int64)
        self.prev_window = np.zeros(4, np.int64)
        self.lastfull = 0  # the counter of my latest full window
        self.src = np.full(S.shape, -1, np.int64)  # whose merge set each cell (merge_noting)
        self.srcval = np.zeros(S.shape)
        self.heard: dict[int, int] = {}  # robot -> step at which it was last accepted
        self.took: dict[int, int] = {}  # robot -> its latest counter accepted
        self.in_step: dict[int, int] = {}  # robot -> its counter this robot is in step at
        self.peer: dict[int, tuple[int, int]] = {}  # robot -> (my latest counter it took, my counter it is in step at)

    def accepted(self, m: Message, now: int) -> None:
        """In step with m's sender after merging m? and what m's acks say of this robot."""
        j = m.sender
        self.heard[j] = now
        took, step, served_me = next(((t, s, v) for r, t, s, v in (m.acks or ()) if r == self.me), (0, 0, False))
        if in_step_after(m.base, m.present is None, self.in_step.get(j, 0), m.echo, served_me):
            self.in_step[j] = m.counter
        self.took[j] = m.counter
        self.peer[j] = (took, step)

    def merge(self, m: Message, vals: np.ndarray, y0: int, x0: int, hh: int, ww: int, psi_min: float) -> None:
        """The max-merge, noting the cells m's sender raised (merge_noting)."""
        merge_noting(self.S, self.scale, vals, 1.0, y0, x0, y0 - m.y0, x0 - m.x0, hh, ww, psi_min,
                     self.src, self.srcval, m.sender)

    def message(self, c: int, cell: tuple[int, int], now: int, vals: np.ndarray,
                y0: int, x0: int, hh: int, ww: int, psi_min: float) -> Message:
        """With acks for the robots accepted lately, and its base from theirs."""
        near = sorted(k for k, s in self.heard.items() if now - s <= SYNC_NEAR)
        peer = np.array([self.peer.get(k, (0, 0)) for k in near], np.int64).reshape(-1, 2)
        ph, ps = peer[:, 0].copy(), peer[:, 1].copy()
        base, q, second = sync_excl(c, ph, ps, self.lastfull)
        present = np.empty((hh, ww), np.bool_)
        echo = np.zeros(1, np.int64)
        n = mark_sync(self.S, self.sent_S, self.rose, self.inwin, c, base, self.scale[0], self.sent_scale,
                      y0, x0, hh, ww, present, self.prev_window, self.src, self.srcval, near[q] if q >= 0 else -1,
                      second, echo)
        self.prev_window[:] = (y0, x0, hh, ww)
        acks = tuple((k, self.took[k], self.in_step.get(k, 0), bool(served(c, h, s, self.lastfull)))
                     for k, h, s in zip(near, ph, ps))
        if whole(n, hh * ww):
            self.lastfull = c
            return Message(self.me, c, cell, x0, y0, vals, None, acks, 0)
        vals[~present] = psi_min
        return Message(self.me, c, cell, x0, y0, vals, present, acks, base, bool(echo[0]))
