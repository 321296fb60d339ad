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
from .delta import (NEVER, SYNC_NEAR, after_send, alone, ask, catch_up, full_now,
                    in_step_after, served, mark_sent, mark_sync, merge_noting, since, sync_base, sync_excl, whole)
from .params import ModelParams, Strategy
from .pheromone import concentrations, deposit, evaporate, merge_window, new_grid, snapshot, window
from .rng import make_state
from .vibit import AggregationFilter, Message, effective_radius
from .vibit_rule import VibitRule


class RobotModel:
    """State of one robot: its pheromone grid, heading, cell, counters."""

    def __init__(self, robot_id: int, free: np.ndarray, rooms: np.ndarray, params: ModelParams,
                 strategy: Strategy, radius: int | None, cell: Sequence[int], seed: int,
                 vibit: VibitRule = VibitRule()) -> None:
        """``vibit``: the rule it sends by (agent/vibit_rule.py): 'full' (the paper's), 'delta'
        (agent.delta; catch_up, enter or quiet False are ablations) or 'sync' (agent.delta's
        acknowledged delta; delta's parameters do not apply)."""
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
        self.delta, self.sync = vibit.is_delta, vibit.is_sync
        self.period, self.gap, self.repeat = vibit.period, vibit.gap, vibit.repeat
        self.catch, self.enter, self.quiet = vibit.catch_up, vibit.enter, vibit.quiet
        if self.sync:  # as the kernel's world/delta.py: the stored values as last sent, rises, window stretches
            self.sent_S, self.sent_scale = self.S.copy(), self.scale[:1].copy()
            self.rose = np.zeros(self.S.shape, np.int64)
            self.inwin = np.zeros(self.S.shape, np.int64)
            self.prev_window = np.zeros(4, np.int64)
            self.lastfull = 0  # the counter of my latest full window
            self.src = np.full(self.S.shape, -1, np.int64)  # whose merge set each cell (agent.delta.merge_noting)
            self.srcval = np.zeros(self.S.shape)
            self.heard = {}  # robot -> step at which it was last accepted
            self.took: dict[int, int] = {}  # robot -> its latest counter accepted
            self.in_step: dict[int, int] = {}  # robot -> its counter this robot is in step at
            self.peer: dict[int, tuple[int, int]] = {}  # robot -> (my latest counter it took, my counter it is in step at)
        if self.delta:  # the stored values as last sent, the scale then, when each cell rose, each robot was heard
            self.sent_S, self.sent_scale = self.S.copy(), self.scale[:1].copy()
            self.rose = np.zeros(self.S.shape, np.int64)
            self.heard: dict[int, int] = {}
            self.met_new = False
            self.look, self.left = 0, 0  # catch-up: messages back, for how many more messages
            self.fulls_left = 0  # full windows still owed to a new neighbour
            self.prev_window = np.zeros(4, np.int64)  # of the previous message not quiet (hh = 0: none)
            self.last_any = NEVER  # the latest step at which a message was accepted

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
            if self.sync:
                self._took(m)
            if self.delta:
                k = catch_up(self.heard.get(m.sender, NEVER), self.steps, self.gap)
                k = k if self.catch else min(k, 0)
                self.met_new |= k < 0
                self.look, self.left = ask(self.look, self.left, k, self.repeat)
                self.heard[m.sender] = self.steps
                self.last_any = self.steps
            mh, mw = m.values.shape
            x0, y0 = max(0, m.x0), max(0, m.y0)
            hh, ww = min(h, m.y0 + mh) - y0, min(w, m.x0 + mw) - x0
            if hh > 0 and ww > 0:
                vals = np.ascontiguousarray(m.values, dtype=np.float64)
                if self.sync:
                    merge_noting(self.S, self.scale, vals, 1.0, y0, x0, y0 - m.y0, x0 - m.x0, hh, ww, self.params.psi_min,
                                 self.src, self.srcval, m.sender)
                else:
                    merge_window(self.S, self.scale, vals, 1.0, y0, x0, y0 - m.y0, x0 - m.x0, hh, ww, self.params.psi_min)
            self.aggregations += 1
            self.cells_received += m.n_cells
        return out

    def _took(self, m: Message) -> None:
        """'sync': in step with m's sender after merging m? and what m's acks say of this robot."""
        j = m.sender
        self.heard[j] = self.steps
        took, step, served = next(((t, s, v) for r, t, s, v in (m.acks or ()) if r == self.id), (0, 0, False))
        if in_step_after(m.base, m.present is None, self.in_step.get(j, 0), m.echo, served):
            self.in_step[j] = m.counter
        self.took[j] = m.counter
        self.peer[j] = (took, step)

    def _sync_message(self, vals: np.ndarray, y0: int, x0: int, hh: int, ww: int) -> Message:
        """'sync': message self.counter with acks for the robots accepted lately and their base."""
        c = self.counter
        near = sorted(k for k, s in self.heard.items() if self.steps - s <= SYNC_NEAR)
        peer = np.array([self.peer.get(k, (0, 0)) for k in near], np.int64).reshape(-1, 2)
        ph, ps = peer[:, 0].copy(), peer[:, 1].copy()
        base = sync_base(c, ph, ps, self.lastfull)
        excl = np.empty(len(near), np.int64)
        sync_excl(c, ph, ps, self.lastfull, excl)
        present = np.empty((hh, ww), np.bool_)
        echo = np.zeros(1, np.int64)
        n = mark_sync(self.S, self.sent_S, self.rose, self.inwin, c, base, self.scale[0], self.sent_scale,
                      y0, x0, hh, ww, present, self.prev_window, self.src, self.srcval, np.array(near, np.int64), excl,
                      echo)
        self.prev_window[:] = (y0, x0, hh, ww)
        acks = tuple((k, self.took[k], self.in_step.get(k, 0), bool(served(c, h, s, self.lastfull)))
                     for k, h, s in zip(near, ph, ps))
        if whole(n, hh * ww):
            self.lastfull = c
            return Message(self.id, c, self.cell, x0, y0, vals, None, acks, 0)
        vals[~present] = self.params.psi_min
        return Message(self.id, c, self.cell, x0, y0, vals, present, acks, base, bool(echo[0]))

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
        if self.sync:
            return self._sync_message(vals, y0, x0, hh, ww)
        if not self.delta:
            return Message(self.id, self.counter, self.cell, x0, y0, vals)
        full, self.fulls_left = full_now(self.counter, self.period, self.met_new, self.fulls_left, self.repeat)
        first = since(self.counter, self.repeat, self.look)
        self.met_new = False
        self.look, self.left = after_send(self.look, self.left)
        present = np.empty((hh, ww), np.bool_)
        quiet = self.quiet and alone(self.last_any, self.steps)
        n = mark_sent(self.S, self.sent_S, self.rose, self.counter, first, self.scale[0], self.sent_scale,
                      y0, x0, hh, ww, full, present, self.prev_window, quiet)
        if n == hh * ww or not quiet:
            self.prev_window[:] = (y0, x0, hh, ww) if self.enter else 0
        if n == hh * ww:
            return Message(self.id, self.counter, self.cell, x0, y0, vals)
        vals[~present] = self.params.psi_min  # cells not carried raise nothing
        return Message(self.id, self.counter, self.cell, x0, y0, vals, present)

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
