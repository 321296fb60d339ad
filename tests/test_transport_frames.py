"""The compiled receive path (transport/frames.py) against the reference reader (transport/wire.py):
the same verdict for every frame, the same fields, the same values to the bit; and a drain taken as
one batch counts and hands out what the same frames offered one at a time do.

Frames: every codec (full window, delta, sync with acknowledgements, float32), masked or not,
signed or not, with and without a run id, counters and epochs in every msgpack int width, ints in
forms longer than the encoder's, non-ASCII run ids (left to the reference reader), and
hypothesis's byte flips, truncations and splices of all of them.
"""

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pherocom.agent.vibit import Message
from pherocom.transport.auth import PublicKeys, generate_keys, public_table
from pherocom.transport.frames import (FALLBACK, FOREIGN, MALFORMED, PASS, VERDICT, compiled_codec, decode_frame,
                                       scan_joined, table)
from pherocom.transport.link import RadioRange, Receiver
from pherocom.transport.wire import (CODEC_F32, PSI_MIN, WireError, decode, decode_header, dequantise, encode)
from pherocom.world.maps import load_env

FREE = load_env("E1").free  # 20 x 30, walls inside
KEYS = generate_keys(range(4))
TABLE = PublicKeys.from_table(public_table(KEYS))
SHORT = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)


def _window(x, y, r=4):
    x0, y0 = max(0, x - r), max(0, y - r)
    return x0, y0, min(30, x + r + 1) - x0, min(20, y + r + 1) - y0


def _values(rng, h, w):
    v = 10 ** rng.uniform(-5, 0, size=(h, w))
    v[rng.random((h, w)) < 0.3] = PSI_MIN
    return v


def _frames() -> list[bytes]:
    rng = np.random.default_rng(5)
    out = []
    for i, (sender, (x, y), counter, kw) in enumerate([
            (0, (5, 5), 7, {}), (1, (20, 12), 300, {"qbits": 8}), (2, (28, 18), 70_000, {"qbits": 16}),
            (3, (1, 1), 5_000_000_000, {"epoch": 300}), (1, (12, 3), 9, {"codec": CODEC_F32}),
            (2, (14, 15), 11, {"qbits": 20})]):
        x0, y0, w, h = _window(x, y)
        vals = _values(rng, h, w)
        m = Message(sender, counter, (x, y), x0, y0, vals)
        out.append(encode(m, FREE, "run-a", signer=KEYS[sender] if i % 2 else None, **kw))
        present = rng.random((h, w)) < 0.4
        out.append(encode(Message(sender, counter + 1, (x, y), x0, y0, np.where(present, vals, PSI_MIN), present),
                          FREE if i % 3 else None, None, shape=(20, 30), epoch=i))
        acks = tuple((r, 5 + r, 3 + r, bool(r % 2)) for r in range(4) if r != sender)
        for base, p in ((0, None), (counter - 1, present)):
            out.append(encode(Message(sender, counter + 2, (x, y), x0, y0, vals if p is None else np.where(p, vals, PSI_MIN),
                                      p, acks, base, bool(base)), FREE, "run-a", signer=KEYS[sender]))
    out.append(encode(Message(0, 3, (2, 2), 0, 0, np.full((5, 6), 0.5)), None, "é-run", shape=(20, 30)))  # non-ASCII
    return out


FRAMES = _frames()


def _long_ints(buf: bytes) -> bytes:
    """The same frame with its version and sender written as uint16 and int32: legal msgpack."""
    items = msgpack.unpackb(buf, raw=False)
    head = b"\xdc\x00\x13" + msgpack.packb(items[0]) + b"\xcd\x00" + bytes([items[1]])
    return head + b"".join(msgpack.packb(v, use_bin_type=True) for v in items[2:5]) + \
        b"\xd2" + int(items[5]).to_bytes(4, "big") + b"".join(msgpack.packb(v, use_bin_type=True) for v in items[6:])


def _row(buf: bytes):
    rows, data, _ = scan_joined([buf], my_id=99, keys=[None], run=None, shape=FREE.shape, truth=[None],
                                    my_cell=(5, 5), reach=RadioRange(30).reach())
    return rows[0], data


