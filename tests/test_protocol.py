"""Control-plane codecs (transport.protocol): every payload of the key space round-trips, keeps its
wire bytes, and every garbage, truncated, foreign or malformed payload raises ProtocolError only."""

import re
import subprocess
import sys
import zlib

import msgpack
import numpy as np
import pytest

from pherocom.agent.params import PSI_MAX, PSI_MIN
from pherocom.transport import protocol as P
from pherocom.transport.keys import Keys
from pherocom.transport.protocol import (
    ARRIVED, BLOCKED, CODECS, AggEvent, Arrival, Cmd, CmdAdd, CmdForget, CmdLoss, CmdPartition, CmdStart, CmdStop,
    Counters, PheromoneMap, Poses, ProtocolError, RobotStatus, Target, WorldStatus,
)


def _packb(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _i2(rows) -> bytes:
    return np.asarray(rows, "<i2").tobytes()


ROBOT_STATUS = dict(
    id=3, pid=4242, incarnation=1, state="running", final=False, steps=17, cell=[4, 5], strategy=2,
    counters=Counters(disseminations=5, bytes_sent=900).as_dict(), heard=11, bytes_heard=2000, pending=0,
    blocked=1, invalid=0, step_timeouts=0, world_waits=0, clock=512.25, clock_rate=1.01, subscriptions=4,
    qbits=8, ring_full=0, cpu_s=0.75, rss=12_000_000, time=1.7e9, host="h1", nonce="a1b2c3")
WORLD_STATUS = dict(state="running", pid=42, sim_time=3.5, task_points=2, steps=40, robots=[0, 1], physics_steps=105,
                    lag_dropped_s=0.0, wall_s=1.25, effective_speedup=2.8, cpu_s=0.5, rss=1000,
                    robot_steps=[25, 15], refused={"wall": 2})  # the last two since issue 20
CELLS, TARGETS = [[2, 3], [5, 5]], [[-1, -1], [5, 6]]
XY = np.array([[0.25, 0.35], [1.05, 0.15]], np.float32)  # float32 on the wire: exact round trip

# (a value, its wire document as of the commit before the codecs: the same bytes)
WIRE = [
    (Target(12, 3, 4), [12, 3, 4]),
    (Arrival(7, BLOCKED, (2, 3), 1.5, [0, 4], np.array(CELLS), np.array(TARGETS)),
     {"k": 7, "s": 1, "c": [2, 3], "t": 1.5, "ids": [0, 4], "cells": _i2(CELLS), "targets": _i2(TARGETS)}),
    (Poses(1.5, 7, True, [0, 2], XY, [0.0, 1.0], np.array(CELLS), np.array(TARGETS), 4, 9),
     {"t": 1.5, "n": 7, "run": True, "ids": [0, 2], "xy": XY.astype("<f4").tobytes(),
      "th": np.array([0.0, 1.0], "<f4").tobytes(), "c": _i2(CELLS), "g": _i2(TARGETS), "tp": 4, "k": 9}),
    (AggEvent(1, 9, [(0, 12), (2, 7)]), {"r": 1, "k": 9, "from": [(0, 12), (2, 7)]}),
    (RobotStatus(**ROBOT_STATUS), ROBOT_STATUS),
    (RobotStatus(**{**ROBOT_STATUS, "cell": None, "cpu_s": None, "rss": None, "final": True}),
     {**ROBOT_STATUS, "cell": None, "cpu_s": None, "rss": None, "final": True}),
    (WorldStatus(**WORLD_STATUS), WORLD_STATUS),
    (WorldStatus(**{**WORLD_STATUS, "effective_speedup": None}), {**WORLD_STATUS, "effective_speedup": None}),
    (CmdStart(), {"op": "start"}),
    (CmdStop(), {"op": "stop"}),
    (CmdStop("a1b2", "robot id 3 is taken by another process"),
     {"op": "stop", "nonce": "a1b2", "why": "robot id 3 is taken by another process"}),
    (CmdAdd([3, 4]), {"op": "add", "ids": [3, 4]}),
    (CmdLoss("ge:0.05,0.2"), {"op": "loss", "spec": "ge:0.05,0.2"}),
    (CmdLoss(""), {"op": "loss", "spec": ""}),
    (CmdPartition("0,1/2"), {"op": "partition", "spec": "0,1/2"}),
    (CmdForget(2), {"op": "forget", "sender": 2}),
    (Target(1, 3, 4, inc=2), [1, 3, 4, 2]),  # a restarted robot's first step (issue 20)
]
PSI = 10 ** np.random.default_rng(1).uniform(-5, 0, size=(8, 12))
MAP = PheromoneMap(5, 100, PSI, final=True)
VALUES = [v for v, _ in WIRE] + [MAP]


def _same(a, b) -> bool:
    """Field by field, arrays by value (the codecs holding arrays do not define ==)."""
    if type(a) is not type(b):
        return False
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not np.array_equal(np.asarray(x), np.asarray(y)):
                return False
        elif (list(x) if isinstance(x, tuple) else x) != (list(y) if isinstance(y, tuple) else y):
            return False
    return True


@pytest.mark.parametrize("value, doc", WIRE, ids=[type(v).__name__ for v, _ in WIRE])
def test_wire_bytes_unchanged_and_round_trip(value, doc):
    buf = value.encode()
    assert buf == _packb(doc)
    back = type(value).decode(buf)
    assert _same(back, value), (back, value)
    if isinstance(value, Cmd):
        assert _same(Cmd.decode(buf), value)  # the union reads every command


def test_map_round_trip_and_wire():
    buf = MAP.encode()
    doc = msgpack.unpackb(buf)
    assert list(doc) == ["id", "k", "h", "w", "final", "q"] and (doc["h"], doc["w"]) == PSI.shape
    q = np.frombuffer(zlib.decompress(doc["q"]), "<u2")
    ends = PheromoneMap(0, 0, np.array([[PSI_MIN, PSI_MAX]])).encode()
    assert q.size == PSI.size and np.frombuffer(zlib.decompress(msgpack.unpackb(ends)["q"]), "<u2").tolist() == [0, 65535]
    m = PheromoneMap.decode(buf)
    assert (m.robot_id, m.step, m.final) == (5, 100, True) and np.allclose(m.psi, PSI, rtol=2e-4)
    assert not PheromoneMap.decode(PheromoneMap(5, 1, PSI).encode()).final


def test_decoded_world_views():
    a = Arrival.decode(WIRE[1][0].encode())
    assert a.cells_by_id() == {0: (2, 3), 4: (5, 5)} and a.targets_by_id() == {4: (5, 6)} and a.cell == (2, 3)
    p = Poses.decode(WIRE[2][0].encode())
    assert p.running and p.ids == [0, 2] and (p.task_points, p.steps) == (4, 9) and np.allclose(p.xy, XY)
    assert p.cells_by_id() == {0: (2, 3), 2: (5, 5)} and p.targets_by_id() == {2: (5, 6)}
    old = _packb({k: v for k, v in WIRE[2][1].items() if k not in ("tp", "k")})  # tp and k are optional
    assert (Poses.decode(old).task_points, Poses.decode(old).steps) == (0, 0)
    assert AggEvent.decode(WIRE[3][0].encode()).senders == [0, 2]


# -- garbage ------------------------------------------------------------------------------------------
NOT_PAYLOADS = [b"", b"\xc1", b"\xff\x00", b"garbage", b"\x93\x01", _packb(None), _packb(7), _packb("x"), _packb([]),
                _packb({}), _packb([1, 2, 3, 4, 5]), msgpack.packb(msgpack.ExtType(1, b"xx"))]
OPTIONAL = {Poses: {"tp", "k"}, PheromoneMap: {"final"}, CmdStop: {"nonce", "why"}, CmdLoss: {"spec"},
            WorldStatus: {"robot_steps", "refused"},
            CmdPartition: {"spec"}}


def _rejects(codec, buf) -> None:
    with pytest.raises(ProtocolError, match=r"^bad .* payload$"):
        codec.decode(buf)


def _mutants(value):
    """Malformed variants of a value's wire document: each field missing (unless optional) and each
    field of the wrong type or shape."""
    doc = msgpack.unpackb(value.encode())
    if isinstance(doc, list):
        yield from ([*doc[:2]], [*doc, 5, 6], [doc[0], "x", doc[2]], [doc[0], 1.5, doc[2]], [True, doc[1], doc[2]],
                    [*doc[:3], "x"])
        return
    for k, v in doc.items():
        if k not in OPTIONAL.get(type(value), ()):
            yield {x: y for x, y in doc.items() if x != k}
        yield {**doc, k: 7 if isinstance(v, str) else "x"}
        if isinstance(v, bytes):
            yield {**doc, k: v[:-1]}  # an array of the wrong size
        if isinstance(v, list) and v:
            yield {**doc, k: [*v[:-1], "x"]}
    if "ids" in doc and isinstance(value, (Arrival, Poses)):  # more robots than rows
        yield {**doc, "ids": [*doc["ids"], 9]}
    if "s" in doc:
        yield {**doc, "s": 3}


@pytest.mark.parametrize("value", VALUES, ids=lambda v: type(v).__name__)
def test_garbage_truncated_foreign_and_malformed_raise_only_protocol_error(value):
    codec = type(value)
    buf = value.encode()
    for bad in NOT_PAYLOADS:
        _rejects(codec, bad)
    for n in range(len(buf)):  # every truncation
        _rejects(codec, buf[:n])
    for other in VALUES:  # another key's payload
        if type(other) is not codec and not (isinstance(value, Cmd) and isinstance(other, Cmd)):
            _rejects(codec, other.encode())
    for doc in _mutants(value):
        _rejects(codec, _packb(doc))
    if isinstance(value, Cmd):
        _rejects(Cmd, _packb({"op": "launch"}))
        for other in VALUES:  # CmdX.decode reads an X only
            if isinstance(other, Cmd) and type(other) is not codec:
                _rejects(codec, other.encode())


def test_a_record_never_sends_what_its_decode_refuses():
    with pytest.raises(TypeError, match="CmdLoss.spec"):
        CmdLoss(0.3).encode()
    with pytest.raises(TypeError, match="RobotStatus.state"):
        RobotStatus(**{**ROBOT_STATUS, "state": None}).encode()


# -- the one table of the key space --------------------------------------------------------------------
def _table_keys() -> list[str]:
    head = P.__doc__.split("Key space of a run")[1]
    return re.findall(r"^``([^`]+)``", head, flags=re.M)


def test_the_key_table_covers_every_key_and_codec():
    rows = _table_keys()
    k = Keys("r1")
    built = [k.vibit((1, 1), 2), k.poses, k.world_status, k.target(2), k.arrival(2), k.status(2), k.map(2), k.agg(2),
             k.cmd_world, k.cmd_robots, k.cmd_robot(2), k.ctl_key("stop"), k.config, k.alive(2, "a1")]
    patterns = [re.compile(re.sub(r"<[^>]+>", r"[^/]+", r)) for r in rows]
    for key in built:
        rel = key.removeprefix("pherocom/r1/")
        assert sum(bool(p.fullmatch(rel)) for p in patterns) == 1, (rel, rows)
    assert len(rows) == len(built)  # no row for a key nobody builds
    table = P.__doc__.split("Key space of a run")[1]
    for codec in CODECS:
        assert f":class:`{codec.__name__}`" in table, codec


def test_light_no_numba_no_zenoh():
    code = ("import sys, pherocom.transport.protocol, pherocom.transport.keys; "
            "print(sorted(m for m in ('numba', 'zenoh') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_statuses_are_plain_dicts_for_files():
    st = RobotStatus(**ROBOT_STATUS)
    assert st.as_dict() == ROBOT_STATUS and list(st.as_dict()) == list(ROBOT_STATUS)
    assert WorldStatus.decode(WorldStatus(**WORLD_STATUS).encode()).as_dict() == WORLD_STATUS
    assert ARRIVED == 0  # the arrival statuses are wire values
