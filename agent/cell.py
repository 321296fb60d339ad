"""One cell convention outside the numba kernels: ``Cell(x, y)``, x the column, y the row.

Numpy grids (free, rooms, cellsteps, heatmaps) are indexed ``[y, x]`` like images; every cell
that Python code passes around, and every cell or trail in a file, is ``(x, y)``. Only the njit
kernels keep their own ``(y, x)`` int arrays, converted where they are called (world/mass.py).
This module is light: no numba, no numpy.

>>> c = Cell(27, 2)
>>> c.x, c.y, tuple(c) == (27, 2)
(27, 2, True)
>>> Cell.of([3.0, 4.0]), Cell(1, 1).chebyshev(Cell(3, 0))
(Cell(x=3, y=4), 2)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple


class Cell(NamedTuple):
    """A grid cell (x, y); a tuple, so it unpacks, compares and hashes like ``(x, y)``."""

    x: int
    y: int

    @classmethod
    def of(cls, xy: Sequence) -> Cell:
        """A cell from any pair (list, tuple, numpy row) in (x, y) order."""
        return cls(int(xy[0]), int(xy[1]))

    def chebyshev(self, other: Sequence) -> int:
        """King-move distance: the radius ``r_t`` and the one-cell step are measured in it."""
        return max(abs(self.x - int(other[0])), abs(self.y - int(other[1])))
