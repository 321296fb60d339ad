"""Pictures of a run without rerun: PNGs like the paper's figures (matplotlib, Agg).

Every map picture keeps the map's aspect: the PNG is W:H (a grid of n maps is
``cols*W : rows*H``), with margins taken in the same proportion on both axes so
the map panels themselves are W:H too.

Pure functions from arrays to files:

- :func:`plot_task_points` -- cumulative task-points over time (one line per run)
- :func:`plot_cellsteps` -- robot-steps spent on each cell
- :func:`plot_heatmaps` -- every robot's final pheromone map in one grid
- :func:`plot_trails` -- every robot's path, one colour per robot
- :func:`write_run_pictures` -- all of the above for a run directory

>>> import numpy as np, tempfile, pathlib
>>> free = np.ones((4, 6), bool); free[0, :] = False
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> p = plot_cellsteps(np.arange(24).reshape(4, 6), free, d / "c.png")
>>> png_size(p)            # (width, height) in pixels: the map's 6:4
(900, 600)
>>> robot_colors(3)[0].tolist()
[31, 119, 180]
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from pherocom.world import rundir
from pherocom.world.stats import spread

__all__ = [
    "robot_colors", "colors_of", "png_size", "plot_task_points", "plot_cellsteps", "plot_heatmaps",
    "plot_trails", "write_run_pictures",
]

# matplotlib's tab10 then the light half of tab20: one colour per robot, shared with rerun_log.
_PALETTE = np.array([
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
    (174, 199, 232), (255, 187, 120), (152, 223, 138), (255, 152, 150), (197, 176, 213),
    (196, 156, 148), (247, 182, 210), (199, 199, 199), (219, 219, 141), (158, 218, 229),
], dtype=np.uint8)

WALL_RGB = (0.25, 0.25, 0.28)
DPI = 100
_MAX_W_IN, _MAX_H_IN = 9.0, 9.0  # largest figure (inches)


def robot_colors(n: int) -> np.ndarray:
    """(n, 3) uint8 colours, one per robot, cycling after 20 (golden-angle hues beyond)."""
    n = int(n)
    if n <= len(_PALETTE):
        return _PALETTE[:n].copy()
    out = np.empty((n, 3), np.uint8)
    out[: len(_PALETTE)] = _PALETTE
    import colorsys

    for k in range(len(_PALETTE), n):
        h = (k * 0.618033988749895) % 1.0
        out[k] = [int(255 * c) for c in colorsys.hsv_to_rgb(h, 0.65, 0.9)]
    return out


def colors_of(ids: Sequence[int]) -> np.ndarray:
    """(len(ids), 3) uint8: robot ``i``'s colour is the same in every picture and recording.

    >>> colors_of([2, 0]).tolist() == robot_colors(3)[[2, 0]].tolist(), colors_of([]).shape
    (True, (0, 3))
    """
    ids = [int(i) for i in ids]
    return robot_colors(max(ids) + 1)[ids] if ids else np.zeros((0, 3), np.uint8)


def png_size(path: str | Path) -> tuple[int, int]:
    """(width, height) of a PNG from its header (no image library needed)."""
    with open(path, "rb") as f:
        head = f.read(24)
    if head[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path} is not a PNG")
    return struct.unpack(">II", head[16:24])


# -- figure layout -----------------------------------------------------------

def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _map_figure(h: int, w: int, rows: int = 1, cols: int = 1, *, cbar: bool = True, title: bool = True):
    """A figure of exact aspect (cols*w):(rows*h) holding rows x cols map panels of aspect w:h.

    The same fraction of the figure goes to margins horizontally and vertically,
    so the panel area keeps the figure's aspect. Returns (fig, axes list, cbar_ax).
    """
    plt = _plt()
    aspect = (cols * w) / (rows * h)
    fw = _MAX_W_IN
    fh = fw / aspect
    if fh > _MAX_H_IN:
        fh = _MAX_H_IN
        fw = fh * aspect
    # keep small maps readable: at least ~4 in on the short side
    s = max(1.0, 4.0 / min(fw, fh))
    fw, fh = fw * s, fh * s
    # the figure is rounded to whole pixels; keep the ratio exact by choosing width first
    px_w = int(round(fw * DPI))
    px_h = max(1, int(round(px_w / aspect)))
    fig = plt.figure(figsize=(px_w / DPI, px_h / DPI), dpi=DPI)
    # margins as fractions: left+right == bottom+top, so panels stay w:h
    m_total = 0.16 if cbar else 0.10
    left, right = (0.02, m_total - 0.02) if cbar else (0.05, 0.05)
    top = 0.08 if title else 0.04
    bottom = m_total - top
    gx, gy = 0.06, 0.06 + (0.08 if rows * cols > 1 else 0.0)  # panel gaps (fraction of a cell)
    cw = (1 - left - right) / cols
    ch = (1 - bottom - top) / rows
    shrink = 1 - max(gx, gy) if rows * cols > 1 else 1.0
    axes = []
    for i in range(rows * cols):
        r, c = divmod(i, cols)
        pw, ph = cw * shrink, ch * shrink
        x0 = left + c * cw + (cw - pw) / 2
        y0 = 1 - top - (r + 1) * ch + (ch - ph) * 0.15
        ax = fig.add_axes((x0, y0, pw, ph))
        ax.set_xticks([])
        ax.set_yticks([])
        axes.append(ax)
    cax = fig.add_axes((1 - right + 0.025, bottom + 0.1 * (1 - bottom - top), 0.025, 0.8 * (1 - bottom - top))) if cbar else None
    return fig, axes, cax


def _finish(fig, path: str | Path, dpi: int = DPI) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=dpi)  # never bbox_inches='tight': it would change the aspect
    _plt().close(fig)
    return p


def _wall_rgba(free: np.ndarray) -> np.ndarray:
    rgba = np.zeros(free.shape + (4,), np.float32)
    rgba[~free] = (*WALL_RGB, 1.0)
    return rgba


def _show_map(ax, data, free, **kw):
    h, w = free.shape
    im = ax.imshow(np.ma.masked_array(data, ~free), extent=(0, w, h, 0), interpolation="nearest", aspect="auto", **kw)
    ax.imshow(_wall_rgba(free), extent=(0, w, h, 0), interpolation="nearest", aspect="auto")
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    return im


def _as_free(free, shape=None) -> np.ndarray:
    if free is None:
        if shape is None:
            raise ValueError("need the map's free cells (or a shape)")
        return np.ones(shape, bool)
    f = np.asarray(free, dtype=bool)
    if f.ndim != 2:
        raise ValueError(f"free must be (H, W), got shape {f.shape}")
    return f


# -- the pictures ---------------------------------------------------------------

def plot_task_points(tp_times, path: str | Path, *, total: float | None = None, xlabel: str = "step",
                     labels: Sequence[str] | None = None, title: str | None = None) -> Path:
    """Cumulative task-points against time.

    ``tp_times``: the times (steps, or sim seconds) at which each task-point was
    scored -- one array, or a list of arrays (one per seed/run). ``total`` is
    the run's length (the x-axis end).
    """
    plt = _plt()
    runs = [np.asarray(tp_times, dtype=float)] if _is_flat(tp_times) else [np.asarray(t, dtype=float) for t in tp_times]
    end = float(total) if total else max([float(t.max()) for t in runs if t.size] or [1.0])
    fig = plt.figure(figsize=(8, 4.5), dpi=DPI)
    ax = fig.add_axes((0.1, 0.13, 0.85, 0.77))
    many = len(runs) > 10
    for k, t in enumerate(runs):
        t = np.sort(t[np.isfinite(t)])
        xs = np.concatenate([[0.0], t, [end]])
        ys = np.concatenate([[0], np.arange(1, t.size + 1), [t.size]])
        kw = {"color": "tab:blue", "alpha": 0.25, "lw": 0.8} if many else {"lw": 1.4}
        lab = labels[k] if labels is not None and k < len(labels) else (None if many or len(runs) == 1 else f"run {k + 1}")
        ax.step(xs, ys, where="post", label=lab, **kw)
    if many:
        s = spread([t.size for t in runs])
        ax.set_title(title or f"task-points over {len(runs)} runs: mean {s.mean:.1f} ± {s.sd:.1f}")
    else:
        ax.set_title(title or ("task-points: " + ", ".join(str(int(t.size)) for t in runs)))
        if len(runs) > 1 or labels:
            ax.legend(loc="upper left", fontsize=8)
    ax.set_xlim(0, end)
    ax.set_ylim(bottom=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("task-points (cumulative)")
    ax.grid(alpha=0.3)
    return _finish(fig, path)


def _is_flat(x) -> bool:
    if isinstance(x, np.ndarray):
        return x.ndim <= 1 and x.dtype != object
    x = list(x)
    return not x or np.isscalar(x[0])


def plot_cellsteps(cellsteps, free, path: str | Path, *, title: str | None = None, cmap: str = "viridis") -> Path:
    """Robot-steps spent on each cell (walls grey)."""
    c = np.asarray(cellsteps, dtype=float)
    free = _as_free(free, c.shape)
    if c.shape != free.shape:
        raise ValueError(f"cellsteps {c.shape} and map {free.shape} differ")
    h, w = free.shape
    fig, (ax,), cax = _map_figure(h, w)
    im = _show_map(ax, c, free, cmap=cmap, vmin=0, vmax=max(1.0, float(c[free].max()) if free.any() else 1.0))
    fig.colorbar(im, cax=cax, label="robot-steps")
    fig.suptitle(title or f"cellsteps ({int(c.sum()):,} robot-steps)", y=0.985, fontsize=11)
    return _finish(fig, path)


def plot_heatmaps(heatmaps, free, path: str | Path, *, scale: str = "linear", psi_min: float = 1e-5,
                  title: str | None = None, names: Sequence[str] | None = None, cmap: str = "inferno",
                  ids=None) -> Path:
    """Every robot's pheromone map in one grid (``heatmaps`` (N, H, W) or (H, W)).

    ``scale='linear'`` (default) colours psi from the lowest to the highest
    value on free cells over all robots (one colour scale for every panel);
    ``'log'`` colours log10(psi) from psi_min to 1, which reads as time since
    the last visit (psi decays geometrically).
    """
    from matplotlib.colors import LogNorm, Normalize

    hm = np.asarray(heatmaps, dtype=float)
    if hm.ndim == 2:
        hm = hm[None]
    if hm.ndim != 3:
        raise ValueError(f"heatmaps must be (N, H, W), got {hm.shape}")
    n, h, w = hm.shape
    free = _as_free(free, (h, w))
    cols = max(1, min(n, math.ceil(math.sqrt(n * h / w))))
    rows = math.ceil(n / cols)
    fig, axes, cax = _map_figure(h, w, rows, cols)
    vals = hm[:, free] if free.any() else hm.reshape(n, -1)
    vals = vals[np.isfinite(vals)]  # a robot whose map never arrived is NaN
    lo, hi = (float(vals.min()), float(vals.max())) if vals.size else (psi_min, 1.0)
    if hi <= lo:
        lo, hi = min(lo, 0.0), max(hi, lo + 1e-9)
    if scale == "log":
        norm = LogNorm(vmin=max(psi_min, min(lo, 0.1)), vmax=1.0)
    elif scale == "linear":
        norm = Normalize(vmin=lo, vmax=hi)
    else:
        raise ValueError(f"scale must be 'linear' or 'log', got {scale!r}")
    im = None
    colors = robot_colors(n) / 255.0
    if ids is not None:
        ids = [int(i) for i in ids]
        colors = colors_of(ids) / 255.0
        names = names if names is not None else [f"robot {i}" for i in ids]
    for k, ax in enumerate(axes):
        if k >= n:
            ax.axis("off")
            continue
        im = _show_map(ax, np.clip(hm[k], psi_min, 1.0), free, cmap=cmap, norm=norm)
        if not np.isfinite(hm[k]).any():
            ax.text(0.5, 0.5, "no map", transform=ax.transAxes, ha="center", va="center", color="grey")
        ax.set_title(names[k] if names is not None else f"robot {k}", fontsize=9, color=colors[k] * 0.8, pad=2)
        for s in ax.spines.values():
            s.set_edgecolor(colors[k])
            s.set_linewidth(2)
    fig.colorbar(im, cax=cax, label="pheromone psi" + (" (log)" if scale == "log" else ""))
    fig.suptitle(title or f"final pheromone map of each robot ({n})", y=0.985, fontsize=11)
    return _finish(fig, path)


def plot_trails(trails, free, path: str | Path, *, cell_size: float = 1.0,
                title: str | None = None, max_points: int = 200_000, rooms=None, ids=None) -> Path:
    """Every robot's path, one colour per robot.

    ``trails`` is (T, N, 2) in (x, y) order, as every file stores them: integer
    cells (the mass engine) or floats (positions in map units, ``cell_size`` map
    units per cell: the swarm's metres). NaN rows are gaps (robot absent). Cell
    positions are drawn at cell centres. Of a long run only the last
    ``max_points / N`` positions per robot are drawn (thinning would draw
    jumps through walls); the title says so. ``ids`` names the robots of the N columns
    (colours follow the id, as in rerun).
    """
    plt = _plt()
    from matplotlib.collections import LineCollection

    tr = np.asarray(trails)
    if tr.ndim != 3 or tr.shape[2] != 2:
        raise ValueError(f"trails must be (T, N, 2), got {tr.shape}")
    free = _as_free(free)
    h, w = free.shape
    t, n, _ = tr.shape
    xy = tr.astype(float) / float(cell_size)
    on_cells = np.issubdtype(tr.dtype, np.integer)
    if on_cells:
        xy = xy + 0.5  # cell centres
    keep = max(2, int(max_points) // max(1, n))
    first = max(0, t - keep)
    xy = xy[first:]
    fig, (ax,), _ = _map_figure(h, w, cbar=False)
    bg = np.ones(free.shape + (3,), np.float32)
    if rooms is not None:
        r = np.asarray(rooms)
        bg[(r == 0) & free] = (0.93, 0.93, 0.93)
    bg[~free] = WALL_RGB
    ax.imshow(bg, extent=(0, w, h, 0), interpolation="nearest", aspect="auto")
    ids = list(range(n)) if ids is None else [int(i) for i in ids]
    colors = colors_of(ids) / 255.0
    alpha = float(np.clip(2000.0 / max(1, t - first), 0.12, 0.85))
    # on cells, each robot is drawn a little off the cell centre; all segments go in one
    # shuffled collection, so that no robot hides the others where paths overlap
    off = (np.arange(n) - (n - 1) / 2) * min(0.5 / max(n, 1), 0.12) if on_cells else np.zeros(n)
    all_segs, all_cols = [], []
    ends = []
    for k in range(n):
        p = xy[:, k] + off[k]
        fin = p[np.isfinite(p).all(axis=1)]
        if len(fin):
            ends.append((k, fin[0], fin[-1]))
        if len(p) < 2:
            continue
        segs = np.stack([p[:-1], p[1:]], axis=1)
        segs = segs[np.isfinite(segs).all(axis=(1, 2))]
        all_segs.append(segs)
        all_cols.append(np.repeat(colors[k][None], len(segs), axis=0))
    if all_segs:
        segs = np.concatenate(all_segs)
        cols = np.concatenate(all_cols)
        perm = np.random.default_rng(0).permutation(len(segs))
        ax.add_collection(LineCollection(segs[perm], colors=cols[perm], linewidths=1.2, alpha=alpha))
    for k, p0, p1 in ends:
        ax.plot(*p0, marker="o", ms=7, mfc="white", mec=colors[k], mew=2, zorder=5)
        ax.plot(*p1, marker="o", ms=7, color=colors[k], mec="black", mew=0.8, zorder=6)
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    handles = [plt.Line2D([], [], color=colors[k], lw=2, label=f"robot {ids[k]}") for k in range(n)]
    if n <= 12:
        ax.legend(handles=handles, loc="lower right", fontsize=7, framealpha=0.8, ncol=1 if n <= 4 else 2)
    what = "steps" if on_cells else "samples"
    span = f"{t:,} {what}" if first == 0 else f"last {t - first:,} of {t:,} {what}"
    fig.suptitle(title or f"trails ({n} robots, {span}; ○ start, ● end)", y=0.985, fontsize=11)
    return _finish(fig, path)


# -- run directories --------------------------------------------------------------

class _Run(NamedTuple):
    """What the pictures draw of one seed (mass) or of the run (swarm)."""

    name: str
    cellsteps: np.ndarray | None
    heatmaps: np.ndarray | None
    tp_times: np.ndarray
    trails: np.ndarray | None  # (T, N, 2) (x, y): cells (mass) or metres (swarm)
    cell_size: float = 1.0
    heat_ids: Sequence[int] | None = None  # the robots of heatmaps and trails (None: 0..N-1)
    trail_ids: Sequence[int] | None = None


def _runs_of(run: rundir.MassRun | rundir.SwarmRun) -> tuple[list[_Run], float | None, str]:
    """(runs, the x-axis end of task-points, its label) of a run directory."""
    if isinstance(run, rundir.MassRun):
        runs = [_Run(s.name, s.cellsteps, s.heatmaps, s.tp_steps, s.trails) for s in run.seeds]
        return runs, run.steps, "step"
    one = _Run("swarm", run.cellsteps, run.heatmaps, run.tp_times, run.trails, run.cell_size,
               run.ids or None, run.trail_ids or None)
    return [one], run.sim_time or None, "sim time (s)"


def _ids_for(ids: Sequence[int] | None, n: int) -> list[int] | None:
    return list(ids) if ids is not None and len(ids) == n else None


def write_run_pictures(run_dir: str | Path, *, max_seeds: int = 3) -> list[Path]:
    """Write the PNGs of a run directory into it; returns the paths written.

    ``task_points.png`` (every run overlaid), ``cellsteps.png`` (summed over
    runs), and for the first run ``heatmaps.png`` and ``trails.png`` (when
    trails were recorded). With several seeds, each of the first ``max_seeds``
    also gets ``seed_NNNN_cellsteps.png``, and the 2nd.. ``max_seeds``-th
    ``seed_NNNN_heatmaps.png`` / ``seed_NNNN_trails.png``.
    """
    d = Path(run_dir)
    run = rundir.read_run(d)
    runs, total, time_label = _runs_of(run)
    free, rooms = run.free, run.rooms
    if free is None:
        shape = next((r.cellsteps.shape for r in runs if r.cellsteps is not None), None)
        free = np.ones(shape, bool) if shape else None
    written: list[Path] = []
    tps = [np.asarray(r.tp_times, dtype=float) for r in runs]
    labels = [r.name for r in runs] if 1 < len(runs) <= 10 else None
    written.append(plot_task_points(tps, d / "task_points.png", total=total, xlabel=time_label, labels=labels))
    if free is None:
        return written
    cs = [r.cellsteps for r in runs if r.cellsteps is not None]
    if cs:
        title = None if len(cs) == 1 else f"cellsteps summed over {len(cs)} runs"
        written.append(plot_cellsteps(np.sum(cs, axis=0), free, d / "cellsteps.png", title=title))
    for i, r in enumerate(runs[: max(1, max_seeds)]):
        # the first run's pictures have plain names; the next runs' carry their name
        prefix = "" if i == 0 else f"{r.name}_"
        tag = f" ({r.name})" if len(runs) > 1 else ""
        if len(runs) > 1 and r.cellsteps is not None:
            written.append(plot_cellsteps(r.cellsteps, free, d / f"{r.name}_cellsteps.png", title=f"cellsteps{tag}"))
        if r.heatmaps is not None and r.heatmaps.size:
            hm_ids = _ids_for(r.heat_ids, len(r.heatmaps.reshape(-1, *free.shape)))
            written.append(plot_heatmaps(r.heatmaps, free, d / f"{prefix}heatmaps.png", ids=hm_ids,
                                         title=f"final pheromone map of each robot{tag}"))
        if r.trails is not None and r.trails.size:
            written.append(plot_trails(r.trails, free, d / f"{prefix}trails.png", cell_size=r.cell_size, rooms=rooms,
                                       ids=_ids_for(r.trail_ids, r.trails.shape[1]),
                                       title=f"trails{tag}" if tag else None))
    return written
