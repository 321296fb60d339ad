"""ViBIT 'full', the paper's rule, as a robot's sender: every message is the whole window.

:class:`FullSender` is also what the other rules' senders (agent/vibit_delta.py,
agent/vibit_sync.py) extend: a sender is told each accepted message before its merge, merges it,
and builds the robot's next message; agent.robot.RobotModel holds the one its VibitRule names.
"""

from __future__ import annotations

import numpy as np

from .pheromone import merge_window
from .vibit import Message
from .vibit_rule import VibitRule


class FullSender:
    """A robot's 'full' rule: no state but the grid it sends from (``S``, ``scale``: agent.pheromone)."""

    def __init__(self, rule: VibitRule, me: int, S: np.ndarray, scale: np.ndarray) -> None:
        self.me, self.S, self.scale = me, S, scale

    def accepted(self, m: Message, now: int) -> None:
        """Message ``m`` was accepted at step ``now`` (before its merge)."""

    def merge(self, m: Message, vals: np.ndarray, y0: int, x0: int, hh: int, ww: int, psi_min: float) -> None:
        """Max-merge of m's cells (``vals``) clipped to the map's (y0, x0, hh, ww)."""
        merge_window(self.S, self.scale, vals, 1.0, y0, x0, y0 - m.y0, x0 - m.x0, hh, ww, psi_min)

    def message(self, c: int, cell: tuple[int, int], now: int, vals: np.ndarray,
                y0: int, x0: int, hh: int, ww: int, psi_min: float) -> Message:
        """My message ``c`` at step ``now`` on the window (y0, x0, hh, ww) whose values are ``vals``
        (a rule that leaves cells out overwrites them with ``psi_min``)."""
        return Message(self.me, c, cell, x0, y0, vals)
