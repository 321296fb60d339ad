"""Report section: what walls and path loss do to PheroCom (issue 22, the radio models of agent/radio.py).

Points, each a mass run of the lockstep engine over several seeds with the wire's byte count
(world/vibit_bytes.py, 1 dissemination in ``BYTES_EVERY``):

* strategies 222, 555 and 552 on E1-E4 (the environment's robots; r_t 6 on the 20x30 maps, 13 on
  E4: the paper's headline radii) under the radio models ``disc`` (the paper's), ``los`` and
  ``multiwall`` (defaults), for the full window and for ViBIT 'sync';
* a small radius search: for every strategy under ``los`` and ``multiwall`` (full window), the
  radii of ``SEARCH`` in turn until the task-points are back to the disc's at the headline radius
  (not below it by more than two standard errors of the difference).

What the section reports: task-points, aggregations, bytes per dissemination and the share of
frames the radio lost per point (a table, a PNG, a CSV); per environment and rule, the strategies'
order under each model against the disc's and, where the paper published it (E1, E4), against the
paper's, as Kendall's tau; and the radius at which each strategy recovers. Rows are cached in
``radio_study.csv`` (a point already there is not run again), so a second call only draws.

``pherocom study radio --out DIR [--full]`` runs it alone; ``reproduce --quick/--full`` includes it.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path

import numpy as np

from pherocom.agent.vibit_rule import VibitRule
from pherocom.world import reference
from pherocom.world.mass import MassConfig, run_many
from pherocom.world.stats import spread

from .progress import Progress

ENVS = ("E1", "E2", "E3", "E4")
CODES = ("222", "555", "552")
RADIOS = ("disc", "los", "multiwall")
RULES = ("full", "sync")
HEADLINE = {"E1": 6, "E2": 6, "E3": 6, "E4": 13}
BYTES_EVERY = 64
FIELDS = ("env", "robots", "strategies", "radius", "steps", "radio", "vibit", "seed", "task_points", "aggregations",
          "cells_received", "bytes_per_dissemination", "dropped_radio")
ROBOT_STEP_S = {"full": 2.5e-6, "sync": 5e-6}  # one loaded core of the 2-core box, E4 r_t 13 with the byte count


@dataclass(frozen=True)
class Budget:
    seeds: dict[str, int]  # per environment
    search: dict[str, tuple[int, ...]]  # radii tried in turn, per environment
    steps: int | None = None  # None: the environment's


MODES = {
    "quick": Budget({"E1": 10, "E2": 10, "E3": 10, "E4": 5}, {"E1": (8, 10, 13, 20), "E2": (8, 10, 13, 20),
                                                              "E3": (8, 10, 13, 20), "E4": (16, 20)}),
    "full": Budget({"E1": 50, "E2": 50, "E3": 50, "E4": 20}, {e: (7, 8, 9, 10, 12, 14, 17, 20) for e in ENVS[:3]}
                   | {"E4": (14, 15, 16, 18, 20)}),
    "tiny": Budget({e: 2 for e in ENVS}, {e: (HEADLINE[e] + 2,) for e in ENVS}, steps=300),
}


@dataclass(frozen=True)
class Point:
    env: str
    code: str
    radio: str
    rule: str
    radius: int

    def config(self, seeds: tuple[int, ...], steps: int | None) -> MassConfig:
        return MassConfig.of(env=self.env, strategies=self.code, radius=self.radius, steps=steps, seeds=seeds,
                             vibit=VibitRule(self.rule), radio=self.radio, bytes_every=BYTES_EVERY)


def _key(row: dict) -> tuple:
    return row["env"], row["strategies"], row["radio"], row["vibit"], int(row["radius"])


def main_points() -> list[Point]:
    return [Point(e, c, r, v, HEADLINE[e]) for e in ENVS for c in CODES for r in RADIOS for v in RULES]


class Runs:
    """The section's rows: those of the CSV, and runs of the points still missing (appended as they end)."""

    def __init__(self, path: Path, budget: Budget, workers: int | None = None, log: Callable[[str], None] = print):
        self.path, self.budget, self.workers, self.log = path, budget, workers, log
        if path.exists() and path.open().readline().strip().split(",") != list(FIELDS):
            path.rename(path.with_suffix(".before.csv"))  # another layout: kept aside
        self.rows = list(csv.DictReader(path.open())) if path.exists() else []

    def seeds(self, env: str) -> tuple[int, ...]:
        return tuple(range(1, self.budget.seeds[env] + 1))

    def missing(self, p: Point) -> tuple[int, ...]:
        have = {int(r["seed"]) for r in self.rows if _key(r) == (p.env, p.code, p.radio, p.rule, p.radius)}
        return tuple(s for s in self.seeds(p.env) if s not in have)

    def run(self, pts: list[Point], bar: Progress | None = None) -> None:
        new = not self.path.exists()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a", newline="") as f:
            w = csv.DictWriter(f, FIELDS)
            if new:
                w.writeheader()
            for p in pts:
                todo = self.missing(p)
                if not todo:
                    continue
                cfg = p.config(todo, self.budget.steps)
                for r in run_many(cfg, self.workers, on_result=(lambda _r: bar.advance()) if bar else None):
                    row = _row(p, cfg, r)
                    w.writerow(row)
                    f.flush()
                    self.rows.append({k: str(v) for k, v in row.items()})

    def stats(self) -> dict[tuple, dict]:
        return aggregate(self.rows)


