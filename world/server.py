"""The world server: one OS process owning the pymunk world and the ground truth of a run.

Started by the launcher (``pherocom swarm``) as ``python -m pherocom.world.server --config
RUN_DIR/config.json``, or by hand on another host with ``--connect ENDPOINT --run NAME``
(it then asks the launcher's ``pherocom/<run>/config`` queryable for the configuration).

Time: the physics advances in fixed steps of ``1 / physics_hz`` simulated seconds, paced so
that simulated time runs ``speedup`` times faster than the wall clock once the launcher says
``start``. If the machine cannot keep up, the world runs slower than ``speedup`` rather than
jumping (the lag is reported); it never takes more than ``MAX_CATCHUP`` steps in a burst.

Keys and payloads are in transport/protocol.py's table. Per robot, the world keeps the target
cell the robot last sent (``robot/<id>/target``, a Target) and drives its disc there. The step
ends when the disc's centre is within 4 mm of the target cell's centre (ARRIVED) or when it made
no progress (1 mm) for ``Emulation.block`` simulated seconds (BLOCKED: it then stands still); the world
tells the robot on ``robot/<id>/arrival`` (an Arrival: the step, status, its true cell, sim time,
and every robot's true cell and target), and records the step's end in the ground truth
(world/truth.py). Poses of all robots go out ``pose_hz`` times per wall second on
``world/poses`` (Poses); the world's status (WorldStatus: sim time, task-points, robot-steps,
lag) twice a second on ``world/status``.

Commands (``cmd/world``): CmdStart, CmdStop, CmdAdd (``ids``: new discs placed on free cells
over distinct rooms). On stop, SIGTERM or SIGINT it writes
its part of the run directory: ``world_truth.json``, ``task_points.csv``, ``cellsteps.npy``,
``cellsteps.csv``, ``trails.npz`` (world/rundir.py), then exits 0.

Crash recovery (the launcher restarts a world that died, deploy/world_keeper.py): while it runs,
the world keeps two files in the run directory (world/rundir.py). ``world_checkpoint.npz``, every
``CHECKPOINT_PERIOD`` wall seconds (and at start and after an ``add``): the ground truth (room
marks, task-points with their times, cellsteps, per-robot step counts, trails), every disc's pose
and target, each robot's current step and how it ended, sim time and counters. ``world_journal.bin``:
every step end counted since that checkpoint (robot, step, status, cell, exact pose, sim time),
written before the robot is told, so no counted step is only in memory. Started with ``--resume``,
the world loads the checkpoint, replays the journal (each replayed step counts once, its disc is
put where it ended), resumes sim time at the last counted event and runs at once; robots re-send
the target of the step they are on (deploy/robot.py) and carry on. Discs that were moving are put
back where the checkpoint saw them (up to CHECKPOINT_PERIOD of motion is redone); trail samples
after the checkpoint are lost (``recovery`` in world_truth.json says how much). Both files are
removed when the world ends cleanly.
"""

from __future__ import annotations

import collections
import math
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np

from pherocom.agent.cell import Cell
from pherocom.transport import node
from pherocom.transport.acl import WORLD as WORLD_USER
from pherocom.transport.keys import parse_robot_key
from pherocom.transport.node import child_parser, fetch_config, run_child, run_maybe_profiled
from pherocom.transport.protocol import (
    ARRIVED, BLOCKED, INVALID, Arrival, Cmd, CmdAdd, CmdStart, CmdStop, Poses, Target, WorldStatus, decode_or_none,
)

from . import recovery, rundir
from .maps import spread_starts

from .physics import World
from .specs import SwarmSpec
from .targets import RobotSteps, TargetDesk, consumes, judge
from .truth import Truth, budget_summary


MAX_CATCHUP = 8  # physics steps in one burst when late (then the lag is given up, not caught up)
CHECKPOINT_PERIOD = 0.5  # wall seconds between checkpoints (the journal holds every step end in between)


