"""A robot process's options, typed, and the one place that spells them as a command line.

The launcher (deploy/swarm.py) and ``pherocom host`` (deploy/host.py) fork robots with
:meth:`RobotOptions.argv`; ``pherocom robot`` (deploy/swarm_cmd.py) builds one from its own
flags and runs the robot in its process (deploy/robot.run), without an argv in between.

>>> o = RobotOptions(id=3, run="r", connect=("tcp/h:7447",), give_up=0.0)
>>> o.argv()
['--id', '3', '--run', 'r', '--connect', 'tcp/h:7447', '--give-up', '0']
>>> RobotOptions.parse(o.argv()) == o
True
>>> id_taken({"taken": {"2": {"pid": 7, "host": "h"}}}, "r", (1, 2))
'robot id 2 of run r is taken by pid 7 on h'
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields

from pherocom.transport.node import GIVE_UP_S, child_parser


@dataclass(frozen=True)
class RobotOptions:
    """What ``pherocom _robot`` takes: with ``config`` the launcher's own child, else one started by
    hand (``run`` and the endpoints), which fetches the run's configuration from the launcher."""

    id: int
    run: str | None = None
    config: str | None = None  # the launcher's RUN_DIR/config.json
    parent_pid: int | None = None  # end when this process is gone
    incarnation: int = 0
    mode: str | None = None  # zenoh mode (default: the run's child mode)
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    cfg: str | None = None  # zenoh JSON5 config file
    auth: str | None = None  # this robot's zenoh credential file
    key: str | None = None  # this robot's ViBIT key file (default: the run directory's)
    out: str | None = None  # with run: robot_<id>.json and heatmap_<id>.npy go here at the end
    give_up: float = GIVE_UP_S  # with run: wall seconds without the world before ending (0 = never)

    def argv(self) -> list[str]:
        """The command line that :meth:`parse` reads back into these options (defaults left out)."""
        out = ["--id", str(self.id)]
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "id" or v == f.default:
                continue
            flag = "--" + f.name.replace("_", "-")
            if isinstance(v, tuple):
                for x in v:
                    out += [flag, x]
            else:
                out += [flag, f"{v:g}" if isinstance(v, float) else str(v)]
        return out

    @staticmethod
    def parser() -> argparse.ArgumentParser:
        p = child_parser("pherocom _robot", "one robot of the swarm (started by pherocom swarm)")
        p.add_argument("--id", type=int, required=True)
        p.add_argument("--incarnation", type=int, default=0)
        p.add_argument("--key", default=None, help="this robot's ViBIT key file (default: the run directory's)")
        p.add_argument("--out", default=None, help="with --run: write robot_<id>.json and heatmap_<id>.npy here at the end")
        p.add_argument("--give-up", type=float, default=GIVE_UP_S,
                       help="with --run: wall seconds without the world before ending (0 = never)")
        return p

    @classmethod
    def parse(cls, argv: Sequence[str] | None = None) -> RobotOptions:
        a = vars(cls.parser().parse_args(argv))
        return cls(**{**a, "connect": tuple(a["connect"]), "listen": tuple(a["listen"])})


def id_taken(cfg: dict, run: str, ids: Iterable[int]) -> str | None:
    """Why a remote robot of ``ids`` cannot join: the launcher's config reply names a live process
    that took its id already (the smallest such id); None when all are free."""
    want = set(ids)
    taken = {int(r): t for r, t in (cfg.get("taken") or {}).items() if int(r) in want}
    if not taken:
        return None
    rid, t = min(taken.items())
    return f"robot id {rid} of run {run} is taken by pid {t.get('pid')} on {t.get('host') or '?'}"
