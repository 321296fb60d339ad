"""The launcher's control: one handler per transport.control op (scheduled faults and ``pherocom
ctl`` alike), the ctl queries it answers, and the live status ``ctl status`` shows.

The handlers act on a ``ControlHost`` (the Launcher; a fake one in the tests: what it does for
the robots, tell the world or the robots, schedule) and on its robot processes, ``Robots``
(deploy/swarm_fleet.Fleet: which process holds each id, and a new one started).
A refused command is a UsageError whose one-line message is the ctl reply's ``error``.
"""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

from pherocom.agent.errors import UsageError
from pherocom.transport.control import Command
from pherocom.transport.keys import parse_ctl_key
from pherocom.transport.protocol import CmdAdd, CmdLoss, CmdPartition, RobotStatus, WorldStatus

from .children import Child, Ending


class Robots(Protocol):
    """The launcher's robot processes (deploy/swarm_fleet.Fleet)."""

    children: dict[int, Child]  # robot id -> its current process
    previous: dict[int, list[dict]]  # robot id -> final statuses of older incarnations
    next_id: int  # ids below it are given out

    def new_robot_ids(self, n: int) -> list[int]: ...
    def spawn_robot(self, rid: int, incarnation: int = 0) -> Child: ...
    def final_status(self, rid: int, c: Child) -> dict | None: ...


class ControlHost(Protocol):
    """What the control handlers need of the launcher."""

    events_done: list[dict]

    def request_stop(self) -> None: ...
    def robot_id_room(self) -> int: ...
    def set_network(self, **changes) -> None: ...
    def tell_world(self, payload: bytes) -> None: ...
    def tell_robots(self, payload: bytes) -> None: ...
    def schedule(self, t: float, command: Command) -> None: ...
    def now(self) -> float: ...
    def live_status(self) -> dict: ...
    def log(self, msg: str) -> None: ...


