"""Compact, versioned wire format for ViBIT messages (msgpack framing), signed by the sender.

A buffer is one msgpack array of 19 items::

    [0] magic     str  "PV"
    [1] version   int  WIRE_VERSION (2)
    [2] codec     int  0 = CODEC_F32 (float32), 1 = CODEC_LOG (log-quantised), 2 = CODEC_DELTA
                       (log-quantised, some cells of the window: the frame kind of ViBIT 'delta'),
                       3 = CODEC_SYNC (ViBIT 'sync': acknowledgements, then a CODEC_LOG or
                       CODEC_DELTA payload)
    [3] qbits     int  CODEC_LOG: bits per code, QBITS_MIN..QBITS_MAX; CODEC_F32: 0
    [4] masked    bool true = wall cells are not sent (the receiver has the same map)
    [5] sender    int  robot id, 0 <= sender < 2**31
    [6] epoch     int  the sender's boot epoch, 0 <= epoch < 2**32: its incarnation (0, then
                       +1 per restart of its process)
    [7] counter   int  sender's dissemination counter, 0 <= counter < 2**63
    [8] cx, [9] cy   int  the sender's cell (x = column, y = row), inside the window
    [10] x0, [11] y0 int  top-left cell of the window
    [12] w, [13] h   int  window width and height, >= 1, w*h <= MAX_CELLS
    [14] W, [15] H   int  map width and height; 0, 0 = not stated (sender had no map)
    [16] run      str|nil  run id (<= MAX_RUN_CHARS), costs len+1 bytes on every message
    [17] payload  bin  the window's values, see below
    [18] sig      bin|nil  Ed25519 signature (64 bytes, always as bin8: ``c4 40`` + 64 bytes)
                       by the sender's key of ``auth.SIG_CONTEXT`` + every byte of the
                       buffer before this item (array header, run id and epoch included);
                       nil = unsigned (insecure mode)

Byte by byte, a frame is ``dc 00 13`` (array16 of 19 items), the 18 items above in
msgpack's smallest forms, then either ``c0`` (unsigned) or ``c4 40`` + signature: signing a
frame replaces its last byte by 66, so a signed frame is exactly SIGNED_EXTRA_BYTES = 65
bytes longer than the same frame unsigned, and the signed bytes are ``buf[:-66]``
(:attr:`Header.signed_len`). A signature in any other msgpack form is refused, so a signed
frame has one encoding too. Checking the signature is the receiver's business
(``transport.auth.PublicKeys.verify``, called by transport.link.Receiver after the cheap
header checks); this module only reads and writes the field.

Freshness: a receiver takes a frame of a sender only if its (epoch, counter) is above the
last one it took from that sender (lexicographic order): a replayed frame is stale, and a
restarted robot (next epoch) is heard at once whatever its counter. The robot process also
starts its counter at ``incarnation << 24``, so the counter alone orders a robot's lives as
in the model (deploy/robot.py).

All ints take msgpack's smallest form: besides its payload the frame costs 28 bytes
unsigned, 93 signed, for a 27x27 window on an 80x120 map with no run id, a payload of
256 bytes or more, epoch < 128 and a counter below 65536 (a larger counter adds 2 or
4, an epoch >= 128 1 to 4, a run id its length + 1). :func:`decode_header` validates
the whole frame and its window but never touches the values.

Payload. The *sent cells* are the window's cells in row-major order (top row
first, left to right), skipping walls when ``masked``; n = their number.

* CODEC_F32: n little-endian float32, rounded toward zero from float64 (never
  above the sender's value; relative error < 6e-8). Essentially lossless.
* CODEC_LOG: every value v in [PSI_MIN, PSI_MAX] becomes the code
  q = floor(ln(v / PSI_MIN) / step), step = ln(PSI_MAX / PSI_MIN) / (2**qbits - 1),
  decoded as PSI_MIN * exp(q * step). Rounding is DOWN (the encoder checks and
  corrects float rounding), so a receiver never sees more pheromone than the
  sender had; max relative error 1 - exp(-step) < step:
  qbits 16 -> 1.76e-4, 14 -> 7.0e-4, 12 -> 2.8e-3 (one evaporation step at
  beta = 0.001 is 1e-3). Code 0 is the floor psi_min.
  The codes are a bit stream, most significant bit first, zero-padded to a byte:

  1. ``kz`` (3 bits), then the run lengths of code-0 cells over the sent cells,
     alternating zero-runs and non-zero runs, starting with a zero-run (which may
     be empty); runs after the first are sent minus 1; each is Exp-Golomb of
     order kz; they sum to n exactly.
  2. ``kv`` (5 bits), then for each non-zero cell, in order, the residual q - p
     zigzag-mapped (0, -1, 1, -2 ... -> 0, 1, 2, 3 ...) as Exp-Golomb of order kv.
     p predicts q from the causal neighbours on the window grid (W = left,
     N = up, NW; walls and cells outside the window do not count): the median of
     W, N and W + N - NW (LOCO-I) when all three are known, else (W + N) // 2
     when both are, else W, N, NW, else the previous sent cell's code (0 at start).

* CODEC_DELTA (the 'delta' variant, agent/delta.py): only some of the sent cells are
  carried, the *carried cells*; the others raise nothing at the receiver (it decodes them
  as psi_min, and a max-merge with the floor changes nothing). qbits as for CODEC_LOG.
  The payload is two bit streams, each zero-padded to a byte:

  1. positions: ``kp`` (3 bits), then the run lengths over the sent cells, alternating
     runs of cells not carried and runs of carried cells, starting with a run not
     carried (which may be empty); runs after the first are sent minus 1; each is
     Exp-Golomb of order kp; they sum to n exactly (one run of n: nothing carried).
  2. the CODEC_LOG stream above over the carried cells as its sent cells (prediction
     from carried neighbours only), which follows in the next byte and ends the payload.

  Which cells a sender carries is the sender's rule (agent/delta.py: the cells that rose in
  its last 2 messages or entered its window; none while nobody is in range, and then the
  frame is its header and a payload of 3 bytes: 32 bytes unsigned at E4); the format is the
  same for every rule.

* CODEC_SYNC (the 'sync' variant, agent/delta.py): a block of unsigned LEB128 varints
  (7 bits a byte, low bits first, each in its shortest form), then the values:

  1. ``base code``: 0 = the whole window (a CODEC_LOG stream follows); else the message's
     base is counter - (code >> 1) + 1, 1 <= base <= counter, the low bit is ``echo`` (cells
     that came from a neighbour were left out), and CODEC_DELTA's two streams follow (a
     receiver in step with the sender at a counter >= base is in step after merging it, if
     the message is not an echo one or its ack marks the receiver served);
  2. ``m`` (<= MAX_ACKS), then m acknowledgements in ascending robot id, each three varints:
     the robot id; its latest counter the sender accepted, as zigzag(took - counter) (counters
     of robots that started together stay close: one byte); and (s << 1) | served, where s is
     took - step + 1 for the counter the sender is in step at (0 = never in step) and
     ``served`` says the sender counts that robot as hearing it.

  Each ack costs 3 bytes at E4 (ids < 128, counters within 63 of each other, in step with the
  latest); with nobody in range the block is 2 bytes (base code 1, m = 0) and the frame 32
  bytes unsigned at E4. The mass engine counts the same bytes (world/delta.py).

  Exp-Golomb of order k for z >= 0: with x = z + 2**k and b = bitlen(x) - 1,
  b - k zero bits, then x in b + 1 bits. kz and kv are chosen per message to
  minimise the size. The payload must end in the last byte the stream needs,
  with zero padding: every valid message has exactly one encoding.

Why not smaller: a pheromone map records when each cell was last visited, so
neighbouring values differ by tens to hundreds of evaporation steps at random;
after prediction a code still carries ~qbits - 5 bits. Measured on 27x27 windows
around the robots of an E4 run (12 robots, r_t = 13; tests/test_transport_wire.py):
qbits 16 ~ 10.7 bits per free cell (raw uint16: 16, deflate on byte planes: ~13.5).
Bytes per message then follow the precision, one bit per cell per bit of qbits:
qbits 12: ~440-540, 14: ~570-680, 16: ~690-830 bytes (after 3,000 to 120,000
steps; the paper reports ~644).
The default, DEFAULT_QBITS = 14, keeps the error below one evaporation step at
beta = 0.001; :func:`qbits_for` picks the bits for another beta.

>>> import numpy as np
>>> from pherocom.agent.vibit import Message
>>> vals = np.array([[1e-5, 0.5], [0.25, 1.0]])
>>> buf = encode(Message(sender=3, counter=7, cell=(1, 0), x0=0, y0=0, values=vals), run="r1")
>>> h = decode_header(buf)
>>> (h.sender, h.epoch, h.counter, h.cell, h.w, h.h, h.run, h.codec, h.signature, len(buf))
(3, 0, 7, (1, 0), 2, 2, 'r1', 1, None, 35)
>>> m = decode(buf, header=h)
>>> bool(np.all(m.values <= vals) and np.allclose(m.values, vals, rtol=7.1e-4, atol=0))
True
>>> from pherocom.transport.auth import generate_keys
>>> signed = encode(Message(3, 7, (1, 0), 0, 0, vals), run="r1", epoch=2, signer=generate_keys([3])[3])
>>> hs = decode_header(signed)
>>> hs.freshness, len(signed) - len(buf), signed[:3].hex(), signed[hs.signed_len:hs.signed_len + 2].hex()
((2, 7), 65, 'dc0013', 'c440')
>>> decode_header(b"\\x93hello")
Traceback (most recent call last):
...
pherocom.transport.wire.WireError: not a msgpack frame (truncated or garbage)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import msgpack
import numpy as np
from numba import njit

from pherocom.agent.params import PSI_MAX, PSI_MIN
from pherocom.agent.vibit import Message

WIRE_MAGIC = "PV"
WIRE_VERSION = 2
CODEC_F32 = 0
CODEC_LOG = 1
CODEC_DELTA = 2
CODEC_SYNC = 3
CODECS = (CODEC_F32, CODEC_LOG, CODEC_DELTA, CODEC_SYNC)
MAX_ACKS = 1024  # acknowledgements in one CODEC_SYNC frame
QBITS_MIN, QBITS_MAX = 8, 24
DEFAULT_QBITS = 14  # max relative error 7.0e-4 (see qbits_for)
MAX_MESSAGE_BYTES = 1 << 20  # a whole 80x120 map in float32 is ~38 KB
MAX_CELLS = 1 << 20  # window and map cell limits (no huge allocations from a header)
MAX_RUN_CHARS = 64
_N_FIELDS = 19
SIGNATURE_BYTES = 64
SIGNED_EXTRA_BYTES = 65  # bin8 header + signature - the nil of an unsigned frame
_SIG_PREFIX = b"\xc4\x40"  # msgpack bin8 of 64 bytes
MAX_EPOCH = (1 << 32) - 1
_EG_MAX = 40  # longest Exp-Golomb prefix + order a decoder accepts (values < 2**41)


class WireError(ValueError):
    """A buffer that is not a valid ViBIT message (or a message that cannot be encoded)."""


@dataclass(frozen=True)
class Header:
    """Everything in a buffer but the values; ``cell`` is (x, y)."""

    sender: int
    counter: int
    cell: tuple[int, int]
    x0: int
    y0: int
    w: int
    h: int
    run: str | None = None
    map_shape: tuple[int, int] = (0, 0)  # (H, W); (0, 0) = not stated
    codec: int = CODEC_LOG
    qbits: int = DEFAULT_QBITS
    masked: bool = False
    nbytes: int = 0  # size of the whole buffer
    payload_len: int = 0
    epoch: int = 0
    signature: bytes | None = None  # None = unsigned frame
    signed_len: int = 0  # the signature covers buf[:signed_len] (the payload ends there too)

    @property
    def freshness(self) -> tuple[int, int]:
        """What "newer" compares: (epoch, counter)."""
        return self.epoch, self.counter

    @property
    def n_cells(self) -> int:
        """Cells the message covers (walls included), the paper's 'data' unit."""
        return self.w * self.h


