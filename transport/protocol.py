"""The control plane of the distributed swarm: the one table of a run's key space and a typed
codec for every payload on it besides ViBIT, shared by the world server, the robot processes,
the launcher, the viewer and ``pherocom ctl``.

Imported by every child process, so it stays light (msgpack, numpy, zlib; no zenoh, no
numba). Key builders and parsers are ``transport.keys.Keys`` / ``parse_*_key``; the ViBIT
wire format is ``transport.wire``.

Key space of a run: everything lives under ``pherocom/<run>/``; payloads are msgpack unless
noted, each with its codec here (``encode() -> bytes``, ``decode(buf)``, which raises only
:class:`ProtocolError` for garbage, truncated or foreign payloads).

==========================  ======================  ================================================
key                         from -> to              payload
==========================  ======================  ================================================
``vibit/<tx>_<ty>/<id>``    robot -> robots in      ViBIT message (``transport.wire``), on the
                            range                   region (tile) of the sender's cell; robots
                                                    subscribe to the tiles their radius covers
                                                    (``transport.keys``), so Zenoh routes a message
                                                    only to robots that may be in range
``world/poses``             world -> viewers,       :class:`Poses`, ``pose_hz`` per wall second
                            robots                  (robots stop listening once running)
``world/status``            world -> launcher,      :class:`WorldStatus`, 2 Hz (robots take it as
                            viewers, robots         the world's heartbeat, undecoded)
``robot/<id>/target``       robot -> world          :class:`Target`: ``[step, x, y]``, the cell of
                                                    its step; re-sent while the world is silent
``robot/<id>/arrival``      world -> robot,         :class:`Arrival`: the step ended (arrived,
                            viewers                 blocked or invalid), with every robot's cell
``robot/<id>/status``       robot -> launcher,      :class:`RobotStatus`, 2 Hz and once more at the
                            viewers                 end (``final``)
``robot/<id>/map``          robot -> launcher,      :class:`PheromoneMap`, 1 Hz and once more at the
                            viewers                 end (``final``)
``robot/<id>/agg``          robot -> viewers        :class:`AggEvent`, per cycle with aggregations
``alive/robot/<id>/<n>``    robot -> launcher       a liveliness token, no payload (``<n>``: the
                            (liveliness)            process's nonce), held while its session lives:
                                                    its DELETE tells the launcher the process is gone
                                                    (deploy/presence.py)
``cmd/world``               launcher -> world       :class:`Cmd`: :class:`CmdStart`,
                                                    :class:`CmdStop`, :class:`CmdAdd`
``cmd/robots``              launcher -> every       :class:`Cmd`: :class:`CmdStop`,
                            robot                   :class:`CmdLoss`, :class:`CmdPartition`
``cmd/robot/<id>``          launcher -> one robot   :class:`Cmd`: :class:`CmdStop` (with a
                                                    ``nonce``: only that process obeys),
                                                    :class:`CmdLoss`, :class:`CmdPartition`,
                                                    :class:`CmdForget`
``ctl/<command>``           ``pherocom ctl`` ->     a query of the launcher's queryable; query
                            launcher                payload (``transport.control.Command.payload``)
                                                    and reply are JSON (``deploy/ctl.py``)
``config``                  children on other       a query of the launcher's queryable; the reply
                            hosts -> launcher       is the run configuration: the SwarmSpec's JSON
                                                    (world/specs.py) and the remote ids ``taken``
                                                    (``transport.node.fetch_config``)
==========================  ======================  ================================================

>>> Target.decode(Target(12, 3, 4).encode())
Target(step=12, x=3, y=4, inc=0)
>>> Cmd.decode(CmdStop(nonce="a1").encode())
CmdStop(nonce='a1', why=None)
>>> Arrival.decode(b"garbage")
Traceback (most recent call last):
pherocom.transport.protocol.ProtocolError: bad arrival payload
"""

from __future__ import annotations

import functools
import math
import types
import typing
import zlib
from collections.abc import MutableMapping
from dataclasses import MISSING, dataclass, field, fields
from typing import ClassVar, TypeVar

