"""The report's figures (the paper's figures 6-14), drawn with matplotlib's Agg backend: ours in
blue, the paper's numbers in red. Each function takes plain arrays or GroupData and a path, and
returns the path of the PNG it wrote."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..paper import CODE_NAMES, PAPER_HEADLINE, PAPER_READING
from ..plots import _finish, _plt, _wall_rgba, plot_heatmaps, plot_trails

if TYPE_CHECKING:
    from .data import GroupData

DPI = 110
OURS = "#1f77b4"
PAPER = "#d62728"


def _save(fig, path: Path) -> Path:
    return _finish(fig, path, dpi=DPI)


def fig_task_points(gds: Sequence[GroupData], path: Path, title: str) -> Path:
    """Figure 6: task-points vs r_t, ours (mean +- SE) and the paper's, with both IACA-DI lines."""
    plt = _plt()
    n = len(gds)
    fig, axes = plt.subplots(1, n, figsize=(4.6 * n, 3.9), squeeze=False)
    inf_x = 21.5
    for ax, gd in zip(axes[0], gds):
        fin = sorted(gd.finite(gd.ours).items())
        if fin:
            x = [r for r, _ in fin]
            y = np.array([v["mean"] for _, v in fin])
            e = np.array([v["se"] for _, v in fin])
            ax.fill_between(x, y - e, y + e, color=OURS, alpha=0.18, lw=0)
            ax.plot(x, y, "o-", color=OURS, ms=3.5, lw=1.6, label=f"PheroCom, ours ({gd.n_seeds} seeds, ±SE)")
        if gd.our_inf:
            v = gd.our_inf
            ax.errorbar([inf_x], [v["mean"]], yerr=[v["se"]], fmt="s", color=OURS, ms=5, capsize=3,
                        label="ours, r_t = ∞ (whole map)")
        if gd.our_iaca:
            v = gd.our_iaca
            ax.axhspan(v["mean"] - v["se"], v["mean"] + v["se"], color=OURS, alpha=0.10, lw=0)
            ax.axhline(v["mean"], color=OURS, ls="--", lw=1.3, label="IACA-DI, ours")
        rf = sorted(gd.finite(gd.ref).items())
        if rf:
            x = [r for r, _ in rf]
            y = np.array([v.task_points_mean for _, v in rf])
            e = np.array([v.task_points_se for _, v in rf])
            ax.fill_between(x, y - e, y + e, color=PAPER, alpha=0.12, lw=0)
            ax.plot(x, y, "^--", color=PAPER, ms=3, lw=1.2, label="PheroCom, paper (100 runs)")
        if "iaca" in gd.ref:
            ax.axhline(gd.ref["iaca"].task_points_mean, color=PAPER, ls=":", lw=1.6, label="IACA-DI, paper")
        if gd.group.config == ("E4", 36) and not gd.ref:
            ax.plot([9], [PAPER_HEADLINE["E4_36_tp_r9"]], "*", color=PAPER, ms=11,
                    label="paper's text: ≈585 at r_t = 9")
        rr = gd.our_reach()
        pr = PAPER_READING.get(gd.group.config)
        if rr is not None:
            ax.axvline(rr, color=OURS, lw=0.9, alpha=0.6)
            ax.annotate(f"ours {rr}", (rr, 0.98), xycoords=("data", "axes fraction"), color=OURS,
                        fontsize=7, va="top", ha="right" if (pr is None or rr <= pr) else "left",
                        xytext=(-2 if (pr is None or rr <= pr) else 2, 0), textcoords="offset points")
        if pr is not None:
            ax.axvline(pr, color=PAPER, lw=0.9, alpha=0.5, ls="-.")
            left = rr is not None and rr > pr
            ax.annotate(f"paper {pr}", (pr, 0.91 if rr == pr else 0.98), xycoords=("data", "axes fraction"),
                        color=PAPER, fontsize=7, va="top", ha="right" if left else "left",
                        xytext=(-2 if left else 2, 0), textcoords="offset points")
        ticks = list(range(0, 21, 2)) + [inf_x]
        ax.set_xticks(ticks, [str(t) for t in range(0, 21, 2)] + ["∞"])
        ax.set_xlim(-0.7, inf_x + 0.8)
        ax.set_xlabel("transmission radius r_t")
        ax.set_ylabel("task-points")
        ax.set_title(CODE_NAMES.get(gd.group.code, gd.group.code), fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, loc="lower right")
    fig.text(0.5, 0.005, "vertical lines: first r_t reaching IACA-DI (ours: within one SE; paper: its own reading)",
             ha="center", va="bottom", fontsize=7, color="0.35")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return _save(fig, path)


