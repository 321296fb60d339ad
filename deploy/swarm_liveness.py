"""Which robot processes the launcher counts as alive, and who must hear the network again.

* A status message counts only if it is from the process that holds the robot's id: a local
  child's pid, or the remote process (pid and nonce) that joined first (children.RemoteProc).
  Another process claiming a remote id is an *imposter*: queued, and told to stop by the
  launcher's main thread.
* A remote robot whose liveliness token has been gone for ``--remote-timeout`` is *lost*
  (deploy/presence.py, children.RemoteProc); its token back, *rejoined*; a local child that exited
  on its own is marked with its exit status.
* After a live loss or partition change, a robot that becomes ready (it may have read an older
  config) or rejoins (it may have missed the commands) is queued for a *resync*.

Status messages arrive on zenoh's threads (``take_status``); ``check`` runs on the main thread.
"""

from __future__ import annotations

import queue
from collections.abc import Callable

from pherocom.transport.protocol import CmdLoss, CmdPartition, CmdStop
from pherocom.world.specs import Network

from .children import Child, Ending, _tail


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
        else:
            cur.nonce = d.get("nonce")  # the local process's token names it (deploy/presence.py)
        if d.get("state") == "ready" and self.live_changes and (rid, d.get("nonce")) not in self._resynced:
            self._resynced.add((rid, d.get("nonce")))  # once per process: it may have read an old config
            self.resync.put(rid)
        return keep

    def drain(self, q: queue.Queue) -> list:
        out = []
        while not q.empty():
            out.append(q.get_nowait())
        return out

    def orders(self, network: Network, children: dict[int, Child],
               say: Callable[[str], None]) -> list[tuple[int, bytes]]:
        """What to send to whom (robot id, command payload) for the queued resyncs (the current
        loss and partition) and imposters (a stop that names the imposter's nonce)."""
        out = []
        for rid in self.drain(self.resync):
            out += [(rid, CmdLoss(network.loss).encode()), (rid, CmdPartition(network.partition).encode())]
        for rid, nonce, pid, host in self.drain(self.imposters):
            c = children.get(rid)
            say(f"pherocom swarm: robot {rid} claimed again by pid {pid} on {host or '?'}; told to stop "
                f"(the id belongs to pid {c.pid if c else '?'})")
            out.append((rid, CmdStop(nonce, f"robot id {rid} is taken by another process").encode()))
        return out

    def check(self, children: dict[int, Child], say: Callable[[str], None]) -> None:
        """Mark robots lost, rejoined, ended or exited since the last check (``Child.ending``)."""
        for rid, c in children.items():
            if c.ending is Ending.LOST and (c.alive() or c.proc.returncode == 0):  # heard again: the same process
                c.ending = None
                say(f"pherocom swarm: robot {rid} (pid {c.pid} on {c.proc.host or '?'}) is heard again "
                    f"after {c.proc.silent_s:.1f} s lost in all: rejoined")
                if self.live_changes:  # it may have missed loss/partition commands meanwhile
                    self.resync.put(rid)
            if c.ending is None and not c.alive() and c.remote:
                c.ending = Ending.LOST if c.proc.lost else Ending.ENDED
                say(f"pherocom swarm: robot {rid} (pid {c.pid} on {c.proc.host or '?'}) "
                    + ("sent no status for " f"{c.proc.lost_after:g} s: counted as lost"
                       if c.ending is Ending.LOST else "ended on its own"))
            if c.ending is None and not c.alive():
                c.ending = Ending.EXITED
                say(f"pherocom swarm: robot {rid} (pid {c.pid}) exited with status {c.proc.returncode}: "
                    f"{_tail(c.log, 2)}")

    def end(self, children: dict[int, Child]) -> None:
        """At the end of a run: a remote robot that never came is not waited for."""
        for c in children.values():
            if c.remote and not c.proc.joined:
                c.proc.never_joined()
                c.ending = Ending.NEVER_JOINED


# -- the state of every process, read on the main thread --------------------------------
def died_starting(world: Child, children: dict[int, Child]) -> str | None:
    """Why the run cannot start: a process that exited while starting (None if none did)."""
    if not world.alive():
        return f"the world server exited with status {world.proc.returncode} while starting: {_tail(world.log)}"
    for rid, c in children.items():
        if not c.alive():
            return f"robot {rid} (pid {c.pid}) exited with status {c.proc.returncode} while starting: {_tail(c.log)}"
    return None


def not_ready(world: Child, world_status: dict, children: dict[int, Child],
              status: dict[int, dict]) -> tuple[bool, list[int]]:
    """Whether the world reported ready (this process of it), and the robot ids that did not yet."""
    world_ok = world_status.get("state") in ("ready", "running") and world_status.get("pid") == world.pid
    waiting = [rid for rid in children if status.get(rid, {}).get("state") not in ("ready", "running")]
    return world_ok, waiting


def not_ready_message(timeout: float, world_ok: bool, waiting: list[int], out) -> str:
    """Who kept the run from starting (the first 8 robots by id, then how many more)."""
    who = ([] if world_ok else ["the world server"]) + [f"robot {r}" for r in waiting[:8]]
    more = f" and {len(waiting) - 8} more" if len(waiting) > 8 else ""
    return f"not ready after {timeout:g} s: {', '.join(who)}{more} (see {out / 'logs'})"


def world_steps(world_status: dict) -> dict[int, int]:
    """The ground truth's step ends per robot id, from the world's status ({} before it says).

    >>> world_steps({"robots": [0, 2], "robot_steps": [5, 7]}), world_steps({})
    ({0: 5, 2: 7}, {})
    """
    ids, steps = world_status.get("robots"), world_status.get("robot_steps")
    return dict(zip(ids, steps)) if ids and steps and len(ids) == len(steps) else {}


def progress_line(now: float, world_status: dict, children: dict[int, Child], status: dict[int, dict]) -> str:
    """The launcher's line every 5 s: simulated time, task points, robots alive, their step rate
    (a robot's own count, but never more than the steps the world saw it end)."""
    ws = world_status
    truth = world_steps(ws)
    steps = [min(status.get(r, {}).get("steps", 0), truth.get(r, 0)) if truth else status.get(r, {}).get("steps", 0)
             for r, c in children.items() if c.alive()]
    alive = sum(c.alive() for c in children.values())
    rate = (sum(steps) / len(steps) / now) if steps and now > 0 else 0.0
    return (f"pherocom swarm: t={now:5.1f}s sim={ws.get('sim_time', 0):7.1f}s task-points={ws.get('task_points', 0)} "
            f"robots alive={alive}/{len(children)} steps/s per robot={rate:.1f}")
