"""``pherocom host`` (deploy/host.py): one command on another host runs a whole block of a run's
remote robots, forked from that host's own warm fork server; they join the run, end with it, and a
robot killed there is reported by the launcher. Real processes and real zenoh: on loopback, and
between two network namespaces joined by a veth pair (the two_hosts fixture, conftest.py)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

from pherocom.deploy.host import parse_robots
from swarm_support import (
    PHEROCOM, Proc, assert_no_process_left, ctl, run_pids, status, summary_of, tear_down, wait_for,
)

HOST_LINE = re.compile(r"pherocom swarm: host (\d+) of (\d+): robots (\S+): on that host run `pherocom host "
                       r"--join FILE` with FILE a copy of (\S+/join_host_\d+\.json)")
HOST_READY = re.compile(r"pherocom host: ready: robots (\S+) of run (\S+) \((\d+) processes")
SWARM_READY = re.compile(r"pherocom swarm: ready:")


def launcher(out: Path, robots: int, remote: int, *args: str, env: str = "E1", prefix: tuple[str, ...] = ()) -> Proc:
    return Proc([*prefix, *PHEROCOM, "swarm", "--env", env, "--robots", str(robots), "--remote", str(remote),
                 "--radius", "6", "--speedup", "40", "--out", str(out), "--json", "--no-plots", "--quiet",
                 "--duration", "0", "--remote-timeout", "3", *args])


def host(join: Path, out: Path, *args: str, prefix: tuple[str, ...] = ()) -> Proc:
    return Proc([*prefix, *PHEROCOM, "host", "--join", str(join), "--out", str(out), "--json", *args])


def copy_join(src: Path, folder: Path) -> Path:
    """What ``scp -p`` does: the join file on the other host, still 0600."""
    folder.mkdir(parents=True, exist_ok=True)
    dst = folder / src.name
    shutil.copy2(src, dst)
    assert dst.stat().st_mode & 0o777 == 0o600
    return dst


def by_id(out: Path, prefix: tuple[str, ...] = ()) -> dict[int, dict]:
    return {r["id"]: r for r in status(out, prefix)["robots"]}


def remote_pid(out: Path, rid: int) -> int:
    """A remote robot's pid as the launcher knows it (pids.json, written again once the run is ready)."""
    return next(r["pid"] for r in json.loads((out / "pids.json").read_text())["remote"] if r["name"] == f"robot_{rid}")


HOST_PROGRESS = re.compile(r"pherocom host: t=\s*[\d.]+s robots alive=(\d+)/(\d+) steps/s per robot=([\d.]+)")


def host_pids(summary: dict) -> list[int]:
    return [summary["host_pid"], *summary["helpers"], *(r["pid"] for r in summary["robots"])]


# -- bad input: one line, exit status 2, before anything starts ------------------------------------
@pytest.fixture
def host_join(tmp_path) -> Path:
    from pherocom.transport.credentials import write_host_join

    d = tmp_path / "auth"
    d.mkdir(mode=0o700)
    return write_host_join(d, 0, "pw", "R-1", ["tcp/127.0.0.1:9"], {i: {"user": f"robot-{i}", "password": "p"}
                                                                   for i in range(40, 44)})


