"""``pherocom reproduce``: the paper's evaluation, figures and REPORT.md.

:func:`make_plan` lists the mass-experiment setups of a mode (quick, full, or
the hidden tiny one for tests); ``tools.sweep.run_sweep`` runs whatever of it
is not stored yet; :func:`write_report` reads the store and writes the figures
and ``REPORT.md``, each figure next to the paper's own numbers
(``world/paper_mass_results.csv``, 100 runs per setup).

"Reaches IACA-DI" (the paper reads it off its charts): the smallest finite
r_t whose mean task-points is >= the IACA-DI mean minus one standard error of
the IACA-DI mean (SE = sd / sqrt(runs)). We compute it on our runs (against
our IACA-DI), on the paper's data (against the paper's IACA-DI column, with
its 100-run SE, and with the SE it would have at our number of seeds), and
quote the paper's own reading.

>>> p = make_plan("tiny")
>>> sorted({s.env for s in p.setups}), p.groups[0].code
(['E1', 'E1x2', 'E4'], '222')
>>> reach_radius({0: 10.0, 1: 11.5, 2: 12.0}, iaca_mean=12.0, iaca_se=0.5)
1
>>> reach_radius({0: 10.0}, 12.0, 0.5) is None
True
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pherocom.world import reference, rundir
from pherocom.world.maps import load_env
from pherocom.world.mass import MassConfig, run_one

from . import study_bytes, study_degradation, study_fidelity, study_homogeneity, study_radio, study_scale
from .paper import CODE_NAMES, PAPER_HEADLINE, PAPER_READING
from .progress import format_duration
from .report_figures import fig_boxes, fig_cellsteps, fig_communication, fig_heatmaps, fig_task_points, fig_trails
from .store import ResultStore
from .sweep import CostModel, Setup, estimate_seconds, make_setup, setup_stats

R_ALL = [str(r) for r in range(21)]
CODES = ("222", "555", "552")
TRAIL_CODES = ("222", "333", "444", "555")  # figures 11-14: one strategy each


# ---------------------------------------------------------------------------
# plans
# ---------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------
# numbers
# ---------------------------------------------------------------------------
def reach_radius(means: dict[int, float], iaca_mean: float, iaca_se: float) -> int | None:
    """Smallest finite radius whose mean task-points >= iaca_mean - iaca_se (None: never)."""
    for r in sorted(means):
        if means[r] >= iaca_mean - iaca_se:
            return r
    return None


def _z(a: float, sa: float, b: float, sb: float) -> float:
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


# ---------------------------------------------------------------------------
# bytes on the wire (figure 8) and trails (figures 11-14)
# ---------------------------------------------------------------------------
def sampled_wire_bytes(heat: np.ndarray, cellsteps: np.ndarray, free: np.ndarray, radius: int,
                       samples: int = 60, seed: int = 0) -> dict[str, list[float]]:
    """Mean encoded bytes per dissemination and per aggregation of each robot, sampled.

    Sender and receiver cells are drawn from the run's cellsteps distribution;
    a dissemination is the sender's final heatmap window around its cell; an
    aggregation is a message of another robot whose cell is within r_t of the
    receiver's.
    """
    from pherocom.agent.cell import Cell
    from pherocom.agent.vibit import Message
    from pherocom.transport.wire import encode

    h, w = free.shape
    p = cellsteps.astype(float).ravel()
    if p.sum() <= 0:
        p = free.astype(float).ravel()
    p /= p.sum()
    rng = np.random.default_rng(seed)
    n = heat.shape[0]

    def cell(i) -> Cell:  # of a flat index into the (H, W) grid
        return Cell(int(i % w), int(i // w))

    def msg_bytes(k: int, c: Cell, counter: int) -> int:
        y0, x0 = max(0, c.y - radius), max(0, c.x - radius)
        y1, x1 = min(h, c.y + radius + 1), min(w, c.x + radius + 1)
        m = Message(sender=k, counter=counter, cell=c, x0=x0, y0=y0,
                    values=np.ascontiguousarray(heat[k, y0:y1, x0:x1], dtype=np.float64))
        return len(encode(m, free=free))

    diss, aggs = [], []
    for k in range(n):
        cells = rng.choice(h * w, size=samples, p=p)
        diss.append(float(np.mean([msg_bytes(k, cell(c), 1000 + i) for i, c in enumerate(cells)])))
        got = []
        for i in range(samples * 4):
            j = int(rng.integers(0, n - 1))
            j += j >= k
            a, b = rng.choice(h * w, size=2, p=p)
            if cell(a).chebyshev(cell(b)) <= radius:
                got.append(msg_bytes(j, cell(b), 1000 + i))
            if len(got) >= samples:
                break
        aggs.append(float(np.mean(got)) if got else math.nan)
    return {"dissemination": diss, "aggregation": aggs}


if TYPE_CHECKING:
    from pherocom.world.specs import SwarmSpec

#: Runs one swarm and returns its summary, raising on failure (deploy.swarm.run_swarm: the
#: command line hands it to the report, since tools/ does not import deploy/).
SwarmRunner = Callable[["SwarmSpec"], dict]


# Figures 6-10 and REPORT.md from the store, in units of one reference figure (reference_figure_seconds),
# so the estimate follows the machine's present load; fitted on `reproduce --quick` (see README)
FIGURE_UNITS = 60.0
REFERENCE_FIGURE_S = 0.5  # one reference figure when not measured
SWARM_START_S = 12.0  # a 3-robot swarm: fork server, zenoh, readiness and shutdown around its --duration


def reference_figure_seconds() -> float:
    """Wall seconds of drawing one reference figure now (4 panels of 80 x 120 images and lines, a PNG
    in memory); the second of two, the first pays for matplotlib's import and fonts."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(0)
    took = 0.0
    for _ in range(2):
        t0 = time.perf_counter()
        fig, axes = plt.subplots(2, 2, figsize=(8, 6))
        for ax in axes.flat:
            ax.imshow(rng.random((80, 120)))
            ax.plot(rng.random(500))
        fig.savefig(io.BytesIO(), dpi=110)
        plt.close(fig)
        took = time.perf_counter() - t0
    return took


