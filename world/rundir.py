"""The run directory: the one module that knows its files, writes them and reads them back.

Every file is written atomically (a temporary file and a rename: a reader, or an interrupt, never
sees half a file), JSON is read back leniently (missing or unreadable is "nothing there"), and
:func:`check_run_dir` says which file of a finished run is missing or malformed.

Cells and trails, in every file: ``(x, y)``, x the column and y the row (agent/cell.py); grids
indexed by cell (free, rooms, cellsteps, heatmaps) are ``[y, x]`` as numpy images are.

Mass run (``pherocom mass --out DIR``, deploy/mass_cmd.py)
  summary.json       the JSON summary (same object as ``--json``)
  runs.csv           one row per seed: :data:`RUNS_COLUMNS`
  seed_NNNN.npz      per seed: :data:`MASS_SEED_ARRAYS` (cellsteps (H, W), heatmaps (N, H, W),
                     tp_steps, per-robot counters, the map's free/rooms) and with ``--trails``
                     trails (T, N, 2) int cells (x, y) after each step
  seed_NNNN/         (``--format csv``) cellsteps.csv, tp_steps.csv, heatmap_rNN.csv, trails.csv
                     (T rows of x0, y0, x1, y1, ...); the map comes from summary.json's env/map
  *.png              pictures (tools/plots.py)

Swarm run (``pherocom swarm --out DIR``, deploy/swarm.py; files of :data:`SWARM_FILES`)
  config.json        the run configuration (launcher), read by every child
  pids.json          the processes of the run (launcher)
  world_truth.json   ground truth: sim_seconds, task_points, tp_times, steps_by_robot, physics,
                     final_cells (world server)
  task_points.csv    sim_time, robot_steps, task_points per scored task-point (world server)
  cellsteps.npy/.csv robot-steps per cell, (H, W) (world server)
  trails.npz         trails (T, N, 2) float32 metres (x, y), NaN where a robot is absent;
                     sim_time (T,), ids (N,), cell_size (world server)
  robots/robot_<id>.json, robots/heatmap_<id>.npy   each robot's final status and map (robot)
  summary.json       the JSON summary (also ``--json``), robots.csv per-robot counters,
                     heatmaps.npz (heatmaps (N, H, W) float32, NaN: no map; ids; source), and
                     world.npz: everything the pictures draw, :data:`WORLD_ARRAYS` (launcher)
  logs/<name>.log    each child's output
  world_checkpoint.npz, world_journal.bin   the world's recovery files while it runs: a snapshot
                     of its ground truth every half wall second and a journal of every step end
                     since (world server; :func:`write_world_checkpoint`, :class:`WorldJournal`);
                     a restarted world resumes from them; removed when the world ends cleanly
  keys/robot_<id>.key  each robot id's private ViBIT signing key, mode 0600 in a 0700 folder
                     (launcher, through transport/auth.py; their public halves are in config.json)

>>> import tempfile
>>> d = Path(tempfile.mkdtemp())
>>> write_json(d / "a.json", {"x": 1}); read_json(d / "a.json"), read_json(d / "none.json")
({'x': 1}, None)
>>> write_npz(d / "b.npz", y=np.arange(3)); np.load(d / "b.npz")["y"].tolist()
[0, 1, 2]
>>> sorted(p.name for p in d.iterdir())  # no temporary file left behind
['a.json', 'b.npz']
>>> check_run_dir(d, "mass")
Traceback (most recent call last):
...
pherocom.world.rundir.RunDirError: ...: summary.json: missing or not a JSON object
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

Kind = Literal["mass", "swarm"]

# -- file names -----------------------------------------------------------------
SUMMARY = "summary.json"
RUNS_CSV = "runs.csv"
CONFIG = "config.json"
PIDS = "pids.json"
WORLD_TRUTH = "world_truth.json"
TASK_POINTS_CSV = "task_points.csv"
CELLSTEPS_NPY = "cellsteps.npy"
CELLSTEPS_CSV = "cellsteps.csv"
TRAILS_NPZ = "trails.npz"
HEATMAPS_NPZ = "heatmaps.npz"
WORLD_NPZ = "world.npz"
ROBOTS_CSV = "robots.csv"
ROBOTS_DIR = "robots"
LOGS_DIR = "logs"
AUTH_DIR = "auth"  # zenoh credentials, written and read by transport/credentials.py (0600 files, 0700 dir)
KEYS_DIR = "keys"  # written and read by transport/auth.py (private keys: never another writer)
SECRET_DIRS = (AUTH_DIR, KEYS_DIR)  # removed when the run ends, unless --keep-secrets


def remove_secrets(out: Path) -> list[str]:
    """Remove a finished run's secrets (its zenoh credentials, join files and ViBIT private keys);
    the names of the folders that were there.

    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp()); (d / AUTH_DIR).mkdir(); _ = (d / AUTH_DIR / "world.json").write_text("{}")
    >>> remove_secrets(d), (d / AUTH_DIR).exists(), remove_secrets(d)
    (['auth'], False, [])
    """
    import shutil

    gone = []
    for name in SECRET_DIRS:
        d = Path(out) / name
        if d.is_dir():
            shutil.rmtree(d, ignore_errors=True)
            gone.append(name)
    return gone
WORLD_CHECKPOINT = "world_checkpoint.npz"
WORLD_JOURNAL = "world_journal.bin"
WORLD_RECOVERY = (WORLD_CHECKPOINT, WORLD_JOURNAL)  # only while a world runs (not part of a finished run)

RUNS_COLUMNS = ("seed", "task_points", "aggregations", "cells_received", "disseminations", "wall_seconds")
MASS_SEED_ARRAYS = ("cellsteps", "heatmaps", "tp_steps", "aggregations", "cells_received", "disseminations",
                    "free", "rooms")  # and "trails" when recorded
# a swarm run's results; a new run in the same folder replaces them (and rewrites config.json)
SWARM_RESULTS = (SUMMARY, ROBOTS_CSV, TASK_POINTS_CSV, CELLSTEPS_NPY, CELLSTEPS_CSV, HEATMAPS_NPZ, TRAILS_NPZ,
                 WORLD_NPZ, WORLD_TRUTH, PIDS)
SWARM_FILES = (CONFIG, *SWARM_RESULTS)
# world.npz: always these; cellsteps, trails, trail_times and trail_ids when the world wrote its part
WORLD_ARRAYS = ("free", "rooms", "heatmaps", "ids", "cell_size", "tp_times", "sim_time")
ROBOTS_CSV_COLUMNS = ("id", "pid", "alive", "restarts", "steps", "steps_per_s", "disseminations", "bytes_sent",
                      "aggregations", "bytes_received", "cells_received", "messages_heard", "bytes_heard", "blocked",
                      "ring_full")  # then dropped_<cause> per cause, rss, cpu_run_s


class RunDirError(ValueError):
    """A run directory that lacks a file, or holds a malformed one (the message names it)."""


# -- atomic writers and the lenient reader ----------------------------------------------
def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write ``path`` via a temporary file in the same directory and a rename."""
    path = Path(path)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    try:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json(path: str | Path, obj: Any, indent: int | None = 1) -> None:
    atomic_write(path, json.dumps(obj, indent=indent))


