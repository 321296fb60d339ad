"""The launcher's units (deploy/swarm_*.py), each driven with fake children, statuses and clocks:
no process, no zenoh session, no run directory beyond a temporary folder."""

from __future__ import annotations

import json
import queue
import signal
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from pherocom.agent.errors import UsageError
from pherocom.deploy import children as children_mod
from pherocom.deploy.children import Child, Ending, RemoteProc
from pherocom.deploy.swarm_control import Control, live_status
from pherocom.deploy.swarm_liveness import Liveness
from pherocom.deploy.swarm_resources import Probe, ResourceMeter, usage
from pherocom.transport.protocol import RobotStatus, WorldStatus
from pherocom.deploy.swarm_results import RobotEnd, RunEnd, summarise
from pherocom.deploy.swarm_schedule import EventSchedule
from pherocom.transport.control import Command
from pherocom.transport.protocol import DROP_CAUSES, CmdAdd, CmdLoss, CmdPartition, CmdStop
from pherocom.world.scenario import Scenario
from pherocom.world.specs import SwarmSpec


# -- fakes ------------------------------------------------------------------------------
class FakeProc:
    """The bits of Popen the launcher uses; ``exit()`` ends it."""

    def __init__(self, pid: int) -> None:
        self.pid, self.returncode = pid, None

    def poll(self):
        return self.returncode

    def wait(self, timeout=None):
        if self.returncode is None:
            self.returncode = -9
        return self.returncode


@dataclass
class FakeChild(Child):
    """A local child whose signals are recorded, never sent."""

    signals: list = field(default_factory=list)

    def signal(self, sig: int) -> None:
        self.signals.append(sig)
        if sig in (signal.SIGKILL, signal.SIGTERM):
            self.proc.returncode = -sig


def local(rid: int, pid: int, log: Path | None = None) -> FakeChild:
    return FakeChild(f"robot_{rid}", rid, FakeProc(pid), log or Path("/nonexistent/log"))


def remote(rid: int, lost_after: float = 5.0) -> tuple[Child, list]:
    stops = []
    return Child(f"robot_{rid}", rid, RemoteProc(rid, lambda: stops.append(rid), lost_after),
                 Path("/nonexistent/log")), stops


class Clock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock(monkeypatch) -> Clock:
    """RemoteProc's monotonic clock, moved by hand."""
    c = Clock()
    monkeypatch.setattr(children_mod.time, "monotonic", c)
    return c


# -- the event schedule ----------------------------------------------------------------
def test_the_schedule_fires_in_time_order_and_equal_times_in_scheduling_order():
    s = EventSchedule()
    s.add(10.0, Command("kill", robot=2))
    s.add(5.0, Command("kill", robot=0))
    s.add(5.0, Command("kill", robot=1))
    s.add(7.5, Command("stop"))
    acted = []
    fired = {}
    for now in (0.0, 4.99, 5.0, 7.0, 7.5, 9.0, 12.0):  # a fake clock: the launcher's loop ticks
        done = s.fire_due(now, lambda c: acted.append(c) or "ok")
        fired[now] = [(d["op"], d["arg"]) for d in done]
    assert fired == {0.0: [], 4.99: [], 5.0: [("kill", 0), ("kill", 1)], 7.0: [], 7.5: [("stop", None)],
                     9.0: [], 12.0: [("kill", 2)]}
    assert [c.robot for c in acted] == [0, 1, None, 2]
    assert len(s) == 0


def test_a_late_tick_fires_every_overdue_event_with_the_tick_time():
    s = EventSchedule()
    s.add(1.0, Command("pause", robot=1, seconds=2.0))
    s.add(2.0, Command("loss", spec="0.3"))
    done = s.fire_due(3.14159, lambda c: "fine")
    assert done == [{"t": 3.142, "op": "pause", "arg": [1, 2.0], "via": "cli", "result": "fine"},
                    {"t": 3.142, "op": "loss", "arg": "0.3", "via": "cli", "result": "fine"}]


def test_a_refused_event_is_skipped_with_its_reason_and_an_act_may_schedule_more():
    s = EventSchedule()

    def act(c):
        if c.op == "kill":
            raise UsageError("kill: robot 9 out of range: this run has robots 0..2")
        s.add(6.0, Command("resume", robot=c.robot))  # what a timed pause does
        return "paused"

    s.add(1.0, Command("kill", robot=9))
    s.add(2.0, Command("pause", robot=1, seconds=4.0))
    done = s.fire_due(2.0, act)
    assert [d["result"] for d in done] == ["skipped: kill: robot 9 out of range: this run has robots 0..2", "paused"]
    assert s.fire_due(5.9, act) == []
    assert [(d["op"], d["arg"]) for d in s.fire_due(6.0, lambda c: "resumed")] == [("resume", 1)]


