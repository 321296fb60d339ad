"""``pherocom swarm`` and ``pherocom robot``: arguments, options, the printed summary, and the
registration of the swarm's commands (``swarm``, ``robot``, ``ctl``, ``bench-swarm`` and the
hidden ``_world`` / ``_robot`` child entry points). The launcher itself is deploy/swarm.py."""

from __future__ import annotations

import argparse
import json
import math
import sys

from pherocom.agent.errors import UsageError
from .specs import check_loss, check_partition, parse_add, parse_at, parse_partition_at, parse_pause, parse_robot_at
from .swarm import SIGNAL_EXIT, Launcher


def _radius(text: str):
    from pherocom.agent.params import ModelError
    from pherocom.agent.vibit import parse_radius

    try:
        return parse_radius(text)
    except ModelError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_swarm_arguments(p: argparse.ArgumentParser) -> None:
    from pherocom.transport.zconf import add_zenoh_args

    g = p.add_argument_group("swarm")
    src = g.add_mutually_exclusive_group()
    src.add_argument("--env", default="E1", help="environment E1 E2 E3 E1x2 E2x2 E3x2 E4 (default E1)")
    src.add_argument("--map", dest="map_path", metavar="FILE", help="a map file ('#' wall, '.' free) instead of --env")
    g.add_argument("--robots", type=int, default=3, help="robot processes (default 3)")
    g.add_argument("--strategies", default="552", help="strategy code, one digit per robot, cycling (default 552)")
    g.add_argument("--radius", type=_radius, default=6, help="transmission radius r_t in cells, 0..20 or inf (default 6)")
    g.add_argument("--duration", type=float, default=60.0, help="wall-clock seconds to run; 0 = until stopped (default 60)")
    g.add_argument("--speedup", type=float, default=20.0, help="simulated seconds per wall second (default 20)")
    g.add_argument("--loss", default="", help="packet loss: P (Bernoulli) or ge:P_GB,P_BG[,LOSS_G,LOSS_B] (default none)")
    g.add_argument("--latency", default="", help="delivery latency MEAN[,JITTER] in sim seconds or with ms (default none)")
    g.add_argument("--seed", type=int, default=1)
    g.add_argument("--beta", type=float, default=None, help="evaporation rate (default: the environment's)")
    g.add_argument("--out", default=None, help="run directory (default runs/swarm-ENV-TIME)")
    g.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    g.add_argument("--quiet", action="store_true", help="only the ready line and errors on stderr")
    g.add_argument("--viewer", default=None, metavar="SPEC",
                   help="watch live in rerun: spawn | web (prints the address) | rrd:PATH | grpc:URL")
    g.add_argument("--no-plots", action="store_true", help="skip the PNG pictures in the run directory")
    f = p.add_argument_group("failure injection (times in wall seconds after the start)")
    f.add_argument("--kill", action="append", default=[], metavar="ROBOT@SECONDS", help="SIGKILL a robot")
    f.add_argument("--restart", action="append", default=[], metavar="ROBOT@SECONDS", help="restart a robot's process")
    f.add_argument("--add", action="append", default=[], metavar="N@SECONDS", help="add N robots")
    f.add_argument("--pause", action="append", default=[], metavar="ROBOT@SECONDS:DURATION", help="SIGSTOP a robot for a while")
    f.add_argument("--loss-at", action="append", default=[], metavar="SPEC@SECONDS", help="change the loss model")
    f.add_argument("--partition", action="append", default=[], metavar="GROUPS@SECONDS[:DURATION]",
                   help="split the radio network, e.g. 0,1/2@10:30: robots in different groups (the unlisted ones "
                        "form one more) stop hearing each other, healed after DURATION")
    m = p.add_argument_group("emulation")
    m.add_argument("--cell-size", type=float, default=0.1, help="metres per cell (default 0.1)")
    m.add_argument("--robot-speed", type=float, default=0.12, help="robot speed m/s (default 0.12, e-puck)")
    m.add_argument("--physics-hz", type=float, default=20.0, help="physics steps per simulated second (default 20)")
    m.add_argument("--pose-hz", type=float, default=20.0, help="pose broadcasts per wall second (default 20)")
    m.add_argument("--think", type=float, default=0.05, help="robot think time per cycle, sim seconds (default 0.05)")
    m.add_argument("--block", type=float, default=2.0, help="sim seconds without progress before a robot is blocked (default 2)")
    m.add_argument("--tile", type=int, default=10, help="ViBIT region size in cells for key filtering (default 10)")
    m.add_argument("--metric", choices=("cells", "metres"), default="cells", help="radio range metric (default cells)")
    m.add_argument("--range-from", choices=("truth", "stated"), default="truth",
                   help="judge range on the sender's true pose (default) or on the cell it states")
    m.add_argument("--qbits", type=int, default=None, help="wire precision bits (default: from beta, <= 1 evaporation step)")
    m.add_argument("--unsigned-vibit", action="store_true",
                   help="INSECURE: ViBIT frames unsigned and unchecked, so any process on the network can speak as "
                        "any robot (to measure the paper's bytes and the signatures' cost)")
    m.add_argument("--clock-jitter", type=float, default=0.05, help="robot clock rate spread, +/- (default 0.05)")
    m.add_argument("--clock-drift", type=float, default=0.0, help="max clock-rate drift per simulated second (default 0)")
    m.add_argument("--start-delay", type=float, default=1.0, help="max random delay of a robot's first cycle, sim s (default 1)")
    m.add_argument("--map-hz", type=float, default=1.0, help="whole-map publications per robot per wall second (default 1)")
    m.add_argument("--child-mode", choices=("client", "peer"), default="client", help="zenoh mode of the children (default client)")
    m.add_argument("--robot-nice", type=int, default=5, help="nice value of robot processes, so the world and the "
                   "router are never starved (default 5; 0 = same priority)")
    m.add_argument("--spawn", choices=("fork", "exec"), default="fork",
                   help="children forked from a warm fork server (default) or started as fresh interpreters")
    m.add_argument("--ready-timeout", type=float, default=None,
                   help="seconds to wait for every process (default 30 + 1.5 N, plus 300 with --remote)")
    h = p.add_argument_group("robots on other hosts")
    h.add_argument("--remote", type=int, default=0, metavar="K",
                   help="the last K robot ids are not started here: each joins with `pherocom robot --connect "
                        "ENDPOINT --run RUN --id ID` on its own host (the launcher prints the line; use --listen "
                        "on an address the other hosts reach)")
    h.add_argument("--remote-timeout", type=float, default=5.0,
                   help="wall seconds without a status message before a remote robot counts as lost (default 5)")
    add_zenoh_args(p)


