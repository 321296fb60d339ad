"""``pherocom mass`` and ``pherocom bench``: the lockstep engine from the shell.

``--out DIR`` writes a mass run directory (summary.json, runs.csv, seed_NNNN.npz or with
``--format csv`` seed_NNNN/, and PNGs unless ``--no-plots``): world/rundir.py has its layout.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

from pherocom.agent.vibit_rule import DEFAULT_GAP, DEFAULT_PERIOD, DEFAULT_REPEAT, VIBIT_VARIANTS
from pherocom.agent.errors import UsageError
from pherocom.tools.paths import make_out_dir
from pherocom.world import rundir


def add_model_args(p: argparse.ArgumentParser, *, env: str = "E1", robots: int | None = None,
                   strategies: str = "552", radius: str = "6", seeds: int | None = 30,
                   seeds_help: str = "number of seeds (default %(default)s)") -> None:
    g = p.add_argument_group("model")
    g.add_argument("--env", default=env, help="environment: E1 E2 E3 E1x2 E2x2 E3x2 E4 (default %(default)s)")
    g.add_argument("--map", metavar="FILE", help="a map file ('#' wall, '.' free) instead of --env")
    g.add_argument("--rooms", metavar="FILE", help="room labels CSV for --map (default: FILE's .rooms.csv, else automatic)")
    g.add_argument("--robots", type=int, default=robots, help="robots (default: 3, or 12 on E4)")
    g.add_argument("--strategies", default=strategies, help="strategy code, one digit per robot, cycling (default %(default)s)")
    g.add_argument("--radius", default=radius, help="transmission radius 0..20 or inf (default %(default)s)")
    g.add_argument("--iaca", action="store_true", help="IACA-DI: one shared centralised map instead of gossip")
    g.add_argument("--steps", type=int, help="steps per run (default per environment: 10000, 40000, 120000)")
    g.add_argument("--beta", type=float, help="evaporation rate (default per environment: 0.005 or 0.001)")
    g.add_argument("--seeds", type=int, default=seeds, help=seeds_help)
    g.add_argument("--seed-start", type=int, default=1, help="first seed (default 1)")
    g.add_argument("--workers", type=int, default=None, help="threads (default: all cores)")
    g.add_argument("--replay", choices=("authors",), help="authors: replay the authors' published runs seed for "
                   "seed (their generator and arithmetic; E1 with 3 robots only; seed j = their run j)")
    g.add_argument("--exclusive-cells", action="store_true",
                   help="robots also avoid the cells other robots stand on, as the swarm's discs do (the paper's "
                   "rule excludes only cells claimed earlier in the step, so robots may swap or pass through)")
    g.add_argument("--radio", default="disc", metavar="MODEL",
                   help="radio model (agent/radio.py): disc (the paper's, default), los (no wall between the two "
                        "robots) or multiwall[:n=2,wall=6.9,shadow=0] (path loss per distance and wall, longer frames "
                        "lost more often); a frame the radio loses counts as dropped.radio")
    add_fault_args(p)


def add_fault_args(p: argparse.ArgumentParser) -> None:
    """The faults of a mass run (world/faults.py): what the swarm's --loss/--latency/--kill/--add do, in steps."""
    g = p.add_argument_group("faults (world/faults.py)")
    g.add_argument("--loss", default="", help="link loss: P (independent, per message and receiver) or "
                   "ge:P_GB,P_BG[,LOSS_G,LOSS_B] (Gilbert-Elliott per link), as the swarm's --loss")
    g.add_argument("--latency", type=int, default=0, help="messages arrive this many global steps late (default 0)")
    g.add_argument("--fail", action="append", default=[], metavar="N@STEP",
                   help="the N highest-numbered robots present stop for good at global step STEP (repeatable)")
    g.add_argument("--join", action="append", default=[], metavar="N@STEP",
                   help="N more robots join at global step STEP (--robots counts those at the start; repeatable)")


