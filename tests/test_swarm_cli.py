"""``pherocom swarm`` / ``pherocom ctl`` usage errors (one line, exit status 2, no traceback, no
process started, no run directory) and the swarm's control-plane helpers. No Zenoh here."""

from __future__ import annotations

import numpy as np
import pytest

from pherocom.deploy import robot_clock
from pherocom.transport import protocol as proto
from pherocom.deploy.cli import main
from pherocom.world.maps import load_env
from pherocom.world.physics import World, wall_runs
from pherocom.world.truth import Truth


def run_cli(capsys, argv):
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse's own errors
        rc = e.code
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.parametrize("args, words", [
    (["--env", "E9"], ["unknown environment", "E9"]),
    (["--kill", "x@3"], ["--kill", "'x'"]),
    (["--kill", "5@3"], ["robot 5 out of range", "0..2"]),
    (["--kill", "3"], ["--kill", "@SECONDS"]),
    (["--restart", "1@-2"], ["--restart", ">= 0"]),
    (["--pause", "1@2"], ["--pause", "ROBOT@SECONDS:DURATION"]),
    (["--add", "0@2"], ["--add", "N must be"]),
    (["--loss", "1.5"], ["--loss", "[0, 1]"]),
    (["--loss", "ge:0.1"], ["--loss", "Gilbert-Elliott"]),
    (["--loss-at", "0.2"], ["--loss-at", "VALUE@SECONDS"]),
    (["--loss-at", "2@5"], ["--loss-at", "[0, 1]"]),
    (["--latency", "fast"], ["--latency"]),
    (["--radius", "99"], ["--radius", "0..20"]),
    (["--robots", "0"], ["--robots", "1..1024"]),
    (["--robots", "2000"], ["--robots", "1..1024"]),
    (["--add", "2000@1"], ["--add", "1..1024"]),
    (["--kill", "\u00b2@1"], ["--kill", "is not a robot id"]),
    (["--think", "nan"], ["--think", "got nan"]),
    (["--block", "-1"], ["--block"]),
    (["--clock-jitter", "5"], ["--clock-jitter", "0..0.5"]),
    (["--map-hz", "-1"], ["--map-hz"]),
    (["--robot-nice", "100"], ["--robot-nice", "-20..19"]),
    (["--ready-timeout", "nan"], ["--ready-timeout"]),
    (["--physics-hz", "inf"], ["--physics-hz"]),
    (["--connect", "garbage"], ["connect/endpoints", "Endpoints must be of the form"]),
    (["--listen", "tcp/127.0.0.1:99999"], ["port 99999 is not in 0..65535"]),
    (["--viewer", "rrd:"], ["--viewer rrd", "needs a path"]),
    (["--kill", "0@100"], ["--kill 0@100", "after the end of the run (--duration 1)"]),
    (["--seed", "0"], ["--seed must be >= 1"]),
    (["--robots", "abc"], ["--robots", "abc"]),
    (["--strategies", "592"], ["strategy code", "9"]),
    (["--speedup", "0"], ["--speedup"]),
    (["--cell-size", "0.05"], ["--cell-size", "e-puck"]),
    (["--remote", "4"], ["--remote", "0..--robots (3)"]),
    (["--partition", "0,1/2"], ["--partition", "GROUPS@SECONDS"]),
    (["--partition", "0,1/1@2"], ["--partition", "robot 1 is in two groups"]),
    (["--partition", "0/x@2"], ["--partition", "'x' is not a robot id"]),
    (["--partition", "0,5/2@2:10"], ["--partition", "robot 5 out of range", "0..2"]),
    (["--partition", "0/2@2:-1"], ["--partition", ">= 0"]),
    (["--remote", "1", "--kill", "2@3"], ["--kill", "robot 2 runs on another host"]),
    (["--steps", "0"], ["--steps must be in 1..10,000,000 FSM steps per robot, got 0"]),
    (["--steps", "-3"], ["--steps must be in 1..10,000,000", "got -3"]),
    (["--steps", "20000000"], ["--steps must be in 1..10,000,000"]),
    (["--steps", "ten"], ["--steps", "'ten'"]),
    (["--steps", "1.5"], ["--steps", "'1.5'"]),
    (["--radio", "wifi"], ["--radio: radio model must be one of disc, los, multiwall, got 'wifi'"]),
    (["--radio", "multiwall:wall=x"], ["--radio", "'x' is not a number"]),
    (["--radio", "multiwall", "--radius", "inf"], ["--radio multiwall needs a radius of 1..20 cells"]),
])
def test_swarm_usage_errors(capsys, tmp_path, args, words):
    out = tmp_path / "never"
    rc, stdout, err = run_cli(capsys, ["swarm", "--out", str(out), "--duration", "1", *args])
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pherocom swarm: error:"), err
    assert all(w in lines[0] for w in words), lines[0]
    assert "Traceback" not in err and not stdout
    assert not out.exists()


