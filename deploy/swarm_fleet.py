"""The launcher's robot processes: robot id -> its current process (``children``, the one dict
the inbox, presence and liveness read), the final statuses of older incarnations (``previous``,
for the summary), and the ids given out (``next_id``). A local robot is started through
deploy/supervisor.Processes (forked or executed, reaped at the end); a robot of another host is a
RemoteProc awaited on the bus (deploy/children.py). Killing, restarting and replacing a robot is
deploy/swarm_control.Control's, which starts the new incarnation here."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Protocol

from pherocom.transport.protocol import CmdStop, RobotStatus
from pherocom.world import rundir
from pherocom.world.specs import SwarmSpec

from .children import Child, RemoteProc
from .presence import Presence
from .robot_options import RobotOptions
from .supervisor import Processes
from .swarm_bus import RunBus
from .swarm_results import last_status


class FleetHost(Protocol):
    """What the fleet reads of the launcher, when it starts a robot."""

    out: Path  # the run directory (config.json, logs/, robots/)
    spec: SwarmSpec
    status: dict[int, RobotStatus]  # the inbox's: robot id -> its process's last status
    procs: Processes
    bus: RunBus
    presence: Presence


def modules(spec: SwarmSpec) -> tuple[str, str]:
    """The world's and a robot's module: deploy/floor.py's stand-ins in a floor run (bench-swarm --floor)."""
    return ("pherocom.deploy.floor",) * 2 if spec.floor else ("pherocom.world.server", "pherocom.deploy.robot")


class Fleet:
    def __init__(self, host: FleetHost) -> None:
        self.host = host
        self.children: dict[int, Child] = {}  # robot id -> its current process
        self.previous: dict[int, list[dict]] = {}  # robot id -> final statuses of older incarnations
        self.next_id = 0  # ids below it are given out

    def new_robot_ids(self, n: int) -> list[int]:
        """The next ``n`` robot ids, given out."""
        ids = list(range(self.next_id, self.next_id + n))
        self.next_id += n
        return ids

    def spawn_robot(self, rid: int, incarnation: int = 0) -> Child:
        """A local process for robot ``rid`` (``incarnation`` > 0: a restart)."""
        out = self.host.out
        name = f"robot_{rid}" + (f".{incarnation}" if incarnation else "")
        opts = RobotOptions(rid, config=str(rundir.config_path(out)), parent_pid=os.getpid(), incarnation=incarnation)
        return self._hold(self.host.procs.spawn(name, modules(self.host.spec)[1], opts.argv(),
                                                rundir.log_path(out, name), rid, incarnation))

    def add_remote(self, rid: int) -> Child:
        """A robot id that a process on another host will take (``pherocom robot``)."""
        h = self.host
        stop = lambda: h.bus.tell_robot(rid, CmdStop().encode())  # noqa: E731
        c = Child(f"robot_{rid}", rid, RemoteProc(rid, stop, h.spec.network.remote_timeout, h.presence.nonces(rid)),
                  rundir.log_path(h.out, f"robot_{rid}"))
        h.procs.add(c)
        return self._hold(c)

    def _hold(self, c: Child) -> Child:
        """``c`` holds its robot id now; the statuses of the process before it are not its."""
        self.children[c.rid] = c
        self.host.status.pop(c.rid, None)
        return c

    def final_status(self, rid: int, c: Child) -> dict | None:
        """The last status of process ``c``: its final file in robots/, else the last one heard."""
        return last_status(rundir.read_robot_status(self.host.out, rid), self.host.status.get(rid), c.pid)