def add_mass_commands(sub) -> None:
    p = sub.add_parser("mass", help="lockstep mass experiment over many seeds",
                       description="Run the lockstep engine over many seeds and summarise.")
    add_model_args(p)
    v = p.add_argument_group("ViBIT variant and bytes (world/vibit.py)")
    v.add_argument("--vibit", choices=VIBIT_VARIANTS, default="full",
                   help="full = the paper's whole window (default); delta = the cells new since the last send; "
                        "sync = a delta kept exact by acknowledgements riding on the broadcasts")
    v.add_argument("--delta-period", type=int, default=DEFAULT_PERIOD,
                   help="delta: a full window every N messages besides (default %(default)s = never)")
    v.add_argument("--delta-gap", type=int, default=DEFAULT_GAP,
                   help="delta: steps unheard before a robot is new: full windows (default %(default)s)")
    v.add_argument("--delta-repeat", type=int, default=DEFAULT_REPEAT,
                   help="delta: messages in a row that carry a rise (default %(default)s)")
    v.add_argument("--bytes-every", type=int, default=0,
                   help="count the wire bytes of 1 dissemination in K, hash-sampled (default 0 = no count)")
    v.add_argument("--frame-loss", type=float, default=0.0, help="loss per 100-byte frame (default 0)")
    v.add_argument("--qbits", type=int, default=None, help="wire precision of the byte count (default: from beta)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", metavar="DIR", help="write summary, per-seed arrays and PNGs to DIR")
    p.add_argument("--format", choices=("npz", "csv"), default="npz", help="array format in --out (default npz)")
    p.add_argument("--trails", action="store_true", help="record every robot's cell per step")
    p.add_argument("--no-plots", action="store_true", help="skip PNG pictures in --out")
    p.add_argument("--viewer", metavar="rrd:PATH", help="log the first seed's run to a rerun recording")
    p.set_defaults(func=cmd_mass)

    b = sub.add_parser("bench", help="throughput and memory benchmark of the mass engine",
                       description="Robot-steps per second of the lockstep engine (default: E4, 12 robots, 552, r_t = 13).")
    add_model_args(b, env="E4", robots=12, strategies="552", radius="13", seeds=None,
                   seeds_help="number of seeds (default: 20 at 12 robots; 240 / robots for larger teams, "
                              "at least one per worker)")
    b.add_argument("--vibit", choices=VIBIT_VARIANTS, default=None,
                   help="ViBIT variant (default full; with --profile: full and sync)")
    b.add_argument("--bytes-every", type=int, default=0,
                   help="count the wire bytes of 1 dissemination in K (default 0 = no count)")
    b.add_argument("--profile", nargs="?", const="12,100,1000", metavar="TEAMS",
                   help="cycle counters per phase of the kernel, ns per robot-step, at these team sizes "
                        "(default 12,100,1000; one seed each, --steps or 240,000 robot-steps)")
    b.add_argument("--vs-c", metavar="PATH", help="time the authors' C simulator (its binary, or a folder of its "
                   "sources, built with gcc -O2) and pherocom mass (one core) at equal work, in turn")
    b.add_argument("--c-args", default="", help="--vs-c: the C binary's arguments, for the same configuration")
    b.add_argument("--pairs", type=int, default=2, help="--vs-c: C/pherocom pairs timed (default %(default)s)")
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=cmd_bench)


class _Collector:
    """Thread-safe sink for finished runs, so an interrupt keeps every finished seed. ``light``
    keeps a run without its heatmaps and trails (the benchmark needs only its numbers)."""

    def __init__(self, progress=None, also=None, light: bool = False) -> None:
        self.results = []
        self.lock = threading.Lock()
        self.progress = progress
        self.also = also
        self.light = light

    def __call__(self, r) -> None:
        if self.also is not None:
            self.also(r)
        if self.light:
            import numpy as np

            r = replace(r, heatmaps=np.zeros((0, *r.heatmaps.shape[1:]), np.float32), trails=None)
        with self.lock:
            self.results.append(r)
        if self.progress is not None:
            self.progress.advance()

    def sorted(self):
        with self.lock:
            return sorted(self.results, key=lambda r: r.seed)


class _StepCounter:
    """Robot-steps done by all runs so far, finished or not (progress and interrupted benchmarks)."""

    def __init__(self, robots: int, progress=None) -> None:
        self.robots = robots
        self.robot_steps = 0
        self.lock = threading.Lock()
        self.progress = progress

    def __call__(self, steps: int) -> None:
        with self.lock:
            self.robot_steps += steps * self.robots
        if self.progress is not None:
            self.progress.advance(0, work=steps * self.robots)


