"""The floor of the process-per-robot design (``pherocom bench-swarm --floor``): processes that do
only a robot's network traffic, in a run launched like any other (the same launcher, router, Zenoh
configuration, credentials and ACL), so what a real robot costs above this is the robot's own work.

Per step a floor robot drains its ViBIT ring channels (copying every sample's bytes, as a robot's
drain does), puts one frame of the real run's mean size on its own ``vibit/<tile>/<id>`` key, puts
a Target and waits for the stub world's Arrival (every robot's cells, as the real world's), and
sends a RobotStatus at the run's status rate; it paces itself to the real run's steps per second.
It hears ``heard`` other robots' keys (the real run's measured frames heard per step: each sender
puts one frame per step). The stub world answers every target at once and sends its status twice
a second. Started by the launcher when the spec has a ``floor`` (world/specs.Floor).
"""

from __future__ import annotations

import os
import random
import sys
import threading
import time

import numpy as np

from pherocom.transport import node
from pherocom.transport.acl import WORLD as WORLD_USER
from pherocom.transport.acl import robot_user
from pherocom.transport.keys import Keys, parse_robot_key
from pherocom.transport.protocol import (
    ARRIVED, Arrival, Cmd, CmdStart, CmdStop, RobotStatus, Target, WorldStatus, decode_or_none,
)
from pherocom.world.specs import SwarmSpec

from .robot import status_gap
from .robot_radio import VIBIT_RING as RING  # as a robot's


class FloorRobot:
    def __init__(self, spec: SwarmSpec, rid: int, session) -> None:
        self.spec, self.id, self.session = spec, int(rid), session
        self.keys = Keys(spec.run)
        self.floor = spec.floor
        self.stop = threading.Event()
        self.arrived = threading.Event()
        self.world_running = threading.Event()
        self.pending = -1
        self.steps = self.heard = self.bytes_heard = 0
        self.state = "starting"
        self.nonce = os.urandom(6).hex()
        self.status_period = 1.0 / spec.emulation.status_hz

    def attach(self) -> None:
        import zenoh

        s, k, me = self.session, self.keys, self.id
        n = self.spec.robots_total
        others = random.Random(self.spec.scenario.seed * 7919 + me).sample([j for j in range(n) if j != me],
                                                                            min(self.floor.heard_by(me), n - 1))
        self._rings = [s.declare_subscriber(f"{k.root}/vibit/*/{j}", zenoh.handlers.RingChannel(RING))
                       for j in others]
        self._subs = [s.declare_subscriber(k.world_status, self._on_world_status),
                      s.declare_subscriber(k.arrival(me), self._on_arrival),
                      s.declare_subscriber(k.cmd_robots, self._on_cmd),
                      s.declare_subscriber(k.cmd_robot(me), self._on_cmd)]
        block = zenoh.CongestionControl.BLOCK
        self._vibit = s.declare_publisher(f"{k.root}/vibit/0_0/{me}", allowed_destination=zenoh.Locality.REMOTE)
        self._target = s.declare_publisher(k.target(me), congestion_control=block, express=True)
        self._status = s.declare_publisher(k.status(me), congestion_control=block)
        self._token = s.liveliness().declare_token(k.alive(me, self.nonce))  # presence, as a robot's (deploy/presence.py)

    def _on_world_status(self, sample) -> None:
        ws = decode_or_none(WorldStatus, sample)
        if ws is not None and ws.state == "running":
            self.world_running.set()

    def _on_arrival(self, sample) -> None:
        a = decode_or_none(Arrival, sample)
        if a is not None and a.step == self.pending:
            self.arrived.set()

    def _on_cmd(self, sample) -> None:
        cmd = decode_or_none(Cmd, sample)
        if isinstance(cmd, CmdStop) and cmd.obeyed_by(self.nonce):
            self.request_stop()

    def request_stop(self) -> None:
        self.stop.set()
        self.arrived.set()
        self.world_running.set()

    def status(self, final: bool = False) -> RobotStatus:
        return RobotStatus(id=self.id, pid=os.getpid(), incarnation=0, state=self.state, final=final,
                           steps=self.steps, cell=[0, 0], strategy=0, counters={"disseminations": self.steps},
                           heard=self.heard, bytes_heard=self.bytes_heard, pending=0, blocked=0, invalid=0,
                           step_timeouts=0, world_waits=0, clock=time.monotonic(), clock_rate=1.0,
                           subscriptions=len(self._rings), qbits=0, ring_full=0, cpu_s=node.cpu_seconds(),
                           rss=node.rss_bytes(), time=time.time(), host="floor", nonce=self.nonce)

    def live(self) -> None:
        self.state = "ready"
        while not self.world_running.is_set():
            self._status.put(self.status().encode())
            self.world_running.wait(self.status_period)
        self.state = "running"
        frame = os.urandom(self.floor.frame_bytes)
        period = 1.0 / self.floor.steps_per_s
        nxt = next_status = time.monotonic()
        while not self.stop.is_set():
            for ring in self._rings:
                while (smp := ring.try_recv()) is not None:
                    self.bytes_heard += len(smp.payload.to_bytes())
                    self.heard += 1
            self._vibit.put(frame)
            self.pending = self.steps + 1
            self.arrived.clear()
            self._target.put(Target(self.pending, 1, 1).encode())
            self.arrived.wait(2.0)
            self.steps += 1
            now = time.monotonic()
            if now >= next_status:
                self._status.put(self.status().encode())
                next_status = now + status_gap(self.status_period, period, self.spec.network.remote_timeout)
            nxt += period
            if nxt > now:
                self.stop.wait(nxt - now)
            else:
                nxt = now  # late: no burst to catch up
        self.state = "stopped"
        self._status.put(self.status(final=True).encode())


