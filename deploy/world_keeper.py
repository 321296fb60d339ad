"""The launcher's keeper of the world server: a world process that dies mid-run is restarted.

The world keeps a checkpoint of its ground truth and a journal of every step end since
(world/server.py, files in world/rundir.py); a world started with ``--resume`` takes them back,
so nothing it counted is lost. The launcher calls :meth:`WorldKeeper.check` once per loop turn:

* the world is dead: restart it (``world.<n>`` in logs/ and pids.json), at once the first time,
  then after a backoff that doubles from ``BACKOFF_S`` up to ``BACKOFF_MAX_S`` while each new
  process dies too; once the world has been down for ``window_s`` (restarts failing all along:
  a bad config, or a network held by a stranger for longer than that), :meth:`check` returns the
  error that ends the run. A burst of restarts would be over before a hold of the router ended;
  this outlasts any plausible one and is still a bounded wait for a world that cannot start;
* a restarted world says it runs (its status names the new pid): it is back, the down time ends.

Down time is wall seconds from the launcher seeing the world dead (it looks every 50 ms) to the
new process's first ``running`` status. The summary gets ``world_restarts``, ``world_down_s``
(the sum), ``world_downtimes`` (each: when, exit status, down seconds, the new pid) and
``world_recovery`` (what each resumed world took back: see world/server.py's ``recovery``); the
events log an entry ``world-restart`` per restart. No-orphan guarantees stay the launcher's:
each world process is a Child in its history, reaped at the end like every other.

>>> class L:  # the launcher's few fields the keeper reads, without processes
...     world = None; world_status = None; events_done = []
...     def now(self): return 1.0
>>> k = WorldKeeper(L(), spawn=None, window_s=0)
>>> k.summary({})["world_restarts"], k.summary({})["world_down_s"]
(0, 0.0)
>>> [backoff(n) for n in range(1, 9)]  # seconds before restart n (n = 1 is at once)
[0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 5.0, 5.0]
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .children import Child

RESTART_WINDOW_S = 60.0  # a world down this long, restarts failing all along, ends the run
BACKOFF_S, BACKOFF_MAX_S = 0.25, 5.0


def backoff(n: int) -> float:
    """Wall seconds between the world's death (or restart n - 1's) and restart ``n`` of one down time."""
    return 0.0 if n <= 1 else min(BACKOFF_MAX_S, BACKOFF_S * 2 ** (n - 2))


class WorldKeeper:
    """``launcher``: what the keeper reads (``world``, ``world_status``, ``now``, ``say``) and the
    events list it adds to; ``spawn(n)``: start restart ``n`` of the world, resumed from its
    checkpoint, and make it the launcher's world."""

    def __init__(self, launcher, spawn: Callable[[int], Child] | None, window_s: float = RESTART_WINDOW_S) -> None:
        self.launcher = launcher
        self.spawn = spawn
        self.window_s = window_s
        self.restarts = 0
        self.downtimes: list[dict] = []
        self._down_since: float | None = None
        self._tries = 0  # restarts in the current down time
        self._next_try = 0.0

    @property
    def down(self) -> bool:
        return self._down_since is not None

    def check(self) -> str | None:
        """Restart a dead world or notice it is back; the error that ends the run, or None."""
        la = self.launcher
        w = la.world
        if self.down and w.alive():
            ws = la.world_status
            if ws is not None and ws.pid == w.pid and ws.state == "running":
                d = self.downtimes[-1]
                d["down_s"] = round(time.monotonic() - self._down_since, 3)
                self._down_since = None
                self._tries = 0
                la.say(f"pherocom swarm: the world is back (pid {w.pid}) after {d['down_s']:.2f} s; "
                       f"task-points {ws.task_points}, sim {ws.sim_time:.1f} s")
            return None
        if w.alive():
            return None
        code = w.proc.returncode
        now = time.monotonic()
        if self._down_since is None:
            self._down_since, self._tries = now, 0
            self._next_try = now
        if now - self._down_since >= self.window_s:
            from .children import log_tail

            more = (f" (after {self._tries} restarts in {now - self._down_since:.1f} s)" if self._tries else "")
            return f"the world server exited with status {code}{more}: {log_tail(w.log)}"
        if now < self._next_try:
            return None
        self.restarts += 1
        self._tries += 1
        self._next_try = now + backoff(self._tries + 1)
        n = self.spawn(self.restarts)
        msg = f"world (pid {w.pid}) exited with status {code}; restarted from its checkpoint as pid {n.pid}"
        self.downtimes.append({"t": round(la.now(), 3), "exit_code": code, "old_pid": w.pid, "pid": n.pid,
                               "down_s": None})
        la.events_done.append({"t": round(la.now(), 3), "op": "world-restart", "arg": None, "via": "launcher",
                               "result": msg})
        la.say(f"pherocom swarm: {msg} (restart {self._tries} of this down time; the run ends if the world is "
               f"not back within {self.window_s:g} s)")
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
