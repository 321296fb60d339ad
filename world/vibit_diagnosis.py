"""The diagnosis of the 'delta' and 'sync' rules in the lockstep engine (opt-in: ``--diagnose``).

Per receiver, the cells a full window would have raised after a delta's merge, by why the
receiver lacked them (the message that last carried the cell: D_ORDER one missed message, D_GAP
several, D_TAKEN one it accepted, D_OLD 64 or more messages before its latest; D_NEW: i had not
heard j in the last 64 messages, a new contact: j's message is a delta when j has heard i), and
their sums of ln(v_j / v_i). 'sync' counts D_TAKEN when i is in step with j after the merge (the
rule's invariant: never), else D_GAP.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pherocom.agent.jit import njit

D_RX, D_ORDER, D_GAP, D_TAKEN, D_OLD, D_NEW = range(6)
D_LOG, D_FULL = 6, 11  # D_LOG + k - 1: the log sums of category k; D_FULL: carried last by a full window


class Diagnosis(NamedTuple):
    last: np.ndarray  # (N, N) last counter of j that i accepted ((0, 0) when off)
    hist: np.ndarray  # (N, N) uint64: bit k = i accepted j's counter last - k
    dg: np.ndarray  # (N, 12) float64 totals (D_*)


def new_diagnosis(n: int, on: bool) -> Diagnosis:
    nn = (n, n) if on else (0, 0)
    return Diagnosis(last=np.zeros(nn, np.int64), hist=np.zeros(nn, np.uint64), dg=np.zeros((n, 12)))


@njit(cache=True, nogil=True, inline="always")
def enabled(dg):
    return dg.last.shape[0] > 0


@njit(cache=True, nogil=True)
def diagnose(dgs, i, j, c, S, scale, Sj, scale_j, free, y0, x0, hh, ww, psi_min, stamp_j, lastfull_j, sync, in_step):
    """After i merged j's message c: the cells of j's window a full window would still raise at i,
    by the message of j that last carried them (``stamp_j``; missed by turn order / out of range,
    accepted, old). ``sync``: the rule is 'sync' and ``in_step`` says whether i is in step with j."""
    last, hist = dgs.last[i, j], dgs.hist[i, j]
    dg = dgs.dg[i]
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
            cp = stamp_j[yy, xx]  # the last message of j that carried the cell
            if cp == c:  # carried now (a rounding difference)
                continue
            if sync:  # in step (must not happen: the rule's invariant) or not yet
                k = D_TAKEN if in_step else D_GAP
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
            dg[D_FULL] += cp == lastfull_j
    d = c - last
    dgs.hist[i, j] = ((hist << np.uint64(d)) if d < 64 else np.uint64(0)) | np.uint64(1)
    dgs.last[i, j] = c
