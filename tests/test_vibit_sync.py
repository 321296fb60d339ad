"""ViBIT 'sync' (issue 12): a delta kept exact by acknowledgements riding on the broadcasts.

The invariant the rule rests on: a receiver *in step* with a sender has, on every cell of the
sender's window, at least the sender's value, so a full window would raise nothing. These
tests check it in the kernel (over a whole E4 team), in the robot process's model (under
random loss), that both engines run the same rule step for step, and the frame kind on the wire.
"""

import random
from dataclasses import replace

import numpy as np
import pytest

from pherocom.agent.params import ModelParams, Strategy
from pherocom.agent.robot import RobotModel
from pherocom.agent.vibit import Message
from pherocom.agent.vibit_rule import VibitRule
from pherocom.transport import wire
from pherocom.transport.auth import generate_keys
from pherocom.transport.wire import CODEC_SYNC, PSI_MIN, WireError, decode, decode_header, encode
from pherocom.world import vibit_diagnosis as D
from pherocom.world.maps import load_env
from pherocom.world.mass import MassConfig, run_one

from test_one_model import python_lockstep


def _robot(i, cell, radius=3):
    m = load_env("E1")
    return RobotModel(i, m.free, m.rooms, ModelParams(), Strategy.INERTIAL, radius=radius, cell=cell, seed=i + 1,
                      vibit=VibitRule("sync"))


def _raised_by_full(receiver: RobotModel, msg: Message, sender_vals: np.ndarray) -> int:
    """Cells of msg's window that the sender's whole window (``sender_vals``) would raise at the
    receiver by more than two evaporation steps (turn order: the receiver may have evaporated once
    more than the sender since it took the cell)."""
    h, w = msg.values.shape
    mine = receiver.psi()[msg.y0:msg.y0 + h, msg.x0:msg.x0 + w]
    return int(np.count_nonzero(sender_vals > mine / (1 - receiver.params.beta) ** 2 + 1e-12))


def test_kernel_receiver_in_step_lacks_nothing():
    """Over a whole E4 team (12 robots, r_t 13), no merge leaves a receiver in step short of a cell
    that a full window would have raised; receivers not yet in step do lack some (the check can fail)."""
    cfg = MassConfig.of(env="E4", robots=12, strategies="552", radius=13, steps=4000, vibit=VibitRule("sync"), diagnose=True)
    dg = np.array(run_one(cfg, 3).vibit["diagnosis"])
    assert dg[D.D_RX] > 10_000
    assert dg[D.D_TAKEN] == 0
    assert dg[D.D_GAP] > 0
    delta = np.array(run_one(replace(cfg, vibit=VibitRule("delta")), 3).vibit["diagnosis"])
    assert dg[D.D_GAP] / dg[D.D_RX] < delta[1:6].sum() / delta[D.D_RX]  # and it lacks less than 'delta'


@pytest.mark.parametrize("loss", [0.0, 0.3, 0.7])
def test_robot_model_receiver_in_step_lacks_nothing_under_loss(loss):
    """Three robot models in range of each other with messages lost at random: whenever a merge
    leaves the receiver in step with the sender, a full window would have raised nothing."""
    rnd = random.Random(int(loss * 10))
    bots = [_robot(0, (2, 2), 8), _robot(1, (4, 2), 8), _robot(2, (3, 4), 8)]
    latest: list[Message | None] = [None] * 3
    full_of: dict[int, np.ndarray] = {}
    checked = in_step = 0
    for _ in range(600):
        for i in rnd.sample(range(3), 3):
            me = bots[i]
            heard = [m for m in latest if m is not None and m.sender != i and rnd.random() >= loss]
            me.aggregate(heard)  # RobotModel.cycle, with the check right after the merges
            for m in heard:
                if me.sender.took.get(m.sender) != m.counter or me.sender.heard[m.sender] != me.steps:
                    continue  # not accepted now (out of range, or taken before)
                checked += 1
                if me.sender.in_step.get(m.sender) == m.counter:
                    assert _raised_by_full(me, m, full_of[m.sender]) == 0, (i, m.sender, m.counter, m.base)
                    in_step += 1
            target = me.decide()
            me.deposit()
            me.evaporate()
            msg = me.disseminate()
            me.steps += 1
            if msg is not None:
                h, w = msg.values.shape
                full_of[i] = me.psi()[msg.y0:msg.y0 + h, msg.x0:msg.x0 + w].copy()
            latest[i] = msg
            me.move(target)
    assert checked > 100 and in_step > checked * (0.5 if loss < 0.5 else 0.05)