def trails_seconds(plan: Plan, trails: str = "auto", out_dir: str | Path | None = None, swarm: bool = True) -> float:
    """Wall seconds of figures 11-14: a swarm run per strategy (unless reused or --trails mass), else mass."""
    swarm = trails != "mass" and swarm
    total = 0.0
    for code in plan.trail_codes:
        reuse = out_dir is not None and (Path(out_dir) / "swarm" / f"swarm_E3x2_{code}" / rundir.SUMMARY).exists()
        total += plan.swarm_duration + SWARM_START_S if swarm and not reuse else 2.0
    return total


def section_estimates(plan: Plan, trails: str = "auto", out_dir: str | Path | None = None,
                      swarm: bool = True, figure_s: float | None = None) -> list[tuple[str, float]]:
    """(name, wall seconds) of everything after the sweep, one entry per section: the plan line
    states each and their sum. A new section adds its own estimate function here. ``figure_s``:
    :func:`reference_figure_seconds` measured now."""
    out = Path(out_dir) if out_dir is not None else None
    n_configs = len({g.config for g in plan.groups})
    return [
        ("figures", FIGURE_UNITS * (figure_s or REFERENCE_FIGURE_S)),
        ("E3x2 trails", trails_seconds(plan, trails, out_dir, swarm)),
        ("degradation", study_degradation.estimate_seconds(  # its mass runs are in the sweep's estimate
            study_degradation.budget_for(plan.mode, plan.steps), out_dir=out / "degradation" if out else None,
            swarm=swarm and trails != "mass", mass=False)),
        ("swarm vs mass", study_fidelity.estimate_seconds(plan.fidelity, out / "fidelity" if out else None,
                                                          swarm=swarm)),
        ("team sizes", study_scale.estimate_seconds(plan.scale, out / "scale" if out else None, swarm=swarm)),
        ("homogeneity", study_homogeneity.estimate_seconds(n_configs)),
        ("ViBIT bytes", study_bytes.estimate_seconds(plan.mode == "quick", 2 if plan.mode == "quick" else 30)
         if plan.mode in ("quick", "full") else 0.0),
        ("radio models", study_radio.estimate_seconds(plan.mode) if plan.mode in ("quick", "full") else 0.0),
    ]


def _load_swarm_dir(d: Path) -> rundir.SwarmRun | None:
    """A ``pherocom swarm --out DIR`` run with trails; None if it has none or is unreadable."""
    try:
        run = rundir.read_swarm_run(d)
    except (OSError, ValueError):
        return None
    return run if run.trails is not None and run.trails.ndim == 3 and run.trails.shape[-1] == 2 else None


def _reuse_swarm_dir(d: Path, code: str, duration: float) -> rundir.SwarmRun | None:
    """A finished swarm run of the same setup from an earlier reproduce (so redrawing costs nothing)."""
    run = _load_swarm_dir(d)
    s = run.summary if run is not None else {}
    same = (s.get("env") == "E3x2" and s.get("robots") == 3 and str(s.get("strategies")) == code
            and s.get("radius") == 6 and abs(float(s.get("duration_s") or 0) - duration) <= 0.2 * duration)
    return run if same else None


def swarm_trails(code: str, work: Path, duration: float, log: Callable[[str], None],
                 run_swarm: SwarmRunner | None = None) -> tuple[rundir.SwarmRun | None, str]:
    """A swarm run on E3x2 with 3 robots (in this process, through ``run_swarm``); (data, note)."""
    from pherocom.agent.radius import Radius
    from pherocom.world.specs import Emulation, Scenario, SwarmSpec

    if run_swarm is None:
        return None, "the swarm launcher (deploy/swarm.py) is not available here"
    d = work / f"swarm_E3x2_{code}"
    cached = _reuse_swarm_dir(d, code, duration)
    if cached is not None:
        return cached, "pymunk swarm (`pherocom swarm`, reused from an earlier reproduce)"
    if d.exists():
        shutil.rmtree(d, ignore_errors=True)
    spec = SwarmSpec(Scenario(env="E3x2", robots=3, strategies=code, radius=Radius(6)), Emulation(speedup=20.0),
                     duration=duration, out=str(d))
    log(f"pherocom reproduce: trails {code}: swarm on E3x2, 3 robots, r_t = 6, {duration:g} s at speedup 20")
    try:
        run_swarm(spec)  # its summary is in the run directory too
    except Exception as e:  # noqa: BLE001 - the mass engine draws the figure instead
        return None, f"the swarm run failed: {type(e).__name__}: {str(e)[:200]}"
    data = _load_swarm_dir(d)
    if data is None:
        return None, f"the swarm run wrote no readable trails in {d}"
    return data, "pymunk swarm (`pherocom swarm`)"


