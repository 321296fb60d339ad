"""Large teams in the lockstep engine: bit-identical results, linear memory, 1000 robots, the bench.

The hashes below were produced by the kernel as it was before the bucket grid and the linear
freshness rule (commit a098e36: an O(n) scan of every sender and an n x n matrix of the last
counter accepted), over every array ``run_lockstep`` returns plus the recorded trails. Any
change to a single bit of a result of these runs changes its hash.
"""

import hashlib
import json
import os
import pty
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import pherocom.world.mass_run as mass_run
from pherocom.agent.params import parse_strategy_code
from pherocom.agent.rng import make_state
from pherocom.agent.vibit import effective_radius
from pherocom.world import lockstep
from pherocom.world.mass_run import lockstep_setup
from pherocom.world.mass import MassConfig, engine_bytes, run_one

# (env, robots, strategies, radius, iaca, steps, seed) -> hash from the old kernel
OLD_KERNEL = {
    ("E4", 12, "552", 13, False, 3000, 1): "fd2b4335bde71314",
    ("E4", 12, "552", 13, False, 3000, 2): "ff5f83b1b24c7a63",
    ("E4", 12, "552", 13, False, 3000, 3): "2ee91ecbb48d06a6",
    ("E4", 12, "552", None, False, 1500, 1): "fc513283bfe41b13",
    ("E4", 12, "552", None, False, 1500, 2): "8b84b45f3d30e1b3",
    ("E4", 12, "552", 0, False, 1500, 1): "dd746a708c46dc99",
    ("E4", 12, "552", 13, True, 1500, 1): "b3a8b58e0c7b1220",
    ("E1", 3, "12345", 6, False, 3000, 4): "43bcfcdb5e7a249d",
    ("E1", 3, "12345", 6, False, 3000, 5): "1b5453e58be38e08",
    ("E2", 9, "345", 1, False, 2000, 1): "8d0bdf4d8811d921",
    ("E1x2", 40, "552", 3, False, 800, 2): "3659603d01c9caad",
    ("E3", 60, "552", None, False, 300, 3): "6991cf80d1c931e1",
    ("E4", 200, "552", 13, False, 300, 1): "0d2292542bbe5c96",
    ("E4", 200, "552", 13, False, 300, 2): "d44434879e14e7c3",
    ("E4", 100, "552", 3, False, 500, 1): "3197587350ae10d5",
    ("E4", 150, "12345", 20, False, 200, 7): "6f687b84745e9ee9",
    ("E2x2", 120, "45", 2, False, 400, 3): "4992f1e4f28a9720",
}


def _cfg(env, robots, strategies, radius, iaca, steps):
    return MassConfig.of(env=env, robots=robots, strategies=strategies, radius=radius, iaca=iaca, steps=steps)


def _inputs(cfg):
    m, p = cfg.gridmap, cfg.params
    n = cfg.n_robots
    strat = np.array([int(s) for s in parse_strategy_code(cfg.scenario.strategies, n)], np.int64)
    starts = np.array([(y, x) for x, y in cfg.start_cells], np.int64)
    radius = 0 if cfg.scenario.radius.iaca else effective_radius(cfg.scenario.radius.cells, m.shape)
    return m, p, strat, starts, radius


def _digest(arrays):
    h = hashlib.sha256()
    for a in arrays:
        a = np.asarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def _whole_run(cfg, seed):
    m, p, strat, starts, radius = _inputs(cfg)
    trails = np.zeros((cfg.n_steps, cfg.n_robots, 2), np.int16)
    out = lockstep.run_lockstep(m.free, m.rooms, m.n_rooms, starts, strat, radius, cfg.scenario.radius.iaca, cfg.n_steps, p.beta,
                                p.psi_min, p.psi_max, p.gains(), p.r_v, p.mu, p.nu, p.inertial_force,
                                make_state(seed), trails)
    return _digest([*out, trails])


def _chunked_run(cfg, seed, bucket, chunks):
    """The same run in uneven chunks of steps, with the bucket side forced (0: scan everyone)."""
    trails = np.zeros((cfg.n_steps, cfg.n_robots, 2), np.int16)
    st, _, _, args = lockstep_setup(cfg, seed, trails, bucket=bucket)
    ends = sorted({*np.linspace(0, cfg.n_steps, chunks + 1).astype(int)[1:], 1, cfg.n_steps})
    for t1 in ends:
        lockstep.advance(*args(t1))
    return _digest([*lockstep.outputs(st), trails])


