"""Encoding and decoding whole ViBIT messages (docs/wire.md): :func:`encode` and :func:`decode` over
the header (wire_header), the quantisation (wire_quant) and the bit streams (wire_bits), and the
acknowledgement block of CODEC_SYNC frames.
"""

from __future__ import annotations

import msgpack
import numpy as np
from pherocom.agent.jit import njit

from pherocom.agent.params import PSI_MAX, PSI_MIN
from pherocom.agent.vibit import Message

from .wire_bits import UNPACK_ERRORS, pack_delta, pack_log, unpack_log, unpack_positions
from .wire_header import (CODEC_DELTA, CODEC_F32, CODEC_LOG, CODEC_SYNC, MAX_ACKS, MAX_MESSAGE_BYTES, SIG_PREFIX,
                          SIGNATURE_BYTES, WIRE_MAGIC, WIRE_VERSION, Header, WireError, byte_view, check_header_fields,
                          decode_header, sent_mask)
from .wire_quant import DEFAULT_QBITS, code, dequantise, log_step


def encode(msg: Message, free: np.ndarray | None = None, run: str | None = None, *,
           codec: int = CODEC_LOG, qbits: int = DEFAULT_QBITS,
           shape: tuple[int, int] | None = None, epoch: int = 0, signer=None) -> bytes:
    """One message as bytes; with ``free`` (the map's free mask) walls are not sent.

    ``shape`` (H, W) states the map size when ``free`` is not given. ``signer`` (a
    transport.auth.Signer of the message's sender, or anything with ``robot_id`` and
    ``sign(bytes) -> 64 bytes``) signs the frame; None sends it unsigned.
    """
    vals = np.asarray(msg.values, dtype=np.float64)
    if vals.ndim != 2 or vals.size == 0:
        raise WireError(f"values must be a non-empty 2-D array, got shape {vals.shape}")
    h, w = vals.shape
    if free is not None:
        free = np.asarray(free, dtype=np.bool_)
        if free.ndim != 2:
            raise WireError("free mask must be 2-D")
        shape = free.shape
    H, W = (int(shape[0]), int(shape[1])) if shape is not None else (0, 0)
    delta = msg.present is not None
    if (delta or msg.acks is not None) and codec != CODEC_LOG:
        raise WireError("a delta or sync message is log-quantised: codec must be CODEC_LOG")
    acks = b"" if msg.acks is None else pack_acks(msg)
    codec = CODEC_SYNC if msg.acks is not None else CODEC_DELTA if delta else codec
    header = [WIRE_MAGIC, WIRE_VERSION, int(codec), int(qbits) if codec != CODEC_F32 else 0,
              free is not None, int(msg.sender), int(epoch), int(msg.counter), int(msg.cell[0]),
              int(msg.cell[1]), int(msg.x0), int(msg.y0), w, h, W, H, run]
    check_header_fields(header)  # the sender's own bugs get the same reasons as a receiver's
    if signer is not None and signer.robot_id != msg.sender:
        raise WireError(f"robot {signer.robot_id}'s key cannot sign robot {msg.sender}'s message")
    sent = sent_mask(free, msg.x0, msg.y0, w, h)
    if codec == CODEC_F32:
        _check_values(vals)
        v = np.clip(vals, PSI_MIN, PSI_MAX)
        f = v[sent].astype(np.float32)
        f = np.where(f.astype(np.float64) > v[sent], np.nextafter(f, np.float32(0)), f)  # toward zero
        payload = f.astype("<f4").tobytes()
    else:
        present = sent
        if delta:
            present = np.asarray(msg.present, dtype=np.bool_)
            if present.shape != vals.shape:
                raise WireError(f"present mask of shape {present.shape}, values {vals.shape}")
        out = np.zeros(16 * vals.size + 32, np.uint8)  # > the 106-bit worst case per cell
        used = _pack_values(vals, sent, present, delta, log_step(qbits), (1 << qbits) - 1, out)
        if used < 0:
            _check_values(vals)  # names the problem
            raise WireError("values must be finite and in [0, psi_max]")
        payload = acks + out[:used].tobytes()
    buf = msgpack.packb(header + [payload, None], use_bin_type=True)
    if signer is not None:  # the trailing nil becomes the signature of everything before it
        body = buf[:-1]
        sig = signer.sign(body)
        if type(sig) is not bytes or len(sig) != SIGNATURE_BYTES:
            raise WireError(f"a signature must be {SIGNATURE_BYTES} bytes")
        buf = body + SIG_PREFIX + sig
    if len(buf) > MAX_MESSAGE_BYTES:
        raise WireError(f"message of {len(buf)} bytes exceeds MAX_MESSAGE_BYTES={MAX_MESSAGE_BYTES}")
    return buf