def write_npy(path: str | Path, array: np.ndarray) -> None:
    buf = io.BytesIO()
    np.save(buf, array)
    atomic_write(path, buf.getvalue())


def write_npz(path: str | Path, **arrays: np.ndarray) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write(path, buf.getvalue())


def write_csv(path: str | Path, header: Sequence[str], rows: Iterable[Sequence]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    atomic_write(path, buf.getvalue())


def read_json(path: str | Path) -> Any | None:
    """The parsed file, or None if it is missing or not valid JSON."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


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


def _seed_of(p: Path) -> int | None:
    tail = p.name[len("seed_"):].removesuffix(".npz")
    return int(tail) if p.name.startswith("seed_") and tail.isdigit() else None


def _seed_npz(f: Path) -> tuple[MassSeed, np.ndarray | None, np.ndarray | None]:
    with np.load(f) as z:
        s = MassSeed(_seed_of(f), z.get("cellsteps"), z.get("heatmaps"), z.get("tp_steps", np.zeros(0, np.int64)),
                     z.get("trails"))
        return s, z.get("free"), z.get("rooms")


def _csv(p: Path, ndmin: int = 2) -> np.ndarray | None:
    return np.loadtxt(p, delimiter=",", ndmin=ndmin) if p.exists() else None


def _seed_csv(d: Path) -> MassSeed:
    hm = [np.loadtxt(p, delimiter=",", ndmin=2) for p in sorted(d.glob("heatmap_r*.csv"))]
    tp = _csv(d / "tp_steps.csv", ndmin=1)
    tr = _csv(d / "trails.csv")
    trails = tr.reshape(tr.shape[0], -1, 2).astype(np.int64) if tr is not None and tr.size else None
    return MassSeed(_seed_of(d), _csv(d / "cellsteps.csv"), np.stack(hm) if hm else None,
                    tp if tp is not None else np.zeros(0), trails)


def _map_of(summary: dict):
    """The map a summary names (its ``map`` file, else its ``env``), None if it cannot be loaded."""
    from .maps import load_env, load_map_file

    for load, arg in ((load_map_file, summary.get("map")), (load_env, summary.get("env"))):
        if arg:
            try:
                return load(arg)
            except Exception:  # noqa: BLE001 - the map may have moved: try the next source
                pass
    return None


def read_mass_run(d: str | Path) -> MassRun:
    """Read a mass run directory (npz or csv format); FileNotFoundError when it holds no seed."""
    d = _existing_dir(d)
    summary = read_json(d / SUMMARY)
    summary = summary if isinstance(summary, dict) else {}
    seeds, free, rooms = [], None, None
    npz = sorted(f for f in d.glob("seed_*.npz") if _seed_of(f) is not None)
    for f in npz:
        s, fr, ro = _seed_npz(f)
        seeds.append(s)
        if free is None and fr is not None:
            free, rooms = fr, ro
    if not npz:
        seeds = [_seed_csv(p) for p in sorted(d.glob("seed_*")) if p.is_dir() and _seed_of(p) is not None]
    if not seeds:
        raise FileNotFoundError(f"{d}: no seed_*.npz or seed_*/ of a mass run")
    if free is None:
        gm = _map_of(summary)
        if gm is not None:
            free, rooms = gm.free, gm.rooms
    return MassRun(d, summary, tuple(seeds), free, rooms)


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


# -- the world's recovery files: checkpoint + journal ---------------------------------------
# One record per step end the world counted, appended (one write per physics step) before the robot
# is told: ``seq`` is the world's robot-step total after it, so a replay applies exactly the records
# a checkpoint (which holds that total) does not yet contain.
JOURNAL_DTYPE = np.dtype([("seq", "<i8"), ("rid", "<i4"), ("status", "<i4"), ("step", "<i8"), ("cx", "<i4"),
                          ("cy", "<i4"), ("px", "<f8"), ("py", "<f8"), ("t", "<f8"), ("inc", "<i4")])


def write_world_checkpoint(out: Path, meta: dict, arrays: Mapping[str, np.ndarray]) -> None:
    """The world's checkpoint: ``meta`` (JSON) and its arrays, in one uncompressed npz (atomic:
    a reader, or a crash mid-write, sees the previous checkpoint or this one, never half)."""
    buf = io.BytesIO()
    np.savez(buf, meta=np.array(json.dumps(meta)), **arrays)
    atomic_write(out / WORLD_CHECKPOINT, buf.getvalue())


def read_world_checkpoint(out: Path) -> tuple[dict, dict[str, np.ndarray]] | None:
    """(meta, arrays) of the last checkpoint, None when there is none (or it cannot be read).

    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> read_world_checkpoint(d) is None
    True
    >>> write_world_checkpoint(d, {"sim_time": 2.5}, {"a": np.arange(3)})
    >>> meta, a = read_world_checkpoint(d); meta, a["a"].tolist()
    ({'sim_time': 2.5}, [0, 1, 2])
    """
    try:
        with np.load(out / WORLD_CHECKPOINT, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays.pop("meta")))
    except (OSError, ValueError, KeyError):
        return None
    return (meta, arrays) if isinstance(meta, dict) else None


class WorldJournal:
    """The append-only journal of step ends since the last checkpoint (``os.write`` on an
    O_APPEND file: what was written survives a SIGKILL of the writer; a torn last record is
    ignored by :func:`read_world_journal`)."""

    def __init__(self, out: Path) -> None:
        self.fd = os.open(out / WORLD_JOURNAL, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)

    def append(self, records: np.ndarray) -> None:
        if len(records):
            os.write(self.fd, np.ascontiguousarray(records, JOURNAL_DTYPE).tobytes())

    def reset(self) -> None:
        """After a checkpoint that holds every record so far."""
        os.ftruncate(self.fd, 0)

    def close(self) -> None:
        os.close(self.fd)


def read_world_journal(out: Path) -> np.ndarray:
    """The journal's whole records (empty when there is none).

    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> j = WorldJournal(d); r = np.zeros(2, JOURNAL_DTYPE); r["seq"] = [1, 2]; j.append(r)
    >>> with open(d / WORLD_JOURNAL, "ab") as f: _ = f.write(b"torn")
    >>> read_world_journal(d)["seq"].tolist()
    [1, 2]
    >>> j.reset(); len(read_world_journal(d)); j.close()
    0
    """
    try:
        data = (out / WORLD_JOURNAL).read_bytes()
    except OSError:
        return np.zeros(0, JOURNAL_DTYPE)
    n = len(data) // JOURNAL_DTYPE.itemsize
    return np.frombuffer(data[: n * JOURNAL_DTYPE.itemsize], JOURNAL_DTYPE).copy()


def remove_world_recovery(out: Path) -> None:
    for name in WORLD_RECOVERY:
        (out / name).unlink(missing_ok=True)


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
    d = _existing_dir(d)
    if not (d / WORLD_NPZ).exists():
        raise FileNotFoundError(f"{d}: no {WORLD_NPZ} of a swarm run")
    summary = read_json(d / SUMMARY)
    summary = summary if isinstance(summary, dict) else {}
    with np.load(d / WORLD_NPZ, allow_pickle=False) as z:
        a = {k: z[k] for k in z.files}
    free, rooms = a.get("free"), a.get("rooms")
    if free is None:
        gm = _map_of(summary)
        free, rooms = (gm.free, gm.rooms) if gm is not None else (None, None)

    def ids(key: str) -> tuple[int, ...]:
        return tuple(a[key].tolist()) if key in a else ()

    return SwarmRun(d, summary, free, rooms, ids("ids"), a.get("heatmaps"), a.get("cellsteps"),
                    a.get("tp_times", np.zeros(0)), float(np.max(a.get("sim_time", 0.0), initial=0.0)),
                    float(a.get("cell_size", 1.0)), a.get("trails"), a.get("trail_times"), ids("trail_ids"))


# -- either kind ------------------------------------------------------------------------
def _existing_dir(d: str | Path) -> Path:
    d = Path(d)
    if not d.is_dir():
        raise FileNotFoundError(f"run directory {d} does not exist")
    return d


def run_kind(d: str | Path) -> Kind:
    """'mass' (seed_* files or folders) or 'swarm' (world.npz); FileNotFoundError otherwise."""
    d = _existing_dir(d)
    if any(_seed_of(p) is not None for p in d.glob("seed_*")):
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
