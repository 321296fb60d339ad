"""The swarm tried as an attacker would (issue 20), on real processes over the launcher's router on
loopback: a member's own credentials (robot 1's) speak for other robots and flood the world with
targets, and a stranger holds 300 idle connections while the world is SIGKILLed. Each attack did
harm before: the run ended 'complete' after 76 of 3,000 steps, the world counted 7,190 robot-steps
against the robots' 2,195, and every ctl and world restart failed during the hold."""

from __future__ import annotations

import json
import os
import re
import signal
import socket

import pytest

from swarm_support import PHEROCOM, Proc, ctl, status, wait_for

READY = re.compile(r"pherocom swarm: ready:")
BACK = re.compile(r"the world is back \(pid (\d+)\)")


def _swarm(out, *args: str) -> Proc:
    return Proc([*PHEROCOM, "swarm", "--out", str(out), "--json", "--no-plots", "--env", "E1", "--robots", "3",
                 "--radius", "6", "--duration", "0", "--speedup", "40", "--quiet", *args])


def _member(endpoint: str, cred):
    import zenoh

    from pherocom.transport import credentials
    from pherocom.transport.zconf import zenoh_config

    conf = zenoh_config("client", [endpoint], [], None, False)
    credentials.apply_to_config(conf, credentials.load(cred))
    return zenoh.open(conf)


def _rogue(sw: Proc, out):
    """Once the run is ready and its robots have stepped: its id, and a session with robot 1's credentials."""
    sw.wait_line(READY, 90)
    cfg = json.loads((out / "config.json").read_text())
    wait_for(out, lambda st: all(r["steps"] >= 3 for r in st["robots"]), "3 steps per robot")
    return cfg["run"], _member(cfg["connect"][0], out / "auth" / "robot-1.json")


def _lie(rid: int, pid: int):
    from pherocom.transport.protocol import RobotStatus

    return RobotStatus(id=rid, pid=pid, incarnation=0, state="done", final=False, steps=999_999, cell=[1, 1],
                       strategy=5, counters={}, heard=0, bytes_heard=0, pending=0, blocked=0, invalid=0,
                       step_timeouts=0, world_waits=0, clock=0.0, clock_rate=1.0, subscriptions=0, qbits=8,
                       ring_full=0, cpu_s=None, rss=None, time=0.0, host="h", nonce="n").encode()


def hold_idle_connections(sw: Proc, out, n: int = 300) -> list[socket.socket]:
    """Once the run is ready and its robots made 5 steps: ``n`` TCP connections to its endpoint that
    send nothing (a stranger's hold)."""
    sw.wait_line(READY, 90)
    cfg = json.loads((out / "config.json").read_text())
    host, port = cfg["connect"][0].removeprefix("tcp/").rsplit(":", 1)
    wait_for(out, lambda st: all(r["steps"] >= 5 for r in st["robots"]), "5 steps per robot")
    return [socket.create_connection((host, int(port))) for _ in range(n)]


def _stop(sw: Proc, out) -> tuple[int, dict]:
    """``ctl stop``, then the launcher's exit status and JSON summary."""
    assert ctl(out, "stop").returncode == 0
    rc = sw.finish(60)
    return rc, json.loads("".join(sw.stdout))


def _others_step_on_then_stop(sw: Proc, out, before: dict[int, int]) -> tuple[int, dict]:
    """Robots 0 and 2 make 5 more steps than ``before``; then ``ctl stop``, as :func:`_stop`."""
    wait_for(out, lambda st: all(r["steps"] >= before[r["id"]] + 5 for r in st["robots"] if r["id"] != 1),
             "5 more steps of robots 0 and 2")
    return _stop(sw, out)


def _steps(st: dict) -> dict[int, int]:
    return {r["id"]: r["steps"] for r in st["robots"]}


