"""``pherocom swarm``: a distributed swarm of OS processes over Zenoh, on one host.

::

    pherocom swarm --env E1 --robots 3 --strategies 552 --radius 6 --duration 60 --speedup 20

The launcher opens a Zenoh session in *router* mode listening on ``tcp/127.0.0.1:<free port>``
(multicast scouting off; ``--listen``/``--connect``/``--cfg`` for other networks), writes
``RUN_DIR/config.json``, starts the world server (world/server.py) and one robot process per
robot (deploy/robot.py), each connecting to that endpoint as a Zenoh *client* authenticated by
its own user (deploy/zenoh_auth.py; ``--insecure --child-mode peer`` makes them unauthenticated
peers), waits until every process reports ready, tells the world to start, runs ``--duration``
wall-clock seconds (0: until Ctrl-C or ``pherocom ctl stop``), stops every process, and writes the
run directory. Ctrl-C or SIGTERM: every child ends and the results so
far are written; the exit status is then 130 (SIGINT) or 143 (SIGTERM).

Children run in their own sessions (so a terminal's Ctrl-C reaches only the launcher), ask the
kernel for SIGTERM when the launcher dies (PR_SET_PDEATHSIG) and watch its PID besides; the
launcher reaps every child, escalating SIGTERM -> SIGKILL, so no process of a run outlives it.
numba kernels are compiled (or loaded from the on-disk cache) once by the launcher before any
child starts.

Units: a cell is ``--cell-size`` metres (0.1 m; an e-puck disc is 7.4 cm across), robots drive
at ``--robot-speed`` (0.12 m/s), so a step takes about 1 simulated second; simulated time runs
``--speedup`` times faster than the wall clock. ``duration_s`` in the summary is wall seconds,
``sim_seconds`` the world's simulated time.

Failure injection: ``--kill ROBOT@SECONDS`` (SIGKILL), ``--restart ROBOT@SECONDS`` (stop, then a
new process for the same id, whose disc is where the old one stopped), ``--add N@SECONDS``,
``--pause ROBOT@SECONDS:DURATION`` (SIGSTOP, SIGCONT after DURATION), ``--partition
GROUPS@SECONDS[:DURATION]`` (robots in different groups, e.g. ``0,1/2``, stop hearing each other;
the receiver drops and counts the cut messages, transport.link.Partition), ``--loss-at SPEC@SECONDS``
(every robot's loss model changes), all in wall seconds after the start; and at run time
``pherocom ctl kill|pause|resume|restart|add|loss|partition|heal|status|stop`` (deploy/ctl.py).

Robots on other hosts: ``--remote K`` does not start the last K robot ids; each is taken by a
``pherocom robot --join FILE`` on another host (FILE: a copy of the id's join file, which holds
its zenoh credential, deploy/zenoh_auth.py; the launcher prints the line). Such a robot is a
RemoteProc here: known by its status messages and its liveliness token (deploy/presence.py),
stopped with the run's stop command, *lost* once its token has been gone for ``--remote-timeout``
seconds (and back, *rejoined*, when the same process's token is back), never signalled.
``--remote-hosts H`` splits those ids into H blocks with a join file each
(RUN_DIR/auth/join_host_<k>.json) and prints one ``pherocom host --join FILE`` line per block: that
command runs the whole block on its host (deploy/host.py).

Key space of a run: everything lives under ``pherocom/<run>/``; the one table of its keys (who
sends what to whom, and each payload's codec) is in transport/protocol.py, the key builders and
parsers in transport/keys.py.

How it stays cheap with 36 robot processes on 2 cores (measured, see ``pherocom bench-swarm``):

* Children are forked from a warm fork server (deploy/zygote.py: numpy, numba and every kernel
  loaded once), not started as fresh interpreters: each robot skips seconds of numba set-up, and
  the loaded code stays shared copy-on-write (about 12 MB private memory per robot process).
* Star topology: children are Zenoh clients of the launcher's router. Peers (``--child-mode
  peer``) measured ~50% more CPU per robot-step and fewer steps per second at 36 robots.
* Key filtering: a robot subscribes only to the ViBIT regions its radius covers, so the router
  sends it only messages that may be in range; the receiver decodes a payload only after its
  header passed the range and freshness checks (transport.link).
* ViBIT samples wait in a Zenoh ring channel drained once per cycle (no Python callback per
  message); robots stop decoding the 20 Hz pose broadcast once running (each arrival message
  carries every robot's true cell); the world moves all discs with pymunk's batch API.
* Robot processes run at ``--robot-nice`` 5 so the world (everybody's critical path) and the
  router are not starved; zenoh's shared-memory transport is off (payloads are small, and a
  SIGKILLed process would leave its segment in /dev/shm).

Run directory (``--out``, default ``runs/swarm-<env>-<time>``)
* ``summary.json`` (also ``--json`` on stdout): ``env``, ``robots``, ``duration_s``, ``sim_seconds``,
  ``task_points``, ``per_robot`` [{``id``, ``pid``, ``steps``, ``disseminations``, ``aggregations``,
  ``bytes_sent``, ``bytes_received`` (bytes of aggregated messages), ``bytes_heard`` (all bytes
  delivered before filtering), ``alive``, ...}], ``bytes_per_dissemination``,
  ``bytes_per_aggregation`` (per accepted message), ``bytes_aggregated_per_cycle`` (bytes merged
  per robot FSM cycle), ``dropped`` {``loss``, ``range``, ``stale``, ``malformed``,
  ``foreign``, ``superseded``, ``partition``, ``unauthenticated``}, ``vibit_auth`` (``signed``,
  ``bytes_per_frame`` a signature adds, ``bytes_per_dissemination_unsigned``,
  ``signature_share``), ``ring_full`` per robot, rates and resources; ``metrics`` (world/metrics.py:
  task-points, robot-steps, disseminations, aggregations, cells received, radio drops as
  ``{n, mean, sd, se, per_seed}``, the shape ``pherocom mass --json`` gives them).

  Why two aggregation figures: an accepted message is somebody's dissemination, so per accepted
  message the paper's "about 306 bytes per aggregation" would have to be near its 644 bytes per
  dissemination; its own table says the messages are full-sized (668 cells per accepted message at
  E4/12/552/r_t = 13: 428,963,890 cells / 642,000 aggregations). Per FSM cycle it fits: 0.446
  accepted messages per robot-step (642,000 / (12 x 120,000)) times ~680 bytes is ~303. This is
  our reading; the paper does not define it.
* ``robots.csv`` per-robot counters; ``task_points.csv`` (sim_time, robot_steps, task_points);
  ``cellsteps.npy``/``.csv``; ``heatmaps.npz`` (``heatmaps`` (N, H, W) float32, ``ids``);
  ``trails.npz`` (``trails`` (T, N, 2) metres (x, y), ``sim_time``, ``ids``, ``cell_size``);
  ``world.npz`` (everything tools/plots.py draws); ``world_truth.json``; ``config.json``;
  ``pids.json``; ``logs/`` (each child's output); ``robots/`` (each robot's final status and map);
  ``keys/`` (each robot id's private ViBIT key, mode 0600).
  world/rundir.py writes and reads every one of them (and checks a run directory).

This module is the launcher: it supervises (spawns, waits for readiness, runs the main loop, stops
and reaps every process) and composes units that are tested without a process:

* deploy/swarm_bus.py: the run's zenoh session (the router, what the launcher hears, its commands);
* deploy/swarm_fleet.py: the robot processes (which process holds each id, starting one, a remote one);
* deploy/swarm_ending.py: the run's end (every process stopped, results written, secrets removed);
* deploy/swarm_control.py: one handler per command (faults and ctl), the ctl queries, ``ctl status``;
* deploy/swarm_schedule.py: the event schedule (commands due at wall seconds after the start);
* deploy/swarm_liveness.py: which statuses count, remote robots lost/rejoined, imposters, resyncs;
* deploy/swarm_inbox.py: what the launcher hears (statuses, the world's status, maps, ctl queries);
* deploy/swarm_resources.py: CPU, RSS and USS of the children and the launcher;
* deploy/swarm_results.py: the summary and robots.csv from the statuses (world/rundir.py writes them).

deploy/swarm_cmd.py has the command line and the printed summary, deploy/children.py the process
handles (local, forked, remote) and their reaping; transport/control.py the command vocabulary
(ctl, the failure-injection flags, what ``act`` dispatches on).
"""