import msgpack
import numpy as np

from pherocom.agent.params import PSI_MAX, PSI_MIN

# Arrival statuses the world sends a robot for its current target.
ARRIVED, BLOCKED, INVALID = 0, 1, 2
STATUS_NAMES = {ARRIVED: "arrived", BLOCKED: "blocked", INVALID: "invalid"}


class ProtocolError(ValueError):
    """A payload that is not what its key carries: garbage, truncated, foreign or malformed."""


# -- a robot's communication counters (in its status) ---------------------------------
@dataclass
class Counters:
    """Communication counters of one robot (bytes are real encoded bytes)."""

    disseminations: int = 0
    bytes_sent: int = 0
    received: int = 0
    aggregations: int = 0
    bytes_aggregated: int = 0
    cells_received: int = 0
    dropped_loss: int = 0
    dropped_range: int = 0
    dropped_stale: int = 0
    dropped_superseded: int = 0
    dropped_malformed: int = 0
    dropped_foreign: int = 0
    dropped_partition: int = 0
    dropped_unauthenticated: int = 0  # ViBIT frame not signed by the robot it names (transport.auth)
    dropped_flood: int = 0  # a sender's frames beyond what a robot can send (transport.link.FloodGate)
    dropped_radio: int = 0  # lost to the radio model: a wall in the way, or noise (agent/radio.py)

    def as_dict(self) -> dict[str, int]:
        return {k: getattr(self, k) for k in COUNTER_NAMES}  # asdict's deep copy cost ~0.1 ms per status

    def sent(self, nbytes: int) -> None:
        """One dissemination of ``nbytes`` bytes."""
        self.disseminations += 1
        self.bytes_sent += int(nbytes)


COUNTER_NAMES = tuple(f.name for f in fields(Counters))
# the causes a receiver drops a message for (Counters.dropped_<cause>)
DROP_CAUSES = tuple(f.name.removeprefix("dropped_") for f in fields(Counters) if f.name.startswith("dropped_"))


MAX_MAP_CELLS = 1 << 20  # a map payload larger than this is refused before decompressing

# -- the codec machinery ----------------------------------------------------------------
# what reading a decoded msgpack document can raise when it is not the expected shape
_SHAPE_ERRORS = (ValueError, KeyError, TypeError, IndexError, AttributeError, OverflowError, zlib.error)


def _pack(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _unpack(buf: bytes, what: str):
    """The msgpack document of a payload (bin fields of at most 16 MB); ProtocolError if it is none."""
    try:
        return msgpack.unpackb(buf, raw=False, strict_map_key=False, max_bin_len=16 << 20)
    except Exception:  # noqa: BLE001 - msgpack raises many types
        raise ProtocolError(f"bad {what} payload") from None


class _Payload:
    """A codec: ``encode()`` packs ``self._out()``; ``decode`` unpacks and calls ``_read``."""

    __slots__ = ()
    WHAT: ClassVar[str]

    def encode(self) -> bytes:
        return _pack(self._out())

    @classmethod
    def decode(cls, buf: bytes):
        """The payload in ``buf``; ProtocolError for anything else."""
        doc = _unpack(buf, cls.WHAT)
        try:
            return cls._read(doc)
        except _SHAPE_ERRORS:
            raise ProtocolError(f"bad {cls.WHAT} payload") from None

    def _out(self):
        raise NotImplementedError

    @classmethod
    def _read(cls, doc):
        raise NotImplementedError


def _int(v) -> int:
    """An int of the document (bool and float are not)."""
    if type(v) is not int:
        raise TypeError("not an int")
    return v


def _num(v) -> float:
    if type(v) not in (int, float):
        raise TypeError("not a number")
    return float(v)


def _cell(v) -> tuple[int, int]:
    if type(v) is not list or len(v) != 2:
        raise TypeError("not a cell")
    return _int(v[0]), _int(v[1])


def _ids(v) -> list[int]:
    if type(v) is not list:
        raise TypeError("not a list of ids")
    return [_int(i) for i in v]


def _rows(buf, n: int, dtype: str, width: int = 2) -> np.ndarray:
    """An (n, width) array (or (n,) for width 0) of a bin field; ValueError if the size differs."""
    if type(buf) is not bytes:
        raise TypeError("not a bin field")
    a = np.frombuffer(buf, dtype)
    return a.reshape(n, width) if width else a.reshape(n)


def _i2(a) -> bytes:
    return np.asarray(a, "<i2").tobytes()


def _by_id(ids, rows: np.ndarray, skip_none: bool = False) -> dict[int, tuple[int, int]]:
    """``{id: (x, y)}`` of (N, 2) rows in ``ids`` order; ``skip_none`` drops the -1 (no target) rows."""
    return {int(i): (int(rows[k, 0]), int(rows[k, 1])) for k, i in enumerate(ids) if not skip_none or rows[k, 0] >= 0}


@functools.cache
def _hints(cls) -> dict:
    return typing.get_type_hints(cls)


@functools.cache
def _field_names(cls) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))