# -- remote liveness -------------------------------------------------------------------
def status(rid, pid=0, nonce=None, **kw) -> RobotStatus:
    """A robot's status (transport/protocol.RobotStatus) with the fields a test names, the rest at rest."""
    base = dict(id=rid, pid=pid, incarnation=0, state="running", final=False, steps=0, cell=None, strategy=5,
                counters={}, heard=0, bytes_heard=0, pending=0, blocked=0, invalid=0, step_timeouts=0, world_waits=0,
                clock=0.0, clock_rate=1.0, subscriptions=0, qbits=8, ring_full=0, cpu_s=None, rss=None, time=0.0,
                host="h", nonce=nonce)
    return RobotStatus(**{**base, **kw})


def world(**kw) -> WorldStatus:
    """The world's status (transport/protocol.WorldStatus) with the fields a test names."""
    base = dict(state="running", pid=1, sim_time=0.0, task_points=0, steps=0, robots=[], physics_steps=0,
                lag_dropped_s=0.0, wall_s=0.0, effective_speedup=None, cpu_s=None, rss=None)
    return WorldStatus(**{**base, **kw})


def test_a_remote_robot_is_lost_once_its_token_is_gone_for_the_timeout_and_rejoins_when_it_is_back(clock):
    lv = Liveness()
    c, _ = remote(2, lost_after=5.0)
    kids = {2: c}
    said = []
    c.proc.tokens(frozenset({"n1"}))  # deploy/presence.py: its liveliness token came first
    assert lv.take_status(c, status(2, 70, "n1", host="b"))
    clock.t += 60.0  # no status for a minute: its token is what counts
    lv.check(kids, said.append)
    assert c.ending is None and said == [] and c.alive()
    c.proc.tokens(frozenset({"n1", "other"}))  # another process's token changes nothing
    c.proc.tokens(frozenset({"other"}))  # its own went (SIGKILL, a link cut, a stall past zenoh's lease)
    clock.t += 4.9
    lv.check(kids, said.append)
    assert c.ending is None and said == []
    clock.t += 0.2  # 5.1 s without it
    lv.check(kids, said.append)
    assert c.ending is Ending.LOST and c.proc.lost
    assert said == ["pherocom swarm: robot 2 (pid 70 on b) sent no status for 5 s: counted as lost"]
    clock.t += 3.0
    assert not lv.take_status(c, status(2, 70, "n1"))  # a late status of the lost process: not taken
    c.proc.tokens(frozenset({"n1"}))  # the same process reconnected: its token is back
    lv.check(kids, said.append)
    assert c.ending is None and c.proc.rejoins == 1
    assert said[-1] == "pherocom swarm: robot 2 (pid 70 on b) is heard again after 8.1 s lost in all: rejoined"
    assert lv.take_status(c, status(2, 70, "n1"))


def test_a_joined_remote_robot_without_a_token_is_lost_after_the_timeout(clock):
    c, _ = remote(2, lost_after=5.0)
    assert c.proc.seen(status(2, 70, "n1"))  # joined, but its token never came (refused, or not declared)
    clock.t += 5.0
    assert c.proc.poll() == -1 and c.proc.lost


def test_an_imposter_with_another_nonce_is_refused_and_queued_to_be_stopped(clock):
    lv = Liveness()
    c, _ = remote(1)
    assert lv.take_status(c, status(1, 70, "n1", host="a"))
    assert not lv.take_status(c, status(1, 70, "other", host="b"))  # same pid, another process
    assert not lv.take_status(c, status(1, 71, "n3", host="c", final=True))  # a goodbye: not worth a stop
    assert lv.drain(lv.imposters) == [(1, "other", 70, "b")]
    assert lv.drain(lv.imposters) == []
    assert (c.proc.pid, c.proc.nonce) == (70, "n1")


def test_a_local_status_counts_only_from_the_current_pid_and_unknown_ids_not_at_all():
    lv = Liveness()
    c = local(0, 500)
    assert lv.take_status(c, status(0, 500))
    assert not lv.take_status(c, status(0, 499))  # an older incarnation's last words
    assert not lv.take_status(None, status(7, 1))


