"""Hypothesis fuzzing of what a robot reads from the network: ViBIT frames.

Random bytes, mutations of valid signed frames and well-formed msgpack frames with hostile
fields (re-signed by a genuine key, so the checks behind the signature are reached too) go
through decode_header, PublicKeys.verify, decode and a Receiver. Only WireError or AuthError
may come out; nothing hangs; a decoded message is bounded by its frame's w*h (<= MAX_CELLS),
and so are the bytes decoding allocates (tracemalloc); a frame that verifies is the genuine
one, byte for byte. The default suite runs a few hundred examples per test; ``-m slow`` many
more.
"""

import time
import tracemalloc

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pherocom.agent.vibit import Message
from pherocom.transport.auth import AuthError, PublicKeys, generate_keys, public_table
from pherocom.transport.link import Receiver
from pherocom.transport.wire import (CODEC_F32, MAX_CELLS, PSI_MAX, PSI_MIN, WireError, decode, decode_header,
                                     encode)
from pherocom.world.maps import load_env

FREE = load_env("E1").free  # 20 x 30
KEYS = generate_keys(range(3))
TABLE = PublicKeys.from_table(public_table(KEYS))
RUN = "fuzz"
SHORT = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)
LONG = settings(max_examples=20_000, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)


def _valid_frames() -> list[bytes]:
    rng = np.random.default_rng(3)
    out = []
    for sender, (x, y), kw in [(0, (5, 5), {}), (1, (20, 12), {"qbits": 8}), (2, (28, 18), {"codec": CODEC_F32}),
                               (1, (1, 1), {"epoch": 3})]:
        x0, y0 = max(0, x - 4), max(0, y - 4)
        w, h = min(30, x + 5) - x0, min(20, y + 5) - y0
        vals = 10 ** rng.uniform(-5, 0, size=(h, w))
        vals[rng.random((h, w)) < 0.3] = PSI_MIN
        out.append(encode(Message(sender, 1000 + sender, (x, y), x0, y0, vals), FREE, RUN, signer=KEYS[sender], **kw))
    m = Message(0, 5, (2, 2), 0, 0, np.full((5, 6), 0.5))
    out.append(encode(m, None, None, shape=(20, 30), signer=KEYS[0]))  # unmasked, no run id
    out.append(encode(m, FREE, RUN))  # unsigned
    return out


VALID = _valid_frames()


def process(buf: bytes) -> bool:
    """Everything a receiver does with ``buf``; True when it verified. Fails on any other error."""
    t0 = time.monotonic()
    Receiver(1, FREE, radius=30, run=RUN, auth=TABLE).offer(buf, 0.0, (5, 5))  # never raises
    try:
        hd = decode_header(buf)
    except WireError as e:
        assert str(e)
        return False
    assert hd.nbytes == len(buf) and 0 < hd.signed_len < len(buf) and hd.payload_len <= hd.signed_len
    assert 1 <= hd.w * hd.h <= MAX_CELLS
    try:
        TABLE.verify(buf, hd)
        verified = True
    except AuthError as e:
        assert str(e)
        verified = False
    for free in (FREE, None):
        tracemalloc.start()
        try:
            m = decode(buf, free, hd)
        except WireError as e:
            assert str(e)
            continue
        finally:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        assert m.values.shape == (hd.h, hd.w) and m.values.size <= MAX_CELLS
        assert np.all(m.values >= PSI_MIN) and np.all(m.values <= PSI_MAX)
        # a few float64 / int64 arrays of the window and a copy of the buffer, no more
        assert peak <= 64 * hd.w * hd.h + 4 * len(buf) + (256 << 10), (peak, hd.w, hd.h, len(buf))
    assert time.monotonic() - t0 < 10.0
    return verified


def test_valid_frames_verify():
    assert [process(b) for b in VALID] == [True] * (len(VALID) - 1) + [False]


