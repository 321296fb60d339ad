"""The results store of sweeps: one SQLite file (WAL), one row per (setup, seed).

Every run is committed the moment it finishes, so an interrupted sweep loses at
most the runs that were still computing. Large arrays (cellsteps, heatmaps) are
kept only when a figure needs them, compressed, in a separate table.

>>> import tempfile, os, numpy as np
>>> d = tempfile.mkdtemp()
>>> s = ResultStore(os.path.join(d, "r.sqlite"))
>>> s.add_run("E1_3_552_r6", {"env": "E1", "robots": 3, "strategies": "552", "radius": "6",
...            "steps": 10000, "beta": 0.005}, seed=1, task_points=77, aggregations=[1, 2, 3],
...            cells_received=[9, 18, 27], disseminations=[10, 10, 10], wall_seconds=0.02)
True
>>> s.add_run("E1_3_552_r6", {"env": "E1", "robots": 3, "strategies": "552", "radius": "6",
...            "steps": 10000, "beta": 0.005}, seed=1, task_points=99, aggregations=[0, 0, 0],
...            cells_received=[0, 0, 0], disseminations=[0, 0, 0], wall_seconds=0.02)   # already stored
False
>>> s.done_seeds("E1_3_552_r6"), s.count()
({1}, 1)
>>> s.put_array("E1_3_552_r6", 1, "cellsteps", np.arange(6).reshape(2, 3))
>>> s.get_array("E1_3_552_r6", 1, "cellsteps").tolist()
[[0, 1, 2], [3, 4, 5]]
>>> s.close()
"""

from __future__ import annotations

import io
import json
import sqlite3
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value TEXT);
CREATE TABLE IF NOT EXISTS setups (
    key TEXT PRIMARY KEY, env TEXT, robots INTEGER, strategies TEXT, radius TEXT,
    steps INTEGER, beta REAL);
CREATE TABLE IF NOT EXISTS runs (
    key TEXT NOT NULL REFERENCES setups(key), seed INTEGER NOT NULL,
    task_points INTEGER NOT NULL, aggregations INTEGER, cells_received INTEGER,
    disseminations INTEGER, wall_seconds REAL, per_robot TEXT, finished_at REAL,
    session INTEGER, homogeneity REAL, PRIMARY KEY (key, seed));
CREATE TABLE IF NOT EXISTS arrays (
    key TEXT NOT NULL, seed INTEGER NOT NULL, kind TEXT NOT NULL, data BLOB NOT NULL,
    PRIMARY KEY (key, seed, kind));
CREATE TABLE IF NOT EXISTS sessions (
    id INTEGER PRIMARY KEY AUTOINCREMENT, command TEXT, started REAL, ended REAL,
    planned INTEGER, skipped INTEGER, executed INTEGER DEFAULT 0, status TEXT);