def test_a_members_credentials_neither_finish_the_run_nor_count_steps_for_others(tmp_path):
    """robot 1's credentials put statuses of robots 0, 1 and 2 (pids from pids.json, ``done``,
    999,999 steps) on robot 1's own status key, and 5,000 targets with a cell off the map and a new
    step number each: the run goes on, the forged statuses are counted as such, the world counts
    none of the targets as a step, robots 0 and 2 step on without a time-out, and when the run ends
    its secrets go with it."""
    import zenoh

    from pherocom.transport.protocol import Target

    out = tmp_path / "run"
    sw = _swarm(out, "--steps", "3000")
    rogue = None
    try:
        sw.wait_line(READY, 90)
        cfg = json.loads((out / "config.json").read_text())
        run, ep = cfg["run"], cfg["connect"][0]
        pids = {c["name"]: c["pid"] for c in json.loads((out / "pids.json").read_text())["children"]}
        wait_for(out, lambda st: all(r["steps"] >= 10 for r in st["robots"]), "10 steps per robot")
        rogue = _member(ep, out / "auth" / "robot-1.json")
        block = zenoh.CongestionControl.BLOCK
        rounds = 40
        for _ in range(rounds):
            for rid in (0, 1, 2):
                rogue.put(f"pherocom/{run}/robot/1/status", _lie(rid, pids[f"robot_{rid}"]), congestion_control=block)
        before = _steps(status(out))
        for i in range(5000):
            rogue.put(f"pherocom/{run}/robot/1/target", Target(10 ** 6 + i, 999, 999).encode(),
                      congestion_control=block)
        st = wait_for(out, lambda st: all(_steps(st)[r] >= before[r] + 20 for r in (0, 2)),
                      "20 more steps of robots 0 and 2 after the flood")
        assert sw.p.poll() is None, "the forged 'done' statuses ended the run"
        assert all(_steps(st)[r] < 3000 for r in (0, 2)), st  # their own words, not robot 1's
        assert not any("every robot made" in line for line in sw.stderr)
        rc, summary = _stop(sw, out)
    finally:
        if rogue is not None:
            rogue.close()
        sw.kill()
    assert rc == 0, "".join(sw.stderr)[-2000:]
    # the statuses naming robots 0 and 2 on robot 1's key were dropped, each counted
    assert summary["control_dropped"].get("status_forged") == 2 * rounds, summary["control_dropped"]
    truth = json.loads((out / "world_truth.json").read_text())
    refused = truth["refused_targets"]
    assert refused.get("step", 0) >= 1 and 5000 <= refused.get("step", 0) + refused.get("flood", 0) <= 5010, refused
    per = {p["id"]: p for p in summary["per_robot"]}
    assert per[0]["step_timeouts"] == per[2]["step_timeouts"] == 0  # their service did not degrade
    # the ground truth counts only steps that ended in the world: at most one per robot in flight more
    # in the robots' counts (and one per step time-out), never the 5,000 targets
    robots, world = summary["robot_steps"], summary["world_robot_steps"]
    # (and one per refused target of a disc pushed off its cell)
    slack = 3 + sum(p["step_timeouts"] + p["invalid_targets"] for p in per.values())
    assert world <= robots <= world + slack, (robots, world, slack)
    last = (out / "task_points.csv").read_text().strip().splitlines()[-1].split(",")
    assert int(float(last[1])) <= world
    # secrets do not outlive the run; a later ctl says so in one line
    assert not (out / "auth").exists() and not (out / "keys").exists()
    late = ctl(out, "status")
    assert late.returncode == 2 and "has ended" in late.stderr and len(late.stderr.strip().splitlines()) == 1, \
        late.stderr


def test_300_idle_connections_starve_neither_ctl_nor_a_world_restart(tmp_path):
    """A stranger opens 300 TCP connections to the run's endpoint and sends nothing; meanwhile ctl
    works three times out of three, the world is SIGKILLed and the keeper's restart gets in, and
    the robots step on."""
    out = tmp_path / "run"
    sw = _swarm(out)
    held: list[socket.socket] = []
    try:
        held = hold_idle_connections(sw, out)
        for _ in range(3):
            r = ctl(out, "--json", "status")
            assert r.returncode == 0, r.stderr
        st = json.loads(r.stdout)
        world_pid = st["world_pid"]
        os.kill(world_pid, signal.SIGKILL)
        m = sw.wait_line(BACK, 60)
        assert int(m.group(1)) != world_pid
        before = _steps(status(out))
        wait_for(out, lambda st: all(_steps(st)[r] >= before[r] + 5 for r in before), "5 more steps per robot")
        for s in held:
            s.close()
        rc, summary = _stop(sw, out)
    finally:
        for s in held:
            s.close()
        sw.kill()
    assert rc == 0 and summary["world_restarts"] == 1 and summary["world_back"], summary.get("error")