def _row(p: Point, cfg: MassConfig, r) -> dict:
    return {"env": p.env, "robots": cfg.n_robots, "strategies": p.code, "radius": p.radius, "steps": cfg.n_steps,
            "radio": p.radio, "vibit": p.rule, "seed": r.seed, "task_points": r.task_points,
            "aggregations": int(r.aggregations.sum()), "cells_received": int(r.cells_received.sum()),
            "bytes_per_dissemination": (r.vibit or {}).get("bytes_per_dissemination"),
            "dropped_radio": 0 if r.radio_lost is None else int(r.radio_lost.sum())}


def aggregate(rows: list[dict]) -> dict[tuple, dict]:
    """Per point: runs, task-points mean/se, aggregations, bytes per dissemination, radio-lost share."""
    return {k: _point_stats([r for r in rows if _key(r) == k]) for k in sorted({_key(r) for r in rows})}


def _point_stats(rs: list[dict]) -> dict:
    col = {name: np.array([float(r[name]) for r in rs]) for name in ("task_points", "aggregations", "dropped_radio")}
    tp, ag, lost = col["task_points"], col["aggregations"], col["dropped_radio"]
    by = [float(r["bytes_per_dissemination"]) for r in rs if r["bytes_per_dissemination"] not in ("", "None")]
    t = spread(tp)
    return {"n": len(rs), "tp": t.mean, "se": t.se,
            "aggs": float(ag.mean()), "bytes": float(np.mean(by)) if by else math.nan,
            "lost_share": float(lost.sum() / max(1.0, lost.sum() + ag.sum()))}


def recovered(a: dict, ref: dict) -> bool:
    """Back to the disc's task-points: not below them by more than two SE of the difference."""
    return a["tp"] >= ref["tp"] - 2.0 * math.hypot(a["se"], ref["se"])


def search(runs: Runs, bar: Progress | None = None) -> dict[tuple, int | None]:
    """(env, code, radio) -> the first radius (headline first, then ``SEARCH``) where the full window
    under that radio recovers the disc's headline task-points; None if none of them does."""
    out: dict[tuple, int | None] = {}
    for e in ENVS:
        for c in CODES:
            ref = runs.stats()[(e, c, "disc", "full", HEADLINE[e])]
            for radio in RADIOS[1:]:
                out[(e, c, radio)] = None
                for rad in (HEADLINE[e], *runs.budget.search[e]):
                    p = Point(e, c, radio, "full", rad)
                    runs.run([p], bar)
                    if recovered(runs.stats()[_key({"env": e, "strategies": c, "radio": radio, "vibit": "full",
                                                    "radius": rad})], ref):
                        out[(e, c, radio)] = rad
                        break
    return out