@pytest.mark.parametrize("args, message", [
    (["--connect", "tcp/127.0.0.1:9", "--run", "R", "--robots", "79-40"], "--robots '79-40': a range A-B needs A <= B"),
    (["--connect", "tcp/127.0.0.1:9", "--run", "R", "--robots", "40-"], "--robots '40-': want robot ids as A-B"),
    (["--connect", "tcp/127.0.0.1:9", "--run", "R", "--robots", "4,4"], "--robots '4,4': an id is named twice"),
    (["--join", "{tmp}/nowhere.json"], "cannot read the credential file {tmp}/nowhere.json"),
    (["--run", "R"], "need --join FILE"),
    (["--join", "{join}", "--robots", "40-45"], "holds robots 40-43 only (not 44-45)"),
    (["--join", "{join}", "--run", "other"], "is for run R-1, not other"),
    (["--join", "{robot_join}"], "is not a host join file"),
    (["--join", "{join}", "--give-up", "-1"], "--give-up must be >= 0 seconds"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, host_join, capsys, args, message):
    from pherocom.deploy.cli import main
    from pherocom.transport.credentials import write_join

    robot_join = write_join(host_join.parent, 40, "p", "R-1", [])
    fill = dict(tmp=tmp_path, join=host_join, robot_join=robot_join)
    rc = main(["host", *(a.format(**fill) for a in args)])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("pherocom host: error: ") and message.format(**fill) in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (Path("runs").exists() and any(Path("runs").glob("host-R*")))  # nothing started, nothing written


def test_bad_range_from_the_command_line_has_no_traceback(tmp_path):
    r = subprocess.run([*PHEROCOM, "host", "--connect", "tcp/127.0.0.1:9", "--run", "R", "--robots", "x-3"],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.startswith("pherocom host: error: --robots 'x-3'"), r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


# -- on loopback --------------------------------------------------------------------------------------
@pytest.mark.slow  # 10 s (make test-slow)
def test_a_host_block_joins_its_user_hears_only_its_robots_and_ctrl_c_leaves_nothing(tmp_path):
    """Robots 2-3 run under one `pherocom host`; its zenoh user hears its robots' statuses and
    liveliness tokens but not robot 0's, and what it puts reaches no one; SIGINT on the host stops both robots (the launcher
    sees them end), the host exits 130 and leaves no process; the run goes on and ends normally."""
    import zenoh

    from pherocom.transport import credentials
    from pherocom.transport.protocol import CmdStop
    from pherocom.transport.zconf import zenoh_config

    out = tmp_path / "run"
    sw = launcher(out, 4, 2)
    hp, sess = None, None
    try:
        m = sw.wait_line(HOST_LINE)
        assert m.group(1, 2, 3) == ("0", "1", "2-3")
        hp = host(copy_join(Path(m.group(4)), tmp_path / "far"), tmp_path / "far" / "out")
        hm = hp.wait_line(HOST_READY, 120)
        assert hm.group(1) == "2-3" and hm.group(3) == "2"
        sw.wait_line(SWARM_READY, 120)
        cfg = json.loads((out / "config.json").read_text())
        run, ep = cfg["run"], cfg["connect"][0]
        conf = zenoh_config("client", [ep], [], None, False)
        credentials.apply_to_config(conf, credentials.load(out / "auth" / "host-0.json"))
        sess = zenoh.open(conf)
        heard: list[str] = []
        subs = [sess.declare_subscriber(f"pherocom/{run}/robot/{i}/status", lambda s: heard.append(str(s.key_expr)))
                for i in (0, 2)]
        tokens = [sess.liveliness().get(f"pherocom/{run}/alive/robot/{i}/*", timeout=10) for i in (0, 2)]
        tokens = [[str(r.ok.key_expr) for r in replies if r.ok is not None] for replies in tokens]
        assert tokens[0] == [] and len(tokens[1]) == 1 and "/alive/robot/2/" in tokens[1][0], tokens
        for _ in range(3):
            sess.put(f"pherocom/{run}/cmd/robots", CmdStop().encode())  # the host's user sends nothing
            time.sleep(0.3)
        wait_for(out, lambda st: all(r["steps"] > 20 for r in st["robots"]), "20 steps per robot")
        assert any(k.endswith("/robot/2/status") for k in heard), heard
        assert not any(k.endswith("/robot/0/status") for k in heard), heard
        del subs
        hp.p.send_signal(signal.SIGINT)
        hrc = hp.finish(60)
        for rid in (2, 3):
            sw.wait_line(re.compile(rf"robot {rid} \(pid \d+ on \S+\) ended on its own"), 30)
        before = by_id(out)
        wait_for(out, lambda st: all(r["steps"] > before[r["id"]]["steps"] + 10 for r in st["robots"] if r["id"] < 2),
                 "robots 0 and 1 stepping on")
        r = ctl(out, "stop", timeout=60)
        assert r.returncode == 0, r.stderr
        rc = sw.finish(90)
    finally:
        tear_down(sess, sw, hp)
    assert hrc == 130, "".join(hp.stderr)[-2000:]
    hs = json.loads("".join(hp.stdout))
    assert [r["ended"] for r in hs["robots"]] == ["ok", "ok"] and hs["exit_status"] == 130
    assert hs["bad_statuses"] == 0  # its robots' statuses, each on its own key
    assert [r["present"] for r in hs["robots"]] == [True, True] and hs["control_dropped"] == {}  # their tokens
    assert "interrupted (SIGINT): 2 of 2 robots ended cleanly; exit status 130" in "".join(hp.stderr)
    assert not (tmp_path / "far" / "out" / "auth").exists()  # the per-robot credential copies are gone
    s, per = summary_of(sw, rc)
    assert [per[i]["pid"] for i in (2, 3)] == [r["pid"] for r in hs["robots"]]
    assert all(per[i]["remote"] and per[i]["ended_by"] == "ended" and per[i]["steps"] > 20 for i in (2, 3))
    assert all(per[i]["alive"] and per[i]["steps"] > per[2]["steps"] for i in (0, 1))
    assert_no_process_left(run_pids(out) + host_pids(hs))


@pytest.mark.slow
def test_two_hosts_end_when_their_run_goes_away(tmp_path):
    """--remote-hosts 2: a line and a join file per block, one `pherocom host` each. SIGKILL on the
    launcher (its world and local robots end with it): no word from the world for --give-up
    seconds, each host stops its block and exits 3, leaving no process."""
    out = tmp_path / "run"
    sw = launcher(out, 3, 2, "--remote-hosts", "2")
    hosts: list[Proc] = []
    try:
        sw.wait_line(re.compile(r"pherocom swarm: host 1 of 2: "))
        lines = [m for m in map(HOST_LINE.search, sw.stderr) if m]
        assert [m.group(1, 2, 3) for m in lines] == [("0", "2", "1"), ("1", "2", "2")]
        hosts = [host(Path(m.group(4)), tmp_path / f"far{k}", "--give-up", "3") for k, m in enumerate(lines)]
        for k, hp in enumerate(hosts):
            assert hp.wait_line(HOST_READY, 120).group(1) == str(k + 1)
        sw.wait_line(SWARM_READY, 120)
        wait_for(out, lambda st: all(r["steps"] > 10 for r in st["robots"]), "10 steps per robot")
        pids = run_pids(out)
        os.kill(sw.p.pid, signal.SIGKILL)
        codes = [hp.finish(60) for hp in hosts]
    finally:
        tear_down(sw, hosts)
    assert codes == [3, 3], [("".join(hp.stderr))[-1000:] for hp in hosts]
    left = [p for p in pids if p != sw.p.pid]
    for k, hp in enumerate(hosts):
        assert "no word from the world of run" in "".join(hp.stderr)
        hs = json.loads("".join(hp.stdout))
        assert hs["exit_status"] == 3 and not hs["stop_heard"] and hs["ids"] == [k + 1]
        assert hs["robots"][0]["steps"] > 10 and hs["robots"][0]["ended"] == "ok"  # it gave up: a clean end
        left += host_pids(hs)
    assert_no_process_left(left, 15)


# -- two hosts ----------------------------------------------------------------------------------------
def _block_on_host_b(tmp_path, two_hosts, local: int, remote: int, env: str, victim: int) -> None:
    """The launcher, the world and ``local`` robots on host A; ``remote`` robots on host B under one
    `pherocom host`, reaching A only over the veth. A stranger on B (no join file) is refused; robot
    ``victim`` is SIGKILLed inside B; the host says so, the launcher counts it lost, the others step
    on; the launcher's stop ends the host's block (exit 1: a robot died)."""
    host_a, host_b = two_hosts
    out = tmp_path / "run"
    ep = "tcp/10.231.0.1:7447"
    sw = launcher(out, local + remote, remote, "--listen", ep, env=env, prefix=host_a)
    hp = None
    try:
        m = sw.wait_line(HOST_LINE, 120)
        ids = list(parse_robots(m.group(3)))
        assert ids == list(range(local, local + remote))
        run = json.loads((out / "config.json").read_text())["run"]
        stranger = Proc([*host_b, *PHEROCOM, "host", "--connect", ep, "--run", run, "--robots", f"{ids[0]}-{ids[-1]}",
                         "--out", str(tmp_path / "stranger")])  # B with the run's address and ids, no join file
        join = copy_join(Path(m.group(4)), tmp_path / "hostB")
        hp = host(join, tmp_path / "hostB" / "out", "--give-up", "30", prefix=host_b)
        assert stranger.finish(60) == 2
        err = "".join(stranger.stderr)
        assert "cannot open the zenoh session" in err and len(err.strip().splitlines()) == 1, err
        hm = hp.wait_line(HOST_READY, 60 + 5 * remote)
        assert hm.group(3) == str(remote)
        sw.wait_line(SWARM_READY, 60 + 5 * remote)
        hp.wait_line(HOST_PROGRESS, 30)  # 5 s after its ready line: the run is under way
        pid = remote_pid(out, victim)
        k = subprocess.run([*host_b, "kill", "-KILL", str(pid)], capture_output=True, text=True, timeout=20)
        assert k.returncode == 0, k.stderr
        hp.wait_line(re.compile(rf"pherocom host: robot {victim} \(pid {pid}\) killed by SIGKILL"), 30)
        sw.wait_line(re.compile(rf"robot {victim} \(pid {pid} on \S+\) sent no status for 3 s: counted as lost"), 30)
        before = by_id(out, host_a)
        assert before[victim]["alive"] is False
        wait_for(out, lambda st: all(r["steps"] > before[r["id"]]["steps"] + 10 for r in st["robots"]
                                     if r["id"] != victim), "10 more steps for every other robot", prefix=host_a)
        r = ctl(out, "stop", timeout=60, prefix=host_a)
        assert r.returncode == 0, r.stderr
        rc = sw.finish(120)
        hrc = hp.finish(60)
    finally:
        tear_down(sw, hp)
    s, per = summary_of(sw, rc)
    assert hrc == 1, "".join(hp.stderr)[-2000:]
    hs = json.loads("".join(hp.stdout))
    ended = {r["id"]: r["ended"] for r in hs["robots"]}
    assert ended == {i: "killed by SIGKILL" if i == victim else "ok" for i in ids}
    assert {r["id"]: r["present"] for r in hs["robots"]} == {i: i != victim for i in ids}  # its token went with it
    assert f"the run ended: {remote - 1} of {remote} robots ended cleanly; died: {victim} (pid {pid}, killed by " \
           "SIGKILL); exit status 1" in "".join(hp.stderr)
    assert {i: per[i]["pid"] for i in ids} == {r["id"]: r["pid"] for r in hs["robots"]}
    assert per[victim]["alive"] is False and per[victim]["ended_by"] == "lost" and per[victim]["remote"]
    for i in per:
        if i != victim:
            assert per[i]["alive"] and per[i]["ended_by"] is None and per[i]["steps"] > per[victim]["steps"], per[i]
    assert all(per[i]["remote"] == (i in ids) for i in per)
    assert sum(per[i]["aggregations"] for i in ids) > 0  # host B's robots heard the radio through A's router
    assert_no_process_left(run_pids(out) + host_pids(hs))


@pytest.mark.slow  # 18 s; the 20-robot block below and test_robot_on_another_host cover it
def test_a_host_block_on_another_host_loses_one_robot(tmp_path, two_hosts):
    _block_on_host_b(tmp_path, two_hosts, local=2, remote=4, env="E1", victim=3)


@pytest.mark.slow
def test_twenty_robots_on_another_host_lose_one(tmp_path, two_hosts):
    _block_on_host_b(tmp_path, two_hosts, local=4, remote=20, env="E4", victim=13)