def log_step(qbits: int) -> float:
    """ln-space width of one code; the max relative error is ``1 - exp(-log_step)``.

    >>> [round(max_rel_error(b), 7) for b in (12, 14, 16)]
    [0.0028075, 0.0007025, 0.0001757]
    """
    return math.log(PSI_MAX / PSI_MIN) / ((1 << qbits) - 1)


def max_rel_error(qbits: int) -> float:
    """Largest relative error of CODEC_LOG (values only ever round down)."""
    return -math.expm1(-log_step(qbits))


def qbits_for(beta: float, steps: float = 1.0) -> int:
    """Fewest bits whose error is below ``steps`` evaporation steps at rate ``beta``.

    One step of evaporation lowers psi by the factor (1 - beta), so an error of
    ``steps`` steps is a relative error of 1 - (1 - beta)**steps.

    >>> qbits_for(0.001), qbits_for(0.005), qbits_for(0.001, steps=0.2)
    (14, 12, 16)
    """
    if not (0 < beta < 1) or not steps > 0:
        raise ValueError(f"need 0 < beta < 1 and steps > 0, got beta={beta}, steps={steps}")
    target = -math.expm1(steps * math.log1p(-beta))
    for b in range(QBITS_MIN, QBITS_MAX + 1):
        if max_rel_error(b) <= target:
            return b
    return QBITS_MAX