def kendall_tau(a: list[float], b: list[float]) -> float:
    """Kendall's tau-b of two scorings of the same items (ties allowed; NaN when one is all ties).

    >>> kendall_tau([3, 2, 1], [30, 20, 10]), kendall_tau([3, 2, 1], [1, 2, 3]), kendall_tau([2, 2, 1], [2, 2, 1])
    (1.0, -1.0, 1.0)
    """
    pairs = list(combinations(range(len(a)), 2))
    sa = [np.sign(a[i] - a[j]) for i, j in pairs]
    sb = [np.sign(b[i] - b[j]) for i, j in pairs]
    den = math.sqrt(sum(x != 0 for x in sa) * sum(y != 0 for y in sb))
    return float(sum(x * y for x, y in zip(sa, sb)) / den) if den else math.nan


def rankings(agg: dict[tuple, dict]) -> list[dict]:
    """Per environment, rule and radio: the codes' order by task-points, tau against the disc's
    (same rule) and against the paper's published means at the headline radius (E1, E4)."""
    out = []
    for e in ENVS:
        robots = 12 if e == "E4" else 3
        paper = [reference.lookup(e, robots, c, HEADLINE[e]) for c in CODES]
        for v in RULES:
            disc = [agg[(e, c, "disc", v, HEADLINE[e])]["tp"] for c in CODES]
            for radio in RADIOS:
                tp = [agg[(e, c, radio, v, HEADLINE[e])]["tp"] for c in CODES]
                out.append({"env": e, "rule": v, "radio": radio,
                            "order": " > ".join(c for _, c in sorted(zip(tp, CODES), reverse=True)),
                            "tau_disc": kendall_tau(tp, disc),
                            "tau_paper": kendall_tau(tp, [p.task_points_mean for p in paper]) if all(paper) else None})
    return out


def estimate_seconds(mode: str, workers: int = 2, cost: dict[tuple[str, str], float] | None = None) -> float:
    """Wall seconds of the section's runs (the reproduce plan line): the main points and, at worst,
    every radius of the search (larger windows merge more: cost grows with (r / r_headline)^2).
    ``cost``: seconds per robot-step of each (rule, radio) at E4 r_t 13 measured now
    (tools/report/rule_timing.py), else the constants (the same for every radio)."""
    per = cost or {(v, r): ROBOT_STEP_S[v] for v in RULES for r in RADIOS}
    b = MODES[mode]
    total = 0.0
    for e in ENVS:
        c = MassConfig.of(env=e, steps=b.steps)
        base = c.n_steps * c.n_robots * b.seeds[e]
        total += base * len(CODES) * sum(per[(v, r)] for v in RULES for r in RADIOS)
        searched = per[("full", "los")] + per[("full", "multiwall")]
        total += base * len(CODES) * searched * sum((r / HEADLINE[e]) ** 2 for r in b.search[e])
    return total / max(1, workers)


def measure(out: Path, mode: str, workers: int | None = None, log: Callable[[str], None] = print,
            progress: bool = True) -> tuple[dict, dict]:
    """Run what is missing of ``mode`` into OUT/radio_study.csv; (statistics per point, recovery radii)."""
    b = MODES[mode]
    runs = Runs(out / "radio_study.csv", b, workers, log)
    pts = main_points()
    total = sum(len(runs.missing(p)) for p in pts) + sum(b.seeds[e] * len(CODES) * 2 * len(b.search[e]) for e in ENVS)
    with Progress(total, "study radio", enabled=None if progress else False) as bar:
        runs.run(pts, bar)
        radii = search(runs, bar)
    return runs.stats(), radii


