"""Per-frame loss of ViBIT messages in the lockstep engine, common to every rule (world/vibit.py).

Messages are lost per 100-byte radio frame (IEEE 802.15.4 carries about 100 bytes): a message of
k frames reaches a receiver with probability (1 - loss)**k, decided by a hash of (seed, sender,
counter, receiver), so a message the channel offers twice to the same receiver is lost both
times, as one lost radio reception would be.
"""

from __future__ import annotations

import numpy as np
from pherocom.agent.jit import njit

from .vibit_bytes import T_LOST, W_SEED, frames, hash4, message_bytes


@njit(cache=True, nogil=True)
def lost(seed, sender, counter, receiver, frames, loss):
    """Is a message of ``frames`` frames lost on the way to ``receiver``?"""
    if loss <= 0.0:
        return False
    u = (hash4(seed, sender, counter, receiver + 1) >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    return u >= (1.0 - loss) ** frames


@njit(cache=True, nogil=True, inline="always")
def frame_lost(wb, i, j, c, Sj, scale_j, free, my, mx, y0, x0, hh, ww, full, stamp, extra):
    """Is sender j's latest message (counter c; ``full``, ``stamp``, ``extra`` as
    vibit_bytes.message_bytes) lost on its way to receiver i? Counts the loss. Inlined: without loss
    it is one test in the rule's receive, as before the rules had modules of their own."""
    if wb.fopt[1] <= 0.0:
        return False
    if wb.nbytes[j] < 0:  # not counted at its send: size it now (its grid is as it sent it)
        wb.nbytes[j] = message_bytes(wb, j, c, Sj, scale_j, free, my, mx, y0, x0, hh, ww, full, stamp, extra)
    if lost(wb.opt[W_SEED], j, c, i, frames(wb, wb.nbytes[j]), wb.fopt[1]):
        wb.tot[i, T_LOST] += 1
        return True
    return False