def _same_reading(buf: bytes) -> None:
    """The compiled reader's verdict, fields and values are the reference reader's."""
    row, data = _row(buf)
    try:
        hd = decode_header(buf)
    except WireError:
        assert row[VERDICT] in (MALFORMED, FALLBACK), f"compiled reader passed a frame decode_header refuses: {buf.hex()}"
        return
    if row[VERDICT] == FALLBACK:
        return
    if row[VERDICT] == FOREIGN:  # read, then judged: another map
        assert hd.map_shape not in ((0, 0), FREE.shape)
        return
    assert row[VERDICT] == PASS, f"compiled reader refused a frame decode_header reads: {buf.hex()}"
    from pherocom.transport import frames as F
    got = tuple(int(row[c]) for c in (F.SENDER, F.EPOCH, F.COUNTER, F.CX, F.CY, F.X0, F.Y0, F.W, F.H, F.MAP_H,
                                      F.MAP_W, F.CODEC, F.QBITS, F.MASKED, F.NBYTES, F.PAY_LEN, F.SIGNED_LEN))
    assert got == (hd.sender, hd.epoch, hd.counter, *hd.cell, hd.x0, hd.y0, hd.w, hd.h, *hd.map_shape, hd.codec,
                   hd.qbits, hd.masked, hd.nbytes, hd.payload_len, hd.signed_len)
    run = buf[row[F.RUN_OFF]:row[F.RUN_OFF] + row[F.RUN_LEN]].decode() if row[F.RUN_OFF] >= 0 else None
    sig = buf[row[F.SIG_OFF]:row[F.SIG_OFF] + 64] if row[F.SIG_OFF] >= 0 else None
    assert (run, sig) == (hd.run, hd.signature)
    if not compiled_codec(row):
        return
    try:
        want = decode(buf, FREE, hd)
    except WireError:
        with pytest.raises(WireError):
            decode_frame(data, row, FREE)
        return
    got = decode_frame(data, row, FREE)
    assert (got.sender, got.counter, got.cell, got.x0, got.y0, got.acks, got.base, got.echo) == \
        (want.sender, want.counter, want.cell, want.x0, want.y0, want.acks, want.base, want.echo)
    assert got.values.tobytes() == want.values.tobytes(), "values differ from transport.wire.decode's"
    assert (got.present is None) == (want.present is None)
    if want.present is not None:
        assert np.array_equal(got.present, want.present)


@pytest.mark.parametrize("i", range(len(FRAMES)))
def test_every_codec_reads_as_the_reference_reads_it(i):
    _same_reading(FRAMES[i])
    _same_reading(_long_ints(FRAMES[i]))


def test_the_cases_that_decide_are_among_the_frames():
    verdicts = [int(_row(b)[0][VERDICT]) for b in FRAMES]
    assert verdicts.count(FALLBACK) == 1 and MALFORMED not in verdicts  # the non-ASCII run id only
    assert any(not compiled_codec(_row(b)[0]) for b in FRAMES)  # float32, 20 bits: the Python decoder


def test_the_value_table_is_numpys_dequantisation_to_the_bit():
    for qbits in (8, 12, 14, 16):
        codes = np.arange(1 << qbits)
        assert table(qbits).tobytes() == dequantise(codes, qbits).tobytes()
        picked = np.random.default_rng(qbits).integers(0, 1 << qbits, 1001)  # odd lengths: SIMD tails too
        assert table(qbits)[picked].tobytes() == dequantise(picked, qbits).tobytes()


@SHORT
@given(i=st.integers(0, len(FRAMES) - 1), edits=st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)),
                                                         min_size=1, max_size=4))
def test_byte_flips_read_as_the_reference_reads_them(i, edits):
    b = bytearray(FRAMES[i])
    for pos, val in edits:
        b[pos % len(b)] = val
    _same_reading(bytes(b))


@SHORT
@given(i=st.integers(0, len(FRAMES) - 1), cut=st.integers(0, 10_000), extra=st.binary(max_size=8),
       j=st.integers(0, len(FRAMES) - 1))
