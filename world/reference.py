"""The paper's published mass results (100 runs per setup), shipped as package data.

Source: the authors' results for E1, E1x2 and E4 with 12 robots, copied from
shared/reference/paper_mass_results.csv. ``radius`` is '0'..'20' or 'iaca'
(the IACA-DI column, equal to unlimited-range whole-map gossip).

>>> row = lookup("E1", 3, "552", 6)
>>> row.task_points_mean, row.runs
(78.26, 100)
>>> lookup("E1", 3, "552", None).radius    # unlimited range compares with IACA-DI
'iaca'
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

from pherocom.agent.radius import Radius


@dataclass(frozen=True)
class ReferenceRow:
    env: str
    robots: int
    strategy_code: str
    radius: str
    task_points_mean: float
    task_points_sd: float
    runs: int
    aggregations_mean: float
    cells_received_mean: float

    @property
    def task_points_se(self) -> float:
        return self.task_points_sd / math.sqrt(self.runs)


@lru_cache(maxsize=1)
def rows() -> tuple[ReferenceRow, ...]:
    text = (resources.files("pherocom.world") / "paper_mass_results.csv").read_text()
    out = []
    for r in csv.DictReader(io.StringIO(text)):
        out.append(ReferenceRow(r["env"], int(r["robots"]), r["strategy_code"], r["radius"],
                                float(r["task_points_mean"]), float(r["task_points_sd"]), int(r["runs"]),
                                float(r["aggregations_mean"]), float(r["cells_received_mean"])))
    return tuple(out)


def radius_key(radius: int | str | None, iaca: bool = False) -> str:
    """The reference's radius column for our setup: unlimited range and IACA-DI map to 'iaca'."""
    r = Radius.parse(radius)
    return "iaca" if iaca or r.cells is None else str(r.cells)


def lookup(env: str, robots: int, code: str, radius: int | str | None, iaca: bool = False) -> ReferenceRow | None:
    key = radius_key(radius, iaca)
    for r in rows():
        if (r.env, r.robots, r.strategy_code, r.radius) == (env, robots, str(code), key):
            return r
    return None
