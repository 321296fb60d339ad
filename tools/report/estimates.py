"""Wall-clock estimates of what ``pherocom reproduce`` does after the sweep, one per section."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from pherocom.world import rundir

from .. import study_bytes, study_degradation, study_fidelity, study_homogeneity, study_radio, study_scale
from .plan import Plan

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


def runs_rule_sections(plan: Plan) -> bool:
    """Does the plan run the ViBIT-bytes and radio sections (whose estimates rule_timing prices)?"""
    return plan.mode in ("quick", "full")


def section_estimates(plan: Plan, trails: str = "auto", out_dir: str | Path | None = None,
                      swarm: bool = True, figure_s: float | None = None,
                      rules: dict[tuple[str, str], float] | None = None) -> list[tuple[str, float]]:
    """(name, wall seconds) of everything after the sweep, one entry per section: the plan line
    states each and their sum. A new section adds its own estimate function here. ``figure_s``:
    :func:`reference_figure_seconds` measured now; ``rules``: the ViBIT rules' and radio models'
    cost measured now (rule_timing.rule_costs)."""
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
        ("ViBIT bytes", study_bytes.estimate_seconds(plan.mode == "quick", 2 if plan.mode == "quick" else 30,
                                                     cost=rules) if runs_rule_sections(plan) else 0.0),
        ("radio models", study_radio.estimate_seconds(plan.mode, cost=rules) if runs_rule_sections(plan) else 0.0),
    ]
