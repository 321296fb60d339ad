"""What a robot process last heard from the world about every robot: true cells and motion targets.

The world's arrival (and pose) payloads carry every robot's cell and target as (N, 2) arrays;
a robot keeps the payload as it came and reads it as arrays (the cells others hold, for its
decision) or, only when asked, as a per-id table (a sender's true cell, for the range check).
At 100 robots building ``{id: (x, y)}`` tables from every arrival cost more than a robot's
whole model step; these read the same rows.

>>> import numpy as np
>>> from pherocom.transport.protocol import Arrival
>>> w = WorldView()
>>> w.cell(4) is None, w.known(4)
(True, False)
>>> w.take(Arrival(7, 0, (2, 3), 1.5, [0, 4], np.array([[2, 3], [5, 5]]), np.array([[-1, -1], [5, 6]])))
>>> w.cell(4), w.cell(9), w.known(0)
((5, 5), None, True)
>>> np.argwhere(w.occupied((8, 8), me=0)).tolist()  # robot 4's cell and target, (row, column)
[[5, 5], [6, 5]]
"""

from __future__ import annotations

import numpy as np


class WorldView:
    """The latest Arrival or Poses (anything with ``ids``, ``cells`` and ``targets``).

    ``take`` runs on zenoh's thread, the reads on the robot's: each read works on one payload
    (the attribute is swapped whole), so a read never mixes two of them.
    """

    __slots__ = ("_w", "_table")

    def __init__(self) -> None:
        self._w = None
        self._table: tuple[object, dict[int, tuple[int, int]]] | None = None

    def take(self, w) -> None:
        self._w = w

    def _cells(self) -> dict[int, tuple[int, int]]:
        w, t = self._w, self._table
        if w is None:
            return {}
        if t is None or t[0] is not w:
            t = self._table = (w, dict(zip(map(int, w.ids), map(tuple, np.asarray(w.cells).tolist()))))
        return t[1]

    def cell(self, rid: int) -> tuple[int, int] | None:
        """Robot ``rid``'s true cell (x, y) as the world last said (None: unknown)."""
        return self._cells().get(rid)

    def known(self, rid: int) -> bool:
        return rid in self._cells()

    def occupied(self, shape: tuple[int, int], me: int) -> np.ndarray:
        """The cells other robots stand on or head to (a target's x of -1 means none)."""
        occ = np.zeros(shape, np.bool_)
        w = self._w
        if w is None:
            return occ
        others = np.asarray(w.ids) != me
        c = np.asarray(w.cells)[others]
        occ[c[:, 1], c[:, 0]] = True
        t = np.asarray(w.targets)[others]
        t = t[t[:, 0] >= 0]
        occ[t[:, 1], t[:, 0]] = True
        return occ
