"""Wire format: round trips, sizes on realistic E4 messages, and hostile input."""

import random

import msgpack
import numpy as np
import pytest

from pherocom.agent.params import ModelParams
from pherocom.agent.vibit import Message
from pherocom.transport import wire
from pherocom.transport.wire import (CODEC_F32, DEFAULT_QBITS, PSI_MIN, WireError, decode, decode_header,
                                     encode, max_rel_error)
from pherocom.world.maps import load_env
from pherocom.world.mass import MassConfig, run_one

R = 13  # the paper's headline radius: 27x27 windows


@pytest.fixture(scope="module")
def e4():
    """Robot-centred r=13 windows of every robot's map after an E4 run (12 robots, 552)."""
    free = load_env("E4").free
    res = run_one(MassConfig.of(env="E4", robots=12, strategies="552", radius=R, seeds=(1,), steps=3000,
                                record_trails=True), 1)
    msgs = []
    for g in range(res.heatmaps.shape[0]):
        x, y = (int(v) for v in res.trails[-1, g])
        y0, x0 = max(0, y - R), max(0, x - R)
        vals = res.heatmaps[g].astype(np.float64)[y0:y + R + 1, x0:x + R + 1]
        msgs.append(Message(g, 3000 + g, (x, y), x0, y0, vals))
    rng = np.random.default_rng(7)  # plus windows at random free cells
    ys, xs = np.nonzero(free)
    for k in range(24):
        i = int(rng.integers(len(ys)))
        y, x = int(ys[i]), int(xs[i])
        y0, x0 = max(0, y - R), max(0, x - R)
        vals = res.heatmaps[k % 12].astype(np.float64)[y0:y + R + 1, x0:x + R + 1]
        msgs.append(Message(k % 12, 70000 + k, (x, y), x0, y0, vals))
    return free, msgs


def _window_free(free, m):
    h, w = m.values.shape
    return free[m.y0:m.y0 + h, m.x0:m.x0 + w]


def test_codec_range_matches_model():
    p = ModelParams()
    assert (wire.PSI_MIN, wire.PSI_MAX) == (p.psi_min, p.psi_max)


@pytest.mark.parametrize("qbits", [12, DEFAULT_QBITS, 16, 20])
def test_log_round_trip_within_documented_error_and_never_above(e4, qbits):
    free, msgs = e4
    bound = max_rel_error(qbits)
    for m in msgs:
        buf = encode(m, free, run="exp-1", qbits=qbits)
        h = decode_header(buf)
        hh, ww = m.values.shape
        assert (h.sender, h.counter, h.cell, h.x0, h.y0, h.w, h.h, h.run) == \
               (m.sender, m.counter, m.cell, m.x0, m.y0, ww, hh, "exp-1")
        assert (h.map_shape, h.codec, h.qbits, h.masked, h.nbytes) == (free.shape, 1, qbits, True, len(buf))
        d = decode(buf, free, h)
        assert (d.sender, d.counter, d.cell, d.x0, d.y0) == (m.sender, m.counter, m.cell, m.x0, m.y0)
        assert d.values.shape == m.values.shape and d.values.dtype == np.float64
        fw = _window_free(free, m)
        truth = np.clip(m.values, PSI_MIN, 1.0)
        assert np.all(d.values[fw] <= truth[fw])  # rounded down, never up
        assert np.all((truth[fw] - d.values[fw]) / truth[fw] < bound)
        assert np.all(d.values[~fw] == PSI_MIN)
        assert np.array_equal(decode(buf, free).values, d.values)  # header argument changes nothing


def test_f32_round_trip_is_lossless_to_float32(e4):
    free, msgs = e4
    for m in msgs[:8]:
        d = decode(encode(m, free, codec=CODEC_F32), free)
        fw = _window_free(free, m)
        truth = np.clip(m.values, PSI_MIN, 1.0)
        assert np.all(d.values[fw] <= truth[fw])
        assert np.all((truth[fw] - d.values[fw]) / truth[fw] < 1.2e-7)
    v = np.array([[0.1, 1 / 3], [PSI_MIN, 0.7]])  # float64 values that float32 would round up
    d = decode(encode(Message(1, 1, (0, 0), 0, 0, v), codec=CODEC_F32))
    assert np.all(d.values <= v) and np.allclose(d.values, v, rtol=1e-7)


