"""Issue 20's four attacks on a real 3-robot E1 swarm, with figures printed instead of asserted
(tests/test_swarm_attacks.py asserts them): a member's forged 'done' statuses, a 5,000-target
flood, 300 idle connections with a world SIGKILL, and where the secrets stay. Run it from a
checkout's venv (copied into another checkout's tests/ to compare two versions):

    .venv/bin/python tests/attack_figures.py OUT_DIR [status flood hold secrets]
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from swarm_support import ctl, status, wait_for  # noqa: E402

import zenoh  # noqa: E402
from test_swarm_attacks import BACK, READY, hold_idle_connections  # noqa: E402
from test_swarm_attacks import _lie as lie  # noqa: E402
from test_swarm_attacks import _member as member  # noqa: E402
from test_swarm_attacks import _swarm as swarm  # noqa: E402

from pherocom.transport.protocol import Target  # noqa: E402


def steps(out):
    return {r["id"]: r["steps"] for r in status(out)["robots"]}


def summary_of(sw):
    try:
        return json.loads("".join(sw.stdout))
    except ValueError:
        return {}


def attack_status(out):
    sw = swarm(out, "--steps", "3000")
    try:
        sw.wait_line(READY, 90)
        cfg = json.loads((out / "config.json").read_text())
        pids = {c["name"]: c["pid"] for c in json.loads((out / "pids.json").read_text())["children"]}
        wait_for(out, lambda st: all(r["steps"] >= 10 for r in st["robots"]), "10 steps")
        rogue = member(cfg["connect"][0], out / "auth" / "robot-1.json")
        t0 = time.monotonic()
        for _ in range(40):
            for rid in (0, 1, 2):
                rogue.put(f"pherocom/{cfg['run']}/robot/1/status", lie(rid, pids[f"robot_{rid}"]),
                          congestion_control=zenoh.CongestionControl.BLOCK)
        ended = None
        while time.monotonic() - t0 < 10:
            if sw.p.poll() is not None:
                ended = time.monotonic() - t0
                break
            time.sleep(0.1)
        live = steps(out) if ended is None else None
        if ended is None:
            ctl(out, "stop")
        sw.finish(60)
        s = summary_of(sw)
        rogue.close()
        done_line = any("every robot made" in line for line in sw.stderr)
        print(f"[status] run ended by the forgery: {ended is not None} ({ended and round(ended, 2)} s after it); "
              f"'every robot made' printed: {done_line}; complete: {s.get('complete')}; "
              f"robot steps at the end: {[p['steps'] for p in s.get('per_robot', [])]}; steps 10 s later {live}; "
              f"control_dropped: {s.get('control_dropped')}")
    finally:
        sw.kill()


def attack_flood(out):
    sw = swarm(out)
    try:
        sw.wait_line(READY, 90)
        cfg = json.loads((out / "config.json").read_text())
        wait_for(out, lambda st: all(r["steps"] >= 10 for r in st["robots"]), "10 steps")
        rogue = member(cfg["connect"][0], out / "auth" / "robot-1.json")
        b0 = steps(out)
        t0 = time.monotonic()
        for i in range(5000):
            rogue.put(f"pherocom/{cfg['run']}/robot/1/target", Target(10 ** 6 + i, 999, 999).encode(),
                      congestion_control=zenoh.CongestionControl.BLOCK)
        sent = time.monotonic() - t0
        wait_for(out, lambda st: all(r["steps"] >= b0[r["id"]] + 20 for r in st["robots"] if r["id"] != 1), "20 more")
        ctl(out, "stop")
        sw.finish(60)
        rogue.close()
        s = summary_of(sw)
        truth = json.loads((out / "world_truth.json").read_text())
        last = (out / "task_points.csv").read_text().strip().splitlines()[-1].split(",")
        per = {p["id"]: p for p in s["per_robot"]}
        print(f"[flood] 5,000 targets sent in {sent:.2f} s; robot_steps {s.get('robot_steps')} world_robot_steps "
              f"{s.get('world_robot_steps')}; task_points.csv last step {last[1]}; refused {truth.get('refused_targets')}; "
              f"step_timeouts of robots 0/2: {per[0]['step_timeouts']}/{per[2]['step_timeouts']}")
    finally:
        sw.kill()


def attack_hold(out):
    sw = swarm(out, "--duration", "45")
    held = []
    try:
        held = hold_idle_connections(sw, out)
        t_hold = time.monotonic()
        ok, times = 0, []
        pid = None
        for _ in range(3):
            t = time.monotonic()
            r = ctl(out, "--json", "status", timeout=30)
            times.append(round(time.monotonic() - t, 2))
            if r.returncode == 0:
                ok += 1
                pid = json.loads(r.stdout)["world_pid"]
        if pid is None:
            pid = json.loads((out / "pids.json").read_text())
            pid = next(c["pid"] for c in pid["children"] if c["name"].startswith("world"))
        os.kill(pid, signal.SIGKILL)
        t_kill = time.monotonic()
        back = None
        while time.monotonic() - t_kill < 40:
            if any(BACK.search(line) for line in sw.stderr):
                back = time.monotonic() - t_kill
                break
            if sw.p.poll() is not None:
                break
            time.sleep(0.05)
        hold_for = time.monotonic() - t_hold
        for s in held:
            s.close()
        alive = sw.p.poll() is None
        if alive:
            ctl(out, "stop")
        sw.finish(60)
        s = summary_of(sw)
        print(f"[hold] 300 idle sockets held {hold_for:.1f} s: ctl status ok {ok}/3 (s each {times}); world back "
              f"{back and round(back, 2)} s after SIGKILL; run alive after the hold {alive}; world_restarts "
              f"{s.get('world_restarts')} error {s.get('error')!r}")
    finally:
        for s in held:
            s.close()
        sw.kill()


def attack_secrets(out):
    sw = swarm(out, "--duration", "3")
    try:
        sw.finish(120)
        late = ctl(out, "status")
        print(f"[secrets] after the run: auth/ {(out / 'auth').exists()} keys/ {(out / 'keys').exists()}; later ctl: "
              f"rc {late.returncode} {late.stderr.strip()!r}")
    finally:
        sw.kill()


if __name__ == "__main__":
    base = Path(sys.argv[1])
    for w in sys.argv[2:] or ["status", "flood", "hold", "secrets"]:
        globals()[f"attack_{w}"](base / w)