# -- encoding -------------------------------------------------------------------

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
    acks = b"" if msg.acks is None else _pack_acks(msg)
    codec = CODEC_SYNC if msg.acks is not None else CODEC_DELTA if delta else codec
    header = [WIRE_MAGIC, WIRE_VERSION, int(codec), int(qbits) if codec != CODEC_F32 else 0,
              free is not None, int(msg.sender), int(epoch), int(msg.counter), int(msg.cell[0]),
              int(msg.cell[1]), int(msg.x0), int(msg.y0), w, h, W, H, run]
    _check_header_fields(header)  # the sender's own bugs get the same reasons as a receiver's
    if signer is not None and signer.robot_id != msg.sender:
        raise WireError(f"robot {signer.robot_id}'s key cannot sign robot {msg.sender}'s message")
    sent = _sent_mask(free, msg.x0, msg.y0, w, h)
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
        buf = body + _SIG_PREFIX + sig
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
    :func:`_check_values`, :func:`quantise` and :func:`_pack_log` or :func:`_pack_delta` do in turn)."""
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
            grid[y, x] = _code(vals[y, x], step, qmax) if c else -1
            if s:
                flags[j] = present[y, x]
                j += 1
    return _pack_delta(flags, grid, out) if delta else _pack_log(grid, out)


@njit(cache=True, nogil=True, inline="always")
def _int_bytes(v):
    """Bytes of a non-negative int in msgpack's smallest form."""
    if v < 128:
        return 1
    if v < 256:
        return 2
    if v < 65536:
        return 3
    return 5 if v < 4294967296 else 9


