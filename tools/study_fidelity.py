"""Cross-engine fidelity: the swarm emulation against the mass engine, on a perfect network.

Both engines run one model (agent/); they differ in who owns the clock and how messages travel.
On a network with no loss and no latency, a swarm run of ``steps`` FSM steps per robot
(``pherocom swarm --steps N``) must score what the lockstep engine scores in ``steps`` global
steps, within the noise: |swarm mean - mass mean| <= 3.5 SE, SE = sqrt(SE_swarm^2 + SE_mass^2),
each SE from the spread of its own seeds.

The swarm's task-points are those scored up to the moment the **last** robot made its N-th step
(``steps_budget.task_points_at_last``): each robot stops at N, so then every robot has made
exactly N steps, N x robots robot-steps, the mass engine's work in N global steps. (Up to the
first robot's moment the others have made fewer: less work, fewer task-points.)

What differs by design, and is reported beside the table: robots move continuously and block
each other (a blocked step ends where the disc stands; the lockstep engine never blocks), a disc
cannot step onto a cell another disc stands on (the paper's rule lets robots swap cells: the
``exclusive cells`` column runs the lockstep engine with the swarm's rule), and robots are not
synchronised (clock rates +/- 5 %, random start delays), so which messages a robot has when it
decides differs from the lockstep order. The check runs robots with no think time (a target goes
out as the robot decides, as a claim does in the model); the swarm's default of 0.05 simulated s
made no measurable difference (``--think 0.05``; README).

    pherocom study fidelity --env E1 --out runs/fidelity          # 2 setups x 10 seeds, ~40 min on 2 cores
    pherocom study fidelity --env E1 --seeds 3 --steps 2000 --out runs/fid-quick   # ~3 min

>>> c = CASES[0]
>>> c.label, c.slug, c.mass_setup(2000).key
('E1/3/552/r_t 6', 'E1_3_552_r6', 'E1_3_552_r6_T2000')
>>> budget_task_points({"robots_total": 3, "steps_budget": {"steps": 10, "robots_reached": 3,
...                     "task_points_at_last": 7}, "task_points": 7, "per_robot": []}, 10)
7
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .sweep import Setup, make_setup, stats

# a swarm run's wall seconds: start-up (fork server, zenoh, readiness) + steps of SIM_S_PER_STEP
# simulated seconds plus the think time each (E1: a cell of 0.1 m at 0.12 m/s, diagonals, blocked
# steps; measured 1.26-1.82 with think 0 over 20 runs, 2.0-2.2 with 0.05), at the speed-up the world
# keeps (249-289 of 300 at load 2-4, about 190 with two runs at once on the loaded box); reproduce
# --quick's 2,000-step runs took 13-24 s each at load 2-3
SWARM_START_S = 6.0
SIM_S_PER_STEP = 1.6
KEPT_SPEEDUP = 250.0
Z_MAX = 3.5


@dataclass(frozen=True)
class Case:
    env: str
    robots: int
    code: str
    radius: int

    @property
    def label(self) -> str:
        return f"{self.env}/{self.robots}/{self.code}/r_t {self.radius}"

    @property
    def slug(self) -> str:
        return f"{self.env}_{self.robots}_{self.code}_r{self.radius}"

    def mass_setup(self, steps: int) -> Setup:
        return make_setup(self.env, self.robots, self.code, str(self.radius), steps)


CASES = (Case("E1", 3, "552", 6), Case("E1", 3, "222", 0))


@dataclass(frozen=True)
class Budget:
    """How much of it to run: FSM steps per robot, swarm and mass seeds, the swarm's speed-up, and
    the robots' think time (0: a robot's target goes out as it decides, as a claim does in the model)."""

    steps: int = 10_000
    swarm_seeds: tuple[int, ...] = tuple(range(1, 11))
    mass_seeds: tuple[int, ...] = tuple(range(1, 101))
    speedup: float = 300.0
    think: float = 0.0


MODES = {"full": Budget(), "quick": Budget(2_000, (1, 2, 3), tuple(range(1, 41))),
         "tiny": Budget(150, (), (1, 2))}  # tests: no swarm run (tests/test_swarm_fidelity.py runs them)


def swarm_spec(case: Case, seed: int, b: Budget, out: Path):
    """A perfect network (no loss, no latency), the budget's think time, the emulation's defaults
    otherwise (clock rates +/- 5 %, start delays), a step budget."""
    from pherocom.agent.radius import Radius
    from pherocom.world.specs import Emulation, Network, Scenario, SwarmSpec

    return SwarmSpec(Scenario(env=case.env, robots=case.robots, strategies=case.code, radius=Radius(case.radius),
                              seed=seed), Emulation(speedup=b.speedup, think=b.think), Network(),
                     duration=0.0, steps=b.steps, out=str(out)).validate()


def run_dir(work: Path, case: Case, seed: int, b: Budget) -> Path:
    """One swarm run's folder (the think time is in the name only when it is not the check's 0)."""
    return work / (f"swarm_{case.slug}_T{b.steps}_s{seed}" + (f"_think{b.think:g}" if b.think else ""))


def per_run(summaries, name: str) -> list:
    """Metric ``name`` run by run from the one ``metrics`` block (world/metrics.py) both engines'
    summaries carry: a mass summary gives one value per seed, a swarm's summary.json one. A swarm
    summary written before that block existed gives its top-level ``task_points``.

    >>> mass = {"metrics": {"task_points": {"n": 2, "mean": 8.0, "per_seed": [7, 9]}}}
    >>> per_run([mass, {"metrics": {"task_points": {"n": 1, "per_seed": [5]}}}, {"task_points": 4}], "task_points")
    [7, 9, 5, 4]
    """
    return [v for s in summaries for v in (s["metrics"][name]["per_seed"] if "metrics" in s else [s[name]])]


def budget_task_points(summary: dict, steps: int) -> int | None:
    """Task-points when the last robot made its ``steps``-th step; None if some robot did not."""
    b = summary.get("steps_budget") or {}
    if b.get("steps") != steps:
        return None
    if b.get("robots_reached") == summary.get("robots_total"):
        return b.get("task_points_at_last")
    per = summary.get("per_robot") or []
    if per and len(per) == summary.get("robots_total") and all(p.get("steps") == steps for p in per):
        # every robot's own count reached the budget (the world missed a refused step, as before it counted
        # them): nothing moved after the last robot stopped, so the final count is the one at its moment
        return per_run([summary], "task_points")[0]
    return None


def _cached(d: Path, case: Case, seed: int, b: Budget) -> dict | None:
    try:
        s = json.loads((d / "summary.json").read_text())
        think = json.loads((d / "config.json").read_text()).get("think")
    except (OSError, ValueError, AttributeError):
        return None
    same = (s.get("env") == case.env and str(s.get("strategies")) == case.code and s.get("seed") == seed
            and str(s.get("radius")) == str(case.radius) and s.get("robots_total") == case.robots
            and think == b.think)
    return s if same and budget_task_points(s, b.steps) is not None else None


SwarmRunner = Callable[[object], dict]


def swarm_runs(case: Case, b: Budget, work: Path, run_swarm: SwarmRunner | None,
               log: Callable[[str], None]) -> list[dict]:
    """The summaries of the swarm seeds (finished runs in ``work`` are reused, the rest run now)."""
    out = []
    for seed in b.swarm_seeds:
        d = run_dir(work, case, seed, b)
        s = _cached(d, case, seed, b)
        if s is None and run_swarm is not None:
            shutil.rmtree(d, ignore_errors=True)
            log(f"pherocom study fidelity: swarm {case.label}, {b.steps} steps per robot, seed {seed} "
                f"(speed-up {b.speedup:g}, think {b.think:g} s)")
            try:
                run_swarm(swarm_spec(case, seed, b, d))
            except Exception as e:  # noqa: BLE001 - one failed run is reported, the others still count
                log(f"pherocom study fidelity: seed {seed} failed: {type(e).__name__}: {str(e)[:200]}")
            s = _cached(d, case, seed, b)
        if s is not None:
            out.append(s)
    return out


@dataclass(frozen=True)
class Row:
    case: Case
    steps: int
    mass: dict  # stats(): n, mean, sd, se
    swarm: dict
    blocked_share: float  # blocked steps / robot-steps in the swarm runs
    speedup_kept: float  # mean effective speed-up of the world
    think: float = 0.0  # the swarm robots' think time, simulated seconds
    mass_x: dict | None = None  # the mass engine with --exclusive-cells (robots keep off others' cells)

    @staticmethod
    def _z(a: dict, b: dict) -> float:
        se = math.hypot(a["se"], b["se"])
        d = b["mean"] - a["mean"]
        return d / se if se > 0 else (0.0 if d == 0 else math.copysign(math.inf, d))

    @property
    def z(self) -> float:
        """The swarm against the paper's lockstep rule."""
        return self._z(self.mass, self.swarm)

    @property
    def z_x(self) -> float | None:
        """The swarm against the lockstep engine with exclusive cells (the swarm's physical rule)."""
        return None if self.mass_x is None else self._z(self.mass_x, self.swarm)

    def ok(self, z_max: float = Z_MAX) -> bool:
        """The check: within ``z_max`` of the lockstep engine run under the swarm's physical rule
        (exclusive cells) when it is there, else of the paper's rule."""
        z = self.z if self.z_x is None else self.z_x
        return self.swarm["n"] >= 2 and abs(z) <= z_max

    def line(self) -> str:
        m, s, x = self.mass, self.swarm, self.mass_x
        xs = f"{x['mean']:7.2f} ± {x['se']:4.2f}" if x else f"{'-':>14s}"
        return (f"{self.case.label:18s} {self.steps:6d} {self.think:5g}  {m['mean']:7.2f} ± {m['se']:4.2f} ({m['n']:3d})  "
                f"{xs}  {s['mean']:7.2f} ± {s['se']:4.2f} ({s['n']:2d})  {self.z:+5.2f}  "
                f"{self.z_x if self.z_x is not None else math.nan:+5.2f}  {100 * self.blocked_share:5.2f}%  "
                f"{'ok' if self.ok() else 'DIFFERS'}")