class StubWorld:
    """Answers every target at once with an Arrival carrying every robot's cells and targets."""

    def __init__(self, spec: SwarmSpec, session) -> None:
        self.spec, self.session, self.keys = spec, session, Keys(spec.run)
        n = spec.robots_total
        self.ids = list(range(n))
        self.cells = np.zeros((n, 2), "<i2")  # robots added later stand at (0, 0): only the payload's size matters
        starts = np.asarray(spec.scenario.start_cells, "<i2").reshape(-1, 2)[:n]
        self.cells[:len(starts)] = starts
        self.targets = np.full((n, 2), -1, "<i2")
        self.running = False
        self.stopping = threading.Event()
        self.answered: dict[int, int] = {}
        self._pubs: dict[int, object] = {}

    def attach(self) -> None:
        s, k = self.session, self.keys
        self._subs = [s.declare_subscriber(k.targets_all, self._on_target),
                      s.declare_subscriber(k.cmd_world, self._on_cmd)]
        self._status_pub = s.declare_publisher(k.world_status)

    def _on_target(self, sample) -> None:
        try:
            rid = parse_robot_key(str(sample.key_expr)).robot_id
        except ValueError:
            return
        t = decode_or_none(Target, sample)
        if t is None:
            return
        p = self._pubs.get(rid)
        if p is None:
            p = self._pubs[rid] = self.session.declare_publisher(self.keys.arrival(rid))
        p.put(Arrival(t.step, ARRIVED, (t.x, t.y), 0.0, self.ids, self.cells, self.targets).encode())
        self.answered[rid] = self.answered.get(rid, 0) + 1

    def _on_cmd(self, sample) -> None:
        cmd = decode_or_none(Cmd, sample)
        if isinstance(cmd, CmdStart):
            self.running = True
        elif isinstance(cmd, CmdStop):
            self.stopping.set()

    def status(self, state: str) -> WorldStatus:
        return WorldStatus(state=state, pid=os.getpid(), sim_time=0.0, task_points=0,
                           steps=sum(self.answered.values()), robots=self.ids, physics_steps=0, lag_dropped_s=0.0,
                           wall_s=0.0, effective_speedup=None, cpu_s=node.cpu_seconds(), rss=node.rss_bytes(),
                           robot_steps=[self.answered.get(r, 0) for r in self.ids])

    def loop(self) -> None:
        while not self.stopping.is_set():
            self._status_pub.put(self.status("running" if self.running else "ready").encode())
            self.stopping.wait(0.5)
        self._status_pub.put(self.status("stopped").encode())


def main(argv: list[str] | None = None) -> int:
    p = node.child_parser("pherocom _floor", "a floor process of pherocom bench-swarm --floor")
    p.add_argument("--id", type=int, default=None, help="a robot's id (without it: the stub world)")
    p.add_argument("--incarnation", type=int, default=0)
    args = p.parse_args(argv)
    node.set_parent_death_signal()
    spec = SwarmSpec.from_json(node.load_config(args.config))
    user = WORLD_USER if args.id is None else robot_user(args.id)
    if args.id is not None and spec.emulation.robot_nice > 0:
        try:
            os.nice(spec.emulation.robot_nice)  # as a robot process
        except OSError:
            pass
    session = node.child_session(args, spec, node.credential_file(args, spec, user))
    return node.run_child(session, "pherocom _floor", lambda: _serve(session, args, spec))


def _serve(session, args, spec: SwarmSpec) -> int:
    proc = StubWorld(spec, session) if args.id is None else FloorRobot(spec, args.id, session)
    node.name_process(f"pherocom floor {'world' if args.id is None else f'robot {args.id}'} (run {spec.run})")
    node.stop_on_signals(proc.stopping.set if args.id is None else proc.request_stop, args.parent_pid)
    proc.attach()
    proc.loop() if args.id is None else proc.live()
    time.sleep(0.05)
    return 0


if __name__ == "__main__":
    sys.exit(main())
