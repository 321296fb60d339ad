"""The lockstep engine's ViBIT variants, bytes and per-frame loss (opt-in: ``advance(..., dx)``).

Without ``dx`` the engine runs the paper's path unchanged. With a :class:`DeltaState` it also

* runs the sender's rule of the chosen variant (agent.delta): 'full' sends the whole window
  as today; 'delta' sends the cells that are new (``stamp[j]`` holds the counter of the
  message that last carried each cell, so a receiver merges exactly the cells of ``j``'s
  latest message: ``stamp == counter``; the sender's grid does not change between its turns,
  so the values are the message's);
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

from pherocom.agent.delta import NEVER, is_new_neighbour, mark_sent, wants_full
from pherocom.agent.pheromone import merge_window
from pherocom.transport.wire import PSI_MIN, SIGNED_EXTRA_BYTES, _code, _pack_delta, _pack_log, frame_bytes, log_step

FRAME_BYTES = 100  # payload of one IEEE 802.15.4 frame, about
MODE_FULL, MODE_DELTA = 0, 1
T_BYTES, T_COUNTED, T_FULL, T_LOST, T_FRAMES, T_SQ = range(6)
# opt: the integer options
O_MODE, O_PERIOD, O_GAP, O_QBITS, O_EVERY, O_SEED, O_SIGNED = range(7)


class DeltaState(NamedTuple):
    P: np.ndarray  # (N, H, W) stored values as last sent ('delta'; else (0, 0, 0))
    pscale: np.ndarray  # (N, 1) each grid's scale at its last send
    stamp: np.ndarray  # (N, H, W) counter of the message that last carried each cell ('delta')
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


def new_delta_state(n: int, shape: tuple[int, int], radius: int, variant: str, period: int, gap: int,
                    qbits: int, bytes_every: int, loss: float, seed: int, signed: bool = True,
                    psi_min: float = PSI_MIN) -> DeltaState:
    """The variant's state before the first step (P: the grids' initial psi_min, as new_state's)."""
    h, w = shape
    side = min(2 * radius + 1, max(h, w))
    d = variant == "delta"
    g = (n, h, w) if d else (0, 0, 0)
    opt = np.array([MODE_DELTA if d else MODE_FULL, period, gap, qbits, max(1, bytes_every), seed, int(signed)],
                   np.int64)
    return DeltaState(
        P=np.full(g, psi_min), pscale=np.ones((n, 1)), stamp=np.zeros(g, np.int64), full=np.ones(n, np.bool_),
        heard=np.full((n, n) if d else (0, 0), NEVER, np.int64), met=np.zeros(n, np.bool_),
        nbytes=np.full(n, -1, np.int64), opt=opt, fopt=np.array([log_step(qbits), float(loss)]),
        tot=np.zeros((n, 6), np.int64), present=np.zeros((side, side), np.bool_),
        grid=np.zeros((side, side), np.int64), out=np.zeros(16 * side * side + 64, np.uint8))


def delta_bytes(n: int, shape: tuple[int, int], variant: str) -> int:
    """Bytes the variant's state adds to a run (grids P and stamp, the n x n 'heard' table)."""
    h, w = shape
    return (n * h * w * 16 + n * n * 8) if variant == "delta" else 0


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
                    grid[a, b] = _code(v, step, qmax)
    out = dx.out
    out[:] = 0
    used = _pack_log(grid, out) if full else _pack_delta(flags[:nf], grid, out)
    h, w = free.shape
    return frame_bytes(used, j, 0, c, mx, my, x0, y0, ww, hh, w, h, False)


@njit(cache=True, nogil=True)
def _frames(dx, nbytes):
    size = nbytes + (SIGNED_EXTRA_BYTES if dx.opt[O_SIGNED] else 0)
    return (size + FRAME_BYTES - 1) // FRAME_BYTES


@njit(cache=True, nogil=True)
def send(dx, i, c, t, S, scale, free, y, x, y0, x0, hh, ww):
    """Dissemination number ``c`` of robot i at step t (after its counter moved on)."""
    full = True
    if dx.opt[O_MODE] == MODE_DELTA:
        full = wants_full(c, dx.opt[O_PERIOD], dx.met[i])
        dx.met[i] = False
        pres = dx.present[:hh, :ww]
        n = mark_sent(S, dx.P[i], scale[0], dx.pscale[i], y0, x0, hh, ww, full, pres)
        full = n == hh * ww
        if not full:
            st = dx.stamp[i]
            for a in range(hh):
                for b in range(ww):
                    if pres[a, b]:
                        st[y0 + a, x0 + b] = c
    dx.full[i] = full
    dx.tot[i, T_FULL] += full
    dx.nbytes[i] = -1
    if sampled(dx.opt[O_SEED], i, c, dx.opt[O_EVERY]):
        nb = message_bytes(dx, i, c, S, scale[0], free, y, x, y0, x0, hh, ww)
        dx.nbytes[i] = nb
        dx.tot[i, T_BYTES] += nb
        dx.tot[i, T_COUNTED] += 1
        dx.tot[i, T_FRAMES] += _frames(dx, nb)
        dx.tot[i, T_SQ] += nb * nb


@njit(cache=True, nogil=True)
def receive(dx, i, j, c, t, S, scale, Sj, scale_j, free, my, mx, y0, x0, hh, ww, psi_min):
    """Receiver i takes sender j's latest message (counter c) that the aggregation rule accepted:
    per-frame loss, the new-neighbour bookkeeping, the max-merge of the cells it carries.
    Returns the cells merged, or -1 when the message was lost."""
    if dx.fopt[1] > 0.0:
        if dx.nbytes[j] < 0:  # not counted at its send: size it now (its grid is as it sent it)
            dx.nbytes[j] = message_bytes(dx, j, c, Sj, scale_j, free, my, mx, y0, x0, hh, ww)
        if lost(dx.opt[O_SEED], j, c, i, _frames(dx, dx.nbytes[j]), dx.fopt[1]):
            dx.tot[i, T_LOST] += 1
            return -1
    if dx.opt[O_MODE] != MODE_DELTA:
        merge_window(S, scale, Sj, scale_j, y0, x0, y0, x0, hh, ww, psi_min)
        return hh * ww
    dx.met[i] |= is_new_neighbour(dx.heard[i, j], t, dx.opt[O_GAP])
    dx.heard[i, j] = t
    return _merge(S, scale, Sj, scale_j, dx.stamp, j, c, dx.full[j], y0, x0, hh, ww, psi_min)


@njit(cache=True, nogil=True)
def _merge(S, scale, Sj, scale_j, stamp, j, c, full, y0, x0, hh, ww, psi_min):
    """Max-merge of j's window cells (all, or those stamped with counter c), as merge_window does."""
    inv = scale[1]
    n = 0
    for a in range(hh):
        for b in range(ww):
            yy, xx = y0 + a, x0 + b
            if full or stamp[j, yy, xx] == c:
                v = Sj[yy, xx] * scale_j
                nv = v * inv if v > psi_min else 0.0
                if nv > S[yy, xx]:
                    S[yy, xx] = nv
                n += 1
    return n
