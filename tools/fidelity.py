"""Our mass engine against the paper's published numbers, row by row.

Agreement rule (issue 2): |mean - reference| within ``z`` standard errors of
the difference, sqrt(sd_ours^2 / n + sd_ref^2 / 100); accepted aggregations
and cells received within 5 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pherocom.agent.radius import Radius
from pherocom.world.mass import MassConfig, run_many
from pherocom.world.reference import lookup
from pherocom.world.stats import spread

E1_CASES = tuple((("E1", 3, code, r, False)) for code in ("222", "555", "552") for r in (0, 3, 6, None)) + tuple(
    ("E1", 3, code, None, True) for code in ("222", "555", "552"))
E4_CASES = tuple(("E4", 12, "552", r, False) for r in (0, 6, 13))


@dataclass(frozen=True)
class FidelityRow:
    setup: str
    seeds: int
    ours_mean: float
    ours_sd: float
    ref_mean: float
    ref_sd: float
    z: float  # (ours - ref) / se of the difference
    aggs_ratio: float | None  # ours / paper, None when not comparable
    cells_ratio: float | None

    def ok(self, z_max: float = 3.5, rel: float = 0.05) -> bool:
        ratios_ok = all(r is None or abs(r - 1) <= rel for r in (self.aggs_ratio, self.cells_ratio))
        return abs(self.z) <= z_max and ratios_ok

    def line(self) -> str:
        f = lambda r: "   -  " if r is None else f"{r:6.3f}"
        return (f"{self.setup:22s} {self.ours_mean:7.2f} ±{self.ours_sd:5.2f}   {self.ref_mean:7.2f} ±{self.ref_sd:5.2f}"
                f"   {self.z:+5.2f}   {f(self.aggs_ratio)}  {f(self.cells_ratio)}  {'ok' if self.ok() else 'DIFFERS'}")


HEADER = (f"{'setup':22s} {'ours (sd)':>15s}   {'paper (sd)':>15s}   {'z':>5s}   {'aggs':>6s}  {'cells':>6s}\n"
          + "-" * 86)


def label(env: str, robots: int, code: str, radius: int | None, iaca: bool) -> str:
    return f"{env}/{robots}/{code}/r={Radius.IACA if iaca else Radius(radius)}"


def compare(env: str, robots: int, code: str, radius: int | None, iaca: bool, seeds: tuple[int, ...]) -> FidelityRow:
    ref = lookup(env, robots, code, radius, iaca)
    if ref is None:
        raise KeyError(f"no reference row for {label(env, robots, code, radius, iaca)}")
    cfg = MassConfig.of(env=env, robots=robots, strategies=code, radius=radius, iaca=iaca, seeds=seeds)
    res = list(run_many(cfg))
    n = len(res)
    tp = spread(r.task_points for r in res)
    mean, sd = tp.mean, tp.sd
    se = math.sqrt(sd**2 / n + ref.task_points_sd**2 / ref.runs)

    def ratio(ours: float, theirs: float) -> float | None:
        if iaca:  # our centralised map exchanges no messages: nothing to compare
            return None
        return 1.0 if theirs == 0 and ours == 0 else (ours / theirs if theirs else math.inf)

    aggs = sum(int(r.aggregations.sum()) for r in res) / n
    cells = sum(int(r.cells_received.sum()) for r in res) / n
    return FidelityRow(label(env, robots, code, radius, iaca), n, mean, sd, ref.task_points_mean,
                       ref.task_points_sd, (mean - ref.task_points_mean) / se,
                       ratio(aggs, ref.aggregations_mean), ratio(cells, ref.cells_received_mean))


def add_fidelity_commands(sub) -> None:
    p = sub.add_parser("fidelity", help="print our mass results beside the paper's",
                       description="Run the issue-2 fidelity table: ours vs the paper per setup.")
    p.add_argument("--seeds", type=int, default=30, help="seeds per setup (default %(default)s)")
    p.add_argument("--e4", action="store_true", help="also the E4 / 12 robots rows (a few minutes)")
    p.set_defaults(func=cmd_fidelity)


def cmd_fidelity(args) -> int:
    """Exit status 1 when any row differs beyond the agreement rule."""
    from pherocom.agent.errors import UsageError

    if args.seeds < 2:
        raise UsageError(f"--seeds must be >= 2 to estimate a spread, got {args.seeds}")
    seeds = tuple(range(1, args.seeds + 1))
    print(HEADER)
    bad = 0
    for case in E1_CASES + (E4_CASES if args.e4 else ()):
        row = compare(*case, seeds)
        bad += not row.ok()
        print(row.line(), flush=True)
    return 1 if bad else 0
