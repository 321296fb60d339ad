"""Report section: task-points against bytes per dissemination (ViBIT variants, issue 12).

Points of the Pareto figure, per environment (E1/3/552, E4/12/552):

* the paper's full window at r_t = 0..20 (bytes grow with the square of r_t);
* the 'delta' variant (agent/vibit_delta.py) at the headline radius: its default rule (no periodic
  full window) and, for comparison, a full window every K disseminations besides;
* the 'sync' variant (agent/vibit_sync.py, a delta kept exact by acknowledgements on the broadcasts)
  at a few radii (``SYNC_RADII``, the headline one among them): its own curve next to the full
  window's;
* the full window at a few precisions (qbits; the mass engine merges exact values, so there
  qbits moves the bytes only, not the task-points);
* the full window, 'delta' and 'sync' under 10 % and 30 % loss per 100-byte frame.

Every point is a mass run of the lockstep engine with world/vibit_bytes.py's byte count (the wire's
encoder kernels, hash-sampled: ``BYTES_EVERY``) over several seeds. Bytes are shown signed (as
the swarm sends them: 65 bytes of signature per frame) and unsigned. Results go to a CSV
(one row per run, the cache: a point already in it is not run again) and a PNG per environment.

``python -m pherocom.tools.study_bytes OUT [--quick] [--seeds N]`` runs it alone.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pherocom.agent.vibit_rule import DEFAULT_GAP, DEFAULT_PERIOD, DEFAULT_REPEAT, VibitRule
from pherocom.world.mass import MassConfig, run_many
from pherocom.world.stats import spread

BYTES_EVERY = 64  # count the bytes of 1 dissemination in 64 (hash-sampled, unbiased)
FIELDS = ("env", "robots", "strategies", "radius", "steps", "vibit", "delta_period", "delta_gap", "qbits",
          "frame_loss", "seed", "task_points", "bytes_per_dissemination", "bytes_per_dissemination_unsigned",
          "frames_per_dissemination", "full_fraction", "lost_receptions", "cells_received", "aggregations",
          "delta_repeat")
# seconds of one robot-step on the loaded 2-core box, measured: full window at r_t 13 / delta /
# sync at r_t 13. Sync's kernel alone is 1.0-1.3x delta's (quick E4 points side by side, 1 thread);
# end to end the quick section's sync points took 23.6 s more (48 s against 25 without them, load
# 2.7-3.5), and 2.2e-5 puts that increment at the same estimate/wall ratio as the rest (16 s / 25 s)
_ROBOT_STEP_S = {"full": 1.4e-5, "delta": 1.2e-5, "sync": 2.2e-5}
# 'sync' at radius r costs about _SYNC_FIXED + (1 - _SYNC_FIXED) * (r / 13)**2 of its r_t-13 cost
# (timed at E4 r_t 2/6/13/20: 0.31, 0.47, 1, 2.1): its acks and base are per message, not per cell
_SYNC_FIXED = 0.25
# radii of the sync curve, the headline radius added (quick / full)
SYNC_RADII = {True: (2, 6, 13, 20), False: (2, 4, 6, 9, 13, 16, 20)}
# variants with delta_period / delta_gap / delta_repeat; the others store them as 0
_DELTA_PARAMS = ("delta",)
_COMPILE_S = 30.0
LOSSY = "disc, frame loss"  # a cost key (tools/report/rule_timing.py): with frame loss every message received is sized


@dataclass(frozen=True)
class Point:
    env: str
    robots: int
    radius: int
    vibit: str = "full"
    delta_period: int = DEFAULT_PERIOD
    delta_gap: int = DEFAULT_GAP
    delta_repeat: int = DEFAULT_REPEAT
    qbits: int | None = None
    frame_loss: float = 0.0
    strategies: str = "552"
    steps: int | None = None

    def config(self, seeds: tuple[int, ...]) -> MassConfig:
        return MassConfig.of(env=self.env, robots=self.robots, strategies=self.strategies, radius=self.radius,
                             steps=self.steps, seeds=seeds, qbits=self.qbits, frame_loss=self.frame_loss,
                             vibit=VibitRule(self.vibit, self.delta_period, self.delta_gap, self.delta_repeat),
                             bytes_every=BYTES_EVERY)

    def key(self) -> tuple:
        c = self.config((1,))
        return (c.gridmap.name, c.n_robots, self.strategies, self.radius, c.n_steps, self.vibit,
                self.delta_period if self.vibit in _DELTA_PARAMS else 0,
                self.delta_gap if self.vibit in _DELTA_PARAMS else 0,
                c.wire_qbits, self.frame_loss, self.delta_repeat if self.vibit in _DELTA_PARAMS else 0)


SETUPS = {"E1": (3, 6), "E4": (12, 13)}  # env -> (robots, headline radius)


def points(env: str, quick: bool) -> list[Point]:
    robots, r = SETUPS[env]
    steps = (2000 if env == "E1" else 12000) if quick else None
    base = Point(env, robots, r, steps=steps)
    radii = (0, 2, 6, 13, 20) if quick else tuple(range(0, 21))
    out = [replace(base, radius=k) for k in radii]
    out += [replace(base, vibit="delta", delta_period=p) for p in ((DEFAULT_PERIOD,) if quick else (DEFAULT_PERIOD, 20))]
    out += [replace(base, vibit="sync", radius=k) for k in sorted(set(SYNC_RADII[quick]) | {r})]
    out += [replace(base, qbits=q) for q in ((10,) if quick else (8, 10, 12, 16))]
    losses = (0.3,) if quick else (0.1, 0.3)
    out += [replace(base, frame_loss=p) for p in losses]
    out += [replace(base, vibit=v, frame_loss=p) for v in ("delta", "sync") for p in losses]
    # once each: measure() would run a repeated point twice (E1's qbits 12 is its sweep's precision)
    once: dict[tuple, Point] = {}
    for p in out:
        once.setdefault(p.key(), p)
    return list(once.values())


def estimate_seconds(quick: bool, seeds: int, workers: int = 2,
                     cost: dict[tuple[str, str], float] | None = None) -> float:
    """Cost of the section on ``workers`` cores (the reproduce plan line). ``cost``: seconds per
    robot-step of each (rule, radio or LOSSY) at E4 r_t 13 measured now (tools/report/rule_timing.py; its
    kernels are then compiled), else the constants."""
    total = 0.0
    for env in SETUPS:
        for p in points(env, quick):
            c = p.config((1,))
            scale = ((p.radius / 13) ** 2 if p.vibit == "full"  # merges grow with the window
                     else _SYNC_FIXED + (1 - _SYNC_FIXED) * (p.radius / 13) ** 2 if p.vibit == "sync" else 1.0)
            per = cost[(p.vibit, LOSSY if p.frame_loss else "disc")] if cost else _ROBOT_STEP_S[p.vibit]
            total += c.n_steps * c.n_robots * per * max(0.1, scale) * seeds
    # plus compiling the variant's kernels when numba's cache (one folder per source, see
    # pherocom/__init__.py) has none yet: 21 s measured at load 0.6, 0 once cached
    return total / max(1, workers) + (0.0 if cost or _kernels_cached() else _COMPILE_S)


def _kernels_cached() -> bool:
    """Whether numba's on-disk cache already holds world/vibit_*.py's kernels for this source."""
    d = os.environ.get("NUMBA_CACHE_DIR")
    return bool(d) and any(Path(d).glob("world_*/vibit_*.nbi"))


def _row(p: Point, cfg: MassConfig, r) -> dict:
    v = r.vibit or {}
    return {"env": cfg.gridmap.name, "robots": cfg.n_robots, "strategies": p.strategies, "radius": p.radius,
            "steps": cfg.n_steps, "vibit": p.vibit, "delta_period": p.key()[6], "delta_gap": p.key()[7],
            "qbits": cfg.wire_qbits, "frame_loss": p.frame_loss, "seed": r.seed, "task_points": r.task_points,
            **{k: v.get(k) for k in ("bytes_per_dissemination", "bytes_per_dissemination_unsigned",
                                     "frames_per_dissemination", "full_fraction", "lost_receptions")},
            "cells_received": int(r.cells_received.sum()), "aggregations": int(r.aggregations.sum()),
            "delta_repeat": p.key()[10]}


def _rkey(row: dict) -> tuple:
    # 'sync' rows store period, gap and repeat as 0, as 'full' ones do (Point.key)
    return (row["env"], int(row["robots"]), row["strategies"], int(row["radius"]), int(row["steps"]), row["vibit"],
            int(row["delta_period"]), int(row["delta_gap"]), int(row["qbits"]), float(row["frame_loss"]),
            int(row.get("delta_repeat") or (1 if row["vibit"] == "delta" else 0)))  # rows before it: the rule of repeat 1


def load_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def measure(pts: list[Point], seeds: tuple[int, ...], csv_path: Path, workers: int | None = None,
            log: Callable[[str], None] = print) -> list[dict]:
    """Run every point over ``seeds`` not yet in the CSV (appending as runs finish); all rows."""
    if csv_path.exists() and csv_path.open().readline().strip().split(",") != list(FIELDS):
        csv_path.rename(csv_path.with_suffix(".before.csv"))  # another layout (an older rule): kept aside
    rows = load_rows(csv_path)
    have = {(_rkey(r), int(r["seed"])) for r in rows}
    new = not csv_path.exists()
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    with csv_path.open("a", newline="") as f:
        w = csv.DictWriter(f, FIELDS)
        if new:
            w.writeheader()
        for k, p in enumerate(pts):
            todo = tuple(s for s in seeds if (p.key(), s) not in have)
            if not todo:
                continue
            cfg = p.config(todo)
            log(f"study_bytes: point {k + 1}/{len(pts)} {p.env} r_t={p.radius} {p.vibit} "
                f"qbits={cfg.wire_qbits} loss={p.frame_loss:g}: {len(todo)} seeds")
            for r in run_many(cfg, workers):
                row = _row(p, cfg, r)
                w.writerow(row)
                f.flush()
                rows.append({k2: str(v) for k2, v in row.items()})
    return rows


def aggregate(rows: list[dict]) -> dict[tuple, dict]:
    """Per point: n, task-points mean/se, bytes signed and unsigned (means)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(_rkey(r), []).append(r)
    out = {}
    for key, rs in groups.items():
        tp = np.array([float(r["task_points"]) for r in rs])

        def mean(name):
            v = [float(r[name]) for r in rs if r[name] not in ("", "None")]
            return float(np.mean(v)) if v else math.nan
        s = spread(tp)
        out[key] = {"n": len(rs), "tp": s.mean, "se": s.se, "sd": s.sd,
                    "bytes": mean("bytes_per_dissemination"), "unsigned": mean("bytes_per_dissemination_unsigned"),
                    "full_fraction": mean("full_fraction"), "lost": mean("lost_receptions")}
    return out


