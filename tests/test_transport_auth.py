"""Robot identity end to end at the Receiver: signed ViBIT frames, epochs, key files."""

import json
import os
import stat

import msgpack
import nacl.bindings
import numpy as np
import pytest

from pherocom.agent.params import ModelParams, Strategy
from pherocom.agent.robot import RobotModel
from pherocom.agent.vibit import Message
from pherocom.transport import auth
from pherocom.transport.auth import AuthError, PublicKeys, Signer, generate_keys, load_signer, robot_auth
from pherocom.transport.link import Receiver
from pherocom.transport.loss import Bernoulli, Latency
from pherocom.transport.wire import (SIGNATURE_BYTES, SIGNED_EXTRA_BYTES, WireError, decode, decode_header,
                                     encode)
from pherocom.world.maps import load_env

FREE = np.ones((20, 30), bool)
KEYS = generate_keys(range(4))
TABLE = PublicKeys.from_table(auth.public_table(KEYS))
ME = (5, 5)


def frame(sender, counter, cell=(6, 5), *, epoch=0, signer="own", run="r", value=0.5, r=2):
    """A frame naming ``sender``, signed by ``signer``: "own" = the sender's key, None = unsigned."""
    x, y = cell
    y0, x0 = max(0, y - r), max(0, x - r)
    h, w = min(FREE.shape[0], y + r + 1) - y0, min(FREE.shape[1], x + r + 1) - x0
    msg = Message(sender, counter, cell, x0, y0, np.full((h, w), value))
    if signer == "own":
        signer = KEYS[sender]
    if signer is not None and signer.robot_id != sender:  # a member signing with its own key, naming another
        body = encode(msg, FREE, run, epoch=epoch)[:-1]
        return body + b"\xc4\x40" + signer.sign(body)
    return encode(msg, FREE, run, epoch=epoch, signer=signer)


def receiver(**kw):
    return Receiver(0, FREE, radius=3, run="r", auth=TABLE, **kw)


def model(cell=ME):
    """The receiving robot's model: the one judge of what it aggregates."""
    return RobotModel(0, FREE, FREE.astype(np.int32), ModelParams(), Strategy.INERTIAL, radius=3, cell=cell, seed=1)


def state(rx):
    return dict(rx._last_in), dict(rx._last_out), rx.pending


def test_wire_sizes_and_signature_field():
    assert SIGNATURE_BYTES == nacl.bindings.crypto_sign_BYTES
    m = Message(1, 9, (6, 5), 4, 3, np.full((5, 5), 0.25))
    plain, signed = encode(m, FREE, "r", epoch=3), encode(m, FREE, "r", epoch=3, signer=KEYS[1])
    assert len(signed) - len(plain) == SIGNED_EXTRA_BYTES and signed[:-66] == plain[:-1] and plain[-1] == 0xC0
    hs, hp = decode_header(signed), decode_header(plain)
    assert (hs.epoch, hs.freshness, hs.signed_len, len(hs.signature)) == (3, (3, 9), len(signed) - 66, 64)
    assert hp.signature is None and hp.signed_len == len(plain) - 1
    assert np.array_equal(decode(signed, FREE).values, decode(plain, FREE).values)
    TABLE.verify(signed, hs)
    with pytest.raises(WireError, match="cannot sign"):
        encode(m, FREE, signer=KEYS[2])
    items = msgpack.unpackb(signed)
    items[-1] = b"\x00" * 63
    with pytest.raises(WireError, match="signature"):
        decode_header(msgpack.packb(items))
    long_form = signed[:-66] + b"\xc5\x00\x40" + signed[-64:]  # the same signature as bin16: refused
    with pytest.raises(WireError, match="signature"):
        decode_header(long_form)