HEADER = (f"{'setup':18s} {'steps':>6s} {'think':>5s}  {'mass mean ± SE (n)':>20s}  {'exclusive cells':>14s}  "
          f"{'swarm mean ± SE (n)':>19s}  {'z':>5s}  {'z_x':>5s}  {'blocked':>6s}")


def mass_values(case: Case, b: Budget, store=None, exclusive: bool = False) -> list[int]:
    """The mass engine's task-points over the budget's seeds (from ``store`` when it has them all);
    ``exclusive``: with the swarm's physical rule (robots keep off the cells others stand on)."""
    s = case.mass_setup(b.steps)
    if store is not None and not exclusive:
        got = {r["seed"]: r["task_points"] for r in store.runs(s.key)}
        if all(seed in got for seed in b.mass_seeds):
            return [got[seed] for seed in b.mass_seeds]
    from pherocom.world.mass import run_many, summarize

    cfg = replace(s.config(), seeds=b.mass_seeds, exclusive=exclusive)
    return per_run([summarize(cfg, list(run_many(cfg)), 0.0)], "task_points")  # as `pherocom mass --json` gives them


def compare(case: Case, b: Budget, work: Path, run_swarm: SwarmRunner | None, log: Callable[[str], None],
            store=None) -> Row | None:
    """One row of the table; None without any finished swarm run."""
    runs = swarm_runs(case, b, work, run_swarm, log)
    if not runs:
        return None
    tps = [budget_task_points(s, b.steps) for s in runs]
    blocked = sum(p.get("blocked", 0) for s in runs for p in s["per_robot"])
    steps = sum(p.get("steps", 0) for s in runs for p in s["per_robot"])
    kept = [s["world"].get("effective_speedup") or 0.0 for s in runs]
    return Row(case, b.steps, stats(mass_values(case, b, store)), stats(tps), blocked / max(1, steps),
               float(np.mean(kept)), b.think, stats(mass_values(case, b, exclusive=True)))