def options_from_args(a: argparse.Namespace) -> dict:
    from pherocom.world.maps import ENVIRONMENTS

    if a.map_path is None and a.env not in ENVIRONMENTS:
        raise UsageError(f"unknown environment {a.env!r}; choose one of {', '.join(ENVIRONMENTS)}")
    from pherocom.agent.params import MAX_ROBOTS

    if not 1 <= a.robots <= MAX_ROBOTS:
        raise UsageError(f"--robots must be in 1..{MAX_ROBOTS}, got {a.robots}")
    if not (a.speedup > 0 and math.isfinite(a.speedup)):
        raise UsageError(f"--speedup must be > 0, got {a.speedup}")
    if not (a.duration >= 0 and math.isfinite(a.duration)):
        raise UsageError(f"--duration must be >= 0 seconds, got {a.duration}")
    # every emulation number, checked here: a bad one must not surface later as a child's traceback
    bounds = {"cell_size": (2 * 0.037, 100.0, "metres"), "robot_speed": (1e-3, 100.0, "m/s"),
              "physics_hz": (1.0, 10_000.0, "per simulated second"), "pose_hz": (0.1, 1000.0, "per wall second"),
              "think": (0.0, 3600.0, "simulated seconds"), "block": (0.01, 3600.0, "simulated seconds"),
              "clock_jitter": (0.0, 0.5, "(rate spread, +/-)"), "clock_drift": (0.0, 0.01, "per simulated second"),
              "start_delay": (0.0, 3600.0, "simulated seconds"), "map_hz": (0.0, 100.0, "per wall second (0 = never)"),
              "remote_timeout": (0.1, 3600.0, "wall seconds")}
    for name, (lo, hi, unit) in bounds.items():
        v = getattr(a, name)
        flag = "--" + name.replace("_", "-")
        if name == "cell_size" and math.isfinite(v) and 0 < v <= lo:
            raise UsageError(f"--cell-size {v} m is too small for an e-puck (7.4 cm): use > 0.074")
        if not (math.isfinite(v) and lo <= v <= hi):
            raise UsageError(f"{flag} must be in {lo:g}..{hi:g} {unit}, got {v}")
    if not 1 <= a.tile <= 10_000:
        raise UsageError(f"--tile must be in 1..10000 cells, got {a.tile}")
    if not -20 <= a.robot_nice <= 19:
        raise UsageError(f"--robot-nice must be in -20..19, got {a.robot_nice}")
    if a.ready_timeout is not None and not (math.isfinite(a.ready_timeout) and a.ready_timeout > 0):
        raise UsageError(f"--ready-timeout must be > 0 seconds, got {a.ready_timeout}")
    if a.qbits is not None:
        from pherocom.transport.wire import QBITS_MAX, QBITS_MIN

        if not QBITS_MIN <= a.qbits <= QBITS_MAX:
            raise UsageError(f"--qbits must be in {QBITS_MIN}..{QBITS_MAX}")
    check_loss(a.loss)
    if a.viewer is not None:
        from pherocom.tools.rerun_log import check_usable

        check_usable(a.viewer)
    from pherocom.transport.loss import parse_latency

    try:
        parse_latency(a.latency)
    except ValueError as e:
        raise UsageError(f"--latency: {e}") from None
    loss_at = []
    for s in a.loss_at:
        spec, t = parse_at(s, "--loss-at")
        loss_at.append((check_loss(spec, f"--loss-at {s!r}"), t))
    kill = [parse_robot_at(s, "--kill") for s in a.kill]
    restart = [parse_robot_at(s, "--restart") for s in a.restart]
    add = [parse_add(s) for s in a.add]
    pause = [parse_pause(s) for s in a.pause]
    partition = [parse_partition_at(s) for s in a.partition]
    n_total = a.robots + sum(n for n, _ in add)
    if n_total > MAX_ROBOTS:
        raise UsageError(f"--robots and --add make {n_total} robots; a run has at most {MAX_ROBOTS}")
    for groups, _, _ in partition:
        check_partition(groups, f"--partition {groups!r}", n_total)
    if not 0 <= a.remote <= a.robots:
        raise UsageError(f"--remote must be in 0..--robots ({a.robots}), got {a.remote}")
    first_remote = a.robots - a.remote
    for what, items in (("--kill", kill), ("--restart", restart), ("--pause", pause)):
        for item in items:
            if not 0 <= item[0] < n_total:
                raise UsageError(f"{what}: robot {item[0]} out of range: this run has robots 0..{n_total - 1}")
            if first_remote <= item[0] < a.robots:
                raise UsageError(f"{what}: robot {item[0]} runs on another host (--remote): only its own host "
                                 "can signal it")
    if a.seed < 1:
        raise UsageError(f"--seed must be >= 1 (as for pherocom mass), got {a.seed}")
    if a.out is not None and not a.out.strip():
        raise UsageError("--out is empty: give a folder (or leave it out for runs/swarm-ENV-TIME)")
    if a.duration > 0:  # an event after the end would silently never happen
        times = [(f"--kill {r}@{t:g}", t) for r, t in kill] + [(f"--restart {r}@{t:g}", t) for r, t in restart]
        times += [(f"--add {n}@{t:g}", t) for n, t in add] + [(f"--pause {r}@{t:g}", t) for r, t, _ in pause]
        times += [(f"--loss-at {s}@{t:g}", t) for s, t in loss_at]
        times += [(f"--partition {g}@{t:g}", t) for g, t, _ in partition]
        late = [name for name, t in times if t >= a.duration]
        if late:
            raise UsageError(f"{late[0]} is at or after the end of the run (--duration {a.duration:g}): "
                             "it would never happen")
    return {
        "env": a.env, "map_path": a.map_path, "robots": a.robots, "strategies": a.strategies, "radius": a.radius,
        "duration": a.duration, "speedup": a.speedup, "loss": a.loss, "latency": a.latency, "seed": a.seed,
        "beta": a.beta, "out": a.out, "quiet": a.quiet, "viewer": a.viewer, "plots": not a.no_plots,
        "kill": kill, "restart": restart, "add": add, "pause": pause, "loss_at": loss_at, "partition": partition,
        "cell_size": a.cell_size, "robot_speed": a.robot_speed, "physics_hz": a.physics_hz, "pose_hz": a.pose_hz,
        "think": a.think, "block": a.block, "tile": a.tile, "metric": a.metric, "range_from": a.range_from,
        "qbits": a.qbits, "clock_jitter": a.clock_jitter, "clock_drift": a.clock_drift, "start_delay": a.start_delay,
        "map_hz": a.map_hz, "child_mode": a.child_mode, "spawn": a.spawn, "robot_nice": a.robot_nice, "ready_timeout": a.ready_timeout,
        "remote": a.remote, "remote_timeout": a.remote_timeout, "unsigned_vibit": a.unsigned_vibit,
        "mode": a.mode, "connect": a.connect, "listen": a.listen, "zenoh_cfg": a.cfg,
        "multicast_scouting": a.multicast_scouting,
    }