def test_after_a_live_change_each_process_is_resynced_once_when_ready(clock):
    lv = Liveness()
    c = local(0, 500)
    assert lv.take_status(c, status(0, 500, "x", state="ready"))
    assert lv.drain(lv.resync) == []  # nothing changed yet
    lv.live_changes = True
    for _ in range(3):
        lv.take_status(c, status(0, 500, "y", state="ready"))
    assert lv.drain(lv.resync) == [0]


def test_a_local_child_that_exits_on_its_own_is_marked_with_its_status(tmp_path):
    log = tmp_path / "robot_3.log"
    log.write_text("starting\nTraceback ...\nValueError: boom\n")
    c = local(3, 900, log)
    c.proc.returncode = 1
    said = []
    Liveness().check({3: c}, said.append)
    assert c.ending is Ending.EXITED and c.ended_by == "exited (1)"
    assert said == ["pherocom swarm: robot 3 (pid 900) exited with status 1: Traceback ... | ValueError: boom"]


# -- resource measurement --------------------------------------------------------------
def test_resources_aggregate_the_given_proc_readings():
    cpu = {None: 10.0, 1: 4.0, 2: 7.5, 9: 3.0}
    probe = Probe(cpu=lambda pid=None: cpu[pid], rss=lambda pid=None: {None: 3 << 20}.get(pid, (pid or 0) << 20),
                  uss=lambda pid=None: 1 << 20)
    meter = ResourceMeter(probe)
    r1, r2, w = local(0, 1), local(1, 2), FakeChild("world", None, FakeProc(9), Path("w"))
    far, _ = remote(2)
    far.proc.seen(status(2, 77, "n", cpu_s=1.0, rss=50 << 20))
    meter.mark([r1, r2, w, far], {2: status(2, cpu_s=1.0)}, launcher_cpu=2.0)
    assert (r1.cpu_ready, r2.cpu_ready, w.cpu_ready, far.cpu_ready) == (4.0, 7.5, 3.0, 1.0)
    cpu.update({1: 6.0, 2: 9.5, 9: 8.0})
    r2.proc.returncode = 0  # ended before the end: not measured
    res = meter.measure({0: r1, 1: r2, 2: far}, w, {2: status(2, cpu_s=4.0, rss=60 << 20)})
    assert res == {
        "robots": {0: usage(6.0, 1 << 20, 1 << 20, 4.0), 2: usage(4.0, 60 << 20, None, 1.0)},
        "world": usage(8.0, 9 << 20, 1 << 20, 3.0),
        "launcher": usage(10.0, 3 << 20, 1 << 20, 2.0),
    }
    assert res["robots"][0]["cpu_run_s"] == 2.0 and res["launcher"]["cpu_run_s"] == 8.0


def test_usage_without_a_start_mark_has_no_run_cpu():
    assert usage(5.0, None, None, None) == {"rss": None, "uss": None, "cpu_s": 5.0, "cpu_run_s": None}


# -- the results -----------------------------------------------------------------------
def counters(**kw) -> dict:
    from pherocom.transport.protocol import Counters

    return {**Counters().as_dict(), **kw}


def a_run(tmp_path, **kw) -> RunEnd:
    spec = SwarmSpec(Scenario(env="E1", robots=3), duration=30.0).validate()
    return RunEnd(**{**dict(spec=spec, config=spec, env="E1", run_id="r-abc", out=tmp_path, duration=10.0,
                            truth={"sim_seconds": 200.0, "task_points": 4, "robot_steps": 30},
                            world_status=world(sim_time=199.0), world_pid=42, world_alive=True, events=[],
                            endpoint="tcp/127.0.0.1:7447", signal_received=None, error=None), **kw})