@pytest.mark.parametrize("args, words", [
    (["status"], ["--connect", "--out"]),
    (["--out", "/nonexistent/run", "status"], ["config"]),
    (["--connect", "tcp/127.0.0.1:1", "kill", "x"], ["robot 'x'"]),
    (["--connect", "tcp/127.0.0.1:1", "loss", "7"], ["loss", "[0, 1]"]),
    (["--connect", "tcp/127.0.0.1:1", "add", "0"], ["N must be"]),
    (["--connect", "tcp/127.0.0.1:1", "teleport", "1"], ["invalid choice"]),
    (["--connect", "tcp/127.0.0.1:1", "partition", "0,,1"], ["partition", "'' is not a robot id"]),
])
def test_ctl_usage_errors(capsys, args, words):
    rc, stdout, err = run_cli(capsys, ["ctl", *args])
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0] and all(w in lines[0] for w in words), err
    assert "Traceback" not in err


@pytest.mark.parametrize("args, words", [
    (["--run", "r1", "--id", "0"], ["--connect"]),
    (["--connect", "tcp/127.0.0.1:1", "--id", "0"], ["--run"]),
    (["--connect", "tcp/127.0.0.1:1", "--run", "r1", "--id", "-1"], ["--id", ">= 0"]),
    (["--connect", "tcp/127.0.0.1:1", "--run", "r1", "--id", "x"], ["--id", "'x'"]),
    (["--connect", "tcp/127.0.0.1:1", "--run", "r1", "--id", "0"], ["cannot open the zenoh session"]),
])
def test_robot_usage_errors(capsys, args, words):
    rc, stdout, err = run_cli(capsys, ["robot", *args])
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pherocom robot: error:") and all(w in lines[0] for w in words), err
    assert "Traceback" not in err


def test_poses_and_maps_round_trip():
    xy = np.array([[0.25, 0.35], [1.05, 0.15]])
    p = proto.Poses.decode(proto.Poses(3.5, 9, True, [4, 7], xy, [0.5, -1.0], np.array([[2, 3], [10, 1]]),
                                       np.array([[3, 3], [-1, -1]]), 2, 40).encode())
    assert p.ids == [4, 7] and p.running and p.task_points == 2 and p.steps == 40
    assert np.allclose(p.xy, xy) and p.targets_by_id() == {4: (3, 3)}
    psi = 10 ** np.random.default_rng(1).uniform(-5, 0, size=(80, 120))
    m = proto.PheromoneMap.decode(proto.PheromoneMap(5, 100, psi, final=True).encode())
    assert m.final and np.allclose(m.psi, psi, rtol=2e-4)
    assert len(proto.PheromoneMap(5, 100, np.full((80, 120), 1e-5)).encode()) < 200  # a fresh map compresses to nothing
    with pytest.raises(ValueError):
        proto.PheromoneMap.decode(b"\xc1")


def test_robot_clock_rate_and_drift(monkeypatch):
    """now() = offset + speedup * rate * (e + drift * speedup * e^2 / 2), e in wall seconds (a fake clock)."""
    wall = [50.0]
    monkeypatch.setattr(robot_clock.time, "monotonic", lambda: wall[0])
    c = robot_clock.RobotClock(speedup=20, rate=1.05, drift=0.0, offset=100.0)
    assert c.now() == 100.0
    wall[0] += 2.0
    assert c.now() == pytest.approx(100.0 + 20 * 1.05 * 2.0)
    assert c.wall(21.0) == pytest.approx(1.0)  # 21 robot-seconds at 21 per wall second
    d = robot_clock.RobotClock(speedup=20, rate=1.0, drift=1e-3)
    wall[0] += 10.0
    assert d.current_rate() == pytest.approx(1.0 + 1e-3 * 20 * 10.0)
    assert d.now() == pytest.approx(20 * (10.0 + 0.5 * 1e-3 * 20 * 100.0))