@njit(cache=True, nogil=True)
def frame_bytes(payload_len, sender, epoch, counter, cx, cy, x0, y0, w, h, W, H, signed):
    """Length of the masked CODEC_LOG/CODEC_DELTA frame :func:`encode` writes for these fields
    and a payload of ``payload_len`` bytes with no run id (the mass engine's byte count)."""
    n = 3 + 3 + 4  # array16 header, "PV", version, codec, qbits (< 128), masked
    for v in (sender, epoch, counter, cx, cy, x0, y0, w, h, W, H):
        n += _int_bytes(v)
    n += 1  # run id nil
    n += payload_len + (2 if payload_len < 256 else 3 if payload_len < 65536 else 5)
    return n + (1 + SIGNED_EXTRA_BYTES if signed else 1)


def quantise(v: np.ndarray, qbits: int) -> np.ndarray:
    """Codes of concentrations in [PSI_MIN, PSI_MAX], rounded down (see module doc).

    >>> q = quantise(np.array([1e-5, 0.5, 1.0]), 16)
    >>> [int(c) for c in q], bool(np.all(dequantise(q, 16) <= [1e-5, 0.5, 1.0]))
    ([0, 61589, 65535], True)
    """
    v = np.asarray(v, dtype=np.float64)
    q = np.empty(v.shape, np.int64)
    _quantise_into(v.reshape(-1), log_step(qbits), (1 << qbits) - 1, q.reshape(-1))
    return q


@njit(cache=True, nogil=True)
def _quantise_into(v, step, qmax, q):
    """The codes of ``v`` into ``q`` (1-D); one kernel for the encoder and the mass engine's
    byte count, so both give the same codes to the last bit."""
    for i in range(v.size):
        q[i] = _code(v[i], step, qmax)


@njit(cache=True, nogil=True, inline="always")
def _code(v, step, qmax):
    v = min(max(v, PSI_MIN), PSI_MAX)
    q = int(min(max(math.floor(math.log(v / PSI_MIN) / step), 0.0), float(qmax)))
    if min(PSI_MIN * math.exp(q * step), PSI_MAX) > v:  # undo float rounding that would round up
        q -= 1
    return q


def dequantise(q: np.ndarray, qbits: int) -> np.ndarray:
    return np.minimum(PSI_MIN * np.exp(np.asarray(q, dtype=np.float64) * log_step(qbits)), PSI_MAX)


# -- decoding -------------------------------------------------------------------

