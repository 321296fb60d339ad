"""The bit streams of the ViBIT payload (docs/wire.md, "Payload"): the CODEC_LOG stream (runs of
code-0 cells, then LOCO-I residuals as Exp-Golomb codes) and CODEC_DELTA's positions stream, packed
and unpacked by numba kernels (a Python loop would cost ~1 ms a message). The ``*_into`` packers take
scratch arrays and allocate nothing; ``log_size`` and ``delta_size`` give the bytes they would write
without writing them (the mass engine's byte count, world/vibit_bytes.py).
"""

from __future__ import annotations

import numpy as np
from pherocom.agent.jit import njit, leading_zeros

_EG_MAX = 40  # longest Exp-Golomb prefix + order a decoder accepts (values < 2**41)

UNPACK_ERRORS = {1: "payload truncated", 2: "Exp-Golomb code too long", 3: "zero runs overrun the cells",
                  4: "code out of range", 5: "trailing bytes after the payload", 6: "non-zero padding"}


@njit(cache=True, nogil=True, inline="always")
def _predict(g, y, x, prev):
    a = g[y, x - 1] if x > 0 else -1
    b = g[y - 1, x] if y > 0 else -1
    c = g[y - 1, x - 1] if x > 0 and y > 0 else -1
    if a >= 0 and b >= 0 and c >= 0:
        lo, hi = min(a, b), max(a, b)
        return min(max(a + b - c, lo), hi)
    if a >= 0 and b >= 0:
        return (a + b) // 2
    if a >= 0:
        return a
    if b >= 0:
        return b
    if c >= 0:
        return c
    return prev


@njit(cache=True, nogil=True, inline="always")
def _log2(x):
    """floor(log2(x)) of an integer x >= 1: one leading-zero count."""
    return 63 - leading_zeros(np.uint64(x))


@njit(cache=True, nogil=True, inline="always")
def _eg_len(z, k):
    return 2 * _log2(z + (1 << k)) - k + 1


@njit(cache=True, nogil=True, inline="always")
def _put(out, pos, value, nbits):
    for i in range(nbits - 1, -1, -1):
        if (value >> i) & 1:
            out[pos >> 3] |= np.uint8(0x80 >> (pos & 7))
        pos += 1
    return pos


@njit(cache=True, nogil=True, inline="always")
def _put_eg(out, pos, z, k):
    x = z + (1 << k)
    b = _log2(x)
    pos += b - k  # the zero prefix: out is zero-initialised
    return _put(out, pos, x, b + 1)


@njit(cache=True, nogil=True, inline="always")
def _best_order(vals, n, k_max):
    """(k, bits): the Exp-Golomb order k < k_max that codes vals[:n] in the fewest bits (the
    smallest on ties), and those bits."""
    kb, best = 0, -1
    for k in range(k_max):
        if best >= 0 and n * (k + 1) > best:
            break  # every code of order k takes k + 1 bits or more: no larger k is better
        s = 0
        for i in range(n):
            s += _eg_len(vals[i], k)
        if best < 0 or s < best:
            kb, best = k, s
    return kb, best


@njit(cache=True, nogil=True, inline="always")
def _log_symbols(grid, runs, resid):
    """The CODEC_LOG stream's symbols of ``grid``: its runs (alternating zero and non-zero codes,
    zeros first) into ``runs`` and its non-zero codes' LOCO-I residuals, zigzagged, into ``resid``;
    returns (number of runs, number of residuals)."""
    h, w = grid.shape
    n = 0
    for y in range(h):
        for x in range(w):
            if grid[y, x] >= 0:
                n += 1
    runs[:n + 1] = 0
    resid[:n] = 0
    nr, nz, cur_zero, prev = 1, 0, True, 0
    for y in range(h):
        for x in range(w):
            q = grid[y, x]
            if q < 0:
                continue
            if (q == 0) != cur_zero:
                cur_zero = not cur_zero
                nr += 1
            runs[nr - 1] += 1
            if q > 0:
                r = q - _predict(grid, y, x, prev)
                resid[nz] = (r << 1) if r >= 0 else ((-r << 1) - 1)
                nz += 1
            prev = q
    if n == 0:
        nr = 0  # nothing sent (an all-wall window): the decoder reads no runs
    return nr, nz