from __future__ import annotations

import os
import re
import secrets
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

from pherocom.agent.errors import UsageError
from pherocom.agent.params import MAX_ROBOTS
from pherocom.tools.paths import make_out_dir
from pherocom.transport import node
from pherocom.transport.protocol import CmdStart, RobotStatus, WorldStatus
from pherocom.transport.control import Command
from pherocom.world import rundir
from pherocom.world.specs import SwarmSpec

from . import zenoh_auth
from .children import Child
from .presence import Presence
from .supervisor import Loop, Processes, Signals
from .swarm_bus import RunBus, router_config
from .swarm_control import Control, live_status
from .swarm_ending import end_run
from .swarm_errors import SwarmError
from .swarm_fleet import Fleet, modules
from .swarm_inbox import Inbox
from .swarm_liveness import Liveness, died_starting, not_ready, not_ready_message, progress_line, world_steps
from .swarm_resources import ResourceMeter
from .swarm_schedule import EventSchedule
from .world_keeper import WorldKeeper



@dataclass(frozen=True)
class LaunchOptions:
    """How this launcher runs: not part of the run's spec (no child reads them)."""

    quiet: bool = False  # only the ready line and errors
    viewer: str | None = None  # --viewer SPEC: the rerun bridge (tools/viewer.py)
    plots: bool = True  # PNG pictures in the run directory
    # the launcher's own zenoh session (its children dial the endpoint it listens on)
    mode: str = "router"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    zenoh_cfg: str | None = None
    multicast_scouting: bool = False
    insecure: bool = False  # --insecure: no zenoh authentication nor access control (deploy/zenoh_auth.py)
    keep_secrets: bool = False  # --keep-secrets: auth/ and keys/ stay after the run (else removed)
    tls: bool = False  # --tls: the router on tls/, a CA and certificates made for the run (transport/tls.py)

    @classmethod
    def from_args(cls, a) -> LaunchOptions:
        if a.viewer is not None:
            from pherocom.tools.rerun_log import check_usable

            check_usable(a.viewer)
        return cls(quiet=a.quiet, viewer=a.viewer, plots=not a.no_plots, mode=a.mode or "router",
                   connect=tuple(a.connect), listen=tuple(a.listen), zenoh_cfg=a.cfg,
                   multicast_scouting=a.multicast_scouting, insecure=getattr(a, "insecure", False),
                   keep_secrets=getattr(a, "keep_secrets", False), tls=getattr(a, "tls", False))


