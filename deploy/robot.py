"""The robot process: one OS process per robot, running the shared model core (agent.robot).

Started by the launcher as ``python -m pherocom.deploy.robot --config RUN_DIR/config.json
--id K``, or by hand on another host with ``--connect ENDPOINT --run NAME --id K``.

What the robot knows and when:

* Its position only from the world server: the ``world/poses`` broadcast (its start cell,
  everybody's true cell) and, after each step, its own ``robot/<id>/arrival`` message.
* Its own clock (deploy.robot_clock.RobotClock): a random reading offset, a rate factor
  ``1 +/- clock_jitter`` and an optional drift, all drawn from the run seed and the robot id.
  Its think time, time-outs and the transport's latency queue run on this clock; simulated
  seconds pass ``speedup`` times faster than wall seconds.

Each FSM cycle (RobotModel.cycle, never re-implemented here): take the due ViBIT messages
(transport.link.Receiver: header, range, freshness and loss checks before any payload is decoded; a
sender heard in a new epoch is forgotten by the model, RobotModel.forget), aggregate, detect,
decide (the cells other robots stand on or head to are ``occupied``), deposit, evaporate,
disseminate (wire-encoded, published on the key of the region of its cell), count the model's
verdicts (Receiver.account: the model is the only judge), then think for ``Emulation.think``, send
the target cell to the world and wait for the world's word that the motion ended (arrived or
blocked; deploy/robot_step.WorldLink: a silent world is waited for, a restarted one is sent the
target again, a step the world says nothing of times out after ``Emulation.step_timeout``). The
step counter is the model's. With a step budget (``--steps N``) it stops once its N-th step
ended: state ``done``, its disc standing, still reporting, until the launcher (which ends the run
when all are done) stops it.

Every setting comes from the run's spec (world/specs.SwarmSpec, read from config.json or the
launcher's config reply); the process has no defaults of its own.

A restarted robot (``--incarnation N``) starts its dissemination counter at ``N << 24`` and sends
epoch N in its frames, so the others do not take its new messages for stale ones. Every frame is
signed with the robot's own key (transport.auth: the run's ``keys/robot_<id>.key``, or ``--key
FILE`` on another host) unless the run is insecure.

Presence: the process holds a liveliness token, ``alive/robot/<id>/<nonce>``, while its session
lives; the launcher learns from its DELETE that the process is gone (deploy/presence.py).

Published (the key table and payload codecs are in transport/protocol.py): ViBIT messages,
``robot/<id>/target``, ``robot/<id>/status`` (twice a wall second and at the end, with
``final``), ``robot/<id>/map`` (the whole map once a wall second, log-quantised),
``robot/<id>/agg`` (the senders and counters it aggregated in a cycle). At the end it also writes ``robots/robot_<id>.json`` and
``robots/heatmap_<id>.npy`` into the run directory when it has one.
"""

from __future__ import annotations

import os
import random
import secrets
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

from pherocom.transport import node
from pherocom.transport.protocol import (
    AggEvent, Cmd, CmdForget, CmdLoss, CmdPartition, CmdStop, PheromoneMap, RobotStatus, Target, decode_or_none,
)
from pherocom.world import rundir

from pherocom.world.specs import SwarmSpec

from .robot_clock import RobotClock
from .robot_options import RobotOptions, id_taken
from .robot_radio import Radio
from .robot_step import WorldLink

COUNTER_EPOCH_BITS = 24
STATUS_MAX_GAP_S = 2.0  # a robot slower than this per step still reports this often
_HOST = socket.gethostname()


def status_gap(period: float, step_s: float, remote_timeout: float) -> float:
    """Wall seconds between two statuses: the run's period (``status_hz``), or one step when steps
    are slower, but at most STATUS_MAX_GAP_S and a third of the remote time-out (so ``ctl status``
    and the launcher's progress line stay current). So a crowded machine, where a step takes seconds, does not pay
    several statuses per step, for every robot and for the launcher that decodes them.

    >>> status_gap(0.5, 0.04, 6.0), status_gap(0.5, 1.0, 6.0), status_gap(0.5, 3.3, 6.0), status_gap(0.5, 3.3, 3.0)
    (0.5, 1.0, 2.0, 1.0)
    """
    return max(period, min(step_s, STATUS_MAX_GAP_S, remote_timeout / 3))