class WorldServer:
    def __init__(self, spec: SwarmSpec, session, log=print) -> None:
        em = spec.emulation
        self.spec = spec
        self.run_id = spec.run
        self.log = log
        self.map = spec.scenario.gridmap
        self.world = World(self.map.free, em.cell_size, em.robot_radius, em.robot_speed)
        self.truth = Truth(self.map.rooms, self.map.n_rooms, budget=spec.steps)
        self.speedup = em.speedup
        self.dt = 1.0 / em.physics_hz
        self.block_s = em.block
        self.pose_period = 1.0 / em.pose_hz
        self.max_catchup = MAX_CATCHUP
        self.ids: list[int] = []
        # motion state of each robot's current step, by world row (see World.row)
        self.m_step = np.zeros(0, np.int64)
        self.m_active = np.zeros(0, bool)
        self.m_best = np.zeros(0)
        self.m_since = np.zeros(0)
        self.m_status = np.zeros(0, np.int64)
        self.m_inc = np.zeros(0, np.int64)  # the incarnation whose step numbers m_step follows
        for rid, cell in enumerate(spec.scenario.start_cells):
            self._add(rid, Cell.of(cell))
        self.sim_time = 0.0
        self.physics_steps = 0
        self.physics_seconds = 0.0  # wall time spent in World.step
        self.lag_dropped = 0.0  # simulated seconds given up because the machine was too slow
        self.running = False
        self.stopping = threading.Event()
        self.wake = threading.Event()
        self.inbox: collections.deque = collections.deque()  # commands, in arrival order
        self.targets = TargetDesk()  # the newest target of each robot (world/targets.py)
        self.session = session
        self.pose_seq = 0
        self._pubs: dict[int, object] = {}
        self._snapshot = None
        self._arrival_arrays = None
        self._t0 = 0.0
        self._wall_start = None
        self._wall_end = None
        self.targets_received = 0
        self.arrivals_sent = 0
        self.cmd_drops: collections.Counter[str] = collections.Counter()
        # crash recovery (see the module doc): files in spec.out, opened by open_recovery()
        self.out = Path(spec.out) if spec.out else None
        self.journal: rundir.WorldJournal | None = None
        self.checkpoint_period = CHECKPOINT_PERIOD
        self.checkpoints = 0
        self.checkpoint_seconds = 0.0  # wall time spent writing them
        self._checkpoint_due = False
        self.recovery: list[dict] = []  # one entry per restart from a checkpoint

    # -- robots ----------------------------------------------------------------------
    def _add(self, rid: int, cell: Cell) -> None:
        self.world.add_robot(rid, cell)
        self.ids.append(rid)
        self.ids.sort()
        self.m_step = np.append(self.m_step, 0)
        self.m_active = np.append(self.m_active, False)
        self.m_best = np.append(self.m_best, math.inf)
        self.m_since = np.append(self.m_since, 0.0)
        self.m_status = np.append(self.m_status, -1)  # how the current step ended, -1: not yet
        self.m_inc = np.append(self.m_inc, 0)

    def _place(self, rid: int) -> Cell:
        """A start cell for a robot added at run time (:func:`start_cell_for`)."""
        taken = {Cell.of(c) for c in self.world.cells()}
        taken |= {t for t in self.world.targets.values() if t is not None}
        return start_cell_for(self.map, taken, len(self.ids) + 1, rid)

    # -- zenoh -----------------------------------------------------------------------
    def attach(self) -> None:
        from pherocom.transport.keys import Keys

        k = self.keys = Keys(self.run_id)
        s = self.session
        self._subs = [
            s.declare_subscriber(k.targets_all, self._on_target),
            s.declare_subscriber(k.cmd_world, self._on_cmd),
        ]
        self._pose_pub = s.declare_publisher(k.poses)
        self._status_pub = s.declare_publisher(k.world_status)

    def _on_target(self, sample) -> None:
        try:
            rid = parse_robot_key(str(sample.key_expr)).robot_id
            t = Target.decode(sample.payload.to_bytes())
        except ValueError:  # a malformed target (or key) is counted, never fatal
            self.targets.refused["malformed"] += 1
            return
        self.targets.put(rid, t)

    @property
    def bad_cmds(self) -> int:
        return self.cmd_drops["malformed"]

    @property
    def bad_targets(self) -> int:
        return sum(self.targets.refused.values())

    @property
    def refused(self) -> dict[str, int]:
        """Targets refused so far, by cause (world/targets.py)."""
        return dict(sorted(self.targets.refused.items()))

    def _on_cmd(self, sample) -> None:
        cmd = decode_or_none(Cmd, sample, self.cmd_drops)  # a malformed command is counted, never fatal
        if cmd is None:
            return
        self.inbox.append((None, cmd))
        self.wake.set()

    def _publisher(self, rid: int):
        p = self._pubs.get(rid)
        if p is None:
            p = self._pubs[rid] = self.session.declare_publisher(self.keys.arrival(rid))
        return p

    # -- the loop --------------------------------------------------------------------
    def _handle_inbox(self) -> None:
        """Commands (None, Cmd) in arrival order, then the newest target of each robot."""
        while self.inbox:
            rid, msg = self.inbox.popleft()
            match msg:
                case CmdStart() if not self.running:
                    self.running = True
                    self._t0 = time.monotonic() - self.sim_time / self.speedup
                    self._wall_start = time.time()
                    self._checkpoint_due = True
                    self.log(f"world: running at speedup {self.speedup:g}")
                case CmdStop():
                    self.stopping.set()
                case CmdAdd(ids=ids):
                    for rid in ids:
                        if rid in self.world.row:
                            continue
                        cell = self._place(rid)
                        self._add(rid, cell)
                        self._checkpoint_due = True  # a restarted world must know the new disc
                        self.log(f"world: robot {rid} added at {cell}")
        for rid, t in self.targets.take():
            self._set_target(rid, t)

    def _set_target(self, rid: int, t: Target) -> None:
        self.targets_received += 1
        row = self.world.row.get(rid)
        if row is None:
            self.targets.refused["unknown_robot"] += 1
            return
        cur = RobotSteps(int(self.m_step[row]), int(self.m_inc[row]), bool(self.m_status[row] >= 0),
                         bool(self.m_active[row]))
        verdict = judge(self.map.free, tuple(self.world.cell_of(rid)), cur, t)
        if verdict == "ignore":
            return  # the same order again while its motion is under way
        if verdict == "repeat":  # re-sent while we were silent, the step ended: answer again, count it once
            self._send_arrival(rid, int(self.m_status[row]))
            return
        if verdict != "move":  # refused and counted, never a robot-step
            self.targets.refused[verdict] += 1
            if not consumes(verdict):
                return  # a step number that is not this process's next: no answer either
        self.m_step[row], self.m_inc[row] = t.step, t.inc
        if verdict != "move":  # a bad cell (a disc pushed off the robot's cell?): INVALID, it decides again
            self.m_active[row], self.m_status[row] = False, INVALID
            self._send_arrival(rid, INVALID)
            return
        self.m_status[row] = -1
        self.world.set_target(rid, Cell(t.x, t.y))
        self._arrival_arrays = None
        self.m_active[row] = True
        self.m_best[row] = math.inf
        self.m_since[row] = self.sim_time

    def _snap(self):
        if self._snapshot is None:
            self._snapshot = self.world.snapshot(self.ids)
        return self._snapshot

    def _send_arrival(self, rid: int, status: int) -> None:
        w = self.world
        if self._arrival_arrays is None:  # every robot's cell and target, by row (= id order)
            self._arrival_arrays = (w.rids, w.cell.astype("<i2"), w.tgt_cell.astype("<i2"))
        ids, cells, tg = self._arrival_arrays
        row = w.row[rid]
        a = Arrival(int(self.m_step[row]), status, tuple(w.cell[row].tolist()), self.sim_time, ids, cells, tg)
        self._publisher(rid).put(a.encode())
        self.arrivals_sent += 1

    def _physics_step(self) -> None:
        t = time.perf_counter()
        self.world.step(self.dt)
        self.physics_seconds += time.perf_counter() - t
        self.physics_steps += 1
        self.sim_time = self.physics_steps * self.dt
        self._snapshot = None
        self._arrival_arrays = None
        w = self.world
        act = self.m_active
        if act.any():
            dist = w.distances()
            t = self.sim_time
            arrived = act & (dist <= w.tol)
            better = act & (dist < self.m_best - 0.001)
            self.m_best[better] = dist[better]
            self.m_since[better] = t
            blocked = act & ~arrived & (t - self.m_since > self.block_s)
            ended = np.flatnonzero(arrived | blocked).tolist()
            rec = np.zeros(len(ended), rundir.JOURNAL_DTYPE) if self.journal is not None else None
            for i, row in enumerate(ended):
                rid = w.rids[row]
                act[row] = False
                if blocked[row]:
                    w.set_target(rid, None)  # stand still until the robot decides again
                    self._arrival_arrays = None
                cell = w.cell_of(rid)
                self.truth.step_end(rid, cell, t)
                self.m_status[row] = BLOCKED if blocked[row] else ARRIVED
                if rec is not None:
                    rec[i] = (self.truth.steps, rid, self.m_status[row], self.m_step[row], cell.x, cell.y,
                              w.pos[row, 0], w.pos[row, 1], t, self.m_inc[row])
            if rec is not None:
                self.journal.append(rec)  # on disk before any robot hears of it
            for row in ended:
                self._send_arrival(w.rids[row], int(self.m_status[row]))
        if self.truth.want_sample(self.sim_time):
            self.truth.sample(self.sim_time, w.rids, w.pos)

    def publish_poses(self) -> None:
        xy, th, cells, tg = self._snap()
        self._pose_pub.put(Poses(self.sim_time, self.pose_seq, self.running, self.ids, xy, th, cells, tg,
                                 self.truth.task_points, self.truth.steps).encode())
        self.pose_seq += 1

    def publish_status(self, state: str) -> None:
        self._status_pub.put(world_status(self, state).encode())

    # -- crash recovery: checkpoint, journal, resume -------------------------------------
    def open_recovery(self) -> None:
        """Start keeping the journal (after :meth:`resume` read the old one, if resuming)."""
        if self.out is not None and self.journal is None:
            self.journal = rundir.WorldJournal(self.out)

    def checkpoint(self) -> None:
        """Write the checkpoint (atomically), then empty the journal (world/recovery.py)."""
        recovery.checkpoint(self)

    def resume(self) -> dict:
        """Take back the last checkpoint and replay the journal after it (world/recovery.py)."""
        return recovery.resume(self)

    def loop(self) -> None:
        next_pose = time.monotonic()
        next_status = time.monotonic()
        next_checkpoint = time.monotonic() + self.checkpoint_period
        while not self.stopping.is_set():
            self._handle_inbox()
            now = time.monotonic()
            if self.running:
                due = (now - self._t0) * self.speedup
                n = 0
                while self.sim_time + self.dt <= due + 1e-12 and n < self.max_catchup:
                    self._physics_step()
                    n += 1
                    if self.inbox or self.targets:
                        self._handle_inbox()
                behind = due - self.sim_time
                if behind > 0.5:  # too slow for this speed-up: give up the backlog, keep pacing
                    self.lag_dropped += behind
                    self._t0 += behind / self.speedup
            now = time.monotonic()
            if self.journal is not None and (self._checkpoint_due or (self.running and now >= next_checkpoint)):
                self.checkpoint()
                self._checkpoint_due = False
                next_checkpoint = now + self.checkpoint_period
            if now >= next_pose:
                self.publish_poses()
                next_pose = now + self.pose_period
            if now >= next_status:
                self.publish_status("running" if self.running else "ready")
                next_status = now + 0.5
            if self.running:
                nxt = self._t0 + (self.sim_time + self.dt) / self.speedup
            else:
                nxt = now + 0.05
            wait = min(nxt, next_pose, next_status) - time.monotonic()
            if wait > 0:
                self.wake.wait(wait)
                self.wake.clear()
        self._wall_end = time.time()

    # -- results ---------------------------------------------------------------------
    def write_results(self, out: Path) -> None:
        tr = self.truth
        info = results_info(self)
        if tr.budget is not None:
            info["steps_budget"] = budget_summary(tr.reached, tr.budget)
        t, pos = tr.trails(self.ids)
        rundir.write_world_results(out, info, tr.timeline, tr.cellsteps, t, pos, self.ids, self.world.c)


