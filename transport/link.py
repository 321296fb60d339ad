"""Receiver-side link emulation: radio range, freshness, loss and latency (no Zenoh here).

A robot process hands the buffers of one drain to :meth:`Receiver.offer_many` (``offer`` is a
drain of one) and, at the start of each cycle, takes :meth:`Receiver.ready` messages into the
model. The cheap checks come first, then the signature, and the payload is decoded last::

    read header -> own? -> key's sender? -> foreign run/map? -> partitioned? -> in range? -> newer?
    -> loss -> signed by the sender? -> decode -> window within r_t? -> radio -> queue(latency)

The header reading and the checks that need no state (up to the range) run for the whole drain in
one compiled call (transport/frames.py, the same verdicts as transport.wire.decode_header, which
takes the frames in forms the compiled reader leaves to it); the values of the log-quantised
codecs decode there too. Without latency emulation a sender's frames of one drain wait, newest on
top, and only the newest valid one is verified, decoded and queued (a frame's freshness verdict
that depends on an older frame's validity judges that one first, so a forged newer frame still
silences nobody).

"Newer" compares (epoch, counter) with the last frame *taken* from that sender (see
transport.wire): only a frame that passed the signature check and decoded moves that state,
so a forged frame, whatever counter it claims, silences nobody. With ``auth`` (the run's
transport.auth.PublicKeys) every frame must carry its sender's signature; with None (the
insecure mode) nothing is verified.

Who counts what (every buffer from another robot lands in exactly one bucket,
so ``received == sum of dropped_* + aggregations + pending`` once every ready()
batch has been accounted):

* Receiver.offer: ``received``; ``dropped_malformed`` (WireError), ``dropped_foreign``
  (other run or map), ``dropped_partition`` (sender on the other side of an
  injected network partition), ``dropped_range`` (out of radio range, judged on the
  sender's true pose when given, else on its stated cell), ``dropped_radio`` (lost to the radio
  model, agent/radio.py, between the same two positions' cell centres; judged once the frame is
  decoded, on its cells), ``dropped_stale``
  ((epoch, counter) not above the last one queued from that sender), ``dropped_loss``,
  ``dropped_unauthenticated`` (unsigned, signed by another key, or a sender without a
  public key, when ``auth`` is set).
* Receiver.flooded (the robot's drain, through a :class:`FloodGate`): ``received`` and
  ``dropped_flood`` for the frames of one sender beyond what a robot can send in the interval,
  never decoded, so one member's burst costs the others nothing but counting.
* Receiver.offer_many, without latency emulation: ``dropped_superseded`` for a sender's frames
  of the drain older than the newest valid one (never verified or decoded).
* Receiver.ready: the latest due message per sender; ``dropped_partition`` for those
  a partition cut while they were in flight; ``dropped_superseded`` for
  the older ones due in the same call (the model only sees a sender's latest
  message) and ``dropped_stale`` for those overtaken by a newer one (latency jitter).
* Receiver.account, called with the model's verdicts AFTER the model aggregated the batch
  (agent.robot.RobotModel.verdicts: the model is the only judge, transport replays nothing):
  ``aggregations``, ``cells_received`` (the paper's data: the message's cells, walls included),
  ``bytes_aggregated`` for each message it accepted; one it rejected (the receiver moved out of
  the stated cell's range since it arrived) adds to ``dropped_range``, and ``dropped_stale``
  likewise. Those messages never reached these buckets in offer, so nothing is counted twice.
* The sender (robot process): ``disseminations`` and ``bytes_sent`` via
  :meth:`Counters.sent`.

Own messages (Zenoh delivers a session's publications to its own subscribers)
are ignored and not counted. A restarted robot sends a higher epoch, so it is heard at
once even if its counter started again; :meth:`Receiver.take_new_epochs` names the senders
handed out in a new epoch, and the robot process hands each to the model
(agent.robot.RobotModel.forget) before the model aggregates: transport never touches the
model's state. :meth:`Receiver.forget` drops what is known of a sender.

>>> import numpy as np
>>> from pherocom.agent.params import ModelParams, Strategy
>>> from pherocom.agent.robot import RobotModel
>>> from pherocom.agent.vibit import Message
>>> from pherocom.transport.wire import encode
>>> free = np.ones((10, 10), bool)
>>> me = RobotModel(0, free, free.astype(np.int32), ModelParams(), Strategy.DETERMINISTIC, 2, (4, 4), seed=1)
>>> rx = Receiver(0, free, radius=2)
>>> buf = encode(Message(1, 1, (3, 3), 1, 1, np.full((5, 5), 0.5)), free)
>>> rx.offer(buf, now=0.0, my_cell=(4, 4)); rx.offer(buf, now=0.1, my_cell=(4, 4))
>>> rx.offer(buf, now=0.2, my_cell=(4, 4), sender_cell_truth=(9, 9))
>>> msgs = rx.ready(now=0.3)
>>> rx.take_new_epochs()  # senders the model forgets first (RobotModel.forget): none restarted
[]
>>> _ = me.aggregate(msgs)  # the model judges
>>> [m.sender for m in msgs], rx.account(me.verdicts)  # the receiver counts its verdicts
([1], {'accept': 1, 'range': 0, 'stale': 0})
>>> c = rx.counters
>>> c.received, c.dropped_stale, c.dropped_range, c.aggregations, c.bytes_aggregated == len(buf)
(3, 1, 1, 1, True)
"""

