"""REPORT.md's title: what ran, how long, and how to read the numbers."""

from __future__ import annotations

from datetime import datetime, timezone

from ..progress import format_duration
from .data import ReportDraft


def write_section(d: ReportDraft, workers: int | None) -> None:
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