"""


class StoreError(ValueError):
    """A results store that cannot be opened or is not a PheroCom store."""


def _to_blob(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, a=np.asarray(a))
    return buf.getvalue()


def _from_blob(b: bytes) -> np.ndarray:
    with np.load(io.BytesIO(b)) as z:
        return z["a"]


class ResultStore:
    """SQLite results store. Use from one thread (the sweep's main thread)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.db = sqlite3.connect(str(self.path), timeout=30.0)
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=NORMAL")
            self.db.executescript(_SCHEMA)
            if "homogeneity" not in {r[1] for r in self.db.execute("PRAGMA table_info(runs)")}:
                with self.db:  # a store from before coverage homogeneity: its runs have none (NULL)
                    self.db.execute("ALTER TABLE runs ADD COLUMN homogeneity REAL")
            row = self.db.execute("SELECT value FROM meta WHERE name='schema'").fetchone()
            if row is None:
                self.db.execute("INSERT INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))
                self.db.commit()
            elif int(row[0]) != SCHEMA_VERSION:
                raise StoreError(f"{self.path}: results store schema {row[0]}, this version reads {SCHEMA_VERSION}")
        except sqlite3.DatabaseError as e:
            raise StoreError(f"cannot use {self.path} as a results store: {e}") from None
        except OSError as e:
            raise StoreError(f"cannot create results store {self.path}: {e.strerror}") from None

    # -- writing ----------------------------------------------------------
    def add_run(self, key: str, setup: dict, seed: int, task_points: int, aggregations: Iterable[int],
                cells_received: Iterable[int], disseminations: Iterable[int], wall_seconds: float,
                session: int | None = None, arrays: dict[str, np.ndarray] | None = None,
                homogeneity: float | None = None, extra: dict | None = None) -> bool:
        """Store one finished run (and its arrays) in one transaction; False if already stored.
        ``homogeneity``: the coverage homogeneity of its cellsteps (tools/study_homogeneity.py);
        ``extra``: more per-run figures (JSON), kept beside the per-robot counters."""
        ag, ce, di = (list(map(int, v)) for v in (aggregations, cells_received, disseminations))
        per_robot = json.dumps({"aggregations": ag, "cells_received": ce, "disseminations": di, **(extra or {})},
                               separators=(",", ":"))
        with self.db:
            self.db.execute(
                "INSERT OR IGNORE INTO setups VALUES (?,?,?,?,?,?,?)",
                (key, setup["env"], int(setup["robots"]), setup["strategies"], str(setup["radius"]),
                 int(setup["steps"]), float(setup["beta"])))
            cur = self.db.execute(
                "INSERT OR IGNORE INTO runs (key, seed, task_points, aggregations, cells_received, disseminations, "
                "wall_seconds, per_robot, finished_at, session, homogeneity) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                (key, int(seed), int(task_points), sum(ag), sum(ce), sum(di), float(wall_seconds),
                 per_robot, time.time(), session, None if homogeneity is None else float(homogeneity)))
            if cur.rowcount == 0:
                return False
            for kind, a in (arrays or {}).items():
                self.db.execute("INSERT OR REPLACE INTO arrays VALUES (?,?,?,?)",
                                (key, int(seed), kind, _to_blob(a)))
            if session is not None:
                self.db.execute("UPDATE sessions SET executed = executed + 1 WHERE id = ?", (session,))
        return True

    def put_array(self, key: str, seed: int, kind: str, a: np.ndarray) -> None:
        with self.db:
            self.db.execute("INSERT OR REPLACE INTO arrays VALUES (?,?,?,?)", (key, int(seed), kind, _to_blob(a)))

    def begin_session(self, command: str, planned: int, skipped: int) -> int:
        with self.db:
            cur = self.db.execute(
                "INSERT INTO sessions (command, started, planned, skipped, executed, status) VALUES (?,?,?,?,0,'running')",
                (command, time.time(), planned, skipped))
        return int(cur.lastrowid)

    def end_session(self, session: int, status: str) -> None:
        with self.db:
            self.db.execute("UPDATE sessions SET ended = ?, status = ? WHERE id = ?", (time.time(), status, session))

    # -- reading ----------------------------------------------------------
    def done_seeds(self, key: str) -> set[int]:
        return {int(r[0]) for r in self.db.execute("SELECT seed FROM runs WHERE key = ?", (key,))}

    def done_pairs(self) -> set[tuple[str, int]]:
        return {(k, int(s)) for k, s in self.db.execute("SELECT key, seed FROM runs")}

    def count(self, keys: Iterable[str] | None = None) -> int:
        if keys is None:
            return int(self.db.execute("SELECT COUNT(*) FROM runs").fetchone()[0])
        keys = list(keys)
        n = 0
        for i in range(0, len(keys), 500):
            part = keys[i:i + 500]
            n += int(self.db.execute(f"SELECT COUNT(*) FROM runs WHERE key IN ({','.join('?' * len(part))})",
                                     part).fetchone()[0])
        return n

    def setups(self) -> list[dict]:
        cols = ("key", "env", "robots", "strategies", "radius", "steps", "beta")
        return [dict(zip(cols, r)) for r in self.db.execute(f"SELECT {', '.join(cols)} FROM setups ORDER BY key")]

    def runs(self, key: str | None = None) -> Iterator[dict]:
        """Runs as dicts (per-robot counters decoded), ordered by key then seed."""
        cols = ("key", "seed", "task_points", "aggregations", "cells_received", "disseminations",
                "wall_seconds", "per_robot", "finished_at", "session", "homogeneity")
        sql = f"SELECT {', '.join(cols)} FROM runs"
        args: tuple = ()
        if key is not None:
            sql += " WHERE key = ?"
            args = (key,)
        for row in self.db.execute(sql + " ORDER BY key, seed", args):
            d = dict(zip(cols, row))
            d["per_robot"] = json.loads(d["per_robot"]) if d["per_robot"] else {}
            yield d

    def get_array(self, key: str, seed: int, kind: str) -> np.ndarray | None:
        row = self.db.execute("SELECT data FROM arrays WHERE key=? AND seed=? AND kind=?",
                              (key, int(seed), kind)).fetchone()
        return _from_blob(row[0]) if row else None

    def array_seeds(self, key: str, kind: str) -> list[int]:
        return [int(r[0]) for r in self.db.execute(
            "SELECT seed FROM arrays WHERE key=? AND kind=? ORDER BY seed", (key, kind))]

    def sessions(self) -> list[dict]:
        cols = ("id", "command", "started", "ended", "planned", "skipped", "executed", "status")
        return [dict(zip(cols, r)) for r in self.db.execute(f"SELECT {', '.join(cols)} FROM sessions ORDER BY id")]

    def close(self) -> None:
        try:
            self.db.close()
        except sqlite3.Error:
            pass

    def __enter__(self) -> "ResultStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
