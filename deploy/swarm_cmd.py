"""``pherocom swarm`` and ``pherocom robot``: arguments, options, the printed summary, and the
registration of the swarm's commands (``swarm``, ``robot``, ``ctl``, ``bench-swarm`` and the
hidden ``_world`` / ``_robot`` child entry points). The launcher itself is deploy/swarm.py."""

from __future__ import annotations

import argparse
import json
import math
import sys

from pherocom.agent.errors import UsageError
from pherocom.transport.node import GIVE_UP_S
from pherocom.agent.vibit_rule import VIBIT_VARIANTS, VibitRule
from pherocom.transport.control import FLAGS, OPS
from .robot_options import RobotOptions
from .supervisor import SIGNAL_EXIT
from .swarm import LaunchOptions, Launcher


def _radius(text: str):
    from pherocom.agent.params import ModelError
    from pherocom.agent.vibit import parse_radius

    try:
        return parse_radius(text)
    except ModelError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_swarm_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of a SwarmSpec (world/specs.py: defaults and bounds live there) and the launcher's."""
    from pherocom.transport.zconf import add_zenoh_args
    from pherocom.world.specs import Emulation, Network, Scenario

    s, e, n = Scenario(), Emulation(), Network()
    _add_run_flags(p.add_argument_group("swarm"), s, n, e)
    _add_fault_flags(p.add_argument_group("failure injection (times in wall seconds after the start)"))
    _add_emulation_flags(p.add_argument_group("emulation"), n, e)
    _add_remote_flags(p.add_argument_group("robots on other hosts"), n)
    add_zenoh_args(p)


def _add_run_flags(g, s, n, e) -> None:
    """What runs, for how long, and where its results go."""
    from pherocom.world.specs import SwarmSpec

    src = g.add_mutually_exclusive_group()
    src.add_argument("--env", default=s.env, help="environment E1 E2 E3 E1x2 E2x2 E3x2 E4 (default %(default)s)")
    src.add_argument("--map", dest="map_path", metavar="FILE", help="a map file ('#' wall, '.' free) instead of --env")
    g.add_argument("--robots", type=int, default=s.robots, help="robot processes (default %(default)s)")
    g.add_argument("--strategies", default=s.strategies,
                   help="strategy code, one digit per robot, cycling (default %(default)s)")
    g.add_argument("--radius", type=_radius, default=str(s.radius),
                   help="transmission radius r_t in cells, 0..20 or inf (default %(default)s)")
    g.add_argument("--duration", type=float, default=None,
                   help=f"wall-clock seconds to run; 0 = until stopped (default {SwarmSpec.duration:g}; "
                        "with --steps: until every robot is done)")
    g.add_argument("--steps", type=int, default=SwarmSpec.steps, metavar="N",
                   help="step budget: each robot stops after N FSM steps of its own count and the run ends when "
                        "all have; the summary gives the task-points when the first and the last reached N")
    g.add_argument("--speedup", type=float, default=e.speedup,
                   help="simulated seconds per wall second (default %(default)g)")
    g.add_argument("--loss", default=n.loss, help="packet loss: P (Bernoulli) or ge:P_GB,P_BG[,LOSS_G,LOSS_B] (default none)")
    g.add_argument("--latency", default=n.latency,
                   help="delivery latency MEAN[,JITTER] in sim seconds or with ms (default none)")
    g.add_argument("--seed", type=int, default=s.seed)
    g.add_argument("--beta", type=float, default=s.beta, help="evaporation rate (default: the environment's)")
    g.add_argument("--out", default=None, help="run directory (default runs/swarm-ENV-TIME)")
    g.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    g.add_argument("--quiet", action="store_true", help="only the ready line and errors on stderr")
    g.add_argument("--viewer", default=None, metavar="SPEC",
                   help="watch live in rerun: spawn | web (prints the address) | rrd:PATH | grpc:URL")
    g.add_argument("--no-plots", action="store_true", help="skip the PNG pictures in the run directory")


def _add_fault_flags(f) -> None:
    """The scheduled faults (transport/control.py's flags)."""
    for flag, what in (("--kill", "SIGKILL a robot"), ("--restart", "restart a robot's process"),
                       ("--add", "add N robots"), ("--pause", "SIGSTOP a robot for a while"),
                       ("--loss-at", "change the loss model"),
                       ("--partition", "split the radio network, e.g. 0,1/2@10:30: robots in different groups (the "
                                       "unlisted ones form one more) stop hearing each other, healed after DURATION")):
        f.add_argument(flag, action="append", default=[], metavar=OPS[FLAGS[flag]].flag_syntax, help=what)


