"""The run directory: the one package that knows its files, writes them and reads them back
(names in ``files``, atomic I/O in ``atomic``, each kind in ``mass`` and ``swarm``, the world's
recovery files in ``recovery``, the checker in ``check``; everything is importable from here).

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

import numpy as np  # noqa: F401 (the docstring examples)
from pathlib import Path  # noqa: F401

from .files import (  # noqa: F401
    AUTH_DIR, CELLSTEPS_CSV, CELLSTEPS_NPY, CONFIG, HEATMAPS_NPZ, KEYS_DIR, Kind, LOGS_DIR, MASS_SEED_ARRAYS,
    PIDS, ROBOTS_CSV, ROBOTS_CSV_COLUMNS, ROBOTS_DIR, RUNS_COLUMNS, RUNS_CSV, RunDirError, SECRET_DIRS,
    SUMMARY, SWARM_FILES, SWARM_RESULTS, TASK_POINTS_CSV, TRAILS_NPZ, WORLD_ARRAYS, WORLD_CHECKPOINT,
    WORLD_JOURNAL, WORLD_NPZ, WORLD_RECOVERY, WORLD_TRUTH, remove_secrets,
)
from .atomic import (  # noqa: F401
    atomic_write, existing_dir, read_json, write_csv, write_json, write_npy, write_npz,
)
from .mass import (  # noqa: F401
    MassResult, MassRun, MassSeed, map_of, read_mass_run, seed_name, seed_of, write_mass_seed,
    write_mass_summary,
)
from .swarm import (  # noqa: F401
    SwarmRun, config_path, log_path, prepare_swarm_dir, read_config, read_robot_heatmap, read_robot_status,
    read_swarm_run, read_world_truth, write_config, write_pids, write_robot_final, write_robots_csv,
    write_swarm_arrays, write_swarm_summary, write_world_results,
)
from .recovery import (  # noqa: F401
    JOURNAL_DTYPE, WorldJournal, read_world_checkpoint, read_world_journal, remove_world_recovery,
    write_world_checkpoint,
)
from .check import (  # noqa: F401
    check_run_dir, read_run, run_kind,
)
