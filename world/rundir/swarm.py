"""A swarm run's files: config, pids, each robot's final status and map, the world's and the
launcher's results, and reading them back."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .files import (
    CELLSTEPS_CSV, CELLSTEPS_NPY, CONFIG, HEATMAPS_NPZ, LOGS_DIR, PIDS, ROBOTS_CSV, ROBOTS_CSV_COLUMNS,
    ROBOTS_DIR, SUMMARY, SWARM_RESULTS, TASK_POINTS_CSV, TRAILS_NPZ, WORLD_NPZ, WORLD_RECOVERY, WORLD_TRUTH,
)
from .atomic import atomic_write, existing_dir, read_json, write_csv, write_json, write_npy, write_npz
from .mass import map_of


# -- swarm runs -------------------------------------------------------------------
def config_path(out: str | Path) -> Path:
    return Path(out) / CONFIG


def log_path(out: Path, name: str) -> Path:
    return out / LOGS_DIR / f"{name}.log"


def _robot_json(out: Path, rid: int) -> Path:
    return out / ROBOTS_DIR / f"robot_{rid}.json"


def _robot_npy(out: Path, rid: int) -> Path:
    return out / ROBOTS_DIR / f"heatmap_{rid}.npy"


def prepare_swarm_dir(out: Path) -> None:
    """Replace an earlier run's results in ``out``; nothing else there is touched."""
    for name in (*SWARM_RESULTS, *WORLD_RECOVERY):
        (out / name).unlink(missing_ok=True)
    for sub, patterns in ((ROBOTS_DIR, ("robot_*.json", "heatmap_*.npy")), (LOGS_DIR, ("*.log",))):
        d = out / sub
        d.mkdir(exist_ok=True)
        for pattern in patterns:
            for f in d.glob(pattern):
                if f.is_file():
                    f.unlink()


def write_config(out: Path, cfg: dict) -> None:
    write_json(config_path(out), cfg)


def read_config(out: str | Path) -> dict | None:
    """The run's config.json, None when it is missing or not a JSON object."""
    d = read_json(config_path(out))
    return d if isinstance(d, dict) else None


def write_pids(out: Path, pids: dict) -> None:
    write_json(out / PIDS, pids, indent=None)


def write_robot_final(out: Path, rid: int, status: dict, psi: np.ndarray | None) -> None:
    """A robot's last words: its final status and, when it has a model, its pheromone map."""
    (out / ROBOTS_DIR).mkdir(parents=True, exist_ok=True)
    write_json(_robot_json(out, rid), status, indent=None)
    if psi is not None:
        write_npy(_robot_npy(out, rid), psi.astype(np.float32))


def read_robot_status(out: Path, rid: int) -> dict | None:
    d = read_json(_robot_json(out, rid))
    return d if isinstance(d, dict) else None


def read_robot_heatmap(out: Path, rid: int) -> np.ndarray | None:
    """The robot's final map, None if it wrote none (killed) or it cannot be read."""
    try:
        return np.load(_robot_npy(out, rid))
    except (OSError, ValueError):
        return None


def write_world_results(out: Path, truth: dict, timeline: Iterable[tuple[float, int, int]], cellsteps: np.ndarray,
                        trail_times: np.ndarray, trails: np.ndarray, ids: Sequence[int], cell_size: float) -> None:
    """The world server's part: task_points.csv, cellsteps, trails.npz and world_truth.json (last:
    the launcher reads the others once it is there)."""
    out.mkdir(parents=True, exist_ok=True)
    rows = ["sim_time,robot_steps,task_points", "0.0,0,0"] + [f"{t:.4f},{k},{p}" for t, k, p in timeline]
    atomic_write(out / TASK_POINTS_CSV, "\n".join(rows) + "\n")
    write_npy(out / CELLSTEPS_NPY, cellsteps)
    np.savetxt(out / CELLSTEPS_CSV, cellsteps, fmt="%d", delimiter=",")
    write_npz(out / TRAILS_NPZ, trails=trails, sim_time=trail_times, ids=np.asarray(ids, np.int64),
              cell_size=np.float64(cell_size))
    write_json(out / WORLD_TRUTH, truth)


def read_world_truth(out: Path) -> dict:
    """world_truth.json, or {} when the world wrote none (it crashed or was never started)."""
    d = read_json(out / WORLD_TRUTH)
    return d if isinstance(d, dict) else {}