def _add_emulation_flags(m, n, e) -> None:
    """The emulated robots' physics and clocks, the radio and ViBIT, and the run's security."""
    for name, what in (("cell_size", "metres per cell"), ("robot_speed", "robot speed m/s, e-puck"),
                       ("physics_hz", "physics steps per simulated second"), ("pose_hz", "pose broadcasts per wall second"),
                       ("think", "robot think time per cycle, sim seconds"),
                       ("block", "sim seconds without progress before a robot is blocked"),
                       ("clock_jitter", "robot clock rate spread, +/-"),
                       ("clock_drift", "max clock-rate drift per simulated second"),
                       ("start_delay", "max random delay of a robot's first cycle, sim s"),
                       ("map_hz", "whole-map publications per robot per wall second")):
        m.add_argument("--" + name.replace("_", "-"), type=float, default=getattr(e, name),
                       help=f"{what} (default %(default)g)")
    m.add_argument("--tile", type=int, default=n.tile,
                   help="ViBIT region size in cells for key filtering (default %(default)s)")
    m.add_argument("--metric", choices=("cells", "metres"), default=n.metric, help="radio range metric (default %(default)s)")
    m.add_argument("--range-from", choices=("truth", "stated"), default=n.range_from,
                   help="judge range on the sender's true pose (default) or on the cell it states")
    m.add_argument("--qbits", type=int, default=n.qbits,
                   help="wire precision bits (default: from beta, <= 1 evaporation step)")
    m.add_argument("--vibit", choices=VIBIT_VARIANTS, default=VibitRule().variant,
                   help="ViBIT variant: full = the whole window every step (the paper's, default); delta = the "
                        "cells that rose in the last --delta-repeat messages (further back for a robot heard "
                        "again after a gap) or entered the window, nothing while nobody is in range, and full "
                        "windows on meeting a robot unheard for --delta-gap steps; sync = a delta kept exact by acknowledgements riding on the broadcasts: the cells new since the oldest message a neighbour in range is in step with (agent/vibit_sync.py)")
    m.add_argument("--radio", default=n.radio, metavar="MODEL",
                   help="what walls and distance do to a frame: disc (the paper's: everyone within r_t hears, the "
                        "default), los (and no wall on the straight line between the two robots) or "
                        "multiwall[:n=2,wall=6.9,shadow=0] (path loss and a loss per wall crossed, longer frames "
                        "lost more often; agent/radio.py); a frame the radio loses counts as dropped.radio")
    m.add_argument("--delta-period", type=int, default=VibitRule().period,
                   help="delta: a full window every N disseminations besides (default %(default)s = never)")
    m.add_argument("--delta-gap", type=int, default=VibitRule().gap,
                   help="delta: steps without hearing a robot before it counts as new (default %(default)s)")
    m.add_argument("--delta-repeat", type=int, default=VibitRule().repeat,
                   help="delta: messages in a row that carry a rise (default %(default)s)")
    m.add_argument("--sign-frames", action="store_true",
                   help="sign every ViBIT frame (Ed25519, 65 bytes) and check it at the receiver, for a router that is "
                        "not trusted; by default the router's access control vouches each frame's origin")
    m.add_argument("--unsigned-vibit", action="store_true", help=argparse.SUPPRESS)  # the default since issue 19
    m.add_argument("--child-mode", choices=("client", "peer"), default=n.child_mode,
                   help="zenoh mode of the children (default %(default)s; peer needs --insecure)")
    m.add_argument("--insecure", action="store_true",
                   help="INSECURE: the zenoh router asks no credentials and checks no access, so any process that "
                        "reaches its endpoint can command the run (ViBIT frames are checked only with --sign-frames)")
    m.add_argument("--keep-secrets", action="store_true",
                   help="keep the run's auth/ and keys/ (zenoh passwords, ViBIT private keys) after it ends "
                        "(default: removed when the run ends)")
    m.add_argument("--robot-nice", type=int, default=e.robot_nice, help="nice value of robot processes, so the world "
                   "and the router are never starved (default %(default)s; 0 = same priority)")
    m.add_argument("--spawn", choices=("fork", "exec"), default=e.spawn,
                   help="children forked from a warm fork server (default) or started as fresh interpreters")
    m.add_argument("--ready-timeout", type=float, default=e.ready_timeout,
                   help="seconds to wait for every process (default 30 + 1.5 N, plus 300 with --remote)")