def figure(agg: dict[tuple, dict], path: Path) -> Path:
    """Task-points (mean +- SE) per strategy, one bar per radio model; environments across, rules down."""
    from .plots import _finish, _plt

    plt = _plt()
    fig, axes = plt.subplots(len(RULES), len(ENVS), figsize=(12, 5.6), squeeze=False)
    colours = {"disc": "tab:blue", "los": "tab:orange", "multiwall": "tab:red"}
    x = np.arange(len(CODES))
    for i, v in enumerate(RULES):
        for j, e in enumerate(ENVS):
            ax = axes[i][j]
            for k, radio in enumerate(RADIOS):
                a = [agg.get((e, c, radio, v, HEADLINE[e])) for c in CODES]
                ax.bar(x + (k - 1) * 0.27, [p["tp"] if p else 0 for p in a], 0.27, yerr=[p["se"] if p else 0 for p in a],
                       color=colours[radio], capsize=2, label=radio)
            ax.set_xticks(x, CODES)
            ax.set_title(f"{e}, r_t {HEADLINE[e]}, {v} window" if v == "full" else f"{e}, r_t {HEADLINE[e]}, sync",
                         fontsize=9)
            ax.grid(axis="y", alpha=0.3)
            if j == 0:
                ax.set_ylabel("task-points per run")
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Radio models: task-points per strategy (mean ± SE)", fontsize=10)
    return _finish(fig, path, dpi=100)


def write_csv(agg: dict[tuple, dict], radii: dict[tuple, int | None], path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["env", "strategies", "radio", "vibit", "radius", "runs", "task_points_mean", "task_points_se",
                    "aggregations_mean", "bytes_per_dissemination", "radio_lost_share", "recovery_radius"])
        for k, a in sorted(agg.items()):
            rec = radii.get((k[0], k[1], k[2]), "") if k[3] == "full" and k[4] == HEADLINE[k[0]] else ""
            w.writerow([*k, a["n"], round(a["tp"], 3), round(a["se"], 3), round(a["aggs"], 1),
                        "" if math.isnan(a["bytes"]) else round(a["bytes"], 1), round(a["lost_share"], 4),
                        "none" if rec is None else rec])


def table(agg: dict[tuple, dict]) -> list[str]:
    lines = ["| env | strategies | radio | rule | task-points | vs disc | aggregations | bytes / dissemination | "
             "radio-lost |", "|---|---|---|---|---:|---:|---:|---:|---:|"]
    for e in ENVS:
        for c in CODES:
            for v in RULES:
                ref = agg.get((e, c, "disc", v, HEADLINE[e]))
                for radio in RADIOS:
                    a = agg.get((e, c, radio, v, HEADLINE[e]))
                    if a is None or ref is None:
                        continue
                    lines.append(f"| {e} | {c} | {radio} | {v} | {a['tp']:.2f} ± {a['se']:.2f} | "
                                 f"{a['tp'] - ref['tp']:+.2f} | {a['aggs']:,.0f} | {a['bytes']:.0f} | "
                                 f"{a['lost_share']:.1%} |")
    return lines


def rank_table(rows: list[dict]) -> list[str]:
    lines = ["| env | rule | radio | order by task-points | tau vs disc | tau vs paper |", "|---|---|---|---|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['env']} | {r['rule']} | {r['radio']} | {r['order']} | {_tau(r['tau_disc'])} | "
                     f"{_tau(r['tau_paper'])} |")
    return lines


def _tau(v: float | None) -> str:
    return "–" if v is None or math.isnan(v) else f"{v:+.2f}"


def radius_table(radii: dict[tuple, int | None], mode: str) -> list[str]:
    lines = ["| env (r_t) | strategies | los | multiwall |", "|---|---|---:|---:|"]
    for e in ENVS:
        for c in CODES:
            cell = [("none up to " + str(MODES[mode].search[e][-1])) if radii.get((e, c, r)) is None
                    else str(radii[(e, c, r)]) for r in RADIOS[1:]]
            lines.append(f"| {e} ({HEADLINE[e]}) | {c} | {cell[0]} | {cell[1]} |")
    return lines