@pytest.mark.slow  # 21 s; the flood test runs in the default suite (make test-slow)
def test_a_member_cannot_speak_for_another_robot_nor_merge_a_whole_map_without_signatures(tmp_path):
    """The default, unsigned frames (issue 19): robot 1's own credentials put, on its own
    ``vibit/<tile>/1`` key where robot 0 listens, frames whose header names robot 2, and frames of
    the whole map at psi 1.0 stated at robot 0's cell (at r_t 3 a window has at most 49 cells). The
    first are unauthenticated, the second malformed; no
    robot merges more than its r_t window per aggregation, and every robot steps on."""
    import time

    import numpy as np
    import zenoh

    from pherocom.agent.vibit import Message
    from pherocom.transport.keys import region_of
    from pherocom.transport.wire import encode
    from pherocom.world.maps import load_env

    out = tmp_path / "run"
    # r_t 3 as in the issue; the range judged on the stated cell, so a frame stated at robot 0's cell
    # reaches the window check wherever robot 1 really is
    sw = Proc([*PHEROCOM, "swarm", "--out", str(out), "--json", "--no-plots", "--env", "E1", "--robots", "3",
               "--radius", "3", "--range-from", "stated", "--duration", "0", "--speedup", "4", "--quiet"])
    rogue = None
    n = 8
    try:
        run, rogue = _rogue(sw, out)
        free = load_env("E1").free
        block = zenoh.CongestionControl.BLOCK
        tiles = sorted({region_of((x, y)) for y in range(free.shape[0]) for x in range(free.shape[1])})
        for i in range(n):  # robot 0 steps slowly (speed-up 4): its last status's cell is a cell or two old
            victim = tuple(next(r["cell"] for r in status(out)["robots"] if r["id"] == 0))
            x, y = victim
            as_2 = Message(2, 10 ** 6 + i, victim, max(0, x - 3), max(0, y - 3),
                           np.ones((min(20, y + 4) - max(0, y - 3), min(30, x + 4) - max(0, x - 3))))
            whole = Message(1, 10 ** 6 + i, victim, 0, 0, np.ones(free.shape))
            for t in tiles:  # on every region: robot 0 hears each at least once, on its own
                for m in (as_2, whole):  # one every 10 ms: within the router's cap (4 x 4 x 20 frames/s)
                    rogue.put(f"pherocom/{run}/vibit/{t}/1", encode(m, free, run), congestion_control=block)
                    time.sleep(0.01)
        before = {r["id"]: r["steps"] for r in status(out)["robots"]}
        rc, summary = _others_step_on_then_stop(sw, out, before)
    finally:
        if rogue is not None:
            rogue.close()
        sw.kill()
    assert rc == 0 and not summary["vibit_auth"]["signed"]
    per = {p["id"]: p for p in summary["per_robot"]}
    d0 = per[0]["dropped"]
    assert d0["unauthenticated"] >= n, d0  # robot 0 listens on its own tile: it heard every one
    assert d0["malformed"] >= n, d0
    for p in per.values():  # never more than the r_t = 3 window (7 x 7) per accepted message
        assert p["cells_received"] <= 49 * p["aggregations"], p


def test_a_members_flood_is_capped_at_the_router_and_counted_at_the_robots(tmp_path):
    """Robot 1's credentials put frames naming robot 1 on robot 0's region as fast as a process can,
    a 1,000-frame burst and then 2 s more (issue 19, hole b: 1,000-frame bursts overflowed every
    receiver's ring). The router lets each member in at 4x its fastest honest steps; a robot takes
    1.5x of that from one sender and counts the rest as flood, without decoding it. Robots 0 and 2
    step on, no ring overflows, robot 0 counts flood, and every frame heard lands in one bucket."""
    import time

    import numpy as np
    import zenoh

    from pherocom.agent.vibit import Message
    from pherocom.transport.keys import region_of
    from pherocom.transport.wire import encode
    from pherocom.world.maps import load_env

    out = tmp_path / "run"
    sw = _swarm(out)
    rogue = None
    sent = 0
    try:
        run, rogue = _rogue(sw, out)
        free = load_env("E1").free
        frame = encode(Message(1, 10 ** 6, (1, 1), 1, 1, np.full((1, 1), 0.5)), free, run)
        block = zenoh.CongestionControl.BLOCK
        before = _steps(status(out))
        pubs = {}

        def victims_key() -> str:  # robot 0's region now, where it listens
            x, y = next(r["cell"] for r in status(out)["robots"] if r["id"] == 0)
            k = f"pherocom/{run}/vibit/{region_of((x, y))}/1"
            if k not in pubs:
                pubs[k] = rogue.declare_publisher(k, congestion_control=block)
            return k

        pub = pubs[victims_key()]
        for _ in range(1000):  # a burst: the router lets a few in (one per 1/3,200 s)
            pub.put(frame)
        sent = 1000
        for _ in range(8):  # then 2 s at 2,500 frames/s, within the router's cap, over 1.5x a robot's
            pub = pubs[victims_key()]
            t = time.perf_counter()
            for i in range(625):
                while time.perf_counter() < t + i / 2500:
                    pass
                pub.put(frame)
            sent += 625
        rc, summary = _others_step_on_then_stop(sw, out, before)
    finally:
        if rogue is not None:
            rogue.close()
        sw.kill()
    assert rc == 0
    per = {p["id"]: p for p in summary["per_robot"]}
    assert per[0]["dropped"]["flood"] > 0, per[0]["dropped"]  # its region's flood, however often it drains
    for rid in (0, 2):
        p = per[rid]
        assert p["ring_full"] == 0, p
        c = p["counters"]
        assert c["received"] == p["messages_heard"], p  # every frame heard was counted once
        accounted = sum(p["dropped"].values()) + c["aggregations"]
        assert 0 <= c["received"] - accounted <= 16, c  # the rest were waiting for the next cycle
