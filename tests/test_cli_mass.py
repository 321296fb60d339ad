"""`pherocom mass` as a user drives it: the script contract and bad input."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from pherocom.world.metrics import NAMES
from pherocom.world.rundir import check_run_dir

EXE = [sys.executable, "-m", "pherocom"]


def run(*args, cwd=None):
    return subprocess.run([*EXE, *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def test_json_contract():
    p = run("mass", "--env", "E1", "--robots", "3", "--strategies", "552", "--radius", "6",
            "--seeds", "3", "--steps", "800", "--json")
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    for key in ("env", "robots", "strategies", "radius", "iaca", "steps", "seeds", "task_points",
                "aggregations", "cells_received", "robot_steps_per_second", "wall_seconds"):
        assert key in s, key
    assert s["env"] == "E1" and s["robots"] == 3 and s["radius"] == 6 and s["iaca"] is False
    assert s["seeds"] == [1, 2, 3] and len(s["task_points"]["per_seed"]) == 3
    assert {"mean", "sd", "per_seed"} <= set(s["task_points"])
    assert s["aggregations"]["mean"] > 0 and s["cells_received"]["mean"] > 0
    m = s["metrics"]  # the engine-independent form (world/metrics.py), as a swarm's summary.json has it
    assert list(m) == list(NAMES) and all(set(v) == {"n", "mean", "sd", "se", "per_seed"} for v in m.values())
    assert m["task_points"]["per_seed"] == s["task_points"]["per_seed"] and m["robot_steps"]["per_seed"] == [2400] * 3
    assert m["disseminations"]["mean"] == s["disseminations"]["mean"] and m["dropped_radio"]["per_seed"] == [0] * 3
    q = run("mass", "--radius", "inf", "--seeds", "2", "--seed-start", "5", "--steps", "300", "--json")
    s2 = json.loads(q.stdout)
    assert s2["radius"] == "inf" and s2["seeds"] == [5, 6]


def test_same_seed_same_numbers_across_processes():
    a = json.loads(run("mass", "--seeds", "2", "--steps", "1000", "--json").stdout)
    b = json.loads(run("mass", "--seeds", "2", "--steps", "1000", "--json").stdout)
    assert a["task_points"]["per_seed"] == b["task_points"]["per_seed"]
    assert a["aggregations"]["per_seed"] == b["aggregations"]["per_seed"]


@pytest.mark.parametrize("fmt", ["npz", "csv"])
def test_out_dir_holds_arrays_and_summary(tmp_path, fmt):
    out = tmp_path / "run"
    plots = fmt == "npz"  # the command draws the run's PNGs itself unless told not to
    p = run("mass", "--seeds", "2", "--steps", "500", "--trails", "--format", fmt, "--out", str(out),
            *([] if plots else ["--no-plots"]))
    assert p.returncode == 0, p.stderr
    d = check_run_dir(out, "mass")
    assert [s.seed for s in d.seeds] == [1, 2] and all(s.trails.shape == (500, 3, 2) for s in d.seeds)
    pngs = {q.name for q in out.glob("*.png")}
    if plots:
        assert {"task_points.png", "cellsteps.png", "heatmaps.png", "trails.png"} <= pngs, pngs
        assert all((out / n).stat().st_size > 2000 for n in pngs)
    else:
        assert not pngs
    s = json.loads((out / "summary.json").read_text())
    assert s["task_points"]["per_seed"] == [int(l.split(",")[1]) for l in (out / "runs.csv").read_text().split()[1:]]
    if fmt == "npz":
        z = np.load(out / "seed_0001.npz")
        assert z["cellsteps"].sum() == 500 * 3 and z["heatmaps"].shape == (3, 20, 30)
        assert z["trails"].shape == (500, 3, 2) and z["free"].shape == (20, 30)
    else:
        assert np.loadtxt(out / "seed_0002" / "cellsteps.csv", delimiter=",").sum() == 1500
        assert len(list((out / "seed_0002").glob("heatmap_r*.csv"))) == 3


def test_user_map_with_automatic_rooms(tmp_path):
    m = tmp_path / "two.txt"
    m.write_text("\n#########\n#...#...#\n#.......#\n#...#...#\n#########\n")  # a leading blank line is no row
    p = run("mass", "--map", str(m), "--robots", "2", "--strategies", "2", "--radius", "2",
            "--seeds", "1", "--steps", "400", "--json")
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["env"] == "two" and s["task_points"]["mean"] > 0


BAD_MAPS = {
    "ragged": ("#####\n#..#\n#####\n", None, "ragged"),
    "chars": ("#####\n#.x.#\n#####\n", None, "unknown character"),
    "nofree": ("#####\n#####\n", None, "no free cell"),
    "rooms_shape": ("#####\n#...#\n#####\n", "0,0,0\n0,1,0\n", "2 rows of room labels but the map has 3 rows"),
    "rooms_ragged": ("#####\n#...#\n#####\n", "0,0,0,0,0\n0,1,1,1\n0,0,0,0,0\n", "row 2 has 4 room labels"),
    "rooms_not_int": ("#####\n#...#\n#####\n", "0,0,0,0,0\n0,1,x,1,0\n0,0,0,0,0\n", "room label 'x' is not an integer"),
    "rooms_huge": ("#####\n#...#\n#####\n", "0,0,0,0,0\n0,99999999999,1,1,0\n0,0,0,0,0\n", "more than the map's 3 free"),
    "rooms_on_wall": ("#####\n#...#\n#####\n", "1,0,0,0,0\n0,1,1,1,0\n0,0,0,0,0\n", "wall cell"),
    "not_utf8": (b"\x89PNG\r\n\x1a\n\xff\xfe", None, "not UTF-8 text"),
}


@pytest.mark.parametrize("case", sorted(BAD_MAPS))
def test_bad_map_files(tmp_path, case):
    text, rooms, words = BAD_MAPS[case]
    m = tmp_path / "m.txt"
    m.write_bytes(text if isinstance(text, bytes) else text.encode())
    if rooms is not None:
        (tmp_path / "m.rooms.csv").write_text(rooms)
    _assert_usage_error(run("mass", "--map", str(m), "--seeds", "1", "--steps", "10"), words)


@pytest.mark.parametrize("args,words", [
    (["--env", "E9"], "unknown environment"),
    (["--strategies", "562"], "unknown digit"),
    (["--strategies", "abc"], "strategy code"),
    (["--radius", "21"], "out of range"),
    (["--radius", "-2"], "out of range"),
    (["--radius", "far"], "radius"),
    (["--beta", "nan"], "evaporation rate"),
    (["--beta", "-0.5"], "evaporation rate"),
    (["--seeds", "0"], "--seeds"),
    (["--seed-start", "0"], "--seed-start"),
    (["--robots", "0"], "robots"),
    (["--map", "/no/such/map.txt"], "cannot read map"),
    (["--seeds", "99999999999999999999"], "--seeds must be in 1..1,000,000"),
    (["--robots", "5000"], "robots must be in 1..1024"),
    (["--robots", "abc"], "invalid int value: 'abc'"),
    (["--viewer", "rrd:"], "needs a path"),
    (["--env", ""], "--env is empty"),
    (["--rooms", "x.csv"], "--rooms labels the cells of a --map FILE"),
    (["--vibit", "delta", "--delta-repeat", "0"], "delta_repeat >= 1"),
])
def test_bad_arguments(args, words):
    _assert_usage_error(run("mass", *args, "--steps", "10"), words)


def test_absurd_steps_are_refused_before_running():
    _assert_usage_error(run("mass", "--steps", "99999999999999999999"), "steps must be in 1..100,000,000")
    _assert_usage_error(run("mass", "--steps", "40000000", "--robots", "30", "--trails"), "GiB per run")
    # with the environment's default robots (E4: 12) too
    _assert_usage_error(run("mass", "--env", "E4", "--steps", "100000000", "--trails"), "trails of 12 robots")


def _assert_usage_error(p, words):
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert words in lines[0], lines[0]
    assert p.stdout == ""


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_interrupt_keeps_finished_seeds(tmp_path, sig):
    import signal
    import time

    out = tmp_path / "run"
    p = subprocess.Popen([*EXE, "mass", "--env", "E4", "--seeds", "30", "--workers", "1", "--out", str(out), "--no-plots"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list(out.glob("seed_*.npz")):
            assert p.poll() is None and time.monotonic() < deadline, "no seed finished"
            time.sleep(0.05)
        os.killpg(p.pid, getattr(signal, sig))
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, stderr
    assert "Traceback" not in stderr and "kept" in stderr
    s = json.loads((out / "summary.json").read_text())
    kept = s["task_points"]["per_seed"]
    assert s["interrupted"] is True and 1 <= len(kept) < 30
    assert len(list(out.glob("seed_*.npz"))) == len(kept) == len(s["seeds"])


def test_out_that_is_a_file_and_bad_workers_are_usage_errors(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    _assert_usage_error(run("mass", "--out", str(f), "--steps", "10", "--seeds", "1"), "cannot create output folder")
    _assert_usage_error(run("bench", "--workers", "-1", "--steps", "10", "--seeds", "1"), "--workers")
