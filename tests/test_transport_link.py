"""Receiver emulation without Zenoh: order of checks, counting, latency, model integration."""

import random

import msgpack
import numpy as np
import pytest

from pherocom.agent.params import ModelParams, Strategy
from pherocom.agent.robot import RobotModel
from pherocom.agent.vibit import Message, effective_radius
from pherocom.transport.link import Counters, RadioRange, Receiver, parse_partition
from pherocom.transport.loss import Bernoulli, GilbertElliott, Latency
from pherocom.transport.wire import encode
from pherocom.world.maps import load_env

FREE = np.ones((20, 30), bool)
FREE[10, :] = False
FREE[10, 5] = True  # a doorway


def _buf(sender, counter, cell, r=2, free=FREE, run=None, value=0.5):
    x, y = cell
    y0, x0 = max(0, y - r), max(0, x - r)
    h, w = min(free.shape[0], y + r + 1) - y0, min(free.shape[1], x + r + 1) - x0
    return encode(Message(sender, counter, cell, x0, y0, np.full((h, w), value)), free, run=run)


def _dropped(c):
    return sum(v for k, v in c.as_dict().items() if k.startswith("dropped_"))


def test_order_of_checks_and_counting():
    rx = Receiver(0, FREE, radius=3, run="a")
    me = (5, 5)
    rx.offer(_buf(0, 1, (5, 5), run="a"), 0.0, me)  # own: ignored
    rx.offer(b"\x00garbage", 0.0, me)
    rx.offer(_buf(1, 1, (6, 5), run="b"), 0.0, me)  # other run
    rx.offer(_buf(1, 1, (6, 5), free=np.ones((20, 31), bool), run="a"), 0.0, me)  # other map
    rx.offer(_buf(1, 1, (9, 5), run="a"), 0.0, me)  # stated cell out of range
    rx.offer(_buf(2, 1, (6, 5), run="a"), 0.0, me, sender_cell_truth=(12, 5))  # true pose out of range
    rx.offer(_buf(3, 1, (20, 5), run="a"), 0.0, me, sender_cell_truth=(6, 6))  # true pose in range
    rx.offer(_buf(4, 5, (6, 5), run="a"), 0.0, me)
    rx.offer(_buf(4, 5, (6, 5), run="a"), 0.0, me)  # duplicate: stale
    rx.offer(_buf(4, 3, (6, 5), run="a"), 0.0, me)  # older: stale
    c = rx.counters
    assert (c.received, c.dropped_malformed, c.dropped_foreign, c.dropped_range, c.dropped_stale) == (9, 1, 2, 2, 2)
    msgs = rx.ready(0.0)
    assert [(m.sender, m.counter) for m in msgs] == [(3, 1), (4, 5)]
    assert rx.ready(1.0) == []


def test_partition_cuts_across_groups_only_and_heals():
    rx = Receiver(0, FREE, radius=3)
    rx.partition = parse_partition("0,1/2")
    me = (5, 5)
    rx.offer(_buf(1, 1, (6, 5)), 0.0, me)  # same group
    rx.offer(_buf(2, 1, (6, 5)), 0.0, me)  # other group
    rx.offer(_buf(3, 1, (6, 5)), 0.0, me)  # unlisted: the rest, another group than 0's
    rx.offer(_buf(2, 2, (20, 5)), 0.0, me)  # cut before the range is even looked at
    c = rx.counters
    assert (c.received, c.dropped_partition, c.dropped_range) == (4, 3, 0)
    assert [m.sender for m in rx.ready(0.0)] == [1]
    rx.partition = parse_partition("heal")
    rx.offer(_buf(2, 3, (6, 5)), 1.0, me)
    assert [m.sender for m in rx.ready(1.0)] == [2] and c.dropped_partition == 3


def test_range_is_checked_before_the_payload():
    good = _buf(1, 1, (20, 5))
    items = msgpack.unpackb(good)
    items[-2] = b"\xff" * len(items[-2])  # valid frame, broken payload
    bad = msgpack.packb(items, use_bin_type=True)
    rx = Receiver(0, FREE, radius=3)
    rx.offer(bad, 0.0, (5, 5))  # out of range: never decoded
    assert (rx.counters.dropped_range, rx.counters.dropped_malformed) == (1, 0)
    rx.offer(bad, 0.0, (19, 5))  # in range: decoded, malformed, and not remembered as accepted
    assert rx.counters.dropped_malformed == 1
    rx.offer(good, 0.0, (19, 5))
    assert [m.sender for m in rx.ready(0.0)] == [1]


