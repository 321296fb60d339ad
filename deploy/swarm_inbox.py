"""What the launcher hears on the run's network, filled on zenoh's threads: each robot's last
status (only those that swarm_liveness lets through), the world's last status, each robot's last
published map, and the ctl queries, answered later on the main thread (swarm_control).

>>> from types import SimpleNamespace as NS
>>> from pherocom.transport.protocol import WorldStatus
>>> box = Inbox(Liveness(), children={})
>>> box.on_world_status(NS(payload=NS(to_bytes=lambda: b"junk")))  # undecodable: ignored
>>> print(box.world_status)
None
>>> box.on_map(NS(key_expr="pherocom/R/robot/2/map", payload=NS(to_bytes=lambda: b"junk")))
>>> dict(box.dropped)
{'map_malformed': 1}
"""

from __future__ import annotations

import collections
import queue

from pherocom.transport.keys import parse_robot_key
from pherocom.transport.protocol import PheromoneMap, ProtocolError, RobotStatus, WorldStatus, decode_or_none

from .children import Child
from .swarm_liveness import Liveness


class Inbox:
    def __init__(self, liveness: Liveness, children: dict[int, Child]) -> None:
        self.liveness = liveness
        self.children = children  # the launcher's: robot id -> its current process
        self.status: dict[int, RobotStatus] = {}  # robot id -> last status (this incarnation)
        self.world_status: WorldStatus | None = None  # the world's last status (None: not heard yet)
        self.maps: dict[int, bytes] = {}  # robot id -> its last published map (PheromoneMap payload)
        self.ctl: queue.Queue = queue.Queue()  # zenoh queries on ctl/<op>
        # payloads dropped, by kind and cause: '<status|map>_<malformed|forged>' (a payload on
        # robot/<k>/... naming another robot is forged: the key is the ACL's vouched identity)
        self.dropped: collections.Counter = collections.Counter()

    def _key_id(self, sample, kind: str) -> int | None:
        try:
            return parse_robot_key(str(sample.key_expr)).robot_id
        except ValueError:
            self.dropped[f"{kind}_malformed"] += 1
            return None

    def on_status(self, sample) -> None:
        rid = self._key_id(sample, "status")
        if rid is None:
            return
        st = decode_or_none(RobotStatus, sample, self.dropped, rid, "status_")
        if st is not None and self.liveness.take_status(self.children.get(rid), st):
            self.status[rid] = st

    def on_world_status(self, sample) -> None:
        ws = decode_or_none(WorldStatus, sample)
        if ws is not None:
            self.world_status = ws

    def on_map(self, sample) -> None:
        rid = self._key_id(sample, "map")
        if rid is None:
            return
        buf = sample.payload.to_bytes()
        try:
            named = PheromoneMap.robot_id_of(buf)
        except ProtocolError:
            self.dropped["map_malformed"] += 1
            return
        if named != rid:
            self.dropped["map_forged"] += 1
            return
        self.maps[rid] = buf

    def on_ctl(self, query) -> None:
        self.ctl.put(query)

    def taken(self) -> dict[str, dict]:
        """Remote ids a process already holds (ids are single-use: a lost process may come back)."""
        return {str(rid): {"pid": c.proc.pid, "host": c.proc.host} for rid, c in list(self.children.items())
                if c.remote and c.proc.joined}
