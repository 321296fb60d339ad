"""Mean, standard deviation and standard error of a sample: the one definition every summary,
sweep, study and tuner uses (sd with n - 1; SE = sd / sqrt(n); one value has sd 0).

>>> s = spread([1, 2, 3, 4])
>>> s.n, s.mean, round(s.sd, 4), round(s.se, 4)
(4, 2.5, 1.291, 0.6455)
>>> spread([7]).as_dict()
{'n': 1, 'mean': 7.0, 'sd': 0.0, 'se': 0.0}
>>> spread([]).n, math.isnan(spread([]).mean)
(0, True)
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Spread:
    """A sample's size, mean, sd and SE of the mean (all NaN for an empty sample)."""

    n: int
    mean: float
    sd: float
    se: float

    def as_dict(self) -> dict:
        """{n, mean, sd, se}: the sweep's and the studies' shape."""
        return {"n": self.n, "mean": self.mean, "sd": self.sd, "se": self.se}

    def mean_sd_se(self) -> dict:
        """{mean, sd, se}: the mass summary's shape (``pherocom mass --json``)."""
        return {"mean": self.mean, "sd": self.sd, "se": self.se}


def spread(values: Iterable[float]) -> Spread:
    a = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=np.float64)
    n = int(a.size)
    if n == 0:
        return Spread(0, math.nan, math.nan, math.nan)
    sd = float(a.std(ddof=1)) if n > 1 else 0.0
    return Spread(n, float(a.mean()), sd, sd / math.sqrt(n))
