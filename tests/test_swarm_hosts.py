"""Robots on other hosts: ``pherocom swarm --remote K`` waits for ``pherocom robot`` processes it did
not start. Over loopback, and between two network namespaces joined by a veth pair (two hosts
with their own network stacks, made here; skipped where the kernel will not let us)."""

from __future__ import annotations

import pytest

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from swarm_support import (
    PHEROCOM, Proc, assert_no_process_left, ctl, run_pids, status, summary_of, tear_down, wait_for,
)

# a secure run (the default) prints where the join files are; each holds a remote robot's credentials
WAITING = re.compile(r"waiting for robots ([\d,]+) from other hosts \(endpoint (\S+), run (\S+)\): on each, run "
                     r"`pherocom robot --join FILE` with FILE a copy of (\S+)/join_robot_ID\.json")


def swarm(out: Path, *args: str, remote: int = 1, prefix: tuple[str, ...] = ()) -> Proc:
    return Proc([*prefix, *PHEROCOM, "swarm", "--env", "E1", "--robots", "3", "--remote", str(remote), "--radius", "6",
                 "--speedup", "40", "--out", str(out), "--json", "--no-plots", "--quiet", *args])


def robot(m: re.Match, rid: int, *args: str, prefix: tuple[str, ...] = ()) -> Proc:
    """``pherocom robot`` for id ``rid`` of the run whose WAITING line is ``m``, with its join file."""
    join = str(Path(m.group(4)) / f"join_robot_{rid}.json")
    return Proc([*prefix, *PHEROCOM, "robot", "--connect", m.group(2), "--run", m.group(3), "--id", str(rid),
                 "--join", join, *args])


def ctl_status(out: Path, prefix: tuple[str, ...] = ()) -> dict:
    """The live status of each robot, by id."""
    return {x["id"]: x for x in status(out, prefix)["robots"]}


def wait_steps(out: Path, rid: int, steps: int, timeout: float = 90.0, prefix: tuple[str, ...] = ()) -> dict:
    """Poll the launcher until robot ``rid`` reports more than ``steps`` steps; its status then."""
    st = wait_for(out, lambda s: s["robots"][rid]["steps"] > steps, f"robot {rid} past {steps} steps", timeout, prefix)
    return st["robots"][rid]


def ctl_stop(out: Path, prefix: tuple[str, ...] = ()) -> None:
    r = ctl(out, "stop", timeout=60, prefix=prefix)
    assert r.returncode == 0, r.stderr


@pytest.mark.slow  # 15 s; test_lost_remote_robot_rejoins covers a loss in the default run
def test_remote_robot_joins_then_is_lost(tmp_path):
    """The launcher waits for robot 2, which a process it did not start takes; a wrong id is refused
    in one line; when that process is SIGKILLed the others go on and the summary says 'lost'."""
    out = tmp_path / "run"
    sw = swarm(out, "--duration", "0", "--remote-timeout", "2")  # until ctl stop: no race with the clock
    far = None
    try:
        m = sw.wait_line(WAITING)
        assert m.group(1) == "2"
        ep, run = m.group(2), m.group(3)
        wrong = subprocess.run(PHEROCOM + ["robot", "--connect", ep, "--run", run, "--id", "1",
                                           "--auth", str(out / "auth" / "robot-1.json")],
                               capture_output=True, text=True, timeout=60)
        assert wrong.returncode == 2 and "does not wait for robot 1" in wrong.stderr
        assert len(wrong.stderr.strip().splitlines()) == 1 and "Traceback" not in wrong.stderr
        # without its credentials (no join file) the router refuses the session: one line, nothing sent
        stranger = subprocess.run(PHEROCOM + ["robot", "--connect", ep, "--run", run, "--id", "2"],
                                  capture_output=True, text=True, timeout=60)
        assert stranger.returncode == 2 and "cannot open the zenoh session" in stranger.stderr, stranger.stderr
        assert "--join" in stranger.stderr and len(stranger.stderr.strip().splitlines()) == 1
        far = robot(m, 2)
        sw.wait_line(re.compile(r"pherocom swarm: ready:"))
        wait_steps(out, 2, 20)
        os.kill(far.p.pid, signal.SIGKILL)
        assert far.finish(10) == -signal.SIGKILL
        sw.wait_line(re.compile(r"robot 2 \(pid \d+ on .*\) sent no status for 2 s: counted as lost"), 15)
        last = ctl_status(out)[2]["steps"]
        for i in (0, 1):  # the others step on without it
            wait_steps(out, i, ctl_status(out)[i]["steps"] + 20)
        ctl_stop(out)
        rc = sw.finish()
    finally:
        tear_down(sw, far)
    s, per = summary_of(sw, rc)
    assert [per[i]["remote"] for i in range(3)] == [False, False, True]
    assert per[2]["pid"] == far.p.pid and per[2]["host"]
    assert per[2]["alive"] is False and per[2]["ended_by"] == "lost" and per[2]["exit_code"] == -1
    assert per[2]["steps"] > 20 and per[2]["disseminations"] == per[2]["steps"]
    assert per[2]["steps"] <= last + 1  # nothing counted for it once it was gone
    for i in (0, 1):
        assert per[i]["alive"] and per[i]["steps"] > per[2]["steps"]
    assert s["aggregations"] > 0
    pids = json.loads((out / "pids.json").read_text())
    assert [r["pid"] for r in pids["remote"]] == [far.p.pid]
    assert far.p.pid not in [c["pid"] for c in pids["children"]]
    assert_no_process_left(run_pids(out))