def test_unmasked_and_edge_windows():
    rng = np.random.default_rng(3)
    free = rng.random((20, 30)) < 0.7
    psi = np.where(rng.random((20, 30)) < 0.3, PSI_MIN, 10 ** rng.uniform(-5, 0, (20, 30)))
    for (x, y) in [(0, 0), (29, 19), (29, 0), (0, 19), (15, 10)]:
        y0, x0 = max(0, y - 4), max(0, x - 4)
        m = Message(2, 9, (x, y), x0, y0, psi[y0:y + 5, x0:x + 5])
        for kw in ({}, {"shape": free.shape}):
            d = decode(encode(m, **kw))  # every cell sent, no map needed
            assert np.all(d.values <= np.maximum(m.values, PSI_MIN))
            assert np.allclose(d.values, np.maximum(m.values, PSI_MIN), rtol=max_rel_error(DEFAULT_QBITS), atol=0)
        d = decode(encode(m, shape=free.shape), free)  # unmasked message, receiver fills walls
        assert np.all(d.values[~_window_free(free, m)] == PSI_MIN)
    # the whole map, an all-floor window and an all-wall window
    full = Message(0, 1, (3, 3), 0, 0, psi)
    assert np.allclose(decode(encode(full, free), free).values[free], psi[free], rtol=2e-3)
    flat = Message(0, 1, (3, 3), 0, 0, np.full((20, 30), PSI_MIN))
    assert len(encode(flat, free)) < 40
    walls = np.zeros((20, 30), bool)
    walls[0, :] = True
    m = Message(0, 1, (3, 3), 1, 2, np.full((4, 4), 0.5))
    assert np.all(decode(encode(m, walls), walls).values == PSI_MIN)


def test_encode_rejects_bad_messages():
    free = np.ones((10, 10), bool)
    ok = np.full((3, 3), 0.5)
    bad = [
        (Message(0, 1, (0, 0), 0, 0, np.array([[np.nan]])), "finite"),
        (Message(0, 1, (0, 0), 0, 0, np.array([[-0.1]])), "finite"),
        (Message(0, 1, (0, 0), 0, 0, np.array([[1.5]])), "psi_max"),
        (Message(0, 1, (9, 9), 8, 8, ok), "outside the map"),
        (Message(0, 1, (5, 5), 0, 0, ok), "cell outside"),
        (Message(-1, 1, (1, 1), 0, 0, ok), "sender"),
        (Message(0, 1, (1, 1), 0, 0, np.zeros((0, 3))), "non-empty"),
    ]
    for m, why in bad:
        with pytest.raises(WireError, match=why):
            encode(m, free)
    with pytest.raises(WireError, match="qbits"):
        encode(Message(0, 1, (1, 1), 0, 0, ok), qbits=30)


def test_sizes_on_realistic_e4_windows(e4):
    """The paper reports ~644 bytes per dissemination at r_t = 13 on E4."""
    free, msgs = e4
    robot = msgs[:12]
    sizes = {q: np.mean([len(encode(m, free, qbits=q)) for m in robot]) for q in (12, 14, 16)}
    f32 = np.mean([len(encode(m, free, codec=CODEC_F32)) for m in robot])
    n_free = np.mean([_window_free(free, m).sum() for m in robot])
    print(f"\nE4 r=13 robot-centred: {n_free:.0f} free cells of {np.mean([m.n_cells for m in robot]):.0f}; "
          f"bytes q12 {sizes[12]:.0f}, q14 {sizes[14]:.0f}, q16 {sizes[16]:.0f}, f32 {f32:.0f}")
    assert sizes[DEFAULT_QBITS] < 620
    assert sizes[16] < 0.75 * 2 * n_free  # well below raw uint16 of the free cells
    assert sizes[12] < sizes[14] < sizes[16] < f32
    rnd = np.mean([len(encode(m, free)) for m in msgs[12:]])
    assert rnd < 620


def test_header_is_cheap_and_checked_before_payload(e4):
    free, msgs = e4
    buf = encode(msgs[0], free)
    items = msgpack.unpackb(buf)
    items[-2] = bytes(len(items[-2]))  # same size, garbage stream
    bad = msgpack.packb(items, use_bin_type=True)
    h = decode_header(bad)
    assert h == decode_header(buf)
    with pytest.raises(WireError):
        decode(bad, free)
    with pytest.raises(WireError, match="belong"):
        decode(buf, free, header=decode_header(encode(msgs[1], free)))


def _fields(buf):
    return msgpack.unpackb(buf)


def _pack(items):
    return msgpack.packb(items, use_bin_type=True)