def _per_robot_bytes(summary: dict) -> dict[str, list[float]] | None:
    """Bytes per dissemination / aggregation of each robot of a swarm summary (None: nobody disseminated)."""
    per = summary.get("per_robot") or []
    diss = [p["bytes_sent"] / p["disseminations"] for p in per if p.get("disseminations")]
    aggs = [p["bytes_received"] / p["aggregations"] for p in per if p.get("aggregations")]
    return {"dissemination": diss, "aggregation": aggs} if diss else None


# ---------------------------------------------------------------------------
# the report
# ---------------------------------------------------------------------------
def _f(v: float | None, nd: int = 2) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, float) and math.isinf(v):
        return "∞" if v > 0 else "-∞"
    return f"{v:.{nd}f}"


def _r(v: int | None) -> str:
    return "not reached" if v is None else str(v)


def _pm(d: dict | None) -> str:
    return "–" if not d else f"{d['mean']:.2f} ± {d['se']:.2f}"


def _sum_row(gd: GroupData) -> dict:
    """Numbers of the summary table for one group."""
    ia, ref_ia = gd.our_iaca, gd.ref.get("iaca")
    row = {"group": gd.group.name, "seeds": gd.n_seeds, "iaca": ia, "inf": gd.our_inf, "ref_iaca": ref_ia}
    if ia and ref_ia:
        row["iaca_d"] = ia["mean"] - ref_ia.task_points_mean
        row["iaca_z"] = _z(ia["mean"], ia["se"], ref_ia.task_points_mean, ref_ia.task_points_se)
    zs = []
    for r, v in gd.ours.items():
        if r.isdigit() and r in gd.ref:
            p = gd.ref[r]
            zs.append((r, v["mean"] - p.task_points_mean, _z(v["mean"], v["se"], p.task_points_mean, p.task_points_se)))
    if zs:
        row["mean_d"] = float(np.mean([d for _, d, _ in zs]))
        row["mean_absz"] = float(np.mean([abs(z) for *_, z in zs]))
        worst = max(zs, key=lambda t: abs(t[2]))
        row["max_z"] = (worst[0], worst[2])
        row["n_z2"] = sum(abs(z) > 2 for *_, z in zs)
        row["n_cmp"] = len(zs)
    row["reach"] = gd.our_reach()
    row["ref_reach"] = gd.ref_reach()
    row["ref_reach_n"] = gd.ref_reach(gd.n_seeds) if gd.n_seeds else None
    row["paper_reading"] = PAPER_READING.get(gd.group.config)
    return row


