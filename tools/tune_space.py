"""What ``pherocom tune`` searches and what it maximises: ``--param`` specs and ``--objective``.

A ``--param NAME=SPEC`` is a range ``LO:HI`` (``LO:HI:log`` for a log scale), a list ``A,B,C``
(categories) or one value (fixed, not searched). The names are the mass engine's knobs:

========== ============================== =========================================
name       values                         e.g.
========== ============================== =========================================
robots     integers 1..MAX_ROBOTS         ``robots=4:40``, ``robots=3,6,12``
beta       evaporation rate in [0, 1]     ``beta=1e-4:1e-2:log``
radius     0..20 or ``inf``               ``radius=0:20``, ``radius=6,13,inf``
strategies strategy codes (digits 1-5)    ``strategies=222,555,552``
vibit      full, delta, sync              ``vibit=full,sync``
========== ============================== =========================================

Objectives (every one is a mean over the trial's seeds, reported with its SE):

* ``task-points``: task-points of a run (maximise).
* ``combined``: the harmonic mean of the run's coverage homogeneity H (tools/study_homogeneity.py)
  and its task-points relative to the environment's paper setup measured on the same seeds (so
  1 = as many task-points as the paper's choice); high only when both are.
* ``task-points-per-kb``: task-points per kB the team disseminated (unsigned ViBIT frames, counted
  on 1 in 64 disseminations). r_t = 0 sends nothing, so it cannot be in the search.
* ``pareto``: two objectives, task-points (maximise) against bytes per dissemination (minimise);
  NSGA-II instead of TPE.

>>> s = parse_params(["robots=4:40", "beta=1e-4:1e-2:log", "strategies=222,555,552", "radius=6"])
>>> [(p.name, p.kind) for p in s.searched], s.fixed
([('robots', 'int'), ('beta', 'float'), ('strategies', 'cat')], {'radius': 6})
>>> s.searched[1].low, s.searched[1].high, s.searched[1].log
(0.0001, 0.01, True)
>>> parse_params(["radius=3,inf"]).searched[0].choices
(3, None)
>>> parse_params(["robots=40:4"])
Traceback (most recent call last):
...
pherocom.agent.errors.UsageError: --param robots=40:4: the range is empty (40 > 4)
>>> parse_params(["speed=1:2"])
Traceback (most recent call last):
...
pherocom.agent.errors.UsageError: --param speed=1:2: unknown parameter 'speed' (robots, beta, radius, strategies, vibit)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from pherocom.agent.vibit_rule import VIBIT_VARIANTS
from pherocom.agent.errors import UsageError
from pherocom.agent.params import MAX_ROBOTS, RADIUS_MAX, ModelError, parse_strategy_code

NAMES = ("robots", "beta", "radius", "strategies", "vibit")
OBJECTIVES = ("task-points", "combined", "task-points-per-kb", "pareto")
# Optuna's study directions of each objective
DIRECTIONS = {"task-points": ("maximize",), "combined": ("maximize",), "task-points-per-kb": ("maximize",),
              "pareto": ("maximize", "minimize")}
OBJECTIVE_LABELS = {"task-points": ("task-points",), "combined": ("combined (H, relative task-points)",),
                    "task-points-per-kb": ("task-points per kB",),
                    "pareto": ("task-points", "bytes per dissemination")}


def needs_bytes(objective: str) -> bool:
    """The objective counts ViBIT bytes (world/delta.py's path: about twice the cost of a run)."""
    return objective in ("task-points-per-kb", "pareto")


@dataclass(frozen=True)
class Param:
    """One searched parameter: an int or float range, or categories."""

    name: str
    kind: str  # 'int' | 'float' | 'cat'
    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    choices: tuple = ()

    def suggest(self, trial):
        """Optuna's suggestion for this parameter (categories of radius: 'inf' is None)."""
        if self.kind == "int":
            return trial.suggest_int(self.name, int(self.low), int(self.high), log=self.log)
        if self.kind == "float":
            return trial.suggest_float(self.name, float(self.low), float(self.high), log=self.log)
        label = trial.suggest_categorical(self.name, [_label(c) for c in self.choices])
        return self.choices[[_label(c) for c in self.choices].index(label)]

    def extremes(self) -> list:
        """The values that bound what this parameter can be (for the up-front validation)."""
        return [self.low, self.high] if self.kind != "cat" else list(self.choices)

    def as_dict(self) -> dict:
        if self.kind == "cat":
            return {"kind": "cat", "choices": [_label(c) for c in self.choices]}
        return {"kind": self.kind, "low": self.low, "high": self.high, "log": self.log}


def _label(v) -> str | int | float:
    """An Optuna category: radius None is 'inf'; codes and variants are strings already."""
    return "inf" if v is None else v


@dataclass(frozen=True)
class Space:
    searched: tuple[Param, ...]
    fixed: dict = field(default_factory=dict)

    def suggest(self, trial) -> dict:
        """The trial's parameters: the fixed ones and a suggestion for each searched one."""
        return {**self.fixed, **{p.name: p.suggest(trial) for p in self.searched}}

    def decode(self, optuna_params: dict) -> dict:
        """A stored trial's parameters (Optuna's values) as engine values."""
        out = dict(self.fixed)
        for p in self.searched:
            v = optuna_params[p.name]
            out[p.name] = None if p.name == "radius" and v == "inf" else v
        return out

    def describe(self) -> dict:
        return {"searched": {p.name: p.as_dict() for p in self.searched},
                "fixed": {k: _label(v) for k, v in self.fixed.items()}}


def _value(name: str, text: str, spec: str):
    """One value of parameter ``name`` (UsageError naming the whole --param on a bad one)."""
    t = text.strip()
    try:
        if name == "robots":
            v = int(t)
            if not 1 <= v <= MAX_ROBOTS:
                raise ValueError(f"robots must be in 1..{MAX_ROBOTS}")
        elif name == "beta":
            v = float(t)
            if math.isnan(v) or not 0 <= v <= 1:
                raise ValueError("beta (evaporation rate) must be in [0, 1]")
        elif name == "radius":
            v = None if t.lower() == "inf" else int(t)
            if v is not None and not 0 <= v <= RADIUS_MAX:
                raise ValueError(f"radius must be 0..{RADIUS_MAX} or inf")
        elif name == "strategies":
            parse_strategy_code(t, 1)
            v = t
        else:
            if t not in VIBIT_VARIANTS:
                raise ValueError(f"vibit must be one of {', '.join(VIBIT_VARIANTS)}")
            v = t
    except (ValueError, ModelError) as e:
        msg = str(e) if not str(e).startswith(("invalid literal", "could not convert")) else f"{t!r} is not a number"
        raise UsageError(f"--param {spec}: {msg}") from None
    return v


def parse_param(spec: str) -> Param | tuple[str, object]:
    """A searched Param, or (name, value) for a fixed one."""
    name, eq, body = str(spec).partition("=")
    name = name.strip()
    if not eq or not body.strip():
        raise UsageError(f"--param {spec!r}: give NAME=LO:HI[:log], NAME=A,B,C or NAME=VALUE")
    if name not in NAMES:
        raise UsageError(f"--param {spec}: unknown parameter {name!r} ({', '.join(NAMES)})")
    if ":" in body:
        return _range(name, body, spec)
    items = [t for t in body.split(",")]
    if any(not t.strip() for t in items):
        raise UsageError(f"--param {spec}: the list has an empty item")
    values = list(dict.fromkeys(_value(name, t, spec) for t in items))
    if len(values) == 1:
        return name, values[0]
    return Param(name, "cat", choices=tuple(values))


def _range(name: str, body: str, spec: str) -> Param:
    parts = body.split(":")
    log = len(parts) == 3 and parts[2].strip().lower() == "log"
    if len(parts) not in (2, 3) or (len(parts) == 3 and not log):
        raise UsageError(f"--param {spec}: a range is LO:HI or LO:HI:log")
    if name in ("strategies", "vibit"):
        raise UsageError(f"--param {spec}: {name} takes a list (A,B,C), not a range")
    lo, hi = (_value(name, t, spec) for t in parts[:2])
    if lo is None or hi is None:
        raise UsageError(f"--param {spec}: inf cannot end a range; list it (e.g. radius=6,13,inf)")
    if lo > hi:
        raise UsageError(f"--param {spec}: the range is empty ({parts[0].strip()} > {parts[1].strip()})")
    if log and lo <= 0:
        raise UsageError(f"--param {spec}: a log range needs LO > 0")
    return Param(name, "float" if name == "beta" else "int", lo, hi, log)


def parse_params(specs: Sequence[str] | None) -> Space:
    """Every --param; UsageError for a bad one, a repeated name, or nothing to search."""
    searched, fixed, seen = [], {}, set()
    for spec in specs or ():
        p = parse_param(spec)
        name = p.name if isinstance(p, Param) else p[0]
        if name in seen:
            raise UsageError(f"--param {spec}: {name} is given twice")
        seen.add(name)
        if isinstance(p, Param):
            searched.append(p)
        else:
            fixed[p[0]] = p[1]
    if not searched:
        raise UsageError("--param: nothing to search; give at least one range or list (e.g. --param beta=1e-4:1e-2:log)")
    return Space(tuple(searched), fixed)


def check_objective(objective: str, space: Space) -> None:
    """Combinations the objective cannot measure (UsageError)."""
    if objective not in OBJECTIVES:
        raise UsageError(f"--objective {objective!r}: choose from {', '.join(OBJECTIVES)}")
    if objective == "task-points-per-kb":
        radii = [space.fixed.get("radius", 6)]
        radii += [v for p in space.searched if p.name == "radius" for v in
                  (p.choices if p.kind == "cat" else [p.low])]
        if 0 in radii:
            raise UsageError("--objective task-points-per-kb: r_t = 0 disseminates nothing (no kB to divide by); "
                             "start the radius at 1")