def test_every_result_is_bit_identical_to_the_old_kernel():
    got = {k: _whole_run(_cfg(*k[:6]), k[6]) for k in OLD_KERNEL}
    assert got == OLD_KERNEL


@pytest.mark.parametrize("key", [
    ("E4", 12, "552", 13, False, 3000, 1),  # 12 robots scan by default: force buckets
    ("E2", 9, "345", 1, False, 2000, 1),
    ("E1x2", 40, "552", 3, False, 800, 2),
    ("E4", 200, "552", 13, False, 300, 1),  # 200 robots use buckets by default: force the scan too
    ("E4", 100, "552", 3, False, 500, 1),
])
def test_scan_any_bucket_side_and_chunks_give_the_same_run(key):
    cfg = _cfg(*key[:6])
    sides = ((0, 1), (1, 7), (3, 3), (7, 2), (1000, 5)) if key[1] < 100 else ((0, 1), (1, 2), (7, 3))
    for bucket, chunks in sides:
        assert _chunked_run(cfg, key[6], bucket, chunks) == OLD_KERNEL[key], (bucket, chunks)


def test_run_one_in_one_step_chunks_equals_the_whole_run(monkeypatch):
    cfg = MassConfig.of(env="E4", robots=30, strategies="552", radius=13, steps=120, record_trails=True)
    whole = run_one(cfg, 5)
    monkeypatch.setattr(mass_run, "CHUNK_SECONDS", 0.0)  # every chunk one step
    monkeypatch.setattr(mass_run, "FIRST_CHUNK_ROBOT_STEPS", 1)
    calls = []
    parts = run_one(cfg, 5, on_steps=calls.append)
    assert calls == [1] * 120 and parts.steps == 120
    assert parts.task_points == whole.task_points
    for a, b in ((parts.trails, whole.trails), (parts.heatmaps, whole.heatmaps), (parts.cellsteps, whole.cellsteps),
                 (parts.aggregations, whole.aggregations), (parts.cells_received, whole.cells_received)):
        np.testing.assert_array_equal(a, b)


def test_engine_memory_is_linear_in_robots_with_no_n_by_n_table():
    def total(n):
        return engine_bytes(MassConfig.of(env="E4", robots=n, radius=13, steps=1000))["total"]

    per_robot = (total(1000) - total(300)) / 700
    assert per_robot == (total(300) - total(100)) / 200 == (total(1024) - total(1000)) / 24
    grid = 80 * 120 * 8
    assert grid < per_robot < grid + 9600 * 4 + 200, per_robot  # its grid, its float32 heatmap, a few counters
    b = engine_bytes(MassConfig.of(env="E4", robots=1000, radius=13, steps=1000))
    assert b["grids"] == 1000 * grid and b["heatmaps"] == 1000 * 80 * 120 * 4
    assert engine_bytes(MassConfig.of(env="E4", robots=1000, iaca=True, steps=1000))["grids"] == grid


def test_a_thousand_robots_fit_on_e4_and_run():
    cfg = MassConfig.of(env="E4", robots=1000, strategies="552", radius=13, steps=25)
    cells = cfg.start_cells
    assert len(set(cells)) == 1000
    r = run_one(cfg, 1)
    m = cfg.gridmap
    assert r.cellsteps.sum() == 25 * 1000 and not r.cellsteps[~m.free].any()
    assert r.aggregations.sum() > 25 * 1000 * 10  # dozens of senders in range of every robot
    assert r.heatmaps.shape == (1000, 80, 120) and r.heatmaps.dtype == np.float32


@pytest.mark.slow
def test_a_thousand_robots_for_three_hundred_steps():
    cfg = MassConfig.of(env="E4", robots=1000, strategies="552", radius=13, steps=300, record_trails=True)
    r = run_one(cfg, 2)
    t = r.trails.astype(int)
    assert t.shape == (300, 1000, 2) and np.abs(np.diff(t, axis=0)).max() <= 1
    assert cfg.gridmap.free[t[..., 1], t[..., 0]].all()
    assert r.task_points > 0


EXE = [sys.executable, "-m", "pherocom"]
NEW_FIELDS = ("runs_finished", "runs_planned", "one_core_steps", "rss_before_runs_mib", "engine_mib_per_run",
              "engine_grids_mib_per_run", "engine_bytes_per_robot", "runs_at_once", "load_average_1min")