def _check_values(vals: np.ndarray) -> None:
    if not np.all(np.isfinite(vals)) or vals.min() < 0:
        raise WireError("values must be finite and >= 0")
    if vals.max() > PSI_MAX * (1 + 1e-6):
        raise WireError(f"values above psi_max={PSI_MAX}")


@njit(cache=True, nogil=True)
def _pack_values(vals, sent, present, delta, step, qmax, out):
    """The CODEC_LOG (or, ``delta``, CODEC_DELTA over ``present``) stream of ``vals`` into zeroed
    ``out``: bytes used, or -1 when a value is not finite, negative or above psi_max (one pass, as
    :func:`_check_values`, :func:`quantise` and :func:`pack_log` or :func:`pack_delta` do in turn)."""
    h, w = vals.shape
    top = PSI_MAX * (1 + 1e-6)
    n = 0
    for y in range(h):
        for x in range(w):
            v = vals[y, x]
            if not (0.0 <= v <= top):  # NaN fails too; +-inf are outside
                return -1
            n += sent[y, x]
    grid = np.empty((h, w), np.int64)
    flags = np.zeros(n, np.bool_)
    j = 0
    for y in range(h):
        for x in range(w):
            s = sent[y, x]
            c = s and (not delta or present[y, x])
            grid[y, x] = code(vals[y, x], step, qmax) if c else -1
            if s:
                flags[j] = present[y, x]
                j += 1
    return pack_delta(flags, grid, out) if delta else pack_log(grid, out)



def _uvar(out: bytearray, v: int) -> None:
    while v >= 0x80:
        out.append((v & 0x7F) | 0x80)
        v >>= 7
    out.append(v)


def _get_uvar(data, pos: int) -> tuple[int, int]:
    """An unsigned LEB128 varint at ``pos`` (at most 9 bytes, no redundant zero byte); (value, next pos)."""
    v = shift = 0
    for k in range(9):
        if pos + k >= len(data):
            raise WireError("acks truncated")
        b = int(data[pos + k])
        v |= (b & 0x7F) << shift
        shift += 7
        if b < 0x80:
            if b == 0 and k > 0:
                raise WireError("acks: varint not in its shortest form")
            return v, pos + k + 1
    raise WireError("acks: varint too long")


def pack_acks(msg: Message) -> bytes:
    """The CODEC_SYNC block before the values: base, then the acknowledgements (module doc)."""
    c, base = int(msg.counter), int(msg.base)
    if (base == 0) != (msg.present is None) or not 0 <= base <= c:
        raise WireError(f"sync base {base}: 0 with a whole window, else 1..counter with some cells")
    if len(msg.acks) > MAX_ACKS:
        raise WireError(f"more than {MAX_ACKS} acks")
    out = bytearray()
    _uvar(out, ((c - base + 1) << 1 | bool(msg.echo)) if base else 0)
    _uvar(out, len(msg.acks))
    last = -1
    for rid, took, step, served in msg.acks:
        rid, took, step = int(rid), int(took), int(step)
        if not (last < rid < 1 << 31) or not 1 <= took < 1 << 63 or not 0 <= step <= took:
            raise WireError(f"bad ack ({rid}, {took}, {step}): ids ascending, 1 <= took, 0 <= step <= took")
        last = rid
        d = took - c
        _uvar(out, rid)
        _uvar(out, 2 * d if d >= 0 else -2 * d - 1)
        _uvar(out, (took - step + 1 if step else 0) << 1 | bool(served))
    return bytes(out)


