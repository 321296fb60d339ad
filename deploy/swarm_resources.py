"""Resource measurement of a run: CPU seconds, RSS and USS of every process, marked when the run
starts (``mark``) and read when it ends (``measure``), so ``cpu_run_s`` is the CPU a process spent
while the swarm ran, not while it loaded. Local processes are read from /proc (transport/node.py),
a robot of another host from its own status messages. The readings come through a ``Probe`` so
the aggregation can be checked on given numbers:

>>> from types import SimpleNamespace as NS
>>> probe = Probe(cpu=lambda pid=None: {None: 3.0, 7: 2.5}[pid], rss=lambda pid=None: 1 << 20,
...               uss=lambda pid=None: None)
>>> m = ResourceMeter(probe)
>>> m.mark([], launcher_cpu=1.0)
>>> m.measure({}, None, status={})["launcher"]
{'rss': 1048576, 'uss': None, 'cpu_s': 3.0, 'cpu_run_s': 2.0}
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from pherocom.transport import node
from pherocom.transport.protocol import RobotStatus

from .children import Child


@dataclass(frozen=True)
class Probe:
    """How to read a process (``pid`` None: this one): /proc by default."""

    cpu: Callable[..., float | None] = node.cpu_seconds
    rss: Callable[..., int | None] = node.rss_bytes
    uss: Callable[..., int | None] = node.uss_bytes


def usage(cpu: float | None, rss: int | None, uss: int | None, ready: float | None) -> dict:
    """One process's entry in the resources: ``cpu_run_s`` counts from the ``ready`` mark."""
    return {"rss": rss, "uss": uss, "cpu_s": cpu,
            "cpu_run_s": (cpu - ready) if cpu is not None and ready is not None else None}


class ResourceMeter:
    def __init__(self, probe: Probe | None = None) -> None:
        self.probe = probe or Probe()
        self.launcher_ready: float | None = None  # the launcher's CPU seconds at the start mark

    def read(self, c: Child, status: dict[int, RobotStatus]) -> tuple[float | None, int | None, int | None]:
        """CPU seconds, RSS and USS of a process: from /proc here, from its status when remote."""
        if c.remote:
            st = status.get(c.rid) if c.alive() else None
            return (st.cpu_s, st.rss, None) if st is not None else (None, None, None)
        p = self.probe
        return p.cpu(c.pid), p.rss(c.pid), p.uss(c.pid)

    def mark(self, processes: Iterable[Child], status: dict[int, RobotStatus] | None = None,
             launcher_cpu: float | None = None) -> None:
        """At the start command: every process's CPU seconds so far (``Child.cpu_ready``)."""
        for c in processes:
            c.cpu_ready = self.read(c, status or {})[0]
        self.launcher_ready = self.probe.cpu() if launcher_cpu is None else launcher_cpu

    def measure(self, robots: dict[int, Child], world: Child | None, status: dict[int, RobotStatus]) -> dict:
        """At the end, before any process is stopped: ``{'robots': {id: usage}, 'world': usage or
        None, 'launcher': usage}``, the alive processes only."""
        res = {"robots": {rid: usage(*self.read(c, status), c.cpu_ready) for rid, c in robots.items() if c.alive()},
               "world": None}
        if world and world.alive():
            res["world"] = usage(*self.read(world, status), world.cpu_ready)
        p = self.probe
        res["launcher"] = usage(p.cpu(), p.rss(), p.uss(), self.launcher_ready)
        return res
