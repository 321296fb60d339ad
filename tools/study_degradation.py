"""Report section (iii): how task-points degrade with link loss, robots failing and robots joining.

The paper leaves "robot failures, new robots and communication declines during the task" for
future work. The mass engine's faults (world/faults.py) make the curves cheap:

* task-points against independent link loss 0, 0.1, 0.3, 0.5, 0.7, 0.9 at r_t in {3, 6, 13}, on
  E1 with 3 robots and E4 with 12 (strategy code 552), mean and a band of one standard deviation
  over the seeds (the standard error is in the CSV);
* one third of the robots failing halfway (E1: 1 of 3, E4: 4 of 12), and the same third joining
  halfway (the run starts with two thirds), against the full team all along;
* the swarm emulation (real processes, Zenoh, pymunk) at three loss levels on E1/3/552/r_t 6,
  plotted over the mass curve at equal work: task-points by the time the swarm's robots had taken
  S steps each on average (its task_points.csv), against the mass runs' task-points at step S
  (their tp_steps), S the smallest work any swarm run reached.

``pherocom degradation --env E1`` runs one environment's part on its own (``--full`` for the full
mode's seeds, ``--no-swarm`` without the swarm points); ``reproduce`` runs the mass part in its
sweep (:func:`mass_runs`) and the rest in :func:`write_section`. :func:`estimate_seconds` is the
section's cost for the plan line.

>>> b = MODES["quick"]
>>> [s.key for s, _ in mass_runs(b, envs=("E1",))][:2]
['E1_3_552_r3', 'E1_3_552_r3_loss0.1']
>>> len(mass_runs(b)), fault_label(make_setup("E1", 2, "552", "6", join=((1, 5000),)))
(48, 'join1@5000')
"""

from __future__ import annotations

import csv
import math
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pherocom.world import rundir
from pherocom.world.stats import spread

from .sweep import Setup, estimate_seconds as setup_seconds, load_env_cached, make_setup

LOSSES = ("0", "0.1", "0.3", "0.5", "0.7", "0.9")
RADII = ("3", "6", "13")
CASES = (("E1", 3), ("E4", 12))
CODE = "552"
SWARM_CASE = ("E1", 3, "6")  # env, robots, r_t of the swarm points
SWARM_LOSSES = ("0", "0.5", "0.9")
SWARM_SIM_SECONDS_PER_STEP = 2.2  # one E1 FSM step of an e-puck (think + move + settle), measured
SWARM_OVERHEAD = 12.0  # wall seconds to start and stop a 3-robot swarm (measured 4 at load 2-3, 50-100 at 16-20)


@dataclass(frozen=True)
class Budget:
    """The section's runs in one mode."""

    seeds: dict = field(default_factory=lambda: {"E1": 20, "E4": 4})  # mass seeds per setup
    steps: int | None = None  # override of every run's steps (None: the environment's)
    swarm_seeds: int = 1  # swarm runs per loss level (0: no swarm points)
    swarm_seconds: float = 30.0  # wall seconds of one swarm run
    speedup: float = 300.0


MODES = {
    "tiny": Budget({"E1": 2, "E4": 2}, steps=300, swarm_seeds=0),
    "quick": Budget(swarm_seconds=40.0),
    "full": Budget({"E1": 100, "E4": 20}, swarm_seeds=5, swarm_seconds=120.0),
}


def budget_for(mode: str, steps: int | None = None) -> Budget:
    """The budget of a mode; ``steps`` overrides its runs' steps (reproduce --steps)."""
    b = MODES.get(mode, MODES["quick"])
    return replace(b, steps=steps) if steps else b


def fault_label(s: Setup) -> str:
    return s.fault_tag or "none"


