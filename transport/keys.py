"""Zenoh key expressions of a run: builders (:class:`Keys`) and parsers (``parse_*_key``), the
only place keys are put together or split. Everything lives under ``pherocom/<run>/``; the table
of the key space (every key, who sends it to whom, its payload codec) is in
``transport/protocol.py``.

ViBIT messages go on ``vibit/<region>/<robot_id>``. Regions are square tiles of ``tile`` cells,
named ``<tx>_<ty>`` (tile column, tile row). A robot publishes on the region of its cell and
subscribes to every region that overlaps the Chebyshev square of its radius, so Zenoh routes a
message only to robots that may be in range; the receiver still checks the exact range
(transport.link). Tile trade-off, for radius r: a robot subscribes to at most (ceil((2r + 1) /
tile) + 1)**2 regions, and it is sent messages from up to that many tiles' area, of which only
(2r + 1)**2 cells are in range. DEFAULT_TILE = 10 at r = 13: <= 16 subscriptions, <= 40x40
cells heard for 27x27 in range (~2.2x). Tile 20 would mean <= 9 subscriptions but ~4.9x the
irrelevant traffic; tile 5 would mean <= 49. Subscribing only changes when the robot crosses a
tile boundary of the square.

Senders are placed by the cell they state (or, for a moving robot, the cell
they were on when they published): add a cell or two of margin to ``radius``
if the range check uses true poses that can be ahead of the stated cell.

>>> k = Keys("r1")
>>> k.vibit((23, 7), 4), k.poses, k.target(4), k.cmd_robot(4), k.ctl
('pherocom/r1/vibit/2_0/4', 'pherocom/r1/world/poses', 'pherocom/r1/robot/4/target', 'pherocom/r1/cmd/robot/4', 'pherocom/r1/ctl/**')
>>> parse_robot_key(k.arrival(4)), parse_ctl_key(k.ctl_key("stop")), ctl_key("status")
(RobotKey(run='r1', robot_id=4, topic='arrival'), ('r1', 'stop'), 'pherocom/*/ctl/status')
>>> k.subscriptions((23, 7), 5, 10, (80, 120))
['pherocom/r1/vibit/1_0/*', 'pherocom/r1/vibit/2_0/*', 'pherocom/r1/vibit/1_1/*', 'pherocom/r1/vibit/2_1/*']
>>> subscription_regions((23, 7), None, 10, (80, 120))
['pherocom/*/vibit/**']
>>> parse_vibit_key('pherocom/r1/vibit/2_0/4')
('r1', '2_0', 4)
>>> k.alive(4, "9f3a"), k.alive_all, parse_alive_key(k.alive(4, "9f3a"))
('pherocom/r1/alive/robot/4/9f3a', 'pherocom/r1/alive/robot/*/*', AliveKey(run='r1', robot_id=4, nonce='9f3a'))
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import NamedTuple

PREFIX = "pherocom"
DEFAULT_TILE = 10
ROBOT_TOPICS = ("target", "arrival", "status", "map", "agg")  # robot/<id>/<topic>
_CHUNK = re.compile(r"[A-Za-z0-9_.\-]+")  # no '/', '*', '$', '?', '#', spaces: one literal key chunk


def check_run(run: str, what: str = "run id") -> str:
    """A name usable as one literal key chunk (letters, digits, '_', '.', '-')."""
    if not isinstance(run, str) or not _CHUNK.fullmatch(run):
        raise ValueError(f"{what} {run!r} must be letters, digits, '_', '.', '-' (one key chunk)")
    return run


def region_of(cell: tuple[int, int], tile: int = DEFAULT_TILE) -> str:
    """The region (tile) name of cell (x, y).

    >>> region_of((0, 0)), region_of((23, 7)), region_of((23, 7), tile=5)
    ('0_0', '2_0', '4_1')
    """
    if tile < 1:
        raise ValueError(f"tile must be >= 1 cell, got {tile}")
    return f"{int(cell[0]) // tile}_{int(cell[1]) // tile}"


def covered_tiles(cell: tuple[int, int], radius: int, tile: int, shape: tuple[int, int]) -> list[tuple[int, int]]:
    """Tiles (tx, ty) that overlap the radius square around cell, clipped to the (H, W) map."""
    if tile < 1:
        raise ValueError(f"tile must be >= 1 cell, got {tile}")
    h, w = shape
    x, y = int(cell[0]), int(cell[1])
    xs = range(max(0, x - radius) // tile, min(w - 1, x + radius) // tile + 1)
    ys = range(max(0, y - radius) // tile, min(h - 1, y + radius) // tile + 1)
    return [(tx, ty) for ty in ys for tx in xs]


def subscription_regions(cell: tuple[int, int], radius: int | None, tile: int, shape: tuple[int, int],
                         run: str = "*") -> list[str]:
    """Key expressions a robot at ``cell`` subscribes to, to hear every sender within ``radius``.

    ``radius`` None (unlimited) or a square covering the whole map gives one
    wildcard; 0 gives none. ``run`` '*' matches any run (the wire header's run
    then tells foreign messages apart); prefer :meth:`Keys.subscriptions`.
    """
    base = f"{PREFIX}/{run if run == '*' else check_run(run)}/vibit"
    if radius is None:
        return [f"{base}/**"]
    if radius <= 0:
        return []
    tiles = covered_tiles(cell, radius, tile, shape)
    if len(tiles) == (-(-shape[0] // tile)) * (-(-shape[1] // tile)):
        return [f"{base}/**"]
    return [f"{base}/{tx}_{ty}/*" for tx, ty in tiles]


def parse_vibit_key(key: str) -> tuple[str, str, int]:
    """(run, region, robot id) of a ViBIT key; ValueError if it is not one."""
    parts = str(key).split("/")
    if len(parts) != 5 or parts[0] != PREFIX or parts[2] != "vibit" or not parts[4].isdigit():
        raise ValueError(f"not a ViBIT key: {key!r}")
    return parts[1], parts[3], int(parts[4])


class RobotKey(NamedTuple):
    run: str
    robot_id: int
    topic: str  # one of ROBOT_TOPICS


def parse_robot_key(key: str) -> RobotKey:
    """The parts of ``pherocom/<run>/robot/<id>/<topic>``; ValueError if it is not one."""
    parts = str(key).split("/")
    if len(parts) != 5 or parts[0] != PREFIX or parts[2] != "robot" or not parts[3].isdigit() \
            or parts[4] not in ROBOT_TOPICS:
        raise ValueError(f"not a robot key: {key!r}")
    return RobotKey(parts[1], int(parts[3]), parts[4])


class AliveKey(NamedTuple):
    run: str
    robot_id: int
    nonce: str  # the process's own random id (RobotStatus.nonce)


def parse_alive_key(key: str) -> AliveKey:
    """The parts of a robot process's liveliness token ``pherocom/<run>/alive/robot/<id>/<nonce>``;
    ValueError if it is not one."""
    parts = str(key).split("/")
    if len(parts) != 6 or parts[0] != PREFIX or parts[2:4] != ["alive", "robot"] or not parts[4].isdigit() \
            or not _CHUNK.fullmatch(parts[5]):
        raise ValueError(f"not a liveliness key: {key!r}")
    return AliveKey(parts[1], int(parts[4]), parts[5])


def parse_ctl_key(key: str) -> tuple[str, str]:
    """(run, command) of a ``ctl`` query's key (the run may be a wildcard, the command is the rest
    of the key, for the launcher to refuse if it is not one); ValueError if not under ``ctl/``."""
    parts = str(key).split("/", 3)
    if len(parts) != 4 or parts[0] != PREFIX or parts[2] != "ctl" or not parts[3]:
        raise ValueError(f"not a control key: {key!r}")
    return parts[1], parts[3]


def ctl_key(command: str, run: str = "*") -> str:
    """Where ``pherocom ctl`` queries ``command``; run '*' asks every run on the network."""
    return f"{PREFIX}/{run if run == '*' else check_run(run)}/ctl/{check_run(command, 'control command')}"


@dataclass(frozen=True)
class Keys:
    """All key expressions of one run."""

    run: str

    def __post_init__(self) -> None:
        check_run(self.run)

    @property
    def root(self) -> str:
        return f"{PREFIX}/{self.run}"

    @property
    def vibit_all(self) -> str:
        return f"{self.root}/vibit/**"

    def vibit(self, cell: tuple[int, int], robot_id: int, tile: int = DEFAULT_TILE) -> str:
        """Where a robot on ``cell`` publishes."""
        return f"{self.root}/vibit/{region_of(cell, tile)}/{int(robot_id)}"

    def subscriptions(self, cell: tuple[int, int], radius: int | None, tile: int,
                      shape: tuple[int, int]) -> list[str]:
        """:func:`subscription_regions` for this run."""
        return subscription_regions(cell, radius, tile, shape, run=self.run)

    @property
    def poses(self) -> str:
        return f"{self.root}/world/poses"

    def target(self, robot_id: int) -> str:
        return self._robot(robot_id, "target")

    def status(self, robot_id: int) -> str:
        return self._robot(robot_id, "status")

    @property
    def targets_all(self) -> str:
        return self.robots_all("target")

    @property
    def status_all(self) -> str:
        return self.robots_all("status")

    @property
    def ctl(self) -> str:
        """Subscribe here for every control message."""
        return f"{self.root}/ctl/**"

    def ctl_key(self, command: str) -> str:
        return ctl_key(command, self.run)

    def ctl_reply(self, command: str) -> str:
        """The key the launcher answers a ``ctl/<command>`` query on: this run's, with the asked
        command echoed unchecked (parse_ctl_key's), so that even a bad command gets its error."""
        return f"{self.root}/ctl/{command}"

    # the swarm's control plane (payloads: transport/protocol.py)
    def arrival(self, robot_id: int) -> str:
        """World -> robot: the robot's motion for its current step ended (arrived/blocked)."""
        return self._robot(robot_id, "arrival")

    def map(self, robot_id: int) -> str:
        """Robot -> viewers/launcher: the robot's whole pheromone map (rate-limited)."""
        return self._robot(robot_id, "map")

    def agg(self, robot_id: int) -> str:
        """Robot -> viewers: the ViBIT messages it aggregated in one cycle."""
        return self._robot(robot_id, "agg")

    def robots_all(self, topic: str) -> str:
        """Every robot's ``topic`` (one of ROBOT_TOPICS)."""
        return self._robot("*", topic)

    def _robot(self, robot_id: int | str, topic: str) -> str:
        if topic not in ROBOT_TOPICS:
            raise ValueError(f"robot topic {topic!r} is not one of {', '.join(ROBOT_TOPICS)}")
        return f"{self.root}/robot/{robot_id if robot_id == '*' else int(robot_id)}/{topic}"

    @property
    def world_status(self) -> str:
        return f"{self.root}/world/status"

    @property
    def cmd_world(self) -> str:
        """Launcher -> the world server."""
        return f"{self.root}/cmd/world"

    @property
    def cmd_robots(self) -> str:
        """Launcher -> every robot."""
        return f"{self.root}/cmd/robots"

    def cmd_robot(self, robot_id: int) -> str:
        """Launcher -> robot ``robot_id`` (whichever process holds the id)."""
        return f"{self.root}/cmd/robot/{int(robot_id)}"

    # presence: a robot process's liveliness token (held while its session lives)
    def alive(self, robot_id: int, nonce: str) -> str:
        """The liveliness token of robot ``robot_id``'s process ``nonce``."""
        return f"{self.root}/alive/robot/{int(robot_id)}/{check_run(nonce, 'nonce')}"

    @property
    def alive_all(self) -> str:
        """Every robot process's token (the launcher's liveliness subscriber)."""
        return f"{self.root}/alive/robot/*/*"

    def alive_of(self, robot_id: int) -> str:
        """Every token of robot ``robot_id``'s processes (a host block's liveliness subscriber)."""
        return f"{self.root}/alive/robot/{int(robot_id)}/*"

    @property
    def config(self) -> str:
        """The launcher's queryable serving the run's configuration to children."""
        return f"{self.root}/config"
