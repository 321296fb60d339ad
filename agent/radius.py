"""The transmission radius r_t: one value for the model, both engines, sweeps and the specs.

Three kinds: a finite radius of 0..20 cells (0 = no communication), unlimited range (``inf``:
every message carries the whole map) and IACA-DI (``iaca``: one centralised map, no messages;
the mass engine only). Light: no numpy, no numba.

>>> Radius.parse("6"), Radius.parse(" INF "), Radius.parse("iaca")
(Radius('6'), Radius('inf'), Radius('iaca'))
>>> str(Radius.parse(13)), Radius.parse(13).label, Radius.parse(None).label, Radius.IACA.label
('13', 13, 'inf', 'iaca')
>>> Radius.parse("inf").kernel((40, 60)), Radius.IACA.kernel((40, 60)), Radius(6).kernel((40, 60))
(60, 0, 6)
>>> Radius.parse("21")
Traceback (most recent call last):
...
pherocom.agent.errors.ModelError: radius 21 out of range: use 0..20 or 'inf'
>>> [str(r) for r in Radius.every()][-3:]
['20', 'inf', 'iaca']
"""

from __future__ import annotations

import operator
from dataclasses import dataclass
from typing import ClassVar

from .errors import ModelError
from .params import RADIUS_MAX

_UNLIMITED = ("inf", "infinity", "unlimited")


@dataclass(frozen=True)
class Radius:
    """``cells`` 0..20, or None for unlimited range; ``iaca`` for the centralised baseline."""

    cells: int | None = 6
    iaca: bool = False

    UNLIMITED: ClassVar[Radius]
    IACA: ClassVar[Radius]

    def __post_init__(self) -> None:
        if self.iaca and self.cells is not None:
            object.__setattr__(self, "cells", None)  # IACA-DI sends nothing: no radius to keep
        if self.cells is not None:
            try:
                object.__setattr__(self, "cells", operator.index(self.cells))  # numpy ints too, never 6.5
            except TypeError:
                raise ModelError(f"radius {self.cells!r} must be an integer 0..{RADIUS_MAX} or 'inf'") from None
            if not 0 <= self.cells <= RADIUS_MAX:
                raise ModelError(f"radius {self.cells} out of range: use 0..{RADIUS_MAX} or 'inf'")

    @classmethod
    def parse(cls, value: object, *, iaca: bool = True) -> Radius:
        """0..20, 'inf' (or None) and, unless ``iaca=False``, 'iaca'; a Radius passes through."""
        if isinstance(value, Radius):
            if value.iaca and not iaca:
                raise ModelError(f"radius {str(value)!r} must be an integer 0..{RADIUS_MAX} or 'inf'")
            return value
        text = "" if value is None else str(value).strip().lower()
        if value is None or text in _UNLIMITED:
            return cls.UNLIMITED
        if iaca and text == "iaca":
            return cls.IACA
        try:
            r = int(text)
        except ValueError:
            raise ModelError(f"radius {value!r} must be an integer 0..{RADIUS_MAX} or 'inf'") from None
        if not 0 <= r <= RADIUS_MAX:
            raise ModelError(f"radius {r} out of range: use 0..{RADIUS_MAX} or 'inf'")
        return cls(r)

    @classmethod
    def every(cls) -> tuple[Radius, ...]:
        """0..20, unlimited, IACA-DI: the order of sweeps and figures."""
        return tuple(cls(r) for r in range(RADIUS_MAX + 1)) + (cls.UNLIMITED, cls.IACA)

    @property
    def unlimited(self) -> bool:
        return self.cells is None and not self.iaca

    @property
    def label(self) -> int | str:
        """The JSON form: the number of cells, 'inf' or 'iaca'."""
        return str(self) if self.cells is None else self.cells

    def kernel(self, shape: tuple[int, int]) -> int:
        """The radius the kernels use: unlimited is a square over the whole map; IACA-DI sends nothing."""
        if self.iaca:
            return 0
        return max(shape) if self.cells is None else self.cells

    def __str__(self) -> str:
        return "iaca" if self.iaca else ("inf" if self.cells is None else str(self.cells))

    def __repr__(self) -> str:
        return f"Radius({str(self)!r})"


Radius.UNLIMITED = Radius(None)
Radius.IACA = Radius(None, iaca=True)