def run_swarm(spec: SwarmSpec, launch: LaunchOptions | None = None, log=None) -> dict:
    """Run one swarm from this process and return its summary (the launcher handles SIGINT and
    SIGTERM, so call it from the main thread). SwarmError if it could not run to its end."""
    launcher = Launcher(spec, launch, log)
    summary = launcher.run()
    if summary is None or launcher.error:
        raise SwarmError(launcher.error or "the run did not start")
    return summary


# -- the launcher -------------------------------------------------------------------
class Launcher:
    def __init__(self, spec: SwarmSpec, launch: LaunchOptions | None = None, log=None) -> None:
        self.spec = spec  # as asked; self.config is the run's (config.json)
        self.launch = launch = launch or LaunchOptions()
        self.quiet = launch.quiet
        self._log = log or (lambda m: print(m, file=sys.stderr, flush=True))
        self.fleet = Fleet(self)  # the robot processes (deploy/swarm_fleet.py)
        self.children = self.fleet.children  # robot id -> its current process
        self.procs = Processes(lambda record: rundir.write_pids(self.out, record))  # deploy/supervisor.py
        self.history = self.procs.history  # every process ever started
        self.world: Child | None = None
        self.signals = Signals()  # a second signal: stop without waiting for the children's goodbyes
        self.stop_requested = False
        self.events_done: list[dict] = []
        self.t_start: float | None = None
        self.error: str | None = None
        # the units it composes (deploy/swarm_*.py): each testable without a process
        self.control = Control(self, self.fleet)
        self.events = EventSchedule()
        self.liveness = Liveness()
        self.inbox = Inbox(self.liveness, self.children)
        self.status, self.maps, self.ctlq = self.inbox.status, self.inbox.maps, self.inbox.ctl  # the same objects
        self.presence = Presence(self.children, self.inbox.dropped)  # robot processes' liveliness tokens
        self.meter = ResourceMeter()
        # set by prepare() (the run's identity and directory) and open_zenoh() (its network)
        self.gridmap = None
        self.out: Path | None = None
        self.run_id: str | None = None
        self.remote_ids: list[int] = []
        self.config: SwarmSpec | None = None  # the run's spec as config.json has it
        self.endpoint: str | None = None  # what children here dial
        self.join_endpoint: str | None = None  # what robots of other hosts dial
        self.bus = RunBus(launch)  # the run's zenoh session (deploy/swarm_bus.py), opened by open_zenoh()
        self.viewer = None  # --viewer: the rerun bridge's process
        self.security = zenoh_auth.RunSecurity()  # set by prepare()
        self.keeper = WorldKeeper(self, self.spawn_world)  # a world that dies mid-run is restarted

    @property
    def signal_received(self) -> int | None:
        return self.signals.received

    @property
    def world_status(self) -> WorldStatus | None:
        return self.inbox.world_status

    def log(self, msg: str) -> None:
        if not self.quiet:
            self._log(msg)

    def say(self, msg: str) -> None:
        """Always printed (readiness, errors)."""
        self._log(msg)

    # -- setup -------------------------------------------------------------------
    def prepare(self) -> None:
        spec = self.spec.validate()
        gm = self.gridmap = spec.scenario.gridmap
        n = spec.scenario.robots
        out = Path(spec.out or f"runs/swarm-{gm.name}-{time.strftime('%Y%m%d-%H%M%S')}")
        self.out = out.resolve()
        base = re.sub(r"[^A-Za-z0-9_.-]+", "-", self.out.name).strip("-.")[:40] or "run"
        self.run_id = f"{base}-{secrets.token_hex(3)}"
        node.name_process(f"pherocom swarm (run {self.run_id})")
        # a bad --cfg/--connect/--listen is refused before any file is touched (the real port is taken later)
        router_config(self.launch, list(self.launch.listen) or ["tcp/127.0.0.1:0"])
        zenoh_auth.check_secure(spec, self.launch)  # secure runs: clients of this router only
        make_out_dir(self.out)
        rundir.prepare_swarm_dir(self.out)  # an earlier run's results in the same folder are replaced
        self.fleet.new_robot_ids(n)
        self.remote_ids = list(spec.remote_ids)
        # zenoh users and passwords (0600 files), with --tls the run's certificates
        self.security = sec = zenoh_auth.provision(self.launch, self.run_id, self.out, _run_robot_ids(spec),
                                                   spec.host_blocks, self.say)
        self.config = replace(spec, scenario=spec.scenario.resolved(), run=self.run_id, out=str(self.out),
                              network=replace(spec.network, partition=spec.start_partition),
                              **_vibit_keys_hook(self, spec),  # every robot id's ViBIT key (transport/auth.py)
                              zenoh_auth_dir=str(sec.auth_dir) if sec.secure else None)

    def set_network(self, **changes) -> None:
        """A live change (loss, partition): robots (re)started later begin with it (swarm_liveness resyncs)."""
        self.config = replace(self.config, network=replace(self.config.network, **changes))
        self.write_config()
        self.liveness.live_changes = True

    def tell_world(self, payload: bytes) -> None:
        self.bus.tell_world(payload)

    def tell_robots(self, payload: bytes) -> None:
        self.bus.tell_robots(payload)

    def request_stop(self) -> None:
        self.stop_requested = True

    def robot_id_room(self) -> int:
        return _vibit_key_room(self, MAX_ROBOTS)  # ``ctl add`` brings ids below it

    def write_config(self) -> None:
        rundir.write_config(self.out, self.config.to_json())

    def open_zenoh(self) -> None:
        self.endpoint, self.join_endpoint = self.bus.open(
            self.config, self.security, self.remote_ids, self.inbox, self.presence,
            lambda: {**self.config.to_json(), "taken": self.inbox.taken()})
        self.config = replace(self.config, connect=(self.endpoint,))

    # -- children ----------------------------------------------------------------
    def spawn_world(self, restart: int = 0) -> Child:
        """The world process (``restart`` > 0: resumed from its checkpoint, deploy/world_keeper.py)."""
        name = f"world.{restart}" if restart else "world"
        argv = ["--config", str(rundir.config_path(self.out)), "--parent-pid", str(os.getpid())]
        self.world = self.procs.spawn(name, modules(self.spec)[0], argv + (["--resume"] if restart else []),
                                      rundir.log_path(self.out, name), None, restart)
        return self.world

    def wait_ready(self, timeout: float) -> None:
        """Until every process reported ready (SwarmError: one died, or ``timeout`` passed), a stop or a signal."""
        deadline = time.monotonic() + timeout
        Loop(self.signals, 0.05, lambda _now: None).run(lambda now: self._starting(now > deadline, timeout),
                                                        lambda: self.stop_requested)

    def _starting(self, late: bool, timeout: float) -> bool:
        if died := died_starting(self.world, self.children):
            raise SwarmError(died)
        world_ok, waiting = not_ready(self.world, self.world_status, self.children, self.status)
        if world_ok and not waiting:
            return False
        self._housekeeping()  # ctl answers (status, stop...) while we wait, maybe minutes for remote robots
        if late and not self.stop_requested:
            raise SwarmError(not_ready_message(timeout, world_ok, waiting, self.out))
        return True

    def _housekeeping(self) -> None:
        """Main-thread chores: ctl queries, robots to resynchronise, id claims to refuse."""
        self.control.serve(self.ctlq, self.bus.keys.ctl_reply)
        for rid, payload in self.liveness.orders(self.config.network, self.children, self.say):
            self.bus.tell_robot(rid, payload)

    # -- control (deploy/swarm_control.py) ---------------------------------------------
    def act(self, cmd: Command) -> str:
        """Carry out a command; returns the line for the log and the ctl reply."""
        return self.control.act(cmd)

    def live_status(self) -> dict:
        return {**live_status(self.run_id, self.gridmap.name, self.now(), self.children, self.status, self.world_status,
                              self.world.pid if self.world else None, self.out, self.presence.present),
                "control_dropped": dict(sorted(self.inbox.dropped.items()))}

    def schedule(self, t: float, command: Command) -> None:
        self.events.add(t, command)

    def now(self) -> float:
        return 0.0 if self.t_start is None else time.monotonic() - self.t_start

    # -- main loop ---------------------------------------------------------------
    def run(self) -> dict:
        spec = self.spec
        self.prepare()
        for f in spec.faults:
            self.schedule(f.at, f.command)
        with self.signals:
            return self._run()

    def _run(self) -> dict | None:
        spec = self.spec
        summary = None
        try:
            t0 = time.monotonic()
            self.log("pherocom swarm: compiling / loading kernels ...")
            if spec.emulation.spawn == "fork":
                self.procs.start_forker()
            else:
                from . import zygote  # noqa: F401 - warms the numba disk cache before children start
            self.open_zenoh()
            self.write_config()
            self.viewer = _viewer_hook_start(self)  # --viewer: the rerun bridge (tools/viewer.py)
            self.log(f"pherocom swarm: run {self.run_id}: starting the world and {self.fleet.next_id} robot processes "
                     f"on {self.endpoint} (kernels ready in {time.monotonic() - t0:.1f} s)")
            self.spawn_world()
            for rid in range(self.fleet.next_id):
                if rid in self.remote_ids:
                    self.fleet.add_remote(rid)
                else:
                    self.fleet.spawn_robot(rid)
            for line in [_remote_join_hint(self), *zenoh_auth.host_hint(self)] if self.remote_ids else []:
                self.say(line)
            self.wait_ready(spec.emulation.ready_timeout
                            or 30.0 + 1.5 * self.fleet.next_id + (300.0 if self.remote_ids else 0.0))
            if not self.signal_received and not self.stop_requested:
                self.meter.mark(self.history, self.status)
                if self.remote_ids:
                    self.procs.write_pids()  # now with the remote robots' pids and hosts
                self.say(_ready_line(self, time.monotonic() - t0))
                self.tell_world(CmdStart().encode())
                self.t_start = time.monotonic()
                self.loop()
        except SwarmError as e:
            self.error = str(e)
            self.say(f"pherocom swarm: error: {e}")
        finally:
            summary = self.shutdown()
        return summary

    def loop(self) -> None:
        """Until --duration, the step budget, a stop or a signal (deploy/supervisor.Loop)."""
        loop = Loop(self.signals, 0.05, lambda _now: self.progress(self.now()))
        loop.start_progress(self.t_start)
        loop.run(lambda _now: self._tick(self.now()), lambda: self.stop_requested)

    def _tick(self, now: float) -> bool:
        """One turn of the main loop at ``now`` seconds into the run; False when the run is over."""
        duration, budget = self.spec.duration, self.spec.steps
        if duration and now >= duration:
            return False
        if budget and _all_done(self.children, self.status, self.world_status, budget):
            self.log(f"pherocom swarm: t={now:.1f}s every robot made its {budget} steps")
            return False
        for done in self.events.fire_due(now, self.act):
            self.events_done.append(done)
            self.log(f"pherocom swarm: t={now:.1f}s {done['op']}: {done['result']}")
        self._housekeeping()
        if err := self.keeper.check():  # a dead world is restarted, a few times
            raise SwarmError(err)
        self.liveness.check(self.children, self.say)
        _replace_lost(self)
        return True

    def progress(self, now: float) -> None:
        self.log(progress_line(now, self.world_status, self.children, self.status))

    def shutdown(self) -> dict | None:
        """Stop everything and write the results (deploy/swarm_ending.py); None when nothing ever started."""
        return end_run(self)


