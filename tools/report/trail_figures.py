"""Figures 11-14: trails of 3 robots on E3x2, from a swarm run per strategy (reused when an earlier
reproduce ran the same setup) or the mass engine; figure 8b from the swarm runs' real bytes."""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pherocom.world import rundir
from pherocom.world.maps import load_env
from pherocom.world.mass import MassConfig, run_one

from ..paper import CODE_NAMES
from .data import ReportDraft
from .draft import SwarmRunner
from .figures import fig_boxes, fig_trails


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


def per_robot_bytes(summary: dict) -> dict[str, list[float]] | None:
    """Bytes per dissemination / aggregation of each robot of a swarm summary (None: nobody disseminated)."""
    per = summary.get("per_robot") or []
    diss = [p["bytes_sent"] / p["disseminations"] for p in per if p.get("disseminations")]
    aggs = [p["bytes_received"] / p["aggregations"] for p in per if p.get("aggregations")]
    return {"dissemination": diss, "aggregation": aggs} if diss else None


def _trail_figure(d: ReportDraft, i: int, code: str, trails: str, m3) -> tuple[str, dict[str, list[float]] | None]:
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
        b = per_robot_bytes(run.summary)
    else:
        if trails == "swarm":
            d.problems.append(f"trails {code}: {note}")
        cfg = MassConfig.of(env="E3x2", robots=3, strategies=code, radius=6, steps=plan.trail_steps, record_trails=True)
        res = run_one(cfg, 1)
        p = d.figure(fig_trails, res.trails, m3.free, path,
                     f"E3x2, 3 robots, {CODE_NAMES.get(code, code)}, r_t = 6: first {plan.trail_steps} steps "
                     "(mass engine)", rooms=m3.rooms)
        src = f"mass engine, seed 1, first {plan.trail_steps} steps — because {note}"
    d.image(f"figure {11 + i}: trails {code}", p)
    return src, b


def write_section(d: ReportDraft, trails: str) -> None:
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


def _swarm_bytes_figure(d: ReportDraft, swarm_bytes: dict[str, list[float]], swarm_runs: int) -> None:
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
