"""The launcher's keeper of the world server: a world process that dies mid-run is restarted.

The world keeps a checkpoint of its ground truth and a journal of every step end since
(world/server.py, files in world/rundir.py); a world started with ``--resume`` takes them back,
so nothing it counted is lost. The launcher calls :meth:`WorldKeeper.check` once per loop turn:

* the world is dead: restart it (``world.<n>`` in logs/ and pids.json) unless it already was
  ``max_restarts`` times, in which case :meth:`check` returns the error that ends the run (as a
  dead world always did before);
* a restarted world says it runs (its status names the new pid): it is back, the down time ends.

Down time is wall seconds from the launcher seeing the world dead (it looks every 50 ms) to the
new process's first ``running`` status. The summary gets ``world_restarts``, ``world_down_s``
(the sum), ``world_downtimes`` (each: when, exit status, down seconds, the new pid) and
``world_recovery`` (what each resumed world took back: see world/server.py's ``recovery``); the
events log an entry ``world-restart`` per restart. No-orphan guarantees stay the launcher's:
each world process is a Child in its history, reaped at the end like every other.

>>> class L:  # the launcher's few fields the keeper reads, without processes
...     world = None; world_status = {}; events_done = []; t_end = None
...     def now(self): return 1.0
>>> k = WorldKeeper(L(), max_restarts=0)
>>> k.summary({})["world_restarts"], k.summary({})["world_down_s"]
(0, 0.0)
"""

from __future__ import annotations

import time

MAX_WORLD_RESTARTS = 3  # then a dead world ends the run with an error, as it did before


class WorldKeeper:
    def __init__(self, launcher, max_restarts: int = MAX_WORLD_RESTARTS) -> None:
        self.launcher = launcher
        self.max_restarts = max_restarts
        self.restarts = 0
        self.downtimes: list[dict] = []
        self._down_since: float | None = None

    @property
    def down(self) -> bool:
        return self._down_since is not None

    def check(self) -> str | None:
        """Restart a dead world or notice it is back; the error that ends the run, or None."""
        la = self.launcher
        w = la.world
        if self.down and w.alive():
            ws = la.world_status
            if ws.get("pid") == w.pid and ws.get("state") == "running":
                d = self.downtimes[-1]
                d["down_s"] = round(time.monotonic() - self._down_since, 3)
                self._down_since = None
                la.say(f"pherocom swarm: the world is back (pid {w.pid}) after {d['down_s']:.2f} s; "
                       f"task-points {ws.get('task_points')}, sim {ws.get('sim_time', 0):.1f} s")
            return None
        if w.alive():
            return None
        code = w.proc.returncode
        if self.restarts >= self.max_restarts:
            from .children import _tail

            more = f" (after {self.restarts} restarts)" if self.restarts else ""
            return f"the world server exited with status {code}{more}: {_tail(w.log)}"
        self.restarts += 1
        if self._down_since is None:
            self._down_since = time.monotonic()
        n = la._spawn(f"world.{self.restarts}", "pherocom.world.server", ["--resume"], None, self.restarts)
        la.world = n
        msg = f"world (pid {w.pid}) exited with status {code}; restarted from its checkpoint as pid {n.pid}"
        self.downtimes.append({"t": round(la.now(), 3), "exit_code": code, "old_pid": w.pid, "pid": n.pid,
                               "down_s": None})
        la.events_done.append({"t": round(la.now(), 3), "op": "world-restart", "arg": None, "via": "launcher",
                               "result": msg})
        la.say(f"pherocom swarm: {msg} ({self.restarts} of at most {self.max_restarts})")
        return None

    def summary(self, truth: dict) -> dict:
        """The summary's entries; a world still down at the end counts until now."""
        open_s = (time.monotonic() - self._down_since) if self._down_since is not None else 0.0
        closed = sum(d["down_s"] for d in self.downtimes if d["down_s"] is not None)
        return {"world_restarts": self.restarts, "world_down_s": round(closed + open_s, 3),
                "world_downtimes": self.downtimes, "world_back": not self.down,
                "world_recovery": {"method": "checkpoint + journal replay: every counted step end is kept; "
                                             "motion since the checkpoint is redone, trail samples after it lost",
                                   "resumes": truth.get("recovery") or []}}