@functools.cache
def _shape(hint) -> tuple:
    """(origin, args) of an annotation, once per annotation (typing's calls cost most of a status)."""
    return typing.get_origin(hint), typing.get_args(hint)


def _conforms(v, hint) -> bool:
    """Whether a value has the type of a field annotation, as msgpack carries it (a bool is no
    number, an int is a float, a tuple a list)."""
    origin, args = _shape(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_conforms(v, h) for h in args)
    if origin is list:
        (item,) = args
        return isinstance(v, (list, tuple)) and all(_conforms(x, item) for x in v)
    if origin is dict:
        key, val = args
        return isinstance(v, dict) and all(isinstance(k, key) and _conforms(x, val) for k, x in v.items())
    if hint in (int, float):
        return isinstance(v, (int, float) if hint is float else int) and not isinstance(v, bool)
    return isinstance(v, hint)


class _Record(_Payload):
    """A msgpack map whose keys are the dataclass fields, in field order (so the order of the
    bytes is the order of the declaration). A field with a default may be missing; others must be
    there with the annotated type. ``OMIT_NONE``: fields that are None are left out."""

    __slots__ = ()
    OMIT_NONE: ClassVar[bool] = False

    def as_dict(self) -> dict:
        return {n: getattr(self, n) for n in _field_names(type(self))}

    def _out(self) -> dict:
        d = self.as_dict()
        hints = _hints(type(self))
        for k, v in d.items():  # never send what the receiver's decode would refuse
            if not _conforms(v, hints[k]):
                raise TypeError(f"{type(self).__name__}.{k} = {v!r} is not {hints[k]}")
        return {k: v for k, v in d.items() if v is not None} if self.OMIT_NONE else d

    @classmethod
    def _read(cls, doc):
        if type(doc) is not dict:
            raise TypeError("not a map")
        hints, vals = _hints(cls), {}
        for f in fields(cls):
            if f.name not in doc and f.default is not MISSING:
                continue
            v = doc[f.name]
            if not _conforms(v, hints[f.name]):
                raise TypeError(f"field {f.name}")
            vals[f.name] = v
        return cls(**vals)


# -- target (robot -> world) ------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Target(_Payload):
    """The cell ``(x, y)`` a robot drives to in its step ``step`` of its process ``inc`` (the
    incarnation: a restarted robot numbers its steps from 1 again). Wire: ``[step, x, y]``, or
    ``[step, x, y, inc]`` when ``inc`` is not 0.

    >>> Target.decode(Target(3, 1, 2, inc=1).encode()), Target(3, 1, 2).encode() == _pack([3, 1, 2])
    (Target(step=3, x=1, y=2, inc=1), True)
    """

    step: int
    x: int
    y: int
    inc: int = 0
    WHAT: ClassVar[str] = "target"

    def _out(self) -> list[int]:
        out = [int(self.step), int(self.x), int(self.y)]
        return out + [int(self.inc)] if self.inc else out

    @classmethod
    def _read(cls, doc) -> Target:
        if type(doc) is not list or len(doc) not in (3, 4):
            raise TypeError("not [step, x, y(, inc)]")
        return cls(*map(_int, doc))