def _sigterm_as_interrupt() -> None:
    def handler(signum, frame):
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, handler)


def _progress(total: int, label: str, work_total: float | None = None):
    try:
        from pherocom.tools.progress import Progress
    except ImportError:
        return None
    return Progress(total, label, work_total=work_total)


def execute(cfg, workers=None, label="mass", on_result=None, light=False):
    """Run all seeds; returns (results, wall_seconds, interrupted, robot_steps_done).

    The progress bar counts finished seeds and moves with the robot-steps done inside running
    ones (its ETA too), so a long run of a large team shows progress before its first seed ends.
    An interrupt stops the running seeds within a chunk (about half a second) and keeps the
    finished ones."""
    from pherocom.world.mass import run_many, warm_up

    warm_up(cfg)  # before the clock starts
    prog = _progress(len(cfg.seeds), label, work_total=len(cfg.seeds) * cfg.n_steps * cfg.n_robots)
    sink = _Collector(prog, on_result, light)
    count = _StepCounter(cfg.n_robots, prog)
    t0 = time.perf_counter()
    interrupted = False
    try:
        for _ in run_many(cfg, workers=workers, on_result=sink, on_steps=count):
            pass
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if prog is not None:
            prog.close()
    return sink.sorted(), time.perf_counter() - t0, interrupted, count.robot_steps


def cmd_mass(args: argparse.Namespace) -> int:
    from pherocom.world.mass import MassConfig, summarize

    cfg = MassConfig.from_args(args)
    if args.viewer:
        from pherocom.tools.rerun_log import check_usable

        if not args.viewer.startswith("rrd:"):
            raise UsageError(f"--viewer {args.viewer!r}: the mass engine records to a file, use rrd:PATH")
        check_usable(args.viewer)  # before the runs, not after them
        cfg = replace(cfg, record_trails=True)  # the recording shows the trails
    cfg.check_trails_memory()
    if args.out is not None and not args.out.strip():
        raise UsageError("--out is empty: give a folder")
    out = Path(args.out) if args.out else None
    if out is not None:
        make_out_dir(out)
    _sigterm_as_interrupt()
    save = (lambda r: write_seed(out, cfg, r, args.format)) if out is not None else None
    results, wall, interrupted, _ = execute(cfg, args.workers, on_result=save)
    if not results:
        print("pherocom mass: interrupted before any run finished; nothing to write", file=sys.stderr)
        return 130
    summary = summarize(cfg, results, wall, stated_radius(args))
    summary["interrupted"] = interrupted
    if out is not None:
        write_summary(out, results, summary, plots=not args.no_plots)
    failed = False
    if args.viewer:
        from pherocom.tools.rerun_log import log_mass_run

        try:
            log_mass_run(results[0], cfg.gridmap, args.viewer[len("rrd:"):])
        except (OSError, RuntimeError) as e:  # checked before the runs, but the disk may have changed since
            print(f"pherocom mass: error: cannot write the recording {args.viewer}: {e}", file=sys.stderr)
            failed = True
    if args.json:
        print(json.dumps(summary))
    else:
        print(_human(summary, out))
    if interrupted:
        print(f"pherocom mass: interrupted; kept {len(results)} of {len(cfg.seeds)} seeds", file=sys.stderr)
        return 130
    return 1 if failed else 0


def stated_radius(args: argparse.Namespace) -> int | str:
    """--radius as the summary shows it (beside IACA-DI too, which ignores it)."""
    from pherocom.agent.radius import Radius

    return Radius.parse(args.radius, iaca=False).label