def test_metric_and_radius_zero():
    assert RadioRange(3).reaches((0, 0), (3, 3)) and not RadioRange(3, "metres").reaches((0, 0), (3, 3))
    assert RadioRange(3, "metres", cell_size=0.1, range_m=0.5).reaches((0, 0), (3, 3))
    assert RadioRange(3, "metres", 0.1).reaches((0.0, 0.0), (1.8, 2.4))  # exactly 3 cells = 0.3 m
    with pytest.raises(ValueError, match="metric"):
        RadioRange(3, "feet")
    rx = Receiver(0, FREE, radius=0)
    rx.offer(_buf(1, 1, (5, 5)), 0.0, (5, 5))
    assert rx.counters.dropped_range == 1
    rx = Receiver(0, FREE, radius=3, metric="metres")
    rx.offer(_buf(1, 1, (8, 8)), 0.0, (5, 5))  # Chebyshev 3, Euclidean 4.2
    assert rx.counters.dropped_range == 1


def test_loss_is_applied_after_range_and_freshness():
    rx = Receiver(0, FREE, radius=3, loss=Bernoulli(1.0))
    rx.offer(_buf(1, 1, (19, 5)), 0.0, (5, 5))
    rx.offer(_buf(2, 1, (6, 5)), 0.0, (5, 5))
    assert (rx.counters.dropped_range, rx.counters.dropped_loss) == (1, 1)
    rx.offer(_buf(2, 1, (6, 5)), 0.0, (5, 5))  # lost messages are not 'seen': lost again, not stale
    assert (rx.counters.dropped_loss, rx.counters.dropped_stale) == (2, 0)


def test_latency_supersede_and_reorder():
    rx = Receiver(0, FREE, radius=3, latency=Latency(0.1))
    for k in (1, 2, 3):
        rx.offer(_buf(1, k, (6, 5)), 0.01 * k, (5, 5))
    assert rx.ready(0.05) == [] and rx.pending == 3
    msgs = rx.ready(0.2)
    assert [m.counter for m in msgs] == [3] and rx.counters.dropped_superseded == 2 and rx.pending == 0
    # jitter lets a newer message overtake: the older one, due later, is stale
    class Scripted:  # delays 0.5 s then 0 s
        delays = [0.5, 0.0]

        def sample(self):
            return self.delays.pop(0)

    rx = Receiver(0, FREE, radius=3, latency=Scripted())
    rx.offer(_buf(1, 1, (6, 5)), 0.0, (5, 5))
    rx.offer(_buf(1, 2, (6, 5)), 0.0, (5, 5))
    assert [m.counter for m in rx.ready(0.1)] == [2]
    assert rx.ready(1.0) == [] and rx.counters.dropped_stale == 1


def test_account_counts_model_verdicts_once():
    rx = Receiver(0, FREE, radius=3)
    bufs = {s: _buf(s, 4, (5 + s, 5)) for s in (1, 2, 3)}
    for s, b in bufs.items():
        rx.offer(b, 0.0, (5, 5))
    msgs = rx.ready(0.0)
    # moved: sender 3 (stated cell 8,5) now out of range
    model = RobotModel(0, FREE, FREE.astype(np.int32), ModelParams(), Strategy.INERTIAL, 3, (4, 5), seed=1)
    model.filter.mark(Message(2, 9, (0, 0), 0, 0, np.zeros((1, 1))))  # the model already has a newer one from 2
    verdicts = model.aggregate(msgs)  # the model judges once ...
    assert [(m.sender, v) for m, v in model.verdicts] == [(1, "accept"), (2, "stale"), (3, "range")]
    out = rx.account(model.verdicts)  # ... and the receiver counts its verdicts
    assert out == verdicts == {"accept": 1, "range": 1, "stale": 1}
    c = rx.counters
    assert (c.aggregations, c.dropped_range, c.dropped_stale) == (1, 1, 1) and model.aggregations == 1
    assert c.bytes_aggregated == len(bufs[1]) and c.cells_received == msgs[0].n_cells
    assert c.received == _dropped(c) + c.aggregations + rx.pending
    with pytest.raises(KeyError):
        rx.nbytes(Message(5, 1, (0, 0), 0, 0, np.zeros((1, 1))))