def world_status(s: WorldServer, state: str) -> WorldStatus:
    """What the world says twice a second on ``world/status``."""
    wall = (time.time() - s._wall_start) if s._wall_start else 0.0
    return WorldStatus(state=state, pid=os.getpid(), sim_time=s.sim_time, task_points=s.truth.task_points,
                       steps=s.truth.steps, robots=list(s.ids), physics_steps=s.physics_steps,
                       lag_dropped_s=s.lag_dropped, wall_s=wall,
                       effective_speedup=(s.sim_time / wall) if wall > 0 else None,
                       cpu_s=node.cpu_seconds(), rss=node.rss_bytes(),
                       robot_steps=[s.truth.steps_by_robot.get(r, 0) for r in s.ids],
                       refused=s.refused)


def results_info(s: WorldServer) -> dict:
    """world_truth.json: the ground truth's totals, the physics' figures and the recovery's."""
    tr = s.truth
    wall = ((s._wall_end or time.time()) - s._wall_start) if s._wall_start else 0.0
    info = {
        "sim_seconds": s.sim_time, "task_points": tr.task_points, "tp_times": tr.tp_times,
        "robot_steps": tr.steps, "steps_by_robot": {str(k): v for k, v in sorted(tr.steps_by_robot.items())},
        "robots": list(s.ids), "wall_seconds": wall,
        "effective_speedup": s.sim_time / wall if wall > 0 else None,
        "physics": {"hz": 1.0 / s.dt, "steps": s.physics_steps, "lag_dropped_s": s.lag_dropped,
                    "mean_step_us": 1e6 * s.physics_seconds / s.physics_steps if s.physics_steps else None,
                    "walls": s.world.n_walls, "cell_size": s.world.c, "robot_radius": s.world.r,
                    "speed": s.world.speed, "block_s": s.block_s},
        "targets_received": s.targets_received, "arrivals_sent": s.arrivals_sent,
        "bad_targets": s.bad_targets, "refused_targets": s.refused,
        "bad_cmds": s.bad_cmds, "pid": os.getpid(),
        "cpu_s": node.cpu_seconds(), "rss": node.rss_bytes(),
        "final_cells": {str(r): list(s.world.cell_of(r)) for r in s.ids},
        "checkpoints": {"count": s.checkpoints, "period_s": s.checkpoint_period,
                        "mean_ms": 1000 * s.checkpoint_seconds / s.checkpoints if s.checkpoints else None},
        "restarts": len(s.recovery), "recovery": s.recovery,
    }
    return info


