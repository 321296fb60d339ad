"""A drain's ViBIT frames in one compiled call: every header read and judged at once, the values of
the frames that are kept decoded straight into their arrays (transport/link.py's receive path).

:func:`scan` reads the frames of one contiguous buffer (one row each of ``COLUMNS``), with the
same verdict as :func:`transport.wire.decode_header` for every frame in the forms the encoder
writes: the header in msgpack's forms, every field and limit the wire format states. A frame in
a legal form this reader does not take (a non-ASCII run id) gets ``FALLBACK`` and goes through
``decode_header``: never a different verdict, at worst a slower one. It then applies the checks
that need no state (own frame, the key's sender, run, map, range, window) in the receiver's order.

:func:`values_into` decodes a CODEC_LOG or CODEC_DELTA stream (a CODEC_SYNC frame's after its
acknowledgements) into the message's arrays, with the dequantised values of a table that numpy's
``dequantise`` computed, so the values are those of :func:`transport.wire.decode` to the bit.

>>> import numpy as np
>>> from pherocom.agent.vibit import Message
>>> from pherocom.transport.wire import encode
>>> free = np.ones((10, 10), bool)
>>> bufs = [encode(Message(1, 7, (3, 3), 1, 1, np.full((5, 5), 0.5)), free, run="r1"), b"junk"]
>>> rows = scan_joined(bufs, my_id=0, keys=[1, 1], run="r1", shape=free.shape, truth=[None, None],
...                    my_cell=(4, 4), reach=(2, 0, 1.0, 2.0))[0]
>>> rows[:, VERDICT].tolist(), rows[0, [SENDER, COUNTER, CX, CY, X0, W]].tolist()
([0, 1], [1, 7, 3, 3, 1, 5])
"""

from __future__ import annotations

import functools
import math

import numpy as np
from pherocom.agent.jit import njit

from pherocom.agent.params import PSI_MIN
from pherocom.agent.vibit import Message

from .wire_bits import UNPACK_ERRORS, unpack_log, unpack_positions
from .wire_codecs import unpack_acks
from .wire_header import (CODEC_DELTA, CODEC_F32, CODEC_SYNC, MAX_CELLS, MAX_EPOCH, MAX_MESSAGE_BYTES, MAX_RUN_CHARS,
                          SIGNATURE_BYTES, WIRE_VERSION, WireError)
from .wire_quant import QBITS_MAX, QBITS_MIN, dequantise

# a row's columns (offsets are from the frame's first byte; -1 = nil)
(VERDICT, CODEC, QBITS, MASKED, SENDER, EPOCH, COUNTER, CX, CY, X0, Y0, W, H, MAP_W, MAP_H, RUN_OFF, RUN_LEN,
 PAY_OFF, PAY_LEN, SIGNED_LEN, SIG_OFF, NBYTES, IN_RANGE, FITS, START) = range(25)
COLUMNS = 25
# verdicts, in the order the receiver judges (transport/link.py's module doc)
PASS, MALFORMED, OWN, UNAUTHENTICATED, FOREIGN, FALLBACK = range(6)
METRIC_CODES = {"cells": 0, "metres": 1}
TABLE_QBITS_MAX = 16  # a dequantisation table of 2**16 values (512 KB); above it, the Python decoder


@njit(cache=True, nogil=True, inline="always")
def _int(d, p, end):
    """(value, next) of a msgpack int at ``p``; value -1 for anything but a non-negative int64."""
    if p >= end:
        return -1, p
    b = d[p]
    if b <= 0x7F:
        return np.int64(b), p + 1
    if b >= 0xE0:
        return -1, p + 1  # a negative fixint: no field may be negative
    if 0xCC <= b <= 0xD3:
        k = 1 << ((b - 0xCC) & 3)  # 1, 2, 4, 8 bytes
        if p + 1 + k > end:
            return -1, p
        if b >= 0xD0 and d[p + 1] >= 0x80:
            return -1, p  # a negative intN
        if k == 8 and d[p + 1] >= 0x80:
            return -1, p  # a uint64 >= 2**63: above every field's limit
        v = np.int64(0)
        for j in range(k):
            v = (v << 8) | np.int64(d[p + 1 + j])
        return v, p + 1 + k
    return -1, p