OLD_FIELDS = ("config", "workers", "cpus", "robot_steps", "wall_seconds", "robot_steps_per_second",
              "robot_steps_per_second_one_core", "ns_per_robot_step_one_core", "peak_rss_mib",
              "task_points_mean", "interrupted")


def test_bench_reports_memory_and_keeps_its_fields():
    p = subprocess.run([*EXE, "bench", "--robots", "100", "--steps", "40", "--json"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert set(OLD_FIELDS) | set(NEW_FIELDS) <= set(r)
    assert r["runs_planned"] == r["runs_finished"] == 2  # 240 / 100 robots, at least one per worker
    assert r["robot_steps"] == 2 * 40 * 100 and r["one_core_steps"] == 40 and not r["interrupted"]
    want = engine_bytes(MassConfig.of(env="E4", robots=100, radius=13, steps=40))
    assert r["engine_mib_per_run"] == round(want["total"] / 2**20, 2)
    assert r["engine_bytes_per_robot"] == round(want["total"] / 100)
    assert r["peak_rss_mib"] >= r["rss_before_runs_mib"] > 0


def test_an_interrupted_bench_reports_the_steps_it_ran():
    """A run of 300 robots over 120,000 steps takes hours: Ctrl-C once it shows progress stops it
    at once and still prints the pace of the steps done."""
    m, s = pty.openpty()  # the progress bar draws on a terminal only
    env = {k: v for k, v in os.environ.items() if k != "PHEROCOM_NO_PROGRESS"}
    p = subprocess.Popen([*EXE, "bench", "--robots", "300", "--json"], stdout=subprocess.PIPE, stderr=s,
                         text=True, env=env, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    os.close(s)
    seen = []

    def read():
        while True:
            try:
                d = os.read(m, 4096)
            except OSError:
                return
            if not d:
                return
            seen.append(d.decode(errors="replace"))

    threading.Thread(target=read, daemon=True).start()
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not re.search(r"0/2 runs .* ETA \d", "".join(seen)):
        time.sleep(0.2)  # until steps are done inside the runs (no run is near its end)
    assert re.search(r"ETA \d", "".join(seen)), "".join(seen)[-500:]
    time.sleep(1.0)
    t = time.monotonic()
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=60)
    assert time.monotonic() - t < 15, "the runs stop within a chunk, not at their end"
    r = json.loads(out)
    assert p.returncode == 130 and r["interrupted"] and r["runs_finished"] == 0 and r["task_points_mean"] is None
    assert r["robot_steps"] > 0 and r["robot_steps"] % 300 == 0 and r["robot_steps_per_second"] > 0


@pytest.mark.slow  # compiles the counting kernel (10-20 s)
def test_cycle_counters_change_no_result_and_add_up():
    """bench --profile's counters (world/cycles.py): the same run as without them, and every
    robot-step's phases add up to a positive time."""
    from pherocom.world import cycles

    cfg = MassConfig.of(env="E1", robots=3, strategies="552", radius=6, steps=300, record_trails=True)
    prof = cycles.new_profile()
    a, b = run_one(cfg, 2, prof=prof), run_one(cfg, 2)
    assert a.task_points == b.task_points
    np.testing.assert_array_equal(a.trails, b.trails)
    np.testing.assert_array_equal(a.heatmaps, b.heatmaps)
    k = len(cycles.PHASES)
    assert prof[k + cycles.DECIDE] == prof[k + cycles.DEPOSIT] == 900  # one interval a robot-step
    ns = cycles.per_robot_step(prof, 900, *cycles.calibrate(0.05))
    assert set(ns) == set(cycles.PHASES) and ns["decision"] > 0 and ns["send_rule"] == ns["bytes"] == 0


@pytest.mark.slow
def test_bench_profile_prints_every_phase():
    p = subprocess.run([*EXE, "bench", "--profile", "3", "--env", "E1", "--strategies", "552", "--radius", "6",
                        "--steps", "200", "--json"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    rows = json.loads(p.stdout)
    assert [(r["vibit"], r["robots"]) for r in rows] == [("full", 3), ("sync", 3)]
    assert all(r["phases_ns"]["decision"] > 0 and r["unprofiled_ns"] > 0 for r in rows)
    assert rows[1]["phases_ns"]["send_rule"] > 0
