"""Robot presence from Zenoh liveliness tokens (deploy/presence.py): real processes on loopback
(explicit endpoints, scouting off), a secure run with one remote robot. A SIGKILLed local robot's
token goes with it; a SIGKILLed remote robot's token goes, and it is counted as lost once
``--remote-timeout`` passed without it; robot 1's credentials cannot declare robot 2's token (the
router refuses it) and a second token of robot 1's id is ignored and counted. A local robot whose
session died while its process lived is restarted; one the operator paused past the lease goes on
once resumed."""

from __future__ import annotations

import os
import re
import signal
import time

import pytest

from swarm_support import Proc, assert_no_process_left, ctl, run_pids, status, summary_of, tear_down, wait_for
from test_swarm_acl import _open
from test_swarm_hosts import WAITING, robot, swarm


def _robots(st: dict) -> dict[int, dict]:
    return {r["id"]: r for r in st["robots"]}


def _stop(sw: Proc, out) -> int:
    """``ctl stop``, and the launcher's exit status."""
    r = ctl(out, "stop", timeout=60)
    assert r.returncode == 0, r.stderr
    return sw.finish()


def test_tokens_tell_who_is_there_and_a_member_holds_only_its_own(tmp_path):
    out = tmp_path / "run"
    sw = swarm(out, "--duration", "0", "--remote-timeout", "2")
    far: Proc | None = None
    rogue = None
    try:
        m = sw.wait_line(WAITING)
        far = robot(m, 2)
        sw.wait_line(re.compile(r"pherocom swarm: ready:"))
        st = wait_for(out, lambda s: all(r["present"] and r["steps"] > 5 for r in s["robots"]), "every token held")
        assert st["control_dropped"] == {}
        run, ep = m.group(3), m.group(2)

        # robot 1's credentials: a token for robot 2 is refused by the router; one of its own id,
        # declared after it on the same link, crosses and is ignored (not its process's) and counted
        rogue = _open(ep, out / "auth" / "robot-1.json")
        refused = rogue.liveliness().declare_token(f"pherocom/{run}/alive/robot/2/forged")
        twin = rogue.liveliness().declare_token(f"pherocom/{run}/alive/robot/1/twin")
        st = wait_for(out, lambda s: s["control_dropped"].get("alive_foreign", 0) >= 1, "the twin token counted")
        assert st["control_dropped"] == {"alive_foreign": 1}, st["control_dropped"]  # robot 2's never came
        twin.undeclare()
        refused.undeclare()
        rogue.close()
        rogue = None
        assert all(r["present"] and r["alive"] for r in status(out)["robots"])  # nobody lost a token to it

        # a local robot SIGKILLed: its exit status, and its token gone
        local_pid = _robots(status(out))[0]["pid"]
        os.kill(local_pid, signal.SIGKILL)
        sw.wait_line(re.compile(rf"robot 0 \(pid {local_pid}\) exited with status -9"), 30)
        wait_for(out, lambda s: _robots(s)[0]["present"] is False, "robot 0's token gone", 30)

        # the remote robot SIGKILLed: its token goes at once, and it is lost --remote-timeout later
        killed_at = time.monotonic()
        os.kill(far.p.pid, signal.SIGKILL)
        assert far.finish(10) == -signal.SIGKILL
        wait_for(out, lambda s: _robots(s)[2]["present"] is False, "robot 2's token gone", 30)
        sw.wait_line(re.compile(r"robot 2 \(pid \d+ on .*\) sent no status for 2 s: counted as lost"), 30)
        assert time.monotonic() - killed_at >= 2.0
        assert _robots(status(out))[1]["present"]
        rc = _stop(sw, out)
    finally:
        tear_down(rogue, sw, far)
    s, per = summary_of(sw, rc)
    assert (per[0]["present"], per[0]["alive"], per[0]["ended_by"]) == (False, False, "exited (-9)")
    assert (per[1]["present"], per[1]["alive"], per[1]["ended_by"]) == (True, True, None)
    assert (per[2]["present"], per[2]["alive"], per[2]["ended_by"], per[2]["exit_code"]) == (False, False, "lost", -1)
    assert s["control_dropped"] == {"alive_foreign": 1}
    assert_no_process_left(run_pids(out))