def swarm_seconds(b: Budget) -> float:
    """Estimated wall seconds of one swarm run of the budget."""
    return SWARM_START_S + b.steps * (SIM_S_PER_STEP + b.think) / min(b.speedup, KEPT_SPEEDUP)


def estimate_seconds(b: Budget, work: Path | None, cases=CASES, swarm: bool = True) -> float:
    """Wall seconds of the section: the swarm runs not yet in ``work`` (the mass runs are the sweep's)."""
    if not swarm:
        return 1.0
    todo = sum(1 for c in cases for seed in b.swarm_seeds
               if work is None or _cached(run_dir(work, c, seed, b), c, seed, b) is None)
    return 2.0 + todo * swarm_seconds(b)


def write_csv(rows: list[Row], path: Path) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["setup", "steps", "think_s", "mass_n", "mass_mean", "mass_sd", "mass_se", "mass_exclusive_mean",
                    "mass_exclusive_se", "swarm_n", "swarm_mean", "swarm_sd", "swarm_se", "z", "z_exclusive",
                    "blocked_share", "world_speedup_kept"])
        for r in rows:
            x = r.mass_x or {"mean": math.nan, "se": math.nan}
            w.writerow([r.case.label, r.steps, f"{r.think:g}", r.mass["n"], f"{r.mass['mean']:.3f}",
                        f"{r.mass['sd']:.3f}", f"{r.mass['se']:.3f}", f"{x['mean']:.3f}", f"{x['se']:.3f}",
                        r.swarm["n"], f"{r.swarm['mean']:.3f}", f"{r.swarm['sd']:.3f}", f"{r.swarm['se']:.3f}",
                        f"{r.z:.3f}", f"{r.z_x if r.z_x is not None else math.nan:.3f}", f"{r.blocked_share:.5f}",
                        f"{r.speedup_kept:.1f}"])
    return path