# -- arrival (world -> robot) -----------------------------------------------------------------
class _EveryRobot(_Payload):
    """A payload with every robot's true ``cells`` and motion ``targets`` ((N, 2) (x, y) rows in
    ``ids`` order, -1 = no target)."""

    __slots__ = ()

    def cells_by_id(self) -> dict[int, tuple[int, int]]:
        return _by_id(self.ids, self.cells)

    def targets_by_id(self) -> dict[int, tuple[int, int]]:
        """Robots with a motion target only."""
        return _by_id(self.ids, self.targets, skip_none=True)


@dataclass(frozen=True, slots=True, eq=False)
class Arrival(_EveryRobot):
    """The end of a robot's step: ``status`` (ARRIVED, BLOCKED, INVALID), its true ``cell``, and
    every robot's true cell and motion target (int16 on the wire).

    Wire: ``{k: step, s: status, c: [x, y], t: sim time, ids, cells, targets}``.

    >>> a = Arrival.decode(Arrival(7, BLOCKED, (2, 3), 1.5, [0, 4], np.array([[2, 3], [5, 5]]),
    ...                            np.array([[-1, -1], [5, 6]])).encode())
    >>> a.step, STATUS_NAMES[a.status], a.cell, a.cells_by_id(), a.targets_by_id()
    (7, 'blocked', (2, 3), {0: (2, 3), 4: (5, 5)}, {4: (5, 6)})
    """

    step: int
    status: int
    cell: tuple[int, int]
    sim_time: float
    ids: list[int]
    cells: np.ndarray
    targets: np.ndarray
    WHAT: ClassVar[str] = "arrival"

    def _out(self) -> dict:
        return {"k": int(self.step), "s": int(self.status), "c": [int(self.cell[0]), int(self.cell[1])],
                "t": float(self.sim_time), "ids": list(self.ids),
                "cells": _i2(self.cells), "targets": _i2(self.targets)}

    @classmethod
    def _read(cls, d) -> Arrival:
        ids = _ids(d["ids"])
        status = _int(d["s"])
        if status not in STATUS_NAMES:
            raise ValueError("unknown status")
        return cls(_int(d["k"]), status, _cell(d["c"]), _num(d["t"]), ids,
                   _rows(d["cells"], len(ids), "<i2"), _rows(d["targets"], len(ids), "<i2"))


# -- poses (world -> everybody) -----------------------------------------------------------------
@dataclass(frozen=True, slots=True, eq=False)
class Poses(_EveryRobot):
    """Every robot's pose: ``xy`` (N, 2) metres (x right, y down), ``headings`` (N,) radians,
    ``cells``/``targets`` (N, 2) int (x, y) (-1 = no target), in ``ids`` order.

    Wire: ``{t, n: seq, run: running, ids, xy: <f4, th: <f4, c: <i2, g: <i2, tp, k: steps}``.

    >>> p = Poses.decode(Poses(1.5, 7, True, [0, 2], np.array([[0.25, 0.35], [1.05, 0.15]]), [0.0, 1.0],
    ...                        np.array([[2, 3], [10, 1]]), np.array([[3, 3], [-1, -1]]), 4).encode())
    >>> p.ids, p.cells_by_id(), p.targets_by_id(), p.task_points, p.steps
    ([0, 2], {0: (2, 3), 2: (10, 1)}, {0: (3, 3)}, 4, 0)
    """

    sim_time: float
    seq: int
    running: bool
    ids: list[int]
    xy: np.ndarray
    headings: np.ndarray
    cells: np.ndarray
    targets: np.ndarray
    task_points: int = 0
    steps: int = 0
    WHAT: ClassVar[str] = "poses"

    def _out(self) -> dict:
        return {"t": float(self.sim_time), "n": int(self.seq), "run": bool(self.running),
                "ids": list(self.ids), "xy": np.asarray(self.xy, "<f4").tobytes(),
                "th": np.asarray(self.headings, "<f4").tobytes(), "c": _i2(self.cells), "g": _i2(self.targets),
                "tp": int(self.task_points), "k": int(self.steps)}

    @classmethod
    def _read(cls, d) -> Poses:
        ids = _ids(d["ids"])
        n = len(ids)
        if type(d["run"]) is not bool:
            raise TypeError("running")
        return cls(_num(d["t"]), _int(d["n"]), d["run"], ids, _rows(d["xy"], n, "<f4"), _rows(d["th"], n, "<f4", 0),
                   _rows(d["c"], n, "<i2"), _rows(d["g"], n, "<i2"), _int(d.get("tp", 0)), _int(d.get("k", 0)))