def print_summary(s: dict, file=sys.stdout) -> None:
    w = lambda m="": print(m, file=file)  # noqa: E731
    loss = s["loss"] or "none"
    if s.get("loss_final", s["loss"]) != s["loss"]:
        loss += f" (then {s['loss_final'] or 'none'})"
    w(f"pherocom swarm: {s['env']}, {s['robots_total']} robot processes over zenoh, strategies {s['strategies']}, "
      f"r_t = {s['radius']}, loss {loss}")
    w(f"  {s['duration_s']:.1f} s wall, {s['sim_seconds']:.1f} s simulated; task-points: {s['task_points']}; "
      f"robot-steps: {s['robot_steps']}")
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
    w(f"  ViBIT frames: " + (f"signed (ed25519, {va['bytes_per_frame']} bytes: {100 * va['signature_share']:.1f}% of "
                              f"a dissemination; unsigned {va['bytes_per_dissemination_unsigned']:.1f})"
                              if va.get("signed") else "UNSIGNED (--unsigned-vibit)"))
    w(f"  dropped: {', '.join(f'{k} {v}' for k, v in d.items())}")
    full = {p["id"]: p["ring_full"] for p in s["per_robot"] if p.get("ring_full")}
    if full:
        w(f"  receive ring full at a drain (older messages may be lost uncounted): {full}")
    if s.get("error"):
        w(f"  error: {s['error']}")
    w(f"  results in {s['run_dir']}")


