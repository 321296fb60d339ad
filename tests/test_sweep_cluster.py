"""``pherocom sweep --scheduler``: a real Dask scheduler and two workers on loopback.

The ``dask_cluster`` fixture (conftest.py, tests/dask_support.py; one for the whole run,
shared with tests/test_tune.py) starts ``dask scheduler`` and two ``dask worker --nworkers 1
--nthreads 1`` processes on 127.0.0.1 and stops them at the end. One sweep is
interrupted with Ctrl-C and resumed; another loses a worker (SIGKILL of its
whole group, nanny included, mid-sweep) and must still store every
(setup, seed) exactly once, with the same results as a local sweep.
"""

from __future__ import annotations

import os
import queue
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pherocom.deploy.cli import main
from pherocom.tools import cluster
from pherocom.tools import sweep as sw
from pherocom.tools.store import ResultStore

from dask_support import free_ports as _free_ports  # the dask_cluster fixture is in conftest.py

# E1 with 10 robots and 3000 steps: about 0.3 s a run, so a sweep lasts seconds
SETUP = ["--env", "E1", "--robots", "10", "--steps", "3000", "--radii", "6,inf", "--no-progress"]


# ---------------------------------------------------------------------------
# without a cluster
# ---------------------------------------------------------------------------
def test_bad_scheduler_address_is_one_line_exit_2(tmp_path, capsys):
    for bad in ("http://node7:8786", "tcp://node7:99999", "tcp://a b:1", ""):
        assert main(["sweep", *SETUP, "--seeds", "1", "--store", str(tmp_path / "s.sqlite"),
                     "--scheduler", bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--scheduler" in err, err
    assert main(["sweep", *SETUP, "--seeds", "1", "--store", str(tmp_path / "s.sqlite"),
                 "--scheduler", "tcp://127.0.0.1:8786", "--workers", "2"]) == 2
    assert "--workers" in capsys.readouterr().err
    assert not (tmp_path / "s.sqlite").exists()


def test_unreachable_scheduler_is_one_line_exit_1(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT", 1.0)
    port = _free_ports(1)[0]  # nothing listens there
    assert main(["reproduce", "--tiny", "--out", str(tmp_path / "r"), "--scheduler", f"tcp://127.0.0.1:{port}"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot reach the Dask scheduler" in err and "Traceback" not in err, err


def test_a_job_is_delivered_once_even_if_its_task_reports_twice():
    ex = cluster.DaskExecutor(client=None, address="tcp://x:1")
    job = sw.Job(sw.make_setup("E1", None, "552", "6"), 3)
    ex._futures["k"] = (None, job)
    q: queue.Queue = queue.Queue()
    assert not ex.done()  # the sweep waits for a future until its result is on the queue
    assert ex._deliver(job, "result", None, q, "k") and not ex._deliver(job, "again", None, q)
    assert ex.done() and q.qsize() == 1 and ex.duplicates == 1


# ---------------------------------------------------------------------------
# on a cluster
# ---------------------------------------------------------------------------
def _rows(store: Path) -> int:
    try:
        with sqlite3.connect(str(store), timeout=5) as db:
            return int(db.execute("SELECT COUNT(*) FROM runs").fetchone()[0])
    except sqlite3.Error:
        return 0


def _start_sweep(store: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "pherocom", "sweep", *SETUP, "--store", str(store), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))


def _wait_rows(p: subprocess.Popen, store: Path, n: int) -> None:
    deadline = time.monotonic() + 90
    while _rows(store) < n:
        if p.poll() is not None or time.monotonic() > deadline:
            out, err = p.communicate()
            pytest.fail(f"sweep ended (status {p.returncode}) before {n} run(s) were stored: {err}")
        time.sleep(0.01)


@pytest.mark.slow  # 12-16 s (make test-slow); a local sweep's Ctrl-C and resume stay in the default run (test_sweep_resume)
def test_ctrl_c_cancels_keeps_stored_runs_and_resumes(dask_cluster, tmp_path):
    store = tmp_path / "c.sqlite"
    p = _start_sweep(store, "--seeds", "16", "--scheduler", dask_cluster.address)
    _wait_rows(p, store, 1)
    os.killpg(p.pid, signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "cancelled" in err and "run the same command again to resume" in err and "Traceback" not in err, err
    kept = _rows(store)
    assert 1 <= kept < 32
    p = _start_sweep(store, "--seeds", "16", "--scheduler", dask_cluster.address)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    assert f"{kept} already stored" in err and "on 2 thread(s) of 2 Dask worker(s)" in err
    with ResultStore(store) as s:
        assert s.count() == 32
        assert [(x["skipped"], x["executed"]) for x in s.sessions()][1] == (kept, 32 - kept)


@pytest.mark.slow  # 12 s with its teardown (make test-slow)
def test_a_killed_worker_loses_no_run_and_stores_none_twice(dask_cluster, tmp_path):
    store, local = tmp_path / "cluster.sqlite", tmp_path / "local.sqlite"
    p = _start_sweep(store, "--seeds", "8", "--keep-maps", "--scheduler", dask_cluster.address)
    _wait_rows(p, store, 1)
    lost = dask_cluster.kill_busy_worker()  # its running task is re-run on the other worker
    out, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    assert "16/16 runs stored" in err, err
    assert lost and all(k.startswith("pherocom-") for k in lost)
    with sqlite3.connect(str(store)) as db:
        assert db.execute("SELECT COUNT(*), COUNT(DISTINCT key || '/' || seed) FROM runs").fetchone() == (16, 16)
        assert db.execute("SELECT SUM(executed) FROM sessions").fetchone()[0] == 16

    p = subprocess.run([sys.executable, "-m", "pherocom", "sweep", *SETUP, "--seeds", "8", "--keep-maps",
                        "--workers", "2", "--store", str(local)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    fields = ("key", "seed", "task_points", "aggregations", "cells_received", "disseminations", "per_robot")
    with ResultStore(store) as a, ResultStore(local) as b:
        ra = [{k: r[k] for k in fields} for r in a.runs()]
        rb = [{k: r[k] for k in fields} for r in b.runs()]
        assert len(ra) == 16 and ra == rb
        for r in ra:
            for kind in ("cellsteps", "heatmaps"):
                x, y = a.get_array(r["key"], r["seed"], kind), b.get_array(r["key"], r["seed"], kind)
                assert x is not None and x.size and np.array_equal(x, y)