def _replace_lost(launcher: Launcher) -> None:
    """Local robots whose process lives but whose liveliness token was gone for --remote-timeout
    (deploy/swarm_liveness.Liveness.absent): lost, as a remote robot would be; killed and started again."""
    t = launcher.spec.network.remote_timeout
    for rid in launcher.liveness.absent(launcher.children, launcher.presence.present, t, time.monotonic()):
        pid = launcher.children[rid].pid
        msg = launcher.control.replace_lost(rid)
        launcher.say(f"pherocom swarm: robot {rid} (pid {pid}) held no liveliness token for {t:g} s while its process "
                     f"lived: counted as lost; {msg}")
        launcher.events_done.append({"t": round(launcher.now(), 3), "op": "robot-lost", "arg": {"robot": rid},
                                     "via": "launcher", "result": msg})


def _ready_line(launcher: Launcher, took: float) -> str:
    c = launcher.children
    return (f"pherocom swarm: ready: run {launcher.run_id}, world pid {launcher.world.pid}, "
            f"{len(c)} robots (pids {' '.join(str(k.pid) for k in c.values())}) "
            f"in {took:.1f} s; connect {launcher.endpoint}; out {launcher.out}")


def _all_done(children: dict, status: dict[int, RobotStatus], world_status: WorldStatus | None, budget: int) -> bool:
    """--steps: every live robot has said it made its steps (it says so once its last step ended in
    the world) and the world's ground truth counted as many step ends for it: a robot's word about
    itself is no proof (a compromised member could say ``done`` at once). A step whose target the
    world refused (a disc pushed off the cell its robot decided from) is no step end but counts
    against the budget, as the robot says (its ``invalid``: a robot can only lie about itself)."""
    live = [rid for rid, c in children.items() if c.alive()]
    truth = world_steps(world_status)
    return bool(live) and all((st := status.get(rid)) is not None and st.state == "done"
                              and truth.get(rid, 0) + int(st.invalid or 0) >= budget for rid in live)