def figure(env_rows: dict[tuple, dict], path: Path, title: str) -> Path:
    """Task-points (mean +- SE) against signed bytes per dissemination, one series per kind."""
    from .plots import _finish, _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.2, 4.6))
    series: dict[str, list] = {}
    for key, a in sorted(env_rows.items(), key=lambda kv: (kv[0][3], kv[0][6])):
        _, _, _, radius, _, vibit, period, _, qbits, loss, _ = key
        if loss:
            name = f"{vibit}, {loss:.0%} loss per frame"
        elif vibit == "delta":
            name = "delta (periods of full windows)"
        elif vibit == "sync":
            name = "sync, r_t " + _radii_label(env_rows, "sync")
        elif key[8] != _default_qbits(env_rows, key):
            name = "full window, other qbits"
        else:
            name = "full window, r_t " + _radii_label(env_rows, "full")
        series.setdefault(name, []).append((a["bytes"], a["tp"], a["se"], radius, period, qbits, vibit, loss))
    for name in sorted(series, key=lambda n: _series_rank(n, series[n][0])):
        sweep = name.startswith(("full window, r", "sync, r"))
        pts = sorted(series[name], key=(lambda p: p[3]) if sweep else None)  # a radius sweep: in radius order
        x, y, e = (np.array([p[i] for p in pts]) for i in range(3))
        _, _, _, _, _, _, vibit, loss = pts[0]
        other_q = name.startswith("full window, other")
        if other_q:
            mark = "^-"
        elif loss:
            mark = "v" if loss < 0.2 else "X"  # the variant's colour, one marker per loss rate
        else:
            mark = {"full": "o-", "delta": "s-", "sync": "D-"}.get(vibit, "d-")
        colour = "tab:green" if other_q else _COLOURS.get(vibit)
        ax.errorbar(x, y, yerr=e, fmt=mark, color=colour, ms=4 if loss == 0 else 6, capsize=2, lw=1.2, label=name)
        for p in pts:
            tag = (f"r{p[3]}" if sweep else f"K{p[4]}" if name.startswith("delta (")
                   else f"q{p[5]}" if "qbits" in name else "")
            if tag:  # sync's tags above its points, the full window's below: the two curves cross
                ax.annotate(tag, (p[0], p[1]), fontsize=6, color=colour, textcoords="offset points",
                            xytext=(3, 4) if vibit == "sync" else (3, -8))
    ax.set_xscale("symlog", linthresh=100)
    ax.set_xlabel("bytes per dissemination (signed frames; unsigned = 65 fewer)")
    ax.set_ylabel("task-points per run")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _finish(fig, path, dpi=110)


