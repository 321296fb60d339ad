"""What the launcher (deploy/swarm.py) and ``pherocom host`` (deploy/host.py) share as supervisors of
child processes: the table of every process they started (forked from the warm fork server, else
exec'd), its pids file, SIGINT/SIGTERM (a second signal hurries the stop), the main loop (a tick,
then the progress line every 5 s once the run is under way), and the stop that ends and reaps them
all, so that no child outlives its supervisor or is left a zombie."""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from pathlib import Path

from .children import Child, Forker, exec_child, pids_record, reap

PROGRESS_S = 5.0  # wall seconds between two progress lines
SIGNAL_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}  # a supervisor's exit status after the signal


class Signals:
    """SIGINT and SIGTERM while a supervisor runs (``with signals:``): the first asks for an orderly
    stop, a second one to stop without waiting for the children's goodbyes; the old handlers are
    back on leaving."""

    def __init__(self) -> None:
        self.received: int | None = None
        self.hurry = False
        self._old: dict = {}

    def __enter__(self) -> Signals:
        self._old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *_exc) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)

    def _on_signal(self, signum, _frame) -> None:
        if self.received:
            self.hurry = True
        self.received = signum


class Loop:
    """A supervisor's main loop: until a signal (or ``stopped()``), ``tick(now)`` (False: the run
    is over), then, once :meth:`start_progress` was called, ``progress(now)`` every PROGRESS_S
    seconds, then a nap of ``poll_s``. ``now`` is time.monotonic(); each supervisor writes its own
    progress line.

    >>> seen = []
    >>> loop = Loop(Signals(), 0.0, lambda now: seen.append("progress"))
    >>> loop.start_progress(-PROGRESS_S)
    >>> loop.run(lambda now: seen.append("tick") or len(seen) < 3)
    >>> seen
    ['tick', 'progress', 'tick']
    """

    def __init__(self, signals: Signals, poll_s: float, progress: Callable[[float], None]) -> None:
        self.signals = signals
        self.poll_s = poll_s
        self.progress = progress
        self.progress_at: float | None = None

    def start_progress(self, now: float) -> None:
        """The first progress line PROGRESS_S seconds after ``now``."""
        self.progress_at = now + PROGRESS_S

    def run(self, tick: Callable[[float], bool], stopped: Callable[[], bool] = lambda: False) -> None:
        while not self.signals.received and not stopped():
            now = time.monotonic()
            if not tick(now):
                return
            if self.progress_at is not None and now >= self.progress_at:
                self.progress(now)
                self.progress_at = now + PROGRESS_S
            time.sleep(self.poll_s)


class Processes:
    """Every child a supervisor started, in order (``history``); ``pids_file`` gets the pids record
    (deploy/children.pids_record) after each start, so ``pherocom ctl`` and a clean-up find them."""

    def __init__(self, pids_file: Callable[[dict], None] | None = None) -> None:
        self.history: list[Child] = []
        self.forker: Forker | None = None
        self._pids_file = pids_file

    def start_forker(self) -> None:
        """The warm fork server (it loads or compiles the kernels here first); without it children are exec'd."""
        self.forker = Forker()

    def helper_pids(self) -> list[int]:
        return self.forker.helper_pids() if self.forker is not None else []

    def spawn(self, name: str, module: str, argv: list[str], log: Path, rid: int | None = None,
              incarnation: int = 0) -> Child:
        p = self.forker.spawn(module, argv, log) if self.forker is not None else exec_child(module, argv, log)
        return self.add(Child(name, rid, p, log, incarnation))

    def add(self, c: Child) -> Child:
        self.history.append(c)
        self.write_pids()
        return c

    def write_pids(self) -> None:
        if self._pids_file is None:
            return
        try:
            self._pids_file(pids_record(self.history, self.helper_pids()))
        except OSError:
            pass

    def stop(self, hurry: bool, ask: Callable[[list[Child]], None]) -> None:
        """End every live child: resume the paused ones, ``ask`` them to stop (a command, or a
        signal), then reap them all (deploy/children.reap: SIGTERM and SIGKILL for the slow ones)
        after 8 s, or 0.5 s when hurried."""
        procs = [c for c in self.history if c.alive()]
        for c in procs:
            if c.paused:
                c.signal(signal.SIGCONT)
                c.paused = False
        if procs:
            ask(procs)
        reap(procs, self.history, 0.5 if hurry else 8.0)

    def end(self) -> None:
        """Stop the fork server (after the children)."""
        if self.forker is not None:
            self.forker.stop()


def close_session(session) -> None:
    """A supervisor's zenoh session closed at its end (None: it never opened; an error: it is closing anyway)."""
    if session is None:
        return
    try:
        session.close()
    except Exception:  # noqa: BLE001
        pass
