"""Control plane of the distributed swarm: keys and payloads besides ViBIT, shared by the
world server, the robot processes, the launcher and ``pherocom ctl``.

Imported by every child process, so it stays light (msgpack, numpy, zlib; no zenoh, no
numba). The ViBIT key layout and wire format are ``pherocom.transport.keys`` / ``.wire``;
this module adds the other topics of a run (see ``deploy/swarm.py`` for the whole table).

>>> import numpy as np
>>> psi = np.array([[1e-5, 0.5], [0.25, 1.0]])
>>> m = unpack_map(pack_map(3, 17, psi))
>>> m["id"], m["step"], bool(np.allclose(m["psi"], psi, rtol=2e-4))
(3, 17, True)
>>> p = unpack_poses(pack_poses(1.5, 7, True, [0, 2], np.array([[0.25, 0.35], [1.05, 0.15]]), [0.0, 1.0],
...                             np.array([[2, 3], [10, 1]]), np.array([[3, 3], [-1, -1]]), 4))
>>> p["ids"], p["cells"], p["targets"], p["tp"]
([0, 2], {0: (2, 3), 2: (10, 1)}, {0: (3, 3)}, 4)
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields

import msgpack
import numpy as np

from pherocom.agent.params import PSI_MAX, PSI_MIN

# Arrival statuses the world sends a robot for its current target.
ARRIVED, BLOCKED, INVALID = 0, 1, 2
STATUS_NAMES = {ARRIVED: "arrived", BLOCKED: "blocked", INVALID: "invalid"}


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

    def as_dict(self) -> dict[str, int]:
        return asdict(self)

    def sent(self, nbytes: int) -> None:
        """One dissemination of ``nbytes`` bytes."""
        self.disseminations += 1
        self.bytes_sent += int(nbytes)


# the causes a receiver drops a message for (Counters.dropped_<cause>)
DROP_CAUSES = tuple(f.name.removeprefix("dropped_") for f in fields(Counters) if f.name.startswith("dropped_"))


def pack(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def unpack(buf: bytes):
    """msgpack -> object; ValueError for anything that is not a small msgpack document."""
    try:
        return msgpack.unpackb(buf, raw=False, strict_map_key=False, max_bin_len=16 << 20)
    except Exception as e:  # msgpack raises many types
        raise ValueError(f"bad control payload: {type(e).__name__}") from None


# -- poses (world -> everybody) -----------------------------------------------------
def pack_poses(sim_time: float, seq: int, running: bool, ids: Sequence[int], xy: np.ndarray,
               headings: Sequence[float], cells: np.ndarray, targets: np.ndarray, task_points: int,
               steps: int = 0) -> bytes:
    """``xy`` (N, 2) metres (x right, y down); ``cells``/``targets`` (N, 2) int (x, y), -1 = none."""
    return pack({
        "t": float(sim_time), "n": int(seq), "run": bool(running), "ids": [int(i) for i in ids],
        "xy": np.asarray(xy, "<f4").tobytes(), "th": np.asarray(headings, "<f4").tobytes(),
        "c": np.asarray(cells, "<i2").tobytes(), "g": np.asarray(targets, "<i2").tobytes(),
        "tp": int(task_points), "k": int(steps),
    })


def unpack_poses(buf: bytes) -> dict:
    """The world's poses message; ValueError for anything else (garbage, a truncated or foreign payload)."""
    try:
        d = unpack(buf)
        ids = [int(i) for i in d["ids"]]
        n = len(ids)
        c = np.frombuffer(d["c"], "<i2").reshape(n, 2)
        g = np.frombuffer(d["g"], "<i2").reshape(n, 2)
        return {
            "t": float(d["t"]), "seq": int(d["n"]), "running": bool(d["run"]), "ids": ids,
            "xy": np.frombuffer(d["xy"], "<f4").reshape(n, 2), "headings": np.frombuffer(d["th"], "<f4"),
            "cells": {i: (int(c[k, 0]), int(c[k, 1])) for k, i in enumerate(ids)},
            "targets": {i: (int(g[k, 0]), int(g[k, 1])) for k, i in enumerate(ids) if g[k, 0] >= 0},
            "tp": int(d.get("tp", 0)), "steps": int(d.get("k", 0)),
        }
    except (ValueError, KeyError, TypeError, IndexError, AttributeError):
        raise ValueError("bad poses payload") from None


# -- pheromone maps (robot -> viewers / launcher) -------------------------------------
_LOG_SPAN = math.log(PSI_MAX / PSI_MIN)


def pack_map(robot_id: int, step: int, psi: np.ndarray, final: bool = False) -> bytes:
    """A whole map, log-quantised to uint16 (relative error < 1.8e-4) and zlib-compressed."""
    p = np.clip(np.asarray(psi, np.float64), PSI_MIN, PSI_MAX)
    q = np.rint(np.log(p / PSI_MIN) * (65535.0 / _LOG_SPAN)).astype("<u2")
    h, w = p.shape
    return pack({"id": int(robot_id), "k": int(step), "h": h, "w": w, "final": bool(final),
                 "q": zlib.compress(q.tobytes(), 1)})


def unpack_map(buf: bytes) -> dict:
    """``{"id", "step", "final", "psi"}``; ValueError for anything that is not a map payload.

    >>> m = unpack_map(pack_map(3, 40, np.full((2, 4), 0.5), final=True))
    >>> m["id"], m["step"], m["final"], m["psi"].shape, bool(abs(m["psi"][0, 0] - 0.5) < 1e-3)
    (3, 40, True, (2, 4), True)
    >>> unpack_map(b"garbage")
    Traceback (most recent call last):
    ValueError: bad map payload
    """
    try:
        d = unpack(buf)
        h, w = int(d["h"]), int(d["w"])
        q = np.frombuffer(zlib.decompress(d["q"]), "<u2")
        if q.size != h * w:
            raise ValueError("size mismatch")
        ident = {"id": int(d["id"]), "step": int(d["k"]), "final": bool(d.get("final"))}
    except (ValueError, KeyError, TypeError, IndexError, zlib.error):
        raise ValueError("bad map payload") from None
    return {**ident, "psi": PSI_MIN * np.exp(q.astype(np.float64).reshape(h, w) * (_LOG_SPAN / 65535.0))}
