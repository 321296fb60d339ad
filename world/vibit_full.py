"""ViBIT 'full' in the lockstep engine with its bytes and per-frame loss: every message is the
sender's whole window (the paper's rule; world/vibit.py dispatches on :class:`FullState`).
"""

from __future__ import annotations

from typing import NamedTuple

from pherocom.agent.jit import njit

from pherocom.agent.pheromone import merge_ahead, merge_window

from . import radio_link, vibit_bytes, vibit_loss
from .vibit_bytes import Wire


class FullState(NamedTuple):
    wire: Wire  # the byte count and frame loss (world/vibit_bytes.py)


def new_full_state(wire: Wire) -> FullState:
    return FullState(wire=wire)


@njit(cache=True, nogil=True)
def send(dx, i, c, t, S, scale, free, y, x, y0, x0, hh, ww, r_v):
    """Dissemination number ``c`` of robot i at step t: its whole window."""
    vibit_bytes.sent(dx.wire, i, True)


@njit(cache=True, nogil=True)
def count_bytes(dx, i, c, S, scale, free, y, x, y0, x0, hh, ww):
    vibit_bytes.count_bytes(dx.wire, i, c, S, scale, free, y, x, y0, x0, hh, ww, True, None, 0)


@njit(cache=True, nogil=True)
def receive(dx, i, j, c, t, S, scale, Sj, scale_j, free, my, mx, y0, x0, hh, ww, psi_min, rl, y, x):
    """Receiver i (on cell (y, x)) takes sender j's latest message (counter c): per-frame loss,
    the radio model ``rl`` (None: the disc), the max-merge of the window. Returns the cells
    merged, or -1 when the message was lost."""
    if vibit_loss.frame_lost(dx.wire, i, j, c, Sj, scale_j, free, my, mx, y0, x0, hh, ww, True, None, 0):
        return -1
    if rl is not None and not radio_link.passes(rl, free, i, j, c, my, mx, y, x, hh * ww):
        return -1
    merge_window(S, scale, Sj, scale_j, y0, x0, y0, x0, hh, ww, psi_min, merge_ahead(dx.wire.tot.shape[0], S))
    return hh * ww