def test_walls_enclose_every_free_cell():
    m = load_env("E1")
    runs = wall_runs(m.free)
    h, w = m.shape
    edges = set()
    for (x0, y0), (x1, y1) in runs:
        for k in range(max(abs(x1 - x0), abs(y1 - y0))):
            edges.add(((x0 + k, y0), "h") if y0 == y1 else ((x0, y0 + k), "v"))
    for y in range(h):
        for x in range(w):
            if not m.free[y, x]:
                continue
            for (nx, ny), edge in (((x, y - 1), ((x, y), "h")), ((x, y + 1), ((x, y + 1), "h")),
                                   ((x - 1, y), ((x, y), "v")), ((x + 1, y), ((x + 1, y), "v"))):
                wall = not (0 <= nx < w and 0 <= ny < h) or not m.free[ny, nx]
                assert (edge in edges) == wall, (x, y, nx, ny)


def test_discs_collide_and_block_each_other():
    free = np.ones((3, 5), bool)
    w = World(free)
    w.add_robot(0, (1, 1))
    w.add_robot(1, (3, 1))
    w.set_target(0, (3, 1))  # two cells away: it must stop at robot 1's disc
    for _ in range(200):
        w.step(1 / 20)
    x0, _ = w.position(0)
    x1, _ = w.position(1)
    assert x1 - x0 >= 2 * w.r - 1e-3 and not w.at_target(0)
    w.set_target(0, (2, 1))
    for _ in range(40):
        w.step(1 / 20)
    assert w.cell_of(0) == (2, 1) and w.at_target(0)


def test_truth_task_points_like_the_mass_engine():
    rooms = np.array([[1, 1, 0, 2, 2], [1, 1, 0, 2, 2]], np.int32)
    t = Truth(rooms)
    assert not t.step_end(0, (0, 0), 1.0) and not t.step_end(1, (2, 0), 1.5)  # a doorway marks nothing
    assert t.step_end(1, (3, 1), 2.0) and t.task_points == 1 and t.tp_times == [2.0]
    assert not t.step_end(0, (1, 1), 3.0)  # marks were cleared
    assert t.cellsteps.sum() == t.steps == 4
    t.sample(0.0, [0, 1], np.array([[0.1, 0.1], [0.3, 0.1]]))
    t.sample(0.25, [0], np.array([[0.2, 0.1]]))
    times, tr = t.trails([0, 1])
    assert tr.shape == (2, 2, 2) and np.isnan(tr[1, 1]).all() and times.tolist() == [0.0, 0.25]


def _drain_only_radio(ring: int, sender_of=lambda i: i + 1):
    """A Radio with only a drain's state (no session), over fake samples and a recording Receiver."""
    from collections import deque

    from pherocom.deploy.robot_radio import Radio
    from pherocom.transport.link import FloodGate

    class Sample:
        def __init__(self, i):
            self.payload, self.i = self, i
            self.key_expr = f"pherocom/r/vibit/0_0/{sender_of(i)}"

        def to_bytes(self):
            return bytes([self.i % 256])

    class Sub:
        def __init__(self, n):
            self.items = [Sample(i) for i in range(n)]

        def try_recv(self):
            return self.items.pop(0) if self.items else None

    class Rx:
        def __init__(self):
            self.got, self.flood = [], 0

        def offer_many(self, items, my_cell, truth):
            for key_sender, buf, _ in items:
                assert key_sender == sender_of(buf[0])  # the key's robot id goes with every frame
                self.got.append(buf[0])

        def flooded(self, n):
            self.flood += n

    class Clock:
        t = 0.0

        def now(self):
            return self.t

    rp = Radio.__new__(Radio)
    rp.ring, rp.ring_full, rp.heard, rp.bytes_heard, rp.range_truth, rp.rx = ring, 0, 0, 0, False, Rx()
    rp.true_cells, rp.my_cell, rp.clock, rp._inbox = (lambda: None), (lambda: (0, 0)), Clock(), deque(maxlen=ring)
    rp.gate = FloodGate(20.0, 0.0)
    return rp, Sub


def test_a_full_receive_ring_is_reported():
    """zenoh's ring channel overwrites old samples silently; a drain that finds it full says so."""
    rp, Sub = _drain_only_radio(4)
    rp.drain_one(Sub(3))
    assert (rp.ring_full, rp.rx.got, rp.heard) == (0, [0, 1, 2], 3)
    rp.drain_one(Sub(4))
    assert rp.ring_full == 1 and len(rp.rx.got) == 7 and (rp.heard, rp.bytes_heard) == (7, 7)