from __future__ import annotations

import heapq
import itertools
import math
import threading
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from pherocom.agent.params import is_count
from pherocom.agent.radio import RadioModel, link_ok, radio_key
from pherocom.agent.vibit import Message

from .auth import AuthError, PublicKeys
from .loss import Latency, LossModel, NoLoss
from .protocol import Counters
from .frames import (CODEC, COUNTER, CX, CY, EPOCH, FALLBACK, FITS, FOREIGN, H, IN_RANGE, MALFORMED, MAP_H, MAP_W,
                     MASKED, METRIC_CODES, NBYTES, OWN, PASS, PAY_LEN, QBITS, RUN_LEN, RUN_OFF, SENDER, SIG_OFF,
                     SIGNED_LEN, UNAUTHENTICATED, VERDICT, W, X0, Y0, compiled_codec, decode_frame, judge, scan_joined)
from .wire import MAX_MESSAGE_BYTES, SIGNATURE_BYTES, Header, WireError, decode, decode_header


METRICS = ("cells", "metres")


@dataclass(frozen=True)
class Partition:
    """An injected network partition: robots in different groups do not hear each other.

    Robots in no listed group form one more group together, so ``"0,1"`` cuts robots 0 and 1
    off from the rest, and robots added later join the rest.

    >>> p = parse_partition("0,1/2")
    >>> p.separates(0, 1), p.separates(1, 2), p.separates(3, 4), p.separates(2, 3)
    (False, True, False, True)
    >>> str(p)
    '0,1/2'
    """

    groups: tuple[frozenset[int], ...]

    def group_of(self, rid: int) -> int:
        for i, g in enumerate(self.groups):
            if rid in g:
                return i
        return -1  # the rest

    def separates(self, a: int, b: int) -> bool:
        return self.group_of(a) != self.group_of(b)

    def __str__(self) -> str:
        return "/".join(",".join(map(str, sorted(g))) for g in self.groups)


def parse_partition(spec: str | None) -> Partition | None:
    """'0,1/2,3' -> Partition; '' or None or 'none' -> no partition. ValueError names the problem.

    >>> parse_partition("0,1/1")
    Traceback (most recent call last):
    ...
    ValueError: partition '0,1/1': robot 1 is in two groups
    """
    if spec is None or str(spec).strip().lower() in ("", "none", "heal"):
        return None
    groups: list[frozenset[int]] = []
    seen: set[int] = set()
    for part in str(spec).split("/"):
        ids = set()
        for tok in part.split(","):
            tok = tok.strip()
            if not is_count(tok):
                raise ValueError(f"partition {spec!r}: {tok!r} is not a robot id (expected groups like 0,1/2)")
            rid = int(tok)
            if rid in seen:
                raise ValueError(f"partition {spec!r}: robot {rid} is in two groups")
            seen.add(rid)
            ids.add(rid)
        groups.append(frozenset(ids))
    return Partition(tuple(groups))