def decode_header(buf: bytes, max_bytes: int = MAX_MESSAGE_BYTES) -> Header:
    """Validate the frame and read the header; the payload is not decoded."""
    data = _view(buf)
    if len(data) > max_bytes:
        raise WireError(f"message of {len(data)} bytes exceeds the limit of {max_bytes}")
    try:
        # Limits stop a hostile length prefix from allocating; maps/ext never occur.
        items = msgpack.unpackb(data, raw=False, use_list=True, max_array_len=_N_FIELDS,
                                max_map_len=0, max_ext_len=0, max_str_len=MAX_RUN_CHARS * 4,
                                max_bin_len=max_bytes)
    except Exception:  # msgpack raises many types (ValueError, ExtraData, OutOfData, ...)
        raise WireError("not a msgpack frame (truncated or garbage)") from None
    if not isinstance(items, list) or len(items) != _N_FIELDS:
        raise WireError("not a ViBIT frame (wrong msgpack shape)")
    if items[0] != WIRE_MAGIC:
        raise WireError("bad magic")
    _check_header_fields(items[:-2])
    payload, sig = items[-2:]
    if type(payload) is not bytes:
        raise WireError("payload is not binary")
    if sig is None:
        if data[-1] != 0xC0:
            raise WireError("bad signature field")
        signed_len = len(data) - 1
    else:  # exactly bin8 + 64 bytes at the very end: what was signed is everything before
        signed_len = len(data) - len(_SIG_PREFIX) - SIGNATURE_BYTES
        if type(sig) is not bytes or len(sig) != SIGNATURE_BYTES or data[signed_len:signed_len + 2] != _SIG_PREFIX:
            raise WireError("bad signature field")
    (_, _, codec, qbits, masked, sender, epoch, counter, cx, cy, x0, y0, w, h, W, H, run) = items[:-2]
    return Header(sender, counter, (cx, cy), x0, y0, w, h, run, (H, W), codec, qbits, masked,
                  len(data), len(payload), epoch, sig, signed_len)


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


def _pack_acks(msg: Message) -> bytes:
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


def _unpack_acks(data, counter: int) -> tuple[int, bool, tuple[tuple[int, int, int, bool], ...], int]:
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
    data = _view(buf)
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
    sent = _sent_mask(free if hd.masked else None, hd.x0, hd.y0, hd.w, hd.h)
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
            base, echo, acks, off = _unpack_acks(payload, hd.counter)
            payload = payload[off:]
        if hd.codec == CODEC_DELTA or hd.codec == CODEC_SYNC and base:
            carried = np.zeros_like(sent)
            status, off = _unpack_positions(payload, sent, carried)
            if status:
                raise WireError(_UNPACK_ERRORS.get(status, "bad payload"))
            payload = payload[off:]
        status = _unpack_log(payload, carried, (1 << hd.qbits) - 1, grid)
        if status:
            raise WireError(_UNPACK_ERRORS.get(status, "bad payload"))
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


def _view(buf: bytes) -> memoryview:
    try:
        return memoryview(buf).cast("B")
    except (TypeError, ValueError):
        raise WireError(f"expected bytes, got {type(buf).__name__}") from None


def _check_header_fields(f: list) -> None:
    (_, version, codec, qbits, masked, sender, epoch, counter, cx, cy, x0, y0, w, h, W, H, run) = f
    ints = (version, codec, qbits, sender, epoch, counter, cx, cy, x0, y0, w, h, W, H)
    if any(type(i) is not int for i in ints) or type(masked) is not bool:
        raise WireError("header field of the wrong type")
    if version != WIRE_VERSION:
        raise WireError(f"unsupported wire version {version}")
    if codec not in CODECS:
        raise WireError(f"unknown codec {codec}")
    if codec != CODEC_F32 and not QBITS_MIN <= qbits <= QBITS_MAX:
        raise WireError(f"qbits {qbits} outside {QBITS_MIN}..{QBITS_MAX}")
    if codec == CODEC_F32 and qbits != 0:
        raise WireError("qbits must be 0 for float32")
    if not 0 <= sender < 1 << 31 or not 0 <= counter < 1 << 63:
        raise WireError("sender or counter out of range")
    if not 0 <= epoch <= MAX_EPOCH:
        raise WireError("epoch out of range")
    if min(x0, y0, W, H) < 0 or min(w, h) < 1 or w * h > MAX_CELLS or W * H > MAX_CELLS:
        raise WireError("bad window or map size")
    if (W, H) != (0, 0) and (min(W, H) < 1 or x0 + w > W or y0 + h > H):
        raise WireError("window outside the map")
    if not (x0 <= cx < x0 + w and y0 <= cy < y0 + h):
        raise WireError("sender's cell outside its window")
    if masked and (W, H) == (0, 0):
        raise WireError("walls omitted but map size not stated")
    if run is not None and (type(run) is not str or len(run) > MAX_RUN_CHARS):
        raise WireError("bad run id")


