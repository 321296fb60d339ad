"""A robot process's side of the world server (deploy/robot.py's collaborator): what it hears
from the world (every robot's true cell, the world's heartbeat and process id) and the
conversation of one step.

One step: the target is sent; the robot waits for the world's word that the motion ended
(arrived, blocked or invalid). If the world goes silent the robot waits (re-sending its target
every second) and resumes when the world is back; it never busy-loops. A world that came back as a
new process (its status names another pid: the launcher restarted it from its checkpoint) is sent
the target again at once, even if the robot did not yet count it as silent. After the step
time-out of robot time, with the world alive but no word on the step (and a few wall seconds, since
at high speed-ups the former is short), the robot decides again from its last true cell. A robot
started by hand gives up after ``give_up_s`` wall seconds without the world (0: never).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from pherocom.transport.protocol import BLOCKED, INVALID, Arrival, Poses, WorldStatus, decode_or_none

from .robot_world import WorldView

WORLD_TIMEOUT_S = 2.0  # wall seconds without a word from the world before a robot waits for it


class WorldLink:
    def __init__(self, rid: int, clock, log, stop: threading.Event, step_timeout_s: float,
                 give_up_s: float = 0.0) -> None:
        self.id = rid
        self.clock = clock
        self.log = log
        self.stop = stop
        self.step_timeout_s = step_timeout_s
        self.world_timeout = WORLD_TIMEOUT_S
        self.give_up_s = float(give_up_s)
        self.view = WorldView()  # every robot's true cell and target, as the world last said
        self.running = False  # the world's poses say the run started
        self.seen = time.monotonic()  # of the last message from the world (or of our start)
        self.pid: int | None = None  # the world's process
        self.restarted = threading.Event()  # a new world process: re-send the current target
        self.restarts_seen = 0
        self.pending_step = -1
        self.world_step = 0  # the world's last answered step number: the next is +1 (world/targets.py)
        self.arrival: Arrival | None = None
        self.arrived = threading.Event()
        self.pose_event = threading.Event()
        # how steps ended (the robot's status reports them)
        self.blocked = self.invalid = self.step_timeouts = self.world_waits = 0

    # -- zenoh callbacks ---------------------------------------------------------------
    def _take(self, w: Arrival | Poses) -> None:
        self.view.take(w)
        self.seen = time.monotonic()

    def on_poses(self, sample) -> None:
        p = decode_or_none(Poses, sample)
        if p is None:
            return
        self._take(p)
        self.running = p.running
        self.pose_event.set()

    def on_world_status(self, sample) -> None:
        """The world's 2 Hz heartbeat: enough to know it is alive once we no longer take poses."""
        self.seen = time.monotonic()
        ws = decode_or_none(WorldStatus, sample)
        pid = ws.pid if ws is not None else None
        if pid is not None and pid != self.pid:
            if self.pid is not None:
                self.restarts_seen += 1
                self.restarted.set()
            self.pid = pid
        self.pose_event.set()

    def on_arrival(self, sample) -> None:
        a = decode_or_none(Arrival, sample)
        if a is None:
            return
        self._take(a)
        if a.step == self.pending_step:
            self.arrival = a
            self.arrived.set()

    def wake(self) -> None:
        """Whoever waits on the world: stop waiting (the robot is stopping)."""
        self.arrived.set()
        self.pose_event.set()

    def gone(self) -> bool:
        """A hand-started robot's end: no word from the world for ``give_up_s`` wall seconds (it stops)."""
        if self.give_up_s and time.monotonic() - self.seen > self.give_up_s:
            self.log(f"robot {self.id}: no word from the world for {self.give_up_s:g} s; giving up")
            self.stop.set()
            self.wake()
            return True
        return False

    # -- one step -----------------------------------------------------------------------
    def step(self, order: Callable[[int], bytes], put: Callable[[bytes], None],
             wait: Callable[[threading.Event, float], bool], set_state: Callable[[str], None],
             steps: int, here: tuple[int, int]) -> tuple[int, int] | None:
        """Send the target (``order(step number)``) with ``put`` and wait (``wait``: while
        reporting) until the step ended; the robot's true cell then (``here``, its cell before the
        step, if the world never said), or None if it stopped. ``steps``: its step count (the log)."""
        self.pending_step = self.world_step + 1  # after a step time-out: the same number again
        self.arrival = None
        self.arrived.clear()
        buf = order(self.pending_step)
        self.restarted.clear()
        put(buf)
        sent_at, sent_wall = self.clock.now(), time.monotonic()
        waiting_world = False
        while not self.stop.is_set():
            if wait(self.arrived, 1.0):
                if waiting_world:
                    self.log(f"robot {self.id}: world is back")
                break
            if self.stop.is_set():
                return None
            if self.restarted.is_set():  # a restarted world may not have had this order
                self.restarted.clear()
                self.log(f"robot {self.id}: the world restarted (pid {self.pid}); step {steps} sent again")
                put(buf)
                sent_at, sent_wall = self.clock.now(), time.monotonic()
                continue
            silent = time.monotonic() - self.seen > self.world_timeout
            if silent and self.gone():
                return None
            if silent:
                if not waiting_world:
                    waiting_world = True
                    self.world_waits += 1
                    set_state("waiting-world")
                    self.log(f"robot {self.id}: lost the world; waiting")
                put(buf)  # the world may have restarted
                continue
            if waiting_world:
                waiting_world = False
                set_state("running")
                self.log(f"robot {self.id}: world is back")
                put(buf)
                sent_at, sent_wall = self.clock.now(), time.monotonic()
                continue
            if self.clock.now() - sent_at > self.step_timeout_s and time.monotonic() - sent_wall > 3 * self.world_timeout:
                self.step_timeouts += 1
                break
        return None if self.stop.is_set() else self._ended(here)

    def _ended(self, here: tuple[int, int]) -> tuple[int, int]:
        """The step's end: the arrival's cell (counting a blocked or invalid one), else the world's
        last word on our cell, else ``here``."""
        a = self.arrival
        if a is None:
            return self.view.cell(self.id) or here
        self.world_step = a.step
        if a.status == BLOCKED:
            self.blocked += 1
        elif a.status == INVALID:
            self.invalid += 1
        return a.cell