def test_specific_reasons(e4):
    free, msgs = e4
    good = _fields(encode(msgs[0], free, run="r"))
    cases = {
        0: ("XX", "magic"), 1: (1, "version"), 2: (9, "codec"), 3: (40, "qbits"),
        4: (1, "type"), 6: (-1, "epoch"), 7: (-5, "counter"), 10: (200, "window"), 14: (2, "window"),
        16: (7, "run"), 17: ("text", "binary"), 18: (b"\x00" * 63, "signature"),
    }
    for i, (v, why) in cases.items():
        it = list(good)
        it[i] = v
        with pytest.raises(WireError, match=why):
            decode(_pack(it), free)
    with pytest.raises(WireError, match="exceeds"):
        decode_header(bytes(wire.MAX_MESSAGE_BYTES + 1))
    with pytest.raises(WireError, match="map shape"):
        decode(encode(msgs[0], free), np.ones((40, 60), bool))
    with pytest.raises(WireError, match="free mask"):
        decode(encode(msgs[0], free))
    with pytest.raises(WireError, match="expected bytes"):
        decode_header("a string")
    with pytest.raises(WireError, match="expected bytes"):
        decode(None, free, header=decode_header(encode(msgs[0], free)))
    it = list(good)
    it[2], it[3] = CODEC_F32, 0  # float32 payload of the wrong length, then with a NaN
    with pytest.raises(WireError, match="float32 payload"):
        decode(_pack(it), free)
    n = int(_window_free(free, msgs[0]).sum())
    it[-2] = np.r_[np.full(n - 1, 0.5), np.nan].astype("<f4").tobytes()
    with pytest.raises(WireError, match="finite"):
        decode(_pack(it), free)


def _only_wire_errors(buf, free):
    """Decode; a WireError is fine, any other exception fails; valid results are sane."""
    try:
        m = decode(buf, free, decode_header(buf))
    except WireError as e:
        assert str(e)
        return None
    assert m.values.shape == (decode_header(buf).h, decode_header(buf).w)
    assert np.all(m.values >= PSI_MIN) and np.all(m.values <= 1.0)
    return m


def test_fuzz_only_wire_errors(e4):
    free, msgs = e4
    rnd = random.Random(11)
    valid = encode(msgs[0], free, run="fuzz")
    # random bytes, random bytes behind a plausible array header
    for _ in range(1500):
        n = rnd.randrange(0, 80)
        junk = bytes(rnd.randrange(256) for _ in range(n))
        _only_wire_errors(junk, free)
        _only_wire_errors(b"\xdc\x00\x13" + junk, free)
        _only_wire_errors(valid[:30] + junk, free)
    # every truncation and every single-bit flip of a valid message
    for k in range(len(valid)):
        assert _only_wire_errors(valid[:k], free) is None
    for i in range(len(valid) * 8):
        b = bytearray(valid)
        b[i // 8] ^= 1 << (i % 8)
        _only_wire_errors(bytes(b), free)
    f32 = encode(msgs[1], free, codec=CODEC_F32)
    for k in range(0, len(f32), 7):
        assert _only_wire_errors(f32[:k], free) is None
    for i in rnd.sample(range(len(f32) * 8), 2000):
        b = bytearray(f32)
        b[i // 8] ^= 1 << (i % 8)
        _only_wire_errors(bytes(b), free)
    # multi-byte corruption of the payload region
    for _ in range(500):
        b = bytearray(valid)
        for _ in range(rnd.randrange(1, 6)):
            b[rnd.randrange(28, len(b))] = rnd.randrange(256)
        _only_wire_errors(bytes(b), free)


def test_foreign_msgpack_only_wire_errors(e4):
    free, msgs = e4
    good = _fields(encode(msgs[0], free))
    objects = [None, True, 1, -1, 2 ** 63, 1.5, "PV", b"PV", [], {}, {"a": 1}, [good], good[:-1],
               good + [b""], [None] * 19, ["PV"] * 19, msgpack.ExtType(1, b"xx"), list(range(19)),
               {"magic": "PV"}, [good[0], good[1], {"nested": [1, 2]}] + good[3:]]
    for obj in objects:
        _only_wire_errors(msgpack.packb(obj, use_bin_type=True), free)
    weird = [None, True, False, -1, 2 ** 40, -(2 ** 63), 2 ** 64 - 1, 0.5, float("nan"), "x", b"x",
             [1], {}, 0, 10 ** 6]
    for i in range(19):  # every field replaced by every odd value
        for v in weird:
            it = list(good)
            it[i] = v
            _only_wire_errors(_pack(it), free)
    # hostile length prefixes: a huge array/bin/str header with no body
    for prefix in (b"\xdd\xff\xff\xff\xff", b"\xc6\xff\xff\xff\xff", b"\xdb\xff\xff\xff\xff", b"\xdf\xff\xff\xff\xff"):
        _only_wire_errors(prefix, free)
        _only_wire_errors(b"\xdc\x00\x13" + prefix, free)
