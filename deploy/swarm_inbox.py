"""What the launcher hears on the run's network, filled on zenoh's threads: each robot's last
status (only those that swarm_liveness lets through), the world's last status, each robot's last
published map, and the ctl queries, answered later on the main thread (swarm_control).

>>> from types import SimpleNamespace as NS
>>> from pherocom.transport.protocol import WorldStatus
>>> box = Inbox(Liveness(), children={})
>>> box.on_world_status(NS(payload=NS(to_bytes=lambda: b"junk")))  # undecodable: ignored
>>> box.world_status
{}
"""

from __future__ import annotations

import queue

from pherocom.transport.keys import parse_robot_key
from pherocom.transport.protocol import ProtocolError, RobotStatus, WorldStatus

from .children import Child
from .swarm_liveness import Liveness


class Inbox:
    def __init__(self, liveness: Liveness, children: dict[int, Child]) -> None:
        self.liveness = liveness
        self.children = children  # the launcher's: robot id -> its current process
        self.status: dict[int, dict] = {}  # robot id -> last status (this incarnation)
        self.world_status: dict = {}
        self.maps: dict[int, bytes] = {}  # robot id -> its last published map (PheromoneMap payload)
        self.ctl: queue.Queue = queue.Queue()  # zenoh queries on ctl/<op>

    def on_status(self, sample) -> None:
        try:
            d = RobotStatus.decode(sample.payload.to_bytes()).as_dict()
        except ProtocolError:
            return
        if self.liveness.take_status(self.children.get(d["id"]), d):
            self.status[d["id"]] = d

    def on_world_status(self, sample) -> None:
        try:
            self.world_status = WorldStatus.decode(sample.payload.to_bytes()).as_dict()
        except ProtocolError:
            pass

    def on_map(self, sample) -> None:
        try:
            rid = parse_robot_key(str(sample.key_expr)).robot_id
        except ValueError:
            return
        self.maps[rid] = sample.payload.to_bytes()

    def on_ctl(self, query) -> None:
        self.ctl.put(query)

    def taken(self) -> dict[str, dict]:
        """Remote ids a process already holds (ids are single-use: a lost process may come back)."""
        return {str(rid): {"pid": c.proc.pid, "host": c.proc.host} for rid, c in list(self.children.items())
                if c.remote and c.proc.joined}
