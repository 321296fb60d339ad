"""A mass run's files: per-seed arrays, the summary and runs.csv, and reading them back."""

from __future__ import annotations

import csv
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from .files import RUNS_COLUMNS, RUNS_CSV, SUMMARY
from .atomic import existing_dir, read_json, write_csv, write_json, write_npz


# -- mass runs ------------------------------------------------------------------------
class MassResult(Protocol):
    """What :func:`write_mass_seed` needs of one seed's run (world.mass.RunResult)."""

    seed: int
    cellsteps: np.ndarray
    heatmaps: np.ndarray
    tp_steps: np.ndarray
    aggregations: np.ndarray
    cells_received: np.ndarray
    disseminations: np.ndarray
    trails: np.ndarray | None


def seed_name(seed: int) -> str:
    """>>> seed_name(7)
    'seed_0007'
    """
    return f"seed_{int(seed):04d}"


def write_mass_seed(out: Path, r: MassResult, free: np.ndarray, rooms: np.ndarray, fmt: str = "npz") -> None:
    """One seed's arrays, written the moment its run finishes (an interrupt keeps them)."""
    arrays = {"cellsteps": r.cellsteps, "heatmaps": r.heatmaps, "tp_steps": r.tp_steps,
              "aggregations": r.aggregations, "cells_received": r.cells_received,
              "disseminations": r.disseminations, "free": free, "rooms": rooms}
    if r.trails is not None:
        arrays["trails"] = r.trails
    if fmt == "npz":
        write_npz(out / f"{seed_name(r.seed)}.npz", **arrays)
        return
    d = out / seed_name(r.seed)
    d.mkdir(exist_ok=True)
    np.savetxt(d / "cellsteps.csv", r.cellsteps, fmt="%d", delimiter=",")
    np.savetxt(d / "tp_steps.csv", r.tp_steps, fmt="%d", delimiter=",")
    for k, h in enumerate(r.heatmaps):
        np.savetxt(d / f"heatmap_r{k:02d}.csv", h, fmt="%.6g", delimiter=",")
    if r.trails is not None:
        np.savetxt(d / "trails.csv", r.trails.reshape(r.trails.shape[0], -1), fmt="%d", delimiter=",")


def write_mass_summary(out: Path, runs: Iterable[Mapping], summary: dict) -> None:
    """runs.csv (one row per seed, from RunResult.as_dict) and summary.json."""
    write_csv(out / RUNS_CSV, RUNS_COLUMNS, ([d[c] for c in RUNS_COLUMNS] for d in runs))
    write_json(out / SUMMARY, summary)


@dataclass(frozen=True, eq=False)
class MassSeed:
    """One seed's arrays of a mass run directory."""

    seed: int
    cellsteps: np.ndarray | None
    heatmaps: np.ndarray | None
    tp_steps: np.ndarray
    trails: np.ndarray | None  # (T, N, 2) int cells (x, y)

    @property
    def name(self) -> str:
        return seed_name(self.seed)


@dataclass(frozen=True, eq=False)
class MassRun:
    """A mass run directory: its summary, the map and every seed found (sorted)."""

    path: Path
    summary: dict
    seeds: tuple[MassSeed, ...]
    free: np.ndarray | None  # None: neither the files nor the summary's env/map give it
    rooms: np.ndarray | None

    @property
    def steps(self) -> int | None:
        return self.summary.get("steps")


def seed_of(p: Path) -> int | None:
    tail = p.name[len("seed_"):].removesuffix(".npz")
    return int(tail) if p.name.startswith("seed_") and tail.isdigit() else None


def _seed_npz(f: Path) -> tuple[MassSeed, np.ndarray | None, np.ndarray | None]:
    with np.load(f) as z:
        s = MassSeed(seed_of(f), z.get("cellsteps"), z.get("heatmaps"), z.get("tp_steps", np.zeros(0, np.int64)),
                     z.get("trails"))
        return s, z.get("free"), z.get("rooms")


def _csv(p: Path, ndmin: int = 2) -> np.ndarray | None:
    return np.loadtxt(p, delimiter=",", ndmin=ndmin) if p.exists() else None


def _seed_csv(d: Path) -> MassSeed:
    hm = [np.loadtxt(p, delimiter=",", ndmin=2) for p in sorted(d.glob("heatmap_r*.csv"))]
    tp = _csv(d / "tp_steps.csv", ndmin=1)
    tr = _csv(d / "trails.csv")
    trails = tr.reshape(tr.shape[0], -1, 2).astype(np.int64) if tr is not None and tr.size else None
    return MassSeed(seed_of(d), _csv(d / "cellsteps.csv"), np.stack(hm) if hm else None,
                    tp if tp is not None else np.zeros(0), trails)


def map_of(summary: dict):
    """The map a summary names (its ``map`` file, else its ``env``), None if it cannot be loaded."""
    from ..maps import load_env, load_map_file

    for load, arg in ((load_map_file, summary.get("map")), (load_env, summary.get("env"))):
        if arg:
            try:
                return load(arg)
            except Exception:  # noqa: BLE001 - the map may have moved: try the next source
                pass
    return None


def read_mass_run(d: str | Path) -> MassRun:
    """Read a mass run directory (npz or csv format); FileNotFoundError when it holds no seed."""
    d = existing_dir(d)
    summary = read_json(d / SUMMARY)
    summary = summary if isinstance(summary, dict) else {}
    seeds, free, rooms = [], None, None
    npz = sorted(f for f in d.glob("seed_*.npz") if seed_of(f) is not None)
    for f in npz:
        s, fr, ro = _seed_npz(f)
        seeds.append(s)
        if free is None and fr is not None:
            free, rooms = fr, ro
    if not npz:
        seeds = [_seed_csv(p) for p in sorted(d.glob("seed_*")) if p.is_dir() and seed_of(p) is not None]
    if not seeds:
        raise FileNotFoundError(f"{d}: no seed_*.npz or seed_*/ of a mass run")
    if free is None:
        gm = map_of(summary)
        if gm is not None:
            free, rooms = gm.free, gm.rooms
    return MassRun(d, summary, tuple(seeds), free, rooms)