@njit(cache=True, nogil=True)
def pack_log(grid, out):
    """Write the stream for ``grid`` (codes, -1 = not sent) into zeroed ``out``; returns bytes used."""
    return pack_log_into(grid, out, np.empty(grid.size + 1, np.int64), np.empty(grid.size + 1, np.int64))


@njit(cache=True, nogil=True)
def pack_log_into(grid, out, runs, resid):
    """``pack_log`` on scratch ``runs`` and ``resid`` (int64, at least grid.size + 1 each), which
    allocates nothing."""
    nr, nz = _log_symbols(grid, runs, resid)
    pos = _put_runs(out, 0, runs, nr)
    kv = _best_order(resid, nz, 32)[0]
    pos = _put(out, pos, kv, 5)
    for i in range(nz):
        pos = _put_eg(out, pos, resid[i], kv)
    return (pos + 7) >> 3


@njit(cache=True, nogil=True)
def _put_runs(out, pos, runs, nr):
    """An order (3 bits), then ``runs[:nr]`` (the first as is, the others minus 1: changed in place)."""
    for i in range(1, nr):
        runs[i] -= 1
    k = _best_order(runs, nr, 8)[0]
    pos = _put(out, pos, k, 3)
    for i in range(nr):
        pos = _put_eg(out, pos, runs[i], k)
    return pos


@njit(cache=True, nogil=True)
def pack_delta(flags, grid, out):
    """A CODEC_DELTA payload into zeroed ``out``: the runs of ``flags`` (carried or not, over
    the sent cells in order), then the CODEC_LOG stream of ``grid`` (-1 = not carried)."""
    m = max(flags.size, grid.size) + 1
    return pack_delta_into(flags, grid, out, np.empty(m, np.int64), np.empty(m, np.int64))


@njit(cache=True, nogil=True, inline="always")
def _flag_runs(flags, runs):
    """The runs of ``flags`` (alternating, unset first) into ``runs``; their number (0: no flags)."""
    n = flags.size
    runs[:n + 1] = 0
    nr, cur = 1, False
    for i in range(n):
        if flags[i] != cur:
            cur = not cur
            nr += 1
        runs[nr - 1] += 1
    return nr if n else 0


@njit(cache=True, nogil=True)
def pack_delta_into(flags, grid, out, runs, resid):
    """``pack_delta`` on scratch (as ``pack_log_into``; at least max(flags.size, grid.size) + 1)."""
    off = (_put_runs(out, 0, runs, _flag_runs(flags, runs)) + 7) >> 3
    return off + pack_log_into(grid, out[off:], runs, resid)


@njit(cache=True, nogil=True, inline="always")
def _runs_bits(runs, nr):
    """Bits ``_put_runs`` writes for ``runs[:nr]`` (changed in place as it changes them)."""
    for i in range(1, nr):
        runs[i] -= 1
    return 3 + _best_order(runs, nr, 8)[1]


@njit(cache=True, nogil=True)
def log_size(grid, runs, resid):
    """Bytes ``pack_log_into`` would write for ``grid``, without writing them (the mass engine's
    byte count: world/vibit_bytes.py); scratch as ``pack_log_into``'s."""
    nr, nz = _log_symbols(grid, runs, resid)
    return (_runs_bits(runs, nr) + 5 + _best_order(resid, nz, 32)[1] + 7) >> 3


@njit(cache=True, nogil=True)
def delta_size(flags, grid, runs, resid):
    """Bytes ``pack_delta_into`` would write, without writing them (as ``log_size``)."""
    return ((_runs_bits(runs, _flag_runs(flags, runs)) + 7) >> 3) + log_size(grid, runs, resid)