def unpack_acks(data, counter: int) -> tuple[int, bool, tuple[tuple[int, int, int, bool], ...], int]:
    """(base, echo, acks, payload offset after them) of a CODEC_SYNC payload."""
    code, pos = _get_uvar(data, 0)
    if code and not 1 <= code >> 1 <= counter:
        raise WireError("sync base outside 1..counter")
    base, echo = (counter - (code >> 1) + 1, bool(code & 1)) if code else (0, False)
    m, pos = _get_uvar(data, pos)
    if m > MAX_ACKS:
        raise WireError(f"more than {MAX_ACKS} acks")
    acks, last = [], -1
    for _ in range(m):
        rid, pos = _get_uvar(data, pos)
        z, pos = _get_uvar(data, pos)
        s, pos = _get_uvar(data, pos)
        took = counter + (z >> 1 if not z & 1 else -((z + 1) >> 1))
        if not last < rid < 1 << 31 or not 1 <= took < 1 << 63 or s >> 1 > took:
            raise WireError("bad ack (ids ascending, counters in range)")
        last = rid
        acks.append((rid, took, took - (s >> 1) + 1 if s >> 1 else 0, bool(s & 1)))
    return base, echo, tuple(acks), pos


def decode(buf: bytes, free: np.ndarray | None = None, header: Header | None = None) -> Message:
    """The message with float64 (h, w) true concentrations; walls are psi_min.

    ``header`` (from :func:`decode_header` on the same ``buf``) skips re-parsing.
    """
    hd = header if header is not None else decode_header(buf)
    data = byte_view(buf)
    if len(data) != hd.nbytes:
        raise WireError("header does not belong to this buffer")
    payload = np.frombuffer(data, np.uint8, hd.payload_len, hd.signed_len - hd.payload_len)
    if free is not None:
        free = np.asarray(free, dtype=np.bool_)
        if free.ndim != 2:
            raise WireError("free mask must be 2-D")
        if hd.map_shape != (0, 0) and hd.map_shape != free.shape:
            raise WireError(f"map shape {hd.map_shape} differs from ours {free.shape}")
        if hd.x0 + hd.w > free.shape[1] or hd.y0 + hd.h > free.shape[0]:
            raise WireError("window outside our map")
    elif hd.masked:
        raise WireError("message omits walls: decoding needs the map's free mask")
    sent = sent_mask(free if hd.masked else None, hd.x0, hd.y0, hd.w, hd.h)
    n = int(sent.sum())
    if hd.codec == CODEC_F32:
        if payload.size != 4 * n:
            raise WireError(f"float32 payload of {payload.size} bytes, expected {4 * n}")
        v = payload.view("<f4").astype(np.float64)
        if not np.all(np.isfinite(v)) or (v.size and (v.min() < 0 or v.max() > PSI_MAX * (1 + 1e-6))):
            raise WireError("values must be finite and in [0, psi_max]")
        v = np.clip(v, PSI_MIN, PSI_MAX)
    else:
        grid = np.full((hd.h, hd.w), -1, np.int64)
        carried = sent
        if hd.codec == CODEC_SYNC:
            base, echo, acks, off = unpack_acks(payload, hd.counter)
            payload = payload[off:]
        if hd.codec == CODEC_DELTA or hd.codec == CODEC_SYNC and base:
            carried = np.zeros_like(sent)
            status, off = unpack_positions(payload, sent, carried)
            if status:
                raise WireError(UNPACK_ERRORS.get(status, "bad payload"))
            payload = payload[off:]
        status = unpack_log(payload, carried, (1 << hd.qbits) - 1, grid)
        if status:
            raise WireError(UNPACK_ERRORS.get(status, "bad payload"))
        v = dequantise(grid[carried], hd.qbits)
        sent = carried
    values = np.full((hd.h, hd.w), PSI_MIN)
    values[sent] = v
    if free is not None:  # walls stay at the floor whatever the sender had
        values[~free[hd.y0:hd.y0 + hd.h, hd.x0:hd.x0 + hd.w]] = PSI_MIN
    if hd.codec == CODEC_SYNC:
        return Message(hd.sender, hd.counter, hd.cell, hd.x0, hd.y0, values, sent if base else None, acks, base, echo)
    present = sent if hd.codec == CODEC_DELTA else None
    return Message(hd.sender, hd.counter, hd.cell, hd.x0, hd.y0, values, present)

