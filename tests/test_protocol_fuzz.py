"""Hypothesis fuzzing of the control-plane codecs (transport.protocol): everything a process
reads from the run's network besides ViBIT frames (tests/test_transport_fuzz.py has those).

Random bytes, random msgpack documents and byte mutations of every valid payload go through
every codec's decode. Only ProtocolError may come out, nothing hangs, and what decoding
allocates stays bounded (a zlib bomb in a map payload is refused, not expanded). The default
suite runs a few hundred examples per test; ``-m slow`` many more.
"""

import time
import tracemalloc
import zlib

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pherocom.transport.protocol import CODECS, PheromoneMap, ProtocolError

from test_protocol import VALUES  # one valid value of every codec

SHORT = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)
LONG = settings(max_examples=20_000, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)
VALID = [v.encode() for v in VALUES]
MAX_ALLOC = 4 << 20  # no payload here is near a MiB; decoding one must not allocate many MiB


def decode_everything(buf: bytes) -> None:
    """Every codec's decode of ``buf``: a value or ProtocolError, fast and small."""
    for codec in CODECS:
        tracemalloc.start()
        t0 = time.monotonic()
        try:
            codec.decode(buf)
        except ProtocolError:
            pass
        finally:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        assert time.monotonic() - t0 < 2.0, f"{codec.__name__}.decode took too long"
        assert peak < MAX_ALLOC + 4 * len(buf), f"{codec.__name__}.decode allocated {peak} bytes"


documents = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats() | st.text(max_size=20) | st.binary(max_size=64),
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.sampled_from(
        ["k", "s", "c", "t", "ids", "cells", "targets", "n", "run", "xy", "th", "g", "tp", "id", "h", "w", "q",
         "final", "r", "from", "op", "nonce", "why", "spec", "sender", "state", "steps"]) | st.text(max_size=5),
        inner, max_size=8),
    max_leaves=20)


def _mutate(buf: bytes, edits) -> bytes:
    b = bytearray(buf)
    for pos, val, kind in edits:
        if not b:
            break
        i = pos % len(b)
        if kind == 0:
            b[i] = val
        elif kind == 1:
            del b[i]
        else:
            b.insert(i, val)
    return bytes(b)


edits = st.lists(st.tuples(st.integers(0, 1 << 16), st.integers(0, 255), st.integers(0, 2)), min_size=1, max_size=8)


@SHORT
@given(st.binary(max_size=512))
def test_random_bytes(buf):
    decode_everything(buf)


@SHORT
@given(documents)
def test_random_msgpack_documents(doc):
    decode_everything(msgpack.packb(doc, use_bin_type=True))


@SHORT
@given(st.sampled_from(VALID), edits)
def test_mutations_of_valid_payloads(buf, e):
    decode_everything(_mutate(buf, e))


@pytest.mark.slow
@LONG
@given(st.sampled_from(VALID), edits)
def test_mutations_of_valid_payloads_long(buf, e):
    decode_everything(_mutate(buf, e))


@pytest.mark.parametrize("h, w, n", [(10, 10, 200 << 20), (1 << 11, 1 << 11, 64 << 20), (4, 4, 100)])
def test_a_map_whose_data_is_larger_than_its_size_is_refused_unexpanded(h, w, n):
    """A zlib bomb (a few hundred KB expanding to hundreds of MB) or a size that does not match."""
    bomb = zlib.compress(bytes(n), 9)
    buf = msgpack.packb({"id": 1, "k": 2, "h": h, "w": w, "final": False, "q": bomb}, use_bin_type=True)
    tracemalloc.start()
    with pytest.raises(ProtocolError):
        PheromoneMap.decode(buf)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 2 * 2 * min(h * w, 1 << 20) + 4 * len(buf) + (1 << 20)


def test_the_valid_payloads_still_decode():
    """The fuzzers start from real payloads: each decodes with its own codec."""
    for v, buf in zip(VALUES, VALID):
        assert type(v).decode(buf) is not None or isinstance(v, PheromoneMap)
    m = PheromoneMap.decode(PheromoneMap(1, 2, np.full((3, 5), 0.5)).encode())
    assert m.psi.shape == (3, 5)