@dataclass(frozen=True)
class RadioRange:
    """Who hears whom. Positions are (x, y) in cell units (floats allowed).

    "cells": Chebyshev distance <= radius, as in the model. "metres": Euclidean
    distance <= range_m, cells being ``cell_size`` metres (range_m defaults to
    radius * cell_size). radius 0 hears nobody.

    >>> RadioRange(2).reaches((0, 0), (2, 2)), RadioRange(2, "metres").reaches((0, 0), (2, 2))
    (True, False)
    """

    radius: int
    metric: str = "cells"
    cell_size: float = 1.0
    range_m: float | None = None

    def __post_init__(self) -> None:
        if self.metric not in METRICS:
            raise ValueError(f"range metric must be one of {', '.join(METRICS)}, got {self.metric!r}")
        if self.radius < 0 or not (math.isfinite(self.cell_size) and self.cell_size > 0):
            raise ValueError(f"need radius >= 0 and cell_size > 0, got {self.radius}, {self.cell_size}")
        if self.range_m is not None and not (math.isfinite(self.range_m) and self.range_m >= 0):
            raise ValueError(f"range_m must be >= 0 metres, got {self.range_m}")

    def reaches(self, a: tuple[float, float], b: tuple[float, float]) -> bool:
        if self.radius <= 0:
            return False
        dx, dy = float(a[0]) - float(b[0]), float(a[1]) - float(b[1])
        if self.metric == "cells":
            return max(abs(dx), abs(dy)) <= self.radius
        return math.hypot(dx, dy) * self.cell_size <= self.limit_m

    @property
    def limit_m(self) -> float:
        """The Euclidean range in metres of the "metres" metric."""
        return self.radius * self.cell_size if self.range_m is None else self.range_m

    def reach(self) -> tuple[int, int, float, float]:
        """This range as transport/frames.py's compiled check takes it: (radius, metric code,
        cell size, metres limit)."""
        return self.radius, METRIC_CODES[self.metric], self.cell_size, self.limit_m


FLOOD_SLACK = 8  # frames of one sender's allowance a drain leaves for the next (batching, a late drain)
FLOOD_MARGIN = 1.5  # times the fastest honest step rate, before a sender's frames count as flood
FLOOD_SENDERS = 256  # senders in debt a flood gate keeps before it forgets those back at rest


def max_step_hz(think: float, physics_hz: float) -> float:
    """The most FSM steps per simulated second a robot can make, so the most ViBIT frames it sends:
    a cycle lasts its think time, and a move ends on a physics step at the soonest.

    >>> max_step_hz(0.05, 20.0), max_step_hz(0.0, 50.0)
    (20.0, 50.0)
    """
    return 1.0 / max(float(think), 1.0 / float(physics_hz))