@pytest.mark.slow  # 25 s (make test-slow)
def test_lost_remote_robot_rejoins(tmp_path):
    """A remote robot stalled (SIGSTOP) until the router drops its link (zenoh's lease) withdraws its
    liveliness token, and --remote-timeout later it is counted as lost; resumed, the same process
    reconnects, its token is back, it rejoins and steps on, and the summary says how long it was gone."""
    out = tmp_path / "run"
    sw = swarm(out, "--duration", "0", "--remote-timeout", "2")
    far = None
    try:
        m = sw.wait_line(WAITING)
        far = robot(m, 2)
        sw.wait_line(re.compile(r"pherocom swarm: ready:"))
        wait_steps(out, 2, 10)
        os.kill(far.p.pid, signal.SIGSTOP)
        # its token goes when the router drops the stalled link (zenoh's 10 s lease), then 2 s more
        sw.wait_line(re.compile(r"robot 2 \(pid \d+ on .*\) sent no status for 2 s: counted as lost"), 40)
        before = ctl_status(out)[2]
        time.sleep(1.0)
        os.kill(far.p.pid, signal.SIGCONT)
        sw.wait_line(re.compile(r"robot 2 \(pid \d+ on .*\) is heard again after [\d.]+ s lost in all: rejoined"), 15)
        wait_steps(out, 2, before["steps"] + 5)
        ctl_stop(out)
        rc = sw.finish()
        far_rc = far.finish(20)
    finally:
        if far is not None:
            try:
                os.kill(far.p.pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        tear_down(sw, far)
    assert before["alive"] is False and before["remote"]
    assert far_rc == 0, "".join(far.stderr)[-2000:]  # stopped with the run, not told it is a twin
    s, per = summary_of(sw, rc)
    assert per[2]["alive"] and per[2]["ended_by"] is None and per[2]["exit_code"] == 0
    assert per[2]["rejoins"] == 1 and per[2]["silent_s"] >= 2.0, per[2]  # at least the timeout
    assert per[2]["steps"] > before["steps"] and per[2]["disseminations"] == per[2]["steps"]
    assert "claimed again" not in "".join(sw.stderr)
    assert_no_process_left(run_pids(out))


@pytest.mark.slow  # 7 s (make test-slow)
def test_remote_robot_gives_up_when_the_launcher_dies(tmp_path):
    """A hand-started robot has no parent to watch: SIGKILL on the launcher (its local children end
    with it) leaves the remote robot without a world, and it ends by itself after --give-up."""
    out = tmp_path / "run"
    sw = swarm(out, "--duration", "60")
    far = None
    try:
        m = sw.wait_line(WAITING)
        far = robot(m, 2, "--give-up", "2", "--out", str(tmp_path / "far"))
        sw.wait_line(re.compile(r"pherocom swarm: ready:"))
        wait_steps(out, 2, 10)
        pids = run_pids(out)
        os.kill(sw.p.pid, signal.SIGKILL)
        assert far.finish(30) == 0
    finally:
        tear_down(sw, far)
    assert "giving up" in "".join(far.stderr)
    st = json.loads((tmp_path / "far" / "robots" / "robot_2.json").read_text())
    assert st["pid"] == far.p.pid and st["steps"] > 10
    assert (tmp_path / "far" / "robots" / "heatmap_2.npy").exists()
    assert_no_process_left([p for p in pids if p != sw.p.pid], 15)


@pytest.mark.slow  # 15 s (make test-slow)
def test_remote_robots_join_apart_and_an_id_is_taken_once(tmp_path):
    """Robot 1 joins and waits (heard, so not lost) while robot 2 has not come; the launcher answers
    ctl meanwhile. A second process claiming id 2 is refused in one line before it sends anything,
    so robot 2 is not disturbed (no target of its steals the world's, no step of robot 2 times out)."""
    out = tmp_path / "run"
    sw = swarm(out, "--duration", "0", "--remote-timeout", "2", remote=2)
    procs: list[Proc] = []
    try:
        m = sw.wait_line(WAITING)
        assert m.group(1) == "1,2"
        _ep, run = m.group(2), m.group(3)
        procs.append(robot(m, 1))
        wait_for(out, lambda st: st["robots"][1]["state"] == "ready", "robot 1 ready")
        time.sleep(4.0)  # twice the remote timeout: waiting, not lost
        st = ctl_status(out)
        assert st[1]["state"] == "ready" and st[1]["alive"] and st[1]["remote"]
        assert st[2]["state"] == "not joined" and st[2]["pid"] is None
        procs.append(robot(m, 2))
        sw.wait_line(re.compile(r"pherocom swarm: ready:"))
        before = wait_steps(out, 2, 5)["steps"]
        twin = robot(m, 2)
        assert twin.finish(60) == 2
        wait_steps(out, 2, before + 20)
        ctl_stop(out)
        rc = sw.finish()
        assert all(p.finish(20) == 0 for p in procs[:2])
    finally:
        tear_down(sw, procs)
    err = "".join(twin.stderr).strip()
    assert re.fullmatch(rf"pherocom robot: error: robot id 2 of run {run} is taken by pid {procs[1].p.pid} on \S+", err), err
    s, per = summary_of(sw, rc)
    assert [per[i]["pid"] for i in (1, 2)] == [procs[0].p.pid, procs[1].p.pid]
    assert all(per[i]["alive"] and per[i]["steps"] > 20 for i in range(3))
    assert per[2]["step_timeouts"] == 0
    assert json.loads((out / "world_truth.json").read_text())["bad_targets"] == 0


@pytest.mark.slow  # 5 s (make test-slow)
def test_ctl_stop_while_waiting_for_a_remote_robot(tmp_path):
    """Nobody comes: the launcher still answers ctl, stops at once on `ctl stop`, and reports robot 2
    as never joined; no local process is left."""
    out = tmp_path / "run"
    sw = swarm(out, "--duration", "60")
    try:
        sw.wait_line(WAITING)
        r = ctl(out, "status", timeout=60)
        assert r.returncode == 0 and "not joined" in r.stdout, r.stdout + r.stderr
        t0 = time.monotonic()
        r = ctl(out, "stop", timeout=60)
        assert r.returncode == 0 and "stopping" in r.stdout, r.stderr
        rc = sw.finish(30)
        took = time.monotonic() - t0
    finally:
        tear_down(sw)
    s, per = summary_of(sw, rc)
    assert took < 8.0, took  # not the 10 s a vanished robot gets
    assert per[2]["ended_by"] == "never joined" and per[2]["alive"] is False and per[2]["pid"] is None
    assert "ready:" not in "".join(sw.stderr)
    assert_no_process_left(run_pids(out))


# -- two hosts (the two_hosts fixture: conftest.py) -----------------------------------------
@pytest.mark.slow  # 11 s in a second namespace (make test-slow, with the host blocks)
def test_robot_on_another_host(tmp_path, two_hosts):
    """Launcher, world and robots 0-1 on host A; robot 2 on host B, which reaches A only over the veth
    (A's loopback is not B's). Robot 2 hears and aggregates A's robots; the run scores as usual."""
    host_a, host_b = two_hosts
    probe = subprocess.run([*host_b, sys.executable, "-c",
                            "import socket; s = socket.socket(); s.settimeout(2)\n"
                            "try:\n    s.connect(('127.0.0.1', 7447)); print('reached')\n"
                            "except OSError:\n    print('refused')"], capture_output=True, text=True, timeout=30)
    out = tmp_path / "run"
    sw = swarm(out, "--duration", "0", "--listen", "tcp/10.231.0.1:7447", prefix=host_a)
    far = None
    try:
        m = sw.wait_line(WAITING)
        assert m.group(2) == "tcp/10.231.0.1:7447"
        refused = subprocess.run([*host_b, *PHEROCOM, "robot", "--connect", m.group(2), "--run", m.group(3), "--id", "2"],
                                 capture_output=True, text=True, timeout=60)  # B without robot 2's join file
        assert refused.returncode == 2 and "cannot open the zenoh session" in refused.stderr, refused.stderr
        far = robot(m, 2, prefix=host_b)
        sw.wait_line(re.compile(r"pherocom swarm: ready:"))
        for i in range(3):
            wait_steps(out, i, 50, prefix=host_a)
        ctl_stop(out, prefix=host_a)
        rc = sw.finish()
        far_rc = far.finish(20)
    finally:
        tear_down(sw, far)
    assert probe.stdout.strip() == "refused"  # B cannot reach A's router but through the veth
    assert far_rc == 0, "".join(far.stderr)[-2000:]
    s, per = summary_of(sw, rc)
    assert per[2]["remote"] and per[2]["alive"] and per[2]["pid"] == far.p.pid
    assert all(per[i]["steps"] > 50 and per[i]["disseminations"] == per[i]["steps"] for i in range(3))
    assert per[2]["aggregations"] > 0 and per[2]["bytes_received"] > 0  # B heard A's robots
    assert per[0]["aggregations"] + per[1]["aggregations"] > 0
    # The world on A scored robot 2's steps from its true cells (a task-point is not asserted: 150
    # robot-steps may score none, about 230 per task-point on E1).
    truth = json.loads((out / "world_truth.json").read_text())
    assert per[2]["steps"] - 2 <= truth["steps_by_robot"]["2"] <= per[2]["steps"]
    with np.load(out / "trails.npz") as z:
        col = list(z["ids"]).index(2)
        xy = z["trails"][:, col]
        cells = {tuple(c) for c in np.floor(xy[~np.isnan(xy).any(axis=1)] / float(z["cell_size"])).astype(int)}
    assert len(cells) >= 5, cells  # robot 2's disc moved through A's pymunk world
    assert_no_process_left(run_pids(out))
