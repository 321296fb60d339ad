"""A real Dask scheduler and two workers on loopback, for the tests of ``--scheduler`` (sweep, tune).

``Cluster`` starts ``dask scheduler`` and two ``dask worker --nworkers 1 --nthreads 1`` processes,
each in its own process group, on 127.0.0.1 with explicit ports, and stops them at the end: SIGINT
to every group at once, then after 2 s SIGKILL of what is left (a worker takes 10 s to close after
SIGINT, and one group at a time the teardown took 16 s). The
session-scoped ``dask_cluster`` fixture (conftest.py) is one such cluster for the whole run.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

DASK = Path(sys.executable).with_name("dask")


def free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def _group_alive(p: subprocess.Popen) -> bool:
    try:  # the group's other members too (the worker under its nanny)
        os.killpg(p.pid, 0)
    except ProcessLookupError:
        return p.poll() is None
    return True


def stop_groups(procs: list[subprocess.Popen], grace: float = 2.0) -> None:
    """SIGINT to every process group at once, up to ``grace`` seconds for all, then SIGKILL."""
    for sig in (signal.SIGINT, signal.SIGKILL):
        for p in procs:
            try:
                os.killpg(p.pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + (grace if sig == signal.SIGINT else 5.0)
        while any(_group_alive(p) for p in procs) and time.monotonic() < deadline:
            for p in procs:
                p.poll()  # reap the leader
            time.sleep(0.05)
        if not any(_group_alive(p) for p in procs):
            return


class Cluster:
    def __init__(self, tmp: Path) -> None:
        pytest.importorskip("distributed")
        sport, *wports = free_ports(5)
        self.address = f"tcp://127.0.0.1:{sport}"
        self.procs: list[subprocess.Popen] = []
        self.workers: dict[str, subprocess.Popen] = {}  # worker address -> its process group leader
        self.logs: list[Path] = []
        log = tmp / "scheduler.log"
        self._spawn([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(sport), "--no-dashboard"], log)
        self._wait_line(log, "Scheduler at:", 60)
        for i in range(2):
            wport, nport = wports[2 * i], wports[2 * i + 1]
            p = self._spawn([str(DASK), "worker", self.address, "--nworkers", "1", "--nthreads", "1",
                             "--host", "127.0.0.1", "--worker-port", str(wport), "--nanny-port", str(nport),
                             "--no-dashboard", "--death-timeout", "60", "--name", f"w{i}"], tmp / f"worker{i}.log")
            self.workers[f"tcp://127.0.0.1:{wport}"] = p
        from distributed import Client

        self.client = Client(self.address, timeout=30, set_as_default=False)
        self.client.wait_for_workers(2, timeout=90)

    def _spawn(self, cmd: list[str], log: Path) -> subprocess.Popen:
        self.logs.append(log)
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log.open("w"), start_new_session=True)
        self.procs.append(p)
        return p

    def _wait_line(self, log: Path, text: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while text not in log.read_text():
            if time.monotonic() > deadline or self.procs[-1].poll() is not None:
                pytest.fail(f"no {text!r} in {log}: {log.read_text()[-2000:]}")
            time.sleep(0.05)

    def kill_busy_worker(self) -> list[str]:
        """SIGKILL the process group of a worker that is running a task; the task keys it had."""
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            for addr, keys in self.client.processing().items():
                if keys and addr in self.workers:
                    os.killpg(self.workers[addr].pid, signal.SIGKILL)
                    return list(keys)
            time.sleep(0.02)
        pytest.fail("no worker was running a task")

    def close(self) -> None:
        try:
            self.client.close(timeout=5)
        finally:
            stop_groups(self.procs)
