"""A sweep killed mid-way loses nothing, and rerunning it redoes nothing."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

# 2 setups x 10 seeds on E1x2; the r_t = inf runs take ~0.5 s each, so the sweep
# lasts a few seconds: long enough to be interrupted after its first stored run.
ARGS = ["sweep", "--env", "E1x2", "--strategies", "552", "--radii", "0,inf", "--seeds", "10", "--no-progress"]
JOBS = 20


def _cli(store: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "pherocom", *ARGS, "--store", str(store), *extra]


def _rows(store: Path) -> int:
    if not store.exists():
        return 0
    try:
        with sqlite3.connect(str(store), timeout=5) as db:
            return int(db.execute("SELECT COUNT(*) FROM runs").fetchone()[0])
    except sqlite3.Error:  # tables not created yet
        return 0


def _interrupt(store: Path, sig: int) -> tuple[int, str, int]:
    """Start the sweep, wait for its first stored run, send ``sig``; (status, stderr, rows)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen(_cli(store), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, env=env)
    deadline = time.monotonic() + 90
    while _rows(store) < 1:
        if p.poll() is not None or time.monotonic() > deadline:
            out, err = p.communicate()
            pytest.fail(f"sweep ended (status {p.returncode}) before its first run was stored: {err}")
        time.sleep(0.01)
    os.killpg(p.pid, sig)
    out, err = p.communicate(timeout=60)
    return p.returncode, err, _rows(store)


def _sessions(store: Path) -> list[tuple]:
    with sqlite3.connect(str(store)) as db:
        return db.execute("SELECT planned, skipped, executed, status FROM sessions ORDER BY id").fetchall()


@pytest.mark.parametrize("sig", [pytest.param(signal.SIGTERM, marks=pytest.mark.slow), signal.SIGINT],
                         ids=["SIGTERM", "SIGINT"])  # one in the default run, both in make test-slow
def test_killed_sweep_resumes_without_loss_or_rework(tmp_path, sig):
    store = tmp_path / "sweep.sqlite"
    status, err, stored = _interrupt(store, sig)
    assert status == 130, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert "Traceback" not in err
    assert "interrupted" in lines[-1] and f"{stored} of {JOBS} runs are stored" in lines[-1], lines[-1]
    assert "run the same command again to resume" in lines[-1]
    assert 1 <= stored < JOBS, "the sweep was not interrupted mid-way"
    # every stored run belongs to the first session, and that session counted them
    first = _sessions(store)[0]
    assert first[0] == JOBS and first[1] == 0 and first[2] == stored and first[3] == "interrupted"

    p = subprocess.run(_cli(store), capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert f"ran {JOBS - stored} runs" in p.stderr and f"({stored} were already stored)" in p.stderr, p.stderr
    with sqlite3.connect(str(store)) as db:
        total, distinct = db.execute("SELECT COUNT(*), COUNT(DISTINCT key || ':' || seed) FROM runs").fetchone()
        by_session = dict(db.execute("SELECT session, COUNT(*) FROM runs GROUP BY session").fetchall())
    assert total == distinct == JOBS
    second = _sessions(store)[1]
    assert second == (JOBS, stored, JOBS - stored, "complete")
    assert sorted(by_session.values()) == sorted([stored, JOBS - stored]) or by_session == {1: stored, 2: JOBS - stored}

    # a third run finds everything stored and runs nothing
    p = subprocess.run(_cli(store), capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and "ran 0 runs" in p.stderr, p.stderr
    assert _rows(store) == JOBS