def start_cell_for(m, taken: set[Cell], n: int, rid: int) -> Cell:
    """Robot ``rid``'s start cell when it joins as the ``n``-th robot of map ``m``: the spread start
    of its index, or the free cell nearest the last spread start that no robot stands on or heads
    to (``taken``)."""
    try:
        pref = list(spread_starts(m.free, m.rooms, n))
    except Exception:  # noqa: BLE001 - fewer free cells than robots: handled below
        pref = []
    for c in pref:
        if c not in taken:
            return c
    ys, xs = np.nonzero(m.free)
    best, bd = None, math.inf
    ref = pref[-1] if pref else Cell(0, 0)
    for y, x in zip(ys.tolist(), xs.tolist()):
        c = Cell(x, y)
        if c in taken:
            continue
        d = c.chebyshev(ref)
        if d < bd:
            best, bd = c, d
    if best is None:
        raise ValueError(f"no free cell left for robot {rid}")
    return best


def main(argv: list[str] | None = None) -> int:
    parser = child_parser("pherocom _world", "the swarm's world server (started by pherocom swarm)")
    parser.add_argument("--resume", action="store_true",
                        help="a restart: take back the run directory's checkpoint and journal (the launcher's)")
    args = parser.parse_args(argv)
    node.set_parent_death_signal()
    spec = SwarmSpec.from_json(node.load_config(args.config)) if args.config else None
    if spec is None and not args.run:
        print("pherocom _world: error: need --config FILE or --run NAME", file=sys.stderr)
        return 2
    auth = node.credential_file(args, spec, WORLD_USER)  # the run's zenoh user "world" (transport/acl.py)
    session = node.child_session(args, spec, auth)
    return run_child(session, "pherocom _world", lambda: _serve(session, args, spec))