class FloodGate:
    """How many frames of each sender a robot takes: a sender's allowance grows by ``FLOOD_MARGIN``
    times the fastest honest step rate per simulated second, and what a drain leaves unused carries
    to the next up to ``FLOOD_SLACK`` frames (so a sender's allowance at a drain is at most the slack
    plus the rate times the time since the last drain). A sender over it keeps its newest frames (the
    model reads a sender's latest only); the rest are flood. What a flooder gets through is thus set
    by the rates, not by how often the robot drains (a fresh slack per drain would let 8 frames of
    a sender through at every drain: 9.5x the honest rate for a robot that drains once a step).

    >>> g = FloodGate(20.0, now=0.0)
    >>> items = [(1, b"a")] * 30 + [(2, b"b"), (1, b"z")]
    >>> kept, flood = g.admit(items, now=0.1)  # allowance 8 + 1.5 * 20 * 0.1 = 11
    >>> flood, len(kept), kept[-2:], kept.count((2, b"b"))
    (20, 12, [(2, b'b'), (1, b'z')], 1)
    >>> g.admit([(1, b"a")] * 4, now=0.15)[1]  # robot 1 used all of it: 1.5 now, 3 over
    3
    >>> g.admit([(2, b"b")] * 9, now=0.2)[1]  # robot 2 kept its slack: 8 + 1.5
    0
    """

    def __init__(self, max_hz: float, now: float) -> None:
        if not (math.isfinite(max_hz) and max_hz > 0):
            raise ValueError(f"a flood gate needs a step rate > 0, got {max_hz}")
        self.max_hz = float(max_hz)
        self.rate = FLOOD_MARGIN * self.max_hz
        self.last = float(now)
        # the senders whose carried allowance is below the slack: the time it is back at the slack
        # (allowance carried at time t: FLOOD_SLACK - rate * (full - t)); the others have the slack
        self.full: dict[int | None, float] = {}

    def admit(self, items: list[tuple], now: float) -> tuple[list[tuple], int]:
        """``items``: tuples (key sender, frame, ...) in arrival order. Returns those taken, in
        order, and the number dropped as flood."""
        last, rate, full = self.last, self.rate, self.full
        grant = rate * max(0.0, now - last)
        self.last = at = max(last, now)
        counts: dict[int | None, int] = {}
        for it in items:
            counts[it[0]] = counts.get(it[0], 0) + 1
        if not counts or (max(counts.values()) <= grant and not (full and full.keys() & counts.keys())):
            return items, 0  # every sender within this drain's grant and none in debt: nothing changes
        take, over = {}, False
        for s, n in counts.items():
            f = full.get(s)
            allowed = FLOOD_SLACK + grant - (rate * (f - last) if f is not None and f > last else 0.0)
            k = n if n <= allowed else int(allowed)
            rest = allowed - k
            if rest < FLOOD_SLACK:
                full[s] = at + (FLOOD_SLACK - rest) / rate
            elif f is not None:
                del full[s]
            take[s] = k
            over = over or k < n
        if len(full) > FLOOD_SENDERS:  # forget those at rest again: as large as the senders in debt
            self.full = {s: f for s, f in full.items() if f > at}
        if not over:
            return items, 0
        kept = []
        for it in reversed(items):  # newest first
            if take[it[0]] > 0:
                take[it[0]] -= 1
                kept.append(it)
        kept.reverse()
        return kept, len(items) - len(kept)


_VERDICT_COUNTER = {MALFORMED: "dropped_malformed", UNAUTHENTICATED: "dropped_unauthenticated",
                    FOREIGN: "dropped_foreign"}


def _as_bytes(buf) -> bytes:
    """A buffer's bytes; b"" (malformed) for an object that is none."""
    if type(buf) is bytes:
        return buf
    try:
        return bytes(memoryview(buf).cast("B"))
    except (TypeError, ValueError):
        return b""


