"""Report section (vi): coverage homogeneity, and one metric that joins it with task-points.

The paper's conclusion asks for one figure of merit that combines how evenly a team covers the
environment with how often it completes the surveillance task. Ours:

* **Coverage homogeneity** of a run, from its cellsteps (robot-steps ended on each cell):
  ``H = clip(1 - CV, 0, 1)``, CV the coefficient of variation (population standard deviation /
  mean) of the visit counts of the free cells. H = 1: every free cell visited equally often;
  H = 0: CV >= 1 (most visits on a few cells). Walls are left out; doorways are free cells.
* **Task-points, normalised**: a configuration's mean task-points divided by the best mean of
  the configurations of the same environment and team size (the curves of one figure 6).
* **Combined**: the harmonic mean ``2 H T / (H + T)`` of the mean H over the seeds and the
  normalised task-points T: high only when both are high.

The sweep stores H per run (tools/sweep.py computes it from each run's cellsteps; the column is
NULL for runs stored before it existed, which this section leaves out).

>>> import numpy as np
>>> free = np.array([[True, True, False, True]])
>>> homogeneity(np.array([[5, 5, 99, 5]]), free)
1.0
>>> round(homogeneity(np.array([[1, 3, 0, 2]]), free), 3)     # CV = 0.816/2
0.592
>>> homogeneity(np.array([[0, 0, 0, 9]]), free), homogeneity(np.zeros((1, 4)), free)
(0.0, 0.0)
>>> harmonic(0.5, 1.0), harmonic(0.0, 1.0)
(0.6666666666666666, 0.0)
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pherocom.world.stats import spread

QUICK_SECONDS = 5.0  # the section reads the store and draws one figure per configuration


def homogeneity(cellsteps: np.ndarray, free: np.ndarray) -> float:
    """1 - coefficient of variation of the free cells' visit counts, clipped to [0, 1]."""
    v = np.asarray(cellsteps, np.float64)[np.asarray(free, bool)]
    if v.size == 0 or v.mean() <= 0:
        return 0.0
    return float(min(1.0, max(0.0, 1.0 - v.std() / v.mean())))


def harmonic(a: float, b: float) -> float:
    return 2 * a * b / (a + b) if a + b > 0 else 0.0


@dataclass(frozen=True)
class Ranked:
    """One configuration (setup) of the sweep with its two metrics and their harmonic mean."""

    config: str  # env/robots
    key: str
    code: str
    radius: str
    runs: int  # runs with a stored homogeneity
    task_points: float  # mean over all its runs
    tp_norm: float
    homogeneity: float  # mean H
    homogeneity_se: float
    combined: float


def rank(store, keys) -> dict[str, list[Ranked]]:
    """Per env/robots: the setups of ``keys`` with their metrics, best combined first."""
    rows: dict[str, list[tuple]] = {}
    setups = {s["key"]: s for s in store.setups()}
    for k in keys:
        s = setups.get(k)
        runs = list(store.runs(k)) if s else []
        hs = [r["homogeneity"] for r in runs if r["homogeneity"] is not None]
        if not runs or not hs:
            continue
        tp = float(np.mean([r["task_points"] for r in runs]))
        h = np.asarray(hs, float)
        se = spread(h).se
        rows.setdefault(f"{s['env']}/{s['robots']}", []).append((k, s["strategies"], s["radius"], h.size, tp,
                                                                 float(h.mean()), se))
    out = {}
    for cfg, lst in rows.items():
        best = max(t[4] for t in lst) or 1.0
        ranked = [Ranked(cfg, k, c, r, n, tp, tp / best, h, se, harmonic(h, tp / best))
                  for k, c, r, n, tp, h, se in lst]
        out[cfg] = sorted(ranked, key=lambda x: -x.combined)
    return out


def write_csv(ranked: dict[str, list[Ranked]], path: Path) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["config", "rank", "key", "strategies", "radius", "runs", "task_points_mean", "task_points_norm",
                    "homogeneity_mean", "homogeneity_se", "combined_harmonic"])
        for cfg, lst in ranked.items():
            for i, r in enumerate(lst, 1):
                w.writerow([cfg, i, r.key, r.code, r.radius, r.runs, f"{r.task_points:.3f}", f"{r.tp_norm:.4f}",
                            f"{r.homogeneity:.4f}", f"{r.homogeneity_se:.4f}", f"{r.combined:.4f}"])
    return path