def _serve(session, args, spec: SwarmSpec | None) -> int:
    """The world's life on its open session: resumed (``--resume``) or fresh, until stopped; then
    its part of the run directory."""
    if spec is None:
        spec = SwarmSpec.from_json(fetch_config(session, args.run))
    node.name_process(f"pherocom world (run {spec.run})")
    server = WorldServer(spec, session, log=lambda m: print(m, file=sys.stderr, flush=True))

    def stop() -> None:
        server.stopping.set()
        server.wake.set()

    node.stop_on_signals(stop, args.parent_pid)
    if args.resume:
        info = server.resume()
        server.log(f"world: resumed from {'a checkpoint' if info['checkpoint'] else 'the start'} at sim "
                   f"{info['checkpoint_sim_time']:.2f} s, {info['replayed_steps']} step ends replayed from the "
                   f"journal; sim time now {info['resumed_sim_time']:.2f} s, {server.truth.task_points} task-points")
    server.open_recovery()
    if args.resume:
        server.checkpoint()  # the replayed journal folded into a new checkpoint
    server.attach()
    server.publish_status("running" if server.running else "ready")
    server.publish_poses()
    run_maybe_profiled(server.loop, "world")
    if spec.out:
        server.write_results(Path(spec.out))
        if server.journal is not None:
            server.journal.close()
            rundir.remove_world_recovery(Path(spec.out))  # a finished world is not resumed
    server.publish_status("stopped")
    time.sleep(0.05)
    return 0


if __name__ == "__main__":
    sys.exit(main())
