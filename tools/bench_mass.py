"""``pherocom bench --profile`` and ``--vs-c``: where the mass engine's time goes, and against what.

``profile_one`` runs one seed of a setup with the kernel's cycle counters on (world/cycles.py)
and returns the ns per robot-step of each phase, then times the same run again without them
(thread CPU time less a 1-step run's, so the steps alone and not the run's set-up): the counters
cost a few ns an interval, which the figures take out, and the unprofiled total says what the
phases add up to in a normal run. The counter reads wall cycles, so the phases are scaled by the
profiled run's CPU share (thread CPU time over wall time). ``profile_table`` prints
several setups side by side (by default E4/552/r_t 13 at 12, 100 and 1,000 robots, full and
sync windows).

``vs_c`` times a command the user gives (the authors' C simulator, built from the sources at a
path, or any binary doing the same work) and ``pherocom mass`` on the same configuration in
turn, in pairs, each a child process measured by its CPU time (user + system): the ratio of
the two at equal work, which a shared machine's drifting speed moves much less than either
figure alone.
"""

from __future__ import annotations

import json
import os
import resource
import shlex
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

from pherocom.agent.errors import UsageError
from pherocom.world import cycles
from pherocom.world.mass import MassConfig, run_one, warm_up

PROFILE_TEAMS = (12, 100, 1000)
PROFILE_VARIANTS = ("full", "sync")
PROFILE_ROBOT_STEPS = 240_000  # per setup unless --steps: 20,000 steps at 12 robots, 240 at 1,000


