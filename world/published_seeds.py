"""The authors' published per-seed task-points of E1 with 3 robots (package data).

``reference_data/e1_CODE.csv`` (CODE 222 or 555), copied unchanged from
shared/reference/e1_per_seed/: no header, one row per run (row k is run k =
1..100, 10,000 steps each), 22 columns: r_t = unlimited, then r_t = 0..20.
Each column's mean and sd equal the paper's table (``world.reference``); that
rows are runs in order is what ``--replay authors`` confirms seed by seed.

>>> published("222", None)[:3], published("555", 6)[:3]
((112, 111, 119), (61, 65, 71))
>>> published("552", 6) is None   # per-seed values were published for 222 and 555 only
True
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources

CODES = ("222", "555")
RUNS = 100
STEPS = 10_000
BETA = 0.005
_COLUMNS = (None, *range(21))  # unlimited, then 0..20


@lru_cache(maxsize=None)
def _table(code: str) -> tuple[tuple[int, ...], ...]:
    text = (resources.files("pherocom.world") / "reference_data" / f"e1_{code}.csv").read_text()
    rows = tuple(tuple(int(v) for v in line.split(",")) for line in text.split())
    if len(rows) != RUNS or any(len(r) != len(_COLUMNS) for r in rows):
        raise RuntimeError(f"package data e1_{code}.csv is not {RUNS} x {len(_COLUMNS)}")
    return rows


def published(code: str, radius: int | None) -> tuple[int, ...] | None:
    """Task-points of runs 1..100 of E1/3/``code`` at ``radius`` (None = unlimited); None if unpublished."""
    if code not in CODES or radius not in _COLUMNS:
        return None
    j = _COLUMNS.index(radius)
    return tuple(r[j] for r in _table(code))


def comparison(code: str, radius: int | None, steps: int, beta: float,
               seeds: list[int], task_points: list[int]) -> dict | None:
    """How many of these runs equal the authors' (None when they published nothing comparable)."""
    pub = published(code, radius)
    if pub is None or steps != STEPS or beta != BETA:
        return None
    pairs = [(s, tp, pub[s - 1]) for s, tp in zip(seeds, task_points) if 1 <= s <= RUNS]
    return {"compared": len(pairs), "matches": sum(tp == p for _, tp, p in pairs),
            "per_seed": [p for _, _, p in pairs], "differ": [s for s, tp, p in pairs if tp != p]}