def figure(rows: list[Row], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(1.8 + 2.2 * len(rows), 3.6))
    x = np.arange(len(rows))
    for dx, key, color, name in ((-0.18, "mass", "tab:blue", "mass engine (paper's rule)"),
                                 (0.0, "mass_x", "tab:green", "mass engine, exclusive cells"),
                                 (0.18, "swarm", "tab:orange", "swarm (pymunk + zenoh)")):
        have = [i for i, r in enumerate(rows) if getattr(r, key)]
        m = [getattr(rows[i], key)["mean"] for i in have]
        e = [getattr(rows[i], key)["se"] for i in have]
        ax.errorbar(x[have] + dx, m, yerr=[3.5 * v for v in e], fmt="o", color=color, capsize=4,
                    label=f"{name}, ±3.5 SE")
    ax.set_xticks(x, [f"{r.case.label}\n{r.steps} steps, think {r.think:g} s, z={r.z:+.2f}" for r in rows],
                  fontsize=8)
    ax.set_ylabel("task-points")
    ax.set_xlim(-0.6, len(rows) - 0.4)
    ax.legend(fontsize=7)
    ax.set_title("cross-engine fidelity on a perfect network", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def table(rows: list[Row]) -> list[str]:
    out = ["| setup | steps per robot | think (s) | mass mean ± SE (runs) | mass, exclusive cells | "
           "swarm mean ± SE (runs) | z | z vs exclusive | blocked steps | world speed-up kept |",
           "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        x = f"{r.mass_x['mean']:.2f} ± {r.mass_x['se']:.2f}" if r.mass_x else "-"
        zx = f"{r.z_x:+.2f}" if r.z_x is not None else "-"
        out.append(f"| {r.case.label} | {r.steps} | {r.think:g} | {r.mass['mean']:.2f} ± {r.mass['se']:.2f} "
                   f"({r.mass['n']}) | {x} | {r.swarm['mean']:.2f} ± {r.swarm['se']:.2f} ({r.swarm['n']}) "
                   f"| {r.z:+.2f} | {zx} | {100 * r.blocked_share:.2f}% | {r.speedup_kept:.0f} |")
    return out


def write_section(d, b: Budget) -> None:
    """The report's section (``d`` is tools/report/draft.Draft)."""
    d.md += ["## The swarm emulation against the mass engine (cross-engine fidelity)", "",
             f"Swarm runs (`pherocom swarm --steps {b.steps}`: robot processes, pymunk, zenoh on loopback, "
             f"no loss, no latency, speed-up {b.speedup:g}) against the lockstep engine at {b.steps} steps. "
             "Swarm task-points: those scored when the last robot made its last step (then every robot has made "
             f"exactly {b.steps}, the mass engine's work). z = (swarm − mass) / √(SE_swarm² + SE_mass²); "
             f"agreement: |z| ≤ {Z_MAX} against the mass engine under the swarm's physical rule.", ""]
    rows = [r for r in (compare(c, b, d.out / "fidelity", d.run_swarm, d.log, d.store) for c in CASES) if r]
    if not rows:
        d.md += ["No swarm run finished (the launcher is not available here, or every run failed).", ""]
        return
    d.md += table(rows) + [""]
    if len(b.swarm_seeds) < 10:
        d.md += [f"With {len(b.swarm_seeds)} swarm runs per setup the swarm's standard error is itself rough (its "
                 "sample spread from so few runs is off by tens of per cent), so a z here is indicative; the check "
                 "with 10 runs of 10,000 steps is `make test-study` (README, Tests).", ""]
    write_csv(rows, d.figs / "fig_fidelity_swarm_vs_mass.csv")
    d.image("cross-engine fidelity", d.figure(figure, rows, d.figs / "fig_fidelity_swarm_vs_mass.png"))
    d.md += ["By design the swarm differs, and the table measures two of the ways: its discs cannot share or swap "
             "cells, which the paper's rule allows (the *exclusive cells* column runs the lockstep engine with the "
             "swarm's rule, `pherocom mass --exclusive-cells`), and a blocked step ends where the disc stands "
             "(*blocked steps*). Its robots are also not synchronised (clock rates ±5 %, random start delays) and "
             "decide on the messages that have arrived. Agreement is checked against the exclusive-cells column. "
             "The robots think for no time here (a target goes out as the robot decides, as a claim does in the "
             "model); the swarm's default think time of 0.05 simulated s made no measurable difference "
             "(`pherocom study fidelity --think 0.05`). "
             "`pherocom study fidelity --env E1` runs this comparison alone.", ""]
    d.info["fidelity"] = [{"setup": r.case.label, "steps": r.steps, "mass": r.mass, "swarm": r.swarm, "z": r.z,
                           "blocked_share": r.blocked_share} for r in rows]


def run_command(args, log: Callable[[str], None]) -> int:
    """``pherocom study fidelity``: the table for one environment's cases; exit 1 if a row differs."""
    from pherocom.agent.errors import UsageError

    cases = [c for c in CASES if c.env == args.env]
    if not cases:
        raise UsageError(f"--env {args.env}: the fidelity cases are on {', '.join(sorted({c.env for c in CASES}))}")
    if args.seeds < 2 or args.mass_seeds < 2:
        raise UsageError("--seeds and --mass-seeds must be >= 2 (a standard error needs a spread)")
    if not 1 <= args.steps <= 1_000_000:
        raise UsageError(f"--steps must be in 1..1000000, got {args.steps}")
    if not (args.speedup > 0 and math.isfinite(args.speedup)):
        raise UsageError(f"--speedup must be > 0, got {args.speedup}")
    from pherocom.world.specs import Emulation

    Emulation(speedup=args.speedup, think=args.think).validate()  # the swarm's own bounds, before any run
    b = Budget(args.steps, tuple(range(1, args.seeds + 1)), tuple(range(1, args.mass_seeds + 1)), args.speedup,
               args.think)
    work = Path(args.out)
    work.mkdir(parents=True, exist_ok=True)
    log(f"pherocom study fidelity: {len(cases)} setups x {args.seeds} swarm seeds; estimated "
        f"{estimate_seconds(b, work, cases) / 60:.1f} min")
    rows = [r for r in (compare(c, b, work, args.run_swarm, log) for c in cases) if r]
    print(HEADER)
    for r in rows:
        print(r.line(), flush=True)
    if rows:
        write_csv(rows, work / "fidelity.csv")
        figure(rows, work / "fidelity.png")
        print(f"table in {os.path.join(work, 'fidelity.csv')}, figure {os.path.join(work, 'fidelity.png')}")
    return 0 if rows and len(rows) == len(cases) and all(r.ok() for r in rows) else 1