def _human(s: dict, out: Path | None) -> str:
    tp = s["task_points"]
    lines = [
        f"{s['env']}  robots={s['robots']}  strategies={s['strategies']}  radius={s['radius']}"
        f"{'  IACA-DI' if s['iaca'] else ''}{'  replay=' + s['replay'] if s.get('replay') else ''}"
        f"  steps={s['steps']}  seeds={len(s['seeds'])}",
        f"task-points   {tp['mean']:.2f} ± {tp['sd']:.2f} (sd), se {tp['se']:.2f}",
        f"aggregations  {s['aggregations']['mean']:.1f}    cells received {s['cells_received']['mean']:.1f}",
        f"speed         {s['robot_steps_per_second'] or 0:,.0f} robot-steps/s, {s['wall_seconds']:.2f} s wall",
    ]
    v = s.get("vibit") or {}
    if v.get("bytes_per_dissemination"):
        b, sampled = v["bytes_per_dissemination"], v["bytes_every"] > 1
        lines.append(f"bytes         {b['mean']:,.1f} per dissemination signed, "
                     f"{v['bytes_per_dissemination_unsigned']['mean']:,.1f} unsigned, se {b['se']:.1f} over seeds"
                     + (f"; 1 in {v['bytes_every']} counted: sampling se {v['bytes_sampling_se']:.1f}" if sampled else ""))
    if "radio" in s:
        lines.append(f"radio         {s['radio']}: {s['dropped']['radio']['mean']:,.1f} frames lost per run (dropped.radio)")
    pub = s.get("published")
    if pub:
        lines.append(f"replay        {pub['matches']} of {pub['compared']} seeds equal the authors' published task-points")
    if out is not None:
        lines.append(f"written to    {out}")
    return "\n".join(lines)


def write_seed(out: Path, cfg, r, fmt: str = "npz") -> None:
    """One seed's arrays, written the moment the run finishes (an interrupt keeps them)."""
    rundir.write_mass_seed(out, r, cfg.gridmap.free, cfg.gridmap.rooms, fmt)


