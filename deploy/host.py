"""``pherocom host``: one command per extra host runs a block of a swarm's remote robots.

::

    host A$ pherocom swarm --env E4 --robots 80 --remote 40 --remote-hosts 2 --listen tcp/10.0.0.1:7447
            ... host 0 of 2: robots 40-59: on that host run `pherocom host --join FILE` with FILE a copy of
                RUN_DIR/auth/join_host_0.json ...
    host A$ scp -p RUN_DIR/auth/join_host_0.json hostB:
    host B$ pherocom host --join join_host_0.json

The launcher (deploy/swarm.py) splits its ``--remote K`` ids into ``--remote-hosts H`` blocks and
writes one join file per block (RUN_DIR/auth/join_host_<k>.json, mode 0600): the run, the
endpoint, the block's ids, the host's own zenoh user ``host-<k>`` (it may hear only its robots'
statuses, the world's heartbeat and the stop to all robots; it sends nothing) and each robot's
zenoh user, password and ViBIT key. Without the file's secrets a process on the network is refused
by the router when it opens its session, and a robot without its key cannot sign a frame.

Two forms:

* ``pherocom host --join FILE``: everything from the file; ``--connect`` (the launcher's address
  as this host reaches it) and ``--robots`` (a part of the block) may narrow it.
* ``pherocom host --connect ENDPOINT --run RUN --robots 40-79``: an ``--insecure`` run (no zenoh
  credentials) with ``--keys DIR`` (a copy of RUN_DIR/keys) unless its frames are unsigned.

The host command fetches the run's configuration (so a wrong run or ids it does not wait for are
refused in one line before anything starts), starts its own warm fork server (deploy/zygote.py:
numba kernels loaded once on THIS host) and forks one ``pherocom robot`` process per id from it,
each with its own credential file in HOST_DIR/auth (0700; removed at the end) and
``--parent-pid`` of this process. The robots join the run exactly as hand-started remote robots do
(the launcher counts them as remote; one killed here is reported by the launcher as lost after
``--remote-timeout``). It prints a readiness line when every robot of the block is ready, a status
line every 5 s, a line for each robot that dies, and ends when the run ends: the launcher's stop
(its robots end with it), or no word from the world for ``--give-up`` seconds (the run's router
went away). Ctrl-C / SIGTERM: every robot of the block is stopped (SIGTERM, then SIGKILL) and
reaped; the fork server ends with this process; none is left.

Exit status: 0 the run ended and every robot of the block ended with it; 1 a robot of the block
died (killed, crashed, or could not start); 2 bad input (a bad --robots, a missing or foreign join
file, a run that does not wait for these ids, no launcher answering, credentials refused); 3 the
run went away without a stop; 130 / 143 after SIGINT / SIGTERM.

HOST_DIR (``--out``, default ``runs/host-<run>-<first id>``): ``logs/robot_<id>.log``, ``robots/``
(each robot's final status and map), ``host.json`` (the block's summary, also ``--json``: per robot
its exit, and ``present``, whether it held its liveliness token when the run's stop came or the
block ended, heard as the launcher hears tokens, deploy/presence.py).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import re
import shutil
import signal
import socket
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from pherocom.agent.errors import UsageError
from pherocom.transport.node import GIVE_UP_S

from .children import Child, Ending, log_tail, exit_text
from .presence import Presence
from .robot_options import RobotOptions, id_taken
from .swarm_liveness import READY, steps_of
from .supervisor import SIGNAL_EXIT, Loop, Processes, Signals, close_session

EXIT_OK, EXIT_DIED, EXIT_USAGE, EXIT_RUN_GONE = 0, 1, 2, 3
STOP_GRACE_S = 15.0  # after the run's stop, wall seconds a robot gets to end by itself


def parse_robots(text: str) -> tuple[int, ...]:
    """Robot ids as ``A-B`` (both included), a list ``A,B,C-D``, or one id.

    >>> parse_robots("40-43"), parse_robots("1,3,5-6")
    ((40, 41, 42, 43), (1, 3, 5, 6))
    >>> parse_robots("79-40")
    Traceback (most recent call last):
    ...
    pherocom.agent.errors.UsageError: --robots '79-40': a range A-B needs A <= B
    """
    ids: list[int] = []
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise UsageError(f"--robots {text!r}: want robot ids as A-B, A,B,C or a mix like 40-49,60")
        a, b = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        if a > b:
            raise UsageError(f"--robots {text!r}: a range A-B needs A <= B")
        ids += range(a, b + 1)
    if len(set(ids)) != len(ids):
        raise UsageError(f"--robots {text!r}: an id is named twice")
    return tuple(sorted(ids))


def id_ranges(ids) -> str:
    """``40-59,61``: ids as short ranges (for lines a person reads)."""
    ids, out = sorted(ids), []
    for i in ids:
        if out and i == out[-1][1] + 1:
            out[-1][1] = i
        else:
            out.append([i, i])
    return ",".join(f"{a}-{b}" if b > a else f"{a}" for a, b in out)


@dataclass(frozen=True)
class HostPlan:
    """What this host runs: the run, the launcher's endpoints, the robot ids and their secrets."""

    run: str
    connect: tuple[str, ...]
    ids: tuple[int, ...]
    block: int | None = None
    user: str | None = None  # the host's zenoh user (None: an --insecure run)
    password: str | None = field(default=None, repr=False)
    robots: dict = field(default_factory=dict, repr=False)  # str(id) -> {user, password, key[, tls]}
    keys_dir: str | None = None  # --keys DIR: robot_<id>.key files (an insecure, signed run)
    tls: dict | None = field(default=None, repr=False)  # the host user's certificates (a --tls run)


