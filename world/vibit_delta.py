"""ViBIT 'delta' in the lockstep engine (the sender's rule of agent/vibit_delta.py), with its bytes and
per-frame loss; world/vibit.py dispatches on :class:`DeltaState`.

A message carries the cells that are new: ``carried[j]`` lists the cells of ``j``'s latest
message, which a receiver merges; ``stamp[j]`` holds the counter of the message that last carried
each cell, for the byte count; the sender's grid does not change between its turns, so the
values are the message's. The helpers on carried cells (:func:`note_carried`,
:func:`frame_cells`) serve 'sync' too (world/vibit_sync.py).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pherocom.agent.jit import njit

from pherocom.agent.vibit_delta import after_send, alone, ask, catch_up, full_now, mark_sent, since
from pherocom.agent.vibit_sent import NEVER
from pherocom.agent.pheromone import merge_ahead, merge_window

from . import radio_link, vibit_bytes, vibit_diagnosis, vibit_loss
from .vibit_bytes import Wire
from .vibit_diagnosis import Diagnosis

O_PERIOD, O_GAP, O_REPEAT, O_CATCH, O_ENTER, O_QUIET = range(6)  # DeltaState.opt
PACK_MAX = (1 << 15) - 1  # cells in lists are packed y << 16 | x (sync's log ring: int32): rows and columns up to this


class DeltaState(NamedTuple):
    wire: Wire  # the byte count and frame loss (world/vibit_bytes.py); its ``present`` is the send's scratch
    diag: Diagnosis  # opt-in (world/vibit_diagnosis.py)
    opt: np.ndarray  # int64 options (O_*)
    P: np.ndarray  # (N, H, W) stored values as last sent
    pscale: np.ndarray  # (N, 1) each grid's scale at its last send
    stamp: np.ndarray  # (N, H, W) counter of the message that last carried each cell
    rose: np.ndarray  # (N, H, W) counter of the message that carried each cell's latest rise
    look: np.ndarray  # (N, 2) messages back the next one carries again, and for how many (agent.vibit_delta.ask)
    lastfull: np.ndarray  # (N,) counter of the latest full window
    prevwin: np.ndarray  # (N, 4) window of each robot's previous message that was not quiet
    lastany: np.ndarray  # (N,) latest step at which each robot accepted a message
    fleft: np.ndarray  # (N,) full windows still to send for a new neighbour
    carried: np.ndarray  # (N, window) the cells each latest delta carries, packed (y << 16 | x: no division)
    ncarried: np.ndarray  # (N,) their number
    full: np.ndarray  # (N,) the latest message is a whole window
    heard: np.ndarray  # (N, N) step at which i last accepted j (NEVER = not yet)
    met: np.ndarray  # (N,) this turn's aggregation accepted a new neighbour


def new_delta_state(wire: Wire, diag: Diagnosis, n: int, shape: tuple[int, int], side: int, period: int, gap: int,
                    psi_min: float, repeat: int, catch: bool, enter: bool, quiet: bool) -> DeltaState:
    """The rule's state before the first step (P: the grids' initial psi_min, as lockstep.new_state's)."""
    g = (n, *shape)
    return DeltaState(
        wire=wire, diag=diag,
        opt=np.array([period, gap, repeat, int(catch), int(enter), int(quiet)], np.int64),
        P=np.full(g, psi_min), pscale=np.ones((n, 1)), stamp=np.zeros(g, np.int64), rose=np.zeros(g, np.int64),
        look=np.zeros((n, 2), np.int64), lastfull=np.zeros(n, np.int64), prevwin=np.zeros((n, 4), np.int64),
        lastany=np.full(n, NEVER, np.int64), fleft=np.zeros(n, np.int64),
        carried=np.zeros((n, side * side), np.int64), ncarried=np.zeros(n, np.int64), full=np.ones(n, np.bool_),
        heard=np.full((n, n), NEVER, np.int64), met=np.zeros(n, np.bool_))


@njit(cache=True, nogil=True)
def note_carried(stamp, carried, c, pres, y0, x0, hh, ww):
    """A robot's message c carries the cells ``pres`` of its window: their ``stamp`` and packed cells
    (y << 16 | x, into its ``carried`` list). Returns their number."""
    k = 0
    for a in range(hh):
        for b in range(ww):
            if pres[a, b]:
                stamp[y0 + a, x0 + b] = c
                carried[k] = ((y0 + a) << 16) | (x0 + b)
                k += 1
    return k


@njit(cache=True, nogil=True)
def frame_cells(full, carried, free, hh, ww):
    """Cells of a sender's latest message on the wire: its whole window (``full``), or the free cells
    its delta carries (``carried``, packed: the wire sends no wall cell of a delta, as
    vibit_bytes.message_bytes counts)."""
    if full:
        return hh * ww
    k = 0
    for p in range(carried.size):
        k += free[carried[p] >> 16, carried[p] & 0xFFFF]
    return k