@njit(cache=True, nogil=True, inline="always")
def _len_of(d, p, end, fix_lo, fix_hi, op8):
    """(length, offset of the data) of a str (``fix_lo..fix_hi``, ``op8`` = 0xd9) or bin
    (no fix form, ``op8`` = 0xc4) at ``p``; (-1, p) if it is none or runs past ``end``."""
    if p >= end:
        return -1, p
    b = d[p]
    if fix_lo <= b <= fix_hi:
        n, q = np.int64(b - fix_lo), p + 1
    elif op8 <= b <= op8 + 2:
        k = 1 << (b - op8)
        if p + 1 + k > end:
            return -1, p
        n = np.int64(0)
        for j in range(k):
            n = (n << 8) | np.int64(d[p + 1 + j])
        q = p + 1 + k
    else:
        return -1, p
    if q + n > end:
        return -1, p
    return n, q


@njit(cache=True, nogil=True)
def _parse(d, p, end, max_bytes, row):
    """One frame ``d[p:end]`` into ``row`` (its fields, VERDICT PASS, MALFORMED or FALLBACK)."""
    row[VERDICT] = MALFORMED
    n = end - p
    row[NBYTES] = n
    if n > max_bytes or n < 3:
        return
    if d[p] == 0xDC and d[p + 1] == 0 and d[p + 2] == 19:
        q = p + 3
    elif d[p] == 0xDD and n >= 5 and d[p + 1] == 0 and d[p + 2] == 0 and d[p + 3] == 0 and d[p + 4] == 19:
        q = p + 5
    else:
        return  # not an array of 19 items: wrong shape or garbage
    k, s = _len_of(d, q, end, 0xA0, 0xBF, 0xD9)  # the magic
    if k != 2 or d[s] != 0x50 or d[s + 1] != 0x56:
        return
    q = s + 2
    vals = np.empty(15, np.int64)
    for i in range(15):
        if i == 3:  # masked: a bool
            if q >= end or (d[q] != 0xC2 and d[q] != 0xC3):
                return
            vals[i] = d[q] - 0xC2
            q += 1
            continue
        v, q = _int(d, q, end)
        if v < 0:
            return
        vals[i] = v
    (version, codec, qbits, masked, sender, epoch, counter, cx, cy, x0, y0, w, h, mw, mh) = (
        vals[0], vals[1], vals[2], vals[3], vals[4], vals[5], vals[6], vals[7], vals[8], vals[9],
        vals[10], vals[11], vals[12], vals[13], vals[14])
    if q >= end:
        return
    if d[q] == 0xC0:
        row[RUN_OFF], row[RUN_LEN] = -1, 0
        q += 1
    else:
        k, s = _len_of(d, q, end, 0xA0, 0xBF, 0xD9)
        if k < 0 or k > 4 * MAX_RUN_CHARS:
            return
        for j in range(s, s + k):
            if d[j] >= 0x80:
                row[VERDICT] = FALLBACK  # UTF-8 beyond ASCII: decode_header counts its characters
                return
        if k > MAX_RUN_CHARS:
            return
        row[RUN_OFF], row[RUN_LEN] = s - p, k
        q = s + k
    k, s = _len_of(d, q, end, 0x100, 0x100, 0xC4)  # the payload: bin only
    if k < 0:
        return
    row[PAY_OFF], row[PAY_LEN] = s - p, k
    q = s + k
    if q == end - 1 and d[q] == 0xC0:
        row[SIG_OFF], row[SIGNED_LEN] = -1, n - 1
    elif q == end - 2 - SIGNATURE_BYTES and d[q] == 0xC4 and d[q + 1] == SIGNATURE_BYTES:
        row[SIG_OFF], row[SIGNED_LEN] = q + 2 - p, q - p
    else:
        return  # another signature form, or bytes after the last item
    if not _fields_ok(version, codec, qbits, masked, sender, epoch, cx, cy, x0, y0, w, h, mw, mh):
        return
    row[CODEC], row[QBITS], row[MASKED], row[SENDER], row[EPOCH], row[COUNTER] = codec, qbits, masked, sender, epoch, counter
    row[CX], row[CY], row[X0], row[Y0], row[W], row[H], row[MAP_W], row[MAP_H] = cx, cy, x0, y0, w, h, mw, mh
    row[VERDICT] = PASS