def test_the_summary_sums_a_restarted_robots_lives_and_counts_a_lost_remote_robot(tmp_path, clock):
    r0 = local(0, 101)
    r0.proc.returncode = 0
    r1 = local(1, 202)
    r1.incarnation, r1.proc.returncode = 1, 0
    far, _ = remote(2, lost_after=1.0)
    far.proc.seen(status(2, 303, "n", host="b"))
    clock.t += 2.0
    far.proc.poll()
    far.ending = Ending.LOST
    robots = [
        RobotEnd(0, r0, [101], [{"steps": 10, "state": "stopped", "counters": counters(
            disseminations=5, bytes_sent=3000, aggregations=2, bytes_aggregated=1200, dropped_loss=3)}], True),
        RobotEnd(1, r1, [200, 202], [  # a restart: two lives, summed
            {"steps": 4, "heard": 7, "bytes_heard": 700, "counters": counters(disseminations=2, bytes_sent=1000,
                                                                               dropped_stale=1)},
            {"steps": 6, "heard": 3, "bytes_heard": 300, "ring_full": 1, "strategy": 552, "state": "stopped",
             "counters": counters(disseminations=3, bytes_sent=2000, aggregations=4, bytes_aggregated=2000,
                                  dropped_loss=2, dropped_partition=5)}], True),
        RobotEnd(2, far, [303], [{}], False),  # lost: no final status
    ]
    res = {"robots": {0: usage(3.0, 20 << 20, 10 << 20, 1.0), 1: usage(5.0, 30 << 20, 12 << 20, 1.0)},
           "world": usage(9.0, 100 << 20, 80 << 20, 2.0), "launcher": usage(4.0, 60 << 20, 30 << 20, 1.0)}
    s = summarise(a_run(tmp_path), robots, res, vibit_auth=lambda tot: {"signed": False, "seen": tot["bytes_sent"]})
    json.dumps(s)  # JSON as it is
    p0, p1, p2 = s["per_robot"]
    assert (p1["steps"], p1["messages_heard"], p1["bytes_heard"], p1["ring_full"]) == (10, 10, 1000, 1)
    assert (p1["disseminations"], p1["bytes_sent"], p1["restarts"], p1["pids"], p1["pid"]) == (5, 3000, 1, [200, 202], 202)
    assert p1["dropped"] == dict.fromkeys(DROP_CAUSES, 0) | {"loss": 2, "stale": 1, "partition": 5}
    assert (p1["state"], p1["strategy"], p1["steps_per_s"], p1["alive"]) == ("stopped", 552, 1.0, True)
    assert (p2["remote"], p2["host"], p2["alive"], p2["ended_by"], p2["exit_code"]) == (True, "b", False, "lost", -1)
    assert (p2["rejoins"], p2["silent_s"], p2["steps"], p2["rss"]) == (0, 0.0, 0, None)
    assert "rejoins" not in p0 and p0["host"] is None
    assert s["dropped"] == dict.fromkeys(DROP_CAUSES, 0) | {"loss": 5, "stale": 1, "partition": 5}
    assert (s["robots"], s["robots_total"], s["robot_steps"], s["world_robot_steps"]) == (3, 3, 20, 30)
    assert (s["disseminations"], s["aggregations"], s["bytes_sent"], s["bytes_aggregated"]) == (10, 6, 6000, 3200)
    assert s["bytes_per_dissemination"] == 600.0 and s["bytes_per_aggregation"] == pytest.approx(3200 / 6)
    assert s["bytes_aggregated_per_cycle"] == 160.0
    assert (s["messages_heard"], s["bytes_heard"]) == (10, 1000)
    assert s["vibit_auth"] == {"signed": False, "seen": 6000}
    assert (s["sim_seconds"], s["task_points"], s["duration_s"]) == (200.0, 4, 10.0)
    assert s["rates"] == {"steps_per_s_per_robot": 1.0, "steps_per_s_per_robot_min": 1.0,
                          "disseminations_per_s": 1.0, "messages_heard_per_s": 1.0, "aggregations_per_s": 0.6}
    r = s["resources"]
    assert r["cpu_ms_per_robot_step"] == 1000 * (2.0 + 4.0) / 20
    assert (r["robot_rss_mb_mean"], r["robot_rss_mb_max"], r["robot_uss_mb_mean"]) == (25.0, 30.0, 11.0)
    assert (r["world_rss_mb"], r["world_uss_mb"], r["world_cpu_run_s"]) == (100.0, 80.0, 7.0)
    assert (r["launcher_rss_mb"], r["launcher_cpu_run_s"]) == (60.0, 3.0)
    assert s["world"] == {"pid": 42, "alive": True, "effective_speedup": None, "physics": None, "bad_targets": None,
                          "refused_targets": None}
    assert (s["run"], s["run_dir"], s["connect"], s["cell_size"]) == ("r-abc", str(tmp_path), "tcp/127.0.0.1:7447", 0.1)
    assert (s["interrupted"], s["error"], s["complete"]) == (None, None, True)
    # one run in the shape pherocom mass gives its seeds (world/metrics.py); robot-steps are the world's
    assert s["metrics"]["task_points"] == {"n": 1, "mean": 4.0, "sd": 0.0, "se": 0.0, "per_seed": [4]}
    assert [s["metrics"][k]["per_seed"] for k in ("robot_steps", "disseminations", "aggregations")] == [[30], [10], [6]]