def test_every_signed_bit_counts():
    """Flip any bit of a signed frame: it is malformed or unauthenticated, never taken."""
    buf = frame(1, 7)
    for i in range(len(buf) * 8):
        b = bytearray(buf)
        b[i // 8] ^= 1 << (i % 8)
        try:
            TABLE.verify(bytes(b), decode_header(bytes(b)))
        except (WireError, AuthError):
            continue
        pytest.fail(f"bit {i} of {len(buf) * 8} flipped and the frame still verified")


def test_member_cannot_speak_for_another_robot():
    """Robot 1 (a valid key) sends as robot 2: dropped unauthenticated; robot 2's state untouched."""
    rx = receiver()
    rx.offer(frame(2, 5), 0.0, ME)
    assert [m.counter for m in rx.ready(0.0)] == [5]
    before = state(rx)
    for counter in (6, 1 << 40, (1 << 63) - 1):  # newer-looking and huge counters
        rx.offer(frame(2, counter, signer=KEYS[1]), 0.1, ME)
        rx.offer(frame(2, counter, signer=None), 0.1, ME)  # or no signature at all
    c = rx.counters
    assert c.dropped_unauthenticated == 6 and c.dropped_malformed == 0 and rx.ready(1.0) == []
    assert state(rx) == before
    rx.offer(frame(2, 6), 1.0, ME)  # the genuine robot 2 is still heard
    assert [(m.sender, m.counter) for m in rx.ready(1.0)] == [(2, 6)]
    assert c.received == c.dropped_unauthenticated + 2


def test_huge_forged_counter_silences_nobody():
    """The attack of issue 9: a well-formed frame naming robot 1 with a counter near 2**62."""
    rx = receiver()
    rx.offer(frame(1, 1 << 62, signer=KEYS[3]), 0.0, ME)
    rx.offer(frame(1, 1 << 62, signer=None), 0.0, ME)
    other = Signer(1, os.urandom(32))  # a key for id 1 that is not the run's
    rx.offer(frame(1, 1 << 62, signer=other), 0.0, ME)
    assert rx.counters.dropped_unauthenticated == 3 and state(rx) == ({}, {}, 0)
    rx.offer(frame(1, 1), 0.1, ME)
    assert [(m.sender, m.counter) for m in rx.ready(0.2)] == [(1, 1)]
    assert rx.counters.dropped_stale == 0


def test_replayed_genuine_frame_is_stale():
    rx = receiver()
    old, new = frame(2, 10), frame(2, 11)
    rx.offer(old, 0.0, ME)
    rx.offer(new, 0.0, ME)
    rx.offer(old, 0.1, ME)  # replayed after a newer one
    rx.offer(new, 0.1, ME)  # replayed as is
    c = rx.counters
    assert (c.dropped_stale, c.dropped_unauthenticated) == (2, 0)
    assert [m.counter for m in rx.ready(1.0)] == [11]
    rx.offer(new, 1.0, ME)  # and after it was handed out
    assert c.dropped_stale == 3 and rx.ready(2.0) == []


def test_restarted_robot_is_heard_and_its_old_frames_are_stale():
    """Epoch 1 beats epoch 0 whatever the counter; the receiver names the restarted sender and the
    model forgets the old counter (RobotModel.forget), so it judges the new life's first message fresh."""
    rx = receiver()
    me = model()
    old = frame(2, 500, epoch=0)
    rx.offer(old, 0.0, ME)
    batch = rx.ready(0.0)
    assert rx.take_new_epochs() == []
    me.aggregate(batch)
    assert rx.account(me.verdicts) == {"accept": 1, "range": 0, "stale": 0}
    rx.offer(frame(2, 1, epoch=1), 1.0, ME)  # its counter started again
    rx.offer(old, 1.0, ME)  # the old life replayed
    rx.offer(frame(2, 1 << 40, epoch=0, signer=KEYS[1]), 1.0, ME)  # forged, old life: stale, never verified
    rx.offer(frame(2, 1, epoch=7, signer=KEYS[1]), 1.0, ME)  # forged, a later life: unauthenticated
    batch = rx.ready(1.0)
    assert [(m.sender, m.counter) for m in batch] == [(2, 1)]
    assert me.filter.verdict(batch[0], ME) == "stale"  # counter 1 <= 500: stale, unless the model forgets
    assert rx.take_new_epochs() == [2] and rx.take_new_epochs() == []
    me.forget(2)
    me.aggregate(batch)
    assert rx.account(me.verdicts) == {"accept": 1, "range": 0, "stale": 0}
    c = rx.counters
    assert (c.dropped_stale, c.dropped_unauthenticated) == (2, 1)
    assert rx._last_in[2] == (1, 1)
    rx.offer(frame(2, 2, epoch=1), 2.0, ME)  # the real second life goes on
    assert [(m.sender, m.counter) for m in rx.ready(2.0)] == [(2, 2)]


def test_restart_through_the_model():
    """A sender's new epoch reaches the model: RobotModel aggregates its first message of a new life."""
    m = load_env("E1")
    a = RobotModel(0, m.free, m.rooms, ModelParams(), Strategy.INERTIAL, radius=6, cell=(2, 2), seed=1)
    rx = Receiver(0, m.free, radius=a.radius, run="r", auth=TABLE)
    vals = np.full((5, 5), 0.5)

    def send(counter, epoch):
        buf = encode(Message(1, counter, (3, 3), 1, 1, vals), m.free, "r", epoch=epoch, signer=KEYS[1])
        rx.offer(buf, float(epoch), a.cell)
        batch = rx.ready(float(epoch))
        for s in rx.take_new_epochs():
            a.forget(s)
        out = a.aggregate(batch)
        assert rx.account(a.verdicts) == out
        return out

    assert send(900, 0)["accept"] == 1
    assert send(1, 1) == {"accept": 1, "range": 0, "stale": 0}
    assert a.aggregations == 2 and rx.counters.aggregations == 2


def test_verification_sits_after_the_cheap_checks_and_before_decoding():
    """Order: foreign, partition, range, stale, loss, then the signature, then the payload."""
    calls = []

    class Spy:
        def verify(self, buf, hd):
            calls.append(hd.sender)
            TABLE.verify(buf, hd)

    rx = Receiver(0, FREE, radius=3, run="r", auth=Spy(), loss=Bernoulli(1.0, seed=1))
    rx.offer(frame(1, 1, run="other"), 0.0, ME)  # foreign
    rx.offer(frame(1, 1, cell=(20, 5)), 0.0, ME)  # out of range
    rx.offer(frame(1, 1), 0.0, ME)  # lost
    assert calls == [] and (rx.counters.dropped_foreign, rx.counters.dropped_range, rx.counters.dropped_loss) == (1, 1, 1)
    rx.loss = Bernoulli(0.0)
    items = msgpack.unpackb(frame(1, 1, signer=None))
    items[-2] = b"\xff" * len(items[-2])  # a payload that would not decode
    body = msgpack.packb(items)[:-1]
    rx.offer(body + b"\xc4\x40" + KEYS[2].sign(body), 0.0, ME)  # signed by another key: never decoded
    assert calls == [1] and (rx.counters.dropped_unauthenticated, rx.counters.dropped_malformed) == (1, 0)
    rx.offer(body + b"\xc4\x40" + KEYS[1].sign(body), 0.0, ME)  # genuinely signed garbage: decoded, malformed
    assert rx.counters.dropped_malformed == 1 and rx._last_in == {}
    rx.offer(frame(1, 2), 0.0, ME)
    rx.offer(frame(1, 2), 0.0, ME)  # stale: not verified again
    assert calls == [1, 1, 1] and [m.counter for m in rx.ready(0.0)] == [2]


def test_unknown_sender_and_insecure_mode():
    stranger = Signer(9, os.urandom(32))
    rx = receiver()
    rx.offer(frame(9, 1, signer=stranger), 0.0, ME)
    assert rx.counters.dropped_unauthenticated == 1 and rx.ready(0.0) == []
    loose = Receiver(0, FREE, radius=3, run="r")  # auth=None: nothing verified, signed frames welcome
    loose.offer(frame(9, 1, signer=stranger), 0.0, ME)
    loose.offer(frame(1, 1, signer=None), 0.0, ME)
    assert sorted(m.sender for m in loose.ready(0.0)) == [1, 9] and loose.counters.dropped_unauthenticated == 0


def test_counting_invariant_with_forgers_and_latency():
    rx = receiver(latency=Latency(0.05, 0.03, seed=2))
    me = model()
    t = 0.0
    for k in range(1, 60):
        t += 0.01
        rx.offer(frame(1, k), t, ME)
        rx.offer(frame(2, k, signer=KEYS[1]), t, ME)  # robot 1 speaking for 2
        rx.offer(frame(3, 1 << 50, signer=None), t, ME)
        rx.offer(frame(1, max(1, k - 3)), t, ME)  # replay
        if k % 5 == 0:
            me.aggregate(rx.ready(t))
            rx.account(me.verdicts)
    me.aggregate(rx.ready(t + 1.0))
    rx.account(me.verdicts)
    c = rx.counters
    drops = sum(v for k, v in c.as_dict().items() if k.startswith("dropped_"))
    assert c.received == drops + c.aggregations + rx.pending
    assert c.dropped_unauthenticated == 2 * 59 and c.aggregations > 0 and 2 not in rx._last_in


def test_drop_cause_is_listed():
    from pherocom.transport.protocol import DROP_CAUSES

    assert "unauthenticated" in DROP_CAUSES


# -- key material -----------------------------------------------------------------------------

def test_key_files_are_private_and_named(tmp_path):
    d = tmp_path / "run" / "keys"
    cfg = auth.provision(d, range(3))
    assert sorted(cfg["vibit_keys"]) == ["0", "1", "2"] and cfg["vibit_key_dir"] == str(d)
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    for rid in range(3):
        p = auth.private_key_path(d, rid)
        assert stat.S_IMODE(p.stat().st_mode) == 0o600
        s = load_signer(p, rid)
        assert s.public_key.hex() == cfg["vibit_keys"][str(rid)]
        assert s.seed.hex() not in repr(s) and s.seed.hex() not in json.dumps(cfg)
    signer, keys = robot_auth(cfg, 1)
    assert signer.robot_id == 1 and 2 in keys and 5 not in keys
    assert robot_auth({"vibit_keys": None}, 1) == (None, None) and robot_auth({}, 1) == (None, None)
    auth.provision(d, [0])  # a new run in the same folder: the old keys are gone
    assert sorted(p.name for p in d.iterdir()) == ["robot_0.key"]


def test_bad_key_files_are_refused(tmp_path):
    d = tmp_path / "keys"
    cfg = auth.provision(d, range(2))
    p0 = auth.private_key_path(d, 0)
    with pytest.raises(AuthError, match="robot 0's, not robot 1's"):
        load_signer(p0, 1)
    foreign = auth.write_private_keys(tmp_path / "other", generate_keys([1]))[1]  # id 1, not this run's key
    with pytest.raises(AuthError, match="not robot 1's key of this run"):
        robot_auth(cfg, 1, key_file=foreign)
    os.chmod(p0, 0o640)
    with pytest.raises(AuthError, match="readable by others"):
        load_signer(p0, 0)
    bad = tmp_path / "bad.key"
    for text in ("", "{}", "[1]", '{"kind": "pherocom-vibit-key", "id": 0, "seed": "zz"}',
                 '{"kind": "pherocom-vibit-key", "id": 0, "seed": "00"}'):
        bad.write_text(text)
        os.chmod(bad, 0o600)
        with pytest.raises(AuthError):
            load_signer(bad, 0)
    with pytest.raises(AuthError, match="cannot read"):
        load_signer(tmp_path / "missing.key", 0)
    with pytest.raises(AuthError, match="--key"):
        robot_auth({"vibit_keys": cfg["vibit_keys"]}, 0)
    for table in ([1], {"x": "00"}, {"1": "zz"}, {"1": "00" * 31}):
        with pytest.raises(AuthError):
            PublicKeys.from_table(table)
