"""Which robot processes the launcher counts as alive, and who must hear the network again.

* A status message counts only if it is from the process that holds the robot's id: a local
  child's pid, or the remote process (pid and nonce) that joined first (children.RemoteProc).
  Another process claiming a remote id is an *imposter*: queued, and told to stop by the
  launcher's main thread.
* A remote robot silent for ``--remote-timeout`` is *lost*; heard again, *rejoined*; a local
  child that exited on its own is marked with its exit status.
* After a live loss or partition change, a robot that becomes ready (it may have read an older
  config) or rejoins (it may have missed the commands) is queued for a *resync*.

Status messages arrive on zenoh's threads (``take_status``); ``check`` runs on the main thread.
"""

from __future__ import annotations

import queue
from collections.abc import Callable

from .children import Child, _tail


class Liveness:
    def __init__(self) -> None:
        self.imposters: queue.Queue = queue.Queue()  # (rid, nonce, pid, host) of second processes claiming an id
        self.resync: queue.Queue = queue.Queue()  # robots to tell the current loss and partition
        self.live_changes = False  # loss or partition changed during the run
        self._resynced: set = set()

    def take_status(self, cur: Child | None, d: dict) -> bool:
        """Whether status ``d`` is from ``cur``, the process holding its robot id (keep it then)."""
        rid = d["id"]
        if cur is None:
            return False
        keep = True
        if cur.remote:
            keep = cur.proc.seen(d)
            if not keep and d.get("nonce") and not d.get("final") and d.get("state") != "stopped":
                self.imposters.put((rid, d["nonce"], d.get("pid"), d.get("host")))  # main thread stops it
                return False
        elif d.get("pid") != cur.pid:
            return False
        if d.get("state") == "ready" and self.live_changes and (rid, d.get("nonce")) not in self._resynced:
            self._resynced.add((rid, d.get("nonce")))  # once per process: it may have read an old config
            self.resync.put(rid)
        return keep

    def drain(self, q: queue.Queue) -> list:
        out = []
        while not q.empty():
            out.append(q.get_nowait())
        return out

    def check(self, children: dict[int, Child], say: Callable[[str], None]) -> None:
        """Mark robots lost, rejoined, ended or exited since the last check (``Child.killed``)."""
        for rid, c in children.items():
            if c.killed == "lost" and (c.alive() or c.proc.returncode == 0):  # heard again: the same process
                c.killed = None
                say(f"pherocom swarm: robot {rid} (pid {c.pid} on {c.proc.host or '?'}) is heard again "
                    f"after {c.proc.silent_s:.1f} s lost in all: rejoined")
                if self.live_changes:  # it may have missed loss/partition commands meanwhile
                    self.resync.put(rid)
            if c.killed is None and not c.alive() and c.remote:
                c.killed = "lost" if c.proc.lost else "ended"
                say(f"pherocom swarm: robot {rid} (pid {c.pid} on {c.proc.host or '?'}) "
                    + ("sent no status for " f"{c.proc.lost_after:g} s: counted as lost"
                       if c.killed == "lost" else "ended on its own"))
            if c.killed is None and not c.alive():
                c.killed = f"exited ({c.proc.returncode})"
                say(f"pherocom swarm: robot {rid} (pid {c.pid}) exited with status {c.proc.returncode}: "
                    f"{_tail(c.log, 2)}")