# -- pheromone maps (robot -> viewers / launcher) -------------------------------------------------
_LOG_SPAN = math.log(PSI_MAX / PSI_MIN)


@dataclass(frozen=True, slots=True, eq=False)
class PheromoneMap(_Payload):
    """A robot's whole map ``psi`` (H, W) at its step ``step``, log-quantised to uint16 (relative
    error < 1.8e-4) and zlib-compressed. Wire: ``{id, k: step, h, w, final, q}``.

    >>> m = PheromoneMap.decode(PheromoneMap(3, 40, np.full((2, 4), 0.5), final=True).encode())
    >>> m.robot_id, m.step, m.final, m.psi.shape, bool(abs(m.psi[0, 0] - 0.5) < 1e-3)
    (3, 40, True, (2, 4), True)
    >>> PheromoneMap.decode(b"garbage")
    Traceback (most recent call last):
    pherocom.transport.protocol.ProtocolError: bad map payload
    """

    robot_id: int
    step: int
    psi: np.ndarray
    final: bool = False
    WHAT: ClassVar[str] = "map"

    def _out(self) -> dict:
        p = np.clip(np.asarray(self.psi, np.float64), PSI_MIN, PSI_MAX)
        q = np.rint(np.log(p / PSI_MIN) * (65535.0 / _LOG_SPAN)).astype("<u2")
        h, w = p.shape
        return {"id": int(self.robot_id), "k": int(self.step), "h": h, "w": w, "final": bool(self.final),
                "q": zlib.compress(q.tobytes(), 1)}

    @classmethod
    def _read(cls, d) -> PheromoneMap:
        h, w = _int(d["h"]), _int(d["w"])
        if not (0 < h and 0 < w and h * w <= MAX_MAP_CELLS) or type(d["q"]) is not bytes:
            raise ValueError("map size")
        # bounded by the stated size: a small zlib bomb must not expand into gigabytes
        z = zlib.decompressobj()
        raw = z.decompress(d["q"], 2 * h * w)
        if z.unconsumed_tail or not z.eof:
            raise ValueError("map data longer than its size, or truncated")
        q = np.frombuffer(raw, "<u2").reshape(h, w)
        psi = PSI_MIN * np.exp(q.astype(np.float64) * (_LOG_SPAN / 65535.0))
        final = d.get("final", False)
        if type(final) is not bool:
            raise TypeError("final")
        return cls(_int(d["id"]), _int(d["k"]), psi, final)

    @staticmethod
    def robot_id_of(buf: bytes) -> int:
        """The robot id a map payload names, without decompressing it; ProtocolError if unreadable.

        >>> PheromoneMap.robot_id_of(PheromoneMap(3, 40, np.full((2, 4), 0.5)).encode())
        3
        """
        try:
            return _int(_unpack(buf, "map")["id"])
        except _SHAPE_ERRORS:
            raise ProtocolError("bad map payload") from None