def test_counters_dict_and_sent():
    c = Counters()
    c.sent(300)
    c.sent(200)
    d = c.as_dict()
    assert d["disseminations"] == 2 and d["bytes_sent"] == 500
    assert set(d) >= {"received", "aggregations", "bytes_aggregated", "cells_received", "dropped_loss",
                      "dropped_range", "dropped_stale", "dropped_malformed", "dropped_foreign"}


def test_swarm_through_receivers_matches_invariant_and_spreads_pheromone():
    """Robots run the model with every message going through encode -> Receiver -> account."""
    m = load_env("E1")
    p = ModelParams(beta=0.005)
    starts = [(2, 2), (27, 2), (27, 17), (5, 15)]
    radius = effective_radius(6, m.free.shape)
    robots = [RobotModel(i, m.free, m.rooms, p, Strategy.INERTIAL, 6, c, seed=3) for i, c in enumerate(starts)]
    rxs = [Receiver(i, m.free, radius, loss=GilbertElliott(0.1, 0.3, seed=i), latency=Latency(0.02, 0.01, seed=i),
                    run="t") for i in range(4)]
    rnd = random.Random(1)
    t = 0.0
    for _step in range(300):
        t += 0.01
        occupied = np.zeros_like(m.free)
        for i in rnd.sample(range(4), 4):
            rob, rx = robots[i], rxs[i]
            msgs = rx.ready(t)
            for s in rx.take_new_epochs():
                rob.forget(s)
            target, out = rob.cycle(msgs, occupied)
            rx.account(rob.verdicts)
            occupied[target[1], target[0]] = True
            rob.move(target)
            if out is not None:
                buf = encode(out, m.free, run="t")
                rx.counters.sent(len(buf))
                for j in range(4):  # broadcast: everyone's subscriber gets it (own ones are ignored)
                    rxs[j].offer(buf, t, robots[j].cell)
    total_agg = 0
    for rob, rx in zip(robots, rxs):
        c = rx.counters
        assert c.received == _dropped(c) + c.aggregations + rx.pending
        assert c.aggregations == rob.aggregations and c.cells_received == rob.cells_received
        assert c.disseminations == 300 and c.bytes_sent > 0
        assert c.dropped_loss > 0 and c.dropped_range > 0
        total_agg += c.aggregations
    assert total_agg > 0


def test_viewer_plots_every_drop_cause():
    from pherocom.tools.viewer import DROP_CAUSES

    assert DROP_CAUSES == tuple(k[len("dropped_"):] for k in Counters().as_dict() if k.startswith("dropped_"))


def test_the_key_names_the_sender_and_a_window_stays_within_its_radius():
    """Issue 19's holes found with robot 1's real credentials: robot k may put only on
    ``vibit/*/k`` (the router's ACL), so a frame on robot 1's key naming robot 2 is unauthenticated
    whatever it carries; and a window larger than the run's r_t window around its stated cell (here
    the whole map stated at the victim's neighbour cell) is malformed, never merged."""
    rx = Receiver(0, FREE, radius=3)
    me = (5, 5)
    rx.offer(_buf(2, 1, (6, 5), r=3), 0.0, me, key_sender=1)  # robot 1 speaking for robot 2
    rx.offer(_buf(0, 1, (6, 5), r=3), 0.0, me, key_sender=1)  # ... or for the receiver itself
    whole = encode(Message(1, 2, (6, 5), 0, 0, np.ones(FREE.shape)), FREE)
    rx.offer(whole, 0.0, me, key_sender=1)
    rx.offer(_buf(1, 3, (6, 5), r=4), 0.0, me, key_sender=1)  # one cell beyond r_t = 3
    rx.offer(_buf(1, 4, (6, 5), r=3), 0.0, me, key_sender=1)  # its own, as it should be
    rx.offer(_buf(1, 5, (6, 5), r=3), 0.0, me, key_sender=0)  # on the receiver's own key: its own echo
    c = rx.counters
    assert (c.received, c.dropped_unauthenticated, c.dropped_malformed) == (5, 2, 2)
    got = rx.ready(1.0)
    assert [(m.sender, m.counter) for m in got] == [(1, 4)]
    model = RobotModel(0, FREE, FREE.astype(np.int32), ModelParams(), Strategy.INERTIAL, 3, me, seed=1)
    model.aggregate(got)
    assert rx.account(model.verdicts)["accept"] == 1
    # a window clipped by the map's edge still fits
    rx2 = Receiver(0, FREE, radius=3)
    rx2.offer(_buf(1, 1, (0, 0), r=3), 0.0, (1, 1), key_sender=1)
    assert len(rx2.ready(1.0)) == 1
