"""The metrics both engines report, each defined once (as Mesa's DataCollector keeps one reporter per
variable), and the one shape a summary gives them: ``summary["metrics"][name]`` is
``{n, mean, sd, se, per_seed}`` over the runs, in ``pherocom mass --json`` (one run per seed) as in a
swarm's summary.json (one run: sd and se 0). A run's values come as a record that names every metric.

>>> a = record(task_points=70, robot_steps=1200, disseminations=300, aggregations=120,
...            cells_received=5000, dropped_radio=0)
>>> b = record(task_points=74, robot_steps=1200, disseminations=310, aggregations=118,
...            cells_received=5100, dropped_radio=0)
>>> block([a, b])["task_points"]
{'n': 2, 'mean': 72.0, 'sd': 2.8284271247461903, 'se': 2.0, 'per_seed': [70, 74]}
>>> block([a])["aggregations"]
{'n': 1, 'mean': 120.0, 'sd': 0.0, 'se': 0.0, 'per_seed': [120]}
>>> record(task_points=1)
Traceback (most recent call last):
...
ValueError: a run's metrics lack robot_steps, disseminations, aggregations, cells_received, dropped_radio
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from .stats import spread


@dataclass(frozen=True)
class Metric:
    """One reported quantity: its key and what it counts, for every engine alike."""

    name: str
    doc: str


METRICS: tuple[Metric, ...] = (
    Metric("task_points", "tasks completed over the run: the paper's figure of merit"),
    Metric("robot_steps", "FSM steps the robots made (in a swarm, those the world saw end: its ground truth)"),
    Metric("disseminations", "ViBIT frames sent, all robots"),
    Metric("aggregations", "frames merged into a robot's map, all robots"),
    Metric("cells_received", "cells carried by the merged frames, all robots"),
    Metric("dropped_radio", "in-range frames the radio model lost (0 under the paper's disc)"),
)
NAMES: tuple[str, ...] = tuple(m.name for m in METRICS)


def record(**values: int | float) -> dict[str, int | float]:
    """One run's metrics, checked: every metric named once, nothing else."""
    missing = [n for n in NAMES if n not in values]
    if missing:
        raise ValueError(f"a run's metrics lack {', '.join(missing)}")
    extra = sorted(set(values) - set(NAMES))
    if extra:
        raise ValueError(f"not a metric: {', '.join(extra)} (known: {', '.join(NAMES)})")
    return {n: values[n] for n in NAMES}


def block(records: Sequence[Mapping[str, int | float]]) -> dict[str, dict]:
    """``{name: {n, mean, sd, se, per_seed}}`` over the runs' records, in run order."""
    out = {}
    for name in NAMES:
        per_seed = [r[name] for r in records]
        out[name] = {**spread(per_seed).as_dict(), "per_seed": per_seed}
    return out
