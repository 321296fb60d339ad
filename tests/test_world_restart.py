"""The world server's crash recovery without processes: checkpoint + journal written by a running
WorldServer, read back by a new one (world/server.py resume, world/truth.py state/restore,
world/rundir.py files). The real SIGKILL of a world in a swarm is in test_swarm_run.py."""

from __future__ import annotations

import random

import numpy as np
import pytest

from pherocom.agent.radius import Radius
from pherocom.transport.protocol import ARRIVED, Arrival, Target
from pherocom.world import rundir
from pherocom.world.server import WorldServer
from pherocom.world.specs import Emulation, Scenario, SwarmSpec
from pherocom.world.truth import Truth

MAP = "#########\n#...#...#\n#.......#\n#...#...#\n#########\n"  # two rooms and a doorway


class FakePub:
    def __init__(self, key, sink):
        self.key, self.sink = key, sink

    def put(self, payload):
        self.sink.append((self.key, payload))


class FakeSession:
    def __init__(self):
        self.sent = []

    def declare_publisher(self, key, **_kw):
        return FakePub(key, self.sent)


def make_server(tmp_path, robots=3) -> WorldServer:
    f = tmp_path / "map.txt"
    f.write_text(MAP)
    spec = SwarmSpec(Scenario(env=None, map_path=str(f), robots=robots, radius=Radius(3)),
                     Emulation(speedup=20.0)).validate()
    from dataclasses import replace

    spec = replace(spec, scenario=spec.scenario.resolved(), run="r-test", out=str(tmp_path))
    from pherocom.transport.keys import Keys

    w = WorldServer(spec, FakeSession())
    w.keys = Keys("r-test")
    return w


class Driver:
    """Robots that step to a random free neighbour whenever their last step ended."""

    def __init__(self, w: WorldServer, seed=1):
        self.w = w
        self.rng = random.Random(seed)
        self.step = {rid: 0 for rid in w.ids}

    def target(self, rid) -> Target:
        w = self.w
        here = w.world.cell_of(rid)
        h, wd = w.map.shape
        cand = [(here.x + dx, here.y + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0)
                and 0 <= here.x + dx < wd and 0 <= here.y + dy < h and w.map.free[here.y + dy, here.x + dx]]
        x, y = self.rng.choice(cand)
        return Target(self.step[rid], x, y)

    def run(self, physics_steps: int) -> None:
        w = self.w
        for _ in range(physics_steps):
            for rid in w.ids:
                row = w.world.row[rid]
                if not w.m_active[row]:
                    self.step[rid] += 1
                    t = self.target(rid)
                    w._set_target(rid, t)
            w._physics_step()


def test_truth_state_round_trip():
    rooms = np.array([[1, 0, 2], [1, 0, 2]], np.int32)
    t = Truth(rooms, n_rooms=2, trail_dt=0.0)
    for i, cell in enumerate([(0, 0), (2, 1), (1, 0), (0, 1), (2, 0)]):
        t.step_end(i % 2, cell, float(i))
        t.sample(float(i), [0, 1] if i % 2 else [1], np.full((2 if i % 2 else 1, 2), float(i)))
    u = Truth(rooms, n_rooms=2)
    meta, arrays = t.state()
    u.restore(meta, arrays)
    assert (u.task_points, u.tp_times, u.steps, u.steps_by_robot) == (t.task_points, t.tp_times, t.steps,
                                                                      t.steps_by_robot)
    assert (u.cellsteps == t.cellsteps).all() and (u.visited == t.visited).all() and u.n_visited == t.n_visited
    for a, b in zip(u.trails([0, 1]), t.trails([0, 1])):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="another map"):
        Truth(np.zeros((3, 3), np.int32), n_rooms=2).restore(meta, arrays)


