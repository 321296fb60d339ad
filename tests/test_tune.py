"""``pherocom tune``: real studies over the mass engine (E1, short runs), locally and on Dask.

A study run twice resumes from its SQLite storage (the first trials kept as they were, only the
missing ones run); the held-out figure is the mean over seeds that follow the tuning seeds, which
the test recomputes with the engine itself; trials pruned at a quarter of their steps were below
the threshold of the trials before them; on the sweep tests' Dask cluster every trial's value is
what the engine gives for its parameters; a bad --param is one line and exit status 2.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pherocom.deploy.cli import main
from pherocom.tools import tune
from pherocom.tools.tune_eval import evaluate, trial_config
from pherocom.world.mass import run_one

STEPS = "1500"
BASE = ["tune", "--env", "E1", "--steps", STEPS, "--no-progress", "--sampler-seed", "7"]


def _study(storage: Path, name: str):
    import optuna

    return optuna.load_study(study_name=name, storage=tune.storage_url(str(storage)))


def _values(storage: Path, name: str) -> list[tuple]:
    return [(t.number, t.state.name, t.params, t.values) for t in _study(storage, name).trials]


def _tp_mean(params: dict, seeds) -> float:
    cfg = trial_config({"env": "E1", "steps": int(STEPS)}, params)
    return float(np.mean([run_one(cfg, s).task_points for s in seeds]))


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------
BAD = [
    (["--param", "robots=40:4"], "range is empty"),
    (["--param", "robots=0:4"], "robots must be in"),
    (["--param", "beta=0:0.1:log"], "log range needs LO > 0"),
    (["--param", "beta=1e-4:2"], "beta (evaporation rate) must be in [0, 1]"),
    (["--param", "beta=a:b"], "is not a number"),
    (["--param", "radius=0:21"], "radius must be 0..20"),
    (["--param", "radius=6:inf"], "inf cannot end a range"),
    (["--param", "strategies=222,567"], "--param strategies=222,567"),
    (["--param", "strategies=1:5"], "takes a list"),
    (["--param", "vibit=full,fast"], "vibit must be one of"),
    (["--param", "speed=1:3"], "unknown parameter 'speed'"),
    (["--param", "beta"], "give NAME=LO:HI"),
    (["--param", "beta=0.1:0.2:lin"], "LO:HI or LO:HI:log"),
    (["--param", "robots=2,,3"], "empty item"),
    (["--param", "beta=0.001:0.01", "--param", "beta=0.1"], "given twice"),
    (["--param", "radius=5"], "nothing to search"),
    (["--param", "radius=0:6", "--objective", "task-points-per-kb"], "r_t = 0 disseminates nothing"),
    (["--param", "robots=2:500"], "free cells"),
    (["--param", "beta=0.001:0.01", "--trials", "0"], "--trials must be >= 1"),
    (["--param", "beta=0.001:0.01", "--scheduler", "http://x:1"], "--scheduler"),
]


def test_bad_param_specs_are_one_line_exit_2(tmp_path, capsys):
    store = tmp_path / "s.sqlite"
    for extra, text in BAD:
        assert main([*BASE, "--storage", str(store), "--out", str(tmp_path / "o"), *extra]) == 2, extra
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and text in err and err.startswith("pherocom tune: error: "), (extra, err)
    assert not store.exists()


# ---------------------------------------------------------------------------
# a real study, run twice
# ---------------------------------------------------------------------------
def test_a_study_resumes_from_its_storage_and_holds_out_other_seeds(tmp_path, capsys):
    store, out = tmp_path / "t.sqlite", tmp_path / "out"
    args = [*BASE, "--param", "robots=2:5", "--param", "beta=1e-3:1e-1:log", "--seeds", "2",
            "--holdout-seeds", "3", "--study", "s", "--storage", str(store), "--out", str(out), "--json"]
    assert main([*args, "--trials", "4"]) == 0
    first = _values(store, "s")
    assert len(first) == 4 and capsys.readouterr().err.count("0 of 4 trials finished") == 1
    assert main([*args, "--trials", "6"]) == 0
    cap = capsys.readouterr()
    assert "4 of 6 trials finished, 2 to run" in cap.err
    again = _values(store, "s")
    assert again[:4] == first and len(again) == 6  # resumed: the stored trials as they were

    doc = json.loads(cap.out)
    best = doc["best"][0]
    assert best["tuning"]["seeds"] == [1, 2] and best["holdout"]["seeds"] == [3, 4, 5]
    params = {k: v for k, v in best["params"].items()}
    assert best["tuning"]["values"][0] == pytest.approx(_tp_mean(params, (1, 2)))
    assert best["holdout"]["values"][0] == pytest.approx(_tp_mean(params, (3, 4, 5)))
    assert doc["paper"]["values"][0] == pytest.approx(_tp_mean({}, (3, 4, 5)))  # E1's 3 robots, beta 0.005
    done = [t for t in _study(store, "s").trials if t.state.name == "COMPLETE"]
    assert max(t.values[0] for t in done) == best["tuning"]["values"][0]
    with (out / "trials.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["number"]) for r in rows] == list(range(6)) and set(rows[0]) >= {"robots", "beta", "task-points"}
    assert (out / "importances.png").stat().st_size > 1000 and set(doc["importances"]["task-points"]) == {"robots", "beta"}

    # another objective or other seeds on the same study name are refused, in one line
    assert main([*args, "--trials", "6", "--seeds", "3"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "other settings (seeds, holdout)" in err


def test_pruned_trials_were_behind_the_trials_before_them(tmp_path, capsys):
    store = tmp_path / "p.sqlite"
    assert main([*BASE, "--param", "beta=1e-4:0.5:log", "--param", "robots=1:4", "--seeds", "2", "--trials", "14",
                 "--workers", "1", "--holdout-seeds", "1", "--study", "p", "--storage", str(store),
                 "--out", str(tmp_path / "o")]) == 0
    trials = _study(store, "p").trials
    pruned = [t for t in trials if t.state.name == "PRUNED"]
    assert pruned and "pruned" in capsys.readouterr().err
    for t in pruned:  # one worker: the threshold came from every trial before it
        before = [u.user_attrs["quarter"] for u in trials[:t.number]]
        assert len(before) >= tune.N_STARTUP
        assert t.user_attrs["quarter"] < np.percentile(before, tune.PRUNE_PERCENTILE)
        assert t.intermediate_values == {int(STEPS) // 4: t.user_attrs["quarter"]} and "seeds" not in t.user_attrs
    for t in trials[:tune.N_STARTUP]:
        assert t.state.name == "COMPLETE"
    cfg = trial_config({"env": "E1", "steps": int(STEPS)}, {})
    r = evaluate(cfg.to_json(), (1,))  # the quarter value is the run's task-points at step STEPS/4
    full = run_one(cfg, 1)
    assert r["quarter"] == int(np.sum(full.tp_steps <= int(STEPS) // 4))


def test_pareto_front_and_its_files(tmp_path, capsys):
    out = tmp_path / "o"
    assert main([*BASE, "--param", "radius=1:8", "--param", "beta=1e-3:5e-2:log", "--objective", "pareto",
                 "--seeds", "1", "--trials", "8", "--holdout-seeds", "2", "--storage", str(tmp_path / "q.sqlite"),
                 "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    with (out / "pareto.csv").open() as f:
        front = [(float(r["task_points"]), float(r["bytes_per_dissemination"])) for r in csv.DictReader(f)]
    assert front and all(b > 0 for _, b in front)
    for a in front:  # no point of the front is dominated by another
        assert not any(b[0] >= a[0] and b[1] <= a[1] and b != a for b in front)
    assert (out / "pareto.png").stat().st_size > 1000 and len(doc["best"]) == len(front)
    assert all(b["holdout"]["seeds"] == [2, 3] for b in doc["best"])


# ---------------------------------------------------------------------------
# Ctrl-C and resume
# ---------------------------------------------------------------------------
def test_ctrl_c_requeues_the_running_trials_and_the_same_command_resumes(tmp_path, capsys):
    store = tmp_path / "c.sqlite"
    cmd = [sys.executable, "-m", "pherocom", "tune", "--env", "E1", "--steps", "400000",
           "--param", "robots=2:6", "--param", "beta=1e-3:1e-1:log", "--seeds", "2", "--trials", "5",
           "--holdout-seeds", "1", "--no-progress", "--study", "c", "--storage", str(store), "--out", str(tmp_path / "o")]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    # a trial done and one started after it running: the signal must catch it mid-run (a trial of
    # 2 seeds of 400,000 steps takes 0.5-2 s here; at 120,000, in a fresh clone's run, every trial
    # had ended before the signal arrived)
    while not (store.exists() and _running_after_a_complete_one(store)):
        assert p.poll() is None and time.monotonic() < deadline, p.communicate()
        time.sleep(0.02)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "run the same command again to resume" in err and "Traceback" not in err, err
    states = [t.state.name for t in _study(store, "c").trials]
    assert "RUNNING" not in states and "FAIL" in states and states.count("WAITING") == states.count("FAIL"), states
    assert main(cmd[3:]) == 0  # the same command, resumed (in this process: one interpreter start less)
    trials = _study(store, "c").trials
    assert sum(t.state.name in ("COMPLETE", "PRUNED") for t in trials) == 5
    for t in trials:  # every interrupted trial ran again with its parameters
        if t.state.name == "FAIL":
            assert any(u.user_attrs.get("requeued_from") == t.number and u.params == t.params for u in trials)


def _running_after_a_complete_one(store: Path) -> bool:
    """Is a trial running that started after one completed? Read without Optuna: opening its
    storage creates the tables, which raced the tuner's own creation of them under load (an
    SQLAlchemy error in the tuner)."""
    try:
        con = sqlite3.connect(f"file:{store}?mode=ro", uri=True)
        try:
            rows = con.execute("SELECT state, datetime_start, datetime_complete FROM trials").fetchall()
        finally:
            con.close()
    except sqlite3.Error:  # not created yet
        return False
    done = [end for state, _, end in rows if state == "COMPLETE" and end]
    return bool(done) and any(state == "RUNNING" and start and start > max(done) for state, start, _ in rows)


# ---------------------------------------------------------------------------
# on the sweep tests' Dask cluster
# ---------------------------------------------------------------------------
def test_trials_run_as_tasks_on_the_dask_cluster(dask_cluster, tmp_path, capsys):
    store = tmp_path / "d.sqlite"
    assert main([*BASE, "--param", "robots=2:6", "--param", "strategies=222,552", "--seeds", "2", "--trials", "5",
                 "--holdout-seeds", "2", "--study", "d", "--storage", str(store), "--out", str(tmp_path / "o"),
                 "--scheduler", dask_cluster.address]) == 0
    err = capsys.readouterr().err
    assert "Dask worker(s) at " + dask_cluster.address in err and "0 of 5 trials finished" in err
    trials = _study(store, "d").trials
    assert len(trials) == 5
    for t in trials:
        if t.state.name == "COMPLETE":
            assert t.values[0] == pytest.approx(_tp_mean(t.params, (1, 2)))
            assert [m["seed"] for m in t.user_attrs["seeds"]] == [1, 2]


def test_combined_measures_against_the_paper_setup_on_the_same_seeds(tmp_path):
    from pherocom.tools.study_homogeneity import harmonic

    store = tmp_path / "m.sqlite"
    assert main([*BASE, "--param", "beta=1e-3:5e-2:log", "--objective", "combined", "--seeds", "2", "--trials", "3",
                 "--holdout-seeds", "2", "--study", "m", "--storage", str(store), "--out", str(tmp_path / "o")]) == 0
    study = _study(store, "m")
    ref = study.user_attrs["reference"]
    assert ref == pytest.approx(_tp_mean({}, (1, 2)))  # E1's own team and beta, the tuning seeds
    for t in study.trials:
        ms = t.user_attrs["seeds"]
        assert t.values[0] == pytest.approx(np.mean([harmonic(m["homogeneity"], m["task_points"] / ref) for m in ms]))
    held = study.user_attrs["holdout"]
    assert held["paper"]["seeds"] == [3, 4] and held["paper"]["task_points"] == pytest.approx(_tp_mean({}, (3, 4)))


@pytest.mark.slow  # about 20 s: 21 studies of 4 trials
def test_study_tune_writes_its_section_and_resumes(tmp_path, capsys):
    from pherocom.tools import study_tune

    out = tmp_path / "st"
    assert main(["study", "tune", "--tiny", "--out", str(out), "--no-progress"]) == 0
    md = (out / "STUDY.md").read_text()
    rows = [ln for ln in md.splitlines() if ln.startswith("| E")]
    assert len(rows) == 7 * len(study_tune.STUDIES)
    assert f"checked on {study_tune.LEFT_OUT}" in md and (out / "figures" / "tune_parameters.png").exists()
    capsys.readouterr()
    assert main(["study", "tune", "--tiny", "--out", str(out), "--no-progress"]) == 0  # all stored: nothing runs
    assert capsys.readouterr().err.count("4 of 4 trials finished") == 7 * len(study_tune.STUDIES)


def test_a_map_file_is_tuned_like_an_environment(tmp_path, capsys):
    from pherocom.world.maps import load_env

    m = tmp_path / "two_rooms.txt"
    m.write_text(load_env("E1").to_text())  # rooms found by world/rooms.py, as `pherocom mass --map`
    assert main(["tune", "--map", str(m), "--steps", "800", "--param", "robots=2:4", "--seeds", "1", "--trials", "2",
                 "--holdout-seeds", "1", "--no-progress", "--storage", str(tmp_path / "m.sqlite"),
                 "--out", str(tmp_path / "o"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["study"] == "two_rooms-task-points" and doc["where"] == "two_rooms.txt" and doc["steps"] == 800
    cfg = trial_config({"map_path": str(m), "env": None, "steps": 800}, {"robots": doc["best"][0]["params"]["robots"]})
    assert doc["best"][0]["holdout"]["values"][0] == run_one(cfg, 2).task_points
