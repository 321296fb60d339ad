"""A markdown document being drawn: REPORT.md's sections and each study's STUDY.md append to it.

It knows nothing of the plan (tools/report/data.ReportDraft adds that), so the study sections
(tools/study_*.py) write into one without importing the report.

>>> fmt(1.234), fmt(None), fmt(float("inf")), fmt_reach(None), fmt_pm({"mean": 2.0, "se": 0.25})
('1.23', '–', '∞', 'not reached', '2.00 ± 0.25')
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ..store import ResultStore

if TYPE_CHECKING:
    from pherocom.world.specs import SwarmSpec

#: Runs one swarm and returns its summary, raising on failure (deploy.swarm.run_swarm: the
#: command line hands it to the report, since tools/ does not import deploy/).
SwarmRunner = Callable[["SwarmSpec"], dict]


def fmt(v: float | None, nd: int = 2) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, float) and math.isinf(v):
        return "∞" if v > 0 else "-∞"
    return f"{v:.{nd}f}"


def fmt_reach(v: int | None) -> str:
    return "not reached" if v is None else str(v)


def fmt_pm(d: dict | None) -> str:
    return "–" if not d else f"{d['mean']:.2f} ± {d['se']:.2f}"


@dataclass
class Draft:
    """What the sections of a report share: the inputs, the markdown so far, the figures that failed."""

    store: ResultStore
    out: Path
    log: Callable[[str], None]
    md: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)  # numbers for summary.json and the differences
    run_swarm: SwarmRunner | None = None  # for the swarm runs of the trails and the studies

    @property
    def figs(self) -> Path:
        return self.out / "figures"

    def figure(self, fn, *a, **k):
        """``fn(*a, **k)``, or None when it fails: reported in the report, the rest still drawn."""
        try:
            return fn(*a, **k)
        except Exception as e:  # noqa: BLE001
            self.problems.append(f"{fn.__name__}: {type(e).__name__}: {e}")
            self.log(f"pherocom reproduce: figure {fn.__name__} failed: {e}")
            return None

    def image(self, alt: str, path: Path | None) -> bool:
        """Link a drawn figure (nothing when it failed); True when linked."""
        if path:
            self.md += [f"![{alt}]({os.path.relpath(path, self.out)})", ""]
        return bool(path)