def _add_remote_flags(h, n) -> None:
    h.add_argument("--remote", type=int, default=n.remote, metavar="K",
                   help="the last K robot ids are not started here: each joins with `pherocom robot --join "
                        "FILE` on its own host, FILE a copy of RUN_DIR/auth/join_robot_ID.json (the launcher prints the line; use --listen "
                        "on an address the other hosts reach)")
    h.add_argument("--remote-hosts", type=int, default=n.remote_hosts, metavar="H",
                   help="split the K remote ids into H blocks, one per host: each host runs them all with one "
                        "`pherocom host --join FILE`, FILE a copy of RUN_DIR/auth/join_host_<k>.json (default %(default)s)")
    h.add_argument("--tls", action="store_true",
                   help="TLS between hosts: the router listens on tls/ (a --listen tcp/ endpoint becomes tls/) with a "
                        "certificate of a CA made for the run, and every member connects with its own certificate "
                        "(in its credential and join file) and checks the router's (needs the secure mode)")
    h.add_argument("--remote-timeout", type=float, default=n.remote_timeout,
                   help="wall seconds a robot's liveliness token may be gone (its process ended, or zenoh dropped its "
                        "link) before it counts as lost; a local robot whose process lives is then killed and "
                        "started again (default %(default)g)")


def print_summary(s: dict, file=sys.stdout) -> None:
    w = lambda m="": print(m, file=file)  # noqa: E731
    loss = s["loss"] or "none"
    if s.get("loss_final", s["loss"]) != s["loss"]:
        loss += f" (then {s['loss_final'] or 'none'})"
    w(f"pherocom swarm: {s['env']}, {s['robots_total']} robot processes over zenoh, strategies {s['strategies']}, "
      f"r_t = {s['radius']}, loss {loss}")
    w(f"  {s['duration_s']:.1f} s wall, {s['sim_seconds']:.1f} s simulated; task-points: {s['task_points']}; "
      f"robot-steps: {s['robot_steps']}")
    b = s.get("steps_budget")
    if b:
        w(f"  step budget {b['steps']} per robot, reached by {b['robots_reached']}/{s['robots_total']}: task-points "
          f"{b['task_points_at_first']} when the first robot reached it (sim {b['sim_time_first'] or 0:.1f} s), "
          f"{b['task_points_at_last']} when the last did (sim {b['sim_time_last'] or 0:.1f} s)")
    w(f"  {'id':>3} {'pid':>7} {'alive':>5} {'steps':>6} {'steps/s':>7} {'dissem':>7} {'aggreg':>7} {'bytes sent':>11} "
      f"{'bytes aggr':>11}")
    for p in s["per_robot"]:
        w(f"  {p['id']:>3} {str(p['pid']):>7} {('yes' if p['alive'] else 'NO'):>5} {p['steps']:>6} "
          f"{(p['steps_per_s'] or 0):>7.1f} {p['disseminations']:>7} {p['aggregations']:>7} {p['bytes_sent']:>11} "
          f"{p['bytes_received']:>11}")
    far = [f"{p['id']} (pid {p['pid']} on {p['host'] or '?'})" for p in s["per_robot"] if p.get("remote")]
    if far:
        w(f"  robots on other hosts: {', '.join(far)}")
    d = s["dropped"]
    w(f"  bytes per dissemination: {s['bytes_per_dissemination']:.1f}; per aggregation: {s['bytes_per_aggregation']:.1f} "
      f"(per accepted message), {s['bytes_aggregated_per_cycle']:.1f} per robot cycle")
    va = s.get("vibit_auth") or {}
    w("  ViBIT frames: " + (f"signed (ed25519, {va['bytes_per_frame']} bytes: {100 * va['signature_share']:.1f}% of "
                              f"a dissemination; unsigned {va['bytes_per_dissemination_unsigned']:.1f})"
                              if va.get("signed") else "unsigned (origins vouched by the router; --sign-frames signs them)"))
    w(f"  dropped: {', '.join(f'{k} {v}' for k, v in d.items())}")
    full = {p["id"]: p["ring_full"] for p in s["per_robot"] if p.get("ring_full")}
    if full:
        w(f"  receive ring full at a drain (older messages may be lost uncounted): {full}")
    if s.get("error"):
        w(f"  error: {s['error']}")
    w(f"  results in {s['run_dir']}")


