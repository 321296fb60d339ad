"""The plan of ``pherocom reproduce``: which mass setups run with which seeds, in each mode.

A :class:`Group` is one curve of figure 6; a :class:`Plan` adds the study sections' own mass
runs (tools/study_*.py), merging the seeds of a setup two sections share.

>>> p = make_plan("tiny")
>>> sorted({s.env for s in p.setups}), p.groups[0].code
(['E1', 'E1x2', 'E4'], '222')
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from .. import study_degradation, study_fidelity, study_scale
from ..sweep import CostModel, Setup, estimate_seconds, make_setup

R_ALL = [str(r) for r in range(21)]
CODES = ("222", "555", "552")
TRAIL_CODES = ("222", "333", "444", "555")  # figures 11-14: one strategy each


@dataclass(frozen=True)
class Group:
    """One curve of figure 6: a configuration swept over radii."""

    env: str
    robots: int
    code: str
    radii: tuple[str, ...]
    seeds: tuple[int, ...]
    steps: int | None = None

    def setup(self, radius: str) -> Setup:
        return make_setup(self.env, self.robots, self.code, radius, self.steps)

    @property
    def setups(self) -> list[Setup]:
        return [self.setup(r) for r in self.radii]

    @property
    def config(self) -> tuple[str, int]:
        return (self.env, self.robots)

    @property
    def name(self) -> str:
        return f"{self.env}/{self.robots}/{self.code}"


@dataclass
class Plan:
    mode: str
    groups: list[Group]
    steps: int | None = None  # override of every run's steps (None: the paper's)
    trail_codes: tuple[str, ...] = TRAIL_CODES
    trail_steps: int = 2000
    swarm_duration: float = 60.0
    _seeds: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        for g in self.groups:
            for s in g.setups:
                self.add(s, g.seeds)

    def add(self, s: Setup, seeds: Sequence[int]) -> None:
        """Run ``s`` with ``seeds`` too (a study section's mass runs; merged with a figure-6 setup's)."""
        self._seeds[s] = tuple(sorted(set(self._seeds.get(s, ())) | set(seeds)))

    @property
    def setups(self) -> list[Setup]:
        return list(self._seeds)

    def seeds_for(self, s: Setup) -> tuple[int, ...]:
        return self._seeds.get(s, ())

    # the setups whose arrays the figures need
    def map_setups(self) -> tuple[Setup | None, Setup | None]:
        """(PheroCom E4/12/552 at r_t = 13 or the nearest radius run, its IACA-DI)."""
        g = next((g for g in self.groups if (g.env, g.robots, g.code) == ("E4", 12, "552")), None)
        if g is None:
            return None, None
        finite = [int(r) for r in g.radii if r.isdigit()]
        if not finite:
            return None, None
        r = min(finite, key=lambda v: (abs(v - 13), -v))
        return g.setup(str(r)), (g.setup("iaca") if "iaca" in g.radii else None)

    def arrays_for(self, s: Setup, seed: int) -> tuple[str, ...]:
        ph, ia = self.map_setups()
        first = self.seeds_for(s)[0] if self.seeds_for(s) else 1
        if s == ph:
            return ("cellsteps", "heatmaps") if seed == first else ("cellsteps",)
        if s == ia:
            return ("cellsteps",)
        return ("tp_steps",) if study_degradation.wants_tp_steps(s) else ()  # the degradation section's swarm points

    def estimate(self, workers: int, cost: CostModel | None = None) -> float:
        """Wall seconds of every mass run of the plan on ``workers`` threads."""
        total = sum(estimate_seconds(s, cost) * len(self.seeds_for(s)) for s in self.setups)
        return total / max(1, workers)

    # the study sections (tools/study_*.py): their budgets in this mode
    @property
    def fidelity(self) -> study_fidelity.Budget:
        return study_fidelity.MODES[self.mode if self.mode in study_fidelity.MODES else "quick"]

    @property
    def scale(self) -> study_scale.Budget:
        return study_scale.MODES[self.mode if self.mode in study_scale.MODES else "quick"]


def seconds_by_team(jobs, cost: CostModel | None = None) -> list[tuple[str, float]]:
    """Estimated seconds on one thread of ``jobs`` (tools.sweep.Job) per environment and team
    ('E4/36'), most first: where a long plan's time goes."""
    by: dict[str, float] = {}
    for j in jobs:
        name = f"{j.setup.env}/{j.setup.robots}"
        by[name] = by.get(name, 0.0) + estimate_seconds(j.setup, cost)
    return sorted(by.items(), key=lambda kv: -kv[1])


def make_plan(mode: str = "quick", seeds: int | None = None, steps: int | None = None) -> Plan:
    """The setups of ``mode``: 'quick' (~30 min on 2 cores), 'full' (the paper's 100 seeds), 'tiny' (tests)."""
    finite_q12 = ("0", "1", "2", "3", "4", "6", "8", "9", "10", "11", "12", "13", "14", "16", "20")
    if mode == "full":
        spec = [("E1", 3, CODES, R_ALL + ["inf", "iaca"], 100), ("E1x2", 3, CODES, R_ALL + ["inf", "iaca"], 100),
                ("E4", 12, CODES, R_ALL + ["iaca"], 100), ("E4", 36, ("552",), R_ALL + ["iaca"], 100)]
    elif mode == "quick":
        spec = [("E1", 3, CODES, R_ALL + ["inf", "iaca"], 20), ("E1x2", 3, CODES, R_ALL + ["inf", "iaca"], 20),
                ("E4", 12, CODES, list(finite_q12) + ["iaca"], 10),
                ("E4", 36, ("552",), ["0", "3", "6", "7", "8", "9", "10", "11", "13", "iaca"], 6)]
    elif mode == "tiny":
        spec = [("E1", 3, ("222", "552"), ["0", "6", "inf", "iaca"], 2), ("E1x2", 3, ("552",), ["0", "9", "iaca"], 2),
                ("E4", 12, ("552",), ["0", "6", "13", "iaca"], 2), ("E4", 36, ("552",), ["0", "9", "iaca"], 2)]
        steps = steps or 300
    else:
        raise ValueError(f"unknown mode {mode!r}")
    groups = []
    for env, robots, codes, radii, n in spec:
        n = seeds or n
        for c in codes:
            groups.append(Group(env, robots, c, tuple(radii), tuple(range(1, n + 1)), steps))
    plan = Plan(mode, groups, steps)
    for s, sd in study_degradation.mass_runs(study_degradation.budget_for(mode, steps)):  # section (iii)
        plan._seeds[s] = tuple(sorted(set(plan._seeds.get(s, ())) | set(range(1, seeds + 1) if seeds else sd)))
    if mode == "tiny":
        plan.trail_steps = 300
        plan.swarm_duration = 5.0
    for c in study_fidelity.CASES:  # the mass side of the cross-engine table
        plan.add(c.mass_setup(plan.fidelity.steps), plan.fidelity.mass_seeds)
    for s in study_scale.mass_setups(plan.scale):
        plan.add(s, plan.scale.seeds)
    return plan