def test_an_interrupted_run_without_truth_falls_back_to_the_worlds_last_status(tmp_path):
    run = a_run(tmp_path, truth={}, world_status=world(sim_time=12.5, task_points=2, steps=7),
                signal_received=int(signal.SIGINT), duration=0.0, extra={"world_restarts": 1})
    s = summarise(run, [], {}, vibit_auth=lambda tot: {})
    assert s["world_restarts"] == 1  # a hook's field, beside the others
    assert (s["sim_seconds"], s["task_points"], s["world_robot_steps"]) == (12.5, 2, 7)
    assert (s["interrupted"], s["complete"], s["robots_total"], s["per_robot"]) == ("SIGINT", False, 0, [])
    assert s["bytes_per_dissemination"] == 0.0 and s["rates"]["disseminations_per_s"] is None
    assert set(s["resources"]) >= {"cpu_ms_per_robot_step", "robot_rss_mb_mean", "cpu_count"}
    assert s["resources"]["cpu_ms_per_robot_step"] is None


# -- control ---------------------------------------------------------------------------
class FakeHost:
    """What Control needs of the launcher and of its robot processes (swarm_control.ControlHost
    and Robots), recorded."""

    def __init__(self, kids: dict[int, Child], room: int = 10) -> None:
        self.children = kids
        self.previous: dict[int, list[dict]] = {}
        self.next_id = len(kids)
        self.stop_requested = False
        self.events_done: list[dict] = []
        self.said: list[str] = []
        self.world: list[bytes] = []
        self.robots: list[bytes] = []
        self.network: dict = {}
        self.scheduled: list = []
        self.statuses: dict[int, dict] = {}
        self.room = room
        self.t = 3.0

    def request_stop(self):
        self.stop_requested = True

    def new_robot_ids(self, n):
        self.next_id += n
        return list(range(self.next_id - n, self.next_id))

    def spawn_robot(self, rid, incarnation=0):
        c = local(rid, 1000 + rid + 100 * incarnation)
        c.incarnation = incarnation
        self.children[rid] = c
        return c

    def final_status(self, rid, c):
        return self.statuses.get(rid)

    def robot_id_room(self):
        return self.room

    def set_network(self, **changes):
        self.network.update(changes)

    def tell_world(self, payload):
        self.world.append(payload)

    def tell_robots(self, payload):
        self.robots.append(payload)

    def schedule(self, t, command):
        self.scheduled.append((t, command))

    def now(self):
        return self.t

    def live_status(self):
        return {"robots": sorted(self.children)}

    def log(self, msg):
        self.said.append(msg)


def a_host(clock=None) -> FakeHost:
    far, _ = remote(2)
    far.proc.seen(status(2, 77, "n", host="hostb"))
    return FakeHost({0: local(0, 500), 1: local(1, 501), 2: far})


@pytest.mark.parametrize("op", ["kill", "pause", "resume", "restart"])
def test_control_refuses_to_signal_a_remote_robot_and_an_out_of_range_id(op, clock):
    h = a_host()
    ctl = Control(h, h)
    with pytest.raises(UsageError) as e:
        ctl.act(Command(op, robot=2))
    assert str(e.value) == (f"{op}: robot 2 runs on another host (pid 77 on hostb); only its own host can signal it")
    with pytest.raises(UsageError) as e:
        ctl.act(Command(op, robot=7))
    assert str(e.value) == "robot 7 out of range: this run has robots 0..2"
    # the same lines as ctl's replies
    assert ctl.answer(op, json.dumps({"robot": 2}).encode())["error"] == str(
        UsageError(f"{op}: robot 2 runs on another host (pid 77 on hostb); only its own host can signal it"))
    assert ctl.answer(op, b'{"robot": 7}') == {"ok": False, "error": "robot 7 out of range: this run has robots 0..2"}
    assert ctl.host.events_done == []


