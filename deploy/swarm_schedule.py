"""The launcher's event schedule: commands due at wall seconds after the start of a run (the
``--kill 1@10 ...`` faults, a timed pause's resume, a scheduled partition's heal), fired in time
order and, at equal times, in the order they were scheduled.

>>> from pherocom.transport.control import Command
>>> s = EventSchedule()
>>> s.add(5.0, Command("stop")); s.add(2.0, Command("kill", robot=1)); s.add(2.0, Command("kill", robot=0))
>>> [r["arg"] for r in s.fire_due(3.0, lambda c: "done")], len(s)
([1, 0], 1)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from pherocom.agent.errors import UsageError
from pherocom.transport.control import Command


@dataclass(order=True)
class Event:
    t: float
    seq: int  # equal times: in the order scheduled
    command: Command = field(compare=False)


class EventSchedule:
    """Commands waiting for their time; ``fire_due`` carries out those due with the launcher's
    ``act`` and returns the records the run's summary lists under ``events``."""

    def __init__(self) -> None:
        self.events: list[Event] = []
        self._seq = 0

    def add(self, t: float, command: Command) -> None:
        self._seq += 1
        self.events.append(Event(t, self._seq, command))
        self.events.sort()

    def __len__(self) -> int:
        return len(self.events)

    def fire_due(self, now: float, act: Callable[[Command], str]) -> list[dict]:
        """Carry out every command due at ``now`` (one that ``act`` refuses is skipped, with its
        reason); an act may schedule more (a pause's resume), fired here too if already due."""
        done = []
        while self.events and self.events[0].t <= now:
            c = self.events.pop(0).command
            try:
                msg = act(c)
            except UsageError as err:
                msg = f"skipped: {err}"
            done.append({"t": round(now, 3), "op": c.op, "arg": c.arg, "via": "cli", "result": msg})
        return done