def test_truncations_and_splices_read_as_the_reference_reads_them(i, cut, extra, j):
    a, b = FRAMES[i], FRAMES[j]
    k = cut % (len(a) + 1)
    _same_reading(a[:k])
    _same_reading(a[:k] + extra)
    _same_reading(a[:k] + b[k % len(b):])


def _buf(sender, counter, cell, epoch=0, signer=True, value=0.5, run="r"):
    x0, y0, w, h = _window(*cell, r=2)
    return encode(Message(sender, counter, cell, x0, y0, np.full((h, w), value)), FREE, run, epoch=epoch,
                  signer=KEYS[sender] if signer else None)


def _receiver():
    return Receiver(0, FREE, radius=6, run="r", auth=TABLE)


SENDERS = {1: (6, 5), 2: (8, 8), 3: (3, 3)}


@SHORT
@given(frames=st.lists(st.tuples(st.sampled_from([1, 2, 3]), st.integers(1, 5), st.integers(0, 1),
                                 st.sampled_from(["honest", "unsigned", "other key", "garbage"])),
                       min_size=1, max_size=12))
def test_a_batch_hands_out_and_counts_what_one_by_one_offers_do(frames):
    """Batched, only a sender's newest frame is verified and decoded; the older ones are superseded
    whatever they are (one by one, ready() counts the valid ones so): so the messages handed out and
    every counter but those agree, and the frames each side counts in those three buckets too."""
    bufs = []
    for s, counter, epoch, kind in frames:
        b = _buf(s, counter, SENDERS[s], epoch, signer=kind != "unsigned", value=0.1 * counter)
        if kind == "other key":
            b = _buf(s % 3 + 1, counter, SENDERS[s], epoch)  # another member's frame on s's key
        if kind == "garbage":
            b = b[:-7] + b"\x00" * 7
        bufs.append((s, b))
    one, batch = _receiver(), _receiver()
    for s, b in bufs:
        one.offer(b, 0.0, (5, 5), key_sender=s)
    batch.offer_many([(s, b, 0.0) for s, b in bufs], (5, 5))
    got_one, got_batch = one.ready(1.0), batch.ready(1.0)
    assert [(m.sender, m.counter, m.values.tobytes()) for m in got_one] == \
        [(m.sender, m.counter, m.values.tobytes()) for m in got_batch]
    c1, c2 = one.counters.as_dict(), batch.counters.as_dict()
    judged_later = ("dropped_superseded", "dropped_unauthenticated", "dropped_malformed")
    assert {k: v for k, v in c1.items() if k not in judged_later} == {k: v for k, v in c2.items() if k not in judged_later}
    assert sum(c1[k] for k in judged_later) == sum(c2[k] for k in judged_later)
    assert c2["dropped_unauthenticated"] <= c1["dropped_unauthenticated"]


def test_a_forged_newest_frame_silences_nobody_in_a_batch():
    rx = _receiver()
    honest, forged, late = _buf(1, 4, SENDERS[1]), _buf(1, 99, SENDERS[1], signer=False), _buf(1, 5, SENDERS[1])
    rx.offer_many([(1, honest, 0.0), (1, forged, 0.0), (1, late, 0.0)], (5, 5))
    (m,) = rx.ready(1.0)
    c = rx.counters
    assert (m.sender, m.counter) == (1, 5)  # the forged counter 99 made nobody stale
    assert (c.received, c.dropped_unauthenticated, c.dropped_superseded, c.dropped_stale) == (3, 1, 1, 0)


def test_the_true_cells_table_judges_range_as_per_frame_truth_does():
    """The robot hands its world view's (ids, cells) table; a frame is judged on its key's robot's cell."""
    far, near = (20, 15), (6, 6)
    frames = [(1, _buf(1, 3, (6, 5)), 0.0), (2, _buf(2, 3, (8, 8)), 0.0), (None, _buf(3, 3, (3, 3)), 0.0)]
    per_item, table = _receiver(), _receiver()
    per_item.offer_many(frames, (5, 5), [far, near, None])
    table.offer_many(frames, (5, 5), (np.array([3, 2, 1]), np.array([[0, 0], list(near), list(far)])))
    assert per_item.counters.as_dict() == table.counters.as_dict()
    assert [m.sender for m in table.ready(1.0)] == [2, 3] and table.counters.dropped_range == 1
