"""``pherocom tune``: argument parsing and output (the study itself is tools/tune.py).

    pherocom tune --env E4 --param robots=4:40 --param beta=1e-4:1e-2:log --param strategies=222,555,552 \\
        --objective task-points --trials 60 --seeds 3 --study e4 --storage tune.sqlite
    pherocom tune ... --scheduler tcp://node0:8786      # the trials as tasks on a Dask cluster
    optuna-dashboard sqlite:///tune.sqlite              # (pip install optuna-dashboard) the study in a browser

Run the same command again to resume (or with a larger --trials to go on).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .paths import make_out_dir
from .progress import format_duration
from .sweep_cmd import SCHEDULER_HELP, _cluster_errors, _err


def add_tune_commands(sub) -> None:
    from .tune_space import OBJECTIVES

    p = sub.add_parser("tune", help="choose parameters per environment with Optuna (TPE, NSGA-II) over the mass engine",
                       description="Each trial is mass runs over --seeds seeds; the study is stored in --storage "
                                   "(SQLite; optuna-dashboard opens it) and resumes after Ctrl-C. The best setup is "
                                   "measured again on held-out seeds.")
    p.add_argument("--env", default="E1", help="environment: E1 E2 E3 E1x2 E2x2 E3x2 E4 (default %(default)s)")
    p.add_argument("--map", metavar="FILE", help="a map file ('#' wall, '.' free) instead of --env")
    p.add_argument("--rooms", metavar="FILE", help="room labels CSV for --map (default: FILE's .rooms.csv, else automatic)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=SPEC",
                   help="a parameter to search (repeatable): robots=4:40, beta=1e-4:1e-2:log, radius=0:20, "
                        "strategies=222,555,552, vibit=full,sync; NAME=VALUE fixes one")
    p.add_argument("--objective", default="task-points", choices=OBJECTIVES,
                   help="what a trial's runs maximise (pareto: task-points against bytes per dissemination)")
    p.add_argument("--trials", type=int, default=30, help="finished trials the study should hold (default %(default)s)")
    p.add_argument("--seeds", type=int, default=3, help="tuning seeds per trial, 1..N (default %(default)s)")
    p.add_argument("--seed-start", type=int, default=1, help="first tuning seed (default 1)")
    p.add_argument("--holdout-seeds", type=int, default=10,
                   help="seeds of the held-out measurement, the ones after the tuning seeds (default %(default)s)")
    p.add_argument("--steps", type=int, help="steps per run (default: the environment's)")
    p.add_argument("--study", help="study name (default: ENV-OBJECTIVE)")
    p.add_argument("--storage", default="tune.sqlite", help="the study's SQLite file (default %(default)s)")
    p.add_argument("--sampler-seed", type=int, help="seed of the sampler (default: random)")
    p.add_argument("--out", help="folder for best.json, trials.csv and the figures (default runs/tune/STUDY)")
    p.add_argument("--workers", type=int, help="trials at once on local threads (default: all cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786", help=SCHEDULER_HELP.replace("(setup, seed)", "trial"))
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print best.json")
    p.set_defaults(func=cmd_tune)


def _int_arg(value: int, flag: str, lo: int) -> int:
    from pherocom.agent.errors import UsageError

    if value < lo:
        raise UsageError(f"{flag} must be >= {lo}, got {value}")
    return value


def build(args):
    """(spec, study name, out folder) from the command line; every input error is a UsageError now."""
    from pherocom.agent.errors import UsageError
    from pherocom.world.mass import seed_range

    from .tune import make_spec
    from .tune_space import check_objective, parse_params

    space = parse_params(args.param)
    check_objective(args.objective, space)
    _int_arg(args.trials, "--trials", 1)
    _int_arg(args.holdout_seeds, "--holdout-seeds", 1)
    if args.steps is not None:
        _int_arg(args.steps, "--steps", 1)
    if args.rooms and not args.map:
        raise UsageError("--rooms labels the cells of a --map FILE; the paper's environments bring their own")
    if args.workers is not None:
        _int_arg(args.workers, "--workers", 1)
    seeds = seed_range(args.seeds, args.seed_start)
    spec = make_spec(args.env, args.map, space, args.objective, args.steps, seeds, args.holdout_seeds, args.rooms)
    where = args.env if not args.map else Path(args.map).stem
    name = args.study or f"{where}-{args.objective}"
    out = make_out_dir(Path(args.out or Path("runs") / "tune" / name))
    return spec, name, out


def cmd_tune(args) -> int:
    from . import tune
    from .tune_pool import open_pool

    spec, name, out = build(args)
    try:
        pool = open_pool(args.scheduler, args.workers)
    except _cluster_errors() as e:
        _err(f"pherocom tune: error: {e}")
        return 1
    try:
        return _run(args, spec, name, out, pool)
    except _cluster_errors() + (tune.TuneError,) as e:
        _err(f"pherocom tune: error: {e}; the finished trials are stored in {args.storage}, run again to resume")
        return 1
    finally:
        pool.close()


def _run(args, spec, name: str, out: Path, pool) -> int:
    from . import tune
    from .tune_outputs import holdout, write_outputs

    study = tune.open_study(spec, name, args.storage, args.trials, args.sampler_seed)
    stale = tune.recover_stale(study)
    have = tune.finished(study)
    _err(f"pherocom tune: study {name} in {args.storage}: {have} of {args.trials} trials finished"
         + (f" ({stale} left running by a stopped command, queued again)" if stale else "")
         + f", {max(0, args.trials - have)} to run on {pool.describe()}; {len(spec.seeds)} seed(s) of "
         f"{spec.steps:,} steps a trial, objective {spec.objective}")
    try:
        ref = tune.reference(study, spec, pool)
        res = tune.optimise(study, spec, pool, args.trials, progress=False if args.no_progress else None, ref=ref)
        if res.interrupted:
            _err(f"pherocom tune: interrupted: {tune.finished(study)} of {args.trials} trials finished and stored in "
                 f"{args.storage} ({res.ran} new); run the same command again to resume")
            return 130
        _err(f"pherocom tune: ran {res.ran} trial(s) ({res.pruned} pruned) in {format_duration(res.wall_seconds)}; "
             f"measuring the best on {len(spec.holdout)} held-out seeds")
        held = holdout(study, spec, pool)
    except KeyboardInterrupt:
        _err(f"pherocom tune: interrupted; the finished trials are stored in {args.storage}, run again to resume")
        return 130
    doc, paths = write_outputs(study, spec, held, out, args.storage)
    if args.json:
        print(json.dumps(doc, indent=1))
    else:
        print_best(doc)
    _err("pherocom tune: wrote " + ", ".join(str(p) for p in paths)
         + f"; the study in a browser: optuna-dashboard {tune.storage_url(str(Path(args.storage).resolve()))}")
    return 0


def print_best(doc: dict) -> None:
    """The best parameters, their tuning and held-out values, and the paper's setup on the same seeds."""
    labels = doc["objectives"]
    paper = doc.get("paper")
    print(f"{doc['where']}, objective {doc['objective']}: {doc['trials']}")
    for b in doc["best"]:
        params = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in b["params"].items())
        for i, lab in enumerate(labels):
            t, h = b["tuning"], b["holdout"]
            print(f"  trial {b['trial']:4d} {params:48s} {lab}: tuning {t['values'][i]:.4g} ± {t['se'][i]:.2g}, "
                  f"held out {h['values'][i]:.4g} ± {h['se'][i]:.2g}")
    if paper:
        params = " ".join(f"{k}={v}" for k, v in paper["params"].items()) or "(the environment's defaults)"
        vals = ", ".join(f"{lab} {v:.4g} ± {s:.2g}" for lab, v, s in zip(labels, paper["values"], paper["se"]))
        print(f"  paper's setup {params}: held out {vals}")
    sys.stdout.flush()