def swarm_main(args: argparse.Namespace) -> int:
    from pherocom.world.specs import SwarmSpec

    launcher = Launcher(SwarmSpec.from_args(args), LaunchOptions.from_args(args))
    summary = launcher.run()
    if summary is None:
        return 1
    if args.json:
        json.dump(summary, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        print_summary(summary)
    sys.stdout.flush()
    if launcher.signal_received:
        return SIGNAL_EXIT.get(launcher.signal_received, 1)
    return 1 if launcher.error else 0


def run_swarm_quietly(spec) -> dict:
    """One swarm run in this process for ``pherocom reproduce`` (tools/report/): no progress lines;
    a failure is its SwarmError. In-process is safe: the children are forked from a fresh fork server
    (or exec'd), not from this process and its threads, and the launcher restores the signal handlers
    it sets."""
    from .swarm import run_swarm

    return run_swarm(spec, LaunchOptions(quiet=True), log=lambda _m: None)


def _read_join(a: argparse.Namespace) -> dict | None:
    """``pherocom robot --join FILE``: fills --run, --connect and --id from the launcher's join file."""
    if not a.join:
        if not (a.run and a.connect):
            raise UsageError("need --join FILE (the launcher's RUN_DIR/auth/join_robot_ID.json), or --connect and --run")
        return None
    from pherocom.transport.credentials import CredentialError, read_private

    try:
        d = read_private(a.join)
    except CredentialError as e:
        raise UsageError(str(e)) from None
    if d.get("join") is None or not d.get("run"):
        raise UsageError(f"{a.join} is not a join file (RUN_DIR/auth/join_robot_ID.json)")
    if a.id is not None and a.id != d.get("id"):
        raise UsageError(f"{a.join} is robot {d.get('id')}'s join file, not robot {a.id}'s")
    a.id, a.run = d["id"], a.run or d["run"]
    a.connect = a.connect or list(d.get("connect") or [])
    if not a.connect:
        raise UsageError("the launcher listens on a wildcard address: give --connect tcp/<its address>:<port>")
    return d


def _robot_main(a: argparse.Namespace) -> int:
    from . import robot as process

    if a.id is None and not a.join:
        raise UsageError("need --id ID (or --join FILE)")
    if a.id is not None and a.id < 0:
        raise UsageError(f"--id must be >= 0, got {a.id}")
    if not (a.give_up >= 0 and math.isfinite(a.give_up)):
        raise UsageError(f"--give-up must be >= 0 seconds (0 = never), got {a.give_up}")
    if a.out:
        from pathlib import Path

        from pherocom.tools.paths import make_out_dir

        make_out_dir(Path(a.out))  # a bad --out is found now, not after the run
    join = _read_join(a)  # --join FILE: run, endpoint, id, zenoh credential and ViBIT key in one file
    auth = (a.auth or a.join) if join else a.auth
    key = a.key or (a.join if join and "seed" in join else None)
    return process.run(RobotOptions(a.id, run=a.run, mode=a.mode, give_up=a.give_up, auth=auth, connect=tuple(a.connect),
                                    out=a.out, cfg=a.cfg, key=key))


def _child(module: str):
    def run(args: argparse.Namespace) -> int:
        import importlib

        return importlib.import_module(module).main(args.child_args)

    return run


def add_swarm_commands(subparsers) -> None:
    """Register ``swarm``, ``ctl``, ``bench-swarm`` and the hidden ``_world`` / ``_robot``."""
    p = subparsers.add_parser("swarm", help="run a distributed swarm: one process per robot over zenoh",
                              description="Run a swarm of robot processes, a pymunk world server and an embedded "
                                          "zenoh router on this host; write the run directory.")
    add_swarm_arguments(p)
    p.set_defaults(func=swarm_main)
    from .ctl import add_ctl_command

    add_ctl_command(subparsers)
    from .bench_swarm import add_bench_command

    add_bench_command(subparsers)
    r = subparsers.add_parser(
        "robot", help="join a swarm from another host: run one of its --remote robots here",
        description="Run one robot process of a swarm whose launcher (pherocom swarm --remote K --listen ...) runs "
                    "on another host. The robot fetches the run's configuration from the launcher, runs the same "
                    "model as the local robots and ends when the launcher stops the run, on Ctrl-C, or after "
                    "--give-up seconds without the world.")
    r.add_argument("--join", default=None, metavar="FILE",
                   help="the launcher's RUN_DIR/auth/join_robot_ID.json, copied here (mode 0600): run, endpoint, id, "
                        "this robot's zenoh credential and ViBIT key")
    r.add_argument("--auth", default=None, metavar="FILE",
                   help="this robot's zenoh credential file only (default: the join file's)")
    r.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="the launcher's zenoh endpoint, e.g. tcp/10.0.0.1:7447 (default: the join file's)")
    r.add_argument("--run", default=None, help="the run id (default: the join file's)")
    r.add_argument("--id", type=int, default=None, help="the robot id, one of the launcher's --remote ids")
    r.add_argument("--out", default=None, help="write robot_<id>.json and heatmap_<id>.npy here at the end")
    r.add_argument("--give-up", type=float, default=GIVE_UP_S,
                   help="wall seconds without the world before the robot ends (default 60; 0 = never)")
    r.add_argument("--mode", choices=("client", "peer"), default="client", help="zenoh mode (default client)")
    r.add_argument("--cfg", default=None, help="zenoh JSON5 config file")
    r.add_argument("--key", default=None, metavar="FILE",
                   help="this robot's ViBIT signing key (a copy of the launcher's RUN_DIR/keys/robot_ID.key, mode 0600)")
    r.set_defaults(func=_robot_main)
    for name, module in (("_world", "pherocom.world.server"), ("_robot", "pherocom.deploy.robot")):
        c = subparsers.add_parser(name, add_help=False)
        c.add_argument("child_args", nargs=argparse.REMAINDER)
        c.set_defaults(func=_child(module))