def figure(ranked: dict[str, list[Ranked]], path: Path) -> Path:
    """Per configuration: homogeneity against normalised task-points, one point per setup, with
    lines of equal harmonic mean; the best three named."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(ranked)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 4.0), squeeze=False)
    t = np.linspace(0.01, 1, 200)
    for ax, (cfg, lst) in zip(axes[0], ranked.items()):
        for c in (0.4, 0.6, 0.8):  # H with harmonic(H, T) = c
            h = c * t / (2 * t - c)
            ok = (h > 0) & (h <= 1) & (2 * t > c)
            ax.plot(t[ok], h[ok], color="0.85", lw=0.8)
            if ok.any():
                ax.text(t[ok][-1], h[ok][-1], f" {c:g}", color="0.6", fontsize=7, va="bottom")
        for code in sorted({r.code for r in lst}):
            pts = [r for r in lst if r.code == code]
            ax.scatter([r.tp_norm for r in pts], [r.homogeneity for r in pts], s=14, label=code)
        for r in lst[:3]:
            ax.annotate(f"{r.code} r={r.radius}", (r.tp_norm, r.homogeneity), fontsize=7,
                        xytext=(3, 3), textcoords="offset points")
        ax.set_title(f"{cfg}", fontsize=9)
        ax.set_xlabel("task-points / best of the configuration")
        ax.set_ylabel("coverage homogeneity 1 - CV")
        ax.set_xlim(0, 1.05)
        ax.legend(fontsize=7, title="code", title_fontsize=7)
    fig.suptitle("coverage homogeneity vs task-points (grey: equal harmonic mean)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def estimate_seconds(n_configs: int) -> float:
    """Wall seconds of the section: reading the store and one figure (the runs are the sweep's)."""
    return QUICK_SECONDS + 1.5 * n_configs


def write_section(d, keys) -> None:
    """Section (vi) of REPORT.md (``d`` is tools/report/draft.Draft); the ranking goes to d.info too."""
    d.md += ["## Coverage homogeneity and one combined metric (paper's future work vi)", "",
             "**Coverage homogeneity** H of a run = 1 − CV of the free cells' cellsteps (visit counts), clipped to "
             "[0, 1]; CV = population standard deviation / mean. **T** = mean task-points / the best mean among the "
             "setups of the same environment and team size. **Combined** = harmonic mean 2HT/(H+T) of mean H and T. "
             "Every setup of the sweep is ranked within its configuration.", ""]
    ranked = rank(d.store, keys)
    if not ranked:
        d.md += ["No runs with a stored homogeneity (runs stored before it existed have none): rerun the sweep "
                 "into a fresh store.", ""]
        return
    csv_path = write_csv(ranked, d.figs / "fig_vi_homogeneity_ranking.csv")
    p = d.figure(figure, ranked, d.figs / "fig_vi_homogeneity_ranking.png")
    d.image("homogeneity vs task-points", p)
    d.md += [f"All setups ranked: `{os.path.relpath(csv_path, d.out)}`. The five best of each configuration:", "",
             "| configuration | rank | code | r_t | runs | task-points | T | H ± SE | combined |",
             "|---|---:|---|---|---:|---:|---:|---:|---:|"]
    for cfg, lst in ranked.items():
        for i, r in enumerate(lst[:5], 1):
            d.md.append(f"| {cfg} | {i} | {r.code} | {r.radius} | {r.runs} | {r.task_points:.1f} | {r.tp_norm:.3f} "
                        f"| {r.homogeneity:.3f} ± {r.homogeneity_se:.3f} | {r.combined:.3f} |")
    d.md += [""]
    d.info["homogeneity_top"] = {cfg: [(r.code, r.radius, round(r.combined, 4)) for r in lst[:5]]
                                 for cfg, lst in ranked.items()}

