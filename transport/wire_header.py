"""The ViBIT frame's header (docs/wire.md): its constants, :class:`Header`, the field checks
shared by the encoder and the decoder, :func:`decode_header`, and the frame's size for a payload
(:func:`frame_bytes`: the mass engine's byte count).
"""

from __future__ import annotations

from dataclasses import dataclass

import msgpack
import numpy as np
from pherocom.agent.jit import njit

from .wire_quant import DEFAULT_QBITS, QBITS_MAX, QBITS_MIN

WIRE_MAGIC = "PV"
WIRE_VERSION = 2
CODEC_F32 = 0
CODEC_LOG = 1
CODEC_DELTA = 2
CODEC_SYNC = 3
CODECS = (CODEC_F32, CODEC_LOG, CODEC_DELTA, CODEC_SYNC)
MAX_ACKS = 1024  # acknowledgements in one CODEC_SYNC frame
MAX_MESSAGE_BYTES = 1 << 20  # a whole 80x120 map in float32 is ~38 KB
MAX_CELLS = 1 << 20  # window and map cell limits (no huge allocations from a header)
MAX_RUN_CHARS = 64
N_FIELDS = 19
SIGNATURE_BYTES = 64
SIGNED_EXTRA_BYTES = 65  # bin8 header + signature - the nil of an unsigned frame
SIG_PREFIX = b"\xc4\x40"  # msgpack bin8 of 64 bytes
MAX_EPOCH = (1 << 32) - 1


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


@njit(cache=True, nogil=True, inline="always")
def int_bytes(v):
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
        n += int_bytes(v)
    n += 1  # run id nil
    n += payload_len + (2 if payload_len < 256 else 3 if payload_len < 65536 else 5)
    return n + (1 + SIGNED_EXTRA_BYTES if signed else 1)



def decode_header(buf: bytes, max_bytes: int = MAX_MESSAGE_BYTES) -> Header:
    """Validate the frame and read the header; the payload is not decoded."""
    data = byte_view(buf)
    if len(data) > max_bytes:
        raise WireError(f"message of {len(data)} bytes exceeds the limit of {max_bytes}")
    try:
        # Limits stop a hostile length prefix from allocating; maps/ext never occur.
        items = msgpack.unpackb(data, raw=False, use_list=True, max_array_len=N_FIELDS,
                                max_map_len=0, max_ext_len=0, max_str_len=MAX_RUN_CHARS * 4,
                                max_bin_len=max_bytes)
    except Exception:  # msgpack raises many types (ValueError, ExtraData, OutOfData, ...)
        raise WireError("not a msgpack frame (truncated or garbage)") from None
    if not isinstance(items, list) or len(items) != N_FIELDS:
        raise WireError("not a ViBIT frame (wrong msgpack shape)")
    if items[0] != WIRE_MAGIC:
        raise WireError("bad magic")
    check_header_fields(items[:-2])
    payload, sig = items[-2:]
    if type(payload) is not bytes:
        raise WireError("payload is not binary")
    if sig is None:
        if data[-1] != 0xC0:
            raise WireError("bad signature field")
        signed_len = len(data) - 1
    else:  # exactly bin8 + 64 bytes at the very end: what was signed is everything before
        signed_len = len(data) - len(SIG_PREFIX) - SIGNATURE_BYTES
        if type(sig) is not bytes or len(sig) != SIGNATURE_BYTES or data[signed_len:signed_len + 2] != SIG_PREFIX:
            raise WireError("bad signature field")
    (_, _, codec, qbits, masked, sender, epoch, counter, cx, cy, x0, y0, w, h, W, H, run) = items[:-2]
    return Header(sender, counter, (cx, cy), x0, y0, w, h, run, (H, W), codec, qbits, masked,
                  len(data), len(payload), epoch, sig, signed_len)



def byte_view(buf: bytes) -> memoryview:
    try:
        return memoryview(buf).cast("B")
    except (TypeError, ValueError):
        raise WireError(f"expected bytes, got {type(buf).__name__}") from None


def check_header_fields(f: list) -> None:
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


def sent_mask(free: np.ndarray | None, x0: int, y0: int, w: int, h: int) -> np.ndarray:
    if free is None:
        return np.ones((h, w), np.bool_)
    if x0 + w > free.shape[1] or y0 + h > free.shape[0]:
        raise WireError("window outside the map")
    return np.ascontiguousarray(free[y0:y0 + h, x0:x0 + w])