def plan_from_args(a: argparse.Namespace) -> HostPlan:
    """The plan from ``--join FILE`` (narrowed by ``--connect`` and ``--robots``) or from
    ``--connect --run --robots`` alone; UsageError with one line otherwise."""
    ids = parse_robots(a.robots) if a.robots is not None else None
    if a.keys is not None and not Path(a.keys).is_dir():
        raise UsageError(f"--keys {a.keys}: no such folder (a copy of the launcher's RUN_DIR/keys)")
    if not a.join:
        if not (a.connect and a.run and ids):
            raise UsageError("need --join FILE (a copy of the launcher's RUN_DIR/auth/join_host_<k>.json), or "
                             "--connect ENDPOINT --run RUN --robots A-B for an --insecure run")
        return HostPlan(a.run, tuple(a.connect), ids, keys_dir=a.keys)
    from pherocom.transport.credentials import HOST_KIND, CredentialError, read_private

    try:
        d = read_private(a.join)
    except CredentialError as e:
        raise UsageError(str(e)) from None
    if d.get("join") != HOST_KIND or not isinstance(d.get("robots"), dict) or not d.get("run"):
        raise UsageError(f"{a.join} is not a host join file (RUN_DIR/auth/join_host_<k>.json)")
    block = tuple(sorted(int(r) for r in d["robots"]))
    if a.run and a.run != d["run"]:
        raise UsageError(f"{a.join} is for run {d['run']}, not {a.run}")
    if ids is not None and not set(ids) <= set(block):
        raise UsageError(f"--robots {a.robots}: {a.join} holds robots {id_ranges(block)} only "
                         f"(not {id_ranges(set(ids) - set(block))})")
    connect = tuple(a.connect) or tuple(d.get("connect") or ())
    if not connect:
        raise UsageError("the launcher listens on a wildcard address: give --connect tcp/<its address>:<port>")
    return HostPlan(d["run"], connect, ids or block, d.get("block"), d["user"], d["password"], d["robots"], a.keys,
                    tls=d.get("tls"))


