"""The control plane's rules without a process (issue 20): which target becomes a step at the world
(world/targets.py), whose a payload on a per-robot key is (transport/protocol.owned), the launcher's
step budget against the ground truth, the router's accept settings (on a real zenoh router) and the
world keeper's backoff. Hypothesis drives the rules over every input shape."""

from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pherocom.transport.protocol import AggEvent, NotOwned, PheromoneMap, Target, owned
from pherocom.world.targets import CELL_REFUSALS, REFUSALS, RobotSteps, TargetDesk, consumes, judge

FREE = np.ones((6, 8), bool)
FREE[2, 3] = FREE[4, 0] = False

steps = st.builds(RobotSteps, step=st.integers(0, 50), inc=st.integers(0, 3), ended=st.booleans(),
                  active=st.booleans())
targets = st.builds(Target, step=st.integers(-2, 60), x=st.integers(-3, 10), y=st.integers(-3, 8),
                    inc=st.integers(0, 4))
cells = st.tuples(st.integers(0, 7), st.integers(0, 5)).filter(lambda c: FREE[c[1], c[0]])


@settings(max_examples=400, deadline=None)
@given(cur=steps, t=targets, here=cells)
def test_a_target_moves_a_disc_only_as_its_robots_next_step_to_a_free_neighbour(cur, t, here):
    v = judge(FREE, here, cur, t)
    assert v in ("move", "repeat", "ignore") + REFUSALS
    next_number = (t.inc == cur.inc and t.step == cur.step + 1) or (t.inc > cur.inc and t.step == 1)
    cell_ok = 0 <= t.x < 8 and 0 <= t.y < 6 and FREE[t.y, t.x] and max(abs(t.x - here[0]), abs(t.y - here[1])) <= 1
    assert (v == "move") == (next_number and cell_ok)
    if v in CELL_REFUSALS:  # the cell is judged only for the next number
        assert next_number and not cell_ok
    if v == "step":
        assert not next_number and not (t.inc == cur.inc and t.step == cur.step and (cur.active or cur.ended))
    if v in ("repeat", "ignore"):  # a copy of the robot's current step: answered again or left to finish
        assert (t.inc, t.step) == (cur.inc, cur.step) and (v == "ignore") == cur.active
    assert consumes(v) == (v == "move" or v in CELL_REFUSALS)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 5), st.integers(1, 10 ** 6)), max_size=300))
def test_the_desk_hands_over_one_target_per_robot_and_counts_the_rest_as_flood(puts):
    d = TargetDesk()
    for rid, k in puts:
        d.put(rid, Target(k, 0, 0))
    got = d.take()
    newest = {}
    for rid, k in puts:
        newest[rid] = k
    assert [(r, t.step) for r, t in got] == sorted(newest.items())
    assert d.refused["flood"] == len(puts) - len(newest) and d.take() == []


@settings(max_examples=200, deadline=None)
@given(named=st.integers(0, 300), key=st.integers(0, 300))
def test_a_payload_is_its_keys_robots_or_not_at_all(named, key):
    for p in (AggEvent(named, 1, [(2, 3)]), PheromoneMap(named, 4, np.full((2, 2), 0.5))):
        if named == key:
            assert owned(p, key) is p
        else:
            with pytest.raises(NotOwned):
                owned(p, key)
    assert PheromoneMap.robot_id_of(PheromoneMap(named, 4, np.full((2, 2), 0.5)).encode()) == named


def test_done_needs_the_ground_truths_steps_not_only_the_robots_word():
    from types import SimpleNamespace as NS

    from pherocom.deploy.swarm import _all_done

    kids = {r: NS(alive=lambda: True) for r in (0, 1, 2)}
    said = {r: NS(state="done", steps=999_999, invalid=0) for r in (0, 1, 2)}  # RobotStatus fields
    truth = NS(robots=[0, 1, 2], robot_steps=[3000, 76, 3000])  # WorldStatus fields
    assert not _all_done(kids, said, truth, 3000)  # robot 1 said done, the world saw 76 steps
    assert not _all_done(kids, said, None, 3000)  # no word from the world yet
    assert _all_done(kids, said, NS(robots=[0, 1, 2], robot_steps=[3000, 3001, 3000]), 3000)
    said[1].invalid = 2  # two of its targets refused (a disc pushed off its cell): no step ends, but its steps
    assert _all_done(kids, said, NS(robots=[0, 1, 2], robot_steps=[3000, 2998, 3000]), 3000)


