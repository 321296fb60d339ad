"""The numbers the report's own sections read: each figure-6 group with our stored statistics and
the paper's rows, the IACA-DI reach rule, and the draft that carries them.

"Reaches IACA-DI" (the paper reads it off its charts): the smallest finite r_t whose mean
task-points is >= the IACA-DI mean minus one standard error of the IACA-DI mean (SE = sd /
sqrt(runs)). We compute it on our runs (against our IACA-DI), on the paper's data (against the
paper's IACA-DI column, with its 100-run SE, and with the SE it would have at our number of
seeds), and quote the paper's own reading.

>>> reach_radius({0: 10.0, 1: 11.5, 2: 12.0}, iaca_mean=12.0, iaca_se=0.5)
1
>>> reach_radius({0: 10.0}, 12.0, 0.5) is None
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pherocom.world import reference
from pherocom.world.maps import load_env

from ..store import ResultStore
from ..sweep import setup_stats
from .draft import Draft
from .plan import R_ALL, Group, Plan


def reach_radius(means: dict[int, float], iaca_mean: float, iaca_se: float) -> int | None:
    """Smallest finite radius whose mean task-points >= iaca_mean - iaca_se (None: never)."""
    for r in sorted(means):
        if means[r] >= iaca_mean - iaca_se:
            return r
    return None


def z_score(a: float, sa: float, b: float, sb: float) -> float:
    d = math.hypot(sa, sb)
    return (a - b) / d if d > 0 else (0.0 if a == b else math.copysign(math.inf, a - b))


def iaca_equivalent_comm(robots: int, steps: int, shape: tuple[int, int]) -> tuple[float, float]:
    """Aggregations and cells of unlimited-range whole-map gossip in the lockstep engine.

    Each step a robot accepts another's latest message unless it already took
    that one in the previous step, which happens when the sender moved before
    it then and after it now (probability 1/4): 0.75 * N (N-1) per step.
    """
    aggs = 0.75 * robots * (robots - 1) * steps
    return aggs, aggs * shape[0] * shape[1]


@dataclass
class GroupData:
    group: Group
    ours: dict[str, dict]  # radius -> stats (n, mean, sd, se, *_mean)
    ref: dict[str, reference.ReferenceRow]  # radius -> paper row ('iaca' included)

    def finite(self, d: dict) -> dict[int, float]:
        return {int(r): v for r, v in d.items() if r.isdigit()}

    @property
    def our_iaca(self) -> dict | None:
        return self.ours.get("iaca")

    @property
    def our_inf(self) -> dict | None:
        return self.ours.get("inf")

    @property
    def n_seeds(self) -> int:
        return max((v["n"] for v in self.ours.values()), default=0)

    def our_reach(self) -> int | None:
        ia = self.our_iaca
        if not ia:
            return None
        return reach_radius({r: v["mean"] for r, v in self.finite(self.ours).items()}, ia["mean"], ia["se"])

    def ref_reach(self, n: int | None = None) -> int | None:
        ia = self.ref.get("iaca")
        if not ia:
            return None
        se = ia.task_points_se if n is None else ia.task_points_sd / math.sqrt(max(1, n))
        return reach_radius({r: v.task_points_mean for r, v in self.finite(self.ref).items()},
                            ia.task_points_mean, se)

    def iaca_comm(self) -> tuple[float, float, str]:
        """Our IACA-DI-equivalent (aggregations, cells): measured at r_t = inf if run, else the formula."""
        inf = self.our_inf
        if inf and inf["aggregations_mean"] > 0:
            return inf["aggregations_mean"], inf["cells_received_mean"], "measured (r_t = inf)"
        s = self.group.setup(self.group.radii[0])
        a, c = iaca_equivalent_comm(s.robots, s.steps, load_env(s.env).shape)
        return a, c, "0.75 N(N-1) T formula"


def collect(plan: Plan, store: ResultStore) -> list[GroupData]:
    keys = [s.key for s in plan.setups]
    st = setup_stats(store, keys)
    out = []
    for g in plan.groups:
        ours = {r: st[g.setup(r).key] for r in g.radii if g.setup(r).key in st}
        ref = {}
        if plan.steps is None:  # the paper's numbers only compare with the paper's steps
            for r in R_ALL + ["iaca"]:
                row = reference.lookup(g.env, g.robots, g.code, r if r != "iaca" else None, iaca=(r == "iaca"))
                if row is not None:
                    ref[r] = row
        out.append(GroupData(g, ours, ref))
    return out


@dataclass(kw_only=True)
class ReportDraft(Draft):
    """REPORT.md's draft: the plan and its groups' numbers besides what every section shares."""

    plan: Plan
    gds: list[GroupData]

    @property
    def configs(self) -> dict[tuple[str, int], list[GroupData]]:
        """The groups of each (env, robots), in plan order: one figure 6 and 7 each."""
        out: dict[tuple[str, int], list[GroupData]] = {}
        for gd in self.gds:
            out.setdefault(gd.group.config, []).append(gd)
        return out
