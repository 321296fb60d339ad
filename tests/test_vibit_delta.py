"""ViBIT 'delta' (issue 12): the frame kind, the sender's rule in both engines, the byte count."""

import math
import random
from dataclasses import replace

import numpy as np
import pytest

from pherocom.agent.params import ModelParams, Strategy
from pherocom.agent.pheromone import window
from pherocom.agent.robot import RobotModel
from pherocom.agent.vibit import Message
from pherocom.agent.vibit_rule import VibitRule
from pherocom.transport import wire
from pherocom.transport.auth import generate_keys
from pherocom.transport.link import Receiver
from pherocom.transport.loss import PerFrame, parse_loss
from pherocom.transport.wire import CODEC_DELTA, PSI_MIN, WireError, decode, decode_header, encode
from pherocom.world import vibit, vibit_delta
from pherocom.world.maps import load_env
from pherocom.world.mass import MassConfig, run_one

from test_one_model import python_lockstep

R = 13


@pytest.fixture(scope="module")
def windows():
    """27x27 windows of real E4 maps (after 3,000 steps) with random 'new cell' masks."""
    free = load_env("E4").free
    res = run_one(MassConfig.of(env="E4", robots=12, strategies="552", radius=R, steps=3000, record_trails=True), 1)
    rng = np.random.default_rng(5)
    out = []
    for g in range(12):
        x, y = (int(v) for v in res.trails[-1, g])
        y0, x0, hh, ww = window(y, x, R, *free.shape)
        vals = np.maximum(res.heatmaps[g].astype(np.float64)[y0:y0 + hh, x0:x0 + ww], PSI_MIN)
        for frac in (0.0, 0.02, 0.2, 0.9):
            present = rng.random((hh, ww)) < frac
            present[y - y0, x - x0] = frac > 0
            v = np.where(present, vals, PSI_MIN)
            out.append(Message(g, 3000 + g, (x, y), x0, y0, v, present))
    return free, res, out


def test_delta_frames_round_trip(windows):
    free, _, msgs = windows
    for m in msgs:
        buf = encode(m, free, run="r")
        hd = decode_header(buf)
        assert hd.codec == CODEC_DELTA and hd.qbits == wire.DEFAULT_QBITS
        got = decode(buf, free, hd)
        carried = m.present & free[m.y0:m.y0 + m.values.shape[0], m.x0:m.x0 + m.values.shape[1]]
        np.testing.assert_array_equal(got.present, carried)
        assert got.n_cells == carried.sum()
        assert np.all(got.values[~carried] == PSI_MIN)  # raise nothing in a max-merge
        v, g = m.values[carried], got.values[carried]
        assert np.all(g <= v) and np.allclose(g, v, rtol=wire.max_rel_error(wire.DEFAULT_QBITS), atol=0)
    # a delta carries a fraction of the bytes of the window it comes from
    full = encode(Message(0, 1, msgs[3].cell, msgs[3].x0, msgs[3].y0, msgs[3].values), free)
    assert len(encode(msgs[1], free)) < len(full) / 4


def test_signed_delta_frame_is_65_bytes_longer_and_verifies(windows):
    free, _, msgs = windows
    m = msgs[2]
    key = generate_keys([m.sender])[m.sender]
    signed, plain = encode(m, free, run="r", signer=key), encode(m, free, run="r")
    assert len(signed) - len(plain) == wire.SIGNED_EXTRA_BYTES
    np.testing.assert_array_equal(decode(signed, free).values, decode(plain, free).values)


def _only_wire_errors(buf, free):
    try:
        m = decode(buf, free, decode_header(buf))
    except WireError as e:
        assert str(e)
        return None
    assert np.all(m.values >= PSI_MIN) and np.all(m.values <= 1.0)
    return m