class Control:
    def __init__(self, host: ControlHost, robots: Robots) -> None:
        self.host = host
        self.robots = robots

    # -- actions (scheduled faults and ctl): one handler per transport.control op --------
    def act(self, cmd: Command) -> str:
        """Carry out a command; returns the line for the log and the ctl reply."""
        handler = {"kill": self._kill, "pause": self._pause_or_resume, "resume": self._pause_or_resume,
                   "restart": self._restart,
                   "add": self._add, "loss": self._loss, "partition": self._partition, "stop": self._stop}.get(cmd.op)
        if handler is None:
            raise UsageError(f"unknown action {cmd.op!r}")
        return handler(cmd)

    def _local(self, cmd: Command) -> Child:
        """The robot a signal is for; only a robot of this host can be signalled."""
        c = self._robot(cmd.robot)
        if c.remote:
            raise UsageError(f"{cmd.op}: robot {cmd.robot} runs on another host (pid {c.pid} on {c.proc.host or '?'}); "
                             "only its own host can signal it")
        return c

    def _kill(self, cmd: Command) -> str:
        c = self._local(cmd)
        if not c.alive():
            return f"robot {cmd.robot} is already dead"
        _kill(c, Ending.KILL)
        return f"robot {cmd.robot} (pid {c.pid}) killed"

    def _pause_or_resume(self, cmd: Command) -> str:
        c = self._local(cmd)
        if not c.alive():
            return f"robot {cmd.robot} is dead"
        c.paused = cmd.op == "pause"
        c.signal(signal.SIGSTOP if c.paused else signal.SIGCONT)
        if not c.paused:
            return f"robot {cmd.robot} (pid {c.pid}) resumed"
        if cmd.seconds:
            self.host.schedule(self.host.now() + cmd.seconds, Command("resume", robot=cmd.robot))
        return f"robot {cmd.robot} (pid {c.pid}) paused" + (f" for {cmd.seconds:g} s" if cmd.seconds else "")

    def _restart(self, cmd: Command) -> str:
        rid = cmd.robot
        c = self._local(cmd)
        if c.alive():
            c.ending = Ending.RESTART
            c.signal(signal.SIGCONT)
            c.signal(signal.SIGTERM)
            try:
                c.proc.wait(3.0)
            except subprocess.TimeoutExpired:
                c.signal(signal.SIGKILL)
                c.proc.wait()
        return self._start_again(rid, c)

    def replace_lost(self, rid: int) -> str:
        """A local robot lost while its process lived (swarm_liveness.Liveness.absent): killed, its
        ending LOST, and a new process started for its id, as ``restart`` does."""
        c = self.robots.children[rid]
        _kill(c, Ending.LOST)
        return self._start_again(rid, c)

    def _start_again(self, rid: int, c: Child) -> str:
        """A new process for robot ``rid`` after ``c`` ended (its last status kept as an older life)."""
        robots = self.robots
        last = robots.final_status(rid, c)
        if last:
            robots.previous.setdefault(rid, []).append(last)
        n = robots.spawn_robot(rid, c.incarnation + 1)
        return f"robot {rid} restarted (pid {c.pid} -> {n.pid})"

    def _add(self, cmd: Command) -> str:
        from pherocom.agent.params import MAX_ROBOTS

        robots = self.robots
        room = self.host.robot_id_room() - robots.next_id
        if not 1 <= cmd.n <= room:
            raise UsageError(f"add: N must be in 1..{room} (a run has at most {MAX_ROBOTS} robot ids), got {cmd.n}")
        ids = robots.new_robot_ids(cmd.n)
        self.host.tell_world(CmdAdd(ids).encode())
        time.sleep(0.05)  # the world places the discs before the robots look for them
        pids = [robots.spawn_robot(r).pid for r in ids]
        return f"robots {ids} added (pids {pids})"

    def _loss(self, cmd: Command) -> str:
        self.host.set_network(loss=cmd.spec)
        self.host.tell_robots(CmdLoss(cmd.spec).encode())
        return f"loss now {cmd.spec or 'none'!r}"

    def _partition(self, cmd: Command) -> str:
        self.host.set_network(partition=cmd.spec)
        self.host.tell_robots(CmdPartition(cmd.spec).encode())
        if cmd.seconds is not None:  # a scheduled partition heals itself
            self.host.schedule(self.host.now() + cmd.seconds, Command("partition", spec=""))
        return f"partition {cmd.spec}" if cmd.spec else "partition healed"

    def _stop(self, cmd: Command) -> str:
        self.host.request_stop()
        return "stopping"

    def _robot(self, rid: int) -> Child:
        children = self.robots.children
        c = children.get(int(rid))
        if c is None:
            ids = sorted(children)
            raise UsageError(f"robot {rid} out of range: this run has robots {ids[0]}..{ids[-1]}" if ids else "no robots")
        return c

    # -- ctl ----------------------------------------------------------------------
    def answer(self, op: str, raw: bytes | None) -> dict:
        """The reply to a ctl query for ``op`` with JSON payload ``raw``: ``{'ok': True, ...}`` or
        ``{'ok': False, 'error': one line}``; a command that fails never ends the run."""
        h = self.host
        try:
            args = json.loads(raw or b"{}") if raw is not None else {}
            command = Command.from_payload(op, args)
            if op == "status":
                return {"ok": True, **h.live_status()}
            if op == "partition":  # command-line ones may name robots --add brings later; ctl's not
                command.check_robots(self.robots.next_id)
            msg = self.act(command)
            h.events_done.append({"t": round(h.now(), 3), "op": op, "arg": command.payload(),
                                  "via": "ctl", "result": msg})
            h.log(f"pherocom swarm: ctl {op}: {msg}")
            return {"ok": True, "message": msg}
        except (UsageError, ValueError, KeyError, TypeError, OverflowError) as e:
            return {"ok": False, "error": str(e) or type(e).__name__}
        except Exception as e:  # noqa: BLE001 - a control command must never end the run
            h.log(f"pherocom swarm: ctl {op} failed: {type(e).__name__}: {e}")
            return {"ok": False, "error": f"{op} failed: {type(e).__name__}: {e}"}

    def serve(self, queries: queue.Queue, reply_key) -> None:
        """Answer every waiting ctl query (zenoh queries on ``ctl/<op>``; ``reply_key(op)`` the key)."""
        while True:
            try:
                q = queries.get_nowait()
            except queue.Empty:
                return
            with q:
                op = parse_ctl_key(str(q.key_expr))[1]  # the queryable is on ctl/**: always one
                reply = self.answer(op, q.payload.to_bytes() if q.payload is not None else None)
                q.reply(reply_key(op), json.dumps(reply))


def _kill(c: Child, ending: Ending) -> None:
    """SIGKILL (after a SIGCONT, should it be stopped) and reap a local process, marked ``ending``."""
    c.ending = ending
    c.signal(signal.SIGCONT)
    c.signal(signal.SIGKILL)
    c.proc.wait()


def live_status(run_id: str, env: str, elapsed: float, children: dict[int, Child], status: dict[int, RobotStatus],
                ws: WorldStatus | None, world_pid: int | None, out: Path,
                present: Callable[[int], bool | None] = lambda _rid: None) -> dict:
    """What ``ctl status`` shows: every robot's process, state, steps and aggregations, and whether
    it holds its liveliness token (``present``, deploy/presence.py; None where nobody asked)."""
    robots = []
    for rid in sorted(children):
        c = children[rid]
        st = status.get(rid)
        state = (st.state if st else None) or ("not joined" if c.remote and not c.proc.joined else None)
        robots.append({"id": rid, "pid": c.pid, "alive": c.alive(), "paused": c.paused, "state": state,
                       "remote": c.remote, "host": c.proc.host if c.remote else None,
                       "steps": st.steps if st else 0, "cell": st.cell if st else None,
                       "aggregations": st.counters.get("aggregations", 0) if st else 0, "present": present(rid)})
    return {"run": run_id, "env": env, "elapsed_s": round(elapsed, 3),
            "sim_seconds": ws.sim_time if ws else None, "task_points": ws.task_points if ws else None,
            "world_pid": world_pid, "robots": robots, "run_dir": str(out)}