def _receiver(spec: SwarmSpec, rid: int, k_radius: int, rng: random.Random, auth):
    """Robot ``rid``'s receiving side (transport/link.py) as the run's spec says: range, loss and
    latency (on the robot's own draws), radio model, partition (a restarted robot starts inside it)."""
    from pherocom.transport.link import Receiver, parse_partition
    from pherocom.transport.loss import parse_latency, parse_loss

    net, em = spec.network, spec.emulation
    rx = Receiver(rid, spec.scenario.gridmap.free, radius=k_radius, metric=net.metric, cell_size=em.cell_size,
                  loss=parse_loss(net.loss, seed=rng.randrange(1 << 30)),
                  latency=parse_latency(net.latency, seed=rng.randrange(1 << 30)), run=spec.run, auth=auth,
                  radio=spec.radio_model, radio_seed=spec.scenario.seed)
    rx.partition = parse_partition(net.partition)
    return rx


class RobotProcess:
    def __init__(self, spec: SwarmSpec, rid: int, session, incarnation: int = 0, log=print,
                 give_up_s: float = 0.0, key_file=None) -> None:
        from pherocom.transport.keys import Keys
        from pherocom.transport.link import max_step_hz
        from pherocom.transport.wire import encode, qbits_for

        scn, em, net = spec.scenario, spec.emulation, spec.network
        self.spec = spec
        self.id = int(rid)
        self.run_id = spec.run
        self.session = session
        self.log = log
        self.incarnation = int(incarnation)
        self.keys = Keys(self.run_id)
        self.map = scn.gridmap
        self.free = np.ascontiguousarray(self.map.free, dtype=np.bool_)
        self.shape = self.free.shape
        self.params = scn.params
        self.strategy = scn.strategy(self.id)
        self.radius = scn.radius.cells  # None = unlimited
        self.k_radius = scn.radius.kernel(self.shape)
        self.tile = net.tile
        seed = scn.seed
        rng = random.Random(seed * 1_000_003 + self.id * 7919 + self.incarnation * 104_729)
        jitter, drift = em.clock_jitter, em.clock_drift
        self.clock = RobotClock(em.speedup, rate=1.0 + rng.uniform(-jitter, jitter),
                                drift=rng.uniform(-drift, drift), offset=rng.uniform(0.0, 1000.0))
        self.start_delay = rng.uniform(0.0, em.start_delay)
        self.model_seed = seed * 1000 + self.id + 7 * self.incarnation
        self.range_truth = net.range_from == "truth"
        from pherocom.transport.auth import robot_auth

        # (None, None): an unsigned run
        self.signer, auth = robot_auth({"vibit_keys": spec.vibit_keys, "vibit_key_dir": spec.vibit_key_dir}, self.id,
                                       key_file)
        self.rx = _receiver(spec, self.id, self.k_radius, rng, auth)
        self._encode = encode
        self.qbits = net.qbits or qbits_for(self.params.beta)
        self.think_s = em.think
        self.step_timeout_s = em.step_timeout
        self.status_period = 1.0 / em.status_hz
        self.map_period = 1.0 / em.map_hz if em.map_hz else None
        self.model = None
        self.cell: tuple[int, int] | None = None
        self.stop = threading.Event()
        # the world server and the step's conversation with it (deploy/robot_step.py); a robot
        # started by hand on another host has no parent to watch: it ends after give_up_s wall
        # seconds without the world (0 = waits for ever)
        self.link = WorldLink(self.id, self.clock, log, self.stop, em.step_timeout, give_up_s)
        self.world = self.link.view  # every robot's true cell and target, as the world last said
        self.state = "starting"
        self.refused = False  # the launcher told this process its id belongs to another one
        self.nonce = secrets.token_hex(6)  # who this process is, whatever its host's pid space
        self.radio = Radio(session, self.keys, self.id, self.rx, self.clock, self.world.arrays, lambda: self.cell,
                           radius=self.radius, k_radius=self.k_radius, tile=self.tile, shape=self.shape,
                           range_truth=self.range_truth, max_step_hz=max_step_hz(em.think, em.physics_hz))
        self._next_status = 0.0
        self._running_since: float | None = None  # wall clock of the first step (status_gap's step time)
        self._next_map = 0.0
        self._map_steps = -1  # the step of the last map sent

    # -- zenoh -----------------------------------------------------------------------
    def attach(self) -> None:
        import zenoh

        s = self.session
        rid = self.id
        block = zenoh.CongestionControl.BLOCK
        self.radio.attach(zenoh)
        self._poses_sub = s.declare_subscriber(self.keys.poses, self.link.on_poses)
        self._subs = [
            s.declare_subscriber(self.keys.world_status, self.link.on_world_status),
            s.declare_subscriber(self.keys.arrival(rid), self.link.on_arrival),
            s.declare_subscriber(self.keys.cmd_robots, self._on_cmd),
            s.declare_subscriber(self.keys.cmd_robot(rid), self._on_cmd),
        ]
        self._target_pub = s.declare_publisher(self.keys.target(rid), congestion_control=block, express=True)
        self._status_pub = s.declare_publisher(self.keys.status(rid), congestion_control=block)
        self._map_pub = s.declare_publisher(self.keys.map(rid))
        self._agg_pub = s.declare_publisher(self.keys.agg(rid))
        # presence: held while this session lives; the launcher hears its DELETE (deploy/presence.py)
        self._token = s.liveliness().declare_token(self.keys.alive(rid, self.nonce))

    def _on_cmd(self, sample) -> None:
        cmd = decode_or_none(Cmd, sample)
        match cmd:
            case CmdStop(why=why):
                if not cmd.obeyed_by(self.nonce):
                    return  # meant for another process with our id
                if why:  # refused (its id is taken): not a normal end of the run
                    self.log(f"pherocom robot: error: robot {self.id} stopped by the launcher: {why}")
                    self.refused = True
                self.request_stop()
            case CmdLoss() | CmdPartition():
                self.radio.retune(cmd, self.log)
            case CmdForget(sender=sid):
                self.radio.retune(cmd, self.log)
                if self.model is not None:
                    self.model.forget(sid)

    # -- reporting -------------------------------------------------------------------
    def status(self, final: bool = False) -> RobotStatus:
        return robot_status(self, final)

    def _map(self, final: bool = False) -> bytes:
        return PheromoneMap(self.id, self.model.steps, self.model.psi(), final).encode()

    def _report(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now >= self._next_status:
            self._status_pub.put(self.status().encode())
            step_s = (now - self._running_since) / self.model.steps if self._running_since and self.model.steps else 0.0
            self._next_status = now + status_gap(self.status_period, step_s, self.spec.network.remote_timeout)
        if self.map_period and self.model is not None and now >= self._next_map:
            # only while someone listens (a viewer; the launcher: remote robots'), once per step moved
            if self.model.steps != self._map_steps and self._map_pub.matching_status.matching:
                self._map_pub.put(self._map())
                self._map_steps = self.model.steps
            self._next_map = now + self.map_period

    def request_stop(self) -> None:
        self.stop.set()
        self.link.wake()

    # -- the robot's life ------------------------------------------------------------
    def _wait(self, event: threading.Event, wall_seconds: float) -> bool:
        """Wait for ``event`` (or stop) while reporting; True if the event fired."""
        deadline = time.monotonic() + wall_seconds
        while not self.stop.is_set():
            self._report()  # rate-limited; a waiting robot is still heard (ctl status, the progress line)
            left = deadline - time.monotonic()
            if left <= 0:
                return event.is_set()
            if event.wait(min(left, self.status_period)):
                return not self.stop.is_set()
        return False

    def start(self) -> bool:
        """Wait for the world to tell us where we are; build the model; True when ready."""
        from pherocom.agent.robot import RobotModel

        self.state = "waiting-world"
        while not self.world.known(self.id) and not self.stop.is_set() and not self.link.gone():
            self.link.pose_event.wait(0.5)
            self.link.pose_event.clear()
            if not self.world.known(self.id):
                self._status_pub.put(self.status().encode())
        if self.stop.is_set():
            return False
        self.cell = self.world.cell(self.id)
        self.model = RobotModel(self.id, self.free, self.map.rooms, self.params, self.strategy, radius=self.radius,
                                cell=self.cell, seed=self.model_seed, vibit=self.spec.vibit)
        self.model.counter = self.incarnation << COUNTER_EPOCH_BITS
        self.radio.subscribe(self.model.cell)
        self.state = "ready"
        self._report(force=True)
        return True

    def cycle(self) -> None:
        m = self.model
        cell = m.cell
        self.cell = cell
        self.radio.drain()
        msgs = self.rx.ready(self.clock.now())
        for s in self.rx.take_new_epochs():  # restarted: its counter may have begun again
            m.forget(s)
        target, msg = m.cycle(msgs, self.world.occupied(self.shape, self.id))
        accepted: list[tuple[int, int]] = []
        self.rx.account(m.verdicts, accepted)
        if msg is not None:
            buf = self._encode(msg, self.free, self.run_id, qbits=self.qbits, epoch=self.incarnation,
                               signer=self.signer)
            self.radio.publisher(msg.cell).put(buf)
            self.rx.counters.sent(len(buf))
        lost = self.rx.take_radio_lost() if self.rx.radio is not None else []
        if (accepted or lost) and self._agg_pub.matching_status.matching:  # for viewers: none, no put (1.6 us)
            self._agg_pub.put(AggEvent(self.id, m.steps, accepted, sorted(set(lost))).encode())
        if self.think_s > 0:
            self.stop.wait(self.clock.wall(self.think_s))
        self._move(target)

    def _move(self, target: tuple[int, int]) -> None:
        """Send the step's target to the world and wait until the step ended (deploy/robot_step.py)."""
        m = self.model
        order = lambda k: Target(k, target[0], target[1], self.incarnation).encode()  # noqa: E731
        cell = self.link.step(order, self._target_pub.put, self._wait, self._set_state, m.steps, m.cell)
        if cell is None:
            return
        self.state = "running"
        old = m.cell
        m.move(cell)
        self.cell = m.cell
        if old != m.cell:
            self.radio.subscribe(m.cell)
        self._report()

    def _set_state(self, state: str) -> None:
        self.state = state

    def live(self) -> None:
        if not self.start():
            return
        self.state = "ready"
        while not self.link.running and not self.stop.is_set() and not self.link.gone():
            self.link.pose_event.clear()
            self._wait(self.link.pose_event, 0.5)
        if self.stop.is_set():
            return
        self.state = "running"
        # From now on the arrival messages tell us every robot's true cell once per step; the
        # 20 Hz pose broadcast is for viewers, so stop paying for decoding it.
        self._poses_sub.undeclare()
        self.stop.wait(self.clock.wall(self.start_delay))
        self._running_since = time.monotonic()
        while not self.stop.is_set() and not _budget_spent(self.model.steps, self.spec.steps):
            self.cycle()
        _stand_done(self)

    def finish(self, out: Path | None) -> None:
        self.state = "stopped"
        st = self.status(final=True)
        try:
            self._status_pub.put(st.encode())
            if self.model is not None:
                self._map_pub.put(self._map(final=True))
        except Exception:  # noqa: BLE001 - the session may be gone already
            pass
        if out is not None:
            rundir.write_robot_final(out, self.id, st.as_dict(), self.model.psi() if self.model is not None else None)


def robot_status(rp: RobotProcess, final: bool = False) -> RobotStatus:
    """A robot process's state and counters, as it reports them."""
    m = rp.model
    return RobotStatus(
        id=rp.id, pid=os.getpid(), incarnation=rp.incarnation, state=rp.state,
        final=final, steps=m.steps if m else 0, cell=list(m.cell) if m else None,
        strategy=int(rp.strategy), counters=rp.rx.counters.as_dict(),
        heard=rp.radio.heard, bytes_heard=rp.radio.bytes_heard, pending=rp.rx.pending,
        blocked=rp.link.blocked, invalid=rp.link.invalid, step_timeouts=rp.link.step_timeouts,
        world_waits=rp.link.world_waits, clock=rp.clock.now(), clock_rate=rp.clock.current_rate(),
        subscriptions=len(rp.radio.subs), qbits=rp.qbits, ring_full=rp.radio.ring_full,
        cpu_s=node.cpu_seconds(), rss=node.rss_bytes(), time=time.time(), host=_HOST,
        nonce=rp.nonce,
    )


def _budget_spent(steps: int, budget: int | None) -> bool:
    return budget is not None and steps >= budget


def _stand_done(robot: RobotProcess) -> None:
    """--steps reached (not stopped): stand still (the disc stays), still heard, until stopped."""
    if robot.stop.is_set():
        return
    robot.state = "done"
    robot._report(force=True)
    while not robot.stop.is_set():
        robot._wait(robot.stop, 1.0)


def main(argv: list[str] | None = None) -> int:
    return run(RobotOptions.parse(argv))


def run(opts: RobotOptions) -> int:
    """The robot process: ``pherocom _robot`` (the launcher's or a host's child) or ``pherocom robot``."""
    if opts.config or opts.parent_pid:  # a robot started by hand (nohup, ssh) must outlive its shell
        node.set_parent_death_signal()
    spec = SwarmSpec.from_json(node.load_config(opts.config)) if opts.config else None
    if spec is None and not opts.run:
        print("pherocom _robot: error: need --config FILE or --run NAME", file=sys.stderr)
        return 2
    # Robots yield the CPU to the world server and the router: on a shared machine the world's
    # physics is everybody's critical path (each step waits for it), as reality never waits.
    nice = spec.emulation.robot_nice if spec else 0  # a robot started by hand keeps its host's priority
    if nice > 0:
        try:
            os.nice(nice)
        except OSError:
            pass
    try:
        from pherocom.transport.acl import robot_user

        auth = node.credential_file(opts, spec, robot_user(opts.id))  # the run's zenoh user robot-<id>
        session = node.child_session(opts, spec, auth)
    except Exception as e:  # noqa: BLE001 - a bad endpoint or zenoh config: one line
        from pherocom.transport.zconf import zenoh_message

        why = "" if auth else " (a secure run refuses a robot without its credentials: give --join FILE)"
        print(f"pherocom robot: error: cannot open the zenoh session: {zenoh_message(e)}{why}", file=sys.stderr)
        return 2
    return node.run_child(session, f"pherocom _robot {opts.id}", lambda: _live(session, opts, spec))


def _live(session, opts: RobotOptions, spec: SwarmSpec | None) -> int:
    """The robot's life on its open session (started by hand: the run's spec from the launcher first)."""
    from pherocom.transport.auth import AuthError
    from pherocom.transport.node import run_maybe_profiled

    out = Path(spec.out) if spec and spec.out else None
    give_up = 0.0
    if spec is None:  # started by hand, maybe on another host: the launcher's paths mean nothing here
        spec, why = _remote_spec(session, opts)
        if spec is None:
            print(f"pherocom robot: error: {why}", file=sys.stderr)
            return 2
        out = Path(opts.out) if opts.out else None
        give_up = max(0.0, opts.give_up)
    node.name_process(f"pherocom robot {opts.id} (run {spec.run})")
    try:
        robot = RobotProcess(spec, opts.id, session, opts.incarnation,
                             log=lambda msg: print(msg, file=sys.stderr, flush=True), give_up_s=give_up,
                             key_file=opts.key)
    except AuthError as e:
        print(f"pherocom robot: error: {e}", file=sys.stderr)
        return 2
    node.stop_on_signals(robot.request_stop, opts.parent_pid)
    robot.attach()
    run_maybe_profiled(robot.live, f"robot_{opts.id}")
    robot.finish(out)
    code = 2 if robot.refused else 0
    time.sleep(0.05)
    return code


def _remote_spec(session, opts: RobotOptions) -> tuple[SwarmSpec | None, str]:
    """A robot started by hand: the run's spec from the launcher, or why it cannot join (no launcher,
    not one of the run's --remote ids, its id taken); checked before anything is sent, so a second
    claimant does not disturb the first."""
    from pherocom.transport.node import fetch_config

    try:
        cfg = fetch_config(session, opts.run)
    except ValueError as e:
        return None, f"{e} (check --connect and --run)"
    spec = SwarmSpec.from_json(cfg)
    remote = spec.remote_ids
    if opts.id not in remote:
        return None, (f"run {opts.run} does not wait for robot {opts.id} from another host "
                      f"(its --remote ids: {', '.join(map(str, remote)) or 'none'})")
    taken = id_taken(cfg, opts.run, (opts.id,))  # the config reply's, not the spec's
    return (None, taken) if taken else (spec, "")


if __name__ == "__main__":
    sys.exit(main())