class Host:
    """Starts, watches and stops the block's robot processes (see the module's docstring)."""

    def __init__(self, plan: HostPlan, out: Path | None = None, give_up: float = GIVE_UP_S, quiet: bool = False,
                 cfg: str | None = None, log=None) -> None:
        self.plan = plan
        self.give_up = float(give_up)
        self.quiet = quiet
        self.cfg = cfg
        self._log = log or (lambda m: print(m, file=sys.stderr, flush=True))
        self.out = (out or Path(f"runs/host-{plan.run}-{plan.ids[0]}")).resolve()
        self.robots: dict[int, Child] = {}  # robot id -> its process (its ``ending`` once it died)
        self.status: dict[int, RobotStatus] = {}  # robot id -> its last status (heard through the router)
        self.dropped = collections.Counter()  # control payloads dropped, by cause (as the launcher's)
        self.presence = Presence(self.robots, self.dropped)  # its robots' liveliness tokens, as the launcher's
        self.present_at_end: dict[int, bool] = {}
        self.world_seen: float | None = None
        self.stop_heard = False
        self._stop_at: float | None = None  # when the stop was first seen on the main thread
        self.signals = Signals()  # deploy/supervisor.py, as the launcher's
        self.procs = Processes()
        self.session = None
        self._subs: list = []
        self.helpers: list[int] = []  # the fork server and resource tracker pids (they end with us)
        self.t0 = time.monotonic()
        self.t_ready: float | None = None
        self._last_progress: tuple[float, dict[int, int]] = (self.t0, {})  # (when, steps by id) of the last line
        self.gone_for: float | None = None  # the world's silence when the block gave the run up
        self._loop: Loop | None = None

    def say(self, msg: str) -> None:
        self._log(msg)

    def log(self, msg: str) -> None:
        if not self.quiet:
            self._log(msg)

    # -- the run's network ------------------------------------------------------------
    def open(self) -> dict:
        """The session (as the host's zenoh user) and the run's configuration; UsageError if refused."""
        from pherocom.transport import credentials
        from pherocom.transport.node import fetch_config, open_session
        from pherocom.transport.zconf import zenoh_message

        p = self.plan
        try:
            cred = (credentials.Credential(p.user, p.password, credentials.tls_of({"user": p.user, "tls": p.tls}))
                    if p.user else None)
            self.session = open_session("client", p.connect, (), self.cfg, cred)
        except Exception as e:  # noqa: BLE001 - zenoh.ZError or a bad config: one line
            why = "" if p.user else " (a secure run refuses a host without its join file: give --join FILE)"
            raise UsageError(f"cannot open the zenoh session on {', '.join(p.connect)}: {zenoh_message(e)}{why}") from None
        try:
            cfg = fetch_config(self.session, p.run)
        except ValueError as e:
            raise UsageError(f"{e} (check --connect and --run)") from None
        from pherocom.world.specs import SwarmSpec

        remote = set(SwarmSpec.from_json(cfg).remote_ids)
        if not set(p.ids) <= remote:
            raise UsageError(f"run {p.run} does not wait for robots {id_ranges(set(p.ids) - remote)} from another "
                             f"host (its --remote ids: {id_ranges(remote) or 'none'})")
        taken = id_taken(cfg, p.run, p.ids)
        if taken:
            raise UsageError(taken)
        if cfg.get("vibit_keys") is not None and not p.robots and p.keys_dir is None:
            raise UsageError(f"run {p.run} signs its ViBIT frames: give --keys DIR (a copy of the launcher's RUN_DIR/keys)")
        from pherocom.transport.keys import Keys

        k = Keys(p.run)
        s = self.session
        self._subs = [s.declare_subscriber(k.status(rid), self._on_status) for rid in p.ids]
        self._subs += [s.declare_subscriber(k.world_status, self._on_world),
                       s.declare_subscriber(k.cmd_robots, self._on_cmd)]
        self._subs += [s.liveliness().declare_subscriber(k.alive_of(rid), self.presence.on_sample, history=True)
                       for rid in p.ids]
        return cfg

    def _on_status(self, sample) -> None:
        from pherocom.transport.keys import parse_robot_key
        from pherocom.transport.protocol import RobotStatus, decode_or_none

        try:
            rid = parse_robot_key(str(sample.key_expr)).robot_id
        except ValueError:
            self.dropped["status_malformed"] += 1
            return
        st = decode_or_none(RobotStatus, sample, self.dropped, rid, "status_")
        if st is None:
            return
        c = self.robots.get(st.id)
        if c is not None and st.pid == c.pid:  # this host's process of that id, not another's
            c.nonce = st.nonce  # its token names it (deploy/presence.py)
            self.status[st.id] = st

    def _on_world(self, _sample) -> None:
        self.world_seen = time.monotonic()

    def _on_cmd(self, sample) -> None:
        from pherocom.transport.protocol import Cmd, CmdStop, decode_or_none

        cmd = decode_or_none(Cmd, sample)
        if isinstance(cmd, CmdStop) and cmd.nonce is None:
            if not self.stop_heard:  # the run ended: who held a token then (its robots end next)
                self._note_presence()
            self.stop_heard = True

    # -- the robots ---------------------------------------------------------------------
    def _robot_options(self, rid: int, auth_dir: Path) -> RobotOptions:
        """``rid``'s robot process: its credential and key in a file of its own."""
        from pherocom.transport import credentials

        p = self.plan
        # The robot's own give-up is a backstop for a host that died: the host decides first, so a
        # run that went away ends the block with exit 3, never as robots that ended on their own.
        opts = RobotOptions(rid, run=p.run, parent_pid=os.getpid(), give_up=0.0 if not self.give_up else self.give_up * 2 + 5,
                            out=str(self.out), connect=tuple(p.connect), cfg=self.cfg)
        sec = p.robots.get(str(rid))
        if sec is not None:
            path = credentials.write_join(auth_dir, rid, sec["password"], p.run, list(p.connect), sec.get("key"),
                                          sec.get("tls"))
            return replace(opts, auth=str(path), key=str(path) if sec.get("key") else None)
        if p.keys_dir is not None:
            from pherocom.transport.auth import private_key_path

            return replace(opts, key=str(private_key_path(p.keys_dir, rid)))
        return opts

    @property
    def signal_received(self) -> int | None:
        return self.signals.received

    def start(self) -> None:
        """The warm fork server of this host, then one robot process per id forked from it."""
        t = time.monotonic()
        self.procs.start_forker()  # loads (or compiles) the kernels here first, then preloads them in the server
        self.log(f"pherocom host: kernels ready in {time.monotonic() - t:.1f} s; starting {len(self.plan.ids)} robots")
        from pherocom.tools.paths import make_out_dir

        make_out_dir(self.out)
        (self.out / "logs").mkdir(exist_ok=True)
        auth_dir = self.out / "auth"
        shutil.rmtree(auth_dir, ignore_errors=True)
        auth_dir.mkdir(mode=0o700)
        for rid in self.plan.ids:
            if self.signal_received:
                return
            log = self.out / "logs" / f"robot_{rid}.log"
            argv = self._robot_options(rid, auth_dir).argv()
            self.robots[rid] = self.procs.spawn(f"robot_{rid}", "pherocom.deploy.robot", argv, log, rid)
            self.helpers = self.helpers or self.procs.helper_pids()

    def check(self) -> None:
        """Say each robot that died since the last check, once (its ``ending``: EXITED)."""
        for rid, c in self.robots.items():
            if c.ending is not None or c.alive() or c.proc.returncode == 0:
                continue
            c.ending = Ending.EXITED
            code = c.proc.returncode
            how = exit_text(code) if code < 0 else f"exited with status {code}"
            self.say(f"pherocom host: robot {rid} (pid {c.pid}) {how} after {steps_of(self.status, rid)} steps"
                     + ("" if code < 0 else f": {log_tail(c.log, 2)}"))

    def died(self) -> list[int]:
        return [rid for rid, c in self.robots.items() if c.ending is Ending.EXITED]

    def alive(self) -> list[Child]:
        return [c for c in self.robots.values() if c.alive()]

    def ready(self) -> bool:
        return bool(self.robots) and all((st := self.status.get(c.rid)) is not None and st.state in READY
                                         for c in self.alive())

    def progress_line(self) -> str:
        """Robots alive, their steps per second since the last line (mean and slowest), the dead ones."""
        now = time.monotonic()
        last_t, last = self._last_progress
        rates = [(steps_of(self.status, c.rid) - last.get(c.rid, 0)) / (now - last_t)
                 for c in self.alive()] if now > last_t else []
        self._last_progress = (now, {rid: st.steps for rid, st in self.status.items()})
        dead = self.died()
        rate = (f"steps/s per robot={sum(rates) / len(rates):.1f} (slowest {min(rates):.1f})" if rates
                else "steps/s per robot=0.0")
        return (f"pherocom host: t={now - (self.t_ready or self.t0):5.1f}s robots alive={len(self.alive())}/"
                f"{len(self.robots)} {rate}" + (f" dead: {id_ranges(dead)}" if dead else ""))

    # -- the host's life ------------------------------------------------------------------
    def run(self) -> int:
        from pherocom.transport import node

        with self.signals:
            node.name_process(f"pherocom host {id_ranges(self.plan.ids)} (run {self.plan.run})")
            try:
                self.open()
                self.start()
                return self.loop()
            finally:
                self.shutdown()

    def loop(self) -> int:
        """Until the block ended, the run's stop (and its grace), the run went away, or a signal
        (deploy/supervisor.Loop, as the launcher's); the exit status."""
        self._loop = Loop(self.signals, 0.1, lambda _now: self.log(self.progress_line()))
        self._loop.run(self._tick)
        self.check()
        if self.signal_received:
            return SIGNAL_EXIT.get(self.signal_received, 1)
        if self.died():
            return EXIT_DIED
        return EXIT_RUN_GONE if self.gone_for is not None else EXIT_OK

    def _tick(self, now: float) -> bool:
        """One turn of the main loop: deaths said, the ready line; False when the block is done."""
        p = self.plan
        self.check()
        if self.t_ready is None and self.ready():
            self.t_ready = now
            self._last_progress = (now, {rid: st.steps for rid, st in self.status.items()})
            pids = [c.pid for c in self.robots.values()]
            self.say(f"pherocom host: ready: robots {id_ranges(p.ids)} of run {p.run} ({len(self.alive())} "
                     f"processes, pids {min(pids)}..{max(pids)}) on {', '.join(p.connect)} in {now - self.t0:.1f} s; "
                     f"out {self.out}")
            self._loop.start_progress(now)
        if not self.alive():
            return False
        if self.stop_heard and self._stop_at is None:
            self._stop_at = now
        if self._stop_at is not None and now - self._stop_at > STOP_GRACE_S:
            return False  # told to stop but not ended: shutdown() signals them
        silent = now - (self.world_seen or self.t0)
        if not self.stop_heard and self.give_up and silent > self.give_up:
            self.gone_for = silent
            self.say(f"pherocom host: no word from the world of run {p.run} for {silent:.0f} s: the run went "
                     "away; stopping the block")
            return False
        return True

    def shutdown(self) -> None:
        """Stop and reap every robot of the block (SIGTERM, then SIGKILL), end the fork server,
        remove the credential files, write host.json."""
        if not self.stop_heard:
            self._note_presence()
        self.procs.stop(self.signals.hurry, lambda procs: [c.signal(signal.SIGTERM) for c in procs])
        self.check()
        self.procs.end()
        shutil.rmtree(self.out / "auth", ignore_errors=True)
        close_session(self.session)

    def _note_presence(self) -> None:
        self.present_at_end = {rid: self.presence.present(rid) for rid in list(self.robots)}

    def summary(self, code: int) -> dict:
        per = []
        for rid, c in self.robots.items():
            st = self.status.get(rid)
            rc = c.proc.returncode
            per.append({"id": rid, "pid": c.pid, "exit_code": rc, "steps": st.steps if st else 0,
                        "state": st.state if st else None, "ended": exit_text(rc),
                        "present": self.present_at_end.get(rid)})
        return {"run": self.plan.run, "block": self.plan.block, "host": socket.gethostname(), "ids": list(self.plan.ids),
                "exit_status": code, "stop_heard": self.stop_heard, "ready_s": None if self.t_ready is None
                else round(self.t_ready - self.t0, 3), "out": str(self.out), "host_pid": os.getpid(),
                "helpers": self.helpers, "robots": per,
                "bad_statuses": self.bad_statuses,  # unreadable, or naming another robot than their key's
                "control_dropped": dict(sorted(self.dropped.items()))}

    @property
    def bad_statuses(self) -> int:
        return sum(n for k, n in self.dropped.items() if k.startswith("status_"))


