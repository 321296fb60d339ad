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
from pherocom.agent.jit import njit


@njit(cache=True, nogil=True)
def _mark(occ, ids, cells, targets, me, marks, n):
    """Unmark the ``n`` cells of ``marks``, then mark (and list in ``marks``) the cells robots other
    than ``me`` stand on or head to; returns how many are listed. Cells off the map are skipped."""
    h, w = occ.shape
    for k in range(n):
        occ[marks[k, 1], marks[k, 0]] = False
    n = 0
    for i in range(ids.size):
        if ids[i] == me:
            continue
        for xy in (cells[i], targets[i]):
            x, y = xy[0], xy[1]
            if 0 <= x < w and 0 <= y < h:
                occ[y, x] = True
                marks[n, 0], marks[n, 1] = x, y
                n += 1
    return n


class WorldView:
    """The latest Arrival or Poses (anything with ``ids``, ``cells`` and ``targets``).

    ``take`` runs on zenoh's thread, the reads on the robot's: each read works on one payload
    (the attribute is swapped whole), so a read never mixes two of them.
    """

    __slots__ = ("_w", "_table", "_arrays", "_occ", "_marks", "_n")

    def __init__(self) -> None:
        self._w = None
        self._table: tuple[object, dict[int, tuple[int, int]]] | None = None
        self._arrays: tuple | None = None  # (payload, ids, cells, targets) as int64 arrays
        self._occ: np.ndarray | None = None  # occupied()'s map, updated in place
        self._marks = np.empty((0, 2), np.int64)
        self._n = 0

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

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The latest payload's ids (N,), cells and targets (N, 2) (x, y) as int64 arrays."""
        w, a = self._w, self._arrays
        if w is None:
            return np.zeros(0, np.int64), np.zeros((0, 2), np.int64), np.zeros((0, 2), np.int64)
        if a is None or a[0] is not w:
            a = self._arrays = (w, np.asarray(w.ids, np.int64), np.asarray(w.cells, np.int64).reshape(-1, 2),
                                np.asarray(w.targets, np.int64).reshape(-1, 2))
        return a[1], a[2], a[3]

    def occupied(self, shape: tuple[int, int], me: int) -> np.ndarray:
        """The cells other robots stand on or head to (a target's x of -1 means none). One array,
        updated in place from call to call: read it before the next call."""
        ids, cells, targets = self.arrays()
        if self._occ is None or self._occ.shape != tuple(shape):
            self._occ, self._n = np.zeros(shape, np.bool_), 0
        if self._marks.shape[0] < 2 * ids.size:
            _mark(self._occ, ids[:0], cells, targets, me, self._marks, self._n)  # unmark with the old list
            self._marks, self._n = np.empty((2 * ids.size, 2), np.int64), 0
        self._n = _mark(self._occ, ids, cells, targets, me, self._marks, self._n)
        return self._occ
