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
RemoteProc here: known by its status messages only, stopped with the run's stop command, *lost*
after ``--remote-timeout`` seconds of silence (and back, *rejoined*, when the same process is
heard again), never signalled.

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
  ``signature_share``), ``ring_full`` per robot, rates and resources.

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

This module is the launcher; deploy/swarm_cmd.py has the command line and the printed summary,
deploy/children.py the process handles (local, forked, remote); transport/control.py the command
vocabulary (ctl, the failure-injection flags, what ``act`` dispatches on).
"""

from __future__ import annotations

import json
import os
import queue
import re
import secrets
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pherocom.agent.errors import UsageError
from pherocom.tools.paths import make_out_dir
from pherocom.transport import node
from pherocom.transport.keys import parse_ctl_key, parse_robot_key
from pherocom.transport.protocol import (
    CmdAdd, CmdLoss, CmdPartition, CmdStart, CmdStop, PheromoneMap, ProtocolError, RobotStatus, WorldStatus,
)
from pherocom.transport.control import Command
from pherocom.world import rundir
from pherocom.world.specs import SwarmSpec

from . import zenoh_auth
from .children import Child, Forker, RemoteProc, _tail

SIGNAL_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}


class SwarmError(RuntimeError):
    """The run could not go on (a child failed to start, the world died...)."""


@dataclass(order=True)
class Event:
    t: float
    seq: int  # equal times: in the order scheduled
    command: Command = field(compare=False)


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

    @classmethod
    def from_args(cls, a) -> LaunchOptions:
        if a.viewer is not None:
            from pherocom.tools.rerun_log import check_usable

            check_usable(a.viewer)
        return cls(quiet=a.quiet, viewer=a.viewer, plots=not a.no_plots, mode=a.mode or "router",
                   connect=tuple(a.connect), listen=tuple(a.listen), zenoh_cfg=a.cfg,
                   multicast_scouting=a.multicast_scouting, insecure=getattr(a, "insecure", False))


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
        self.children: dict[int, Child] = {}  # robot id -> its current process
        self.history: list[Child] = []  # every process ever started
        self.world: Child | None = None
        self.status: dict[int, dict] = {}  # robot id -> last status (this incarnation)
        self.previous: dict[int, list[dict]] = {}  # robot id -> final statuses of older incarnations
        self.maps: dict[int, bytes] = {}
        self.world_status: dict = {}
        self.ctlq: queue.Queue = queue.Queue()
        self._imposters: queue.Queue = queue.Queue()  # second processes claiming a remote robot's id
        self._resync: queue.Queue = queue.Queue()  # robots to tell the current loss and partition
        self._live_changes = False  # loss or partition changed during the run
        self._resynced: set = set()
        self.signal_received: int | None = None
        self.stop_requested = False
        self.events_done: list[dict] = []
        self.session = None
        self.t_start: float | None = None
        self.t_end: float | None = None
        self.alive_at_end: dict[int, bool] = {}
        self.resources: dict = {}
        self.next_id = 0
        self.error: str | None = None
        self._forker: Forker | None = None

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
        self._zenoh_config(list(self.launch.listen) or ["tcp/127.0.0.1:0"])
        zenoh_auth.check_secure(spec, self.launch)  # secure runs: clients of this router only
        make_out_dir(self.out)
        rundir.prepare_swarm_dir(self.out)  # an earlier run's results in the same folder are replaced
        self.next_id = n
        self.remote_ids = list(spec.remote_ids)
        self.config = replace(spec, scenario=spec.scenario.resolved(), run=self.run_id, out=str(self.out),
                              network=replace(spec.network, partition=spec.start_partition),
                              **_vibit_keys_hook(self, spec),  # every robot id's ViBIT key (transport/auth.py)
                              **zenoh_auth.provision(self, self.out, _run_robot_ids(spec)))  # zenoh users (0600)

    def _set_network(self, **changes) -> None:
        """A live change (loss, partition): robots (re)started later begin with it."""
        self.config = replace(self.config, network=replace(self.config.network, **changes))
        self.write_config()

    def write_config(self) -> None:
        rundir.write_config(self.out, self.config.to_json())

    def _zenoh_config(self, listen: list[str]):
        from pherocom.transport.zconf import zenoh_config

        z = self.launch
        try:
            return zenoh_config(z.mode, list(z.connect), listen, z.zenoh_cfg, z.multicast_scouting)
        except ValueError as e:
            raise UsageError(str(e)) from None

    def open_zenoh(self) -> None:
        import zenoh

        from pherocom.transport.keys import Keys
        from pherocom.transport.zconf import free_tcp_port, loopback_endpoint

        listen = list(self.launch.listen) or [loopback_endpoint(free_tcp_port())]
        conf = self._zenoh_config(listen)
        users_fd = zenoh_auth.secure_router(self, conf)  # usrpwd + access_control (transport/acl.py)
        try:
            self.session = zenoh.open(conf)
        except Exception as e:  # noqa: BLE001 - zenoh.ZError: e.g. the port is taken
            from pherocom.transport.zconf import zenoh_message

            raise SwarmError(f"cannot open the zenoh session on {', '.join(listen)}: {zenoh_message(e)}") from None
        finally:
            zenoh_auth.close_dictionary(users_fd)  # zenoh read it at open
        ep = listen[0]
        self.endpoint = re.sub(r"^(tcp|udp)/(0\.0\.0\.0|\[::\])", r"\1/127.0.0.1", ep)
        # what other hosts dial: the address as listened on (a wildcard means "this host's address")
        self.join_endpoint = re.sub(r"^(tcp|udp)/(0\.0\.0\.0|\[::\])", r"\1/<this host's address>", ep)
        self.config = replace(self.config, connect=(self.endpoint,))
        self.keys = Keys(self.run_id)
        s = self.session
        self._zsubs = [
            s.declare_subscriber(self.keys.status_all, self._on_status),
            s.declare_subscriber(self.keys.world_status, self._on_world_status),
            s.declare_subscriber(self.keys.robots_all("map"), self._on_map),
        ]
        self._zq = [
            s.declare_queryable(self.keys.config, self._on_config_query),
            s.declare_queryable(self.keys.ctl, lambda q: self.ctlq.put(q)),
        ]
        block = zenoh.CongestionControl.BLOCK
        self._cmd_world = s.declare_publisher(self.keys.cmd_world, congestion_control=block)
        self._cmd_robots = s.declare_publisher(self.keys.cmd_robots, congestion_control=block)

    def _on_status(self, sample) -> None:
        try:
            d = RobotStatus.decode(sample.payload.to_bytes()).as_dict()
        except ProtocolError:
            return
        rid = d["id"]
        cur = self.children.get(rid)
        if cur is None:
            return
        if cur.remote:
            if cur.proc.seen(d):
                self.status[rid] = d
            elif d.get("nonce") and not d.get("final") and d.get("state") != "stopped":
                self._imposters.put((rid, d["nonce"], d.get("pid"), d.get("host")))  # main thread stops it
                return
        elif d.get("pid") == cur.pid:
            self.status[rid] = d
        else:
            return
        if d.get("state") == "ready" and self._live_changes and (rid, d.get("nonce")) not in self._resynced:
            self._resynced.add((rid, d.get("nonce")))  # once per process: it may have read an old config
            self._resync.put(rid)

    def _on_world_status(self, sample) -> None:
        try:
            self.world_status = WorldStatus.decode(sample.payload.to_bytes()).as_dict()
        except ProtocolError:
            pass

    def _on_map(self, sample) -> None:
        try:
            rid = parse_robot_key(str(sample.key_expr)).robot_id
        except ValueError:
            return
        self.maps[rid] = sample.payload.to_bytes()

    def _on_config_query(self, q) -> None:
        # remote ids a process already holds (ids are single-use: a lost process may come back)
        taken = {str(rid): {"pid": c.proc.pid, "host": c.proc.host} for rid, c in list(self.children.items())
                 if c.remote and c.proc.joined}
        with q:
            q.reply(self.keys.config, json.dumps({**self.config.to_json(), "taken": taken}))

    # -- children ----------------------------------------------------------------
    def _spawn(self, name: str, module: str, extra: list[str], rid: int | None, incarnation: int = 0) -> Child:
        log = rundir.log_path(self.out, name)
        argv = ["--config", str(rundir.config_path(self.out)), "--parent-pid", str(os.getpid())] + extra
        if self.spec.emulation.spawn == "fork":
            p = self._forker.spawn(module, argv, log)
        else:
            env = dict(os.environ)
            env.setdefault("PYTHONUNBUFFERED", "1")
            with open(log, "ab") as f:
                p = subprocess.Popen([sys.executable, "-m", module] + argv, stdin=subprocess.DEVNULL, stdout=f,
                                     stderr=subprocess.STDOUT, start_new_session=True, env=env, close_fds=True)
        c = Child(name, rid, p, log, incarnation)
        self.history.append(c)
        self._write_pids()
        return c

    def _write_pids(self) -> None:
        pids = {"launcher": os.getpid(), "children": [{"name": c.name, "pid": c.pid} for c in self.history if not c.remote],
                "remote": [{"name": c.name, "pid": c.pid, "host": c.proc.host} for c in self.history if c.remote],
                "helpers": self._forker.helper_pids() if self._forker else []}
        try:
            rundir.write_pids(self.out, pids)
        except OSError:
            pass

    def spawn_world(self) -> None:
        self.world = self._spawn("world", "pherocom.world.server", [], None)

    def spawn_robot(self, rid: int, incarnation: int = 0) -> Child:
        c = self._spawn(f"robot_{rid}" + (f".{incarnation}" if incarnation else ""), "pherocom.deploy.robot",
                        ["--id", str(rid), "--incarnation", str(incarnation)], rid, incarnation)
        self.children[rid] = c
        self.status.pop(rid, None)
        return c

    def add_remote(self, rid: int) -> Child:
        """A robot id that a process on another host will take (``pherocom robot``)."""
        stop = lambda: self.session.put(self.keys.cmd_robot(rid), CmdStop().encode())  # noqa: E731
        c = Child(f"robot_{rid}", rid, RemoteProc(rid, stop, self.spec.network.remote_timeout),
                  rundir.log_path(self.out, f"robot_{rid}"))
        self.history.append(c)
        self.children[rid] = c
        self.status.pop(rid, None)
        self._write_pids()
        return c

    def wait_ready(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while True:
            if self.signal_received:
                return
            if not self.world.alive():
                raise SwarmError(f"the world server exited with status {self.world.proc.returncode} while starting: "
                                 f"{_tail(self.world.log)}")
            for rid, c in self.children.items():
                if not c.alive():
                    raise SwarmError(f"robot {rid} (pid {c.pid}) exited with status {c.proc.returncode} while "
                                     f"starting: {_tail(c.log)}")
            world_ok = self.world_status.get("state") in ("ready", "running") and self.world_status.get("pid") == self.world.pid
            waiting = [rid for rid in self.children if self.status.get(rid, {}).get("state") not in ("ready", "running")]
            if world_ok and not waiting:
                return
            self._housekeeping()  # ctl answers (status, stop...) while we wait, maybe minutes for remote robots
            if self.stop_requested:
                return
            if time.monotonic() > deadline:
                who = ([] if world_ok else ["the world server"]) + [f"robot {r}" for r in waiting[:8]]
                more = f" and {len(waiting) - 8} more" if len(waiting) > 8 else ""
                raise SwarmError(f"not ready after {timeout:g} s: {', '.join(who)}{more} (see {self.out / 'logs'})")
            time.sleep(0.05)

    def _housekeeping(self) -> None:
        """Main-thread chores: ctl queries, robots to resynchronise, id claims to refuse."""
        self._handle_ctl()
        while not self._resync.empty():
            rid = self._resync.get_nowait()
            key = self.keys.cmd_robot(rid)
            self.session.put(key, CmdLoss(self.config.network.loss).encode())
            self.session.put(key, CmdPartition(self.config.network.partition).encode())
        while not self._imposters.empty():
            rid, nonce, pid, host = self._imposters.get_nowait()
            c = self.children.get(rid)
            self.say(f"pherocom swarm: robot {rid} claimed again by pid {pid} on {host or '?'}; told to stop "
                     f"(the id belongs to pid {c.pid if c else '?'})")
            self.session.put(self.keys.cmd_robot(rid), CmdStop(
                nonce, f"robot id {rid} is taken by another process").encode())

    # -- actions (scheduled faults and ctl): one handler per transport.control op --------
    def act(self, cmd: Command) -> str:
        """Carry out a command; returns the line for the log and the ctl reply."""
        handler = {"kill": self._kill, "pause": self._pause_or_resume, "resume": self._pause_or_resume,
                   "restart": self._restart,
                   "add": self._add, "loss": self._loss, "partition": self._partition, "stop": self._stop}.get(cmd.op)
        if handler is None:
            raise UsageError(f"unknown action {cmd.op!r}")
        return handler(cmd)

    def _local(self, cmd: Command) -> Child:
        """The robot a signal is for; only a robot of this host can be signalled."""
        c = self._robot(cmd.robot)
        if c.remote:
            raise UsageError(f"{cmd.op}: robot {cmd.robot} runs on another host (pid {c.pid} on {c.proc.host or '?'}); "
                             "only its own host can signal it")
        return c

    def _kill(self, cmd: Command) -> str:
        c = self._local(cmd)
        if not c.alive():
            return f"robot {cmd.robot} is already dead"
        c.killed = "kill"
        c.signal(signal.SIGCONT)
        c.signal(signal.SIGKILL)
        c.proc.wait()
        return f"robot {cmd.robot} (pid {c.pid}) killed"

    def _pause_or_resume(self, cmd: Command) -> str:
        c = self._local(cmd)
        if not c.alive():
            return f"robot {cmd.robot} is dead"
        c.paused = cmd.op == "pause"
        c.signal(signal.SIGSTOP if c.paused else signal.SIGCONT)
        if not c.paused:
            return f"robot {cmd.robot} (pid {c.pid}) resumed"
        if cmd.seconds:
            self.schedule(self.now() + cmd.seconds, Command("resume", robot=cmd.robot))
        return f"robot {cmd.robot} (pid {c.pid}) paused" + (f" for {cmd.seconds:g} s" if cmd.seconds else "")

    def _restart(self, cmd: Command) -> str:
        rid = cmd.robot
        c = self._local(cmd)
        if c.alive():
            c.killed = "restart"
            c.signal(signal.SIGCONT)
            c.signal(signal.SIGTERM)
            try:
                c.proc.wait(3.0)
            except subprocess.TimeoutExpired:
                c.signal(signal.SIGKILL)
                c.proc.wait()
        last = self._final_status(rid, c)
        if last:
            self.previous.setdefault(rid, []).append(last)
        n = self.spawn_robot(rid, c.incarnation + 1)
        return f"robot {rid} restarted (pid {c.pid} -> {n.pid})"

    def _add(self, cmd: Command) -> str:
        from pherocom.agent.params import MAX_ROBOTS

        room = _vibit_key_room(self, MAX_ROBOTS) - self.next_id
        if not 1 <= cmd.n <= room:
            raise UsageError(f"add: N must be in 1..{room} (a run has at most {MAX_ROBOTS} robot ids), got {cmd.n}")
        ids = list(range(self.next_id, self.next_id + cmd.n))
        self.next_id += cmd.n
        self._cmd_world.put(CmdAdd(ids).encode())
        time.sleep(0.05)  # the world places the discs before the robots look for them
        pids = [self.spawn_robot(r).pid for r in ids]
        return f"robots {ids} added (pids {pids})"

    def _loss(self, cmd: Command) -> str:
        self._set_network(loss=cmd.spec)
        self._cmd_robots.put(CmdLoss(cmd.spec).encode())
        self._live_changes = True
        return f"loss now {cmd.spec or 'none'!r}"

    def _partition(self, cmd: Command) -> str:
        self._set_network(partition=cmd.spec)
        self._cmd_robots.put(CmdPartition(cmd.spec).encode())
        self._live_changes = True
        if cmd.seconds is not None:  # a scheduled partition heals itself
            self.schedule(self.now() + cmd.seconds, Command("partition", spec=""))
        return f"partition {cmd.spec}" if cmd.spec else "partition healed"

    def _stop(self, cmd: Command) -> str:
        self.stop_requested = True
        return "stopping"

    def _robot(self, rid: int) -> Child:
        c = self.children.get(int(rid))
        if c is None:
            ids = sorted(self.children)
            raise UsageError(f"robot {rid} out of range: this run has robots {ids[0]}..{ids[-1]}" if ids else "no robots")
        return c

    def schedule(self, t: float, command: Command) -> None:
        self._seq += 1
        self.events.append(Event(t, self._seq, command))
        self.events.sort()

    def now(self) -> float:
        return 0.0 if self.t_start is None else time.monotonic() - self.t_start

    def _handle_ctl(self) -> None:
        while True:
            try:
                q = self.ctlq.get_nowait()
            except queue.Empty:
                return
            with q:
                cmd = parse_ctl_key(str(q.key_expr))[1]  # the queryable is on ctl/**: always one
                try:
                    args = json.loads(q.payload.to_bytes() or b"{}") if q.payload is not None else {}
                    command = Command.from_payload(cmd, args)
                    if cmd == "status":
                        reply = {"ok": True, **self.live_status()}
                    else:
                        if cmd == "partition":  # command-line ones may name robots --add brings later; ctl's not
                            command.check_robots(self.next_id)
                        msg = self.act(command)
                        self.events_done.append({"t": round(self.now(), 3), "op": cmd, "arg": command.payload(),
                                                 "via": "ctl", "result": msg})
                        self.log(f"pherocom swarm: ctl {cmd}: {msg}")
                        reply = {"ok": True, "message": msg}
                except (UsageError, ValueError, KeyError, TypeError, OverflowError) as e:
                    reply = {"ok": False, "error": str(e) or type(e).__name__}
                except Exception as e:  # noqa: BLE001 - a control command must never end the run
                    self.log(f"pherocom swarm: ctl {cmd} failed: {type(e).__name__}: {e}")
                    reply = {"ok": False, "error": f"{cmd} failed: {type(e).__name__}: {e}"}
                q.reply(self.keys.ctl_reply(cmd), json.dumps(reply))

    def live_status(self) -> dict:
        robots = []
        for rid in sorted(self.children):
            c = self.children[rid]
            st = self.status.get(rid, {})
            state = st.get("state") or ("not joined" if c.remote and not c.proc.joined else None)
            robots.append({"id": rid, "pid": c.pid, "alive": c.alive(), "paused": c.paused, "state": state,
                           "remote": c.remote, "host": c.proc.host if c.remote else None,
                           "steps": st.get("steps", 0), "cell": st.get("cell"),
                           "aggregations": st.get("counters", {}).get("aggregations", 0)})
        ws = self.world_status
        return {"run": self.run_id, "env": self.gridmap.name, "elapsed_s": round(self.now(), 3),
                "sim_seconds": ws.get("sim_time"), "task_points": ws.get("task_points"),
                "world_pid": self.world.pid if self.world else None, "robots": robots, "run_dir": str(self.out)}

    # -- main loop ---------------------------------------------------------------
    def run(self) -> dict:
        spec = self.spec
        self.events: list[Event] = []
        self._seq = 0
        self.prepare()
        for f in spec.faults:
            self.schedule(f.at, f.command)
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        summary = None
        try:
            t0 = time.monotonic()
            self.log("pherocom swarm: compiling / loading kernels ...")
            if spec.emulation.spawn == "fork":
                self._forker = Forker()
            else:
                from . import zygote  # noqa: F401 - warms the numba disk cache before children start
            self.open_zenoh()
            self.write_config()
            self._viewer = _viewer_hook_start(self)  # --viewer: the rerun bridge (tools/viewer.py)
            self.log(f"pherocom swarm: run {self.run_id}: starting the world and {self.next_id} robot processes "
                     f"on {self.endpoint} (kernels ready in {time.monotonic() - t0:.1f} s)")
            self.spawn_world()
            for rid in range(self.next_id):
                if rid in self.remote_ids:
                    self.add_remote(rid)
                else:
                    self.spawn_robot(rid)
            if self.remote_ids and zenoh_auth.write_joins(self):  # a join file per remote id (0600)
                self.say(zenoh_auth.join_hint(self))
            elif self.remote_ids:
                ids = ",".join(map(str, self.remote_ids))
                self.say(f"pherocom swarm: waiting for robots {ids} from other hosts: on each, run `pherocom robot "
                         f"--connect {self.join_endpoint} --run {self.run_id} --id ID`" + _vibit_key_hint(self))
            self.wait_ready(spec.emulation.ready_timeout
                            or 30.0 + 1.5 * self.next_id + (300.0 if self.remote_ids else 0.0))
            if not self.signal_received and not self.stop_requested:
                self._cpu_mark()
                if self.remote_ids:
                    self._write_pids()  # now with the remote robots' pids and hosts
                self.say(f"pherocom swarm: ready: run {self.run_id}, world pid {self.world.pid}, "
                         f"{len(self.children)} robots (pids {' '.join(str(c.pid) for c in self.children.values())}) "
                         f"in {time.monotonic() - t0:.1f} s; connect {self.endpoint}; out {self.out}")
                self._cmd_world.put(CmdStart().encode())
                self.t_start = time.monotonic()
                self.loop()
        except SwarmError as e:
            self.error = str(e)
            self.say(f"pherocom swarm: error: {e}")
        finally:
            try:
                summary = self.shutdown()
            finally:
                for s, h in old.items():
                    signal.signal(s, h)
        return summary

    def _on_signal(self, signum, _frame) -> None:
        if self.signal_received:  # a second one: hurry
            self._hurry = True
        self.signal_received = signum

    def _cpu(self, c: Child) -> tuple[float | None, int | None, int | None]:
        """CPU seconds, RSS and USS of a process: from /proc here, from its status when remote."""
        if c.remote:
            st = self.status.get(c.rid, {}) if c.alive() else {}
            return st.get("cpu_s"), st.get("rss"), None
        return node.cpu_seconds(c.pid), node.rss_bytes(c.pid), node.uss_bytes(c.pid)

    def _cpu_mark(self) -> None:
        for c in self.history:
            c.cpu_ready = self._cpu(c)[0]
        self._launcher_cpu_ready = node.cpu_seconds()

    def loop(self) -> None:
        duration = self.spec.duration
        next_progress = 5.0
        while not self.signal_received and not self.stop_requested:
            now = self.now()
            if duration and now >= duration:
                break
            while self.events and self.events[0].t <= now:
                c = self.events.pop(0).command
                try:
                    msg = self.act(c)
                except UsageError as err:
                    msg = f"skipped: {err}"
                self.events_done.append({"t": round(now, 3), "op": c.op, "arg": c.arg, "via": "cli", "result": msg})
                self.log(f"pherocom swarm: t={now:.1f}s {c.op}: {msg}")
            self._housekeeping()
            if err := _world_keeper_hook(self):  # a dead world is restarted, a few times (deploy/world_keeper.py)
                raise SwarmError(err)
            for rid, c in self.children.items():
                if c.killed == "lost" and (c.alive() or c.proc.returncode == 0):  # heard again: the same process
                    c.killed = None
                    self.say(f"pherocom swarm: robot {rid} (pid {c.pid} on {c.proc.host or '?'}) is heard again "
                             f"after {c.proc.silent_s:.1f} s lost in all: rejoined")
                    if self._live_changes:  # it may have missed loss/partition commands meanwhile
                        self._resync.put(rid)
                if c.killed is None and not c.alive() and c.remote:
                    c.killed = "lost" if c.proc.lost else "ended"
                    self.say(f"pherocom swarm: robot {rid} (pid {c.pid} on {c.proc.host or '?'}) "
                             + ("sent no status for " f"{c.proc.lost_after:g} s: counted as lost"
                                if c.killed == "lost" else "ended on its own"))
                if c.killed is None and not c.alive():
                    c.killed = f"exited ({c.proc.returncode})"
                    self.say(f"pherocom swarm: robot {rid} (pid {c.pid}) exited with status {c.proc.returncode}: "
                             f"{_tail(c.log, 2)}")
            if now >= next_progress:
                self.progress(now)
                next_progress = now + 5.0
            time.sleep(0.05)

    def progress(self, now: float) -> None:
        ws = self.world_status
        steps = [self.status.get(r, {}).get("steps", 0) for r, c in self.children.items() if c.alive()]
        alive = sum(c.alive() for c in self.children.values())
        rate = (sum(steps) / len(steps) / now) if steps and now > 0 else 0.0
        self.log(f"pherocom swarm: t={now:5.1f}s sim={ws.get('sim_time', 0):7.1f}s task-points={ws.get('task_points', 0)} "
                 f"robots alive={alive}/{len(self.children)} steps/s per robot={rate:.1f}")

    # -- the end -----------------------------------------------------------------
    def _measure(self) -> None:
        def usage(cpu, rss, uss, ready) -> dict:
            return {"rss": rss, "uss": uss, "cpu_s": cpu,
                    "cpu_run_s": (cpu - ready) if cpu is not None and ready is not None else None}

        res = {"robots": {rid: usage(*self._cpu(c), c.cpu_ready) for rid, c in self.children.items() if c.alive()},
               "world": None}
        if self.world and self.world.alive():
            res["world"] = usage(*self._cpu(self.world), self.world.cpu_ready)
        res["launcher"] = usage(node.cpu_seconds(), node.rss_bytes(), node.uss_bytes(),
                                getattr(self, "_launcher_cpu_ready", None))
        self.resources = res

    def shutdown(self) -> dict | None:
        """Stop everything and write the results; None when nothing ever started (no session, no child)."""
        if self.session is None and not self.history:
            if self._forker is not None:
                self._forker.stop()
            return None
        self.t_end = time.monotonic()
        for c in self.children.values():
            if c.remote and not c.proc.joined:
                c.proc.never_joined()
                c.killed = "never joined"
        self.alive_at_end = {rid: c.alive() for rid, c in self.children.items()}
        world_alive = bool(self.world and self.world.alive())
        self._measure()
        hurry = getattr(self, "_hurry", False)
        procs = [c for c in self.history if c.alive()]
        for c in procs:
            if c.paused:
                c.signal(signal.SIGCONT)
                c.paused = False
        if self.session is not None and procs and not hurry:
            try:
                self._cmd_robots.put(CmdStop().encode())
                self._cmd_world.put(CmdStop().encode())
            except Exception:  # noqa: BLE001
                pass
        self._reap(procs, 0.5 if hurry else 8.0)
        _viewer_hook_stop(self)
        summary = self.write_results(world_alive)
        if self._forker is not None:
            self._forker.stop()
        _pictures_hook(self)
        if self.session is not None:
            try:
                self.session.close()
            except Exception:  # noqa: BLE001
                pass
        return summary

    def _reap(self, procs: list[Child], grace: float) -> None:
        deadline = time.monotonic() + grace
        for c in procs:
            try:
                c.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        left = [c for c in procs if c.alive()]
        for c in left:
            c.signal(signal.SIGTERM)
        deadline = time.monotonic() + 2.0
        for c in left:
            try:
                c.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.signal(signal.SIGKILL)
        for c in self.history:
            try:
                c.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                c.signal(signal.SIGKILL)
                c.proc.wait()

    def _final_status(self, rid: int, c: Child) -> dict | None:
        st = rundir.read_robot_status(self.out, rid)
        return st if st is not None and st.get("pid") == c.pid else self.status.get(rid)

    def write_results(self, world_alive: bool) -> dict:
        from pherocom.transport.protocol import Counters

        out = self.out
        duration = (self.t_end - self.t_start) if self.t_start is not None else 0.0
        truth = rundir.read_world_truth(out)
        ws = self.world_status
        fields = list(Counters().as_dict())
        per_robot = []
        tot = dict.fromkeys(fields, 0)
        heard = bytes_heard = 0
        res = self.resources.get("robots", {})
        for rid in sorted(self.children):
            c = self.children[rid]
            lives = list(self.previous.get(rid, [])) + [self._final_status(rid, c) or {}]
            counters = dict.fromkeys(fields, 0)
            for st in lives:
                for k, v in (st.get("counters") or {}).items():
                    if k in counters:
                        counters[k] += int(v)
            n = {k: sum(int(st.get(k, 0)) for st in lives)  # summed over the robot's lives (restarts)
                 for k in ("steps", "heard", "bytes_heard", "blocked", "step_timeouts", "invalid", "ring_full")}
            steps, h, bh = n["steps"], n["heard"], n["bytes_heard"]
            for k in fields:
                tot[k] += counters[k]
            heard += h
            bytes_heard += bh
            last = lives[-1]
            r = res.get(rid, {})
            per_robot.append({
                "id": rid, "pid": c.pid, "pids": [x.pid for x in self.history if x.rid == rid],
                "remote": c.remote, "host": c.proc.host if c.remote else None,
                "steps": steps, "disseminations": counters["disseminations"], "aggregations": counters["aggregations"],
                "bytes_sent": counters["bytes_sent"], "bytes_received": counters["bytes_aggregated"],
                "bytes_heard": bh, "messages_heard": h, "cells_received": counters["cells_received"],
                "alive": bool(self.alive_at_end.get(rid, False)), "ended_by": c.killed,
                "exit_code": c.proc.returncode, "restarts": c.incarnation, "state": last.get("state"),
                "strategy": last.get("strategy"), "blocked": n["blocked"], "step_timeouts": n["step_timeouts"],
                "invalid_targets": n["invalid"],
                "cell": last.get("cell"),
                "ring_full": n["ring_full"],
                **({"rejoins": c.proc.rejoins, "silent_s": round(c.proc.silent_s, 3)} if c.remote else {}),
                "steps_per_s": steps / duration if duration > 0 else None,
                "rss": r.get("rss"), "uss": r.get("uss"), "cpu_run_s": r.get("cpu_run_s"),
                "dropped": {k[8:]: counters[k] for k in fields if k.startswith("dropped_")},
                "counters": counters,
            })
        steps_total = sum(p["steps"] for p in per_robot)
        alive_rates = [p["steps_per_s"] for p in per_robot if p["alive"] and p["steps_per_s"] is not None]
        cpu = [r["cpu_run_s"] for r in res.values() if r.get("cpu_run_s") is not None]
        rss = [r["rss"] for r in res.values() if r.get("rss")]
        uss = [r["uss"] for r in res.values() if r.get("uss")]
        steps_measured = sum(p["steps"] for p in per_robot if p["id"] in res)
        world_res = self.resources.get("world") or {}
        scn = self.spec.scenario
        summary = {
            "env": self.gridmap.name, "robots": scn.robots, "robots_total": len(self.children),
            "strategies": scn.strategies, "radius": scn.radius.label, "speedup": self.spec.emulation.speedup,
            "loss": self.spec.network.loss, "loss_final": self.config.network.loss, "seed": scn.seed,
            "duration_s": duration, "sim_seconds": truth.get("sim_seconds", ws.get("sim_time", 0.0)),
            "task_points": truth.get("task_points", ws.get("task_points", 0)), "tp_times": truth.get("tp_times"),
            "robot_steps": steps_total, "world_robot_steps": truth.get("robot_steps", ws.get("steps")),
            "per_robot": per_robot,
            "disseminations": tot["disseminations"], "aggregations": tot["aggregations"],
            "bytes_sent": tot["bytes_sent"], "bytes_aggregated": tot["bytes_aggregated"],
            "cells_received": tot["cells_received"], "messages_heard": heard, "bytes_heard": bytes_heard,
            "bytes_per_dissemination": tot["bytes_sent"] / tot["disseminations"] if tot["disseminations"] else 0.0,
            "bytes_per_aggregation": tot["bytes_aggregated"] / tot["aggregations"] if tot["aggregations"] else 0.0,
            # bytes merged per FSM cycle (one aggregation state each, accepted or not): the reading of the
            # paper's "306 bytes per aggregation" that fits its own table (see the module doc)
            "bytes_aggregated_per_cycle": tot["bytes_aggregated"] / steps_total if steps_total else 0.0,
            "dropped": {k[8:]: tot[k] for k in fields if k.startswith("dropped_")},
            "vibit_auth": _vibit_summary_hook(self, tot),
            "rates": {
                "steps_per_s_per_robot": (sum(alive_rates) / len(alive_rates)) if alive_rates else None,
                "steps_per_s_per_robot_min": min(alive_rates) if alive_rates else None,
                "disseminations_per_s": tot["disseminations"] / duration if duration > 0 else None,
                "messages_heard_per_s": heard / duration if duration > 0 else None,
                "aggregations_per_s": tot["aggregations"] / duration if duration > 0 else None,
            },
            "resources": {
                "cpu_ms_per_robot_step": 1000 * sum(cpu) / steps_measured if cpu and steps_measured else None,
                "robot_rss_mb_mean": sum(rss) / len(rss) / 2**20 if rss else None,
                "robot_rss_mb_max": max(rss) / 2**20 if rss else None,
                "robot_uss_mb_mean": sum(uss) / len(uss) / 2**20 if uss else None,
                "world_rss_mb": (world_res.get("rss") or 0) / 2**20 or None,
                "world_uss_mb": (world_res.get("uss") or 0) / 2**20 or None,
                "world_cpu_run_s": world_res.get("cpu_run_s"),
                "launcher_rss_mb": (self.resources.get("launcher", {}).get("rss") or 0) / 2**20 or None,
                "launcher_cpu_run_s": self.resources.get("launcher", {}).get("cpu_run_s"),
                "cpu_count": os.cpu_count(),
            },
            "world": {"pid": self.world.pid if self.world else None, "alive": world_alive,
                      "effective_speedup": truth.get("effective_speedup"), "physics": truth.get("physics"),
                      "bad_targets": truth.get("bad_targets")},
            **_world_keeper_summary_hook(self, truth),  # world_restarts, world_down_s (deploy/world_keeper.py)
            "events": self.events_done, "run": self.run_id, "run_dir": str(out),
            "connect": getattr(self, "endpoint", None), "cell_size": self.spec.emulation.cell_size,
            "interrupted": signal.Signals(self.signal_received).name if self.signal_received else None,
            "error": self.error, "complete": self.error is None and not self.signal_received,
        }
        rundir.write_swarm_summary(out, summary)
        rundir.write_robots_csv(out, per_robot)
        self._write_arrays(truth)
        return summary

    def _write_arrays(self, truth: dict) -> None:
        out = self.out
        gm = self.gridmap
        ids = sorted(self.children)
        heat = np.full((len(ids), *gm.shape), np.nan, np.float32)
        source = []
        for k, rid in enumerate(ids):
            got = rundir.read_robot_heatmap(out, rid) if self.children[rid].killed in (None, "restart") else None
            if got is not None:
                source.append("final")
            elif rid in self.maps:
                try:
                    got = PheromoneMap.decode(self.maps[rid]).psi
                    source.append("last-published")
                except ValueError:
                    got = None
            if got is None:
                source.append("none")
            else:
                heat[k] = got
        rundir.write_swarm_arrays(out, gm.free, gm.rooms, heat, ids, source, self.spec.emulation.cell_size,
                                  truth.get("tp_times") or [],
                                  truth.get("sim_seconds", self.world_status.get("sim_time", 0.0)))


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

    if spec.network.unsigned_vibit:
        launcher.say("pherocom swarm: WARNING: --unsigned-vibit: ViBIT frames are neither signed nor checked; "
                     "any process on the run's network can speak as any robot")
        return dict(auth.INSECURE)
    return auth.provision(launcher.out / rundir.KEYS_DIR, _run_robot_ids(spec))


def _vibit_key_room(launcher, max_robots: int) -> int:
    """Robot ids the run can have: those with a key when frames are signed."""
    keys = launcher.config.vibit_keys
    room = max_robots if keys is None else min(max_robots, len(keys))
    if launcher.config.zenoh_auth_dir:  # and a zenoh user (deploy/zenoh_auth.py)
        room = min(room, len(launcher._zenoh_robot_ids))
    return room


def _vibit_key_hint(launcher) -> str:
    if launcher.config.vibit_keys is None:
        return ""
    return (f" with --key FILE, a copy of {launcher.out / rundir.KEYS_DIR}/robot_ID.key (mode 0600; not needed where "
            "that folder is readable)")


def _vibit_summary_hook(launcher, tot: dict) -> dict:
    """What the signatures cost in bytes: every signed frame is SIGNED_EXTRA_BYTES longer."""
    from pherocom.transport.wire import SIGNED_EXTRA_BYTES

    signed = launcher.config.vibit_keys is not None
    extra = SIGNED_EXTRA_BYTES if signed else 0
    bpd = tot["bytes_sent"] / tot["disseminations"] if tot["disseminations"] else 0.0
    return {"signed": signed, "scheme": "ed25519" if signed else None, "bytes_per_frame": extra,
            "bytes_per_dissemination_unsigned": bpd - extra if bpd else 0.0,
            "signature_share": extra / bpd if bpd else 0.0}


# -- hooks into deploy/world_keeper.py (a world server that dies mid-run is restarted from its checkpoint) --
def _world_keeper_hook(launcher) -> str | None:
    """Restart a dead world (or see it back); the error that ends the run once it died too often."""
    from .world_keeper import WorldKeeper

    if getattr(launcher, "_world_keeper", None) is None:
        launcher._world_keeper = WorldKeeper(launcher)
    return launcher._world_keeper.check()


def _world_keeper_summary_hook(launcher, truth: dict) -> dict:
    from .world_keeper import WorldKeeper

    return (getattr(launcher, "_world_keeper", None) or WorldKeeper(launcher)).summary(truth)


# -- hooks into tools/ (viewer bridge, pictures); owned by tools/viewer.py, tools/plots.py --
def _viewer_hook_start(launcher):
    """``--viewer SPEC``: start the Zenoh -> rerun bridge as a child process on our endpoint."""
    spec = launcher.launch.viewer
    if not spec:
        return None
    from pherocom.tools.viewer import start_viewer_process

    return start_viewer_process(spec, launcher.run_id, [launcher.endpoint], config=rundir.config_path(launcher.out))


def _viewer_hook_stop(launcher) -> None:
    """After the children ended: the bridge logs their last words, flushes and exits."""
    p = getattr(launcher, "_viewer", None)
    if p is not None:
        from pherocom.tools.viewer import stop_viewer_process

        stop_viewer_process(p)


def _pictures_hook(launcher) -> None:
    """PNGs of the run directory (tools/plots.py), unless --no-plots."""
    if not launcher.launch.plots or not (launcher.out / rundir.WORLD_NPZ).exists():
        return
    try:
        from pherocom.tools.plots import write_run_pictures

        write_run_pictures(launcher.out)
    except Exception as e:  # noqa: BLE001 - pictures must never cost the run's results
        launcher.say(f"pherocom swarm: pictures failed: {type(e).__name__}: {e}")