def _setups(env: str, robots: int, b: Budget) -> list[Setup]:
    steps = b.steps or load_env_cached(env).defaults.steps
    third, half = max(1, robots // 3), steps // 2
    out = [make_setup(env, robots, CODE, r, b.steps, loss=lo) for r in RADII for lo in LOSSES]
    out += [make_setup(env, robots, CODE, r, b.steps, fail=((third, half),)) for r in RADII]
    out += [make_setup(env, robots - third, CODE, r, b.steps, join=((third, half),)) for r in RADII]
    return out


def mass_runs(b: Budget, envs: Sequence[str] | None = None) -> list[tuple[Setup, tuple[int, ...]]]:
    """(setup, seeds) of the section's mass runs: the loss curves, the failing and the joining teams."""
    out = []
    for env, robots in CASES:
        if envs is None or env in envs:
            seeds = tuple(range(1, b.seeds[env] + 1))
            out += [(s, seeds) for s in _setups(env, robots, b)]
    return out


def wants_tp_steps(s: Setup) -> bool:
    """The setups whose task-point steps the swarm comparison reads (stored as arrays)."""
    env, robots, r = SWARM_CASE
    m = s.mass
    return (s.env, s.robots, s.radius, m.fail, m.join, m.latency) == (env, robots, r, (), (), 0) and \
        m.loss in ("", *SWARM_LOSSES[1:]) and s.strategies == CODE


def estimate_seconds(b: Budget, workers: int = 2, out_dir: Path | None = None, swarm: bool = True,
                     mass: bool = True, envs: Sequence[str] | None = None) -> float:
    """Wall seconds of the section: its mass runs on ``workers`` cores (``mass=False`` when a sweep
    runs them and counts them itself), the swarm points not yet in ``out_dir``, the figures."""
    total = 5.0
    if mass:
        total += sum(setup_seconds(s) * len(seeds) for s, seeds in mass_runs(b, envs)) / max(1, workers)
    if swarm and b.swarm_seeds and (envs is None or SWARM_CASE[0] in envs):
        for loss in SWARM_LOSSES:
            for seed in range(1, b.swarm_seeds + 1):
                if out_dir is None or _swarm_summary(_swarm_dir(out_dir, loss, seed)) is None:
                    total += b.swarm_seconds + SWARM_OVERHEAD
    return total


# ---------------------------------------------------------------------------
# numbers
# ---------------------------------------------------------------------------
def curve_rows(store, b: Budget, envs: Sequence[str] | None = None) -> list[dict]:
    """One row per stored setup of the section: env, robots, r_t, fault, loss, n, mean, sd, se, and
    the mean relative to the same env and r_t without faults."""
    rows = []
    for s, _ in mass_runs(b, envs):
        tp = [r["task_points"] for r in store.runs(s.key)]
        s_tp = spread(tp)
        m = s.mass
        rows.append({"env": s.env, "robots": m.n_robots, "radius": s.radius,
                     "fault": "fail" if m.fail else ("join" if m.join else "loss"), "loss": float(m.loss or 0),
                     "tag": fault_label(s), "key": s.key, **s_tp.as_dict()})
    base = {(r["env"], r["radius"]): r["mean"] for r in rows if r["tag"] == "none"}
    for r in rows:
        b0 = base.get((r["env"], r["radius"]))
        r["relative"] = r["mean"] / b0 if b0 else math.nan
    return rows


def write_csv(rows: Sequence[dict], path: Path) -> Path:
    cols = ("env", "robots", "radius", "fault", "loss", "tag", "key", "n", "mean", "sd", "se", "relative")
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([round(r[c], 4) if isinstance(r[c], float) else r[c] for c in cols])
    return path


# ---------------------------------------------------------------------------
# swarm points
# ---------------------------------------------------------------------------
def _swarm_dir(out_dir: Path, loss: str, seed: int) -> Path:
    env, robots, r = SWARM_CASE
    return Path(out_dir) / f"swarm_{env}_{robots}_{CODE}_r{r}_loss{loss}_s{seed}"


def _swarm_summary(d: Path) -> dict | None:
    try:
        return rundir.read_json(d / rundir.SUMMARY)
    except (OSError, ValueError):
        return None


def swarm_tp_at(d: Path, robot_steps: int) -> int | None:
    """Task-points a swarm run had scored when its robots had taken ``robot_steps`` steps in all
    (its task_points.csv); None if the run did not get that far."""
    s = _swarm_summary(d)
    if s is None or int(s.get("robot_steps") or 0) < robot_steps:
        return None
    with (d / rundir.TASK_POINTS_CSV).open() as f:
        return sum(1 for row in csv.DictReader(f) if 0 < int(row["robot_steps"]) <= robot_steps
                   and int(row["task_points"]) > 0)


def run_swarm_point(run_swarm, out_dir: Path, loss: str, seed: int, b: Budget, log) -> Path | None:
    """One swarm run of the validation case (reused when its directory holds a finished run)."""
    from pherocom.agent.radius import Radius
    from pherocom.world.specs import Emulation, Network, Scenario, SwarmSpec

    d = _swarm_dir(out_dir, loss, seed)
    if _swarm_summary(d) is not None:
        return d
    if run_swarm is None:
        return None
    if d.exists():
        shutil.rmtree(d, ignore_errors=True)
    env, robots, r = SWARM_CASE
    spec = SwarmSpec(Scenario(env=env, robots=robots, strategies=CODE, radius=Radius(int(r)), seed=seed),
                     Emulation(speedup=b.speedup), Network(loss="" if loss == "0" else loss),
                     duration=b.swarm_seconds, out=str(d))
    log(f"pherocom degradation: swarm {env}/{robots}/{CODE}/r_t {r} at loss {loss}, seed {seed}, "
        f"{b.swarm_seconds:g} s at speedup {b.speedup:g}")
    t0 = time.monotonic()
    try:
        run_swarm(spec)
    except Exception as e:  # noqa: BLE001 - the section says so, the mass curve stands
        log(f"pherocom degradation: the swarm run failed: {type(e).__name__}: {str(e)[:200]}")
        return None
    log(f"pherocom degradation: swarm run done in {time.monotonic() - t0:.0f} s")
    return d if _swarm_summary(d) is not None else None


@dataclass(frozen=True)
class SwarmPoint:
    loss: float
    runs: int
    steps: int  # per robot (the common work S)
    swarm_mean: float
    swarm_se: float
    mass_mean: float
    mass_se: float
    mass_runs: int

    @property
    def z(self) -> float:
        se = math.hypot(self.swarm_se, self.mass_se)
        return (self.swarm_mean - self.mass_mean) / se if se > 0 else math.nan


def swarm_points(store, dirs: dict[str, list[Path]]) -> list[SwarmPoint]:
    """Swarm against mass at equal work, per loss level: S = the least work any swarm run reached."""
    env, robots, r = SWARM_CASE
    work = [int(_swarm_summary(d)["robot_steps"]) for ds in dirs.values() for d in ds]
    if not work:
        return []
    s_steps = (min(work) // robots) // 100 * 100
    out = []
    for loss, ds in dirs.items():
        if not ds or s_steps <= 0:
            continue
        sw = [swarm_tp_at(d, s_steps * robots) for d in ds]
        key = make_setup(env, robots, CODE, r, loss=loss).key
        mass = [int(np.sum(a <= s_steps)) for seed in store.array_seeds(key, "tp_steps")
                if (a := store.get_array(key, seed, "tp_steps")) is not None]
        sw_s, ms = spread([v for v in sw if v is not None]), spread(mass)
        # one swarm run has no spread of its own: a mass run's (one run's sd) stands in
        sse = ms.sd if sw_s.n == 1 else sw_s.se
        out.append(SwarmPoint(float(loss), sw_s.n, s_steps, sw_s.mean, sse, ms.mean, ms.se, ms.n))
    return out


# ---------------------------------------------------------------------------
# figure and section
# ---------------------------------------------------------------------------
def figure(rows: Sequence[dict], points: Sequence[SwarmPoint], path: Path) -> Path:
    """Per environment: task-points against loss (one line per r_t, band = 1 sd), and the failing
    and joining teams beside the full one; the swarm points on a panel of their own."""
    from .plots import _finish, _plt

    plt = _plt()
    envs = list(dict.fromkeys(r["env"] for r in rows))
    cols = 2 + bool(points)
    fig, axes = plt.subplots(len(envs), cols, figsize=(4.2 * cols, 3.4 * len(envs)), squeeze=False)
    colours = dict(zip(RADII, ("#1f77b4", "#ff7f0e", "#2ca02c")))
    for k, env in enumerate(envs):
        ax, bx = axes[k, 0], axes[k, 1]
        for r in RADII:
            c = [x for x in rows if x["env"] == env and x["radius"] == r and x["fault"] == "loss" and x["n"]]
            if not c:
                continue
            x = np.array([v["loss"] for v in c])
            m, sd = np.array([v["mean"] for v in c]), np.array([v["sd"] for v in c])
            ax.plot(x, m, "o-", color=colours[r], label=f"r_t = {r}")
            ax.fill_between(x, m - sd, m + sd, color=colours[r], alpha=0.2)
        ax.set_xlabel("link loss (independent, per message and receiver)")
        ax.set_ylabel("task-points")
        ax.set_title(f"{env}/{CODE}: task-points vs loss (band: 1 sd)", fontsize=9)
        ax.legend(fontsize=8)
        labels = {"none": "full team", "fail": "1/3 fail halfway", "join": "1/3 join halfway"}
        width = 0.27
        for j, (kind, lab) in enumerate(labels.items()):
            vals = [next((x for x in rows if x["env"] == env and x["radius"] == r and
                          (x["tag"] == "none" if kind == "none" else x["fault"] == kind)), None) for r in RADII]
            pos = np.arange(len(RADII)) + (j - 1) * width
            bx.bar(pos, [v["mean"] if v else 0 for v in vals], width, yerr=[v["sd"] if v else 0 for v in vals],
                   label=lab, capsize=2)
        bx.set_xticks(np.arange(len(RADII)), [f"r_t = {r}" for r in RADII])
        bx.set_ylabel("task-points")
        bx.set_title(f"{env}: failures and joins (error bar: 1 sd)", fontsize=9)
        bx.legend(fontsize=8)
        if points:
            cx = axes[k, 2]
            if env == SWARM_CASE[0]:
                x = [p.loss for p in points]
                cx.errorbar(x, [p.mass_mean for p in points], yerr=[p.mass_se for p in points], fmt="o-",
                            color="#1f77b4", label=f"mass ({points[0].mass_runs} seeds)", capsize=3)
                cx.errorbar(x, [p.swarm_mean for p in points], yerr=[p.swarm_se for p in points],
                            fmt="s", color="#d62728", label="swarm (processes, Zenoh, pymunk)", capsize=3)
                cx.set_title(f"{SWARM_CASE[0]}/3/{CODE}/r_t {SWARM_CASE[2]} at {points[0].steps} steps per robot "
                             "(error bar: SE)", fontsize=8)
                cx.set_xlabel("link loss")
                cx.set_ylabel("task-points")
                cx.legend(fontsize=8)
            else:
                cx.axis("off")
    fig.tight_layout()
    return _finish(fig, path, dpi=110)


def write_points_csv(points: Sequence[SwarmPoint], path: Path) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["loss", "steps_per_robot", "swarm_runs", "swarm_mean", "swarm_se", "mass_runs", "mass_mean",
                    "mass_se", "z"])
        for p in points:
            w.writerow([p.loss, p.steps, p.runs, round(p.swarm_mean, 3), round(p.swarm_se, 3), p.mass_runs,
                        round(p.mass_mean, 3), round(p.mass_se, 3), round(p.z, 2)])
    return path


def section_lines(rows: Sequence[dict], points: Sequence[SwarmPoint], b: Budget) -> list[str]:
    """The markdown of the section (without the figure link)."""
    md = ["## Degradation: link loss, robots failing, robots joining (future work iii)", "",
          "Mass engine with the faults of world/faults.py (the swarm's `--loss`, `--kill`, `--add` in steps): "
          f"strategy code {CODE}, seeds per setup: " + ", ".join(f"{e} {n}" for e, n in b.seeds.items()) + ". "
          "Loss is independent per message and receiver (one draw when a message is in range and fresh, as in "
          "the swarm's receiver). Failures: the highest third of the robot ids stop for good halfway; joins: "
          "the run starts with two thirds, the last third joins halfway on fresh maps.", "",
          "| env | r_t | " + " | ".join(f"loss {lo}" for lo in LOSSES) + " | 1/3 fail | 1/3 join |",
          "|---|---|" + "---|" * (len(LOSSES) + 2)]
    for env in dict.fromkeys(r["env"] for r in rows):
        for rt in RADII:
            cells = []
            for lo in LOSSES:
                v = next((x for x in rows if x["env"] == env and x["radius"] == rt and x["fault"] == "loss"
                          and x["loss"] == float(lo)), None)
                cells.append("-" if v is None or not v["n"] else
                             f"{v['mean']:.1f}" + ("" if lo == "0" else f" ({100 * v['relative']:.0f} %)"))
            for kind in ("fail", "join"):
                v = next((x for x in rows if x["env"] == env and x["radius"] == rt and x["fault"] == kind), None)
                cells.append("-" if v is None or not v["n"] else f"{v['mean']:.1f} ({100 * v['relative']:.0f} %)")
            md.append(f"| {env} | {rt} | " + " | ".join(cells) + " |")
    md += ["", "Percentages: task-points relative to the same environment and r_t without faults.", ""]
    if points:
        md += [f"Swarm emulation against the mass engine on {SWARM_CASE[0]}/3/{CODE}/r_t {SWARM_CASE[2]}, at equal "
               f"work ({points[0].steps} steps per robot; swarm runs of {b.swarm_seconds:g} s at speedup "
               f"{b.speedup:g}); ± is the standard error (for a single swarm run, one mass run's standard "
               "deviation), z the difference over the standard error of the difference:", "",
               "| loss | swarm runs | swarm | mass runs | mass | z |", "|---|---|---|---|---|---|"]
        md += [f"| {p.loss:g} | {p.runs} | {p.swarm_mean:.1f} ± {p.swarm_se:.1f} | {p.mass_runs} | "
               f"{p.mass_mean:.1f} ± {p.mass_se:.1f} | {p.z:+.2f} |" for p in points]
        md.append("")
    return md


def run_swarm_points(run_swarm, out_dir: Path, b: Budget, log) -> dict[str, list[Path]]:
    dirs: dict[str, list[Path]] = {}
    for loss in SWARM_LOSSES:
        ds = [run_swarm_point(run_swarm, out_dir, loss, seed, b, log) for seed in range(1, b.swarm_seeds + 1)]
        dirs[loss] = [d for d in ds if d is not None]
    return dirs


def write_section(d, mode: str, envs: Sequence[str] | None = None, swarm: bool = True,
                  steps: int | None = None) -> None:
    """Append the section to a draft (tools/report/draft.Draft): figure, CSVs, table, swarm points;
    ``steps`` the report's override of every run's steps."""
    b = budget_for(mode, steps)
    rows = curve_rows(d.store, b, envs)
    if not any(r["n"] for r in rows):
        d.md += ["## Degradation (future work iii)", "", "No runs of this section are stored.", ""]
        return
    d.figs.mkdir(parents=True, exist_ok=True)
    dirs = run_swarm_points(d.run_swarm, d.out / "degradation", b, d.log) if swarm and b.swarm_seeds else {}
    points = swarm_points(d.store, dirs) if dirs else []
    png = d.figure(figure, rows, points, d.figs / "degradation.png")
    write_csv(rows, d.figs / "degradation.csv")
    if points:
        write_points_csv(points, d.figs / "degradation_swarm.csv")
    d.md += section_lines(rows, points, b)
    d.image("task-points against loss, failures and joins", png)
    if swarm and b.swarm_seeds and not points:
        d.md += ["No swarm points: the swarm runs did not run or did not finish (see the log).", ""]


# ---------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------
def add_degradation_parser(sub) -> None:
    """``pherocom degradation``: the section for one environment (registered in deploy/commands.py)."""
    p = sub.add_parser("degradation", help="task-points against link loss, failing and joining robots (mass + swarm)",
                       description="The report's degradation section for one environment: the mass runs "
                                   "(resumable, stored in OUT/results.sqlite), the swarm points (E1) and "
                                   "OUT/STUDY.md with the figure (PNG + CSV).")
    p.add_argument("--env", default="E1", choices=[e for e, _ in CASES], help="environment (default %(default)s)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--full", action="store_true", help="the full mode's seeds and swarm runs")
    mode.add_argument("--tiny", action="store_true", help="seconds: 2 seeds of 300 steps, no swarm")
    p.add_argument("--no-swarm", action="store_true", help="no swarm points")
    p.add_argument("--workers", type=int, help="worker threads (default: all cores)")
    p.add_argument("--out", default="runs/degradation", help="folder (default %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_degradation)


def cmd_degradation(args) -> int:
    import sys

    from pherocom.agent.errors import UsageError

    from .paths import make_out_dir
    from .progress import format_duration
    from .report.draft import Draft
    from .store import ResultStore, StoreError
    from .sweep import default_workers, run_sweep

    def log(m: str) -> None:
        print(m, file=sys.stderr, flush=True)

    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    mode = "full" if args.full else ("tiny" if args.tiny else "quick")
    b = budget_for(mode)
    out = Path(args.out)
    if not str(args.out).strip():
        raise UsageError("--out is empty: give a folder")
    make_out_dir(out)
    workers = args.workers or default_workers()
    swarm = not args.no_swarm and args.env == SWARM_CASE[0]
    run_swarm = getattr(args, "run_swarm", None)
    est = estimate_seconds(b, workers, out / "degradation", swarm=swarm and run_swarm is not None, envs=(args.env,))
    log(f"pherocom degradation --env {args.env} ({mode}): estimated {format_duration(est)} on {workers} worker(s)")
    runs = mass_runs(b, (args.env,))
    seeds = {s: sd for s, sd in runs}
    try:
        store = ResultStore(out / "results.sqlite")
    except StoreError as e:
        raise UsageError(str(e)) from None
    t0 = time.monotonic()
    with store:
        res = run_sweep(list(seeds), (), store, workers=workers, seeds_for=lambda s: seeds.get(s, ()),
                        arrays_for=lambda s, seed: ("tp_steps",) if wants_tp_steps(s) else (),
                        label="degradation", command=f"degradation --env {args.env}",
                        progress=False if args.no_progress else None)
        if res.interrupted:
            log(f"pherocom degradation: interrupted; {res.stored} of {res.planned} runs are stored in "
                f"{out / 'results.sqlite'}: run the same command again to resume")
            return 130
        d = Draft(store, out, log, run_swarm=run_swarm)
        write_section(d, mode, (args.env,), swarm=swarm)
    path = out / "STUDY.md"
    path.write_text("\n".join(d.md))
    log(f"pherocom degradation: wrote {path} in {format_duration(time.monotonic() - t0)} (estimated "
        f"{format_duration(est)})")
    for p in d.problems:
        log(f"pherocom degradation: {p}")
    return 1 if d.problems else 0