def test_fuzzed_delta_frames_raise_only_wire_errors(windows):
    free, _, msgs = windows
    rnd = random.Random(3)
    for valid in (encode(msgs[1], free), encode(msgs[2], free), encode(msgs[0], free)):
        for k in range(len(valid)):
            assert _only_wire_errors(valid[:k], free) is None
        for i in range(len(valid) * 8):
            b = bytearray(valid)
            b[i // 8] ^= 1 << (i % 8)
            _only_wire_errors(bytes(b), free)
        for _ in range(300):
            b = bytearray(valid)
            for _ in range(rnd.randrange(1, 5)):
                b[rnd.randrange(28, len(b))] = rnd.randrange(256)
            _only_wire_errors(bytes(b), free)


def test_a_malformed_delta_frame_is_dropped_and_counted(windows):
    free, _, msgs = windows
    m = msgs[2]
    buf = bytearray(encode(m, free))
    buf[-3] ^= 0xFF  # inside the payload: the header is fine, the bit stream is not
    rx = Receiver(99, free, radius=R)
    rx.offer(bytes(buf), 0.0, my_cell=m.cell)
    rx.offer(encode(msgs[6], free), 0.0, my_cell=msgs[6].cell)
    got = rx.ready(0.0)
    assert [g.sender for g in got] == [msgs[6].sender] and got[0].present is not None
    assert rx.counters.dropped_malformed == 1


def test_encode_refuses_a_float32_delta(windows):
    free, _, msgs = windows
    with pytest.raises(WireError, match="codec"):
        encode(msgs[1], free, codec=wire.CODEC_F32)


def test_engine_byte_count_is_the_encoders(windows):
    """world/vibit_delta.message_bytes (in the kernel) equals len(encode(...)) for full and delta frames."""
    free, res, _ = windows
    h, w = free.shape
    dx = vibit.new_rule_state(12, free.shape, R, "delta", 20, 50, wire.DEFAULT_QBITS, 1, 0.0, 1)
    S = res.heatmaps[3].astype(np.float64)
    rng = np.random.default_rng(2)
    for k in range(40):
        ys, xs = np.nonzero(free)
        p = int(rng.integers(len(ys)))
        y, x = int(ys[p]), int(xs[p])
        y0, x0, hh, ww = window(y, x, R, h, w)
        c = 5 + k
        full = k % 4 == 0
        dx.full[3] = full
        pres = rng.random((hh, ww)) < 0.1
        dx.stamp[3, y0:y0 + hh, x0:x0 + ww] = np.where(pres, c, c - 1)
        got = vibit_delta.message_bytes(dx, 3, c, S, 1.0, free, y, x, y0, x0, hh, ww)
        vals = S[y0:y0 + hh, x0:x0 + ww]
        msg = Message(3, c, (x, y), x0, y0, vals if full else np.where(pres, vals, PSI_MIN), None if full else pres)
        assert got == len(encode(msg, free)), k


RULES = [(0, 50, 2, True, True, True), (7, 3, 1, True, True, True), (0, 1000, 3, True, False, True),
         (20, 50, 1, False, False, False)]  # the last: the rule before catch-up, entering cells and quiet


@pytest.mark.parametrize("rule", RULES, ids=[str(r) for r in RULES])
def test_robot_model_and_kernel_run_the_same_delta(rule, monkeypatch):
    """The robot process's model (RobotModel) and the lockstep kernel send and merge the same cells."""
    import pherocom.agent.robot as ar

    period, gap, repeat, catch, enter, quiet = rule
    cfg = MassConfig.of(env="E1", robots=3, strategies="552", radius=6, steps=1500, record_trails=True,
                        vibit=VibitRule("delta", period, gap, repeat, catch, enter, quiet))
    k = run_one(cfg, 11)
    orig = ar.RobotModel.__init__
    monkeypatch.setattr(ar.RobotModel, "__init__", lambda self, *a, **kw: orig(self, *a, **kw, vibit=VibitRule("delta", *rule)))
    trails, aggs, cells = python_lockstep(cfg, 11)
    np.testing.assert_array_equal(k.trails, trails)
    assert k.aggregations.sum() == aggs and k.cells_received.sum() == cells
    full = run_one(MassConfig.of(env="E1", robots=3, strategies="552", radius=6, steps=1500), 11)
    assert cells < full.cells_received.sum() / 3  # it does send less


def test_accounting_does_not_change_the_run():
    """Counting bytes (full window) leaves the paper's run as it is."""
    base = MassConfig.of(env="E1", robots=3, strategies="552", radius=6, steps=3000)
    a = run_one(base, 4)
    b = run_one(replace(base, seeds=(1,), bytes_every=1), 4)
    assert a.task_points == b.task_points and np.array_equal(a.tp_steps, b.tp_steps)
    assert np.array_equal(a.cells_received, b.cells_received)
    assert b.vibit["counted"] == int(b.disseminations.sum()) and b.vibit["full_fraction"] == 1.0
    assert b.vibit["bytes_per_dissemination"] - b.vibit["bytes_per_dissemination_unsigned"] == 65


@pytest.mark.parametrize("variant", ["full", "delta"])
def test_sampled_byte_count_is_unbiased(variant):
    """1 in 5 disseminations (hash-sampled) estimates the mean of all of them within 4 standard errors."""
    kw = dict(env="E1", robots=3, strategies="552", radius=6, steps=4000, vibit=VibitRule(variant))
    every = [run_one(MassConfig.of(**kw, bytes_every=1), s).vibit for s in (1, 2, 3)]
    some = [run_one(MassConfig.of(**kw, bytes_every=5), s).vibit for s in (1, 2, 3)]
    for a, b in zip(every, some):
        assert 0.15 < b["counted"] / a["counted"] < 0.25
        mean, var = a["bytes"] / a["counted"], a["bytes_sq"] / a["counted"] - (a["bytes"] / a["counted"]) ** 2
        se = math.sqrt(var / b["counted"] * (1 - b["counted"] / a["counted"]))
        assert abs(b["bytes"] / b["counted"] - mean) <= 4 * se + 1e-9


def test_per_frame_loss_in_the_engine_follows_the_frames():
    """With loss per frame, full windows (6 frames) lose about 1-(1-p)**6 of the receptions, deltas fewer."""
    kw = dict(env="E1", robots=3, strategies="552", radius=6, steps=4000, bytes_every=1, frame_loss=0.1)
    full, delta = run_one(MassConfig.of(**kw), 2), run_one(MassConfig.of(**kw, vibit=VibitRule("delta")), 2)
    for r in (full, delta):
        lost = r.vibit["lost_receptions"]
        tried = lost + int(r.aggregations.sum())
        frames = r.vibit["frames_per_dissemination"]
        assert abs(lost / tried - (1 - 0.9 ** frames)) < 0.1
    assert delta.vibit["lost_receptions"] / (delta.vibit["lost_receptions"] + delta.aggregations.sum()) < \
        full.vibit["lost_receptions"] / (full.vibit["lost_receptions"] + full.aggregations.sum())
    again = run_one(MassConfig.of(**kw), 2)
    assert again.task_points == full.task_points and again.vibit == full.vibit  # deterministic


def test_swarm_loss_per_frame():
    m = parse_loss("frame:0.3", seed=1)
    assert isinstance(m, PerFrame)
    n = 20000
    assert abs(sum(m.drop(90) for _ in range(n)) / n - 0.3) < 0.02
    assert abs(sum(m.drop(560) for _ in range(n)) / n - (1 - 0.7 ** 6)) < 0.02


def _delta_robot(i, cell, gap=50, rule=(2, True, True, True), radius=None):
    m = load_env("E1")
    return RobotModel(i, m.free, m.rooms, ModelParams(), Strategy.INERTIAL, radius=radius, cell=cell, seed=i + 1,
                      vibit=VibitRule("delta", 0, gap, *rule))


def _carried(msg):
    """The cells (y, x) a message carries."""
    pres = np.ones(msg.values.shape, bool) if msg.present is None else msg.present
    ys, xs = np.nonzero(pres)
    return set(zip((ys + msg.y0).tolist(), (xs + msg.x0).tolist()))


def _silence(a, b, gap):
    """a meets b (two full windows), hears nothing for gap - 1 steps, then b again: (its first two
    messages, the cells of its window that rose since b last heard it, its next message)."""
    firsts = []
    for _ in range(2):
        target, m = a.cycle([b.disseminate()])
        a.move(target)
        firsts.append(m)
    before = a.S.copy()
    for _ in range(gap - 1):
        a.move(a.cycle([])[0])
    nxt = a.cycle([b.disseminate()])[1]
    h, w = nxt.values.shape
    ys, xs = np.nonzero(a.S[nxt.y0:nxt.y0 + h, nxt.x0:nxt.x0 + w] != before[nxt.y0:nxt.y0 + h, nxt.x0:nxt.x0 + w])
    return firsts, set(zip((ys + nxt.y0).tolist(), (xs + nxt.x0).tolist())), nxt


@pytest.mark.parametrize("gap", [1, 2, 3, 6, 15])
def test_a_robot_heard_again_gets_every_cell_that_rose_meanwhile(gap):
    """Out of range for a few steps (or one message overwritten by turn order), a neighbour gets, in
    the sender's next message and the one after, every cell that rose since it last heard the
    sender: the catch-up, not a full window."""
    a, b = _delta_robot(0, (2, 2)), _delta_robot(1, (3, 2))
    firsts, rose, nxt = _silence(a, b, gap)
    assert all(m.present is None for m in firsts)  # a new neighbour: the whole window, twice
    assert nxt.present is not None and nxt.n_cells < nxt.values.size  # not a full window
    assert len(rose) > 1 and rose <= _carried(nxt)
    if gap > 2:  # and in the message after it too, in case that one is missed (turn order)
        assert rose <= _carried(a.cycle([b.disseminate()])[1])
    if gap == 2:  # the rule of before (only the cells new now) loses some
        _, rose1, nxt1 = _silence(*(_delta_robot(k, c, rule=(1, False, False, False)) for k, c in ((0, (2, 2)), (1, (3, 2)))), 2)
        assert rose1 - _carried(nxt1)


def test_a_robot_alone_sends_no_cells_and_a_new_neighbour_gets_two_full_windows():
    a = _delta_robot(0, (2, 2), gap=10)
    msgs = []
    for _ in range(12):
        target, m = a.cycle([])
        a.move(target)
        msgs.append(m)
    assert all(m.present is not None and m.n_cells == 0 for m in msgs)  # nobody heard: nothing carried
    b = _delta_robot(1, (3, 2), gap=10)
    met = [a.cycle([b.disseminate()])[1] for _ in range(3)]
    assert [m.present is None for m in met] == [True, True, False]


def test_a_robot_unheard_for_gap_steps_gets_a_full_window():
    a, b = _delta_robot(0, (2, 2), gap=10), _delta_robot(1, (3, 2), gap=10)
    assert _silence(a, b, 9)[2].present is not None
    a, b = _delta_robot(0, (2, 2), gap=10), _delta_robot(1, (3, 2), gap=10)
    assert _silence(a, b, 10)[2].present is None


def test_cells_entering_the_window_are_carried():
    """The sender moved: the cells its window gained (what it knew before) go out with the rises
    (here a robot that speaks even alone: the ablation quiet = False)."""
    a = _delta_robot(0, (2, 2), rule=(2, True, True, False), radius=3)
    prev = None
    for _ in range(30):
        target, m = a.cycle([])
        if prev is not None:
            h, w = m.values.shape
            ph, pw = prev.values.shape
            new = {(y, x) for y in range(m.y0, m.y0 + h) for x in range(m.x0, m.x0 + w)
                   if not (prev.y0 <= y < prev.y0 + ph and prev.x0 <= x < prev.x0 + pw)}
            if new:
                assert new <= _carried(m) and m.present is not None  # a delta, not a full window
                return
        prev = m
        a.move(target)
    pytest.fail("the window never gained a cell")


def test_a_delta_of_full_windows_is_the_full_window():
    """With a full window every message ('delta', period 1) the run is the paper's, step for step."""
    kw = dict(env="E1", robots=3, strategies="552", radius=6, steps=3000, record_trails=True)
    full, every = run_one(MassConfig.of(**kw), 5), run_one(MassConfig.of(**kw, vibit=VibitRule("delta", period=1)), 5)
    np.testing.assert_array_equal(full.trails, every.trails)
    assert full.task_points == every.task_points and np.array_equal(full.cells_received, every.cells_received)