def profile_steps(robots: int, steps: int | None) -> int:
    return steps or max(1, PROFILE_ROBOT_STEPS // robots)


def profile_one(cfg: MassConfig, seed: int = 1) -> dict:
    """One run with the counters on, one without: ns per robot-step of each phase and in all."""
    warm_up(cfg)
    short = replace(cfg, steps=1, record_trails=False)
    run_one(short, seed)  # compile (or load) both kernels before anything is timed
    run_one(short, seed, prof=cycles.new_profile())
    prof = cycles.new_profile()
    w0, c0 = time.perf_counter(), time.thread_time()
    r = run_one(cfg, seed, prof=prof)
    share = min(1.0, (time.thread_time() - c0) / max(1e-9, time.perf_counter() - w0))
    robot_steps = r.steps * cfg.n_robots
    ns_per_cycle, overhead = cycles.calibrate()
    # the counter ticks while the thread waits for a core too: on a loaded machine each phase's
    # wall cycles are scaled by the run's share of CPU time (preemption lands on the phases in
    # proportion to their length, so the scaled figures are what each phase cost the CPU)
    phases = {k: v * share for k, v in cycles.per_robot_step(prof, robot_steps, ns_per_cycle, overhead).items()}
    plain, cpu = _kernel_cpu(cfg, seed)
    assert plain.task_points == r.task_points  # the counters change no result
    return {
        "robots": cfg.n_robots, "vibit": cfg.vibit.variant, "bytes_every": cfg.bytes_every, "steps": r.steps,
        "phases_ns": {k: round(v, 1) for k, v in phases.items()},
        "profiled_ns": round(sum(phases.values()), 1),
        "profiled_cpu_share": round(share, 3),
        "unprofiled_ns": round(cpu * 1e9 / max(1, robot_steps - cfg.n_robots), 1),
        "accepted_per_robot_step": round(float(r.aggregations.sum()) / robot_steps, 3),
        "cells_merged_per_robot_step": round(float(r.cells_received.sum()) / robot_steps, 1),
        "task_points": r.task_points,
    }


def _kernel_cpu(cfg: MassConfig, seed: int):
    """(result, thread CPU seconds of its steps after the first): a run's set-up (state, rule,
    outputs, summaries) is taken out by subtracting a 1-step run's, the smaller of two around it."""
    def timed(c):
        t0 = time.thread_time()
        res = run_one(c, seed)
        return res, time.thread_time() - t0

    one = replace(cfg, steps=1)
    _, s0 = timed(one)
    plain, cpu = timed(cfg)
    _, s1 = timed(one)
    return plain, max(0.0, cpu - min(s0, s1))


def profile_table(base: MassConfig, teams: tuple[int, ...], variants: tuple[str, ...], steps: int | None) -> list[dict]:
    rows = []
    for v in variants:
        for n in teams:
            cfg = replace(base, scenario=replace(base.scenario, robots=n), vibit=replace(base.vibit, variant=v),
                          steps=profile_steps(n, steps), seeds=(base.seeds[0],)).validate()
            rows.append(profile_one(cfg, base.seeds[0]))
    return rows


def format_profile(rows: list[dict]) -> str:
    """The table: one column per setup, one row per phase (ns per robot-step)."""
    head = ["ns per robot-step"] + [f"{r['vibit']} n={r['robots']}" for r in rows]
    lines = [head]
    for p in cycles.PHASES:
        lines.append([p] + [f"{r['phases_ns'][p]:,.1f}" for r in rows])
    lines.append(["sum of phases"] + [f"{r['profiled_ns']:,.1f}" for r in rows])
    lines.append(["run without counters"] + [f"{r['unprofiled_ns']:,.1f}" for r in rows])
    lines.append(["accepted msgs / robot-step"] + [f"{r['accepted_per_robot_step']:.3f}" for r in rows])
    lines.append(["cells merged / robot-step"] + [f"{r['cells_merged_per_robot_step']:,.1f}" for r in rows])
    lines.append(["steps"] + [f"{r['steps']:,}" for r in rows])
    widths = [max(len(row[k]) for row in lines) for k in range(len(head))]
    return "\n".join("  ".join(c.ljust(widths[k]) if k == 0 else c.rjust(widths[k]) for k, c in enumerate(row))
                     for row in lines)


def parse_teams(text: str) -> tuple[int, ...]:
    try:
        teams = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise UsageError(f"--profile takes team sizes like 12,100,1000, got {text!r}") from None
    if not teams or min(teams) < 1:
        raise UsageError(f"--profile takes team sizes like 12,100,1000, got {text!r}")
    return teams


# -- radio models against the disc ----------------------------------------------------------------

RADIO_ROUNDS = 5  # rounds of one run per model, the models in turn, each round on its own seed


def radio_table(base: MassConfig, specs: list[str], steps: int | None, rounds: int = RADIO_ROUNDS,
                on_run=None, stated_radius: int | str | None = None) -> dict:
    """ns per robot-step (thread CPU time, one core) of each radio model on ``base``'s setup, the
    models timed in turn within each round (a shared machine's drift hits them alike), and each
    model's ratio to the first: the median over rounds of the ratios within a round. A model that
    loses frames also merges fewer (``merged_per_robot_step``): its runs are other runs, cheaper
    there, dearer by the verdicts (``merged + radio_lost`` per robot-step)."""
    cfgs = [replace(base, radio=r, steps=profile_steps(base.n_robots, steps), seeds=(base.seeds[0],)).validate()
            for r in specs]
    for cfg in cfgs:
        warm_up(cfg)
        run_one(replace(cfg, steps=1), 1)  # compile (or load) before anything is timed
    ns = [[0.0] * rounds for _ in cfgs]
    lost = [[0] * rounds for _ in cfgs]
    merged = [[0] * rounds for _ in cfgs]
    for k in range(rounds):
        for m, cfg in enumerate(cfgs):
            t0 = time.thread_time()
            r = run_one(cfg, base.seeds[0] + k)
            ns[m][k] = (time.thread_time() - t0) * 1e9 / (r.steps * cfg.n_robots)
            lost[m][k] = int(r.radio_lost.sum()) if r.radio_lost is not None else 0
            merged[m][k] = int(r.aggregations.sum())
            if on_run is not None:
                on_run()
    verdict = [_verdict_ns(cfg) for cfg in cfgs]
    med = lambda v: float(sorted(v)[len(v) // 2])  # noqa: E731
    rows = [{"radio": cfg.radio, "ns_per_robot_step": round(med(ns[m]), 1),
             "ratio_to_first": round(med([a / b for a, b in zip(ns[m], ns[0])]), 3),
             "radio_lost_per_robot_step": round(sum(lost[m]) / (rounds * cfg.n_steps * cfg.n_robots), 4),
             "merged_per_robot_step": round(sum(merged[m]) / (rounds * cfg.n_steps * cfg.n_robots), 4),
             "ns_per_verdict": verdict[m]}
            for m, cfg in enumerate(cfgs)]
    shown = base.scenario.radius.label if stated_radius is None else stated_radius  # --iaca shows the --radius given
    return {"config": f"{base.gridmap.name} robots={base.n_robots} strategies={base.scenario.strategies} "
                      f"radius={shown} vibit={base.vibit.variant} steps={cfgs[0].n_steps} rounds={rounds}",
            "rows": rows, "load_average_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count()}


def _verdict_ns(cfg: MassConfig, links: int = 20_000, reps: int = 10) -> float | None:
    """ns of one radio verdict (agent.radio.link_ok through the kernel's call) on random in-range
    links of the map, full windows; None for the disc (no verdict)."""
    from pherocom.world import radio_link

    rl = radio_link.new_link(cfg.radio_model, 2, 1)
    if rl is None:
        return None
    free = cfg.gridmap.free
    q = radio_link.in_range_links(free, cfg.scenario.radius.kernel(free.shape), links)
    radio_link.verdict_loop(rl, free, q[:2], 1)  # compile (or load)
    t0 = time.thread_time()
    radio_link.verdict_loop(rl, free, q, reps)
    return round((time.thread_time() - t0) * 1e9 / (reps * len(q)), 1)


def format_radio(report: dict) -> str:
    lines = [report["config"] + f"  (load {report['load_average_1min']} on {report['cpus']} CPUs)",
             f"{'radio':36s} {'ns/robot-step':>14s} {'x first':>8s} {'merged/robot-step':>18s} "
             f"{'radio-lost/robot-step':>22s} {'ns/verdict':>11s}"]
    lines += [f"{r['radio']:36s} {r['ns_per_robot_step']:14,.1f} {r['ratio_to_first']:8.3f} "
              f"{r['merged_per_robot_step']:18.4f} {r['radio_lost_per_robot_step']:22.4f} "
              f"{'-' if r['ns_per_verdict'] is None else format(r['ns_per_verdict'], ',.1f'):>11s}" for r in report["rows"]]
    return "\n".join(lines)


# -- against the authors' C ------------------------------------------------------------------------

def c_command(path: str, c_args: str) -> list[str]:
    """The command that runs the C simulator: ``path`` is its binary, or a folder of its sources
    (built once, ``gcc -O2 *.c -lm``, into ``path/mass_c``)."""
    p = Path(path)
    if p.is_dir():
        sources = sorted(str(s) for s in p.glob("*.c"))
        if not sources:
            raise UsageError(f"--vs-c {path}: no .c sources in that folder")
        exe = p / "mass_c"
        if not exe.exists() or any(Path(s).stat().st_mtime > exe.stat().st_mtime for s in sources):
            subprocess.run(["gcc", "-O2", "-o", str(exe), *sources, "-lm"], check=True)
        p = exe
    if not (p.is_file() and os.access(p, os.X_OK)):
        raise UsageError(f"--vs-c {path}: not an executable nor a folder of C sources")
    return [str(p), *shlex.split(c_args)]


def _child_cpu(cmd: list[str]) -> tuple[float, float, str]:
    """(CPU seconds, wall seconds, stdout) of one child process run to its end."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise RuntimeError(f"{shlex.join(cmd)} exited {p.returncode}: {p.stderr[-400:]}")
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), wall, p.stdout


def mass_command(cfg: MassConfig) -> list[str]:
    """``pherocom mass`` on one core for the configuration (as the C runs single-threaded)."""
    r = cfg.scenario.radius
    cmd = [sys.executable, "-m", "pherocom", "mass", "--env", cfg.gridmap.name, "--robots", str(cfg.n_robots),
           "--strategies", cfg.scenario.strategies, *(["--iaca"] if r.iaca else ["--radius", str(r.label)]),
           "--steps", str(cfg.n_steps),
           "--seeds", str(len(cfg.seeds)), "--seed-start", str(cfg.seeds[0]), "--workers", "1", "--json"]
    return cmd + ["--vibit", cfg.vibit.variant] + (["--bytes-every", str(cfg.bytes_every)] if cfg.bytes_every else [])


def vs_c(cfg: MassConfig, c_cmd: list[str], pairs: int) -> dict:
    """C and pherocom in turn, ``pairs`` times: CPU seconds of each and their ratio per pair."""
    ours = mass_command(cfg)
    _child_cpu(replace_steps(ours, 10))  # compile (or load) the kernels before the first timing
    out = []
    for _ in range(pairs):
        c_cpu, c_wall, _ = _child_cpu(c_cmd)
        p_cpu, p_wall, text = _child_cpu(ours)
        s = json.loads(text)
        out.append({"c_cpu_s": round(c_cpu, 2), "c_wall_s": round(c_wall, 2), "pherocom_cpu_s": round(p_cpu, 2),
                    "pherocom_wall_s": round(p_wall, 2), "ratio": round(p_cpu / c_cpu, 4) if c_cpu else None,
                    "task_points_mean": s["task_points"]["mean"]})
    robot_steps = cfg.n_robots * cfg.n_steps * len(cfg.seeds)
    return {"c_command": shlex.join(c_cmd), "pherocom_command": shlex.join(ours), "robot_steps": robot_steps,
            "pairs": out}


def replace_steps(cmd: list[str], steps: int) -> list[str]:
    k = cmd.index("--steps")
    return cmd[:k + 1] + [str(steps)] + cmd[k + 2:]
