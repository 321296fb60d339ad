"""Report section (iv): teams of more than 100 robots (the paper's future work iv).

E4 (80 x 120 cells, 40 rooms) with 12, 36, 100 and 200 robots, strategy code 552, r_t = 9, in
the mass engine; task-points per step and per robot-step, so that longer and shorter runs and
bigger and smaller teams compare. One 100-robot point comes from the swarm emulation (100 robot
processes, ``pherocom swarm --steps N``) beside the mass engine at the same N: only in full mode
or with ``pherocom study scale --swarm``, since 100 processes on a 2-core machine run a few
robot-steps per second each.

>>> b = MODES["quick"]
>>> [s.key for s in mass_setups(b)][:2]
['E4_12_552_r9_T12000', 'E4_36_552_r9_T12000']
>>> [s.key for s in mass_setups(b)][-1], b.swarm_steps
('E4_100_552_r9_T300', 300)
"""

from __future__ import annotations

import csv
import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .sweep import Setup, make_setup, setup_stats, stats

ENV, CODE, RADIUS = "E4", "552", "9"
TEAMS = (12, 36, 100, 200)
SWARM_ROBOTS = 100
# measured: 100 robots on E4, --steps 20, speed-up 50, load 7 on the 2-core box: ready in ~30 s, 2,000
# robot-steps in 6.7 s, 44 s in all; kept on the safe side (the load changes, a longer run warms less)
SWARM_START_S = 40.0
SWARM_ROBOT_STEPS_PER_S = 200.0  # the whole swarm's robot-steps per wall second


@dataclass(frozen=True)
class Budget:
    steps: int  # mass steps per run
    seeds: tuple[int, ...]
    swarm_steps: int  # FSM steps per robot of the 100-robot swarm point
    swarm: bool  # run it (False: only reused from an earlier run)
    swarm_seeds: tuple[int, ...] = (1,)
    speedup: float = 50.0


MODES = {"full": Budget(120_000, tuple(range(1, 11)), 1_000, True, (1, 2, 3)),
         "quick": Budget(12_000, (1, 2, 3), 300, False),
         "tiny": Budget(300, (1, 2), 20, False)}


def mass_setups(b: Budget) -> list[Setup]:
    """The sweep's part: every team at ``steps``, and 100 robots at the swarm point's steps."""
    return [make_setup(ENV, n, CODE, RADIUS, b.steps) for n in TEAMS] + [
        make_setup(ENV, SWARM_ROBOTS, CODE, RADIUS, b.swarm_steps)]


def swarm_seconds(b: Budget) -> float:
    return SWARM_START_S + SWARM_ROBOTS * b.swarm_steps / SWARM_ROBOT_STEPS_PER_S


def _swarm_dir(work: Path, b: Budget, seed: int) -> Path:
    return work / f"swarm_{ENV}_{SWARM_ROBOTS}_{CODE}_r{RADIUS}_T{b.swarm_steps}_s{seed}"