# -- hooks into transport/auth.py (ViBIT frames signed per robot id) --
SPARE_KEY_IDS = 16  # ids beyond --robots and --add that `ctl add` may bring (keys are made up front)


def _run_robot_ids(spec) -> range:
    """Every robot id the run may use: its robots, --add, and as many again but at least
    SPARE_KEY_IDS for ``ctl add`` (keys and zenoh users are made up front)."""
    from pherocom.agent.params import MAX_ROBOTS

    n = spec.robots_total
    return range(min(MAX_ROBOTS, n + max(n, SPARE_KEY_IDS)))


def _vibit_keys_hook(launcher, spec) -> dict:
    """The config entries of the run's ViBIT keys: a key pair for every id the run may use (its
    robots, --add, and as many again but at least SPARE_KEY_IDS for ``ctl add``), made before any
    robot starts, since a robot reads the public keys once; private keys in RUN_DIR/keys (0600)."""
    from pherocom.transport import auth

    if not spec.network.sign_frames:
        if launcher.launch.insecure:
            launcher.say("pherocom swarm: WARNING: --insecure without --sign-frames: no access control vouches a ViBIT "
                         "frame's origin, so any process on the run's network can speak as any robot")
        return dict(auth.INSECURE)
    return auth.provision(launcher.out / rundir.KEYS_DIR, _run_robot_ids(spec))


