"""The lockstep engine's byte count of ViBIT messages, common to every rule (world/vibit.py).

Bytes are counted with the wire's own encoder kernels (transport.wire_quant.code,
transport.wire_bits.log_size/delta_size, transport.wire_header.frame_bytes: the same codes, bit
streams and header sizes as ``encode``, the streams sized without being written, with the map's
walls masked and no run id), on every dissemination or on those whose hash of (seed, sender,
counter) is 0 modulo ``bytes_every``: a rule blind to the content and to the periodic full windows
(those fall on counters that are multiples of the period), so the sample is unbiased.

Totals per robot (``Wire.tot``): bytes counted (unsigned frames; a signed frame is exactly
transport.wire.SIGNED_EXTRA_BYTES longer), messages counted, full windows sent, receptions lost
(world/vibit_loss.py), frames counted, and the sum of squared bytes (the sample's spread).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pherocom.agent.jit import njit

from pherocom.transport.wire_bits import delta_size, log_size
from pherocom.transport.wire_header import SIGNED_EXTRA_BYTES, frame_bytes
from pherocom.transport.wire_quant import code, log_step

FRAME_BYTES = 100  # payload of one IEEE 802.15.4 frame, about
T_BYTES, T_COUNTED, T_FULL, T_LOST, T_FRAMES, T_SQ = range(6)
W_QBITS, W_EVERY, W_SEED, W_SIGNED = range(4)  # Wire.opt


class Wire(NamedTuple):
    """What the byte count and the frame loss keep, whatever the rule."""

    opt: np.ndarray  # int64 [qbits, bytes_every, seed, signed] (W_*)
    fopt: np.ndarray  # float64 [log step of qbits, loss per frame]
    tot: np.ndarray  # (N, 6) totals (T_*)
    nbytes: np.ndarray  # (N,) unsigned bytes of the latest message, -1 = not counted yet
    present: np.ndarray  # scratch (side, side) bool: a window's flags (also the rules' carried cells)
    grid: np.ndarray  # scratch (side, side) codes
    packbuf: np.ndarray  # scratch (2, side * side + 1) of the wire's packers (runs, residuals)


def new_wire(n: int, side: int, qbits: int, bytes_every: int, loss: float, seed: int, signed: bool) -> Wire:
    """The byte count's state for n robots whose windows are at most side x side."""
    return Wire(opt=np.array([qbits, max(1, bytes_every), seed, int(signed)], np.int64),
                fopt=np.array([log_step(qbits), float(loss)]), tot=np.zeros((n, 6), np.int64),
                nbytes=np.full(n, -1, np.int64), present=np.zeros((side, side), np.bool_),
                grid=np.zeros((side, side), np.int64),
                packbuf=np.zeros((2, side * side + 1), np.int64))


@njit(cache=True, nogil=True, inline="always")
def _mix(a, b):
    """splitmix64 of a combined with b: a well-spread 64-bit hash."""
    z = (a * np.uint64(0x9E3779B97F4A7C15) + b + np.uint64(0x632BE59BD9B4E019))
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True, nogil=True)
def hash4(seed, a, b, c):
    """A 64-bit hash of (seed, a, b, c): the draws of the byte sample and of the frame loss."""
    return _mix(_mix(_mix(np.uint64(seed), np.uint64(a)), np.uint64(b)), np.uint64(c))


@njit(cache=True, nogil=True)
def sampled(seed, sender, counter, every):
    """Is this dissemination one whose bytes are counted (blind to the content)?"""
    return every <= 1 or hash4(seed, sender, counter, 0x5A) % np.uint64(every) == 0


@njit(cache=True, nogil=True, inline="always")
def counted(wb, i, c):
    """Is robot i's message ``c`` one whose bytes are counted (count_bytes)?"""
    return sampled(wb.opt[W_SEED], i, c, wb.opt[W_EVERY])


@njit(cache=True, nogil=True)
def message_bytes(wb, j, c, S, scale0, free, my, mx, y0, x0, hh, ww, full, stamp, extra):
    """Unsigned bytes of sender j's latest message (counter c, cell (my, mx), window y0, x0, hh, ww):
    its whole window when ``full``, else the cells whose ``stamp[j]`` is c (``stamp`` None: the
    rule sends whole windows only); ``extra``: bytes before the values (CODEC_SYNC's acks)."""
    step, qmax = wb.fopt[0], (1 << wb.opt[W_QBITS]) - 1
    grid = wb.grid[:hh, :ww]
    flags = wb.present.reshape(-1)
    nf = 0
    for a in range(hh):
        for b in range(ww):
            grid[a, b] = -1
            if free[y0 + a, x0 + b]:
                if stamp is None:
                    on = True
                else:
                    on = full or stamp[j, y0 + a, x0 + b] == c
                flags[nf] = on
                nf += 1
                if on:
                    v = S[y0 + a, x0 + b] * scale0
                    grid[a, b] = code(v, step, qmax)
    runs, resid = wb.packbuf[0], wb.packbuf[1]
    used = log_size(grid, runs, resid) if full else delta_size(flags[:nf], grid, runs, resid)
    used += extra
    h, w = free.shape
    return frame_bytes(used, j, 0, c, mx, my, x0, y0, ww, hh, w, h, False)


@njit(cache=True, nogil=True)
def frames(wb, nbytes):
    """Radio frames of a message of ``nbytes`` unsigned bytes (signed when the run signs)."""
    size = nbytes + (SIGNED_EXTRA_BYTES if wb.opt[W_SIGNED] else 0)
    return (size + FRAME_BYTES - 1) // FRAME_BYTES


@njit(cache=True, nogil=True, inline="always")
def sent(wb, i, full):
    """Robot i sent a message (a whole window or not): its size is not known yet."""
    wb.tot[i, T_FULL] += full
    wb.nbytes[i] = -1


@njit(cache=True, nogil=True)
def count_bytes(wb, i, c, S, scale, free, y, x, y0, x0, hh, ww, full, stamp, extra):
    """The bytes of robot i's message ``c`` (just sent), if it is one of the sampled ones
    (``full``, ``stamp``, ``extra``: as message_bytes)."""
    if counted(wb, i, c):
        nb = message_bytes(wb, i, c, S, scale[0], free, y, x, y0, x0, hh, ww, full, stamp, extra)
        wb.nbytes[i] = nb
        wb.tot[i, T_BYTES] += nb
        wb.tot[i, T_COUNTED] += 1
        wb.tot[i, T_FRAMES] += frames(wb, nb)
        wb.tot[i, T_SQ] += nb * nb