class _Batch:
    """One :meth:`Receiver.offer_many` call: its frames' rows, and each frame's fate once judged.

    The frames of one sender that pass the cheap checks wait on a stack, newest on top: a frame is
    stale only against the newest one that is valid, so the top is verified and decoded only when a
    later frame's verdict depends on it, and at the end only the newest valid one is queued."""

    def __init__(self, rx: Receiver, items, bufs, rows: np.ndarray, data: np.ndarray, meta: np.ndarray,
                 my_cell) -> None:
        self.rx, self.items, self.bufs, self.data, self.my_cell = rx, items, bufs, data, my_cell
        # the sender's true cell per frame (None: judge on the stated one)
        self.truth = [(x, y) if x >= 0 else None for _, x, y in meta.tolist()]
        self.rows = rows
        self.r = rows.tolist()  # Python ints: cheaper to read than numpy scalars
        self.stacks: dict[int, list[int]] = {}  # sender -> its waiting frames (row indices)
        self.done: dict[int, Message | None] = {}  # judged frames: the message, or None (counted)
        self.headers: dict[int, Header] = {}  # frames transport.wire.decode_header read

    def fresh(self, i: int) -> tuple[int, int]:
        r = self.r[i]
        return r[EPOCH], r[COUNTER]

    def parse_slow(self, i: int) -> int:
        """A frame in a form the compiled reader leaves to decode_header: its row and verdict."""
        rx, row = self.rx, self.rows[i]
        try:
            hd = decode_header(self.bufs[i], rx.max_bytes)
        except WireError:
            return MALFORMED
        self.headers[i] = hd
        row[[SENDER, EPOCH, COUNTER, CX, CY, X0, Y0, W, H, MAP_H, MAP_W, CODEC, QBITS, MASKED, SIGNED_LEN]] = (
            hd.sender, hd.epoch, hd.counter, hd.cell[0], hd.cell[1], hd.x0, hd.y0, hd.w, hd.h, hd.map_shape[0],
            hd.map_shape[1], hd.codec, hd.qbits, hd.masked, hd.signed_len)
        row[VERDICT] = PASS
        key, t = self.items[i][0], self.truth[i]
        judge(row, rx.id, -1 if key is None else key, rx.run is None or hd.run == rx.run, rx.free.shape[0],
              rx.free.shape[1], -1.0 if t is None else float(t[0]), -1.0 if t is None else float(t[1]),
              float(self.my_cell[0]), float(self.my_cell[1]), *rx.range.reach())
        self.r[i] = row.tolist()
        return self.r[i][VERDICT]

    def stale(self, stack: list[int], sender: int, fresh: tuple[int, int]) -> bool:
        """Whether a frame of ``fresh`` is not above the newest valid one taken from its sender."""
        while stack:
            top = stack[-1]
            if fresh > self.fresh(top):
                return False
            if self.judged(top) is not None:
                return True
            stack.pop()  # an invalid frame moves nothing: judge against the one below it
        return fresh <= self.rx._last_in.get(sender, (0, 0))

    def settle(self, stack: list[int]) -> None:
        """Queue the newest valid frame of a stack; the older ones are superseded."""
        rx = self.rx
        while stack:
            i = stack.pop()
            msg = self.judged(i)
            if msg is not None:
                fresh = self.fresh(i)
                rx._last_in[msg.sender] = fresh
                rx.counters.dropped_superseded += len(stack)
                stack.clear()
                due = self.items[i][2] + rx.latency.sample()
                heapq.heappush(rx._queue, (due, next(rx._seq), msg, self.r[i][NBYTES], fresh[0]))

    def judged(self, i: int) -> Message | None:
        if i not in self.done:
            self.done[i] = self._judge(i)
        return self.done[i]

    def _judge(self, i: int) -> Message | None:
        """Signature, values, window and radio of a frame, in that order; None (counted) if it fails."""
        rx, r, c = self.rx, self.r[i], self.rx.counters
        if rx.auth is not None:
            try:
                rx.auth.verify(self.bufs[i], self.headers.get(i) or self.header(i))
            except AuthError:
                c.dropped_unauthenticated += 1
                return None
        try:
            if i in self.headers or not compiled_codec(r):
                msg = decode(self.bufs[i], rx.free, self.headers.get(i) or self.header(i))
            else:
                msg = decode_frame(self.data, r, rx.free)
        except WireError:
            c.dropped_malformed += 1
            return None
        if not r[FITS]:  # e.g. the whole map stated at a victim's cell
            c.dropped_malformed += 1
            return None
        t = self.truth[i]
        if rx.radio is not None and not rx._radio_passes(t if t is not None else msg.cell, self.my_cell, msg, r[EPOCH]):
            c.dropped_radio += 1
            if len(rx.radio_lost) < RADIO_LOST_KEPT:
                rx.radio_lost.append(msg.sender)
            return None
        return msg

    def header(self, i: int) -> Header:
        """transport.wire's Header of a frame the compiled reader read (for the Python decoder, auth)."""
        r, buf = self.r[i], self.bufs[i]
        ro, so = r[RUN_OFF], r[SIG_OFF]
        return Header(r[SENDER], r[COUNTER], (r[CX], r[CY]), r[X0], r[Y0], r[W], r[H],
                      buf[ro:ro + r[RUN_LEN]].decode() if ro >= 0 else None, (r[MAP_H], r[MAP_W]), r[CODEC], r[QBITS],
                      bool(r[MASKED]), len(buf), r[PAY_LEN], r[EPOCH], buf[so:so + SIGNATURE_BYTES] if so >= 0 else None,
                      r[SIGNED_LEN])


RADIO_LOST_KEPT = 64  # radio losses a receiver remembers between two aggregation events


