"""Which robot processes the launcher counts as alive, and who must hear the network again.

* A status message counts only if it is from the process that holds the robot's id: a local
  child's pid, or the remote process (pid and nonce) that joined first (children.RemoteProc).
  Another process claiming a remote id is an *imposter*: queued, and told to stop by the
  launcher's main thread.
* A remote robot whose liveliness token has been gone for ``--remote-timeout`` is *lost*
  (deploy/presence.py, children.RemoteProc); its token back, *rejoined*; a local child that exited
  on its own is marked with its exit status; a local child whose process lives but whose token has
  been gone for ``--remote-timeout`` (its session died: a stall or a cut longer than zenoh's lease)
  is *absent*: the launcher counts it lost, kills it and starts it again (``absent``). A robot
  the launcher paused is not judged; paused past zenoh's lease it loses its token, and on resume
  its client session reconnects by itself and declares it again (tests/test_swarm_presence.py),
  so its clock starts at the resume and it goes on.
* After a live loss or partition change, a robot that becomes ready (it may have read an older
  config) or rejoins (it may have missed the commands) is queued for a *resync*.

Status messages arrive on zenoh's threads (``take_status``); ``check`` runs on the main thread.
"""

from __future__ import annotations

import queue
from collections.abc import Callable

from pherocom.transport.protocol import CmdLoss, CmdPartition, CmdStop, RobotStatus, WorldStatus
from pherocom.world.specs import Network

from .children import Child, Ending, log_tail


class Liveness:
    def __init__(self) -> None:
        self.imposters: queue.Queue = queue.Queue()  # (rid, nonce, pid, host) of second processes claiming an id
        self.resync: queue.Queue = queue.Queue()  # robots to tell the current loss and partition
        self.live_changes = False  # loss or partition changed during the run
        self._resynced: set = set()
        self._absent_since: dict[tuple[int, str | None], float] = {}  # (local robot id, nonce) -> when seen tokenless

    def take_status(self, cur: Child | None, st: RobotStatus) -> bool:
        """Whether status ``st`` is from ``cur``, the process holding its robot id (keep it then)."""
        rid = st.id
        if cur is None:
            return False
        keep = True
        if cur.remote:
            keep = cur.proc.seen(st)
            if not keep and st.nonce and not st.final and st.state != "stopped":
                self.imposters.put((rid, st.nonce, st.pid, st.host))  # main thread stops it
                return False
        elif st.pid != cur.pid:
            return False
        else:
            cur.nonce = st.nonce  # the local process's token names it (deploy/presence.py)
        if st.state == "ready" and self.live_changes and (rid, st.nonce) not in self._resynced:
            self._resynced.add((rid, st.nonce))  # once per process: it may have read an old config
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
                    f"{log_tail(c.log, 2)}")

    def absent(self, children: dict[int, Child], present: Callable[[int], bool], timeout: float,
               now: float) -> list[int]:
        """Local robots whose live process (not paused by the launcher, its nonce known from its
        statuses) held no liveliness token for ``timeout`` seconds up to ``now``: lost, as a remote
        robot would be (children.RemoteProc judges those).

        >>> from types import SimpleNamespace as NS
        >>> kid = lambda **k: NS(**{"remote": False, "ending": None, "paused": False, "nonce": "a",
        ...                         "alive": lambda: True, **k})
        >>> kids, held = {0: kid(), 1: kid(paused=True), 2: kid(nonce=None), 3: kid(remote=True)}, {0}
        >>> lv = Liveness()
        >>> lv.absent(kids, held.__contains__, 2.0, 10.0), lv.absent(kids, lambda r: False, 2.0, 11.0)
        ([], [])
        >>> lv.absent(kids, lambda r: False, 2.0, 12.5), lv.absent(kids, lambda r: False, 2.0, 13.0)
        ([], [0])
        """
        lost = []
        for rid, c in children.items():
            key = (rid, c.nonce)
            if c.remote or c.ending is not None or c.paused or c.nonce is None or not c.alive() or present(rid):
                self._absent_since.pop(key, None)
                continue
            if now - self._absent_since.setdefault(key, now) >= timeout:
                del self._absent_since[key]
                lost.append(rid)
        return lost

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
        return f"the world server exited with status {world.proc.returncode} while starting: {log_tail(world.log)}"
    for rid, c in children.items():
        if not c.alive():
            return f"robot {rid} (pid {c.pid}) exited with status {c.proc.returncode} while starting: {log_tail(c.log)}"
    return None


READY = ("ready", "running")


def not_ready(world: Child, ws: WorldStatus | None, children: dict[int, Child],
              status: dict[int, RobotStatus]) -> tuple[bool, list[int]]:
    """Whether the world reported ready (this process of it), and the robot ids that did not yet."""
    world_ok = ws is not None and ws.state in READY and ws.pid == world.pid
    waiting = [rid for rid in children if (st := status.get(rid)) is None or st.state not in READY]
    return world_ok, waiting


def not_ready_message(timeout: float, world_ok: bool, waiting: list[int], out) -> str:
    """Who kept the run from starting (the first 8 robots by id, then how many more)."""
    who = ([] if world_ok else ["the world server"]) + [f"robot {r}" for r in waiting[:8]]
    more = f" and {len(waiting) - 8} more" if len(waiting) > 8 else ""
    return f"not ready after {timeout:g} s: {', '.join(who)}{more} (see {out / 'logs'})"


def world_steps(ws: WorldStatus | None) -> dict[int, int]:
    """The ground truth's step ends per robot id, from the world's status ({} before it says).

    >>> from types import SimpleNamespace as NS
    >>> world_steps(NS(robots=[0, 2], robot_steps=[5, 7])), world_steps(None)
    ({0: 5, 2: 7}, {})
    """
    if ws is None:
        return {}
    ids, steps = ws.robots, ws.robot_steps
    return dict(zip(ids, steps)) if ids and steps and len(ids) == len(steps) else {}


def steps_of(status: dict[int, RobotStatus], rid: int) -> int:
    """The steps robot ``rid`` said it made (0 before its first status)."""
    st = status.get(rid)
    return st.steps if st is not None else 0


def progress_line(now: float, ws: WorldStatus | None, children: dict[int, Child], status: dict[int, RobotStatus]) -> str:
    """The launcher's line every 5 s: simulated time, task points, robots alive, their step rate
    (a robot's own count, but never more than the steps the world saw it end)."""
    truth = world_steps(ws)
    steps = [min(steps_of(status, r), truth.get(r, 0)) if truth else steps_of(status, r)
             for r, c in children.items() if c.alive()]
    alive = sum(c.alive() for c in children.values())
    rate = (sum(steps) / len(steps) / now) if steps and now > 0 else 0.0
    sim, points = (ws.sim_time, ws.task_points) if ws is not None else (0, 0)
    return (f"pherocom swarm: t={now:5.1f}s sim={sim:7.1f}s task-points={points} "
            f"robots alive={alive}/{len(children)} steps/s per robot={rate:.1f}")