def test_kill_pause_resume_and_restart_a_local_robot(clock):
    h = a_host()
    ctl = Control(h, h)
    c0 = h.children[0]
    assert ctl.act(Command("pause", robot=0, seconds=4.0)) == "robot 0 (pid 500) paused for 4 s"
    assert c0.paused and c0.signals == [signal.SIGSTOP]
    assert h.scheduled == [(7.0, Command("resume", robot=0))]
    assert ctl.act(Command("resume", robot=0)) == "robot 0 (pid 500) resumed"
    assert ctl.act(Command("kill", robot=0)) == "robot 0 (pid 500) killed"
    assert c0.ending is Ending.KILL and c0.signals[-2:] == [signal.SIGCONT, signal.SIGKILL]
    assert ctl.act(Command("kill", robot=0)) == "robot 0 is already dead"
    assert ctl.act(Command("pause", robot=0)) == "robot 0 is dead"
    h.statuses[1] = {"pid": 501, "steps": 9}
    assert ctl.act(Command("restart", robot=1)) == "robot 1 restarted (pid 501 -> 1101)"
    assert h.previous == {1: [{"pid": 501, "steps": 9}]} and h.children[1].incarnation == 1


def test_add_loss_partition_and_stop(clock):
    h = a_host()
    h.room = 5
    ctl = Control(h, h)
    assert ctl.act(Command("add", n=2)) == "robots [3, 4] added (pids [1003, 1004])"
    assert h.world == [CmdAdd([3, 4]).encode()] and h.next_id == 5
    with pytest.raises(UsageError, match=r"^add: N must be in 1..0 \(a run has at most \d+ robot ids\), got 1$"):
        ctl.act(Command("add", n=1))
    assert ctl.act(Command("loss", spec="0.3")) == "loss now '0.3'"
    assert ctl.act(Command("partition", spec="0,1/2", seconds=5.0)) == "partition 0,1/2"
    assert h.network == {"loss": "0.3", "partition": "0,1/2"}
    assert h.robots == [CmdLoss("0.3").encode(), CmdPartition("0,1/2").encode()]
    assert h.scheduled == [(8.0, Command("partition", spec=""))]
    assert ctl.act(Command("partition", spec="")) == "partition healed"
    assert ctl.act(Command("stop")) == "stopping" and h.stop_requested


def test_ctl_answers_records_and_refuses_with_one_line(clock):
    h = a_host()
    ctl = Control(h, h)
    assert ctl.answer("status", None) == {"ok": True, "robots": [0, 1, 2]}
    assert ctl.answer("partition", b'{"spec": "0/5"}') == {
        "ok": False, "error": "partition: robot 5 out of range: this run has robots 0..2"}
    assert ctl.answer("kill", b'{"robot": "x"}') == {"ok": False, "error": "kill: robot 'x' is not a robot id (0, 1, ...)"}
    assert ctl.answer("kill", b"not json")["ok"] is False
    assert ctl.answer("loss", b'{"spec": "0.1"}') == {"ok": True, "message": "loss now '0.1'"}
    assert h.events_done == [{"t": 3.0, "op": "loss", "arg": {"spec": "0.1"}, "via": "ctl", "result": "loss now '0.1'"}]
    assert h.said == ["pherocom swarm: ctl loss: loss now '0.1'"]

    def broken(**_):
        raise RuntimeError("disk full")

    h.set_network = broken
    assert ctl.answer("loss", b'{"spec": "0.2"}') == {"ok": False, "error": "loss failed: RuntimeError: disk full"}


def test_ctl_serves_every_waiting_query():
    class Query:
        def __init__(self, op, payload):
            self.key_expr = f"pherocom/r-1/ctl/{op}"
            self.payload = None if payload is None else type("P", (), {"to_bytes": lambda _s: payload})()
            self.replies = []

        def __enter__(self):
            return self

        def __exit__(self, *_):
            return False

        def reply(self, key, value):
            self.replies.append((key, json.loads(value)))

    h = FakeHost({0: local(0, 500)})
    qs = [Query("status", None), Query("stop", b"{}")]
    waiting: queue.Queue = queue.Queue()
    for q in qs:
        waiting.put(q)
    Control(h, h).serve(waiting, lambda op: f"reply/{op}")
    assert qs[0].replies == [("reply/status", {"ok": True, "robots": [0]})]
    assert qs[1].replies == [("reply/stop", {"ok": True, "message": "stopping"})]
    assert waiting.empty() and h.stop_requested