def test_the_keepers_backoff_outlasts_a_hold_and_ends_a_world_that_cannot_start():
    from pherocom.deploy.world_keeper import RESTART_WINDOW_S, backoff

    waits = [backoff(n) for n in range(1, 40)]
    assert waits[0] == 0.0 and all(b >= a for a, b in zip(waits, waits[1:]))
    # the first 8 restarts of one down time are spread over more than the 12 s hold of issue 20
    assert sum(waits[:8]) > 12.0 and RESTART_WINDOW_S > 12.0


# -- the router's accept settings, on a real zenoh router (transport/zconf.harden_router) ------------
def _router(port: int, hardened: bool):
    import zenoh

    from pherocom.transport.zconf import harden_router, zenoh_config

    conf = zenoh_config("router", [], [f"tcp/127.0.0.1:{port}"], None, False)
    return zenoh.open(harden_router(conf) if hardened else conf)


def _member_gets_in(port: int) -> bool:
    import zenoh

    from pherocom.transport.zconf import zenoh_config

    try:
        zenoh.open(zenoh_config("client", [f"tcp/127.0.0.1:{port}"], [], None, False)).close()
        return True
    except Exception:  # noqa: BLE001 - zenoh.ZError: refused
        return False


@pytest.mark.parametrize("hardened", [False, True], ids=["zenoh-defaults", "hardened"])
def test_300_idle_sockets_lock_members_out_only_of_a_router_with_zenohs_defaults(hardened):
    from pherocom.transport.zconf import free_tcp_port

    port = free_tcp_port()
    r = _router(port, hardened)
    held = [socket.create_connection(("127.0.0.1", port)) for _ in range(300)]
    try:
        # accept_pending: zenoh closes every new link at once while that many wait mid-handshake
        assert _member_gets_in(port) == hardened
    finally:
        for s in held:
            s.close()
        r.close()


def test_the_router_sheds_an_idle_socket_after_its_accept_timeout():
    from pherocom.transport.zconf import ROUTER_ACCEPT_TIMEOUT_MS, free_tcp_port

    port = free_tcp_port()
    r = _router(port, True)
    s = socket.create_connection(("127.0.0.1", port))
    t0 = time.monotonic()
    try:
        s.settimeout(ROUTER_ACCEPT_TIMEOUT_MS / 1000 + 5.0)
        assert s.recv(1) == b""  # closed by the router (zenoh's default would hold it for 10 s)
        took = time.monotonic() - t0
        assert ROUTER_ACCEPT_TIMEOUT_MS / 1000 - 0.2 <= took < ROUTER_ACCEPT_TIMEOUT_MS / 1000 + 3.0, took
    finally:
        s.close()
        r.close()



def test_the_routers_vibit_cap_is_per_session_and_shaves_a_burst():
    """transport/zconf.cap_vibit on a real router: one client's 1,000-frame burst gets a handful of
    frames through, while another client's 40 frames, 20 ms apart (a robot at 50 steps/s, under the
    200 frames/s cap), all arrive: each session has its own limiter."""
    import threading

    import zenoh

    from pherocom.transport.zconf import cap_vibit, free_tcp_port, loopback_endpoint, zenoh_config

    ep = loopback_endpoint(free_tcp_port())
    got: dict[str, int] = {}
    lock = threading.Lock()

    def count(sample) -> None:
        with lock:
            k = str(sample.key_expr)
            got[k] = got.get(k, 0) + 1

    with zenoh.open(cap_vibit(zenoh_config("router", [], [ep]), "r/vibit/**", 200.0)), \
            zenoh.open(zenoh_config("client", [ep])) as flooder, zenoh.open(zenoh_config("client", [ep])) as honest, \
            zenoh.open(zenoh_config("client", [ep])) as listener:
        sub = listener.declare_subscriber("r/vibit/**", count)
        probe = honest.declare_publisher("r/probe")
        seen = listener.declare_subscriber("r/probe", lambda s: got.__setitem__("probe", 1))
        deadline = time.monotonic() + 10
        while "probe" not in got and time.monotonic() < deadline:  # until the routes are up
            probe.put(b"x")
            time.sleep(0.05)
        burst = flooder.declare_publisher("r/vibit/a/1", congestion_control=zenoh.CongestionControl.BLOCK)
        for _ in range(1000):
            burst.put(b"f" * 200)
        for _ in range(40):
            honest.put("r/vibit/a/2", b"h" * 200)
            time.sleep(0.02)
        deadline = time.monotonic() + 5
        while got.get("r/vibit/a/2", 0) < 40 and time.monotonic() < deadline:
            time.sleep(0.05)
        sub.undeclare()
        seen.undeclare()
    assert got.get("r/vibit/a/2", 0) == 40, got
    assert 1 <= got.get("r/vibit/a/1", 0) <= 50, got