@njit(cache=True, nogil=True)
def _get_runs(data, pos, n, flags):
    """Read an order and runs summing to ``n`` into ``flags`` (set on the odd runs); (status, pos)."""
    k, pos = _get(data, pos, 3)
    if k < 0:
        return 1, pos
    total, i, on = 0, 0, False
    while total < n:
        z, pos = _get_eg(data, pos, k)
        if z < 0:
            return (1 if z == -1 else 2), pos
        run = z if i == 0 else z + 1
        if run > n - total:
            return 3, pos
        if on:
            flags[total:total + run] = True
        total += run
        on = not on
        i += 1
    return 0, pos


@njit(cache=True, nogil=True)
def unpack_positions(data, sent, carried):
    """The positions stream of a CODEC_DELTA payload into ``carried`` (zeroed, shape of ``sent``);
    (status, byte offset of the value stream)."""
    h, w = sent.shape
    n = 0
    for y in range(h):
        for x in range(w):
            n += sent[y, x]
    flags = np.zeros(n, np.bool_)
    status, pos = _get_runs(data, 0, n, flags)
    if status:
        return status, 0
    if pos & 7 and data[pos >> 3] & ((1 << (8 - (pos & 7))) - 1):
        return 6, 0
    j = 0
    for y in range(h):
        for x in range(w):
            if sent[y, x]:
                carried[y, x] = flags[j]
                j += 1
    return 0, (pos + 7) >> 3


@njit(cache=True, nogil=True, inline="always")
def _get(data, pos, nbits):
    """(value, new pos), or (-1, pos) when the data ends first."""
    if pos + nbits > data.size * 8:
        return -1, pos
    v = 0
    for _ in range(nbits):
        v = (v << 1) | ((data[pos >> 3] >> (7 - (pos & 7))) & 1)
        pos += 1
    return v, pos


@njit(cache=True, nogil=True, inline="always")
def _get_eg(data, pos, k):
    """(z, new pos); z = -1 truncated, -2 prefix too long."""
    total = data.size * 8
    m = 0
    while True:
        if pos >= total:
            return -1, pos
        if (data[pos >> 3] >> (7 - (pos & 7))) & 1:
            break
        m += 1
        pos += 1
        if m + k > _EG_MAX:
            return -2, pos
    x, pos = _get(data, pos, m + k + 1)
    if x < 0:
        return -1, pos
    return x - (1 << k), pos


@njit(cache=True, nogil=True)
def unpack_log(data, sent, qmax, grid):
    """Fill ``grid`` (all -1) with codes on the sent cells; returns 0 or an error number."""
    h, w = sent.shape
    n = 0
    for y in range(h):
        for x in range(w):
            if sent[y, x]:
                n += 1
    nonzero = np.zeros(n, np.bool_)  # the odd runs: zero-runs come first
    status, pos = _get_runs(data, 0, n, nonzero)
    if status:
        return status
    kv, pos = _get(data, pos, 5)
    if kv < 0:
        return 1
    j, prev = 0, 0
    for y in range(h):
        for x in range(w):
            if not sent[y, x]:
                continue
            if not nonzero[j]:
                q = 0
            else:
                z, pos = _get_eg(data, pos, kv)
                if z < 0:
                    return 1 if z == -1 else 2
                r = (z >> 1) if (z & 1) == 0 else -((z + 1) >> 1)
                q = _predict(grid, y, x, prev) + r
                if q < 1 or q > qmax:
                    return 4
            grid[y, x] = q
            prev = q
            j += 1
    if data.size - (pos >> 3) - (1 if pos & 7 else 0) > 0:
        return 5
    if pos & 7 and data[pos >> 3] & ((1 << (8 - (pos & 7))) - 1):
        return 6
    return 0