@njit(cache=True, nogil=True, inline="always")
def incoming(V, v_scale, yy, xx, inv, psi_min):
    """A sender's cell as the receiver stores it (agent.pheromone.merge_window's arithmetic)."""
    v = V[yy, xx] * v_scale
    return v * inv if v > psi_min else 0.0


@njit(cache=True, nogil=True)
def merge_cells(S, scale, Sj, scale_j, cells, psi_min):
    """Max-merge of the cells (packed y << 16 | x) of j's latest delta, as agent.pheromone.merge_window
    does on them."""
    inv = scale[1]
    for k in range(cells.size):
        yy, xx = cells[k] >> 16, cells[k] & 0xFFFF
        nv = incoming(Sj, scale_j, yy, xx, inv, psi_min)
        if nv > S[yy, xx]:
            S[yy, xx] = nv
    return cells.size


@njit(cache=True, nogil=True)
def send(dx, i, c, t, S, scale, free, y, x, y0, x0, hh, ww, r_v):
    """Dissemination number ``c`` of robot i at step t (after its counter moved on)."""
    o = dx.opt
    full, dx.fleft[i] = full_now(c, o[O_PERIOD], dx.met[i], dx.fleft[i], o[O_REPEAT])
    first = since(c, o[O_REPEAT], dx.look[i, 0])
    dx.met[i] = False
    dx.look[i, 0], dx.look[i, 1] = after_send(dx.look[i, 0], dx.look[i, 1])
    pres = dx.wire.present[:hh, :ww]
    pw = dx.prevwin[i]
    if not o[O_ENTER]:
        pw[2] = 0
    quiet = o[O_QUIET] and alone(dx.lastany[i], t)
    n = mark_sent(S, dx.P[i], dx.rose[i], c, first, scale[0], dx.pscale[i], y0, x0, hh, ww, full, pres, pw, quiet)
    full = n == hh * ww
    if full or not quiet:
        pw[0], pw[1], pw[2], pw[3] = y0, x0, hh, ww
    dx.ncarried[i] = note_carried(dx.stamp[i], dx.carried[i], c, pres, y0, x0, hh, ww)
    if full:
        dx.lastfull[i] = c
    dx.full[i] = full
    vibit_bytes.sent(dx.wire, i, full)


@njit(cache=True, nogil=True)
def message_bytes(dx, j, c, S, scale0, free, my, mx, y0, x0, hh, ww):
    """Unsigned bytes of sender j's latest message (vibit_bytes.message_bytes on this rule's cells)."""
    return vibit_bytes.message_bytes(dx.wire, j, c, S, scale0, free, my, mx, y0, x0, hh, ww, dx.full[j], dx.stamp, 0)


@njit(cache=True, nogil=True)
def count_bytes(dx, i, c, S, scale, free, y, x, y0, x0, hh, ww):
    vibit_bytes.count_bytes(dx.wire, i, c, S, scale, free, y, x, y0, x0, hh, ww, dx.full[i], dx.stamp, 0)


@njit(cache=True, nogil=True)
def receive(dx, i, j, c, t, S, scale, Sj, scale_j, free, my, mx, y0, x0, hh, ww, psi_min, rl, y, x):
    """Receiver i (on cell (y, x)) takes sender j's latest message (counter c) that the aggregation
    rule accepted: per-frame loss, the radio model ``rl`` (world/radio_link.py, on the cells the
    frame carries; None: the disc), the new-neighbour bookkeeping, the max-merge of the cells it
    carries. Returns the cells merged, or -1 when the message was lost."""
    if vibit_loss.frame_lost(dx.wire, i, j, c, Sj, scale_j, free, my, mx, y0, x0, hh, ww, dx.full[j], dx.stamp, 0):
        return -1
    carried = dx.carried[j, :dx.ncarried[j]]
    if rl is not None and not radio_link.passes(rl, free, i, j, c, my, mx, y, x,
                                                frame_cells(dx.full[j], carried, free, hh, ww)):
        return -1
    o = dx.opt
    k = catch_up(dx.heard[i, j], t, o[O_GAP])
    if not o[O_CATCH]:
        k = min(k, 0)
    if k < 0:
        dx.met[i] = True
    dx.look[i, 0], dx.look[i, 1] = ask(dx.look[i, 0], dx.look[i, 1], k, o[O_REPEAT])
    dx.heard[i, j] = t
    dx.lastany[i] = t
    if dx.full[j]:
        merge_window(S, scale, Sj, scale_j, y0, x0, y0, x0, hh, ww, psi_min, merge_ahead(dx.wire.tot.shape[0], S))
        got = hh * ww
    else:
        got = merge_cells(S, scale, Sj, scale_j, carried, psi_min)
    if vibit_diagnosis.enabled(dx.diag):
        vibit_diagnosis.diagnose(dx.diag, i, j, c, S, scale, Sj, scale_j, free, y0, x0, hh, ww, psi_min, dx.stamp[j],
                                 dx.lastfull[j], False, False)
    return got
