"""REPORT.md and summary.json from a store: every section in order (each module of this package one
section, the studies' in tools/study_*.py)."""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

from .. import study_bytes, study_degradation, study_fidelity, study_homogeneity, study_radio, study_scale
from ..progress import format_duration
from ..store import ResultStore
from . import cellsteps, communication, header, heatmaps, message_bytes, reach, summary, task_points, trail_figures
from .data import ReportDraft, collect
from .draft import SwarmRunner
from .e4_maps import load_e4_maps
from .plan import Plan


def write_report(plan: Plan, store: ResultStore, out_dir: str | Path, *, trails: str = "auto",
                 workers: int | None = None, log: Callable[[str], None] | None = None,
                 run_swarm: SwarmRunner | None = None) -> Path:
    """Draw every figure from the store and write OUT/REPORT.md; returns its path."""
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    d = ReportDraft(store=store, out=out, log=log or (lambda m: print(m, file=sys.stderr, flush=True)),
                    run_swarm=run_swarm, plan=plan, gds=collect(plan, store))
    header.write_section(d, workers)
    summary.write_section(d)
    task_points.write_section(d)
    reach.write_section(d)
    communication.write_section(d)
    maps = load_e4_maps(plan, store)
    message_bytes.write_section(d, maps)
    heatmaps.write_section(d, maps)
    cellsteps.write_section(d, maps)
    trail_figures.write_section(d, trails)
    study_degradation.write_section(d, plan.mode, steps=plan.steps, swarm=trails != "mass")
    study_fidelity.write_section(d, plan.fidelity)
    study_scale.write_section(d, plan.scale)
    study_homogeneity.write_section(d, [s.key for g in plan.groups for s in g.setups])  # figure 6's setups
    if plan.mode in ("quick", "full"):  # issue 12's ViBIT variants; 'tiny' (tests) skips it
        d.md += study_bytes.write_section(d.figs, quick=plan.mode == "quick", seeds=2 if plan.mode == "quick" else 30, log=d.log)
    if plan.mode in ("quick", "full"):  # issue 22's radio models; 'tiny' (tests) skips it
        d.md += study_radio.write_section(d.figs / "radio", plan.mode, log=d.log, rel="figures/radio")
    if plan.mode in ("quick", "full"):
        from .. import study_tune

        d.md += study_tune.report_lines(out)
    d.md += ["## Where our numbers differ from the paper", ""]
    d.md += summary.differences(d.gds, d.info)
    if d.problems:
        d.md += ["", "### Problems while drawing", ""] + [f"- {p}" for p in d.problems]
    d.md += ["", f"_Report drawn in {format_duration(time.monotonic() - t_start)}._", ""]
    path = out / "REPORT.md"
    path.write_text("\n".join(d.md))
    (out / "summary.json").write_text(json.dumps(summary.summary_json(plan, d.gds, d.info), indent=1, default=str))
    return path