def _sent_mask(free: np.ndarray | None, x0: int, y0: int, w: int, h: int) -> np.ndarray:
    if free is None:
        return np.ones((h, w), np.bool_)
    if x0 + w > free.shape[1] or y0 + h > free.shape[0]:
        raise WireError("window outside the map")
    return np.ascontiguousarray(free[y0:y0 + h, x0:x0 + w])


# -- the CODEC_LOG bit stream (numba: a Python loop would cost ~1 ms a message) --

_UNPACK_ERRORS = {1: "payload truncated", 2: "Exp-Golomb code too long", 3: "zero runs overrun the cells",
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
def _eg_len(z, k):
    x = z + (1 << k)
    b = 0
    while (x >> (b + 1)) > 0:
        b += 1
    return 2 * b - k + 1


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
    b = 0
    while (x >> (b + 1)) > 0:
        b += 1
    pos += b - k  # the zero prefix: out is zero-initialised
    return _put(out, pos, x, b + 1)


@njit(cache=True, nogil=True, inline="always")
def _best_order(vals, n, k_max):
    """The Exp-Golomb order k < k_max that codes vals[:n] in the fewest bits (the smallest on ties)."""
    kb, best = 0, -1
    for k in range(k_max):
        if best >= 0 and n * (k + 1) > best:
            break  # every code of order k takes k + 1 bits or more: no larger k is better
        s = 0
        for i in range(n):
            s += _eg_len(vals[i], k)
        if best < 0 or s < best:
            kb, best = k, s
    return kb


@njit(cache=True, nogil=True)
def _pack_log(grid, out):
    """Write the stream for ``grid`` (codes, -1 = not sent) into zeroed ``out``; returns bytes used."""
    return _pack_log_into(grid, out, np.empty(grid.size + 1, np.int64), np.empty(grid.size + 1, np.int64))


@njit(cache=True, nogil=True)
def _pack_log_into(grid, out, runs, resid):
    """``_pack_log`` on scratch ``runs`` and ``resid`` (int64, at least grid.size + 1 each): the mass
    engine's byte count, which allocates nothing (world/delta.py)."""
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
    pos = _put_runs(out, 0, runs, nr)
    kv = _best_order(resid, nz, 32)
    pos = _put(out, pos, kv, 5)
    for i in range(nz):
        pos = _put_eg(out, pos, resid[i], kv)
    return (pos + 7) >> 3


@njit(cache=True, nogil=True)
def _put_runs(out, pos, runs, nr):
    """An order (3 bits), then ``runs[:nr]`` (the first as is, the others minus 1: changed in place)."""
    for i in range(1, nr):
        runs[i] -= 1
    k = _best_order(runs, nr, 8)
    pos = _put(out, pos, k, 3)
    for i in range(nr):
        pos = _put_eg(out, pos, runs[i], k)
    return pos


@njit(cache=True, nogil=True)
def _pack_delta(flags, grid, out):
    """A CODEC_DELTA payload into zeroed ``out``: the runs of ``flags`` (carried or not, over
    the sent cells in order), then the CODEC_LOG stream of ``grid`` (-1 = not carried)."""
    m = max(flags.size, grid.size) + 1
    return _pack_delta_into(flags, grid, out, np.empty(m, np.int64), np.empty(m, np.int64))


@njit(cache=True, nogil=True)
def _pack_delta_into(flags, grid, out, runs, resid):
    """``_pack_delta`` on scratch (as ``_pack_log_into``; at least max(flags.size, grid.size) + 1)."""
    n = flags.size
    runs[:n + 1] = 0
    nr, cur = 1, False
    for i in range(n):
        if flags[i] != cur:
            cur = not cur
            nr += 1
        runs[nr - 1] += 1
    off = (_put_runs(out, 0, runs, nr if n else 0) + 7) >> 3
    return off + _pack_log_into(grid, out[off:], runs, resid)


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
def _unpack_positions(data, sent, carried):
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
def _unpack_log(data, sent, qmax, grid):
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