@njit(cache=True, nogil=True, inline="always")
def _fields_ok(version, codec, qbits, masked, sender, epoch, cx, cy, x0, y0, w, h, mw, mh):
    """transport.wire_header.check_header_fields on non-negative int64s (the counter is < 2**63 by type)."""
    if version != WIRE_VERSION or not (CODEC_F32 <= codec <= CODEC_SYNC):
        return False
    if codec != CODEC_F32 and not QBITS_MIN <= qbits <= QBITS_MAX:
        return False
    if codec == CODEC_F32 and qbits != 0:
        return False
    if sender >= 1 << 31 or epoch > MAX_EPOCH:
        return False
    if w < 1 or h < 1 or w > MAX_CELLS or h > MAX_CELLS or w * h > MAX_CELLS:
        return False
    if mw > 0 and mh > 0 and (mw > MAX_CELLS or mh > MAX_CELLS or mw * mh > MAX_CELLS):
        return False
    if mw != 0 or mh != 0:
        if mw < 1 or mh < 1 or x0 > mw - w or y0 > mh - h:
            return False
    if cx < x0 or cx - x0 >= w or cy < y0 or cy - y0 >= h:
        return False
    return not (masked and mw == 0 and mh == 0)


@njit(cache=True, nogil=True)
def judge(row, my_id, key, run_ok, map_h, map_w, truth_x, truth_y, mx, my, radius, metric, cell_size, limit):
    """The stateless checks of a parsed frame, in the receiver's order: its VERDICT becomes OWN,
    UNAUTHENTICATED or FOREIGN, or stays PASS with IN_RANGE (judged on the sender's true cell when
    ``truth_x >= 0``) and FITS (the window within r_t of the stated cell) set."""
    sender = row[SENDER]
    if key < 0 and sender == my_id:
        row[VERDICT] = OWN
        return
    if key >= 0 and sender != key:
        row[VERDICT] = UNAUTHENTICATED
        return
    if not run_ok or not ((row[MAP_H] == 0 and row[MAP_W] == 0) or (row[MAP_H] == map_h and row[MAP_W] == map_w)):
        row[VERDICT] = FOREIGN
        return
    sx, sy = (truth_x, truth_y) if truth_x >= 0 else (float(row[CX]), float(row[CY]))
    dx, dy = sx - mx, sy - my
    if radius <= 0:
        reach = False
    elif metric == 0:
        reach = max(abs(dx), abs(dy)) <= radius
    else:
        reach = math.hypot(dx, dy) * cell_size <= limit
    row[IN_RANGE] = reach
    r = radius
    if r >= max(map_h, map_w):
        row[FITS] = True
    else:
        cx, cy, x0, y0 = row[CX], row[CY], row[X0], row[Y0]
        row[FITS] = cx - r <= x0 and x0 + row[W] <= cx + r + 1 and cy - r <= y0 and y0 + row[H] <= cy + r + 1


@njit(cache=True, nogil=True)
def _scan(d, lens, meta, tids, tcells, max_bytes, my_id, run, has_run, map_h, map_w, mx, my, radius, metric,
          cell_size, limit, out):
    """Every frame of ``d`` (``lens`` bytes each, back to back); ``meta``: key sender (-1: none) and
    the sender's true cell (-1: none) per frame, the cell filled in from the table ``tids`` and
    ``tcells`` (x, y) when it lists the key's robot."""
    for i in range(lens.size if tids.size else 0):
        for j in range(tids.size):
            if meta[i, 0] >= 0 and tids[j] == meta[i, 0]:
                meta[i, 1], meta[i, 2] = tcells[j, 0], tcells[j, 1]
                break
    start = 0
    for i in range(lens.size):
        row = out[i]
        end = start + lens[i]
        row[START] = start
        key = np.int64(meta[i, 0])
        if key >= 0 and key == my_id:
            row[VERDICT] = OWN  # our own key: not even parsed (zenoh delivers a session's own puts)
            start = end
            continue
        _parse(d, start, end, max_bytes, row)
        if row[VERDICT] == PASS:
            run_ok = True
            if has_run:
                off, n = row[RUN_OFF], row[RUN_LEN]
                run_ok = off >= 0 and n == run.size
                if run_ok:
                    for j in range(n):
                        if d[start + off + j] != run[j]:
                            run_ok = False
                            break
            judge(row, my_id, key, run_ok, map_h, map_w, meta[i, 1], meta[i, 2], mx, my, radius, metric, cell_size,
                  limit)
        start = end


@functools.lru_cache(maxsize=8)
def _run_bytes(run: str | None) -> np.ndarray:
    return np.frombuffer(run.encode(), np.uint8) if run is not None else np.zeros(0, np.uint8)


_NO_TABLE = (np.zeros(0, np.int64), np.zeros((0, 2), np.int64))