def end_line(s: dict) -> str:
    """The host's last line: how the run ended for this block."""
    code = s["exit_status"]
    ok = sum(r["exit_code"] == 0 for r in s["robots"])
    died = [f"{r['id']} (pid {r['pid']}, {r['ended']})" for r in s["robots"] if r["exit_code"] not in (0, None)]
    why = {EXIT_OK: "the run ended", EXIT_DIED: "the run ended" if s["stop_heard"] else "the block ended",
           EXIT_RUN_GONE: "the run went away", 130: "interrupted (SIGINT)", 143: "terminated (SIGTERM)"}.get(code, "")
    return (f"pherocom host: {why}: {ok} of {len(s['robots'])} robots ended cleanly"
            + (f"; died: {', '.join(died)}" if died else "") + f"; exit status {code}; results in {s['out']}")


def host_main(a: argparse.Namespace) -> int:
    if not (a.give_up >= 0 and a.give_up < float("inf")):
        raise UsageError(f"--give-up must be >= 0 seconds (0 = never), got {a.give_up}")
    plan = plan_from_args(a)
    host = Host(plan, Path(a.out) if a.out else None, a.give_up, a.quiet, a.cfg)
    code = host.run()
    s = host.summary(code)
    try:
        (host.out / "host.json").write_text(json.dumps(s, indent=1))
    except OSError:
        pass
    if a.json:
        json.dump(s, sys.stdout, indent=1)
        sys.stdout.write("\n")
        sys.stdout.flush()
    host.say(end_line(s))
    return code


