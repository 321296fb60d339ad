"""``pherocom sweep`` and ``pherocom reproduce``: argument parsing and output.

    pherocom sweep --env E1,E1x2 --strategies 222,552 --radii 0-20,inf --iaca \\
        --seeds 10 --store sweep.sqlite --csv sweep.csv
    pherocom reproduce --quick --out repro/

Both resume: run the same command again after an interruption.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pherocom.agent.errors import UsageError
from pherocom.agent.vibit_rule import VIBIT_VARIANTS, VibitRule
from pherocom.agent.radio import split_specs

from .paths import check_writable_file, make_out_dir

from . import sweep as sw
from .progress import format_duration
from .store import ResultStore, StoreError


SCHEDULER_HELP = ("run every (setup, seed) as a task on this Dask scheduler's workers (pip install "
                  "'pherocom[cluster]' on every host); the store stays here")


def add_sweep_commands(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep", help="run a parameter sweep of mass experiments (resumable, stored run by run)",
        description="Environments x robot counts x strategy codes x radii x seeds on all cores. Every "
                    "finished run is stored at once; run the same command again to resume.")
    p.add_argument("--env", help="environments, comma-separated (E1,E2,E3,E1x2,E2x2,E3x2,E4)")
    p.add_argument("--robots", help="robot counts, comma-separated (default: the environment's)")
    p.add_argument("--strategies", default="552", help="strategy codes, comma-separated (default 552)")
    p.add_argument("--radii", default=None, help="transmission radii: 0..20, ranges a-b, inf (default 0-20,inf)")
    p.add_argument("--iaca", action="store_true", help="add the centralised IACA-DI baseline")
    p.add_argument("--seeds", default="10", help="N (seeds 1..N) or a list like 1-10,15 (default 10)")
    p.add_argument("--steps", type=int, help="steps per run (default: the environment's)")
    p.add_argument("--beta", type=float, help="evaporation rate (default: the environment's)")
    p.add_argument("--replay", choices=("authors",),
                   help="authors: the authors' runs seed for seed (world.replay; E1 with 3 robots, no IACA-DI)")
    f = p.add_argument_group("faults (world/faults.py; the swarm's --loss/--latency/--kill/--add in steps)")
    f.add_argument("--loss", action="append", metavar="P,P,...|ge:P_GB,P_BG[,LG,LB]",
                   help="link loss levels, one setup each: probabilities like 0,0.1,0.3,0.5, or one "
                        "Gilbert-Elliott spec per flag (repeatable; default none)")
    f.add_argument("--latency", default="0", help="latencies in global steps, one setup each (e.g. 0,1,5; default 0)")
    f.add_argument("--fail", action="append", default=[], metavar="N@STEP",
                   help="in every setup the N highest-numbered robots present stop at global step STEP (repeatable)")
    f.add_argument("--join", action="append", default=[], metavar="N@STEP",
                   help="in every setup N more robots join at global step STEP (repeatable)")
    v = p.add_argument_group("ViBIT variant and bytes (agent/vibit_delta.py, agent/vibit_sync.py, world/vibit.py); "
                             "any of these counts the bytes per dissemination (hash-sampled, --long-csv columns)")
    v.add_argument("--vibit", metavar="full,delta,sync", help="ViBIT variants (full, delta, sync), one setup each (default full)")
    v.add_argument("--qbits", metavar="Q,Q,...", help="wire precisions (bits), one setup each (default: from beta)")
    v.add_argument("--frame-loss", metavar="P,P,...", help="loss per 100-byte frame, one setup each (e.g. 0,0.1,0.3)")
    for flag, what in (("period", "disseminations between two full windows (0 = never)"),
                       ("gap", "steps unheard before a robot is a new neighbour (a full window)"),
                       ("repeat", "messages in a row that carry a cell that rose")):
        v.add_argument(f"--delta-{flag}", type=int, help=f"delta: {what} (default {getattr(VibitRule(), flag)})")
    p.add_argument("--radio", default="disc", metavar="disc,los,multiwall[:n=,wall=,shadow=]",
                   help="radio models (agent/radio.py), one setup each (default disc, the paper's; others add "
                        "_los, _multiwall... to the setup key)")
    p.add_argument("--store", default="sweep.sqlite", help="results store (SQLite; default sweep.sqlite)")
    p.add_argument("--workers", type=int, help="worker threads (default: all cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786", help=SCHEDULER_HELP)
    p.add_argument("--csv", help="export task-points in the paper's layout (one column per setup, one row per seed)")
    p.add_argument("--long-csv", help="export one row per run with every field")
    p.add_argument("--metric", default="task_points",
                   choices=["task_points", "aggregations", "cells_received", "disseminations", "wall_seconds"],
                   help="value in the --csv cells (default task_points)")
    p.add_argument("--keep-maps", action="store_true", help="also store every run's cellsteps and heatmaps")
    p.add_argument("--export-only", action="store_true", help="run nothing; export what the store holds")
    p.add_argument("--dry-run", action="store_true", help="print the plan and the time estimate, run nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the outcome and per-setup statistics as JSON")
    p.set_defaults(func=cmd_sweep)

    q = subparsers.add_parser(
        "reproduce", help="regenerate the paper's evaluation: REPORT.md with figures next to the paper's numbers",
        description="Runs the paper's mass experiments (resumable), then writes OUT/REPORT.md and PNG figures.")
    mode = q.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="fewer seeds and radii (default; ~30 min on 2 cores)")
    mode.add_argument("--full", action="store_true", help="the paper's 100 seeds and every radius (hours)")
    mode.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)  # tests: seconds
    q.add_argument("--out", default="reproduce", help="output folder (default ./reproduce)")
    q.add_argument("--seeds", type=int, help="override the number of seeds of every setup")
    q.add_argument("--steps", type=int, help="override the steps of every run (results then differ from the paper)")
    q.add_argument("--workers", type=int, help="worker threads (default: all cores)")
    q.add_argument("--scheduler", metavar="tcp://HOST:8786",
                   help=SCHEDULER_HELP + " (the E3x2 trails and the figures run here)")
    q.add_argument("--trails", choices=["auto", "swarm", "mass"], default="auto",
                   help="where the E3x2 trails come from (auto: the pymunk swarm if it runs, else the mass engine)")
    q.add_argument("--report-only", action="store_true", help="run nothing; write the report from what is stored")
    q.add_argument("--plan", action="store_true",
                   help="run nothing; print what would run, its time estimate per section and per team")
    q.add_argument("--yes", "-y", action="store_true", help="do not ask before a run of more than an hour")
    q.add_argument("--no-progress", action="store_true", help="no progress bar")
    q.set_defaults(func=cmd_reproduce)


def _err(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _open_store(path: str | Path) -> ResultStore:
    try:
        return ResultStore(path)
    except StoreError as e:
        raise UsageError(str(e)) from None


def _workers(n: int | None) -> int | None:
    if n is not None and n < 1:
        raise UsageError(f"--workers must be >= 1, got {n}")
    return n


def _executor(args):
    """None (local threads) or a DaskExecutor for --scheduler; the address is checked first (exit 2)."""
    if getattr(args, "scheduler", None) is None:
        return None
    from . import cluster

    cluster.normalise_address(args.scheduler)
    if args.workers is not None:
        raise UsageError("--workers sets local threads; with --scheduler each `dask worker --nthreads` decides")
    return cluster.connect(args.scheduler)


def _cluster_errors() -> tuple[type[BaseException], ...]:
    try:
        from .cluster import ClusterError
    except ImportError:  # pragma: no cover
        return ()
    return (ClusterError,)


def _sweep_setups(args) -> tuple[list[sw.Setup], tuple[int, ...]]:
    if not args.env:
        raise UsageError("--env is required (e.g. --env E1 or --env E1,E1x2)")
    envs = sw.parse_envs(args.env)
    robots = sw.parse_ints(args.robots, "robots") if args.robots else [None]
    codes = sw.parse_codes(args.strategies)
    radii = sw.parse_radii(args.radii if args.radii is not None else ("" if args.iaca else "0-20,inf"), args.iaca)
    if args.steps is not None and args.steps < 1:
        raise UsageError(f"--steps must be >= 1, got {args.steps}")
    seeds = sw.parse_seeds(args.seeds)
    from pherocom.world.faults import parse_event

    losses = sw.parse_losses(getattr(args, "loss", None))
    latencies = sw.parse_ints(str(getattr(args, "latency", "0")), "latency", lo=0)
    fail = tuple(parse_event(e, "--fail") for e in getattr(args, "fail", ()))
    join = tuple(parse_event(e, "--join") for e in getattr(args, "join", ()))
    return sw.grid(envs, robots, codes, radii, args.steps, args.beta, args.replay, losses, latencies, fail, join,
                   _vibits(args), split_specs(getattr(args, "radio", None))), seeds


def _vibits(args) -> list[sw.Vibit]:
    """The --vibit x --qbits x --frame-loss points (bytes counted when any ViBIT flag is given)."""
    names = ("vibit", "qbits", "frame_loss", "delta_period", "delta_gap", "delta_repeat")
    if all(getattr(args, k, None) is None for k in names):
        return [sw.Vibit()]
    variants = [v.strip() for v in (args.vibit or "full").split(",")]
    for v in variants:
        if v not in VIBIT_VARIANTS:
            raise UsageError(f"--vibit: {v!r} is not a variant ({', '.join(VIBIT_VARIANTS)})")
    qbits = [None] if args.qbits is None else sw.parse_ints(args.qbits, "qbits", lo=1)
    try:
        losses = [float(x) for x in (args.frame_loss or "0").split(",")]
    except ValueError:
        raise UsageError(f"--frame-loss: {args.frame_loss!r} is not a list of probabilities") from None
    if any(not 0 <= p < 1 for p in losses):
        raise UsageError(f"--frame-loss: each loss must be in [0, 1), got {args.frame_loss}")
    given = {k: getattr(args, f"delta_{k}") for k in ("period", "gap", "repeat")
             if getattr(args, f"delta_{k}") is not None}  # the others: the rule's defaults
    return [sw.Vibit(VibitRule(v, **given), q, p, count_bytes=True) for v in variants for q in qbits for p in losses]


def _export(store: ResultStore, args, keys) -> None:
    """Write --csv / --long-csv; a path that cannot be written is a UsageError (the runs stay stored)."""
    for path, write, what in ((args.csv, lambda: sw.export_wide(store, args.csv, keys, args.metric),
                               "seed rows, paper layout: one column per setup"),
                              (args.long_csv, lambda: sw.export_long(store, args.long_csv, keys), "runs")):
        if not path:
            continue
        try:
            n = write()
        except OSError as e:
            raise UsageError(f"cannot write {path}: {e.strerror or e}; the runs are stored in {args.store}") from None
        _err(f"pherocom sweep: wrote {path} ({n} {what})")


def cmd_sweep(args) -> int:
    if args.export_only:
        args.scheduler = None  # runs nothing
    return _with_executor(args, "sweep", _cmd_sweep, args.store)


def _with_executor(args, name: str, body, store) -> int:
    """Run ``body(args, executor)`` with the --scheduler's executor (None: local threads), closed
    at the end; a cluster that fails is one line, exit 1, and what was stored stays."""
    try:
        ex = _executor(args)
    except _cluster_errors() as e:
        _err(f"pherocom {name}: error: {e}")
        return 1
    try:
        return body(args, ex)
    except _cluster_errors() + ((sw.SweepError,) if ex is not None else ()) as e:
        _err(f"pherocom {name}: error: {e}; the finished runs are stored in {store}, run again to resume")
        return 1
    finally:
        if ex is not None:
            ex.close()


def _cmd_sweep(args, ex) -> int:
    workers = ex.workers if ex is not None else (_workers(args.workers) or sw.default_workers())
    if args.export_only:
        if not Path(args.store).exists():
            raise UsageError(f"no results store at {args.store}")
        store = _open_store(args.store)
        keys = [s.key for s in _sweep_setups(args)[0]] if args.env else None
        _export(store, args, keys)
        if args.json:
            print(json.dumps({"setups": sw.setup_stats(store, keys)}, indent=1))
        store.close()
        return 0
    setups, seeds = _sweep_setups(args)
    for flag, path in (("--csv", args.csv), ("--long-csv", args.long_csv)):
        if path:  # found now, not after hours of runs
            check_writable_file(path, f"{flag} {path}")
    store = _open_store(args.store)
    keys = [s.key for s in setups]

    def on_plan(jobs, skipped, est):
        _err(f"pherocom sweep: {len(setups)} setups x {len(seeds)} seeds: " + sw.plan_line(len(jobs), skipped, est, workers)
             + (f"; on {ex.describe()}" if ex is not None else ""))

    if args.dry_run:
        jobs, skipped = sw.plan_jobs(setups, seeds, store)
        on_plan(jobs, skipped, sw.estimate_wall(jobs, workers))
        store.close()
        return 0
    arrays_for = (lambda s, seed: ("cellsteps", "heatmaps")) if args.keep_maps else None
    out = sw.run_sweep(setups, seeds, store, workers=workers, arrays_for=arrays_for, label="sweep",
                       command=" ".join(sys.argv[1:]) or "sweep", progress=False if args.no_progress else None,
                       on_plan=on_plan, executor=ex)
    if out.interrupted:
        store.close()
        _err(sw.interrupted_message("sweep", out, args.store))
        return 130
    _err(f"pherocom sweep: ran {out.executed} runs in {format_duration(out.wall_seconds)} "
         f"({out.skipped} were already stored); {out.stored}/{out.planned} runs stored in {args.store}")
    _export(store, args, keys)
    st = sw.setup_stats(store, keys)
    if args.json:
        print(json.dumps({"outcome": out.as_dict(), "store": str(args.store), "setups": st}, indent=1))
    else:
        print(f"{'setup':32s} {'runs':>5s} {'task-points':>12s} {'sd':>6s} {'se':>6s}")
        for k in keys:
            d = st.get(k)
            if d:
                print(f"{k:32s} {d['n']:5d} {d['mean']:12.2f} {d['sd']:6.2f} {d['se']:6.2f}")
    store.close()
    return 0


class _Declined(Exception):
    """The user answered no to a long run."""


class _PlanShown(Exception):
    """--plan: the plan line is printed, nothing runs."""


def cmd_reproduce(args) -> int:
    if args.plan and args.report_only:
        raise UsageError("--plan and --report-only: give one (both run nothing)")
    if args.report_only:
        args.scheduler = None  # runs nothing
    return _with_executor(args, "reproduce", _cmd_reproduce, Path(args.out) / "results.sqlite")


def _cmd_reproduce(args, ex) -> int:
    from . import report

    workers = ex.workers if ex is not None else (_workers(args.workers) or sw.default_workers())
    mode = "full" if args.full else ("tiny" if args.tiny else "quick")
    run_swarm = getattr(args, "run_swarm", None)  # the swarm launcher, handed in by the pherocom command
    if args.seeds is not None and args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    if args.steps is not None and args.steps < 1:
        raise UsageError(f"--steps must be >= 1, got {args.steps}")
    if not str(args.out).strip():
        raise UsageError("--out is empty: give a folder")
    out_dir = Path(args.out)
    stored = out_dir / "results.sqlite"
    if args.plan:  # what is stored counts; nothing is created
        store = _open_store(stored if stored.is_file() else ":memory:")
    else:
        make_out_dir(out_dir)
        store = _open_store(stored)
    plan = report.make_plan(mode, seeds=args.seeds, steps=args.steps)
    try:
        if not args.report_only:
            pending, _ = sw.plan_jobs(plan.setups, (), store, plan.seeds_for)
            # the mass engine's speed now, under this machine's load (a cluster's workers: the constants)
            cost = sw.calibrate(workers) if pending and ex is None else None
            figure_s = report.reference_figure_seconds()  # and the figures' (they are drawn here)
            # and the ViBIT rules' and radio models', which the bytes and radio sections run
            rules = report.rule_costs(workers) if cost is not None and report.runs_rule_sections(plan) else None

            def on_plan(jobs, skipped: int, est: float) -> None:
                parts = report.section_estimates(plan, args.trails, out_dir, swarm=run_swarm is not None,
                                                 figure_s=figure_s, rules=rules)
                _err(f"pherocom reproduce --{mode}: {len(plan.setups)} setups, "
                     + sw.plan_line(len(jobs), skipped, est, workers, cost)
                     + (f" ({ex.describe()})" if ex is not None else "")
                     + "; then " + ", ".join(f"{name} {format_duration(v)}" for name, v in parts)
                     + f"; in all about {format_duration(est + sum(v for _, v in parts))}")
                if args.plan:
                    by = report.seconds_by_team(jobs, cost)
                    total = max(1e-9, sum(v for _, v in by))
                    _err("pherocom reproduce --plan: the mass runs' time by team: " + (", ".join(
                        f"{name} {format_duration(v / max(1, workers))} ({100 * v / total:.0f} %)" for name, v in by)
                        or "nothing to run") + "; nothing was run")
                    raise _PlanShown
                est += sum(v for _, v in parts)
                if est > 3600 and not args.yes and sys.stdin.isatty():
                    ans = input(f"This takes about {format_duration(est)}; it can be interrupted and resumed. "
                                "Continue? [y/N] ")
                    if ans.strip().lower() not in ("y", "yes"):
                        raise _Declined

            try:
                res = sw.run_sweep(plan.setups, (), store, workers=workers, arrays_for=plan.arrays_for,
                                   label=f"reproduce --{mode}", command=f"reproduce --{mode}",
                                   progress=False if args.no_progress else None, seeds_for=plan.seeds_for,
                                   on_plan=on_plan, executor=ex, cost=cost)
            except _Declined:
                _err("pherocom reproduce: nothing run")
                return 1
            except _PlanShown:
                return 0
            if res.interrupted:
                _err(sw.interrupted_message("reproduce", res, out_dir / "results.sqlite"))
                return 130
            _err(f"pherocom reproduce: ran {res.executed} runs in {format_duration(res.wall_seconds)} "
                 f"({res.skipped} were already stored)")
        path = report.write_report(plan, store, out_dir, trails=args.trails, workers=workers,
                                   log=_err, run_swarm=run_swarm)
    finally:
        store.close()
    _err(f"pherocom reproduce: wrote {path}")
    return 0

