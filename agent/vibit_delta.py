"""ViBIT 'delta': send what is new, open loop (the sender guesses what its neighbours missed; the
baseline agent/vibit_sync.py's rule is measured against). Both engines call these kernels; the
robot process's model sends by :class:`DeltaSender`, the lockstep engine by world/vibit_delta.py.

The paper's ViBIT ('full') sends the whole window around the sender at every dissemination.
Between two of them a window changes by evaporation, which every receiver computes alike,
and by a few cells: the sender's deposit and what it merged in. A sender that keeps ``P``,
the stored values as it last sent them, knows exactly which cells rose since then
(agent/vibit_sent.py). A delta message carries the cells of its window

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

import numpy as np
from pherocom.agent.jit import njit

from .vibit import Message
from .vibit_full import FullSender
from .vibit_rule import VibitRule
from .vibit_sent import NEVER, note_rise, renormalised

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
    full = renormalised(S, P, scale0, pscale) or full
    py0, px0, phh, pww = prev[0], prev[1], prev[2], prev[3]
    n = 0
    for i in range(hh):
        yy = y0 + i
        row_in = py0 <= yy < py0 + phh
        for j in range(ww):
            xx = x0 + j
            note_rise(S, P, rose, yy, xx, c)
            new = full or not quiet and (rose[yy, xx] >= first or (phh > 0 and not (row_in and px0 <= xx < px0 + pww)))
            present[i, j] = new
            n += new
    return n


class DeltaSender(FullSender):
    """A robot's 'delta' rule (``rule``: its parameters and ablations): the stored values as last
    sent, when each cell rose, when each robot was heard, the catch-up and full windows owed."""

    def __init__(self, rule: VibitRule, me: int, S: np.ndarray, scale: np.ndarray) -> None:
        super().__init__(rule, me, S, scale)
        self.period, self.gap, self.repeat = rule.period, rule.gap, rule.repeat
        self.catch, self.enter, self.quiet = rule.catch_up, rule.enter, rule.quiet
        self.sent_S, self.sent_scale = S.copy(), scale[:1].copy()
        self.rose = np.zeros(S.shape, np.int64)
        self.heard: dict[int, int] = {}
        self.met_new = False
        self.look, self.left = 0, 0  # catch-up: messages back, for how many more messages
        self.fulls_left = 0  # full windows still owed to a new neighbour
        self.prev_window = np.zeros(4, np.int64)  # of the previous message not quiet (hh = 0: none)
        self.last_any = NEVER  # the latest step at which a message was accepted

    def accepted(self, m: Message, now: int) -> None:
        """A catch-up or a new neighbour?"""
        k = catch_up(self.heard.get(m.sender, NEVER), now, self.gap)
        k = k if self.catch else min(k, 0)
        self.met_new |= k < 0
        self.look, self.left = ask(self.look, self.left, k, self.repeat)
        self.heard[m.sender] = now
        self.last_any = now

    def message(self, c: int, cell: tuple[int, int], now: int, vals: np.ndarray,
                y0: int, x0: int, hh: int, ww: int, psi_min: float) -> Message:
        full, self.fulls_left = full_now(c, self.period, self.met_new, self.fulls_left, self.repeat)
        first = since(c, self.repeat, self.look)
        self.met_new = False
        self.look, self.left = after_send(self.look, self.left)
        present = np.empty((hh, ww), np.bool_)
        quiet = self.quiet and alone(self.last_any, now)
        n = mark_sent(self.S, self.sent_S, self.rose, c, first, self.scale[0], self.sent_scale,
                      y0, x0, hh, ww, full, present, self.prev_window, quiet)
        if n == hh * ww or not quiet:
            self.prev_window[:] = (y0, x0, hh, ww) if self.enter else 0
        if n == hh * ww:
            return Message(self.me, c, cell, x0, y0, vals)
        vals[~present] = psi_min  # cells not carried raise nothing
        return Message(self.me, c, cell, x0, y0, vals, present)