def write_swarm_summary(out: Path, summary: dict) -> None:
    write_json(out / SUMMARY, summary)


def write_robots_csv(out: Path, per_robot: list[dict]) -> None:
    """robots.csv from the summary's per_robot rows (floats rounded to 4 places)."""
    drops = sorted(per_robot[0]["dropped"]) if per_robot else []
    rows = ([p[c] if not isinstance(p[c], float) else round(p[c], 4) for c in ROBOTS_CSV_COLUMNS]
            + [p["dropped"][d] for d in drops] + [p["rss"], p["cpu_run_s"]] for p in per_robot)
    write_csv(out / ROBOTS_CSV, [*ROBOTS_CSV_COLUMNS, *(f"dropped_{d}" for d in drops), "rss", "cpu_run_s"], rows)


def write_swarm_arrays(out: Path, free: np.ndarray, rooms: np.ndarray, heatmaps: np.ndarray, ids: Sequence[int],
                       source: Sequence[str], cell_size: float, tp_times: Sequence[float], sim_time: float) -> None:
    """heatmaps.npz, and world.npz with the map, the maps and what the world wrote (cellsteps, trails)."""
    ids = np.asarray(ids, np.int64)
    write_npz(out / HEATMAPS_NPZ, heatmaps=heatmaps, ids=ids, source=np.asarray(source))
    arrays = {"free": free, "rooms": rooms, "heatmaps": heatmaps, "ids": ids, "cell_size": np.float64(cell_size),
              "tp_times": np.asarray(tp_times, np.float64), "sim_time": np.float64(sim_time)}
    if (out / CELLSTEPS_NPY).exists():
        arrays["cellsteps"] = np.load(out / CELLSTEPS_NPY)
    if (out / TRAILS_NPZ).exists():
        with np.load(out / TRAILS_NPZ) as z:
            arrays["trails"], arrays["trail_times"], arrays["trail_ids"] = z["trails"], z["sim_time"], z["ids"]
    write_npz(out / WORLD_NPZ, **arrays)


@dataclass(frozen=True, eq=False)
class SwarmRun:
    """A swarm run directory as the pictures and the report read it: world.npz and summary.json.

    Read leniently (a run cut short lacks parts; :func:`check_run_dir` is the strict reading)."""

    path: Path
    summary: dict
    free: np.ndarray | None  # None: neither world.npz nor the summary's env gives it
    rooms: np.ndarray | None
    ids: tuple[int, ...]  # the robots of heatmaps, in order
    heatmaps: np.ndarray | None  # (N, H, W) float32, NaN: no map
    cellsteps: np.ndarray | None
    tp_times: np.ndarray  # sim seconds of each task-point
    sim_time: float
    cell_size: float  # metres per cell
    trails: np.ndarray | None  # (T, M, 2) metres (x, y), NaN where a robot is absent
    trail_times: np.ndarray | None
    trail_ids: tuple[int, ...]  # the robots of trails, in order


def read_swarm_run(d: str | Path) -> SwarmRun:
    """Read a swarm run directory; FileNotFoundError without world.npz (the launcher's last file)."""
    d = existing_dir(d)
    if not (d / WORLD_NPZ).exists():
        raise FileNotFoundError(f"{d}: no {WORLD_NPZ} of a swarm run")
    summary = read_json(d / SUMMARY)
    summary = summary if isinstance(summary, dict) else {}
    with np.load(d / WORLD_NPZ, allow_pickle=False) as z:
        a = {k: z[k] for k in z.files}
    free, rooms = a.get("free"), a.get("rooms")
    if free is None:
        gm = map_of(summary)
        free, rooms = (gm.free, gm.rooms) if gm is not None else (None, None)

    def ids(key: str) -> tuple[int, ...]:
        return tuple(a[key].tolist()) if key in a else ()

    return SwarmRun(d, summary, free, rooms, ids("ids"), a.get("heatmaps"), a.get("cellsteps"),
                    a.get("tp_times", np.zeros(0)), float(np.max(a.get("sim_time", 0.0), initial=0.0)),
                    float(a.get("cell_size", 1.0)), a.get("trails"), a.get("trail_times"), ids("trail_ids"))