def survival(rows: list[dict]) -> list[str]:
    """One line per radio model: how much of the disc's (and the paper's) order of strategies survives."""
    out = []
    for radio in RADIOS[1:]:
        sub = [r for r in rows if r["radio"] == radio]
        same_top = sum(r["order"].split(" > ")[0] == d["order"].split(" > ")[0] for r in sub for d in rows
                       if d["radio"] == "disc" and (d["env"], d["rule"]) == (r["env"], r["rule"]))
        taus = [r["tau_disc"] for r in sub if not math.isnan(r["tau_disc"])]
        paper = [r["tau_paper"] for r in sub if r["tau_paper"] is not None and not math.isnan(r["tau_paper"])]
        out.append(f"- **{radio}**: mean Kendall tau against the disc's order {_tau(float(np.mean(taus)) if taus else None)} "
                   f"over {len(taus)} (environment, rule) pairs; the disc's best strategy stays best in {same_top} of "
                   f"{len(sub)}" + (f"; against the paper's published order (E1, E4) mean tau {np.mean(paper):+.2f}"
                                    if paper else "") + ".")
    return out


def write_section(out: Path, mode: str, workers: int | None = None, log: Callable[[str], None] = print,
                  progress: bool = True, rel: str = "radio") -> list[str]:
    """Run what is missing, draw the figure and CSV into ``out``; returns the report's markdown lines,
    whose links reach ``out`` as ``rel`` (the folder seen from the markdown file)."""
    out.mkdir(parents=True, exist_ok=True)
    agg, radii = measure(out, mode, workers, log, progress)
    png = figure(agg, out / "radio_study.png")
    write_csv(agg, radii, out / "radio_points.csv")
    ranks = rankings(agg)
    b = MODES[mode]
    seeds = ", ".join(f"{e} {n}" for e, n in b.seeds.items())
    return ["## Walls and path loss: the radio models (issue 22)", "",
            "The paper's radio is a disc: every robot within r_t hears, through walls. `los` also needs the straight "
            "line between the two robots' cells to cross no wall cell; `multiwall` (defaults: exponent 2, 6.9 dB per "
            "wall, no shadowing) loses a frame with the probability its SNR gives a frame of its length, calibrated "
            "so that a full window at distance r_t in free space arrives half the time (agent/radio.py; "
            "docs/radio.md). Mass runs at the headline radii (r_t 6 on E1-E3, 13 on E4), the environments' robots, "
            f"seeds per point: {seeds}; bytes: the wire's encoder on 1 dissemination in {BYTES_EVERY} (signed "
            "frames). 'radio-lost': the share of frames in range, fresh and not otherwise lost that the radio "
            f"model lost. Rows: [radio_study.csv]({rel}/radio_study.csv), points: "
            f"[radio_points.csv]({rel}/radio_points.csv).", "",
            f"![task-points per strategy and radio model]({rel}/{png.name})", "", *table(agg), "",
            "### How much of the ranking survives", "",
            "Kendall's tau between the strategies' order by task-points under each model and the disc's (same "
            "rule), and the paper's published means at the same radius (E1, E4); tau-b: +1 the same order, -1 "
            "reversed, ties count as neither.", "",
            *rank_table(ranks), "", *survival(ranks), "",
            "### The radius that buys the disc's task-points back", "",
            "The full window's task-points under each model at the headline radius, then at larger radii in turn, "
            "until they are within two standard errors of the disc's at the headline radius (under multiwall a "
            "larger r_t is also a stronger transmitter: the calibration moves with it).", "",
            *radius_table(radii, mode), ""]


def run_command(args, log: Callable[[str], None]) -> int:
    """``pherocom study radio``: the section alone, into OUT/STUDY.md."""
    from pherocom.agent.errors import UsageError

    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    out = Path(args.out)
    mode = "full" if args.full else "tiny" if getattr(args, "tiny", False) else "quick"
    log(f"pherocom study radio: {mode} mode, about {estimate_seconds(mode) / 60:.0f} min of runs on 2 cores "
        "when none is cached (rows already in the CSV are not run again)")
    md = write_section(out / "radio", mode, args.workers, log, progress=not args.no_progress)
    path = out / "STUDY.md"
    path.write_text("\n".join(md) + "\n")
    log(f"pherocom study: wrote {path}")
    return 0
