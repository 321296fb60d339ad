"""Zenoh's own gate on a run (transport/acl.py, transport/credentials.py, deploy/zenoh_auth.py): the
launcher's router asks every session for a per-run user and password and gives each role only its
keys. Real processes, real Zenoh on loopback: a stranger is refused, a member that forges another
robot's keys or the launcher's commands reaches no one, ctl works for the operator only."""

from __future__ import annotations

import json
import re
import subprocess
import time
from pathlib import Path

import pytest

from swarm_support import PHEROCOM, Proc, assert_no_process_left, ctl, run_pids, status, wait_for

READY = re.compile(r"pherocom swarm: ready:")


def _conf(endpoint: str, cred: Path | None = None):
    from pherocom.transport import credentials
    from pherocom.transport.zconf import zenoh_config

    conf = zenoh_config("client", [endpoint], [], None, False)
    if cred is not None:
        credentials.apply_to_config(conf, credentials.load(cred))
    return conf


def _open(endpoint: str, cred: Path | None = None):
    import zenoh

    return zenoh.open(_conf(endpoint, cred))


def _refused(endpoint: str, cred: Path | None = None, password: str | None = None) -> bool:
    import json as _json

    import zenoh

    conf = _conf(endpoint, cred)
    if password is not None:
        conf.insert_json5("transport/auth/usrpwd/password", _json.dumps(password))
    try:
        s = zenoh.open(conf)
    except Exception:  # noqa: BLE001 - zenoh.ZError: Unable to connect
        return True
    s.close()
    return False


def _steps(out: Path) -> dict[int, int]:
    return {r["id"]: r["steps"] for r in status(out)["robots"]}