def fig_communication(gds: Sequence[GroupData], path: Path, title: str) -> Path:
    """Figure 7: transmissions and data per r_t as % of IACA-DI's, ours and the paper's."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.9))
    markers = {"222": "o", "555": "s", "552": "D"}
    drew = False
    for gd in gds:
        ia_a, ia_c, _ = gd.iaca_comm()
        m = markers.get(gd.group.code, "o")
        fin = sorted((r, v) for r, v in gd.finite(gd.ours).items() if r > 0)
        if fin and ia_a > 0:
            x = [r for r, _ in fin]
            a1.plot(x, [100 * v["aggregations_mean"] / ia_a for _, v in fin], m + "-", ms=3, color=OURS,
                    alpha=0.9, label=f"ours {gd.group.code}")
            a2.plot(x, [100 * v["cells_received_mean"] / ia_c for _, v in fin], m + "-", ms=3, color=OURS,
                    alpha=0.9, label=f"ours {gd.group.code}")
            drew = True
        rf = sorted((r, v) for r, v in gd.finite(gd.ref).items() if r > 0)
        if rf and "iaca" in gd.ref:
            ia = gd.ref["iaca"]
            x = [r for r, _ in rf]
            a1.plot(x, [100 * v.aggregations_mean / ia.aggregations_mean for _, v in rf], m + "--", ms=3,
                    color=PAPER, alpha=0.8, label=f"paper {gd.group.code}")
            a2.plot(x, [100 * v.cells_received_mean / ia.cells_received_mean for _, v in rf], m + "--", ms=3,
                    color=PAPER, alpha=0.8, label=f"paper {gd.group.code}")
            drew = True
    from matplotlib.ticker import FuncFormatter, NullFormatter

    for ax, what in ((a1, "transmissions (accepted aggregations)"), (a2, "data (cells received)")):
        ax.axhline(100, color="k", lw=0.8, ls=":", label="IACA-DI = 100%")
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}%"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("transmission radius r_t")
        ax.set_ylabel(f"{what}\n% of IACA-DI")
        ax.grid(alpha=0.3)
        ax.set_xlim(0.5, 20.5)
        if drew:
            ax.legend(fontsize=6.5, ncol=2)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def fig_boxes(data: dict[str, Sequence[float]], path: Path, title: str, ylabel: str,
              refs: dict[str, float] | None = None) -> Path:
    """Figure 8: per-robot box plots (one box per series), the paper's value as a marker."""
    plt = _plt()
    names = list(data)
    fig, ax = plt.subplots(figsize=(max(5.0, 2.2 * len(names)), 4.0))
    vals = [np.asarray(data[k], float) for k in names]
    ax.boxplot(vals, showmeans=True)
    ax.set_xticks(range(1, len(names) + 1), names, fontsize=8)
    for i, k in enumerate(names, start=1):
        if refs and k in refs:
            ax.plot([i], [refs[k]], "*", color=PAPER, ms=12, label="paper" if i == 1 else None)
        v = vals[i - 1]
        if v.size:
            ax.annotate(f"mean {v.mean():.0f}", (i, float(np.median(v))), xytext=(28, 0), textcoords="offset points",
                        fontsize=7, color=OURS)
    if refs:
        ax.legend(fontsize=8)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, axis="y")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def _map_ax(ax, data, free, vmin=None, vmax=None):
    im = ax.imshow(np.ma.masked_array(data, ~free), cmap="viridis", vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.imshow(_wall_rgba(free), interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])
    return im


def fig_heatmaps(heat: np.ndarray, free: np.ndarray, path: Path, title: str) -> Path:
    """Figure 9: every robot's final pheromone map (log colour scale), drawn by tools/plots.py."""
    return Path(plot_heatmaps(heat, free, path, scale="log", title=title))


def fig_cellsteps(ph: np.ndarray, ia: np.ndarray, free: np.ndarray, path: Path, title: str,
                  names: tuple[str, str]) -> tuple[Path, dict]:
    """Figure 10: cellsteps of PheroCom and IACA-DI and the histogram of |difference| per free cell."""
    plt = _plt()
    fig = plt.figure(figsize=(13, 3.8))
    gs = fig.add_gridspec(1, 3, width_ratios=[1.5, 1.5, 1.0])
    vmax = float(max(ph[free].max(), ia[free].max(), 1e-9))
    a0 = fig.add_subplot(gs[0])
    a1 = fig.add_subplot(gs[1])
    a2 = fig.add_subplot(gs[2])
    vmin = float(min(ph[free].min(), ia[free].min()))
    im = _map_ax(a0, ph, free, vmin=vmin, vmax=vmax)
    _map_ax(a1, ia, free, vmin=vmin, vmax=vmax)
    a0.set_title(names[0], fontsize=9)
    a1.set_title(names[1], fontsize=9)
    fig.colorbar(im, ax=[a0, a1], shrink=0.85, label="robot-steps per cell")
    d = np.abs(ph - ia)[free]
    a2.hist(d, bins=40, color=OURS, alpha=0.85)
    a2.set_xlabel("|cellsteps PheroCom - IACA-DI| per free cell")
    a2.set_ylabel("cells")
    a2.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    mean_cell = float(ph[free].mean())
    info = {"mean_abs_diff": float(d.mean()), "median_abs_diff": float(np.median(d)), "max_abs_diff": float(d.max()),
            "mean_cellsteps": mean_cell, "rel_mean_abs_diff": float(d.mean() / mean_cell) if mean_cell else math.nan,
            "corr": float(np.corrcoef(ph[free], ia[free])[0, 1]) if d.size > 1 and ph[free].std() and ia[free].std() else math.nan}
    return _save(fig, path), info


def fig_trails(trails: np.ndarray, free: np.ndarray, path: Path, title: str, cell_size: float = 1.0,
               rooms=None) -> Path:
    """Figures 11-14: the paths (x, y) of the robots, one colour each, drawn by tools/plots.py."""
    return Path(plot_trails(trails, free, path, cell_size=cell_size, title=title, rooms=rooms))