def _vibit_key_room(launcher, max_robots: int) -> int:
    """Robot ids the run can have: those with a key when frames are signed."""
    keys = launcher.config.vibit_keys
    room = max_robots if keys is None else min(max_robots, len(keys))
    if launcher.security.secure:  # and a zenoh user (deploy/zenoh_auth.py)
        room = min(room, len(launcher.security.robot_ids))
    return room


def _remote_join_hint(launcher) -> str:
    """The line that tells how robots of other hosts join: a join file per remote id (0600) when the
    run is secure, else the command with --connect and --run."""
    if zenoh_auth.write_joins(launcher):
        return zenoh_auth.join_hint(launcher)
    ids = ",".join(map(str, launcher.remote_ids))
    return (f"pherocom swarm: waiting for robots {ids} from other hosts: on each, run `pherocom robot "
            f"--connect {launcher.join_endpoint} --run {launcher.run_id} --id ID`" + _vibit_key_hint(launcher))


def _vibit_key_hint(launcher) -> str:
    if launcher.config.vibit_keys is None:
        return ""
    return (f" with --key FILE, a copy of {launcher.out / rundir.KEYS_DIR}/robot_ID.key (mode 0600; not needed where "
            "that folder is readable)")


# -- hook into tools/ (the viewer bridge; its stop and the pictures: deploy/swarm_ending.py) --
def _viewer_hook_start(launcher):
    """``--viewer SPEC``: start the Zenoh -> rerun bridge as a child process on our endpoint."""
    spec = launcher.launch.viewer
    if not spec:
        return None
    from pherocom.tools.viewer import start_viewer_process

    return start_viewer_process(spec, launcher.run_id, [launcher.endpoint], config=rundir.config_path(launcher.out))