@pytest.mark.slow  # 21 s: zenoh's 10 s lease plus the timeout (make test-slow)
def test_a_local_robot_whose_session_died_is_lost_and_started_again(tmp_path):
    """SIGSTOP on a local robot (not ``ctl pause``: the launcher does not know): its link's lease
    expires and zenoh withdraws its token while its process lives; ``--remote-timeout`` later the
    launcher counts it lost, as a remote robot, kills it and starts a new process for its id, which
    steps on beside the untouched other robot."""
    out = tmp_path / "run"
    sw = swarm(out, "--duration", "0", "--remote-timeout", "2", remote=0)
    try:
        sw.wait_line(re.compile(r"pherocom swarm: ready:"))
        st = wait_for(out, lambda s: all(r["present"] and r["steps"] > 5 for r in s["robots"]), "every token held")
        victim = _robots(st)[0]["pid"]
        os.kill(victim, signal.SIGSTOP)
        stopped_at = time.monotonic()
        m = sw.wait_line(re.compile(rf"robot 0 \(pid {victim}\) held no liveliness token for 2 s while its process "
                                    rf"lived: counted as lost; robot 0 restarted \(pid {victim} -> (\d+)\)"), 90)
        assert time.monotonic() - stopped_at >= 2.0
        new = int(m.group(1))
        st = wait_for(out, lambda s: _robots(s)[0]["present"] and _robots(s)[0]["steps"] > 5, "the new robot 0 stepping")
        assert _robots(st)[0]["pid"] == new and _robots(st)[1]["alive"]
        rc = _stop(sw, out)
    finally:
        tear_down(sw)
    s, per = summary_of(sw, rc)
    assert (per[0]["pids"], per[0]["restarts"], per[0]["alive"], per[0]["ended_by"]) == ([victim, new], 1, True, None)
    assert (per[1]["restarts"], per[1]["alive"], per[1]["ended_by"]) == (0, True, None)
    assert [(e["op"], e["arg"], e["via"]) for e in s["events"]] == [("robot-lost", {"robot": 0}, "launcher"),
                                                                      ("stop", {}, "ctl")]
    assert_no_process_left(run_pids(out) + [victim])


@pytest.mark.slow  # 24 s: a 10 s lease twice over (make test-slow); it failed once with a cold numba cache compiling beside it
def test_a_robot_paused_past_the_lease_and_resumed_goes_on(tmp_path):
    """``ctl pause`` for longer than zenoh's 10 s link lease: the router withdraws the stopped
    robot's token, and the launcher, which paused it, does not judge it meanwhile; on ``ctl resume``
    its client session reconnects by itself and declares its token again (measured: 11-22 ms after
    the SIGCONT), and the same process steps on: neither lost nor restarted, twice --remote-timeout
    after the resume."""
    out = tmp_path / "run"
    timeout = 2.0
    sw = swarm(out, "--duration", "0", "--remote-timeout", f"{timeout:g}", remote=0)
    try:
        sw.wait_line(re.compile(r"pherocom swarm: ready:"))
        st = wait_for(out, lambda s: all(r["present"] and r["steps"] > 5 for r in s["robots"]), "every token held")
        pid = _robots(st)[0]["pid"]
        r = ctl(out, "pause", "0")
        assert r.returncode == 0, r.stderr
        st = wait_for(out, lambda s: _robots(s)[0]["present"] is False, "robot 0's lease expired", 60)
        held = _robots(st)[0]["steps"]
        assert (_robots(st)[0]["pid"], _robots(st)[0]["paused"], _robots(st)[0]["alive"]) == (pid, True, True)
        r = ctl(out, "resume", "0")
        assert r.returncode == 0, r.stderr
        resumed_at = time.monotonic()
        wait_for(out, lambda s: _robots(s)[0]["present"] and _robots(s)[0]["steps"] > held + 20, "robot 0 stepping on")
        while time.monotonic() - resumed_at < 2 * timeout:  # a lost robot would be restarted by now
            st = status(out)
        assert (_robots(st)[0]["pid"], _robots(st)[0]["present"], _robots(st)[0]["paused"]) == (pid, True, False)
        rc = _stop(sw, out)
    finally:
        tear_down(sw)
    s, per = summary_of(sw, rc)
    assert not any("counted as lost" in line for line in sw.stderr), "".join(sw.stderr)
    assert (per[0]["pids"], per[0]["restarts"], per[0]["alive"], per[0]["ended_by"]) == ([pid], 0, True, None)
    assert per[0]["steps"] > held + 20
    assert [(e["op"], e["via"]) for e in s["events"]] == [("pause", "ctl"), ("resume", "ctl"), ("stop", "ctl")]
    assert_no_process_left(run_pids(out))
