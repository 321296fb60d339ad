"""The launcher's handles on the processes of a run: a local child (forked from the warm fork
server, or a fresh interpreter), and a robot on another host known only by its status messages."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path


class Ending(StrEnum):
    """How a child's run ended, when it did not simply run to the end (``Child.ending``)."""

    KILL = "kill"  # ctl kill / a scheduled kill
    RESTART = "restart"  # ended to be started again (ctl restart)
    LOST = "lost"  # a remote robot whose token was gone for --remote-timeout (it may come back)
    ENDED = "ended"  # a remote robot that ended on its own
    EXITED = "exited"  # a local process that exited by itself mid-run
    NEVER_JOINED = "never joined"  # a remote id nobody started


def exit_text(code: int | None) -> str:
    """A process's exit status as a person reads it (negative: the signal that ended it).

    >>> exit_text(0), exit_text(-9), exit_text(2), exit_text(-99)
    ('ok', 'killed by SIGKILL', 'exit 2', 'killed by signal 99')
    """
    if code == 0:
        return "ok"
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit {code}"


@dataclass
class Child:
    """One process of the run (the world, or one incarnation of a robot)."""

    name: str
    rid: int | None
    proc: subprocess.Popen
    log: Path
    incarnation: int = 0
    paused: bool = False
    cpu_ready: float | None = None
    ending: Ending | None = None  # why it ended before the run did, if it did
    nonce: str | None = None  # a local process's own random id, from its statuses (a remote one's: proc.nonce)

    @property
    def ended_by(self) -> str | None:
        """The summary's ``ended_by``: the ending, with an exit's status (``exited (1)``)."""
        if self.ending is Ending.EXITED:
            return f"exited ({self.proc.returncode})"
        return None if self.ending is None else str(self.ending)

    @property
    def pid(self) -> int | None:
        return self.proc.pid

    @property
    def remote(self) -> bool:
        return isinstance(self.proc, RemoteProc)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def signal(self, sig: int) -> None:
        if self.remote:  # never os.kill() a PID of another host
            self.proc.signal(sig)
            return
        if self.proc.poll() is None:
            try:
                os.kill(self.proc.pid, sig)
            except ProcessLookupError:
                pass


def log_tail(path: Path, n: int = 6) -> str:
    """The last ``n`` lines of a child's log on one line ("" when it cannot be read)."""
    try:
        lines = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return " | ".join(lines[-n:])


class _Forked:
    """A forked child (multiprocessing.Process) with the bits of Popen the launcher uses."""

    def __init__(self, p) -> None:
        self.p = p
        self.pid = p.pid

    def poll(self) -> int | None:
        return self.p.exitcode

    @property
    def returncode(self) -> int | None:
        return self.p.exitcode

    def wait(self, timeout: float | None = None) -> int:
        self.p.join(timeout)
        if self.p.exitcode is None:
            raise subprocess.TimeoutExpired("child", timeout)
        return self.p.exitcode