def write_summary(out: Path, results, summary: dict, plots: bool = True) -> None:
    """runs.csv and summary.json (atomically), then the pictures."""
    rundir.write_mass_summary(out, [r.as_dict() for r in results], summary)
    if plots:
        try:
            from pherocom.tools.plots import write_run_pictures
        except ImportError:
            return
        write_run_pictures(out)


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _rss_mib() -> float | None:
    """Resident memory now (Linux), or None."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return None


BENCH_SEEDS = 20  # at 12 robots; larger teams get about BENCH_ROBOT_RUNS / robots
BENCH_ROBOT_RUNS = 240
ONE_CORE_SECONDS = 30.0  # the one-core timing run stops after the first chunk past this


def bench_seeds(robots: int, workers: int) -> int:
    """Default seeds of ``pherocom bench``: 20 at 12 robots, 240 / robots above, at least one per worker."""
    return max(1, min(BENCH_SEEDS, max(workers, round(BENCH_ROBOT_RUNS / max(1, robots)))))


def cmd_bench_extra(args: argparse.Namespace) -> int:
    """``bench --profile`` (tools/bench_mass.py: ns per robot-step per phase) and ``bench --vs-c``."""
    from pherocom.tools import bench_mass as bm
    from pherocom.world.mass import MassConfig

    if args.seeds is None:
        args.seeds = 1 if args.profile else 2
    variants = (args.vibit,) if args.vibit else bm.PROFILE_VARIANTS
    args.vibit = args.vibit or "full"
    cfg = MassConfig.from_args(args)
    if args.profile:
        rows = bm.profile_table(cfg, bm.parse_teams(args.profile), variants, args.steps)
        print(json.dumps(rows) if args.json else bm.format_profile(rows))
        return 0
    report = bm.vs_c(cfg, bm.c_command(args.vs_c, args.c_args), max(1, args.pairs))
    if args.json:
        print(json.dumps(report))
    else:
        print(f"C         {report['c_command']}\npherocom  {report['pherocom_command']}\n"
              f"robot-steps {report['robot_steps']:,} each")
        for k, p in enumerate(report["pairs"], 1):
            print(f"pair {k}: C {p['c_cpu_s']:.2f} s CPU, pherocom {p['pherocom_cpu_s']:.2f} s CPU: ratio {p['ratio']}")
    return 0


def radio_list(args: argparse.Namespace) -> list[str]:
    from pherocom.agent.radio import split_specs

    return split_specs(getattr(args, "radio", None))


def cmd_bench_radio(args: argparse.Namespace) -> int:
    """``bench --radio disc,los,multiwall``: ns per robot-step of each model, in turn (tools/bench_mass.py)."""
    from pherocom.tools import bench_mass as bm
    from pherocom.tools.progress import Progress
    from pherocom.world.mass import MassConfig

    specs = radio_list(args)
    args.radio, args.vibit = specs[0], args.vibit or "full"
    args.seeds = args.seeds or 1
    cfg = MassConfig.from_args(args)
    _ = [replace(cfg, radio=spec) for spec in specs]  # a bad model is named before any work
    with Progress(bm.RADIO_ROUNDS * len(specs), "bench --radio") as bar:
        report = bm.radio_table(cfg, specs, args.steps, on_run=bar.advance, stated_radius=stated_radius(args))
    print(json.dumps(report) if args.json else bm.format_radio(report))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """Throughput on all cores, then on one core, plus memory."""
    from pherocom.world.mass import MassConfig, Stopped, default_workers, engine_bytes, run_one, summarize

    if args.profile or args.vs_c:
        return cmd_bench_extra(args)
    if len(radio_list(args)) > 1:
        return cmd_bench_radio(args)
    args.vibit = args.vibit or "full"
    workers = args.workers or default_workers()
    if args.seeds is None:
        args.seeds = bench_seeds(args.robots or 12, workers)
    cfg = MassConfig.from_args(args)
    mem = engine_bytes(cfg)
    _sigterm_as_interrupt()
    from pherocom.world.mass import warm_up

    warm_up(cfg)
    rss0 = _rss_mib()
    results, wall, interrupted, done = execute(cfg, workers, label="bench", light=True)
    n = cfg.n_robots
    if done == 0:
        print("pherocom bench: interrupted before any step was timed", file=sys.stderr)
        return 130
    s = summarize(cfg, results, wall, stated_radius(args)) if results else None
    at_once = min(workers, len(cfg.seeds))
    # one core: the runs' own timings (each run is timed inside its thread) are inflated by
    # sharing cores, so time one more run alone (at most about ONE_CORE_SECONDS) unless interrupted
    one_steps = None
    if interrupted:
        single = (cfg.n_steps * n / results[0].wall_seconds) if results else done / (wall * at_once)
    else:
        try:
            r = run_one(cfg, cfg.seeds[0], max_seconds=ONE_CORE_SECONDS)
            one_steps = r.steps
            single = r.steps * n / r.wall_seconds
        except (KeyboardInterrupt, Stopped):
            interrupted = True
            single = (cfg.n_steps * n / results[0].wall_seconds) if results else done / (wall * at_once)
    report = {
        "config": f"{cfg.gridmap.name} robots={n} strategies={cfg.scenario.strategies} radius={stated_radius(args)}"
                  f"{' iaca' if cfg.scenario.radius.iaca else ''}{f' replay={cfg.replay}' if cfg.replay else ''}"
                  f"{f' radio={cfg.radio}' if cfg.radio != 'disc' else ''}"
                  f" steps={cfg.n_steps} seeds={len(results)}",
        "workers": workers,
        "cpus": os.cpu_count(),
        "robot_steps": done,
        "wall_seconds": round(wall, 3),
        "robot_steps_per_second": round(done / wall) if wall > 0 else 0,
        "robot_steps_per_second_one_core": round(single),
        "ns_per_robot_step_one_core": round(1e9 / single, 1),
        "peak_rss_mib": round(_peak_rss_mib(), 1),
        "task_points_mean": round(s["task_points"]["mean"], 2) if s else None,
        "interrupted": interrupted,
        # added for large teams: what was run, and what the memory is made of
        "runs_finished": len(results),
        "runs_planned": len(cfg.seeds),
        "one_core_steps": one_steps,
        "rss_before_runs_mib": None if rss0 is None else round(rss0, 1),
        "engine_mib_per_run": round(mem["total"] / 2**20, 2),
        "engine_grids_mib_per_run": round(mem["grids"] / 2**20, 2),
        "engine_bytes_per_robot": round(mem["total"] / n),
        "runs_at_once": at_once,
        "load_average_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
    }
    if args.json:
        print(json.dumps(report))
    else:
        for k, v in report.items():
            print(f"{k:34s} {v:,}" if isinstance(v, (int, float)) and not isinstance(v, bool) else f"{k:34s} {v}")
    return 130 if interrupted else 0
