"""What the world server makes of a robot's Target: the rule that decides whether it becomes a
motion (and later a counted step end), and the desk that keeps only the newest target per robot.

The ground truth counts only what happened: a target is a *step* only when it is the robot's
next one and asks for a move the world allows. Everything else is refused by cause and counted
(``WorldStatus.refused``, ``world_truth.json``'s ``refused_targets``), and never becomes a
robot-step, a journal record or a point on a step axis.

Step numbers are per robot process (``Target.inc``, its incarnation): a process numbers its
steps 1, 2, 3, ...; a newer incarnation (the launcher restarted the robot) starts at 1 again; an
older one is refused.

>>> import numpy as np
>>> free = np.ones((3, 4), bool); free[1, 2] = False
>>> cur = RobotSteps(step=4, inc=0, ended=True, active=False)
>>> [judge(free, (1, 1), cur, Target(k, x, y, inc)) for k, x, y, inc in
...  [(5, 2, 2, 0), (4, 2, 2, 0), (9, 2, 2, 0), (5, 2, 1, 0), (5, 3, 1, 0), (5, 9, 0, 0), (1, 0, 0, 1), (1, 0, 0, 0)]]
['move', 'repeat', 'step', 'wall', 'not_adjacent', 'off_map', 'move', 'step']

Only the cell's causes still take the step's number (the robot is told INVALID and decides
again); a target with a wrong number is not answered at all:

>>> [consumes(v) for v in ("move", "wall", "off_map", "step", "repeat")]
[True, True, True, False, False]
"""

from __future__ import annotations

import threading
from collections import Counter
from dataclasses import dataclass

import numpy as np

from pherocom.transport.protocol import Target

# why a target is refused; "flood": replaced by a newer one of the same robot before the world
# read it (at most one target per robot is handled per turn of the world's loop)
REFUSALS = ("unknown_robot", "off_map", "wall", "not_adjacent", "step", "flood", "malformed")
CELL_REFUSALS = ("off_map", "wall", "not_adjacent")


@dataclass(frozen=True, slots=True)
class RobotSteps:
    """Where a robot's step numbering stands at the world: the last step number it took, of which
    incarnation, and whether that step's motion ended or is still under way."""

    step: int
    inc: int
    ended: bool
    active: bool


def judge(free: np.ndarray, here: tuple[int, int], cur: RobotSteps, t: Target) -> str:
    """``move`` (start the motion), ``repeat`` (a copy of the step that ended: answer again),
    ``ignore`` (a copy of the step under way), or a refusal cause (REFUSALS)."""
    if t.inc > cur.inc:
        if t.step != 1:
            return "step"
    elif t.inc < cur.inc:
        return "step"
    elif t.step == cur.step:
        if cur.active:
            return "ignore"
        return "repeat" if cur.ended else "step"
    elif t.step != cur.step + 1:
        return "step"
    h, w = free.shape
    if not (0 <= t.x < w and 0 <= t.y < h):
        return "off_map"
    if not free[t.y, t.x]:
        return "wall"
    if max(abs(t.x - here[0]), abs(t.y - here[1])) > 1:
        return "not_adjacent"
    return "move"


def consumes(verdict: str) -> bool:
    """Whether the verdict takes the target's step number (its robot hears an answer for it)."""
    return verdict == "move" or verdict in CELL_REFUSALS


class TargetDesk:
    """The newest target of each robot, filled on zenoh's threads and emptied by the world's loop;
    a target replaced before it was read is counted as ``flood``, so a robot that sends thousands
    costs the world one target per turn and the other robots nothing.

    >>> d = TargetDesk()
    >>> for k in range(1, 6): d.put(3, Target(k, 0, 0))
    >>> d.put(1, Target(1, 0, 0)); d.take(), d.refused["flood"]
    ([(1, Target(step=1, x=0, y=0, inc=0)), (3, Target(step=5, x=0, y=0, inc=0))], 4)
    >>> d.take()
    []
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._newest: dict[int, Target] = {}
        self.refused: Counter = Counter()

    def put(self, rid: int, t: Target) -> None:
        with self._lock:
            if rid in self._newest:
                self.refused["flood"] += 1
            self._newest[rid] = t

    def take(self) -> list[tuple[int, Target]]:
        """Every robot's newest target since the last take, by robot id."""
        with self._lock:
            got, self._newest = self._newest, {}
        return sorted(got.items())

    def __bool__(self) -> bool:
        return bool(self._newest)