def test_checkpoint_and_journal_files(tmp_path):
    rundir.write_world_checkpoint(tmp_path, {"x": [1, 2]}, {"a": np.eye(2)})
    meta, a = rundir.read_world_checkpoint(tmp_path)
    assert meta == {"x": [1, 2]} and (a["a"] == np.eye(2)).all()
    (tmp_path / rundir.WORLD_CHECKPOINT).write_bytes(b"garbage")
    assert rundir.read_world_checkpoint(tmp_path) is None
    j = rundir.WorldJournal(tmp_path)
    r = np.zeros(3, rundir.JOURNAL_DTYPE)
    r["seq"], r["px"] = [4, 5, 6], [0.1, 0.2, 0.3]
    j.append(r)
    j.append(r[:0])
    got = rundir.read_world_journal(tmp_path)
    assert got.tolist() == r.tolist()
    j.reset()
    assert len(rundir.read_world_journal(tmp_path)) == 0
    j.close()
    rundir.prepare_swarm_dir(tmp_path)  # a new run in the folder drops an old run's recovery files
    assert not any((tmp_path / n).exists() for n in rundir.WORLD_RECOVERY)


def test_a_resumed_world_keeps_every_counted_step(tmp_path):
    w = make_server(tmp_path)
    w.open_recovery()
    w.running = True
    d = Driver(w)
    d.run(1500)  # 50 sim s: a few dozen steps per robot
    w.checkpoint()
    ck = (w.truth.steps, w.truth.task_points)
    d.run(900)  # more steps, only in the journal
    assert w.truth.steps > ck[0] and w.truth.task_points >= 1
    journal = rundir.read_world_journal(tmp_path)
    assert len(journal) == w.truth.steps - ck[0] and journal["seq"].tolist() == list(range(ck[0] + 1, w.truth.steps + 1))
    # the crash: a new server takes back the checkpoint and replays the journal
    r = make_server(tmp_path)
    info = r.resume()
    assert info["checkpoint"] and info["replayed_steps"] == len(journal) and info["checkpoint_steps"] == ck[0]
    assert r.running and r.sim_time >= journal["t"].max() - 1e-9
    t, u = w.truth, r.truth
    assert (u.steps, u.task_points, u.tp_times, u.steps_by_robot) == (t.steps, t.task_points, t.tp_times,
                                                                      t.steps_by_robot)
    assert (u.cellsteps == t.cellsteps).all() and (u.visited == t.visited).all()
    assert r.ids == w.ids
    # a step under way at the crash is the resumed world's if it began before the checkpoint; else the
    # world has the one before, ended, and waits for the robot to send it again
    assert ((r.m_step == w.m_step) | (w.m_active & (r.m_step == w.m_step - 1) & ~r.m_active)).all()
    # discs whose step ended after the checkpoint stand exactly where it ended
    last = {int(x["rid"]): x for x in journal}
    for rid, x in last.items():
        row = r.world.row[rid]
        assert r.world.position(rid) == pytest.approx((x["px"], x["py"]))
        if not w.m_active[w.world.row[rid]]:
            assert r.m_status[row] == w.m_status[w.world.row[rid]]
    # a robot re-sending the target of a step that ended: the answer again, not a second count
    done = next(rid for rid in r.ids if not r.m_active[r.world.row[rid]] and r.m_status[r.world.row[rid]] >= 0)
    row = r.world.row[done]
    before = r.truth.steps
    r.session.sent.clear()
    r._set_target(done, Target(int(r.m_step[row]), 0, 0))
    a = Arrival.decode(r.session.sent[-1][1])
    assert a.step == r.m_step[row] and a.status in (ARRIVED, 1, 2) and r.truth.steps == before
    # ... and its next step is accepted from where the disc is
    here = r.world.cell_of(done)
    nxt = next((here.x + dx, here.y + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)
               if (dx, dy) != (0, 0) and r.map.free[here.y + dy, here.x + dx])
    r._set_target(done, Target(int(r.m_step[row]) + 1, *nxt))
    assert r.m_active[row] and r.bad_targets == w.bad_targets
    # it runs on, and its own checkpoint holds the recovery record
    r.open_recovery()
    Driver(r, seed=2).run(300)
    assert r.truth.steps > t.steps
    r.checkpoint()
    meta, _ = rundir.read_world_checkpoint(tmp_path)
    assert meta["recovery"][-1]["replayed_steps"] == len(journal)


def test_a_resume_without_a_checkpoint_starts_from_the_spec(tmp_path):
    r = make_server(tmp_path)
    cells = [r.world.cell_of(rid) for rid in r.ids]
    info = r.resume()
    assert not info["checkpoint"] and info["replayed_steps"] == 0 and not r.running
    assert [r.world.cell_of(rid) for rid in r.ids] == cells