_COLOURS = {"full": "tab:blue", "delta": "tab:orange", "sync": "tab:red"}  # a variant's colour, lossy points too


def _series_rank(name: str, p: tuple) -> tuple:
    """Legend order: the lossless curves (full, delta, sync, other qbits), then the lossy points."""
    vibit, loss = p[6], p[7]
    known = vibit in _COLOURS and not name.startswith("full window, other")
    return (loss > 0, loss, ("full", "delta", "sync").index(vibit) if known else 3)


def _radii_label(env_rows: dict, vibit: str) -> str:
    """'0..20' (the lossless radius sweep of ``vibit`` at the sweep's precision), or one radius."""
    r = sorted({k[3] for k in env_rows if k[5] == vibit and k[9] == 0 and (vibit != "full" or k[8] == _default_qbits(env_rows, k))})
    return f"{r[0]}..{r[-1]}" if len(r) > 1 else f"{r[0]}" if r else ""


def _default_qbits(env_rows: dict, key: tuple) -> int:
    """The precision of the r_t sweep (the one most points share)."""
    q = [k[8] for k in env_rows if k[5] == "full" and k[9] == 0]
    return max(set(q), key=q.count)


def write_section(out: Path, quick: bool, seeds: int, workers: int | None = None,
                  log: Callable[[str], None] = print) -> list[str]:
    """Run what is missing, draw the figures; returns the report's markdown lines."""
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "bytes_study.csv"
    pts = [p for env in SETUPS for p in points(env, quick)]
    rows = measure(pts, tuple(range(1, seeds + 1)), csv_path, workers, log)
    agg = aggregate(rows)
    md = ["## Bytes against task-points: ViBIT variants (issue 12)", "",
          "Each point: mean task-points (± SE) over the seeds against the mean bytes per dissemination, "
          f"counted with the wire's encoder on 1 dissemination in {BYTES_EVERY} (hash-sampled). "
          "'delta' (agent/vibit_delta.py) sends the cells that rose in its last 2 messages (further back on "
          "meeting a robot again after a gap), the cells that entered its window, nothing while nobody is "
          "in range, and two full windows on meeting a robot unheard for 50 steps; K = a full window every "
          "K disseminations besides (0: none, the default). 'sync' (agent/vibit_sync.py) is a delta kept exact "
          "by acknowledgements on the broadcasts: each message names, for the robots its sender heard in "
          "the last 3 steps, the latest counter taken and the one each is in step at, and carries every "
          "cell that rose (or entered its window) since the oldest in-step counter of its hearers, except "
          "those a neighbour told it (no echo), or the whole window to a hearer never in step (no K, no "
          "gap; README: at E4/12/r_t 13 the full window's task-points for 159 bytes signed over 60 + 60 "
          "seeds). qbits moves only the bytes here: the mass engine merges exact values. Per-point rows: "
          f"[{csv_path.name}]({csv_path.name}).", ""]
    for env in SETUPS:
        sub = {k: v for k, v in agg.items() if k[0] == env}
        if not sub:
            continue
        robots = SETUPS[env][0]
        png = figure(sub, out / f"bytes_pareto_{env}.png", f"{env}, {robots} robots, 552")
        _csv_points(sub, png.with_suffix(".csv"))
        md += [f"![bytes against task-points, {env}]({png.name})", "", *table(sub), ""]
    return md