def _cached(d: Path, b: Budget) -> dict | None:
    from .study_fidelity import budget_task_points

    try:
        s = json.loads((d / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    return s if budget_task_points(s, b.swarm_steps) is not None and s.get("robots_total") == SWARM_ROBOTS else None


def estimate_seconds(b: Budget, work: Path | None, swarm: bool = True) -> float:
    """Wall seconds of the section beyond the sweep's mass runs: the swarm point if it runs, a figure."""
    todo = [s for s in b.swarm_seeds if work is None or _cached(_swarm_dir(work, b, s), b) is None]
    return 3.0 + (len(todo) * swarm_seconds(b) if (b.swarm and swarm) else 0.0)


def swarm_point(b: Budget, work: Path, run_swarm, log: Callable[[str], None], force: bool = False) -> list[dict]:
    from pherocom.agent.radius import Radius
    from pherocom.world.specs import Emulation, Network, Scenario, SwarmSpec

    out = []
    for seed in b.swarm_seeds:
        d = _swarm_dir(work, b, seed)
        s = _cached(d, b)
        if s is None and run_swarm is not None and (b.swarm or force):
            shutil.rmtree(d, ignore_errors=True)
            log(f"pherocom study scale: swarm of {SWARM_ROBOTS} robots on {ENV}, {b.swarm_steps} steps each, "
                f"seed {seed} (about {swarm_seconds(b) / 60:.0f} min)")
            spec = SwarmSpec(Scenario(env=ENV, robots=SWARM_ROBOTS, strategies=CODE, radius=Radius(int(RADIUS)),
                                      seed=seed), Emulation(speedup=b.speedup), Network(),
                             duration=0.0, steps=b.swarm_steps, out=str(d))
            try:
                run_swarm(spec.validate())
            except Exception as e:  # noqa: BLE001 - reported, the mass points still drawn
                log(f"pherocom study scale: the swarm run failed: {type(e).__name__}: {str(e)[:200]}")
            s = _cached(d, b)
        if s is not None:
            out.append(s)
    return out


def rows(store, b: Budget) -> list[dict]:
    st = setup_stats(store, [s.key for s in mass_setups(b)])
    out = []
    for s in mass_setups(b):
        v = st.get(s.key)
        if v:
            out.append({"engine": "mass", "robots": s.robots, "steps": s.steps, "runs": v["n"], "tp_mean": v["mean"],
                        "tp_se": v["se"], "per_step": v["mean"] / s.steps, "per_step_se": v["se"] / s.steps,
                        "per_robot_step": v["mean"] / (s.steps * s.robots),
                        "per_robot_step_se": v["se"] / (s.steps * s.robots)})
    return out


def swarm_row(runs: list[dict], b: Budget) -> dict | None:
    from .study_fidelity import budget_task_points

    if not runs:
        return None
    v = stats([budget_task_points(s, b.swarm_steps) for s in runs])
    n, t = SWARM_ROBOTS, b.swarm_steps
    return {"engine": "swarm", "robots": n, "steps": t, "runs": v["n"], "tp_mean": v["mean"], "tp_se": v["se"],
            "per_step": v["mean"] / t, "per_step_se": v["se"] / t, "per_robot_step": v["mean"] / (n * t),
            "per_robot_step_se": v["se"] / (n * t),
            "wall_s": float(np.mean([s["duration_s"] for s in runs]))}


COLUMNS = ("engine", "robots", "steps", "runs", "tp_mean", "tp_se", "per_step", "per_step_se", "per_robot_step",
           "per_robot_step_se")


def write_csv(table: list[dict], path: Path) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in table:
            w.writerow([r[c] if not isinstance(r[c], float) else f"{r[c]:.6g}" for c in COLUMNS])
    return path


def figure(table: list[dict], path: Path, steps: int) -> Path:
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, key, label in ((axes[0], "per_step", "task-points per step"),
                           (axes[1], "per_robot_step", "task-points per robot-step")):
        m = [r for r in table if r["engine"] == "mass" and r["steps"] == steps]
        ax.errorbar([r["robots"] for r in m], [r[key] for r in m], yerr=[r[key + "_se"] for r in m], fmt="o-",
                    capsize=3, label=f"mass engine, {steps} steps")
        for r in table:
            if r["engine"] == "mass" and r["steps"] != steps:
                ax.errorbar([r["robots"]], [r[key]], yerr=[r[key + "_se"]], fmt="s", color="tab:green", capsize=3,
                            label=f"mass engine, {r['steps']} steps")
            if r["engine"] == "swarm":
                ax.errorbar([r["robots"]], [r[key]], yerr=[r[key + "_se"]], fmt="*", ms=11, color="tab:orange",
                            capsize=3, label=f"swarm, {r['steps']} steps per robot")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(list(TEAMS), [str(n) for n in TEAMS])
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("robots")
        ax.set_ylabel(label)
        ax.legend(fontsize=7)
    fig.suptitle(f"{ENV}, strategy code {CODE}, r_t = {RADIUS}: team size", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_section(d, b: Budget) -> None:
    d.md += ["## Teams of 12 to 200 robots on E4 (paper's future work iv)", "",
             f"Mass engine, E4, strategy code {CODE}, r_t = {RADIUS}, {b.steps} steps, {len(b.seeds)} seeds per "
             "team. A task-point is an event of the whole team (every one of the 40 rooms visited since the last), "
             "so it grows faster than the team: per robot-step it rises with the team size, and with enough robots "
             "spread over the rooms nearly every step completes one (task-points per step saturate at 1).", ""]
    table = rows(d.store, b)
    runs = swarm_point(b, d.out / "scale", d.run_swarm, d.log)
    sw = swarm_row(runs, b)
    if sw:
        table.append(sw)
    if not table:
        d.md += ["No runs stored for this section.", ""]
        return
    write_csv(table, d.figs / "fig_iv_team_size_E4.csv")
    d.image("team size", d.figure(figure, table, d.figs / "fig_iv_team_size_E4.png", b.steps))
    d.md += ["| engine | robots | steps | runs | task-points ± SE | per step | per robot-step |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for r in table:
        d.md.append(f"| {r['engine']} | {r['robots']} | {r['steps']} | {r['runs']} | {r['tp_mean']:.1f} ± "
                    f"{r['tp_se']:.1f} | {r['per_step']:.4f} | {r['per_robot_step']:.2e} |")
    d.md += [""]
    if sw:
        d.md += [f"The swarm point: {SWARM_ROBOTS} robot processes, {b.swarm_steps} FSM steps each "
                 f"(`pherocom swarm --steps`, speed-up {b.speedup:g}), {sw['wall_s']:.0f} s wall per run; beside it the "
                 f"mass engine at the same {b.swarm_steps} steps.", ""]
    else:
        d.md += [f"No {SWARM_ROBOTS}-robot swarm point in this mode: {SWARM_ROBOTS} processes on a 2-core machine "
                 f"need about {swarm_seconds(b) / 60:.0f} min for {b.swarm_steps} steps each; `--full` runs it, or "
                 f"`pherocom study scale --swarm --out OUT/scale` (then redraw with `--report-only`).", ""]
    d.info["scale"] = table
