"""Helpers shared by the tests that start real swarms (test_swarm_run.py, test_swarm_hosts.py):
a command in its own process group with its output pumped, ctl calls, waiting for progress in
the launcher's live status, and the check that no process of a run is left.

Imported by name: pyproject puts tests/ on pytest's path (``pythonpath``); the name has no
``test_`` prefix, so pytest does not collect it.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

PHEROCOM = [sys.executable, "-m", "pherocom"]


class Proc:
    """A command in its own process group, its output pumped into lists, stderr lines waited for."""

    def __init__(self, cmd: list[str]) -> None:
        self.p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  start_new_session=True)
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self._cv = threading.Condition()
        self._threads = [threading.Thread(target=self._pump, args=(s, sink), daemon=True)
                         for s, sink in ((self.p.stdout, self.stdout), (self.p.stderr, self.stderr))]
        for t in self._threads:
            t.start()

    def _pump(self, stream, sink: list[str]) -> None:
        for line in stream:
            with self._cv:
                sink.append(line)
                self._cv.notify_all()

    def wait_line(self, pattern: re.Pattern, timeout: float = 90.0) -> re.Match:
        deadline = time.monotonic() + timeout
        with self._cv:
            while True:
                for line in self.stderr:
                    m = pattern.search(line)
                    if m:
                        return m
                left = deadline - time.monotonic()
                if left <= 0 or self.p.poll() is not None:
                    self.kill()
                    pytest.fail(f"no line matching {pattern.pattern!r}; stderr: {''.join(self.stderr)[-2000:]}")
                self._cv.wait(min(left, 0.5))

    def finish(self, timeout: float = 60.0) -> int:
        try:
            rc = self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            pytest.fail(f"{self.p.args[:4]} did not end within {timeout} s; stderr: {''.join(self.stderr)[-2000:]}")
        for t in self._threads:
            t.join(5)
        return rc

    def kill(self) -> None:
        try:
            os.killpg(self.p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def ctl(out: Path, *args: str, timeout: float = 30.0, prefix: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    """``pherocom ctl --out OUT ARGS`` (``prefix``: e.g. ``ip netns exec NS``)."""
    return subprocess.run([*prefix, *PHEROCOM, "ctl", "--out", str(out), *args], capture_output=True, text=True,
                          timeout=timeout)


def status(out: Path, prefix: tuple[str, ...] = ()) -> dict:
    """The launcher's live status (``ctl --json status``)."""
    r = ctl(out, "--json", "status", timeout=60, prefix=prefix)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def wait_for(out: Path, cond, what: str, timeout: float = 120.0, prefix: tuple[str, ...] = ()) -> dict:
    """Poll the live status until ``cond(status)``; the status then. Progress, not wall time, is what
    a test waits for: a loaded machine only takes longer."""
    deadline = time.monotonic() + timeout
    while not cond(st := status(out, prefix)):
        assert time.monotonic() < deadline, f"not {what} within {timeout} s: {st}"
        time.sleep(0.3)
    return st


def run_pids(out: Path) -> list[int]:
    """The launcher, its local children and its fork-server helpers (from the run's pids.json)."""
    d = json.loads((out / "pids.json").read_text())
    return [d["launcher"]] + [c["pid"] for c in d["children"]] + list(d.get("helpers", []))


def assert_no_process_left(pids: list[int], timeout: float = 10.0) -> None:
    """Every process of the run is gone (children are reaped by the launcher, so none is a zombie)."""
    deadline = time.monotonic() + timeout
    alive = list(pids)
    while alive and time.monotonic() < deadline:
        still = []
        for pid in alive:
            try:
                os.kill(pid, 0)
                still.append(pid)
            except ProcessLookupError:
                pass
        alive = still
        if alive:
            time.sleep(0.1)
    assert not alive, f"processes of the run still alive: {alive}"


def tear_down(*held) -> None:
    """A test's teardown, whatever happened: each Proc given (or in a list given) killed with its
    process group, each zenoh session closed; None (not started yet) skipped."""
    for h in held:
        if isinstance(h, list | tuple):
            tear_down(*h)
        elif isinstance(h, Proc):
            h.kill()
        elif h is not None:
            h.close()


def summary_of(sw: Proc, rc: int) -> tuple[dict, dict[int, dict]]:
    """The launcher exited 0 (else the tail of its stderr): its ``--json`` summary, and its
    ``per_robot`` by robot id."""
    assert rc == 0, "".join(sw.stderr)[-2000:]
    s = json.loads("".join(sw.stdout))
    return s, {p["id"]: p for p in s["per_robot"]}
