"""Robot presence from Zenoh liveliness tokens (deploy/presence.py): real processes on loopback
(explicit endpoints, scouting off), a secure run with one remote robot. A SIGKILLed local robot's
token goes with it; a SIGKILLed remote robot's token goes, and it is counted as lost once
``--remote-timeout`` passed without it; robot 1's credentials cannot declare robot 2's token (the
router refuses it) and a second token of robot 1's id is ignored and counted."""

from __future__ import annotations

import os
import re
import signal
import time

from swarm_support import Proc, assert_no_process_left, ctl, run_pids, status, summary_of, tear_down, wait_for
from test_swarm_acl import _open
from test_swarm_hosts import WAITING, robot, swarm


def _robots(st: dict) -> dict[int, dict]:
    return {r["id"]: r for r in st["robots"]}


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
        r = ctl(out, "stop", timeout=60)
        assert r.returncode == 0, r.stderr
        rc = sw.finish()
    finally:
        tear_down(rogue, sw, far)
    s, per = summary_of(sw, rc)
    assert (per[0]["present"], per[0]["alive"], per[0]["ended_by"]) == (False, False, "exited (-9)")
    assert (per[1]["present"], per[1]["alive"], per[1]["ended_by"]) == (True, True, None)
    assert (per[2]["present"], per[2]["alive"], per[2]["ended_by"], per[2]["exit_code"]) == (False, False, "lost", -1)
    assert s["control_dropped"] == {"alive_foreign": 1}
    assert_no_process_left(run_pids(out))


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
        r = ctl(out, "stop", timeout=60)
        assert r.returncode == 0, r.stderr
        rc = sw.finish()
    finally:
        tear_down(sw)
    s, per = summary_of(sw, rc)
    assert (per[0]["pids"], per[0]["restarts"], per[0]["alive"], per[0]["ended_by"]) == ([victim, new], 1, True, None)
    assert (per[1]["restarts"], per[1]["alive"], per[1]["ended_by"]) == (0, True, None)
    assert [(e["op"], e["arg"], e["via"]) for e in s["events"]] == [("robot-lost", {"robot": 0}, "launcher"),
                                                                      ("stop", {}, "ctl")]
    assert_no_process_left(run_pids(out) + [victim])
