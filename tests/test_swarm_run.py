"""The distributed swarm with real processes and real Zenoh on loopback (``pherocom swarm``).

Each test starts the launcher as a subprocess in its own session, waits for its readiness
line, and checks the run directory, the JSON summary and that no process of the run is left.
Tolerances come from the counts (binomial / Poisson standard errors).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

from swarm_support import PHEROCOM, Proc, assert_no_process_left, ctl, run_pids, status, wait_for

from pherocom.agent.vibit import Message
from pherocom.transport.auth import generate_keys, load_signer
from pherocom.transport.wire import MAX_MESSAGE_BYTES, SIGNED_EXTRA_BYTES, encode, qbits_for
from pherocom.world.maps import load_env
from pherocom.world.rundir import check_run_dir

E1 = load_env("E1")
SIGNER = generate_keys([2])[2]  # any key: a signature is 64 bytes whoever signs


READY = re.compile(r"pherocom swarm: ready:")


class Swarm(Proc):
    """``pherocom swarm ...`` as a subprocess: readiness, config, pids, summary."""

    def __init__(self, out: Path, *args: str, json_out: bool = True) -> None:
        self.out = out
        super().__init__([*PHEROCOM, "swarm", "--out", str(out), *(["--json"] if json_out else []), "--no-plots",
                          *args])

    def wait_ready(self, timeout: float = 60.0) -> None:
        self.wait_line(READY, timeout)

    def config(self) -> dict:
        return json.loads((self.out / "config.json").read_text())

    def pids(self) -> list[int]:
        return run_pids(self.out)

    def finish(self, timeout: float = 60.0) -> tuple[int, dict]:
        """Exit status and the summary (stdout's JSON; with json_out=False, summary.json)."""
        rc = super().finish(timeout)
        if "--json" not in self.p.args:
            return rc, json.loads((self.out / "summary.json").read_text())
        text = "".join(self.stdout)
        assert text.strip(), f"no JSON summary; stderr: {''.join(self.stderr)[-2000:]}"
        return rc, json.loads(text)


def check_world_clock(out: Path, speedup: float) -> None:
    """The world's simulated time is its wall time times the speed-up, less what it gave up when late;
    and it gave up less than half (it runs at normal priority, the robots at nice 5: even a loaded
    machine keeps it near pace, and this catches a world that crawls)."""
    t = json.loads((out / "world_truth.json").read_text())
    owed = speedup * t["wall_seconds"]
    assert abs(t["sim_seconds"] + t["physics"]["lag_dropped_s"] - owed) <= 0.03 * owed + 2.0, t
    assert t["sim_seconds"] >= 0.5 * owed, t


def check_counters(p: dict) -> None:
    """Every buffer a robot heard lands in exactly one bucket (transport.link's invariant)."""
    c = p["counters"]
    drops = sum(v for k, v in c.items() if k.startswith("dropped_"))
    assert c["received"] == p["messages_heard"], p
    pending = c["received"] - drops - c["aggregations"]
    assert 0 <= pending <= 3 * 4, f"robot {p['id']}: received {c['received']} != drops {drops} + aggregations {c['aggregations']}"


def wire_size_bounds(run: str, radius: int, qbits: int) -> tuple[int, int]:
    """Smallest and largest encoded size of a signed r_t-square window on E1 for this run id."""
    rng = np.random.default_rng(0)
    sizes_lo, sizes_hi = [], []
    for (x, y) in [(1, 1), (28, 18), (15, 10), (5, 9), (24, 4)]:
        x0, y0 = max(0, x - radius), max(0, y - radius)
        w, h = min(30, x + radius + 1) - x0, min(20, y + radius + 1) - y0
        flat = np.full((h, w), 1e-5)
        noisy = 10 ** rng.uniform(-5, 0, size=(h, w))
        sizes_lo.append(len(encode(Message(2, 1, (x, y), x0, y0, flat), E1.free, run, qbits=qbits, signer=SIGNER)))
        sizes_hi.append(len(encode(Message(2, 1 << 20, (x, y), x0, y0, noisy), E1.free, run, qbits=qbits,
                                   signer=SIGNER)))
    return min(sizes_lo), max(sizes_hi)


def forged_payloads(run: str) -> tuple[list[bytes], list[bytes], list[bytes]]:
    """(malformed, foreign, corrupt): buffers a robot must drop, count and survive. ``corrupt`` has a
    valid header and a bad payload, unsigned: in a signed run it is never decoded (unauthenticated when
    in range, a range drop otherwise)."""
    vals = np.full((5, 5), 0.5)
    good = encode(Message(99, 5, (3, 3), 1, 1, vals), E1.free, run)
    items = msgpack.unpackb(good)
    def frame(**changes) -> bytes:
        f = list(items)
        for i, v in changes.items():
            f[int(i[1:])] = v
        return msgpack.packb(f, use_bin_type=True)
    malformed = [
        b"", b"\x00garbage\xff" * 7, os.urandom(300), good[: len(good) // 2], good + b"\x00",
        msgpack.packb({"not": "a frame"}), msgpack.packb(["PV"] * 17),
        frame(f0="XX"), frame(f12=10 ** 9), frame(f7=-1), frame(f10=29, f12=5),
        b"\x91" + b"\xc6\x00\x10\x00\x00" + b"\x00" * (1 << 20),  # > MAX_MESSAGE_BYTES
    ]
    assert len(malformed[-1]) > MAX_MESSAGE_BYTES
    foreign = [encode(Message(99, 5, (3, 3), 1, 1, vals), E1.free, "another-run"),
               encode(Message(99, 5, (3, 3), 1, 1, vals), None, run, shape=(40, 60))]
    return malformed, foreign, [frame(f17=b"\x01\x02")]


# between two puts of one session on vibit/**: the launcher's router lets each session in at 4x a
# robot's fastest steps (transport/zconf.cap_vibit: 3,200 frames/s at speed-up 40) and drops the rest
PUT_GAP_S = 0.002


def inject(endpoint: str, run: str, rounds: int = 4) -> tuple[int, int]:
    """Publish garbage and forged buffers on every ViBIT region of E1; returns (malformed, foreign) per round.

    Paced (the router lets a session in at a robot's rate, transport/zconf.cap_vibit), and each
    garbage buffer on a key of its own: one key's burst beyond a robot's rate would be counted as
    flood, never read (transport/link.FloodGate), and this checks what reading them does. The
    forged frames name robot 99 in their header, so they come on its key."""
    import zenoh

    from pherocom.transport.zconf import zenoh_config

    malformed, foreign, corrupt = forged_payloads(run)
    keyed = [(100 + j, b) for j, b in enumerate(malformed)] + [(99, b) for b in foreign + corrupt]
    regions = [f"{tx}_{ty}" for tx in range(3) for ty in range(2)]
    s = zenoh.open(zenoh_config("client", [endpoint], [], None, False))
    try:
        time.sleep(0.5)
        for _ in range(rounds):
            for reg in regions:
                for key, buf in keyed:
                    # BLOCK: the garbage itself must not be shed by a congested router queue on a
                    # busy machine (robots' own ViBIT puts keep zenoh's default, DROP)
                    s.put(f"pherocom/{run}/vibit/{reg}/{key}", buf, congestion_control=zenoh.CongestionControl.BLOCK)
                    time.sleep(PUT_GAP_S)
            time.sleep(0.4)
    finally:
        s.close()
    return len(malformed), len(foreign)


def test_three_robots_on_e1_over_zenoh(tmp_path):
    """Distinct PIDs, task-points, aggregations at r_t = 6, real wire bytes, garbage survives."""
    out = tmp_path / "run"
    # --insecure: the injector below is a process inside the network (the router's own gate, usrpwd +
    # ACL, is tested in test_swarm_acl.py); this checks the robots' codec behind it
    sw = Swarm(out, "--env", "E1", "--robots", "3", "--strategies", "552", "--radius", "6",
               "--duration", "0", "--speedup", "60", "--quiet", "--insecure", "--sign-frames")
    try:
        sw.wait_ready()
        cfg = sw.config()
        n_mal, n_for = inject(cfg["connect"][0], cfg["run"])
        # about 230 robot-steps per task-point on E1: wait for one, and for 60 steps of every robot
        st = wait_for(out, lambda st: (st["task_points"] or 0) >= 1 and all(r["steps"] > 60 for r in st["robots"]),
                      "a task-point and 60 steps per robot", timeout=240)
        # ps and top tell the processes apart (not the fork server's command line)
        titles = {pid: Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode()
                  for pid in [st["world_pid"], sw.p.pid] + [r["pid"] for r in st["robots"]]}
        assert titles[st["world_pid"]] == f"pherocom world (run {cfg['run']})", titles
        assert titles[sw.p.pid] == f"pherocom swarm (run {cfg['run']})", titles
        for r in st["robots"]:
            assert titles[r["pid"]] == f"pherocom robot {r['id']} (run {cfg['run']})", titles
        assert ctl(out, "stop").returncode == 0
        rc, s = sw.finish()
    finally:
        sw.kill()
    assert rc == 0, "".join(sw.stderr)
    assert_no_process_left(sw.pids())
    per = s["per_robot"]
    pids = [p["pid"] for p in per]
    assert len(set(pids)) == 3 and s["world"]["pid"] not in pids and sw.p.pid not in pids
    assert all(p["alive"] for p in per) and s["world"]["alive"]
    assert s["env"] == "E1" and s["robots"] == 3 and s["duration_s"] > 0 and s["sim_seconds"] > 0
    check_world_clock(out, 60)
    assert s["task_points"] >= 1
    assert s["aggregations"] > 0 and all(p["aggregations"] > 0 for p in per)
    # each cycle disseminates once; the world saw (almost) every step end
    for p in per:
        assert p["steps"] > 60 and p["disseminations"] == p["steps"]
        check_counters(p)
    # each robot may end inside a step; a step whose target the world refused (a collision pushed the
    # disc off the cell the robot decided from, seen on a loaded machine) is no step end (issue 20)
    invalid = sum(p["invalid_targets"] for p in per)
    assert 0 <= s["robot_steps"] - s["world_robot_steps"] <= 3 + invalid, invalid
    # bytes are the encoded frames: between the smallest and largest frame of a window at r_t = 6
    lo, hi = wire_size_bounds(cfg["run"], 6, qbits_for(E1.defaults.beta))
    assert lo <= s["bytes_per_dissemination"] <= hi, (lo, s["bytes_per_dissemination"], hi)
    assert lo <= s["bytes_per_aggregation"] <= hi
    # per robot cycle: at most one accepted message per other robot and cycle, so between 0 and 2 frames
    assert 0 < s["bytes_aggregated_per_cycle"] <= 2 * hi
    for p in per:
        assert lo * p["disseminations"] <= p["bytes_sent"] <= hi * p["disseminations"]
    assert s["bytes_aggregated"] == sum(p["bytes_received"] for p in per)
    va = s["vibit_auth"]  # every frame signed (--sign-frames): the signature's share of a dissemination
    assert va["signed"] and va["bytes_per_frame"] == SIGNED_EXTRA_BYTES == 65
    assert va["bytes_per_dissemination_unsigned"] == pytest.approx(s["bytes_per_dissemination"] - 65)
    assert va["signature_share"] == pytest.approx(65 / s["bytes_per_dissemination"])
    # the garbage: every robot hears its own region's copies; nobody crashed
    d = s["dropped"]
    assert d["malformed"] >= 3 * n_mal and d["foreign"] >= 3 * n_for, d
    assert all(p["counters"]["dropped_malformed"] >= n_mal for p in per)
    # the run directory
    for name in ("summary.json", "robots.csv", "task_points.csv", "cellsteps.npy", "heatmaps.npz", "trails.npz",
                 "world.npz", "config.json"):
        assert (out / name).exists(), name
    run = check_run_dir(out, "swarm")
    assert run.ids == (0, 1, 2) and run.trail_ids == (0, 1, 2) and run.trails.shape[1:] == (3, 2)
    cs = np.load(out / "cellsteps.npy")
    assert cs.shape == (20, 30) and cs.sum() == s["world_robot_steps"] and not cs[~E1.free].any()
    with np.load(out / "heatmaps.npz") as z:
        hm = z["heatmaps"]
        assert hm.shape == (3, 20, 30) and np.all(np.isfinite(hm)) and hm.max() > 0.1
    tp = np.loadtxt(out / "task_points.csv", delimiter=",", skiprows=1, ndmin=2)
    assert tp[-1, 2] == s["task_points"] and np.all(np.diff(tp[:, 0]) >= 0)
    with np.load(out / "trails.npz") as z:
        assert z["trails"].shape[1:] == (3, 2) and z["trails"].shape[0] > 100
    lines = (out / "robots.csv").read_text().strip().splitlines()
    assert len(lines) == 4 and lines[0].startswith("id,pid,alive")


def _vibit_frame(run: str, sender: int, counter: int, *, epoch: int = 0, signer=None) -> bytes:
    """A frame naming ``sender`` from its E1 start region; ``signer`` may hold another id's key."""
    cell = (3, 3)
    msg = Message(sender, counter, cell, 1, 1, np.full((5, 5), 0.5))
    if signer is None or signer.robot_id == sender:
        return encode(msg, E1.free, run, epoch=epoch, signer=signer)
    body = encode(msg, E1.free, run, epoch=epoch)[:-1]  # signed by its own key, naming another robot
    return body + b"\xc4\x40" + signer.sign(body)


def _more_steps(out: Path, k: int) -> dict:
    """Wait until every robot made ``k`` more steps than now."""
    k0 = {r["id"]: r["steps"] for r in status(out)["robots"]}
    return wait_for(out, lambda st: all(r["steps"] > k0[r["id"]] + k for r in st["robots"]), f"{k} more steps each")


@pytest.mark.slow  # 12 s; the default run attacks the unsigned default (test_swarm_attacks.py)
def test_a_member_robot_cannot_speak_for_another(tmp_path):
    """Issue 9's attack by a member: a process holding robot 1's key (from the run directory) sends
    frames naming robots 0 and 2 with huge counters (signed by its key, or unsigned) and replays genuine
    frames it recorded. Every attempt is counted (unauthenticated or stale) and changes nobody's state:
    robots 0 and 2 are still heard by every robot afterwards. Then robot 2 restarts (epoch 1): heard at
    once, and its first life's frames replayed are stale. No private key is on a command line.

    The counts a robot must reach are those of the frames the router forwarded, as a second session
    sees them: the router's per-session ViBIT cap (zenoh's downsampling, a minimum interval) takes a
    put that reaches it in the same batch as the one before, which a loaded machine makes happen to
    frames 2 ms apart."""
    import zenoh

    from pherocom.transport.protocol import AggEvent
    from pherocom.transport.zconf import zenoh_config

    out = tmp_path / "run"
    # --insecure: the ACL would drop these frames at the router (test_swarm_acl.py); this checks the
    # ViBIT signatures behind it, as if a member got past the ACL
    sw = Swarm(out, "--env", "E1", "--robots", "3", "--radius", "inf", "--duration", "0", "--speedup", "40",
               "--quiet", "--insecure", "--sign-frames")
    recorded: list[tuple[str, bytes]] = []
    aggs: list[tuple[float, object]] = []  # (arrival time, protocol.AggEvent)
    try:
        sw.wait_ready()
        cfg = sw.config()
        run = cfg["run"]
        keys = out / "keys"
        assert len(cfg["vibit_keys"]) >= 3 + 16 and oct(keys.stat().st_mode & 0o777) == "0o700"
        seeds = [json.loads(f.read_text())["seed"] for f in sorted(keys.glob("robot_*.key"))]
        assert all(f.stat().st_mode & 0o777 == 0o600 for f in keys.glob("robot_*.key"))
        for pid in sw.pids()[1:]:  # the children: no key material in argv
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
            assert not any(sd in cmd for sd in seeds), cmd
        assert not any(sd in (out / "config.json").read_text() for sd in seeds)
        rogue = load_signer(keys / "robot_1.key", 1)  # a member's own credentials
        s = zenoh.open(zenoh_config("client", [cfg["connect"][0]], [], None, False))
        obs = zenoh.open(zenoh_config("client", [cfg["connect"][0]], [], None, False))
        forwarded: list[tuple[float, bytes]] = []  # what the router passed on, as another session hears it
        block = zenoh.CongestionControl.BLOCK
        try:
            subs = [s.declare_subscriber(f"pherocom/{run}/vibit/**",
                                         lambda x: recorded.append((str(x.key_expr), x.payload.to_bytes()))),
                    obs.declare_subscriber(f"pherocom/{run}/vibit/**",
                                           lambda x: forwarded.append((time.monotonic(), x.payload.to_bytes()))),
                    s.declare_subscriber(f"pherocom/{run}/robot/*/agg",
                                         lambda x: aggs.append((time.monotonic(), AggEvent.decode(x.payload.to_bytes()))))]
            wait_for(out, lambda st: all(r["steps"] > 30 for r in st["robots"]), "30 steps per robot")
            genuine = [(k, b) for k, b in list(recorded) if not k.endswith("/1")][:20]  # robots 0 and 2
            assert len(genuine) == 20
            forged: dict[bytes, int] = {}  # each forged frame: the robot it names
            for rnd in range(8):
                for victim in (0, 2):
                    for buf in (_vibit_frame(run, victim, (1 << 62) + rnd, signer=rogue),
                                _vibit_frame(run, victim, (1 << 62) + rnd, epoch=1 << 30, signer=rogue),
                                _vibit_frame(run, victim, (1 << 62) + rnd)):  # unsigned
                        s.put(f"pherocom/{run}/vibit/0_0/{victim}", buf, congestion_control=block)
                        forged[buf] = victim
                        time.sleep(PUT_GAP_S)
                time.sleep(0.15)
            t_replay = time.monotonic()
            for key, buf in genuine:
                s.put(key, buf, congestion_control=block)
                time.sleep(PUT_GAP_S)
            t_attack = time.monotonic()
            _more_steps(out, 20)
            heard = {r: set() for r in range(3)}
            for t, e in list(aggs):
                if t > t_attack:
                    heard[e.receiver] |= {snd for snd, c in e.accepted if c < 1 << 62}
            assert heard == {0: {1, 2}, 1: {0, 2}, 2: {0, 1}}, heard  # nobody silenced
            first_life = [(k, b) for k, b in genuine if k.endswith("/2")]
            r = ctl(out, "restart", "2")
            assert r.returncode == 0, r.stderr
            t_restart = time.monotonic()
            deadline = t_restart + 120
            while True:  # robots 0 and 1 accept robot 2's second life (counter from 1 << 24, epoch 1)
                got = {e.receiver for t, e in list(aggs) if t > t_restart
                       for snd, c in e.accepted if snd == 2 and c >= 1 << 24}
                if got >= {0, 1}:
                    break
                assert time.monotonic() < deadline, f"robot 2's new life not heard by 0 and 1: {got}"
                time.sleep(0.3)
            for key, buf in first_life:  # its first life, replayed: stale
                s.put(key, buf, congestion_control=block)
                time.sleep(PUT_GAP_S)
            _more_steps(out, 5)
            for sub in subs:
                sub.undeclare()
        finally:
            s.close()
            obs.close()
        sender_of = {buf: int(key.rsplit("/", 1)[1]) for key, buf in genuine}
        aimed = {0: 0, 1: 0, 2: 0}  # forged frames each robot heard (a robot ignores its own id)
        own = {0: 0, 1: 0, 2: 0}  # frames naming the robot itself: heard, ignored, not counted
        replayed = {0: 0, 1: 0, 2: 0}
        for t, buf in forwarded:
            if buf in forged:
                for r in aimed:
                    aimed[r] += r != forged[buf]
                    own[r] += r == forged[buf]
            elif t >= t_replay and buf in sender_of:  # a genuine frame heard again: a replay
                for r in replayed:  # (robot 2's first life, replayed to its second, is its own)
                    replayed[r] += r != sender_of[buf]
                    own[r] += r == sender_of[buf]
        passed = sum(buf in forged for _, buf in forwarded)
        assert passed >= len(forged) // 2, f"the router passed on {passed} of {len(forged)} forged frames"
        assert ctl(out, "stop").returncode == 0
        rc, summary = sw.finish()
    finally:
        sw.kill()
    assert rc == 0, "".join(sw.stderr)
    assert_no_process_left(sw.pids())
    per = {p["id"]: p for p in summary["per_robot"]}
    for rid in (0, 1):  # robot 2's counters restarted with its process; its first life's are in the sum
        d = per[rid]["dropped"]
        assert d["unauthenticated"] >= aimed[rid] and d["stale"] >= replayed[rid], (rid, d, aimed, replayed)
        assert d["malformed"] == 0
        c = per[rid]["counters"]
        assert c["received"] + own[rid] == per[rid]["messages_heard"]  # each frame in one bucket, or ignored
        pending = c["received"] - sum(v for k, v in c.items() if k.startswith("dropped_")) - c["aggregations"]
        assert 0 <= pending <= 12, c
    assert per[2]["dropped"]["unauthenticated"] >= aimed[2] and per[2]["restarts"] == 1
    assert summary["dropped"]["unauthenticated"] >= sum(aimed.values())
    assert all(p["alive"] for p in per.values())


@pytest.mark.parametrize("sig", [pytest.param(signal.SIGTERM, marks=pytest.mark.slow), signal.SIGINT],
                         ids=["SIGTERM", "SIGINT"])  # one in the default run, both in make test-slow
def test_no_radio_kill_and_sigterm(tmp_path, sig):
    """r_t = 0: no aggregation. SIGKILL of robot 1: the others go on, it is marked dead. SIGTERM (or
    Ctrl-C's SIGINT) on the launcher: results written, every process ends."""
    out = tmp_path / "run"
    sw = Swarm(out, "--env", "E1", "--robots", "3", "--radius", "0", "--duration", "0", "--speedup", "40",
               "--kill", "1@2")
    try:
        sw.wait_ready()
        r = ctl(out, "status")
        assert r.returncode == 0 and "robot   2" in r.stdout, r.stderr
        refused = ctl(out, "kill", "7")
        assert refused.returncode == 2 and "out of range" in refused.stderr
        st = wait_for(out, lambda st: not st["robots"][1]["alive"], "robot 1 killed")
        assert [x["alive"] for x in st["robots"]] == [True, False, True]
        k1 = st["robots"][1]["steps"]
        wait_for(out, lambda st: all(st["robots"][i]["steps"] > k1 + 20 for i in (0, 2)), "the others stepping on")
        os.kill(sw.p.pid, sig)
        rc, s = sw.finish()
    finally:
        sw.kill()
    assert rc == 128 + sig
    assert_no_process_left(sw.pids())
    assert s["interrupted"] == signal.Signals(sig).name and (out / "summary.json").exists()
    assert json.loads((out / "summary.json").read_text())["task_points"] == s["task_points"]
    per = {p["id"]: p for p in s["per_robot"]}
    assert [per[i]["alive"] for i in range(3)] == [True, False, True]
    assert per[1]["ended_by"] == "kill" and per[1]["exit_code"] == -signal.SIGKILL
    assert 0 < per[1]["steps"] <= k1 + 1  # nothing counted for it once it was dead
    for i in (0, 2):
        assert per[i]["steps"] > per[1]["steps"] + 20
    assert s["aggregations"] == 0 and s["disseminations"] == 0 and s["bytes_sent"] == 0
    assert all(p["counters"]["received"] == 0 for p in s["per_robot"])


def _short_run(out: Path, *args: str, steps: int = 150) -> dict:
    """Three robots on E1 with unlimited range at speedup 40 until each made ``steps`` steps; the summary."""
    sw = Swarm(out, "--env", "E1", "--robots", "3", "--radius", "inf", "--duration", "0", "--speedup", "40",
               "--quiet", *args)
    try:
        sw.wait_ready()
        wait_for(out, lambda st: all(r["steps"] >= steps for r in st["robots"]), f"{steps} steps per robot")
        assert ctl(out, "stop").returncode == 0
        rc, s = sw.finish()
    finally:
        sw.kill()
    assert rc == 0, "".join(sw.stderr)
    assert_no_process_left(sw.pids())
    return s


@pytest.mark.slow  # 14 s: a swarm under --radio los (the radio's verdicts are checked in tests/test_radio.py)
def test_walls_stop_frames_under_los(tmp_path):
    """--radio los on E1 (rooms behind walls), r_t 10: frames between robots in range with a wall
    between them are counted as radio, the rest aggregate, every frame heard lands in one bucket,
    and the run's config says which radio it had."""
    s = _short_run(tmp_path / "los", "--radius", "10", "--radio", "los", steps=150)
    assert s["dropped"]["radio"] > 0 and s["aggregations"] > 0, s["dropped"]
    for p in s["per_robot"]:
        check_counters(p)
    assert json.loads((tmp_path / "los" / "config.json").read_text())["radio"] == "los"


@pytest.mark.slow  # 22 s: two swarms at 0 and 50 % loss (make test-slow)
def test_loss_halves_aggregations(tmp_path):
    """Loss 0.5 drops half of the in-range, fresh messages, and so about halves accepted aggregations."""
    s0, s5 = _short_run(tmp_path / "loss0", "--loss", "0"), _short_run(tmp_path / "loss0.5", "--loss", "0.5")
    a0, a5 = s0["aggregations"], s5["aggregations"]
    assert s0["dropped"]["loss"] == 0 and a0 > 200  # 450 robot-steps each: enough for the 4-sigma checks below
    # (1) the loss model: with unlimited range every heard message reaches the loss draw
    offered = sum(p["counters"]["received"] - p["counters"]["dropped_stale"] for p in s5["per_robot"])
    lost = s5["dropped"]["loss"]
    assert abs(lost / offered - 0.5) <= 4 * math.sqrt(0.25 / offered), (lost, offered)
    # (2) accepted aggregations per robot-step. When two messages of a sender arrive between two of
    # the receiver's cycles (superseded), one survivor of the two suffices: expect 0.5 + 0.25 * s.
    sup = s0["dropped"]["superseded"] / a0
    ratio = (a5 / s5["robot_steps"]) / (a0 / s0["robot_steps"])
    expected = 0.5 + 0.25 * sup
    sigma = ratio * math.sqrt(1 / a5 + 1 / a0)
    assert abs(ratio - expected) <= 4 * sigma + 0.02, (ratio, expected, sigma)


@pytest.mark.slow  # 13 s of a swarm (make test-slow); partitions' rules: test_transport_link, test_launcher_units, test_specs
def test_partition_then_heal(tmp_path):
    """--partition 0,1/2@0: robots 0 and 1 hear each other, robot 2 hears nobody and nobody hears it
    (mid-run status); ctl heal: robot 2 aggregates again. Every cut message is counted as a partition drop."""
    out = tmp_path / "run"
    sw = Swarm(out, "--env", "E1", "--robots", "3", "--radius", "inf", "--duration", "0", "--speedup", "40",
               "--partition", "0,1/2@0", "--quiet")
    try:
        sw.wait_ready()
        assert sw.config()["partition"] == "0,1/2"
        st = wait_for(out, lambda st: all(st["robots"][i]["aggregations"] >= 10 for i in (0, 1))
                      and st["robots"][2]["steps"] >= 20, "robots 0 and 1 aggregating while cut")
        cut = {x["id"]: x["aggregations"] for x in st["robots"]}
        bad = ctl(out, "partition", "0,1/1")
        assert bad.returncode == 2 and "robot 1 is in two groups" in bad.stderr
        healed = ctl(out, "heal")
        assert healed.returncode == 0 and "partition healed" in healed.stdout, healed.stderr
        wait_for(out, lambda st: st["robots"][2]["aggregations"] > 0, "robot 2 aggregating after the heal")
        assert ctl(out, "stop").returncode == 0
        rc, s = sw.finish()
    finally:
        sw.kill()
    assert rc == 0, "".join(sw.stderr)
    # while cut: with unlimited range, 0 and 1 aggregate each other; 2 aggregates nothing
    assert cut[2] == 0 and cut[0] > 0 and cut[1] > 0, cut
    per = {p["id"]: p for p in s["per_robot"]}
    assert per[2]["aggregations"] > 0  # healed
    for i in range(3):
        assert per[i]["dropped"]["partition"] > 0
        check_counters(per[i])
    assert s["dropped"]["partition"] == sum(per[i]["dropped"]["partition"] for i in range(3))
    ev = [(e["op"], e["via"], e["result"]) for e in s["events"]]
    assert ev == [("partition", "cli", "partition 0,1/2"), ("partition", "ctl", "partition healed"),
                  ("stop", "ctl", "stopping")], ev


@pytest.mark.slow
def test_pause_longer_than_the_zenoh_lease(tmp_path):
    """SIGSTOP for 12 s outlives zenoh's 10 s lease (the router drops the session): after SIGCONT the
    robot's session comes back and it steps, disseminates and aggregates again."""
    out = tmp_path / "run"
    sw = Swarm(out, "--env", "E1", "--robots", "3", "--radius", "inf", "--duration", "24", "--speedup", "40",
               "--pause", "1@2:12", "--quiet")
    try:
        sw.wait_ready()
        t_ready = time.monotonic()
        time.sleep(max(0.0, t_ready + 11.0 - time.monotonic()))
        during = {x["id"]: x for x in json.loads(ctl(out, "--json", "status").stdout)["robots"]}
        rc, s = sw.finish()
    finally:
        sw.kill()
    assert rc == 0, "".join(sw.stderr)
    assert during[1]["paused"] and during[1]["alive"]
    per = {p["id"]: p for p in s["per_robot"]}
    assert per[1]["alive"] and per[1]["steps"] > during[1]["steps"] + 20, (during[1], per[1]["steps"])
    assert per[1]["aggregations"] > during[1]["aggregations"] and per[1]["disseminations"] == per[1]["steps"]
    assert [e["op"] for e in s["events"]] == ["pause", "resume"]


@pytest.mark.slow  # 10 s (make test-slow)
def test_latency_holds_messages_in_flight(tmp_path):
    """--latency 20 (simulated seconds, no jitter): at the end each robot holds about 20 s worth of
    its two neighbours' messages in flight (a step takes about 1 s), none reordered or lost."""
    s = _short_run(tmp_path / "run", "--latency", "20")
    per = s["per_robot"]
    for p in per:
        c = p["counters"]
        drops = sum(v for k, v in c.items() if k.startswith("dropped_"))
        in_flight = c["received"] - drops - c["aggregations"]
        # the others' dissemination rate per second of the robots' clocks (wall time x speed-up, rates
        # within 5 %; a slow world means fewer steps, not a slower clock) times the latency; the last
        # messages may be anywhere in a step
        expected = 20 * sum(q["disseminations"] for q in per if q["id"] != p["id"]) / (40 * s["duration_s"])
        assert 0.7 * expected - 2 <= in_flight <= 1.3 * expected + 2, (p["id"], in_flight, expected, c)
        assert c["aggregations"] > 0 and c["dropped_stale"] == 0 and c["dropped_loss"] == 0, c


TWO_ROOMS = """\
######################
#.........#..........#
#.........#..........#
#....................#
#....................#
#.........#..........#
#.........#..........#
######################
"""


@pytest.mark.slow  # 18 s (make test-slow)
def test_failures_injected_from_the_command_line_and_ctl_on_a_users_map(tmp_path):
    """On a user's map (rooms found automatically): --restart, --add, --loss-at (Gilbert-Elliott) and a
    --partition that heals itself, then ctl pause/resume/loss/kill while running. Each takes effect and
    is logged; the summary sums a restarted robot's lives; stdout is the human-readable summary."""
    map_file = tmp_path / "two_rooms.txt"
    map_file.write_text(TWO_ROOMS)
    out = tmp_path / "run"
    sw = Swarm(out, "--map", str(map_file), "--robots", "3", "--radius", "inf", "--duration", "0",
               "--speedup", "40", "--restart", "1@1", "--add", "1@1.5", "--loss-at", "ge:0.3,0.3,0,0.9@2",
               "--partition", "0/1,2,3@0.5:2", json_out=False)  # names robot 3 before --add brings it
    try:
        sw.wait_ready()
        # every command-line event has happened (the partition healed at 2.5 s) and the added robot steps
        wait_for(out, lambda st: len(st["robots"]) == 4 and st["robots"][3]["steps"] > 10 and st["elapsed_s"] > 4.5,
                 "robot 3 added and stepping after the command-line events")
        r = ctl(out, "pause", "2")
        assert r.returncode == 0, r.stderr
        st = wait_for(out, lambda st: st["robots"][2]["paused"], "robot 2 paused")
        assert ctl(out, "resume", "2").returncode == 0
        assert ctl(out, "loss", "none").returncode == 0
        k2 = st["robots"][2]["steps"]
        wait_for(out, lambda st: st["robots"][2]["steps"] > k2 + 10, "robot 2 stepping after resume")
        assert ctl(out, "kill", "3").returncode == 0
        wait_for(out, lambda st: not st["robots"][3]["alive"], "robot 3 dead")
        assert ctl(out, "stop").returncode == 0
        rc, s = sw.finish()
    finally:
        sw.kill()
    assert rc == 0, "".join(sw.stderr)[-2000:]
    assert_no_process_left(sw.pids())
    ev = [(e["op"], e["via"], e["result"].split(" (")[0]) for e in s["events"]]
    assert ev == [("partition", "cli", "partition 0/1,2,3"), ("restart", "cli", "robot 1 restarted"),
                  ("add", "cli", "robots [3] added"), ("loss", "cli", "loss now 'ge:0.3,0.3,0,0.9'"),
                  ("partition", "cli", "partition healed"), ("pause", "ctl", "robot 2"), ("resume", "ctl", "robot 2"),
                  ("loss", "ctl", "loss now 'none'"), ("kill", "ctl", "robot 3"), ("stop", "ctl", "stopping")], ev
    heal = next(e["t"] for e in s["events"] if e["result"] == "partition healed")
    cut = next(e["t"] for e in s["events"] if e["result"] == "partition 0/1,2,3")
    assert heal >= cut + 1.9  # healed by itself, after its DURATION (not before)
    per = {p["id"]: p for p in s["per_robot"]}
    assert s["robots_total"] == 4 and sorted(per) == [0, 1, 2, 3]
    # robot 1: two processes, counters summed over both lives
    assert per[1]["restarts"] == 1 and len(set(per[1]["pids"])) == 2 and per[1]["alive"]
    assert per[1]["disseminations"] == per[1]["steps"] > 0
    assert per[3]["alive"] is False and per[3]["ended_by"] == "kill" and per[3]["steps"] > 10
    assert s["dropped"]["loss"] > 0 and s["dropped"]["partition"] > 0  # the loss model and the cut both bit
    for p in per.values():
        check_counters(p)
    # the user's map: its shape in the results, rooms segmented from the walls
    cs = np.load(out / "cellsteps.npy")
    assert cs.shape == (8, 22) and cs.sum() == s["world_robot_steps"]
    # the human-readable summary on stdout
    text = "".join(sw.stdout)
    assert "task-points:" in text and "bytes per dissemination:" in text and "dropped: loss" in text, text
    rows = [r for r in (ln.split() for ln in text.splitlines()) if len(r) >= 9 and r[0].isdigit()]  # the robot table
    assert [int(r[0]) for r in rows] == [0, 1, 2, 3] and [int(r[1]) for r in rows] == [per[i]["pid"] for i in range(4)]


@pytest.mark.slow  # 10 s; test_swarm_attacks.py SIGKILLs the world in the default run
def test_sigkill_of_the_world_server_mid_run(tmp_path):
    """SIGKILL the world after a task-point: the launcher restarts it from its checkpoint and journal,
    robots resume on the restarted world, nothing counted before the kill is lost, and the summary
    says how long the world was gone."""
    out = tmp_path / "run"
    sw = Swarm(out, "--env", "E1", "--robots", "3", "--strategies", "552", "--radius", "6",
               "--duration", "0", "--speedup", "40", "--quiet")
    try:
        sw.wait_ready(180)
        before = wait_for(out, lambda st: (st["task_points"] or 0) >= 1 and all(r["steps"] > 20 for r in st["robots"]),
                          "a task-point and 20 steps per robot", timeout=240)
        old = before["world_pid"]
        assert old in [c["pid"] for c in json.loads((out / "pids.json").read_text())["children"]]
        seen = status(out)  # the last look before the kill: the world counted at least this much
        os.kill(old, signal.SIGKILL)
        back = wait_for(out, lambda st: st["world_pid"] != old and (st["task_points"] or 0) >= seen["task_points"]
                        and all(r["steps"] > s["steps"] + 20 for r, s in zip(st["robots"], seen["robots"])),
                        "the world back and every robot 20 steps further", timeout=240)
        assert ctl(out, "stop").returncode == 0
        rc, s = sw.finish()
    finally:
        sw.kill()
    assert rc == 0, "".join(sw.stderr)
    assert_no_process_left(sw.pids() + [old])
    assert s["complete"] and s["error"] is None
    assert s["world_restarts"] == 1 and s["world_down_s"] > 0 and s["world_back"], s["world_downtimes"]
    assert s["world"]["pid"] == back["world_pid"] != old and s["world"]["alive"]
    assert s["task_points"] >= seen["task_points"] >= 1
    assert all(p["alive"] for p in s["per_robot"])
    cellsteps = np.load(out / "cellsteps.npy")
    truth = json.loads((out / "world_truth.json").read_text())
    # a robot's step count before the kill: the world ended each of those steps first, except the few
    # a robot gave up waiting for (step timeouts) or that the world refused (invalid)
    per = {p["id"]: p for p in s["per_robot"]}
    not_world = {rid: per[rid]["step_timeouts"] + per[rid]["invalid_targets"] for rid in per}
    seen_steps = sum(r["steps"] for r in seen["robots"])
    assert int(cellsteps.sum()) == truth["robot_steps"] >= seen_steps - sum(not_world.values())
    steps_by_robot = {int(k): v for k, v in truth["steps_by_robot"].items()}
    assert all(steps_by_robot[r["id"]] >= r["steps"] - not_world[r["id"]] for r in seen["robots"])
    (resume,) = truth["recovery"]
    assert resume["checkpoint"] and resume["resumed_sim_time"] >= resume["checkpoint_sim_time"] > 0
    assert resume["checkpoint_task_points"] + resume["replayed_task_points"] >= seen["task_points"]
    restarts = [e for e in s["events"] if e["op"] == "world-restart"]
    assert len(restarts) == 1 and str(old) in restarts[0]["result"]
    assert not any((out / n).exists() for n in ("world_checkpoint.npz", "world_journal.bin"))  # ended cleanly
    check_run_dir(out, "swarm")
    print(f"world restart: task-points {seen['task_points']} before the kill, {s['task_points']} at the end; "
          f"steps {seen_steps} before, {truth['robot_steps']} at the end; down {s['world_down_s']:.2f} s; "
          f"{resume['replayed_steps']} step ends replayed")

def test_step_budget_ends_the_run_at_equal_work(tmp_path):
    """--steps N: each robot stops at N steps of its own count, the run ends when all have, and the
    summary gives the task-points at the first and the last robot's moment."""
    n = 40
    out = tmp_path / "run"
    sw = Swarm(out, "--env", "E1", "--robots", "3", "--radius", "6", "--steps", str(n), "--speedup", "60",
               "--quiet")
    try:
        sw.wait_ready()
        rc, s = sw.finish(timeout=240)  # no --duration, no stop: it ends by itself
    finally:
        sw.kill()
    assert rc == 0, "".join(sw.stderr)
    assert_no_process_left(sw.pids())
    assert json.loads((out / "config.json").read_text())["steps"] == n and s["complete"]
    # every robot made exactly N steps, and the world counted each of them
    assert [p["steps"] for p in s["per_robot"]] == [n] * 3
    truth = json.loads((out / "world_truth.json").read_text())
    assert truth["steps_by_robot"] == {"0": n, "1": n, "2": n} and s["world_robot_steps"] == 3 * n
    assert np.load(out / "cellsteps.npy").sum() == 3 * n
    b = s["steps_budget"]
    assert b["steps"] == n and b["robots_reached"] == 3 and set(b["reached"]) == {"0", "1", "2"}
    # at the last robot's moment every robot has made N steps: nothing scores after it
    assert b["robot_steps_at_last"] == 3 * n and b["task_points_at_last"] == s["task_points"]
    assert b["sim_time_first"] <= b["sim_time_last"] <= s["sim_seconds"]
    assert b["task_points_at_first"] <= b["task_points_at_last"]
    assert all(b["reached"][k]["robot_steps"] <= 3 * n for k in b["reached"])


@pytest.mark.slow  # 40-80 s of real processes; the default run keeps the rule's and the wire's own tests
def test_sync_vibit_on_the_wire(tmp_path):
    """--vibit sync (issue 12) between real robot processes: every frame is a CODEC_SYNC frame that
    the others decode and verify (none malformed or unauthenticated), robots keep accepting each
    other, and a dissemination costs well under the whole window it replaces (here the whole map:
    unlimited range), bytes counted on the wire."""
    s = _short_run(tmp_path / "sync", "--vibit", "sync")
    assert s["dropped"]["malformed"] == 0 and s["dropped"]["unauthenticated"] == 0
    assert all(p["aggregations"] > 50 for p in s["per_robot"])  # 150 steps each, everyone in range
    hm = np.load(tmp_path / "sync" / "heatmaps.npz")["heatmaps"]
    whole = np.mean([len(encode(Message(0, 150, (1, 1), 0, 0, np.maximum(g.astype(float), 1e-5)), E1.free,
                                qbits=qbits_for(0.005))) for g in hm])
    unsigned = s["vibit_auth"]["bytes_per_dissemination_unsigned"]
    assert unsigned < 0.4 * whole, (unsigned, whole)
