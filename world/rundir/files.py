"""The names of a run directory's files and the error that names a missing or malformed one."""

from __future__ import annotations

from pathlib import Path
from typing import Literal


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


RunDirError.__module__ = "pherocom.world.rundir"  # where users import it from, and how tracebacks name it