def scan_joined(bufs, *, my_id, keys, run, shape, truth, my_cell, reach, max_bytes=MAX_MESSAGE_BYTES
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows (one per buffer, ``COLUMNS`` wide) of ``bufs``, the buffer they were joined into (row
    START: each frame's first byte in it) and each frame's (key sender, true x, true y) (-1: none).
    ``keys``: the key's robot id per buffer (None: not known); ``truth``: the sender's true cell
    (x, y) per buffer, or None, or a table ``(ids, cells)`` of int64 arrays (every robot's true cell),
    looked up by key; ``reach``: transport.link.RadioRange.reach(), (radius, metric code, cell size,
    metres limit)."""
    n = len(bufs)
    lens = np.array([len(b) for b in bufs], np.int64)
    table = truth if isinstance(truth, tuple) else _NO_TABLE
    if table is truth:
        meta = np.array([(-1 if k is None else k, -1, -1) for k in keys], np.float64).reshape(n, 3)
    else:
        meta = np.array([(-1 if k is None else k, -1 if t is None else t[0], -1 if t is None else t[1])
                         for k, t in zip(keys, truth)], np.float64).reshape(n, 3)
    data = np.frombuffer(b"".join(bufs), np.uint8)
    out = np.zeros((n, COLUMNS), np.int64)
    _scan(data, lens, meta, table[0], table[1], max_bytes, my_id, _run_bytes(run), run is not None, shape[0],
          shape[1], float(my_cell[0]), float(my_cell[1]), *reach, out)
    return out, data, meta


def compiled_codec(row: np.ndarray) -> bool:
    """Whether :func:`decode_frame` decodes this row's codec (the log-quantised ones, up to 16 bits)."""
    return row[CODEC] != CODEC_F32 and row[QBITS] <= TABLE_QBITS_MAX


def decode_frame(data: np.ndarray, row, free: np.ndarray) -> Message:
    """The message of a frame :func:`scan_joined` passed (in ``data``; ``row``: its row, as a list or an
    array), as transport.wire.decode gives it for the receiver's map ``free``; WireError as it raises one."""
    r = row.tolist() if isinstance(row, np.ndarray) else row
    counter, x0, y0, w, h, qbits, codec = r[COUNTER], r[X0], r[Y0], r[W], r[H], r[QBITS], r[CODEC]
    p = r[START] + r[PAY_OFF]
    payload = data[p:p + r[PAY_LEN]]
    acks, base, echo = None, 0, False
    if codec == CODEC_SYNC:
        base, echo, acks, off = unpack_acks(payload, counter)
        payload = payload[off:]
    delta = codec == CODEC_DELTA or (codec == CODEC_SYNC and base > 0)
    values, carried = np.empty((h, w)), np.zeros((h, w), np.bool_)
    status = values_into(payload, delta, qbits, r[MASKED] != 0, x0, y0, w, h, free, table(qbits), PSI_MIN,
                         values, carried)
    if status:
        raise WireError(UNPACK_ERRORS.get(status, "window outside our map"))
    return Message(r[SENDER], counter, (r[CX], r[CY]), x0, y0, values, carried if delta else None, acks, base, echo)


_TABLES: dict[int, np.ndarray] = {}


def table(qbits: int) -> np.ndarray:
    """Every code's value as :func:`transport.wire.dequantise` gives it (numpy's exp, not libm's)."""
    t = _TABLES.get(qbits)
    if t is None:
        t = _TABLES[qbits] = dequantise(np.arange(1 << qbits), qbits)
    return t


@njit(cache=True, nogil=True)
def values_into(payload, delta, qbits, masked, x0, y0, w, h, free, tab, psi_min, values, carried):
    """A CODEC_LOG (``delta`` False) or CODEC_DELTA stream into ``values`` (h, w) and ``carried``
    (h, w, all False); 0, or the error number of transport.wire_bits.UNPACK_ERRORS (7: window outside
    our map)."""
    if x0 > free.shape[1] - w or y0 > free.shape[0] - h:  # no overflow: x0 may be near 2**63
        return 7
    sent = np.ones((h, w), np.bool_)
    if masked:
        sent[:, :] = free[y0:y0 + h, x0:x0 + w]
    if delta:
        status, off = unpack_positions(payload, sent, carried)
        if status:
            return status
        payload = payload[off:]
    else:
        carried[:, :] = sent
    grid = np.full((h, w), -1, np.int64)
    status = unpack_log(payload, carried, (1 << qbits) - 1, grid)
    if status:
        return status
    for y in range(h):
        for x in range(w):
            values[y, x] = tab[grid[y, x]] if carried[y, x] and free[y0 + y, x0 + x] else psi_min
    return 0