# -- random bytes ----------------------------------------------------------------------------
random_bytes = st.one_of(st.binary(max_size=1500),
                         st.binary(max_size=600).map(lambda b: b"\xdc\x00\x13" + b),  # behind a frame's array header
                         st.tuples(st.sampled_from(VALID), st.binary(max_size=200)).map(lambda t: t[0][:40] + t[1]))


@SHORT
@given(random_bytes)
def test_random_bytes(buf):
    assert not process(buf)


@pytest.mark.slow
@LONG
@given(random_bytes)
def test_random_bytes_long(buf):
    assert not process(buf)


# -- mutations of valid signed frames -----------------------------------------------------------
def _apply(buf: bytes, ops) -> bytes:
    b = bytearray(buf)
    for op, i, arg in ops:
        if not b:
            break
        i %= len(b)
        if op == "flip":
            b[i] ^= 1 << (arg % 8)
        elif op == "set":
            b[i] = arg % 256
        elif op == "cut":
            del b[i:]
        elif op == "drop":
            del b[i:i + 1 + arg % 8]
        elif op == "insert":
            b[i:i] = bytes([arg % 256]) * (1 + arg % 5)
        elif op == "dup":
            b[i:i] = b[i:i + 1 + arg % 16]
    return bytes(b)


mutation = st.tuples(st.sampled_from(["flip", "set", "cut", "drop", "insert", "dup"]),
                     st.integers(0, 1 << 20), st.integers(0, 1 << 16))
mutated = st.tuples(st.sampled_from(VALID), st.lists(mutation, min_size=1, max_size=6))


def _check_mutation(base_ops):
    base, ops = base_ops
    buf = _apply(base, ops)
    if process(buf):  # a frame that verifies is a genuine one, unchanged
        assert buf in VALID


@SHORT
@given(mutated)
def test_mutated_signed_frames(base_ops):
    _check_mutation(base_ops)


@pytest.mark.slow
@LONG
@given(mutated)
def test_mutated_signed_frames_long(base_ops):
    _check_mutation(base_ops)


# -- well-formed msgpack frames with hostile fields, signed by a genuine key ---------------------
odd = st.one_of(st.none(), st.booleans(), st.integers(-(1 << 63), (1 << 64) - 1), st.integers(-3, 130),
                st.floats(allow_nan=True), st.text(max_size=80), st.binary(max_size=300),
                st.lists(st.integers(0, 3), max_size=3), st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))
_ints = st.one_of(st.integers(-2, 40), st.integers(0, 1 << 21), st.integers(-(1 << 63), (1 << 64) - 1))


def _typed(i: int):
    """Values of the field's own type (they pass the type checks and reach the deeper ones), or odd ones."""
    own = {4: st.booleans(), 16: st.one_of(st.none(), st.text(max_size=70)), 17: st.binary(max_size=400)}
    return st.integers(0, 5).flatmap(lambda k: odd if k == 0 else own.get(i, _ints))  # one in six odd


hostile = st.tuples(st.sampled_from(VALID[:-1]),
                    st.lists(st.integers(1, 17).flatmap(lambda i: st.tuples(st.just(i), _typed(i))),
                             min_size=1, max_size=5),
                    st.booleans())


def _check_hostile(t):
    base, changes, resign = t
    items = msgpack.unpackb(base)
    for i, v in changes:
        items[i] = v
    try:
        body = msgpack.packb(items[:-1] + [None], use_bin_type=True)[:-1]
    except (OverflowError, ValueError, TypeError):
        return
    sender = items[5] if type(items[5]) is int and items[5] in KEYS else None
    if resign and sender is not None:  # a member's own frame: the signature holds, the rest must not crash us
        buf = body + b"\xc4\x40" + KEYS[sender].sign(body)
    else:
        buf = body + b"\xc4\x40" + items[-1] if type(items[-1]) is bytes and len(items[-1]) == 64 else body + b"\xc0"
    process(buf)


@SHORT
@given(hostile)
def test_hostile_fields(t):
    _check_hostile(t)


@pytest.mark.slow
@LONG
@given(hostile)
def test_hostile_fields_long(t):
    _check_hostile(t)