def test_a_stranger_and_a_rogue_member_reach_no_one(tmp_path):
    """Secure by default: the run's credentials are 0600 files (never in config.json or a command
    line); a session without them, or with a wrong password, is refused; robot 1's credentials put on
    robot 2's status/target/map/agg, robot 0's arrival, ViBIT frames as robot 2, cmd/robots,
    cmd/robot/0, cmd/world and world/poses, and ask ctl/stop: a viewer sees none of it, nothing stops,
    robot 2 is not moved by the forged target, and every robot keeps stepping. The viewer may read
    everything and send nothing."""
    from pherocom.transport.protocol import CmdStop, Target

    out = tmp_path / "run"
    sw = Proc([*PHEROCOM, "swarm", "--out", str(out), "--json", "--no-plots", "--env", "E1", "--robots", "3",
               "--radius", "inf", "--duration", "0", "--speedup", "40", "--quiet"])
    sessions = []
    try:
        sw.wait_line(READY, 90)
        cfg = json.loads((out / "config.json").read_text())
        run, ep = cfg["run"], cfg["connect"][0]
        auth = out / "auth"
        assert oct(auth.stat().st_mode & 0o777) == "0o700"
        files = sorted(auth.glob("*.json"))
        names = {f.stem for f in files}
        # every role, and a user for each id ctl add may bring (the ViBIT keys' ids)
        robots = sum(n.startswith("robot-") for n in names)
        assert robots >= 3 + 16 and {"world", "operator", "viewer"} | {f"robot-{i}" for i in range(robots)} == names
        assert all(f.stat().st_mode & 0o777 == 0o600 for f in files)
        passwords = [json.loads(f.read_text())["password"] for f in files]
        assert len(set(passwords)) == len(passwords) and all(len(p) >= 24 for p in passwords)
        assert cfg["zenoh_auth_dir"] == str(auth)
        assert not any(p in (out / "config.json").read_text() for p in passwords)
        for pid in run_pids(out):
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
            assert not any(p in cmd for p in passwords), cmd

        # a stranger: no credentials, a wrong password, a made-up user
        assert _refused(ep)
        assert _refused(ep, auth / "robot-1.json", password="not-the-password-of-robot-1")
        robot1 = json.loads((auth / "robot-1.json").read_text())
        assert _refused(ep, auth / "robot-1.json", password=robot1["password"] + "x")

        wait_for(out, lambda st: all(r["steps"] > 10 for r in st["robots"]), "10 steps per robot")
        seen: list[tuple[str, bytes]] = []
        viewer = _open(ep, auth / "viewer.json")
        sessions.append(viewer)
        sub = viewer.declare_subscriber(f"pherocom/{run}/**",
                                        lambda x: seen.append((str(x.key_expr), x.payload.to_bytes())))
        rogue = _open(ep, auth / "robot-1.json")
        sessions.append(rogue)
        viewer2 = _open(ep, auth / "viewer.json")  # another viewer (a session hears its own puts locally)
        sessions.append(viewer2)
        root = f"pherocom/{run}"
        forged = {
            f"{root}/robot/2/status": b"forged-status-of-2",
            f"{root}/robot/2/target": Target(10 ** 6, 55, 1).encode(),
            f"{root}/robot/2/map": b"forged-map-of-2",
            f"{root}/robot/2/agg": b"forged-agg-of-2",
            f"{root}/robot/0/arrival": b"forged-arrival-of-0",
            f"{root}/vibit/0_0/2": b"forged-vibit-as-2",
            f"{root}/cmd/robots": CmdStop().encode(),
            f"{root}/cmd/robot/0": CmdStop().encode(),
            f"{root}/cmd/world": CmdStop().encode(),
            f"{root}/world/poses": b"forged-poses",
            f"{root}/world/status": b"forged-world-status",
        }
        import zenoh

        block = zenoh.CongestionControl.BLOCK
        marker = b"robot-1-own-agg-" + str(time.monotonic()).encode()  # allowed: robot 1's own key
        for _ in range(3):
            for k, v in forged.items():
                rogue.put(k, v, congestion_control=block)
            viewer2.put(f"{root}/cmd/robots", CmdStop().encode(), congestion_control=block)  # read only
            viewer2.put(f"{root}/robot/2/target", Target(10 ** 6, 55, 1).encode(), congestion_control=block)
            time.sleep(0.2)
        assert list(rogue.get(f"{root}/ctl/stop", payload="{}", timeout=3.0)) == []  # not the operator's
        assert list(viewer2.get(f"{root}/ctl/stop", payload="{}", timeout=3.0)) == []
        rogue.put(f"{root}/robot/1/agg", marker, congestion_control=block)
        deadline = time.monotonic() + 20
        while not any(v == marker for _k, v in list(seen)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert any(v == marker for _k, v in list(seen)), "the member's own key did not cross: the test proves nothing"
        got = list(seen)
        assert any(k.endswith("/robot/2/status") for k, _v in got)  # the viewer reads the genuine ones
        leaked = [(k, v) for k, v in got if (k, v) in forged.items()]
        assert leaked == [], leaked
        before = _steps(out)
        st = wait_for(out, lambda s: all(r["steps"] > before[r["id"]] + 20 for r in s["robots"]),
                      "20 more steps per robot after the attack")
        assert all(r["alive"] and r["state"] not in ("stopped", None) for r in st["robots"]), st["robots"]
        sub.undeclare()

        # ctl: the operator's (from --out) works; without credentials, and as the viewer, refused
        r = subprocess.run([*PHEROCOM, "ctl", "--connect", ep, "--run", run, "status"], capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "cannot reach" in r.stderr and "operator" in r.stderr, r.stderr
        r = subprocess.run([*PHEROCOM, "ctl", "--connect", ep, "--run", run, "--auth", str(auth / "viewer.json"),
                            "--timeout", "2", "stop"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 1 and "did not answer" in r.stderr, r.stderr
        r = subprocess.run([*PHEROCOM, "ctl", "--connect", ep, "--auth", str(auth / "operator.json"), "--json",
                            "status"], capture_output=True, text=True, timeout=60)  # no --run: found by asking
        assert r.returncode == 0 and json.loads(r.stdout)["run"] == run, r.stderr
        r = ctl(out, "stop")
        assert r.returncode == 0, r.stderr
        rc = sw.finish(90)
    finally:
        for s in sessions:
            s.close()
        sw.kill()
    assert rc == 0, "".join(sw.stderr)[-2000:]
    s = json.loads("".join(sw.stdout))
    assert all(p["alive"] and p["ended_by"] is None and p["steps"] > 30 for p in s["per_robot"]), s["per_robot"]
    truth = json.loads((out / "world_truth.json").read_text())
    assert truth["bad_targets"] == 0  # robot 1's forged target for robot 2 never reached the world
    assert_no_process_left(run_pids(out))


@pytest.mark.parametrize("args, words", [
    (["--child-mode", "peer"], ["--child-mode peer needs --insecure", "bypass"]),
    (["--mode", "peer"], ["--mode peer needs --insecure"]),
])
def test_a_secure_run_refuses_peers(tmp_path, args, words):
    r = subprocess.run([*PHEROCOM, "swarm", "--env", "E1", "--robots", "2", "--out", str(tmp_path / "run"), *args],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and all(w in r.stderr for w in words), r.stderr
    assert not (tmp_path / "run").exists()  # refused before any file is written