# -- aggregation events (robot -> viewers) ---------------------------------------------------------
@dataclass(frozen=True, slots=True)
class AggEvent(_Payload):
    """The ViBIT messages robot ``receiver`` aggregated in its step ``step``: ``(sender, counter)``
    pairs, and the senders whose frames the radio model lost since its last event (``--radio``).
    Wire: ``{r: receiver, k: step, from: [[sender, counter], ...], lost: [sender, ...]}`` (``lost``
    only when some are).

    >>> e = AggEvent.decode(AggEvent(1, 9, [(0, 12), (2, 7)], [3]).encode())
    >>> e.senders, e.lost, AggEvent.decode(AggEvent(1, 9, [(0, 12)]).encode()).lost
    ([0, 2], [3], [])
    """

    receiver: int
    step: int
    accepted: list[tuple[int, int]]
    lost: list[int] = field(default_factory=list)
    WHAT: ClassVar[str] = "agg"

    def _out(self) -> dict:
        d = {"r": int(self.receiver), "k": int(self.step), "from": [[int(s), int(c)] for s, c in self.accepted]}
        if self.lost:
            d["lost"] = [int(s) for s in self.lost]
        return d

    @classmethod
    def _read(cls, d) -> AggEvent:
        pairs = d["from"]
        if type(pairs) is not list:
            raise TypeError("from")
        lost = d.get("lost", [])
        if type(lost) is not list:
            raise TypeError("lost")
        return cls(_int(d["r"]), _int(d["k"]), [_cell(p) for p in pairs], [_int(v) for v in lost])

    @property
    def senders(self) -> list[int]:
        return [s for s, _ in self.accepted]


# -- statuses (robot / world -> launcher, viewers) -------------------------------------------------
@dataclass(frozen=True, slots=True)
class RobotStatus(_Record):
    """A robot process's state and counters (also its ``robots/robot_<id>.json`` at the end)."""

    id: int
    pid: int
    incarnation: int
    state: str
    final: bool
    steps: int
    cell: list[int] | None
    strategy: int
    counters: dict[str, int]
    heard: int
    bytes_heard: int
    pending: int
    blocked: int
    invalid: int
    step_timeouts: int
    world_waits: int
    clock: float
    clock_rate: float
    subscriptions: int
    qbits: int
    ring_full: int
    cpu_s: float | None
    rss: int | None
    time: float
    host: str
    nonce: str
    WHAT: ClassVar[str] = "robot status"


@dataclass(frozen=True, slots=True)
class WorldStatus(_Record):
    """The world server's state: sim time, task-points, robot-steps, lag, resources."""

    state: str
    pid: int
    sim_time: float
    task_points: int
    steps: int
    robots: list[int]
    physics_steps: int
    lag_dropped_s: float
    wall_s: float
    effective_speedup: float | None
    cpu_s: float | None
    rss: int | None
    robot_steps: list[int] | None = None  # the ground truth's step ends of each of ``robots``
    refused: dict[str, int] | None = None  # targets refused, by cause (world/targets.py)
    WHAT: ClassVar[str] = "world status"


# -- commands (launcher -> world / robots) ---------------------------------------------------------
class Cmd(_Record):
    """A command on ``cmd/...``: ``{op, ...fields}``. ``Cmd.decode`` reads any of them;
    ``CmdX.decode`` only an X."""

    __slots__ = ()
    OP: ClassVar[str]
    OMIT_NONE = True
    WHAT: ClassVar[str] = "command"

    def _out(self) -> dict:
        return {"op": self.OP, **super()._out()}

    @classmethod
    def _read(cls, doc) -> Cmd:
        kind = _COMMANDS[doc["op"]]  # KeyError (unknown op), TypeError (not a map, unhashable op)
        if not issubclass(kind, cls):
            raise ValueError(f"not a {cls.__name__}")
        return super(Cmd, kind)._read(doc)


@dataclass(frozen=True, slots=True)
class CmdStart(Cmd):
    """World: start the clock (robots start when the poses say ``running``)."""

    OP: ClassVar[str] = "start"


@dataclass(frozen=True, slots=True)
class CmdStop(Cmd):
    """End; with a ``nonce``, only the process of that nonce obeys (``why``: it was refused)."""

    nonce: str | None = None
    why: str | None = None
    OP: ClassVar[str] = "stop"

    def obeyed_by(self, nonce: str) -> bool:
        """Whether the process of ``nonce`` obeys (a stop with no nonce is every process's).

        >>> CmdStop().obeyed_by("a1"), CmdStop("a1").obeyed_by("a1"), CmdStop("b2").obeyed_by("a1")
        (True, True, False)
        """
        return self.nonce in (None, nonce)