def _kernel_and_robot_models_agree(cfg, seed, monkeypatch):
    """The kernel's run and a lockstep loop of RobotModels running 'sync': same trails and counts.
    Returns the cells the models received."""
    import pherocom.agent.robot as ar

    k = run_one(cfg, seed)
    orig = ar.RobotModel.__init__
    monkeypatch.setattr(ar.RobotModel, "__init__", lambda self, *a, **kw: orig(self, *a, **kw, vibit=VibitRule("sync")))
    trails, aggs, cells = python_lockstep(cfg, seed)
    np.testing.assert_array_equal(k.trails, trails)
    assert k.aggregations.sum() == aggs and k.cells_received.sum() == cells
    return cells


def test_robot_model_and_kernel_run_the_same_sync(monkeypatch):
    """The robot process's model (RobotModel) and the lockstep kernel send and merge the same cells."""
    cfg = MassConfig.of(env="E1", robots=3, strategies="552", radius=6, steps=1500, record_trails=True, vibit=VibitRule("sync"))
    cells = _kernel_and_robot_models_agree(cfg, 11, monkeypatch)
    full = run_one(MassConfig.of(env="E1", robots=3, strategies="552", radius=6, steps=1500), 11)
    assert cells < full.cells_received.sum() / 3  # it does send less


def test_kernel_marking_by_events_equals_the_robot_models_scan(monkeypatch):
    """The kernel visits only the cells that can change or be carried (world/vibit_sync.py
    _mark_sync_events); the robot model scans the whole window (agent.vibit_sync.mark_sync). At a high
    evaporation rate (0.5) the grids renormalise every 500 steps (whole windows), six robots
    meet and part often (old bases: the logs, and the scan when they do not reach back)."""
    cfg = MassConfig.of(env="E1", robots=6, strategies="552", radius=4, steps=1200, beta=0.5, record_trails=True,
                        vibit=VibitRule("sync"))
    _kernel_and_robot_models_agree(cfg, 5, monkeypatch)


def test_alone_nothing_then_a_full_window_then_deltas():
    """A robot nobody hears carries no cell; one that starts hearing it (and says so in its acks)
    gets a full window, then deltas once its acks say it is in step."""
    a, b = _robot(0, (2, 2), 6), _robot(1, (3, 2), 6)
    for _ in range(5):
        target, m = a.cycle([])
        a.move(target)
        assert m.present is not None and m.n_cells == 0 and m.acks == ()
    kinds = []
    mb = b.disseminate()
    for _ in range(6):
        ta, ma = a.cycle([mb])
        tb, mb = b.cycle([ma])
        a.move(ta), b.move(tb)
        kinds.append("full" if ma.present is None else "delta")
    assert kinds[0] == "delta"  # b's first message does not name a yet: a does not know b hears it
    assert "full" in kinds[:3] and kinds[-1] == "delta"
    assert b.sender.in_step[0] == ma.counter and ma.n_cells < ma.values.size


def test_sync_frames_round_trip_and_sign():
    m = load_env("E4")
    rng = np.random.default_rng(1)
    vals = rng.uniform(PSI_MIN, 1.0, (27, 27))
    present = rng.random((27, 27)) < 0.1
    acks = ((2, 1000, 998, True), (7, 1003, 0, False), (300, 5, 5, True))
    for base, pres, echo in ((0, None, False), (990, present, True), (990, present, False),
                             (1001, np.zeros((27, 27), bool), False)):
        v = vals if pres is None else np.where(pres, vals, PSI_MIN)
        msg = Message(3, 1001, (20, 20), 7, 7, v, pres, acks, base, echo)
        buf = encode(msg, m.free)
        hd = decode_header(buf)
        got = decode(buf, m.free, hd)
        assert hd.codec == CODEC_SYNC and got.acks == acks and got.base == base and got.echo == echo
        assert (got.present is None) == (pres is None)
        sent = m.free[7:34, 7:34] if pres is None else m.free[7:34, 7:34] & pres
        assert np.allclose(got.values[sent], v[sent], rtol=wire.max_rel_error(wire.DEFAULT_QBITS), atol=0)
    signed = encode(msg, m.free, signer=generate_keys([3])[3])
    assert len(signed) - len(buf) == wire.SIGNED_EXTRA_BYTES