def test_live_status_of_local_and_not_yet_joined_remote_robots(tmp_path):
    far, _ = remote(1)
    kids = {0: local(0, 500), 1: far}
    got = live_status("r-1", "E1", 2.5, kids, {0: status(0, 500, steps=4, counters={"aggregations": 2})},
                      world(sim_time=50.0, task_points=1), 42, tmp_path)
    assert got["robots"] == [
        {"id": 0, "pid": 500, "alive": True, "paused": False, "state": "running", "remote": False, "host": None,
         "steps": 4, "cell": None, "aggregations": 2, "present": None},
        {"id": 1, "pid": None, "alive": True, "paused": False, "state": "not joined", "remote": True, "host": None,
         "steps": 0, "cell": None, "aggregations": 0, "present": None}]
    assert (got["sim_seconds"], got["task_points"], got["world_pid"], got["elapsed_s"]) == (50.0, 1, 42, 2.5)


def test_resyncs_and_imposters_become_orders_to_the_robots(clock):
    from pherocom.world.specs import Network

    lv = Liveness()
    c, _ = remote(1)
    lv.take_status(c, status(1, 70, "n1", host="a"))
    lv.take_status(c, status(1, 80, "n2", host="b"))
    lv.resync.put(0)
    said = []
    orders = lv.orders(Network(loss="0.2", partition="0/1"), {1: c}, said.append)
    assert orders == [(0, CmdLoss("0.2").encode()), (0, CmdPartition("0/1").encode()),
                      (1, CmdStop("n2", "robot id 1 is taken by another process").encode())]
    assert said == ["pherocom swarm: robot 1 claimed again by pid 80 on b; told to stop (the id belongs to pid 70)"]
    assert lv.orders(Network(), {1: c}, said.append) == []


def test_at_the_end_a_remote_robot_that_never_joined_is_not_waited_for(clock):
    lv = Liveness()
    came, _ = remote(1)
    came.proc.seen(status(1, 70, "n1"))
    never, _ = remote(2)
    lv.end({1: came, 2: never})
    assert (never.ended_by, never.proc.poll(), came.ending, came.proc.poll()) == ("never joined", -1, None, None)


def test_readiness_and_progress_from_statuses(tmp_path):
    from pherocom.deploy.swarm_liveness import died_starting, not_ready, not_ready_message, progress_line

    w = FakeChild("world", None, FakeProc(9), tmp_path / "world.log")
    kids = {0: local(0, 500), 1: local(1, 501)}
    assert not_ready(w, world(state="ready", pid=8), kids, {0: status(0, state="ready")}) == (False, [1])
    assert not_ready(w, None, kids, {}) == (False, [0, 1])
    assert not_ready(w, world(state="running", pid=9), kids,
                     {0: status(0, state="ready"), 1: status(1, state="running")}) == (True, [])
    assert died_starting(w, kids) is None
    kids[1].proc.returncode = 2
    assert died_starting(w, kids) == "robot 1 (pid 501) exited with status 2 while starting: "
    w.proc.returncode = 1
    assert died_starting(w, kids).startswith("the world server exited with status 1 while starting")
    assert not_ready_message(30, False, list(range(10)), tmp_path) == (
        "not ready after 30 s: the world server, robot 0, robot 1, robot 2, robot 3, robot 4, robot 5, robot 6, "
        f"robot 7 and 2 more (see {tmp_path / 'logs'})")
    line = progress_line(10.0, world(sim_time=200.0, task_points=3), kids, {0: status(0, steps=50), 1: status(1, steps=99)})
    assert line == ("pherocom swarm: t= 10.0s sim=  200.0s task-points=3 robots alive=1/2 steps/s per robot=5.0")


def test_the_inbox_keeps_statuses_that_liveness_lets_through_and_the_last_maps():
    from types import SimpleNamespace as NS

    from pherocom.deploy.swarm_inbox import Inbox
    from pherocom.transport.keys import Keys

    kids = {0: local(0, 500)}
    box = Inbox(Liveness(), kids)
    sample = lambda payload, key="": NS(payload=NS(to_bytes=lambda: payload), key_expr=key)  # noqa: E731
    import numpy as np

    from pherocom.transport.protocol import PheromoneMap, RobotStatus

    box.on_status(sample(b"\x00not msgpack", Keys("r-1").status(0)))
    assert box.status == {}
    map0 = PheromoneMap(0, 5, np.full((2, 3), 0.5)).encode()
    box.on_map(sample(map0, Keys("r-1").map(0)))
    box.on_map(sample(map0, "pherocom/r-1/robot/x/map"))
    box.on_map(sample(map0, Keys("r-1").map(1)))  # robot 1's credentials speaking for robot 0
    assert box.maps == {0: map0}
    # a status is its key's robot's: robot 1's key naming robot 0 (with robot 0's pid) is dropped
    forged = RobotStatus(id=0, pid=500, incarnation=0, state="done", final=False, steps=999_999, cell=[1, 1],
                         strategy=2, counters={}, heard=0, bytes_heard=0, pending=0, blocked=0, invalid=0,
                         step_timeouts=0, world_waits=0, clock=0.0, clock_rate=1.0, subscriptions=0, qbits=8,
                         ring_full=0, cpu_s=None, rss=None, time=0.0, host="h", nonce="n").encode()
    box.on_status(sample(forged, Keys("r-1").status(1)))
    assert box.status == {}
    box.on_status(sample(forged, Keys("r-1").status(0)))  # on its own key it is robot 0's word
    assert box.status[0].steps == 999_999
    assert dict(box.dropped) == {"status_malformed": 1, "status_forged": 1, "map_malformed": 1, "map_forged": 1}
    far, _ = remote(3)
    kids[3] = far
    assert box.taken() == {}
    far.proc.seen(status(3, 70, "n", host="b"))
    assert box.taken() == {"3": {"pid": 70, "host": "b"}}