def test_one_senders_burst_is_counted_as_flood_and_leaves_the_others_frames():
    """Robot 1's 200 frames in one drain (a robot at 20 steps per simulated second sends about one
    in 0.05 s): its newest 8 + 1.5 * 20 * 0.05 = 9 are taken, the rest counted as flood, never
    offered; the one frame of each of robots 2..4 in the same ring goes through. Its next 9 frames
    0.05 s later find 0.5 + 1.5 of allowance left: 2 taken."""
    rp, Sub = _drain_only_radio(1024, sender_of=lambda i: 1 if i < 200 else i - 198)
    rp.clock.t = 0.05
    rp.drain_one(Sub(203))
    assert rp.rx.flood == 191 and rp.heard == 203
    assert rp.rx.got == list(range(191, 203)), rp.rx.got  # robot 1's newest 9, then 2, 3, 4
    rp.clock.t = 0.10
    rp.drain_one(Sub(9))
    assert rp.rx.flood == 198 and rp.rx.got[-2:] == [7, 8], rp.rx.got


def test_a_flooder_is_held_to_its_rate_however_often_the_robot_drains():
    """A robot draining once a step (every 0.05 s at 20 steps/s) while robot 1 puts 4 frames a step
    (4x, what the router lets in) and robot 2 one, with a drain 0.5 s late now and then: robot 2
    never counts as flood; robot 1 gets through its 1.5 frames a step plus the 8 frames of slack,
    whatever the drains' spacing, the rest is flood."""
    from pherocom.transport.link import FLOOD_MARGIN, FLOOD_SLACK, FloodGate

    def run(spacing: list[float]) -> tuple[int, int, int]:
        gate, t, took1, took2, flood = FloodGate(20.0, 0.0), 0.0, 0, 0, 0
        sent1 = 0
        for dt in spacing:
            t += dt
            n = round(dt / 0.05)
            items = [(1, b"x")] * (4 * n) + [(2, b"y")] * n
            kept, f = gate.admit(items, t)
            took1 += sum(1 for k in kept if k[0] == 1)
            took2 += sum(1 for k in kept if k[0] == 2)
            flood, sent1 = flood + f, sent1 + 4 * n
        steps = round(t / 0.05)
        assert took2 == steps, (took2, steps)  # every honest frame
        assert flood == sent1 - took1, (flood, sent1, took1)
        assert FLOOD_MARGIN * steps - 1 <= took1 <= FLOOD_SLACK + FLOOD_MARGIN * steps, (took1, steps)
        return took1, flood, steps

    every_step = run([0.05] * 200)
    with_late = run(([0.05] * 9 + [0.5]) * 10)
    assert every_step[1] >= 2.5 * every_step[2] - FLOOD_SLACK - 1 and with_late[1] > 0


def test_a_users_map_travels_in_the_configuration(tmp_path):
    """A robot on another host has no copy of the launcher's map file: the config carries it."""
    from pherocom.world.scenario import gridmap_from_config
    from pherocom.world.maps import load_map_file

    f = tmp_path / "two_rooms.txt"
    f.write_text("#######\n#..#..#\n#.....#\n#######\n")
    gm = load_map_file(f)
    cfg = {"map_path": str(tmp_path / "gone.txt"), "map_text": gm.to_text(), "map_rooms": gm.rooms.tolist(),
           "map_name": gm.name}
    got = gridmap_from_config(cfg)
    assert got.name == gm.name and np.array_equal(got.free, gm.free) and np.array_equal(got.rooms, gm.rooms)
    assert got.rooms.dtype == gm.rooms.dtype


def test_bad_zenoh_options_touch_nothing_in_an_existing_run_dir(capsys, tmp_path):
    """A bad --cfg is refused before the run directory is touched: a user's files there survive,
    and an earlier run's summary is not replaced."""
    out = tmp_path / "mine"
    (out / "logs").mkdir(parents=True)
    (out / "robots").mkdir()
    (out / "logs" / "important.txt").write_text("keep")
    (out / "robots" / "notes.md").write_text("keep")
    (out / "summary.json").write_text('{"earlier": true}')
    rc, stdout, err = run_cli(capsys, ["swarm", "--out", str(out), "--duration", "1", "--cfg", str(tmp_path / "no.json5")])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "cannot read zenoh config" in err, err
    assert (out / "logs" / "important.txt").read_text() == "keep" and (out / "robots" / "notes.md").read_text() == "keep"
    assert (out / "summary.json").read_text() == '{"earlier": true}'