class RemoteProc:
    """A robot started by hand on another host (``pherocom robot``), known by its status messages
    and its liveliness token (deploy/presence.py): it joins with its first status (its pid and
    nonce), ends with its ``final`` one, and is *lost* (exit code -1) once its token has been gone
    for ``lost_after`` wall seconds. A lost process whose token comes back (its host was cut off,
    or it stalled, for longer than zenoh's lease, and it reconnected) rejoins. Signals become the
    stop command.

    >>> from types import SimpleNamespace as NS  # a transport.protocol.RobotStatus's fields
    >>> a, b = NS(pid=7, nonce="a", host="h", final=False), NS(pid=8, nonce="b", host="h", final=False)
    >>> p = RemoteProc(2, send_stop=lambda: None, lost_after=0.0)
    >>> p.tokens(frozenset({"a"})); p.seen(a), p.poll()
    (True, None)
    >>> p.tokens(frozenset()); p.poll(), p.lost
    (-1, True)
    >>> p.seen(b), p.seen(a)
    (False, False)
    >>> p.tokens(frozenset({"a"})); p.returncode, p.rejoins, p.seen(a)
    (None, 1, True)
    """

    def __init__(self, rid: int, send_stop: Callable[[], None], lost_after: float = 5.0,
                 tokens: frozenset[str] = frozenset()) -> None:
        self.rid = rid
        self.pid: int | None = None
        self.host: str | None = None
        self.nonce: str | None = None  # the process's own random id: pids of two hosts may be equal
        self.returncode: int | None = None
        self.lost_after = float(lost_after)
        self._send_stop = send_stop
        self._tokens = tokens  # the nonces of the processes holding a token for this id now
        self._gone_since: float | None = None  # since when the joined process's token is gone
        self.lost = False  # its token gone for lost_after seconds; undone when the token is back
        self.rejoins = 0
        self.silent_s = 0.0  # wall seconds without its token over the gaps it was lost in (timeout included)
        self._lock = threading.Lock()  # seen() and tokens() run on zenoh's threads, poll() on the launcher's

    def seen(self, status) -> bool:
        """Take a status message; False if it is from another process than the one that joined
        (or from any process once this one ended or was lost)."""
        with self._lock:
            if self.returncode is not None:
                return False
            if self.pid is None:
                self.pid, self.host, self.nonce = status.pid, status.host, status.nonce
                self._presence(time.monotonic())
            elif (status.pid, status.nonce) != (self.pid, self.nonce):
                return False
            if status.final:
                self.returncode = 0
            return True

    def tokens(self, nonces: frozenset[str]) -> None:
        """The liveliness tokens held for this robot id now (deploy/presence.py)."""
        with self._lock:
            self._tokens = nonces
            self._presence(time.monotonic())

    def _presence(self, now: float) -> None:
        """The joined process's token came (back: it rejoins if it was lost) or went (lock held)."""
        if self.pid is None or (self.returncode is not None and not self.lost):  # not joined, or ended
            return
        if self.nonce in self._tokens:
            if self.lost:
                self.silent_s += now - self._gone_since
                self.lost, self.returncode = False, None
                self.rejoins += 1
            self._gone_since = None
        elif self._gone_since is None:
            self._gone_since = now

    @property
    def joined(self) -> bool:
        return self.pid is not None

    def never_joined(self) -> None:
        """At the end of a run: a robot that never came is not waited for."""
        with self._lock:
            if self.pid is None and self.returncode is None:
                self.returncode = -1

    def poll(self) -> int | None:
        with self._lock:
            gone = self._gone_since
            if self.returncode is None and gone is not None and time.monotonic() - gone >= self.lost_after:
                self.returncode, self.lost = -1, True
            return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(f"remote robot {self.rid}", timeout)
            time.sleep(0.05)
        return self.returncode

    def signal(self, sig: int) -> None:
        if sig in (signal.SIGTERM, signal.SIGINT, signal.SIGKILL) and self.returncode is None:
            try:
                self._send_stop()
            except Exception:  # noqa: BLE001 - the session may be closing
                pass
            if sig == signal.SIGKILL:  # we give up on it: it has had its stop command
                with self._lock:
                    self.returncode, self.lost = -signal.SIGKILL, False


def exec_child(module: str, argv: list[str], log: Path) -> subprocess.Popen:
    """A child as a fresh interpreter (``--spawn exec``), in its own session, output to ``log``."""
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    with open(log, "ab") as f:
        return subprocess.Popen([sys.executable, "-m", module] + argv, stdin=subprocess.DEVNULL, stdout=f,
                                stderr=subprocess.STDOUT, start_new_session=True, env=env, close_fds=True)


def pids_record(history: list[Child], helpers: list[int]) -> dict:
    """pids.json: this launcher, every local child ever started, the remote robots, the fork helpers."""
    return {"launcher": os.getpid(), "children": [{"name": c.name, "pid": c.pid} for c in history if not c.remote],
            "remote": [{"name": c.name, "pid": c.pid, "host": c.proc.host} for c in history if c.remote],
            "helpers": helpers}


def reap(procs: list[Child], history: list[Child], grace: float) -> None:
    """Wait ``grace`` seconds for ``procs`` (told to stop) to end, SIGTERM the rest, SIGKILL after
    2 s more; then wait for every process ever started, so none is left a zombie."""
    deadline = time.monotonic() + grace
    for c in procs:
        try:
            c.proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    left = [c for c in procs if c.alive()]
    for c in left:
        c.signal(signal.SIGTERM)
    deadline = time.monotonic() + 2.0
    for c in left:
        try:
            c.proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.signal(signal.SIGKILL)
    for c in history:
        try:
            c.proc.wait(5.0)
        except subprocess.TimeoutExpired:
            c.signal(signal.SIGKILL)
            c.proc.wait()


class Forker:
    """Children forked from a warm fork server (deploy/zygote.py): real, separate OS processes."""

    def __init__(self) -> None:
        import multiprocessing as mp

        from . import zygote  # noqa: F401 - compiles/loads the kernels here first: the disk cache is warm

        self.ctx = mp.get_context("forkserver")
        self.ctx.set_forkserver_preload(["pherocom.deploy.zygote"])

    def spawn(self, module: str, argv: list[str], log: Path) -> _Forked:
        from .zygote import child_entry

        p = self.ctx.Process(target=child_entry, args=(module, argv, str(log)), name=module, daemon=False)
        p.start()
        return _Forked(p)

    @staticmethod
    def helper_pids() -> list[int]:
        """The fork server and multiprocessing's resource tracker (they end with the launcher)."""
        out = []
        try:
            from multiprocessing import forkserver, resource_tracker

            for pid in (forkserver._forkserver._forkserver_pid, resource_tracker._resource_tracker._pid):
                if pid:
                    out.append(int(pid))
        except (ImportError, AttributeError):
            pass
        return out

    @staticmethod
    def stop() -> None:
        try:
            from multiprocessing import forkserver

            forkserver._forkserver._stop()
        except (ImportError, AttributeError, OSError, ChildProcessError):
            pass