@dataclass(frozen=True, slots=True)
class CmdAdd(Cmd):
    """World: place discs for the new robot ``ids``."""

    ids: list[int]
    OP: ClassVar[str] = "add"


@dataclass(frozen=True, slots=True)
class CmdLoss(Cmd):
    """Robots: the loss model is now ``spec`` (transport.loss.parse_loss; '' = none)."""

    spec: str = ""
    OP: ClassVar[str] = "loss"


@dataclass(frozen=True, slots=True)
class CmdPartition(Cmd):
    """Robots: the partition is now ``spec`` (transport.link.parse_partition; '' = healed)."""

    spec: str = ""
    OP: ClassVar[str] = "partition"


@dataclass(frozen=True, slots=True)
class CmdForget(Cmd):
    """Robots: forget what was heard from robot ``sender`` (its freshness filter entry)."""

    sender: int
    OP: ClassVar[str] = "forget"


_COMMANDS: dict[str, type[Cmd]] = {c.OP: c for c in (CmdStart, CmdStop, CmdAdd, CmdLoss, CmdPartition, CmdForget)}

# -- per-robot keys: a payload is its key's robot's -----------------------------------------------
class NotOwned(ProtocolError):
    """A payload on ``robot/<k>/...`` that names another robot: the router's ACL lets only robot k's
    credentials put there, so the key, not the payload, says who spoke; dropped and counted."""


_P = TypeVar("_P", bound="_Payload")
_OWNER_FIELD = {"RobotStatus": "id", "PheromoneMap": "robot_id", "AggEvent": "receiver"}


def owned(payload, key_id: int):
    """``payload`` if the robot it names is ``key_id`` (the id of the key it came on), else NotOwned.

    >>> owned(AggEvent(2, 9, []), 2).receiver
    2
    >>> owned(AggEvent(1, 9, []), 2)
    Traceback (most recent call last):
    pherocom.transport.protocol.NotOwned: agg of robot 1 on robot 2's key
    """
    named = getattr(payload, _OWNER_FIELD[type(payload).__name__])
    if named != key_id:
        raise NotOwned(f"{payload.WHAT} of robot {named} on robot {key_id}'s key")
    return payload


def decode_or_none(cls: type[_P], sample, drops: MutableMapping[str, int] | None = None, key_id: int | None = None,
                   prefix: str = "") -> _P | None:
    """``cls.decode`` of a zenoh sample's payload (or of bytes), or None for a payload it cannot
    read, counted as ``drops[prefix + "malformed"]``, and, with ``key_id``, for one naming another
    robot than robot ``key_id``'s key (:func:`owned`), as ``drops[prefix + "forged"]`` (``drops``:
    a collections.Counter; without it the drop is not counted).

    >>> from collections import Counter
    >>> drops = Counter()
    >>> decode_or_none(AggEvent, AggEvent(2, 9, []).encode(), drops, key_id=2).receiver
    2
    >>> decode_or_none(AggEvent, AggEvent(1, 9, []).encode(), drops, 2, "agg_"), decode_or_none(Target, b"?", drops)
    (None, None)
    >>> dict(drops)
    {'agg_forged': 1, 'malformed': 1}
    """
    buf = sample if isinstance(sample, (bytes, bytearray, memoryview)) else sample.payload.to_bytes()
    try:
        got = cls.decode(buf)
        return got if key_id is None else owned(got, key_id)
    except NotOwned:
        cause = "forged"
    except ProtocolError:
        cause = "malformed"
    if drops is not None:
        drops[prefix + cause] += 1
    return None


# every codec of the key space (the table above), for the tests
CODECS = (Target, Arrival, Poses, PheromoneMap, AggEvent, RobotStatus, WorldStatus, Cmd)