def test_robot_ends_list_every_process_of_an_id_and_its_final_statuses():
    from pherocom.deploy.swarm_results import robot_ends

    old, new, other = local(0, 100), local(0, 101), local(1, 200)
    ends = robot_ends({1: other, 0: new}, [old, other, new], {0: [{"steps": 5}]},
                      lambda rid, c: {"steps": c.pid} if c is new else None, {0: True})
    assert [(e.rid, e.pids, e.lives, e.alive) for e in ends] == [
        (0, [100, 101], [{"steps": 5}, {"steps": 101}], True), (1, [200], [{}], False)]


def test_the_pids_record_separates_local_and_remote_processes(clock):
    import os

    from pherocom.deploy.children import pids_record

    far, _ = remote(1)
    far.proc.seen(status(1, 70, "n", host="b"))
    rec = pids_record([local(0, 500), far], [11, 12])
    assert rec == {"launcher": os.getpid(), "children": [{"name": "robot_0", "pid": 500}],
                   "remote": [{"name": "robot_1", "pid": 70, "host": "b"}], "helpers": [11, 12]}


# -- deploy/supervisor.py: what the launcher and pherocom host share -----------------------
def test_a_second_signal_hurries_and_the_old_handlers_come_back():
    from pherocom.deploy.supervisor import Signals

    before = signal.getsignal(signal.SIGTERM)
    with Signals() as s:
        signal.raise_signal(signal.SIGTERM)
        assert s.received == signal.SIGTERM and not s.hurry
        signal.raise_signal(signal.SIGINT)
        assert s.received == signal.SIGINT and s.hurry
    assert signal.getsignal(signal.SIGTERM) == before


def test_the_stop_resumes_the_paused_asks_the_live_and_reaps_every_child(tmp_path):
    from pherocom.deploy.supervisor import Processes

    records = []
    procs = Processes(records.append)
    paused, live, dead = (procs.add(local(k, 500 + k, tmp_path / f"{k}.log")) for k in range(3))
    paused.paused = True
    dead.proc.returncode = 0
    assert [c["pid"] for c in records[-1]["children"]] == [500, 501, 502]
    asked = []
    procs.stop(hurry=True, ask=asked.append)
    assert asked == [[paused, live]] and paused.signals[0] == signal.SIGCONT and not paused.paused
    assert all(c.proc.returncode is not None for c in procs.history)  # reaped: none left running


def test_presence_feeds_a_remote_robot_its_tokens_and_counts_foreign_ones(clock):
    from collections import Counter

    from pherocom.deploy.presence import Presence

    far, _ = remote(2, lost_after=2.0)
    near = local(0, 500)
    dropped: Counter = Counter()
    p = Presence({0: near, 2: far}, dropped)
    p.take(2, "n2", True)  # before its first status: kept
    assert far.proc.seen(status(2, 70, "n2"))
    assert Liveness().take_status(near, status(0, 500, "n0")) and near.nonce == "n0"
    p.take(0, "n0", True)
    assert p.present(0) and p.present(2) and dropped == Counter()
    p.take(2, "imposter", True)  # another process's token for id 2
    p.take(9, "x", True)  # an id the run has no robot for
    assert dropped == Counter({"alive_foreign": 2}) and p.present(2)
    p.take(2, "n2", False)
    clock.t += 2.0
    assert not p.present(2) and far.proc.poll() == -1 and far.proc.lost