def add_host_command(subparsers) -> None:
    h = subparsers.add_parser(
        "host", help="run a block of a swarm's remote robots on this host: one command per host",
        description="Start and supervise a block of robot processes of a swarm whose launcher (pherocom swarm "
                    "--remote K --remote-hosts H --listen ...) runs on another host. The robots are forked from this "
                    "host's own warm fork server, join the run as its remote robots and end with it. Exit status: "
                    "0 the run ended with every robot of the block; 1 a robot of the block died; 2 bad input or "
                    "refused; 3 the run went away (no world for --give-up s); 130/143 after SIGINT/SIGTERM.")
    h.add_argument("--join", default=None, metavar="FILE",
                   help="a copy of the launcher's RUN_DIR/auth/join_host_<k>.json (mode 0600): run, endpoint, the "
                        "block's ids, the host's and each robot's zenoh credential and ViBIT key")
    h.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="the launcher's zenoh endpoint as this host reaches it, e.g. tcp/10.0.0.1:7447 (default: "
                        "the join file's)")
    h.add_argument("--run", default=None, help="the run id (default: the join file's)")
    h.add_argument("--robots", default=None, metavar="IDS",
                   help="robot ids to run here: A-B, A,B,C or a mix (default: the join file's whole block)")
    h.add_argument("--keys", default=None, metavar="DIR",
                   help="without --join: a copy of the launcher's RUN_DIR/keys (an --insecure run that signs frames)")
    h.add_argument("--out", default=None, help="this host's folder: logs, final statuses, host.json "
                                               "(default runs/host-RUN-FIRSTID)")
    h.add_argument("--give-up", type=float, default=GIVE_UP_S,
                   help="wall seconds without the world before the block ends (default 60; 0 = never)")
    h.add_argument("--cfg", default=None, help="zenoh JSON5 config file")
    h.add_argument("--json", action="store_true", help="print the block's summary as JSON on stdout")
    h.add_argument("--quiet", action="store_true", help="only the ready line, deaths, errors and the last line")
    h.set_defaults(func=host_main)
