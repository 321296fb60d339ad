"""``pherocom study``: one report section of ``reproduce`` as a command of its own.

    pherocom study fidelity --env E1 --out runs/fidelity     # swarm vs mass on a perfect network
    pherocom study scale --out runs/scale [--full] [--swarm]  # E4 with 12-200 robots (+ a 100-robot swarm)
    pherocom study homogeneity --store reproduce/results.sqlite --out runs/hom   # rank a store's setups
    pherocom study tune --out runs/tune-study                 # team size and beta tuned per environment
    pherocom study radio --out runs/radio-study               # walls and path loss (agent/radio.py)

Each writes its figure (PNG + CSV) and a STUDY.md into ``--out``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _err(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def add_study_commands(sub) -> None:
    p = sub.add_parser("study", help="one study section of the report (fidelity, scale, homogeneity, tune, radio) on its own",
                       description=__doc__.split("\n\n")[0])
    ss = p.add_subparsers(dest="study", metavar="STUDY")
    ss.required = True
    f = ss.add_parser("fidelity", help="swarm emulation vs mass engine on a perfect network")
    f.add_argument("--env", default="E1", help="environment of the cases (default %(default)s)")
    f.add_argument("--seeds", type=int, default=10, help="swarm seeds per setup (default %(default)s)")
    f.add_argument("--mass-seeds", type=int, default=100, help="mass seeds per setup (default %(default)s)")
    f.add_argument("--steps", type=int, default=10_000, help="FSM steps per robot (default %(default)s)")
    f.add_argument("--speedup", type=float, default=300.0, help="swarm speed-up (default %(default)g)")
    f.add_argument("--think", type=float, default=0.0,
                   help="the robots' think time in simulated seconds (default 0: a target goes out as the robot "
                   "decides, as a claim does in the lockstep model; the swarm's own default is 0.05)")
    f.add_argument("--out", default="runs/fidelity", help="folder; finished swarm runs in it are reused")
    f.set_defaults(func=cmd_study)
    s = ss.add_parser("scale", help="E4 with 12, 36, 100 and 200 robots (mass), a 100-robot swarm point")
    s.add_argument("--full", action="store_true", help="the full mode's steps and seeds (hours)")
    s.add_argument("--swarm", action="store_true", help="run the 100-robot swarm point (quick mode skips it)")
    s.add_argument("--out", default="runs/scale", help="folder (results.sqlite, the swarm runs, the figure)")
    s.set_defaults(func=cmd_study)
    t = _moded(ss, "tune", "team size and beta tuned per environment (pherocom tune), a rule from its features",
               "more trials and seeds (hours; default quick, ~30 min)", "runs/tune-study",
               "folder (tune.sqlite, one folder per study, STUDY.md)", "trials at once on local threads (default: all cores)")
    t.add_argument("--scheduler", metavar="tcp://HOST:8786", help="run the trials as tasks on this Dask scheduler")
    _moded(ss, "radio", "the radio models (disc, los, multiwall) against strategies, rules and radii",
           "more seeds and radii (hours; default quick, ~15 min)", "runs/radio-study",
           "folder (radio/radio_study.csv, the figure, STUDY.md)", "threads (default: all cores)")
    h = ss.add_parser("homogeneity", help="coverage homogeneity and the combined metric of a store's setups")
    h.add_argument("--store", required=True, help="a results store (sweep --store or reproduce's results.sqlite)")
    h.add_argument("--out", default="runs/homogeneity", help="folder for the figure, CSV and STUDY.md")
    h.set_defaults(func=cmd_study)


def _moded(ss, name: str, help_: str, full_help: str, out: str, out_help: str, workers_help: str):
    """A study with quick (default), --full and the tests' hidden --tiny mode, --out, --workers, --no-progress."""
    p = ss.add_parser(name, help=help_)
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--full", action="store_true", help=full_help)
    mode.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)  # tests: seconds
    p.add_argument("--out", default=out, help=out_help)
    p.add_argument("--workers", type=int, help=workers_help)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_study)
    return p


def _draft(out: Path, store, run_swarm):
    from .report.draft import Draft

    (out / "figures").mkdir(parents=True, exist_ok=True)
    return Draft(store, out, _err, run_swarm=run_swarm)


def _finish(d) -> int:
    path = d.out / "STUDY.md"
    path.write_text("\n".join(d.md))
    _err(f"pherocom study: wrote {path}")
    for p in d.problems:
        _err(f"pherocom study: {p}")
    return 1 if d.problems else 0


def cmd_study(args) -> int:
    from pherocom.agent.errors import UsageError

    from . import study_fidelity, study_homogeneity, study_scale
    from .store import ResultStore, StoreError
    from .sweep import run_sweep

    out = Path(args.out)
    if args.study == "fidelity":
        return study_fidelity.run_command(args, _err)
    if args.study == "radio":
        from . import study_radio

        return study_radio.run_command(args, _err)
    if args.study == "tune":
        from . import study_tune

        return study_tune.run_command(args, _err)
    if args.study == "homogeneity":
        if not Path(args.store).exists():
            raise UsageError(f"no results store at {args.store}")
        try:
            store = ResultStore(args.store)
        except StoreError as e:
            raise UsageError(str(e)) from None
        with store:
            d = _draft(out, store, None)
            study_homogeneity.write_section(d, [s["key"] for s in store.setups()])
            return _finish(d)
    b = study_scale.MODES["full" if args.full else "quick"]
    if args.swarm:
        from dataclasses import replace

        b = replace(b, swarm=True)
    out.mkdir(parents=True, exist_ok=True)
    with ResultStore(out / "results.sqlite") as store:
        setups = study_scale.mass_setups(b)
        res = run_sweep(setups, b.seeds, store, label="study scale", command="study scale")
        if res.interrupted:
            _err("pherocom study scale: interrupted; run the same command again to resume")
            return 130
        d = _draft(out, store, args.run_swarm)
        study_scale.write_section(d, b)
        return _finish(d)