def _csv_points(sub: dict, path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["env", "robots", "radius", "steps", "vibit", "delta_period", "qbits", "frame_loss", "runs",
                    "task_points_mean", "task_points_se", "bytes_signed", "bytes_unsigned", "full_fraction"])
        for k, a in sorted(sub.items()):
            w.writerow([k[0], k[1], k[3], k[4], k[5], k[6], k[8], k[9], a["n"], round(a["tp"], 3), round(a["se"], 3),
                        round(a["bytes"], 1), round(a["unsigned"], 1), round(a["full_fraction"], 4)])


def table(sub: dict) -> list[str]:
    lines = ["| r_t | variant | qbits | frame loss | runs | task-points | bytes signed | unsigned | full windows |",
             "|---|---|---|---|---|---|---|---|---|"]
    for k, a in sorted(sub.items(), key=lambda kv: (kv[0][9], kv[0][5], kv[0][3], kv[0][6], kv[0][8])):
        var = f"delta K={k[6]}" if k[5] == "delta" else "sync" if k[5] == "sync" else "full"
        lines.append(f"| {k[3]} | {var} | {k[8]} | {k[9]:.0%} | {a['n']} | {a['tp']:.2f} ± {a['se']:.2f} | "
                     f"{a['bytes']:.0f} | {a['unsigned']:.0f} | {a['full_fraction']:.1%} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--workers", type=int, default=None)
    a = ap.parse_args(argv)
    seeds = a.seeds or (2 if a.quick else 30)
    print(f"estimated {estimate_seconds(a.quick, seeds):.0f} s")
    md = write_section(Path(a.out), a.quick, seeds, a.workers)
    (Path(a.out) / "bytes_study.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

