"""One robot's model state and FSM cycle, for a robot that lives on its own.

The distributed robot process drives this class; the lockstep engine runs the
same kernels (decide, deposit, evaporate, merge_window, window) in its loop.

>>> from pherocom.world.maps import load_env
>>> from pherocom.agent.params import ModelParams, Strategy
>>> m = load_env("E1")
>>> a = RobotModel(0, m.free, m.rooms, ModelParams(), Strategy.DETERMINISTIC, radius=6, cell=(2, 2), seed=1)
>>> b = RobotModel(1, m.free, m.rooms, ModelParams(), Strategy.INERTIAL, radius=6, cell=(5, 2), seed=1)
>>> target, msg = a.cycle([])
>>> b.aggregate([msg])
{'accept': 1, 'range': 0, 'stale': 0}
>>> [(m.sender, v) for m, v in b.verdicts]  # what a robot process counts (transport.link.Receiver.account)
[(0, 'accept')]
>>> bool(b.psi()[2, 2] > 0.4)   # a's deposit reached b
True
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from .cell import Cell
from .decision import decide
from .params import ModelParams, Strategy
from .pheromone import concentrations, deposit, evaporate, new_grid, snapshot, window
from .rng import make_state
from .vibit import AggregationFilter, Message, effective_radius
from .vibit_delta import DeltaSender
from .vibit_full import FullSender
from .vibit_rule import VibitRule
from .vibit_sync import SyncSender

SENDERS = {"full": FullSender, "delta": DeltaSender, "sync": SyncSender}  # VibitRule.variant -> its sender


class RobotModel:
    """State of one robot: its pheromone grid, heading, cell, counters."""

    def __init__(self, robot_id: int, free: np.ndarray, rooms: np.ndarray, params: ModelParams,
                 strategy: Strategy, radius: int | None, cell: Sequence[int], seed: int,
                 vibit: VibitRule = VibitRule()) -> None:
        """``vibit``: the rule it sends by (agent/vibit_rule.py): 'full' (the paper's), 'delta'
        (agent/vibit_delta.py; catch_up, enter or quiet False are ablations) or 'sync'
        (agent/vibit_sync.py's acknowledged delta; delta's parameters do not apply); its sender
        (:attr:`sender`) keeps the rule's state."""
        self.id = int(robot_id)
        self.free = np.ascontiguousarray(free, dtype=np.bool_)
        self.rooms = np.ascontiguousarray(rooms, dtype=np.int32)
        self.params = params
        self.strategy = Strategy(strategy)
        self.radius = effective_radius(radius, self.free.shape)
        self.S, self.scale = new_grid(*self.free.shape, params.psi_min)
        self.gains = params.gains()
        self.cell = Cell.of(cell)
        self.heading = (-1, -1)  # (dy, dx): up-left
        self.counter = 0
        self.steps = 0
        self.filter = AggregationFilter(self.radius)
        self.verdicts: list[tuple[Message, str]] = []  # each message of the latest aggregate() and its verdict
        self.rng = make_state(seed, stream=robot_id + 1)
        self.aggregations = 0
        self.cells_received = 0
        self.sender = SENDERS[vibit.variant](vibit, self.id, self.S, self.scale)

    # -- FSM states -------------------------------------------------------
    def forget(self, sender: int) -> None:
        """Forget the last counter accepted from ``sender`` (it restarted: its counter may begin again)."""
        self.filter.last.pop(sender, None)

    def aggregate(self, messages: Iterable[Message]) -> dict[str, int]:
        """State 7 over the latest message per sender; returns verdict counts. Each message judged
        (own ones are skipped) and its verdict are kept in :attr:`verdicts` until the next call: the
        model is the only judge, and a robot process counts from these."""
        out = {"accept": 0, "range": 0, "stale": 0}
        h, w = self.free.shape
        self.verdicts = judged = []
        for m in messages:
            if m.sender == self.id:
                continue
            v = self.filter.verdict(m, self.cell)
            out[v] += 1
            judged.append((m, v))
            if v != "accept":
                continue
            self.filter.mark(m)
            self.sender.accepted(m, self.steps)
            mh, mw = m.values.shape
            x0, y0 = max(0, m.x0), max(0, m.y0)
            hh, ww = min(h, m.y0 + mh) - y0, min(w, m.x0 + mw) - x0
            if hh > 0 and ww > 0:
                self.sender.merge(m, np.ascontiguousarray(m.values, dtype=np.float64), y0, x0, hh, ww,
                                  self.params.psi_min)
            self.aggregations += 1
            self.cells_received += m.n_cells
        return out

    def decide(self, occupied: np.ndarray | None = None) -> Cell:
        """States 1-2: the next cell (x, y); ``occupied`` marks cells other robots hold."""
        claimed = occupied if occupied is not None else np.zeros_like(self.free)
        x, y = self.cell
        p = self.params
        ny, nx = decide(self.S, self.scale, p.psi_min, self.free, claimed, y, x,
                        self.heading[0], self.heading[1], int(self.strategy), self.rng, p.mu, p.nu, p.inertial_force)
        return Cell(int(nx), int(ny))

    def deposit(self) -> None:
        x, y = self.cell
        p = self.params
        deposit(self.S, self.scale, self.free, self.rooms, y, x, p.r_v, self.gains, p.psi_min, p.psi_max)

    def evaporate(self) -> None:
        evaporate(self.scale, self.params.beta, self.S, self.params.psi_min)

    def disseminate(self) -> Message | None:
        """State 6: the message for the current cell (None when r_t = 0)."""
        if self.radius <= 0:
            return None
        self.counter += 1
        x, y = self.cell
        y0, x0, hh, ww = window(y, x, self.radius, *self.free.shape)
        vals = np.empty((hh, ww))
        snapshot(self.S, self.scale, y0, x0, hh, ww, self.params.psi_min, vals)
        return self.sender.message(self.counter, self.cell, self.steps, vals, y0, x0, hh, ww, self.params.psi_min)

    def move(self, target: Sequence[int]) -> None:
        """State 5 done: the robot is now on ``target`` (x, y)."""
        dx, dy = target[0] - self.cell[0], target[1] - self.cell[1]
        if (dx, dy) != (0, 0):
            self.heading = (int(np.sign(dy)), int(np.sign(dx)))
        self.cell = Cell.of(target)

    # -- the whole cycle -------------------------------------------------
    def cycle(self, messages: Iterable[Message], occupied: np.ndarray | None = None) -> tuple[Cell, Message | None]:
        """Aggregate, detect+decide, deposit, evaporate, disseminate; returns (target, message).

        The caller moves the robot and then calls :meth:`move` with the cell reached.
        """
        self.aggregate(messages)
        target = self.decide(occupied)
        self.deposit()
        self.evaporate()
        msg = self.disseminate()
        self.steps += 1
        return target, msg

    def psi(self) -> np.ndarray:
        """True concentrations of the whole grid (a copy)."""
        return concentrations(self.S, self.scale, self.params.psi_min)