@pytest.mark.parametrize("bad,why", [
    (dict(base=0, present=np.ones((3, 3), bool)), "sync base"), (dict(base=8), "sync base"),
    (dict(acks=((2, 5, 1, True), (1, 5, 1, True))), "bad ack"), (dict(acks=((1, 5, 6, False),)), "bad ack"),
    (dict(acks=((1, 0, 0, False),)), "bad ack")])
def test_encode_refuses_a_bad_sync_message(bad, why):
    kw = dict(sender=3, counter=7, cell=(1, 1), x0=0, y0=0, values=np.full((3, 3), 0.5), present=np.ones((3, 3), bool),
              acks=(), base=3) | bad
    with pytest.raises(WireError, match=why):
        encode(Message(**kw))


def test_fuzzed_sync_frames_raise_only_wire_errors():
    free = load_env("E1").free
    msg = Message(1, 400, (3, 3), 0, 0, np.full((7, 7), 0.3), np.eye(7, dtype=bool), ((0, 399, 398, True), (2, 401, 0, False)), 395, True)
    buf = bytearray(encode(msg, free))
    rnd = random.Random(3)
    kinds = set()
    for _ in range(3000):
        b = bytearray(buf)
        for _ in range(rnd.randint(1, 3)):
            b[rnd.randrange(len(b))] = rnd.randrange(256)
        try:
            decode(bytes(b), free)
            kinds.add("ok")
        except WireError:
            kinds.add("error")
    assert kinds == {"ok", "error"}


def test_engine_byte_count_is_the_encoders_for_sync():
    """In a run the kernel's count of every sync frame's bytes (acks included) equals the encoder's:
    the robot model runs the same rule, so its messages' encoded lengths must match the kernel's total."""
    cfg = MassConfig.of(env="E1", robots=3, strategies="552", radius=6, steps=600, vibit=VibitRule("sync"), bytes_every=1)
    k = run_one(cfg, 11)
    free = cfg.gridmap.free
    import pherocom.agent.robot as ar
    sizes = []
    orig = ar.RobotModel.disseminate

    def counted(self):
        m = orig(self)
        if m is not None:
            sizes.append(len(encode(m, free, qbits=cfg.wire_qbits)))
        return m

    mp = pytest.MonkeyPatch()
    orig_init = ar.RobotModel.__init__
    mp.setattr(ar.RobotModel, "__init__", lambda self, *a, **kw: orig_init(self, *a, **kw, vibit=VibitRule("sync")))
    mp.setattr(ar.RobotModel, "disseminate", counted)
    try:
        python_lockstep(cfg, 11)
    finally:
        mp.undo()
    assert k.vibit["counted"] == len(sizes) and k.vibit["bytes"] == sum(sizes)


def _paired(env, robots, radius, seeds, steps=None, every=16):
    kw = dict(env=env, robots=robots, strategies="552", radius=radius, seeds=tuple(range(1, seeds + 1)),
              bytes_every=every, **({"steps": steps} if steps else {}))
    from pherocom.world.mass import run_many
    out = {}
    for v in ("full", "sync"):
        rs = list(run_many(MassConfig.of(**kw, vibit=VibitRule(v)), workers=2))
        tp = np.array([r.task_points for r in rs], float)
        b = sum(r.vibit["bytes"] for r in rs) / sum(r.vibit["counted"] for r in rs)
        out[v] = (tp.mean(), tp.std(ddof=1) / np.sqrt(len(tp)), b)
    return out


def _check_same_task_points_fewer_bytes(out, share):
    (mf, sf, bf), (ms, ss, bs) = out["full"], out["sync"]
    z = (ms - mf) / np.hypot(sf, ss)
    assert abs(z) < 3.5, out  # statistically indistinguishable (3.5 standard errors of the difference)
    assert bs < share * bf, out


@pytest.mark.slow  # 9 s of mass runs (make test-slow)
def test_sync_keeps_the_task_points_for_a_fraction_of_the_bytes_on_e1():
    """E1/3/552/r_t 6, 60 seeds of 10,000 steps each way: the same task-points within the spread
    of the seeds, for under half the bytes of the full window (unsigned frames, counted 1 in 16)."""
    _check_same_task_points_fewer_bytes(_paired("E1", 3, 6, 60), 0.5)


@pytest.mark.slow
def test_sync_keeps_the_task_points_for_a_fraction_of_the_bytes_on_e4():
    """Issue 12's setup, E4/12/552/r_t 13, 30 seeds of 120,000 steps each way (about 5 minutes):
    the same task-points within the spread of the seeds, at under a fifth of the full window's bytes."""
    _check_same_task_points_fewer_bytes(_paired("E4", 12, 13, 30, every=64), 0.2)