def summary_table(gds: Sequence[GroupData]) -> list[str]:
    lines = [
        "| setup (env/robots/code) | seeds | IACA-DI ours | IACA-DI paper | Δ IACA (Δ/SE) | r_t=∞ ours "
        "| mean Δ over r_t | mean \\|Δ/SE\\| | worst Δ/SE (r_t) | reach ours | reach paper data (100 / our n) "
        "| paper's reading |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for gd in gds:
        s = _sum_row(gd)
        ref_ia = s["ref_iaca"]
        paper_ia = _f(ref_ia.task_points_mean) if ref_ia else (
            f"≈{PAPER_HEADLINE['E4_36_tp_r9']:.0f} (text)" if gd.group.config == ("E4", 36) else "–")
        d_ia = f"{s['iaca_d']:+.2f} ({s['iaca_z']:+.1f})" if "iaca_d" in s else "–"
        worst = f"{s['max_z'][1]:+.1f} ({s['max_z'][0]})" if "max_z" in s else "–"
        ref_reach = (f"{_r(s['ref_reach'])} / {_r(s['ref_reach_n'])}" if gd.ref else "–")
        lines.append(
            f"| {s['group']} | {s['seeds']} | {_pm(s['iaca'])} | {paper_ia} | {d_ia} | {_pm(s['inf'])} "
            f"| {_f(s.get('mean_d'), 2) if 'mean_d' in s else '–'} | {_f(s.get('mean_absz'), 2) if 'mean_absz' in s else '–'} "
            f"| {worst} | {_r(s['reach'])} | {ref_reach} | {_r(s['paper_reading'])} |")
    return lines


def radius_table(gd: GroupData) -> list[str]:
    lines = ["| r_t | runs | ours mean ± SE | paper mean ± SE | Δ | Δ/SE | transmissions ours / paper | data (cells) ours / paper |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in gd.group.radii:
        v = gd.ours.get(r)
        if v is None:
            continue
        p = gd.ref.get("iaca" if r in ("inf", "iaca") else r)
        label = {"inf": "∞", "iaca": "IACA-DI"}.get(r, r)
        if p is not None:
            pe = f"{p.task_points_mean:.2f} ± {p.task_points_se:.2f}"
            d = f"{v['mean'] - p.task_points_mean:+.2f}"
            z = f"{_z(v['mean'], v['se'], p.task_points_mean, p.task_points_se):+.1f}"
            tx = f"{v['aggregations_mean']:,.0f} / {p.aggregations_mean:,.0f}"
            dc = f"{v['cells_received_mean']:,.0f} / {p.cells_received_mean:,.0f}"
        else:
            pe = d = z = "–"
            tx = f"{v['aggregations_mean']:,.0f} / –"
            dc = f"{v['cells_received_mean']:,.0f} / –"
        if r == "iaca":
            tx = "(shared map) / " + (f"{p.aggregations_mean:,.0f}" if p else "–")
            dc = "(shared map) / " + (f"{p.cells_received_mean:,.0f}" if p else "–")
        lines.append(f"| {label} | {v['n']} | {v['mean']:.2f} ± {v['se']:.2f} | {pe} | {d} | {z} | {tx} | {dc} |")
    return lines


def _rel(path: Path, base: Path) -> str:
    return os.path.relpath(path, base)


@dataclass
class _Draft:
    """What the sections of REPORT.md share: the inputs, the markdown so far, the figures that failed."""

    plan: Plan
    store: ResultStore
    out: Path
    log: Callable[[str], None]
    gds: list[GroupData]
    md: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)  # numbers for summary.json and the differences
    run_swarm: SwarmRunner | None = None  # for the E3x2 trails

    @property
    def figs(self) -> Path:
        return self.out / "figures"

    @property
    def configs(self) -> dict[tuple[str, int], list[GroupData]]:
        """The groups of each (env, robots), in plan order: one figure 6 and 7 each."""
        out: dict[tuple[str, int], list[GroupData]] = {}
        for gd in self.gds:
            out.setdefault(gd.group.config, []).append(gd)
        return out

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
            self.md += [f"![{alt}]({_rel(path, self.out)})", ""]
        return bool(path)


@dataclass(frozen=True)
class _E4Maps:
    """The stored arrays figures 8-10 draw: E4/12/552 near r_t = 13 (first seed) and its IACA-DI."""

    ph_setup: Setup | None
    ia_setup: Setup | None
    free: np.ndarray
    seeds: tuple[int, ...] = ()  # seeds of ph_setup with stored heatmaps
    heat: np.ndarray | None = None
    cs1: np.ndarray | None = None


def _e4_maps(plan: Plan, store: ResultStore) -> _E4Maps:
    ph_setup, ia_setup = plan.map_setups()
    m = _E4Maps(ph_setup, ia_setup, load_env("E4").free)
    if ph_setup is None:
        return m
    seeds = tuple(store.array_seeds(ph_setup.key, "heatmaps"))
    if not seeds:
        return replace(m, seeds=seeds)
    return replace(m, seeds=seeds, heat=store.get_array(ph_setup.key, seeds[0], "heatmaps"),
                   cs1=store.get_array(ph_setup.key, seeds[0], "cellsteps"))


def _header(d: _Draft, workers: int | None) -> None:
    plan, store = d.plan, d.store
    missing = [s.key for s in plan.setups if len(store.done_seeds(s.key)) < len(plan.seeds_for(s))]
    now = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    n_runs = store.count([s.key for s in plan.setups])
    cpu = sum(r["wall_seconds"] for s in plan.setups for r in store.runs(s.key))
    sessions = [s for s in store.sessions() if s["command"] and s["command"].startswith("reproduce")]
    wall = sum((s["ended"] or s["started"]) - s["started"] for s in sessions)
    d.md += [
        "# PheroCom: reproduction of the paper's mass experiments",
        "",
        f"Generated {now} by `pherocom reproduce --{plan.mode}` ({n_runs} runs in `results.sqlite`; "
        f"{format_duration(cpu)} of run time on {workers or 1} worker thread(s), {format_duration(wall)} wall clock "
        f"over {len(sessions)} session(s)). Run the same command again to resume or to redraw; "
        "`--full` runs the paper's 100 seeds.",
        "",
        "Our numbers come from the lockstep mass engine (`world/mass.py`); the paper's from "
        "`world/paper_mass_results.csv` (the authors' published results, 100 runs per setup). "
        "Means are given ± one standard error (SE = sd/√runs). **Δ/SE** is (ours − paper) / √(SE_ours² + SE_paper²): "
        "|Δ/SE| ≲ 2 is agreement within noise.",
        "",
    ]
    if plan.steps is not None:
        d.md += [f"> **Note**: every run was shortened to {plan.steps} steps (`--steps`/test mode), so the paper's "
                 "numbers do not apply and are not shown; this report only demonstrates the pipeline.", ""]
    if missing:
        d.md += [f"> **Incomplete**: {len(missing)} setup(s) have fewer runs than planned (e.g. `{missing[0]}`); "
                 "rerun the command to finish them.", ""]


def _summary_section(d: _Draft) -> None:
    d.md += ["## Summary", "",
             "One row per configuration. *mean Δ over r_t* and *mean |Δ/SE|* compare our task-points with the "
             "paper's at every finite r_t both have; *reach* is the smallest r_t whose mean task-points is ≥ the "
             "IACA-DI mean minus one SE of that mean (ours: against our IACA-DI; paper data: the same rule on the "
             "paper's CSV, with its 100-run SE and with the SE it would have at our number of seeds).", ""]
    d.md += summary_table(d.gds)
    d.md += [""]


def _fig6_section(d: _Draft) -> None:
    d.md += ["## Task-points against the transmission radius (paper's figure 6)", ""]
    for (env, robots), lst in d.configs.items():
        p = d.figure(fig_task_points, lst, d.figs / f"fig06_task_points_{env}_{robots}.png",
                     f"{env}, {robots} robots: task-points vs r_t (ours blue, paper red)")
        d.image(f"figure 6, {env} {robots} robots", p)
        for gd in lst:
            d.md += [f"<details><summary>{gd.group.name}: per-radius numbers</summary>", ""]
            d.md += radius_table(gd)
            d.md += ["", "</details>", ""]


def _reach_section(d: _Draft) -> None:
    d.md += ["## Radius at which PheroCom reaches IACA-DI", "",
             "Rule: the smallest finite r_t whose mean task-points ≥ IACA-DI mean − SE(IACA-DI mean). "
             "The paper reads one radius per environment off its charts.", "",
             "| configuration | strategy | ours | paper data, 100-run SE | paper data, SE at our n | paper's reading |",
             "|---|---|---:|---:|---:|---:|"]
    for gd in d.gds:
        d.md.append(f"| {gd.group.env}, {gd.group.robots} robots | {gd.group.code} | {_r(gd.our_reach())} "
                    f"| {_r(gd.ref_reach()) if gd.ref else '–'} | {_r(gd.ref_reach(gd.n_seeds)) if gd.ref else '–'} "
                    f"| {_r(PAPER_READING.get(gd.group.config))} |")
    d.md += ["", "Our quick runs have fewer seeds than the paper's 100, so our SE is wider and the rule accepts "
             "smaller radii; compare *ours* with the *SE at our n* column. Only the radii that were run can be found "
             "(quick mode skips some radii on E4).", ""]


def _fig7_section(d: _Draft) -> None:
    d.md += ["## Communication cost per r_t against IACA-DI (paper's figure 7)", "",
             "Transmissions = accepted aggregations, data = cells received (the paper's convention), as a percentage "
             "of what IACA-DI's equivalent (unlimited-range whole-map gossip) needs. Our IACA-DI equivalent is "
             "measured from our r_t = ∞ runs where they exist; on E4 unlimited range costs about two minutes per run, "
             "so it is computed as 0.75·N(N−1)·T aggregations of H·W cells (exact in expectation for the lockstep "
             "engine; the table below checks the formula against the measured r_t = ∞ runs).", ""]
    for (env, robots), lst in d.configs.items():
        p = d.figure(fig_communication, lst, d.figs / f"fig07_communication_{env}_{robots}.png",
                     f"{env}, {robots} robots: communication relative to IACA-DI (ours blue, paper red)")
        d.image(f"figure 7, {env} {robots} robots", p)
    d.md += ["| configuration | IACA-DI equivalent transmissions ours | source | paper's IACA-DI transmissions "
             "| formula 0.75·N(N−1)·T |", "|---|---:|---|---:|---:|"]
    for gd in d.gds:
        a, c, src = gd.iaca_comm()
        s0 = gd.group.setup(gd.group.radii[0])
        fa, _ = iaca_equivalent_comm(s0.robots, s0.steps, load_env(s0.env).shape)
        pa = gd.ref.get("iaca")
        d.md.append(f"| {gd.group.name} | {a:,.0f} | {src} | {f'{pa.aggregations_mean:,.0f}' if pa else '–'} "
                    f"| {fa:,.0f} |")
    d.md += [""]
    e4 = next((gd for gd in d.gds if (gd.group.env, gd.group.robots, gd.group.code) == ("E4", 12, "552")), None)
    if e4 is None or "13" not in e4.ours:
        return
    a, c, _ = e4.iaca_comm()
    v = e4.ours["13"]
    tx, dc = 100 * v["aggregations_mean"] / a, 100 * v["cells_received_mean"] / c
    line = (f"E4, 12 robots, 552, r_t = 13: ours **{tx:.2f}%** of IACA-DI's transmissions and **{dc:.3f}%** of its "
            f"data; the paper's text says {PAPER_HEADLINE['E4_12_tx_pct_r13']}% and {PAPER_HEADLINE['E4_12_data_pct_r13']}%")
    if "13" in e4.ref and "iaca" in e4.ref:
        p13, pia = e4.ref["13"], e4.ref["iaca"]
        line += (f", while the paper's own CSV gives {100 * p13.aggregations_mean / pia.aggregations_mean:.2f}% and "
                 f"{100 * p13.cells_received_mean / pia.cells_received_mean:.3f}% (so the text's percentages use a "
                 "different base than the CSV's IACA-DI column)")
    d.md += [line + ".", ""]
    d.info["e4_tx_pct"], d.info["e4_data_pct"] = tx, dc


def _byte_boxes(store: ResultStore, m: _E4Maps) -> tuple[dict[str, list[float]], dict[str, float]] | None:
    """Figure 8's series (bytes per message of each robot, sampled from the stored maps through
    transport.wire) and the paper's stars; None without stored maps."""
    if m.heat is None or m.cs1 is None:
        return None
    ph_setup, seeds = m.ph_setup, m.seeds
    r = int(ph_setup.radius)
    wb = sampled_wire_bytes(m.heat, m.cs1, m.free, r)
    data = {f"per dissemination\n(E4/12/552, r_t={r})": wb["dissemination"],
            f"per aggregation\n(E4/12/552, r_t={r})": [x for x in wb["aggregation"] if x == x]}
    # per robot cycle: the message size times the robot's accepted messages per step (its counted
    # aggregations in that seed); the paper's 306 fits this reading (deploy/swarm.py explains)
    run0 = next((x for x in store.runs(ph_setup.key) if x["seed"] == seeds[0]), None)
    aggs0 = (run0 or {}).get("per_robot", {}).get("aggregations") or []
    if len(aggs0) == len(wb["aggregation"]) and ph_setup.steps:
        data[f"per robot cycle\n(E4/12/552, r_t={r})"] = [
            b * a / ph_setup.steps for b, a in zip(wb["aggregation"], aggs0) if b == b]
    keys = list(data)
    refs = {keys[0]: PAPER_HEADLINE["bytes_per_dissemination"], keys[1]: PAPER_HEADLINE["bytes_per_aggregation"]}
    if len(keys) > 2:
        refs[keys[2]] = PAPER_HEADLINE["bytes_per_aggregation"]
    return data, refs


def _fig8_section(d: _Draft, m: _E4Maps) -> None:
    d.md += ["## Bytes per dissemination and per aggregation, per robot (paper's figure 8)", ""]
    boxes = _byte_boxes(d.store, m)
    if boxes is None:
        d.md += ["No E4/12/552 runs with stored maps: figure 8 not drawn.", ""]
        return
    data, refs = boxes
    from pherocom.transport.wire import SIGNED_EXTRA_BYTES

    p = d.figure(fig_boxes, data, d.figs / "fig08_bytes_per_message.png", "per-robot message size (ours; stars: paper)",
                 "bytes", refs)
    d.image("figure 8", p)
    for k, v in data.items():
        a = np.asarray(v, float)
        d.info.setdefault("boxes", {})[k.split(chr(10))[0]] = float(a.mean()) if a.size else math.nan
    d.md += ["**Sampled estimate**: the mass engine does not encode messages, so each robot's bytes are the "
             "mean size `transport.wire.encode` gives to windows of its final heatmap (seed "
             f"{m.seeds[0]}; unsigned frames, as the paper's: the swarm signs each, {SIGNED_EXTRA_BYTES} bytes more) "
             "at cells drawn from the run's cellsteps; aggregations are windows of other robots "
             "within r_t; per robot cycle multiplies that by the robot's accepted "
             "messages per step. The stars are the paper's 644 and 306 bytes: an accepted message is a "
             "full-sized dissemination, so 306 per *accepted message* cannot hold beside 644 per "
             "dissemination; per robot cycle it fits (0.446 accepted messages per robot-step in the "
             "paper's own table at r_t = 13). That reading is ours; the paper does not define it.", ""]
    d.md += ["| series | robots×seeds | mean | median | paper |", "|---|---:|---:|---:|---:|"]
    for k, v in data.items():
        a = np.asarray(v, float)
        d.md.append(f"| {k.replace(chr(10), ' ')} | {a.size} | {a.mean():.1f} | {np.median(a):.1f} "
                    f"| {_f(refs.get(k), 0) if k in refs else '–'} |")
    d.md += [""]


def _fig9_section(d: _Draft, m: _E4Maps) -> None:
    d.md += ["## Final pheromone maps of the 12 robots on E4 (paper's figure 9)", ""]
    if m.heat is None:
        d.md += ["No stored heatmaps: figure 9 not drawn.", ""]
        return
    p = d.figure(fig_heatmaps, m.heat, m.free, d.figs / "fig09_heatmaps_E4_12.png",
                 f"E4, 12 robots, 552, r_t = {m.ph_setup.radius}: final pheromone map of each robot (log psi)")
    if d.image("figure 9", p):
        d.md += ["Each robot knows its own neighbourhood best (bright = recently visited) and holds older, "
                 "gossiped copies of the rest.", ""]


def _fig10_section(d: _Draft, m: _E4Maps) -> None:
    d.md += ["## Cellsteps of PheroCom and IACA-DI (paper's figure 10)", ""]
    if m.ph_setup is None or m.ia_setup is None:
        d.md += ["No E4/12/552 PheroCom and IACA-DI cellsteps stored: figure 10 not drawn.", ""]
        return
    store = d.store
    a_seeds = store.array_seeds(m.ph_setup.key, "cellsteps")
    b_seeds = store.array_seeds(m.ia_setup.key, "cellsteps")
    if not (a_seeds and b_seeds):
        return
    A = np.mean([store.get_array(m.ph_setup.key, s, "cellsteps") for s in a_seeds], axis=0)
    B = np.mean([store.get_array(m.ia_setup.key, s, "cellsteps") for s in b_seeds], axis=0)
    res = d.figure(fig_cellsteps, A, B, m.free, d.figs / "fig10_cellsteps_E4_12.png",
                   f"E4, 12 robots, 552: cellsteps (mean over {len(a_seeds)} / {len(b_seeds)} seeds)",
                   (f"PheroCom r_t = {m.ph_setup.radius}", "IACA-DI"))
    if not res:
        return
    p, ci = res
    d.info["cellsteps"] = ci
    d.image("figure 10", p)
    d.md += [f"Per free cell, mean |difference| {ci['mean_abs_diff']:.1f} robot-steps "
             f"({100 * ci['rel_mean_abs_diff']:.1f}% of the mean cellsteps {ci['mean_cellsteps']:.1f}), "
             f"median {ci['median_abs_diff']:.1f}, max {ci['max_abs_diff']:.1f}; correlation of the two maps "
             f"{ci['corr']:.3f}. Both coverings are spread evenly, as the paper's figure 10 shows.", ""]


def _trail_figure(d: _Draft, i: int, code: str, trails: str, m3) -> tuple[str, dict[str, list[float]] | None]:
    """Figure 11 + i: the swarm's trails of ``code`` if it ran, else the mass engine's; (source, swarm bytes)."""
    plan = d.plan
    path = d.figs / f"fig{11 + i}_trails_E3x2_{code}.png"
    run, note = (None, "mass engine requested (`--trails mass`)") if trails == "mass" else \
        swarm_trails(code, d.out / "swarm", plan.swarm_duration, d.log, d.run_swarm)
    src, b = note, None
    if run is not None:
        p = d.figure(fig_trails, run.trails, m3.free, path,
                     f"E3x2, 3 robots, {CODE_NAMES.get(code, code)}, r_t = 6 (pymunk swarm, {plan.swarm_duration:g} s)",
                     cell_size=run.cell_size, rooms=m3.rooms)
        b = _per_robot_bytes(run.summary)
    else:
        if trails == "swarm":
            d.problems.append(f"trails {code}: {note}")
        cfg = MassConfig(env="E3x2", robots=3, strategies=code, radius=6, steps=plan.trail_steps, record_trails=True)
        res = run_one(cfg, 1)
        p = d.figure(fig_trails, res.trails, m3.free, path,
                     f"E3x2, 3 robots, {CODE_NAMES.get(code, code)}, r_t = 6: first {plan.trail_steps} steps "
                     "(mass engine)", rooms=m3.rooms)
        src = f"mass engine, seed 1, first {plan.trail_steps} steps — because {note}"
    d.image(f"figure {11 + i}: trails {code}", p)
    return src, b


def _trails_section(d: _Draft, trails: str) -> None:
    """Figures 11-14, and figure 8b from the real bytes of the swarm runs among them."""
    d.md += ["## Trails of 3 robots on E3x2 (paper's figures 11-14)", ""]
    m3 = load_env("E3x2")
    notes = []
    swarm_bytes: dict[str, list[float]] = {"dissemination": [], "aggregation": []}
    swarm_runs = 0
    for i, code in enumerate(d.plan.trail_codes):
        src, b = _trail_figure(d, i, code, trails, m3)
        if b:
            swarm_runs += 1
            for k in swarm_bytes:
                swarm_bytes[k] += b[k]
        notes.append((code, src))
    d.md += ["| figure | strategy code | source |", "|---|---|---|"]
    d.md += [f"| {11 + i} | {c} | {s} |" for i, (c, s) in enumerate(notes)]
    d.md += ["", "The paper does not name the strategy of each trail figure in the data we ship; we draw the four "
             "non-random strategies (deterministic, stochastic, elitist, inertial).", ""]
    if swarm_bytes["dissemination"]:
        _swarm_bytes_figure(d, swarm_bytes, swarm_runs)


def _swarm_bytes_figure(d: _Draft, swarm_bytes: dict[str, list[float]], swarm_runs: int) -> None:
    label = f"{swarm_runs} swarm run(s) x 3 robots"
    p = d.figure(fig_boxes, {f"per dissemination\n({label})": swarm_bytes["dissemination"],
                             f"per aggregation\n({label})": swarm_bytes["aggregation"] or [math.nan]},
                 d.figs / "fig08b_swarm_bytes.png", "real bytes per message per robot, pymunk swarm (E3x2, r_t = 6)",
                 "bytes")
    if not p:
        return
    a = np.asarray(swarm_bytes["aggregation"] or [math.nan])
    diss = np.asarray(swarm_bytes["dissemination"])
    d.info["swarm_bytes"] = {"dissemination": float(diss.mean()), "aggregation": float(np.nanmean(a))}
    d.md += ["Real bytes per message measured by the swarm's transport (bytes sent / disseminations and bytes "
             "aggregated / aggregations of each robot, E3x2, 3 robots, r_t = 6, so 13x13 windows rather than "
             f"E4's 27x27): per dissemination mean {diss.mean():.0f}, per aggregation mean {np.nanmean(a):.0f}.", ""]
    d.image("figure 8b", p)


def write_report(plan: Plan, store: ResultStore, out_dir: str | Path, *, trails: str = "auto",
                 workers: int | None = None, log: Callable[[str], None] | None = None,
                 run_swarm: SwarmRunner | None = None) -> Path:
    """Draw every figure from the store and write OUT/REPORT.md; returns its path."""
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    d = _Draft(plan, store, out, log or (lambda m: print(m, file=sys.stderr, flush=True)), collect(plan, store),
               run_swarm=run_swarm)
    _header(d, workers)
    _summary_section(d)
    _fig6_section(d)
    _reach_section(d)
    _fig7_section(d)
    maps = _e4_maps(plan, store)
    _fig8_section(d, maps)
    _fig9_section(d, maps)
    _fig10_section(d, maps)
    _trails_section(d, trails)
    study_degradation.write_section(d, swarm=trails != "mass")
    study_fidelity.write_section(d, plan.fidelity)
    study_scale.write_section(d, plan.scale)
    study_homogeneity.write_section(d, [s.key for g in plan.groups for s in g.setups])  # figure 6's setups
    if plan.mode in ("quick", "full"):  # issue 12's ViBIT variants; 'tiny' (tests) skips it
        d.md += study_bytes.write_section(d.figs, quick=plan.mode == "quick", seeds=2 if plan.mode == "quick" else 30, log=d.log)
    if plan.mode in ("quick", "full"):  # issue 22's radio models; 'tiny' (tests) skips it
        d.md += study_radio.write_section(d.figs / "radio", plan.mode, log=d.log, rel="figures/radio")
    if plan.mode in ("quick", "full"):
        from . import study_tune

        d.md += study_tune.report_lines(out)
    d.md += ["## Where our numbers differ from the paper", ""]
    d.md += differences(d.gds, d.info)
    if d.problems:
        d.md += ["", "### Problems while drawing", ""] + [f"- {p}" for p in d.problems]
    d.md += ["", f"_Report drawn in {format_duration(time.monotonic() - t_start)}._", ""]
    path = out / "REPORT.md"
    path.write_text("\n".join(d.md))
    (out / "summary.json").write_text(json.dumps(_summary_json(plan, d.gds, d.info), indent=1, default=str))
    return path


def differences(gds: Sequence[GroupData], info: dict) -> list[str]:
    out = []
    for gd in gds:
        if not gd.ref or not gd.ours:
            continue
        s = _sum_row(gd)
        bits = []
        if "iaca_d" in s:
            bits.append(f"IACA-DI {s['iaca_d']:+.2f} task-points ({s['iaca_z']:+.1f} SE)")
        if "mean_d" in s:
            bits.append(f"PheroCom on average {s['mean_d']:+.2f} task-points over {s['n_cmp']} radii "
                        f"({s['n_z2']} of them beyond 2 SE; worst {s['max_z'][1]:+.1f} SE at r_t = {s['max_z'][0]})")
        if gd.our_inf and "iaca" in gd.ref:
            v, p = gd.our_inf, gd.ref["iaca"]
            bits.append(f"r_t = ∞ vs the paper's IACA-DI column {v['mean'] - p.task_points_mean:+.2f} "
                        f"({_z(v['mean'], v['se'], p.task_points_mean, p.task_points_se):+.1f} SE)")
        bits.append(f"reach: ours {_r(s['reach'])}, paper data {_r(s['ref_reach'])} "
                    f"({_r(s['ref_reach_n'])} at our n), paper's reading {_r(s['paper_reading'])}")
        out.append(f"- **{gd.group.name}**: " + "; ".join(bits) + ".")
    e36 = [gd for gd in gds if gd.group.config == ("E4", 36)]
    for gd in e36:
        if "9" in gd.ours:
            v = gd.ours["9"]
            out.append(f"- **{gd.group.name}** (no reference data; the paper's text gives ≈585 at r_t = 9): ours "
                       f"{v['mean']:.1f} ± {v['se']:.1f} at r_t = 9 ({v['mean'] - 585:+.1f}); IACA-DI ours {_pm(gd.our_iaca)}; "
                       f"reach ours {_r(gd.our_reach())} vs the paper's 9.")
    if "e4_tx_pct" in info:
        out.append(f"- **Communication, E4/12/552 at r_t = 13**: ours {info['e4_tx_pct']:.2f}% of IACA-DI's transmissions "
                   f"and {info['e4_data_pct']:.3f}% of its data, the paper's text {PAPER_HEADLINE['E4_12_tx_pct_r13']}% and "
                   f"{PAPER_HEADLINE['E4_12_data_pct_r13']}% (see figure 7 for the CSV's own ratios).")
    if "swarm_bytes" in info:
        sb = info["swarm_bytes"]
        out.append(f"- **Real bytes (pymunk swarm, E3x2, r_t = 6)**: {sb['dissemination']:.0f} per dissemination, "
                   f"{sb['aggregation']:.0f} per aggregation per robot (smaller windows than E4's r_t = 13).")
    if "boxes" in info:
        out.append("- **Message size**: " + "; ".join(f"{k} mean {v:.0f}" for k, v in info["boxes"].items())
                   + " (paper: 644 bytes per dissemination, 306 per aggregation).")
    out += ["- Not run: unlimited range (r_t = ∞) on E4 (≈2 min per run with 12 robots, ≈18 min with 36); "
            "IACA-DI stands for it there. E4 with 36 robots has no reference data in the CSV."]
    return out


def _summary_json(plan: Plan, gds: Sequence[GroupData], info: dict) -> dict:
    groups = []
    for gd in gds:
        s = _sum_row(gd)
        groups.append({
            "group": gd.group.name, "seeds": gd.n_seeds,
            "ours": {r: {k: v[k] for k in ("n", "mean", "sd", "se", "aggregations_mean", "cells_received_mean")}
                     for r, v in gd.ours.items()},
            "paper": {r: {"mean": p.task_points_mean, "sd": p.task_points_sd, "runs": p.runs} for r, p in gd.ref.items()},
            "reach_ours": s["reach"], "reach_paper_data": s["ref_reach"], "reach_paper_data_our_n": s["ref_reach_n"],
            "paper_reading": s["paper_reading"], "iaca_delta": s.get("iaca_d"), "iaca_z": s.get("iaca_z"),
            "mean_delta": s.get("mean_d"), "mean_abs_z": s.get("mean_absz"),
        })
    return {"mode": plan.mode, "steps_override": plan.steps, "groups": groups, "extra": info}