def swarm_main(args: argparse.Namespace) -> int:
    opts = options_from_args(args)
    launcher = Launcher(opts)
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


def _robot_main(a: argparse.Namespace) -> int:
    from . import robot as process

    if a.id < 0:
        raise UsageError(f"--id must be >= 0, got {a.id}")
    if not (a.give_up >= 0 and math.isfinite(a.give_up)):
        raise UsageError(f"--give-up must be >= 0 seconds (0 = never), got {a.give_up}")
    if a.out:
        from pathlib import Path

        from pherocom.tools.paths import make_out_dir

        make_out_dir(Path(a.out))  # a bad --out is found now, not after the run
    argv = ["--run", a.run, "--id", str(a.id), "--mode", a.mode, "--give-up", str(a.give_up)]
    for ep in a.connect:
        argv += ["--connect", ep]
    if a.out:
        argv += ["--out", a.out]
    if a.cfg:
        argv += ["--cfg", a.cfg]
    if a.key:
        argv += ["--key", a.key]
    return process.main(argv)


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
    r.add_argument("--connect", action="append", required=True, metavar="ENDPOINT",
                   help="the launcher's zenoh endpoint, e.g. tcp/10.0.0.1:7447 (as its waiting line prints)")
    r.add_argument("--run", required=True, help="the run id (as the launcher's waiting line prints)")
    r.add_argument("--id", type=int, required=True, help="the robot id, one of the launcher's --remote ids")
    r.add_argument("--out", default=None, help="write robot_<id>.json and heatmap_<id>.npy here at the end")
    r.add_argument("--give-up", type=float, default=60.0,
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
