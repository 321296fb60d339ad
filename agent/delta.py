"""ViBIT 'delta': a sender sends what is new (the sender's rule; both engines call it).

The paper's ViBIT ('full') sends the whole window around the sender at every dissemination.
Between two of them a window changes by evaporation, which every receiver computes alike,
and by a few cells: the sender's deposit and what it merged in. With lazy evaporation
(agent.pheromone) the stored value ``S`` of a cell changes only by deposit and merge, never
by evaporation, so a sender that keeps ``P``, the stored values as it last sent them, knows
exactly which cells rose since then: ``S != P``. A delta message carries those cells of its
window. A full window still goes out

* every ``period`` disseminations (``counter % period == 0``; 0 = never periodically),
* when this turn's aggregation accepted a message from a robot not heard for ``gap`` steps
  or more (or never): a new neighbour gets the whole picture at once, and so does the
  sender, since the neighbour hears it too,
* after the grid was renormalised (its stored values all changed; it happens once in about
  345,000 steps at beta = 0.001).

After a dissemination ``P = S`` on the window (the cells not sent were equal already).
Receivers need nothing new: a delta is a max-merge of part of a window (the cells not
carried raise nothing), and the newer-counter rule is unchanged. A receiver that missed
messages only knows less, until the next full window.

>>> import numpy as np
>>> S = np.full((4, 4), 1e-5); P = S.copy(); ps = np.ones(1); out = np.zeros((3, 3), np.bool_)
>>> S[1, 2] = 0.5
>>> mark_sent(S, P, 1.0, ps, 0, 1, 3, 3, False, out), np.argwhere(out).tolist()
(1, [[1, 1]])
>>> mark_sent(S, P, 1.0, ps, 0, 1, 3, 3, False, out)    # nothing new since
0
>>> wants_full(40, 20, False), wants_full(41, 20, False), wants_full(41, 20, True)
(True, False, True)
"""

from __future__ import annotations

from numba import njit

VIBIT_VARIANTS = ("full", "delta")
DEFAULT_PERIOD = 20  # disseminations between two periodic full windows
DEFAULT_GAP = 50  # steps without hearing a robot before it counts as a new neighbour
NEVER = -(1 << 62)  # "last heard" of a robot never heard


@njit(cache=True, nogil=True, inline="always")
def wants_full(counter, period, met_new):
    """Does dissemination number ``counter`` send the whole window?"""
    return met_new or (period > 0 and counter % period == 0)


@njit(cache=True, nogil=True, inline="always")
def is_new_neighbour(last_heard, now, gap):
    """A robot last heard at step ``last_heard`` (NEVER: not yet) is new at step ``now``."""
    return now - last_heard >= gap


@njit(cache=True, nogil=True)
def mark_sent(S, P, scale0, pscale, y0, x0, hh, ww, full, present):
    """Cells of the window (y0, x0, hh, ww) the message carries, into ``present[:hh, :ww]``;
    returns their number. ``P`` (the stored values as last sent) becomes ``S`` on the window;
    ``pscale[0]`` holds the grid's scale at the last send (a larger scale now = renormalised:
    then the whole grid is copied and the window goes out in full)."""
    if scale0 > pscale[0]:
        P[:, :] = S
        full = True
    pscale[0] = scale0
    n = 0
    for i in range(hh):
        for j in range(ww):
            s = S[y0 + i, x0 + j]
            new = full or s != P[y0 + i, x0 + j]
            present[i, j] = new
            P[y0 + i, x0 + j] = s
            n += new
    return n
