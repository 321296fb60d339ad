"""Either kind of run directory, and the checker that says which file is missing or malformed."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from .files import (
    CONFIG, HEATMAPS_NPZ, Kind, MASS_SEED_ARRAYS, PIDS, ROBOTS_CSV, ROBOTS_CSV_COLUMNS, RUNS_COLUMNS, RUNS_CSV,
    RunDirError, SUMMARY, SWARM_FILES, TRAILS_NPZ, WORLD_ARRAYS, WORLD_NPZ, WORLD_TRUTH,
)
from .atomic import existing_dir, read_json
from .mass import MassRun, seed_of, read_mass_run, seed_name
from .swarm import SwarmRun, read_swarm_run


# -- either kind ------------------------------------------------------------------------
def run_kind(d: str | Path) -> Kind:
    """'mass' (seed_* files or folders) or 'swarm' (world.npz); FileNotFoundError otherwise."""
    d = existing_dir(d)
    if any(seed_of(p) is not None for p in d.glob("seed_*")):
        return "mass"
    if (d / WORLD_NPZ).exists():
        return "swarm"
    raise FileNotFoundError(f"{d}: no seed_*.npz, seed_*/ or {WORLD_NPZ} to draw")


def read_run(d: str | Path) -> MassRun | SwarmRun:
    return read_mass_run(d) if run_kind(d) == "mass" else read_swarm_run(d)


# -- the checker ------------------------------------------------------------------
def _need(ok: bool, d: Path, name: str, what: str) -> None:
    if not ok:
        raise RunDirError(f"{d}: {name}: {what}")


def _need_json(d: Path, name: str) -> dict:
    obj = read_json(d / name)
    _need(isinstance(obj, dict), d, name, "missing or not a JSON object")
    return obj


def _need_npz(d: Path, name: str, keys: Iterable[str]) -> dict[str, np.ndarray]:
    _need((d / name).is_file(), d, name, "missing")
    try:
        with np.load(d / name, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise RunDirError(f"{d}: {name}: unreadable ({e})") from None
    missing = [k for k in keys if k not in a]
    _need(not missing, d, name, f"no {', '.join(missing)}")
    return a


def _need_csv_rows(d: Path, name: str, header: Sequence[str], rows: int) -> None:
    _need((d / name).is_file(), d, name, "missing")
    lines = (d / name).read_text().splitlines()
    _need(bool(lines) and lines[0].split(",")[: len(header)] == list(header), d, name,
          f"header is not {','.join(header)}")
    _need(len(lines) - 1 == rows, d, name, f"{len(lines) - 1} rows, expected {rows}")


def _check_mass_seed(d: Path, seed: int, robots: int, steps: int | None) -> None:
    name = seed_name(seed)
    if (d / name).is_dir():
        for f in ("cellsteps.csv", "tp_steps.csv", "heatmap_r00.csv"):
            _need((d / name / f).is_file(), d, f"{name}/{f}", "missing")
        return
    a = _need_npz(d, f"{name}.npz", MASS_SEED_ARRAYS)
    hw = a["free"].shape
    _need(a["cellsteps"].shape == hw and a["rooms"].shape == hw, d, f"{name}.npz", "cellsteps/rooms/free shapes differ")
    _need(a["heatmaps"].ndim == 3 and a["heatmaps"].shape[1:] == hw, d, f"{name}.npz", "heatmaps are not (N, H, W)")
    _need(a["aggregations"].shape == (robots,), d, f"{name}.npz", f"aggregations are not one per robot ({robots})")
    if "trails" in a:
        _need(a["trails"].shape[1:] == (robots, 2) and (steps is None or len(a["trails"]) == steps), d,
              f"{name}.npz", f"trails are not ({steps}, {robots}, 2)")


def _check_mass(d: Path) -> MassRun:
    s = _need_json(d, SUMMARY)
    seeds = s.get("seeds")
    _need(isinstance(seeds, list) and bool(seeds), d, SUMMARY, "no seeds")
    _need_csv_rows(d, RUNS_CSV, RUNS_COLUMNS, len(seeds))
    for seed in seeds:
        _check_mass_seed(d, seed, int(s.get("robots") or 0), s.get("steps"))
    return read_mass_run(d)


def _check_swarm(d: Path) -> SwarmRun:
    for name in SWARM_FILES:
        _need((d / name).is_file(), d, name, "missing")
    for name in (CONFIG, PIDS, WORLD_TRUTH):
        _need_json(d, name)
    s = _need_json(d, SUMMARY)
    _need_csv_rows(d, ROBOTS_CSV, ROBOTS_CSV_COLUMNS, len(s.get("per_robot") or []))
    tr = _need_npz(d, TRAILS_NPZ, ("trails", "sim_time", "ids", "cell_size"))["trails"]
    _need(tr.ndim == 3 and tr.shape[2] == 2, d, TRAILS_NPZ, f"trails are not (T, N, 2) but {tr.shape}")
    _need_npz(d, HEATMAPS_NPZ, ("heatmaps", "ids", "source"))
    w = _need_npz(d, WORLD_NPZ, WORLD_ARRAYS)
    _need(w["heatmaps"].ndim == 3 and w["heatmaps"].shape[1:] == w["free"].shape, d, WORLD_NPZ,
          "heatmaps are not (N, H, W)")
    return read_swarm_run(d)


def check_run_dir(d: str | Path, kind: Kind) -> MassRun | SwarmRun:
    """Check that ``d`` holds a whole run of ``kind`` and read it; RunDirError names the first bad file."""
    d = Path(d)
    if not d.is_dir():
        raise RunDirError(f"{d}: not a folder")
    if kind == "mass":
        return _check_mass(d)
    if kind == "swarm":
        return _check_swarm(d)
    raise ValueError(f"kind must be 'mass' or 'swarm', got {kind!r}")