class Receiver:
    """One robot's receiving side; thread-safe (Zenoh callbacks call offer)."""

    def __init__(self, robot_id: int, free: np.ndarray, radius: int, metric: str = "cells",
                 cell_size: float = 1.0, loss: LossModel | None = None, latency: Latency | None = None,
                 *, run: str | None = None, range_m: float | None = None,
                 counters: Counters | None = None, max_bytes: int = MAX_MESSAGE_BYTES,
                 auth: PublicKeys | None = None, radio: RadioModel | None = None, radio_seed: int = 0) -> None:
        self.id = int(robot_id)
        self.free = np.ascontiguousarray(free, dtype=np.bool_)
        self.range = RadioRange(int(radius), metric, cell_size, range_m)
        self.loss = loss if loss is not None else NoLoss()
        self.latency = latency if latency is not None else Latency()
        self.run = run
        self.counters = counters if counters is not None else Counters()
        self.max_bytes = max_bytes
        self.auth = auth  # None: the insecure mode, nothing verified
        self.radio = radio if radio is not None and radio.kind != "disc" else None  # None: the disc alone
        self._radio_args = self.radio.args() if self.radio is not None else ()
        self.radio_key = radio_key(radio_seed)  # the run's seed: the same link draws as the mass engine's
        self.radio_lost: list[int] = []  # senders the radio lost a frame of, since take_radio_lost()
        self.partition: Partition | None = None
        self._queue: list[tuple[float, int, Message, int, int]] = []  # (due, seq, message, nbytes, epoch)
        self._seq = itertools.count()
        self._last_in: dict[int, tuple[int, int]] = {}  # highest (epoch, counter) queued per sender
        self._last_out: dict[int, tuple[int, int]] = {}  # highest (epoch, counter) handed out per sender
        self._new_epoch: set[int] = set()  # senders handed out in a new epoch, for take_new_epochs()
        self._out_bytes: dict[int, tuple[int, int]] = {}  # sender -> (counter, nbytes) last handed out
        self._lock = threading.Lock()

    def offer(self, buf: bytes, now: float, my_cell: tuple[float, float],
              sender_cell_truth: tuple[float, float] | None = None, key_sender: int | None = None) -> None:
        """Take one received buffer (see the module doc for the order of checks). ``key_sender``:
        the robot id of the key it came on (``vibit/<region>/<id>``), which only that robot's
        credentials may put on (the router's ACL): a frame naming another sender is unauthenticated."""
        self.offer_many([(key_sender, buf, now)], my_cell, [sender_cell_truth])

    def offer_many(self, items: list[tuple[int | None, bytes, float]], my_cell: tuple[float, float],
                   truth: list[tuple[float, float] | None] | tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Take a drain's buffers, ``(key sender, frame, arrival time)`` in arrival order (``truth``: the
        sender's true cell per item, or None, or a table ``(ids, cells)`` of every robot's true cell
        looked up by each item's key sender): every header is read and judged in one compiled call
        (transport/frames.py), then the checks that need state run in order. Without latency
        emulation only the newest frame of each sender that survives them is verified and decoded;
        the older ones are counted as superseded, which is what :meth:`ready` would count them as."""
        n = len(items)
        if not n:
            return
        bufs = [_as_bytes(it[1]) for it in items]
        truth = truth if truth is not None else [None] * n
        rows, data, meta = scan_joined(bufs, my_id=self.id, keys=[it[0] for it in items], run=self.run,
                                       shape=self.free.shape, truth=truth, my_cell=my_cell, reach=self.range.reach(),
                                       max_bytes=self.max_bytes)
        batch = _Batch(self, items, bufs, rows, data, meta, my_cell)
        lazy = getattr(self.latency, "mean_s", None) == 0  # every frame due at once: newest wins now
        with self._lock:
            c, stacks, r = self.counters, batch.stacks, batch.r
            for i in range(n):
                v = r[i][VERDICT]
                if v == FALLBACK:
                    v = batch.parse_slow(i)
                if v == OWN:
                    continue
                c.received += 1
                if v != PASS:
                    setattr(c, _VERDICT_COUNTER[v], getattr(c, _VERDICT_COUNTER[v]) + 1)
                    continue
                s = r[i][SENDER]
                part = self.partition
                if part is not None and part.separates(s, self.id):
                    c.dropped_partition += 1
                    continue
                if not r[i][IN_RANGE]:
                    c.dropped_range += 1
                    continue
                stack = stacks.setdefault(s, [])
                if batch.stale(stack, s, batch.fresh(i)):
                    c.dropped_stale += 1
                    continue
                if self.loss.drop(r[i][NBYTES]):
                    c.dropped_loss += 1
                    continue
                stack.append(i)
                if not lazy:
                    batch.settle(stack)
            for stack in stacks.values():
                batch.settle(stack)

    def _radio_passes(self, a, b, m: Message, epoch: int) -> bool:
        """agent/radio.link_ok between the sender's cell and ours, for the frame's cells: what the
        mass engine asks for the same link (an epoch > 0 keeps a restarted sender's draws apart)."""
        counter = (m.counter ^ (epoch << 44)) & 0xFFFF_FFFF_FFFF_FFFF
        return bool(link_ok(*self._radio_args, self.free, self.radio_key, m.sender, counter, self.id,
                            int(a[0]), int(a[1]), int(b[0]), int(b[1]), m.n_cells))

    def take_radio_lost(self) -> list[int]:
        """The senders the radio model lost a frame of since the last call (for the viewer)."""
        with self._lock:
            out, self.radio_lost = self.radio_lost, []
        return out

    def flooded(self, n: int) -> None:
        """``n`` frames a :class:`FloodGate` kept out: received, and dropped as flood."""
        if n:
            with self._lock:
                self.counters.received += n
                self.counters.dropped_flood += n

    def ready(self, now: float) -> list[Message]:
        """The latest due message of each sender (by sender id), newer than any handed out before."""
        with self._lock:
            best: dict[int, tuple[Message, int, int]] = {}
            while self._queue and self._queue[0][0] <= now:
                _, _, m, n, epoch = heapq.heappop(self._queue)
                part = self.partition
                if part is not None and part.separates(m.sender, self.id):
                    self.counters.dropped_partition += 1  # cut while in flight (latency)
                    continue
                if (epoch, m.counter) <= self._last_out.get(m.sender, (0, 0)):
                    self.counters.dropped_stale += 1  # overtaken in flight by a newer one
                    continue
                old = best.get(m.sender)
                if old is not None:
                    self.counters.dropped_superseded += 1
                    if (old[2], old[0].counter) > (epoch, m.counter):
                        continue
                best[m.sender] = (m, n, epoch)
            out = []
            for s in sorted(best):
                m, n, epoch = best[s]
                last = self._last_out.get(s)
                if last is not None and epoch > last[0]:
                    self._new_epoch.add(s)
                self._last_out[s] = (epoch, m.counter)
                self._out_bytes[s] = (m.counter, n)
                out.append(m)
            return out

    def nbytes(self, m: Message) -> int:
        """Encoded size of a message handed out by :meth:`ready`."""
        counter, n = self._out_bytes.get(m.sender, (None, 0))
        if counter != m.counter:
            raise KeyError(f"message {m.sender}/{m.counter} was not handed out by ready()")
        return n

    def take_new_epochs(self) -> list[int]:
        """The senders :meth:`ready` handed out in a new epoch (restarted: their counter may have
        started again) since the last call, ascending; the caller has the model forget each
        (agent.robot.RobotModel.forget) before the model aggregates the batch."""
        with self._lock:
            out = sorted(self._new_epoch)
            self._new_epoch.clear()
        return out

    def account(self, verdicts: Iterable[tuple[Message, str]],
                accepted: list[tuple[int, int]] | None = None) -> dict[str, int]:
        """Count the model's verdicts on a ready() batch, ``(message, verdict)`` pairs as the model
        judged them (agent.robot.RobotModel.verdicts); call AFTER the model aggregated it.
        ``accepted``, if given, gets the (sender, counter) of each message the model merged."""
        out = {"accept": 0, "range": 0, "stale": 0}
        with self._lock:
            c = self.counters
            for m, v in verdicts:
                out[v] += 1
                if v == "accept":
                    if accepted is not None:
                        accepted.append((m.sender, m.counter))
                    c.aggregations += 1
                    c.cells_received += m.n_cells
                    c.bytes_aggregated += self.nbytes(m)
                elif v == "range":
                    c.dropped_range += 1
                else:
                    c.dropped_stale += 1
        return out

    def forget(self, sender: int) -> None:
        """Forget a sender's counters (e.g. it restarted from counter 1).

        The model keeps its own last counter accepted from it: the caller has it forget that too
        (agent.robot.RobotModel.forget).
        """
        with self._lock:
            self._last_in.pop(sender, None)
            self._last_out.pop(sender, None)

    @property
    def pending(self) -> int:
        """Messages queued whose latency has not elapsed yet."""
        with self._lock:
            return len(self._queue)
