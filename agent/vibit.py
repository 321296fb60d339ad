"""ViBIT messages and the aggregation rule (state 7).

A message carries the sender's id, its dissemination counter, the cell it was
on, and psi on the square of radius r_t around that cell clipped to the map.
A receiver accepts it iff r_t > 0, the sender's stated cell is within r_t
(Chebyshev) of the receiver's cell, and the counter is newer than the last
one accepted from that sender; then it max-merges the square.

>>> import numpy as np
>>> m = Message(sender=1, counter=3, cell=(4, 2), x0=3, y0=1, values=np.full((3, 3), 0.5))
>>> f = AggregationFilter(radius=2)
>>> f.verdict(m, my_cell=(6, 2)), f.verdict(m, my_cell=(7, 2))
('accept', 'range')
>>> f.mark(m); f.verdict(m, my_cell=(6, 2))
'stale'
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .radius import Radius

def parse_radius(value: object) -> int | None:
    """0..20 or 'inf' (None = unlimited range, whole-map messages); see agent.radius.Radius."""
    return Radius.parse(value, iaca=False).cells


def effective_radius(radius: int | None, shape: tuple[int, int]) -> int:
    """Kernel radius: unlimited range is a square that covers the whole map."""
    return Radius(radius).kernel(shape)


def accepts(radius, y, x, my, mx, counter, last):
    """The aggregation rule on plain numbers (shared by both engines; agent.pheromone compiles it
    for the kernels, so this module loads no numba)."""
    return radius > 0 and counter > last and max(abs(my - y), abs(mx - x)) <= radius


@dataclass(frozen=True, eq=False)
class Message:
    """One ViBIT dissemination. ``cell`` and ``(x0, y0)`` are (x, y); ``values`` is (h, w)."""

    sender: int
    counter: int
    cell: tuple[int, int]
    x0: int
    y0: int
    values: np.ndarray
    # a delta frame's cells (bool (h, w)); None = the whole window. Cells not carried hold
    # psi_min in ``values``, which raises nothing in a max-merge.
    present: np.ndarray | None = None
    # ViBIT 'sync' (agent/vibit_sync.py): the sender's acknowledgements, (robot id, that robot's latest
    # counter the sender accepted, its counter the sender is in step at (0 = never), served: the
    # sender counts it as hearing it), one per robot accepted lately, ids ascending; None = not a
    # 'sync' frame. ``base``: a receiver in step at a counter >= base is in step after merging this
    # message (0 = a full window, in step whatever), unless ``echo`` (cells that came from a
    # neighbour were left out) and the receiver is not served.
    acks: tuple[tuple[int, int, int, bool], ...] | None = None
    base: int = 0
    echo: bool = False

    @property
    def n_cells(self) -> int:
        """Cells the message carries (the paper's 'data'): the window, or a delta's cells."""
        return int(self.values.size if self.present is None else np.count_nonzero(self.present))


@dataclass
class AggregationFilter:
    """Per-receiver state of the aggregation rule: last counter accepted per sender."""

    radius: int  # kernel radius (see effective_radius); 0 = no communication
    last: dict[int, int] = field(default_factory=dict)

    def verdict(self, m: Message, my_cell: tuple[int, int]) -> str:
        """'accept', 'range' (out of range or r_t = 0) or 'stale' (not newer)."""
        if self.radius <= 0 or max(abs(m.cell[0] - my_cell[0]), abs(m.cell[1] - my_cell[1])) > self.radius:
            return "range"
        if m.counter <= self.last.get(m.sender, 0):
            return "stale"
        return "accept"

    def mark(self, m: Message) -> None:
        self.last[m.sender] = m.counter
