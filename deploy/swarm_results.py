"""The results of a swarm run: its JSON summary and robots.csv rows, built from what the launcher
kept (each robot's statuses over its lives, the resources measured, the world's truth), and the
arrays of the run directory. world/rundir.py writes the files; this module decides their content.

Counters of a restarted robot are summed over its lives (one final status per process):

>>> from types import SimpleNamespace as NS
>>> from pherocom.deploy.children import Child
>>> c = Child("robot_0", 0, NS(pid=12, returncode=0), None, incarnation=1)
>>> lives = [{"steps": 3, "counters": {"aggregations": 1}}, {"steps": 4, "counters": {"aggregations": 2}}]
>>> row = robot_row(RobotEnd(0, c, [11, 12], lives, alive=True), {}, duration=7.0)
>>> row["steps"], row["aggregations"], row["restarts"], row["steps_per_s"]
(7, 3, 1, 1.0)
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pherocom.transport.protocol import Counters, PheromoneMap, RobotStatus, WorldStatus
from pherocom.world import metrics, rundir
from pherocom.world.specs import SwarmSpec

from .children import Child, Ending

COUNTER_FIELDS = tuple(Counters().as_dict())
SUMMED = ("steps", "heard", "bytes_heard", "blocked", "step_timeouts", "invalid", "ring_full")


@dataclass(frozen=True)
class RobotEnd:
    """One robot id at the end of a run: its current process and the statuses of its lives."""

    rid: int
    child: Child
    pids: list[int]  # every process that held the id, oldest first
    lives: list[dict]  # final status of each process (the current one last; {} if it sent none)
    alive: bool  # alive when the run ended
    present: bool | None = None  # holding its liveliness token when the run ended (deploy/presence.py)


@dataclass(frozen=True)
class RunEnd:
    """What the launcher knows of the run as a whole when it ends."""

    spec: SwarmSpec  # as asked
    config: SwarmSpec  # as run (config.json: the final loss...)
    env: str
    run_id: str
    out: Path
    duration: float  # wall seconds from the start command to the end
    truth: dict  # world_truth.json ({} if the world wrote none)
    world_status: WorldStatus | None  # the world's last status message (None: never heard)
    world_pid: int | None
    world_alive: bool
    events: list[dict]
    endpoint: str | None
    signal_received: int | None
    error: str | None
    extra: dict = field(default_factory=dict)  # more top-level fields from the launcher's hooks


def last_status(final: dict | None, live: RobotStatus | None, pid: int | None) -> dict | None:
    """A process's last status as the summary reads it: its ``final`` record (robots/robot_<id>.json)
    if that file is this process's (``pid``), else the ``live`` status last heard, as a record."""
    if final is not None and final.get("pid") == pid:
        return final
    return live.as_dict() if live is not None else None


def robot_ends(children: dict[int, Child], history: list[Child], previous: dict[int, list[dict]],
               final_status: Callable[[int, Child], dict | None], alive_at_end: dict[int, bool],
               present_at_end: dict[int, bool] | None = None) -> list[RobotEnd]:
    """Every robot id of the run, with the pids and final statuses of all its processes."""
    present = present_at_end or {}
    return [RobotEnd(rid, c, [x.pid for x in history if x.rid == rid],
                     list(previous.get(rid, [])) + [final_status(rid, c) or {}],
                     alive=bool(alive_at_end.get(rid, False)), present=present.get(rid))
            for rid, c in sorted(children.items())]


def robot_row(r: RobotEnd, res: dict, duration: float) -> dict:
    """The summary's ``per_robot`` entry (and robots.csv row) of one robot id; ``res`` its resources."""
    c, lives = r.child, r.lives
    counters = dict.fromkeys(COUNTER_FIELDS, 0)
    for st in lives:
        for k, v in (st.get("counters") or {}).items():
            if k in counters:
                counters[k] += int(v)
    n = {k: sum(int(st.get(k, 0)) for st in lives) for k in SUMMED}  # summed over the robot's lives (restarts)
    steps = n["steps"]
    last = lives[-1]
    return {
        "id": r.rid, "pid": c.pid, "pids": list(r.pids),
        "remote": c.remote, "host": c.proc.host if c.remote else None,
        "steps": steps, "disseminations": counters["disseminations"], "aggregations": counters["aggregations"],
        "bytes_sent": counters["bytes_sent"], "bytes_received": counters["bytes_aggregated"],
        "bytes_heard": n["bytes_heard"], "messages_heard": n["heard"], "cells_received": counters["cells_received"],
        "alive": bool(r.alive), "present": r.present, "ended_by": c.ended_by,
        "exit_code": c.proc.returncode, "restarts": c.incarnation, "state": last.get("state"),
        "strategy": last.get("strategy"), "blocked": n["blocked"], "step_timeouts": n["step_timeouts"],
        "invalid_targets": n["invalid"],
        "cell": last.get("cell"),
        "ring_full": n["ring_full"],
        **({"rejoins": c.proc.rejoins, "silent_s": round(c.proc.silent_s, 3)} if c.remote else {}),
        "steps_per_s": steps / duration if duration > 0 else None,
        "rss": res.get("rss"), "uss": res.get("uss"), "cpu_run_s": res.get("cpu_run_s"),
        "dropped": {k[8:]: counters[k] for k in COUNTER_FIELDS if k.startswith("dropped_")},
        "counters": counters,
    }


def summarise(run: RunEnd, robots: list[RobotEnd], resources: dict,
              vibit_auth: Callable[[dict], dict]) -> dict:
    """The run's summary (summary.json; the fields the module doc of deploy/swarm.py promises).
    ``resources`` as swarm_resources.measure gives them; ``vibit_auth`` what signing cost, from
    the totals."""
    duration, truth, ws = run.duration, run.truth, run.world_status
    res = resources.get("robots", {})
    per_robot = [robot_row(r, res.get(r.rid, {}), duration) for r in sorted(robots, key=lambda r: r.rid)]
    tot = {k: sum(p["counters"][k] for p in per_robot) for k in COUNTER_FIELDS}
    heard = sum(p["messages_heard"] for p in per_robot)
    bytes_heard = sum(p["bytes_heard"] for p in per_robot)
    steps_total = sum(p["steps"] for p in per_robot)
    alive_rates = [p["steps_per_s"] for p in per_robot if p["alive"] and p["steps_per_s"] is not None]
    scn, spec = run.spec.scenario, run.spec
    task_points = truth.get("task_points", ws.task_points if ws else 0)
    world_steps = truth.get("robot_steps", ws.steps if ws else None)
    m = metrics.record(task_points=task_points, robot_steps=steps_total if world_steps is None else world_steps,
                       disseminations=tot["disseminations"], aggregations=tot["aggregations"],
                       cells_received=tot["cells_received"], dropped_radio=tot["dropped_radio"])
    return {
        "env": run.env, "robots": scn.robots, "robots_total": len(per_robot),
        "strategies": scn.strategies, "radius": scn.radius.label, "speedup": spec.emulation.speedup,
        "loss": spec.network.loss, "loss_final": run.config.network.loss, "seed": scn.seed,
        "duration_s": duration, "sim_seconds": truth.get("sim_seconds", ws.sim_time if ws else 0.0),
        "task_points": task_points, "tp_times": truth.get("tp_times"),
        "robot_steps": steps_total, "world_robot_steps": world_steps,
        "per_robot": per_robot, **({"steps_budget": truth["steps_budget"]} if "steps_budget" in truth else {}),
        "disseminations": tot["disseminations"], "aggregations": tot["aggregations"],
        "bytes_sent": tot["bytes_sent"], "bytes_aggregated": tot["bytes_aggregated"],
        "cells_received": tot["cells_received"], "messages_heard": heard, "bytes_heard": bytes_heard,
        "bytes_per_dissemination": tot["bytes_sent"] / tot["disseminations"] if tot["disseminations"] else 0.0,
        "bytes_per_aggregation": tot["bytes_aggregated"] / tot["aggregations"] if tot["aggregations"] else 0.0,
        # bytes merged per FSM cycle (one aggregation state each, accepted or not): the reading of the
        # paper's "306 bytes per aggregation" that fits its own table (see deploy/swarm.py's doc)
        "bytes_aggregated_per_cycle": tot["bytes_aggregated"] / steps_total if steps_total else 0.0,
        "dropped": {k[8:]: tot[k] for k in COUNTER_FIELDS if k.startswith("dropped_")},
        "vibit_auth": vibit_auth(tot),
        "rates": {
            "steps_per_s_per_robot": (sum(alive_rates) / len(alive_rates)) if alive_rates else None,
            "steps_per_s_per_robot_min": min(alive_rates) if alive_rates else None,
            "disseminations_per_s": tot["disseminations"] / duration if duration > 0 else None,
            "messages_heard_per_s": heard / duration if duration > 0 else None,
            "aggregations_per_s": tot["aggregations"] / duration if duration > 0 else None,
        },
        "resources": resource_summary(resources, per_robot),
        "world": {"pid": run.world_pid, "alive": run.world_alive,
                  "effective_speedup": truth.get("effective_speedup"), "physics": truth.get("physics"),
                  "bad_targets": truth.get("bad_targets"), "refused_targets": truth.get("refused_targets")},
        **run.extra,
        "events": run.events, "run": run.run_id, "run_dir": str(run.out),
        "connect": run.endpoint, "cell_size": spec.emulation.cell_size,
        "interrupted": signal.Signals(run.signal_received).name if run.signal_received else None,
        "error": run.error, "complete": run.error is None and not run.signal_received,
        "metrics": metrics.block([m]),  # the engine-independent form (world/metrics.py), as in pherocom mass
    }


def resource_summary(resources: dict, per_robot: list[dict]) -> dict:
    """The summary's ``resources``: CPU per robot-step over the robots measured, memory in MB."""
    res = resources.get("robots", {})
    cpu = [r["cpu_run_s"] for r in res.values() if r.get("cpu_run_s") is not None]
    rss = [r["rss"] for r in res.values() if r.get("rss")]
    uss = [r["uss"] for r in res.values() if r.get("uss")]
    steps_measured = sum(p["steps"] for p in per_robot if p["id"] in res)
    world_res = resources.get("world") or {}
    launcher = resources.get("launcher") or {}
    return {
        "cpu_ms_per_robot_step": 1000 * sum(cpu) / steps_measured if cpu and steps_measured else None,
        "robot_rss_mb_mean": sum(rss) / len(rss) / 2**20 if rss else None,
        "robot_rss_mb_max": max(rss) / 2**20 if rss else None,
        "robot_uss_mb_mean": sum(uss) / len(uss) / 2**20 if uss else None,
        "world_rss_mb": (world_res.get("rss") or 0) / 2**20 or None,
        "world_uss_mb": (world_res.get("uss") or 0) / 2**20 or None,
        "world_cpu_run_s": world_res.get("cpu_run_s"),
        "launcher_rss_mb": (launcher.get("rss") or 0) / 2**20 or None,
        "launcher_cpu_run_s": launcher.get("cpu_run_s"),
        "cpu_count": os.cpu_count(),
    }


def write_results(run: RunEnd, robots: list[RobotEnd], resources: dict, vibit_auth: Callable[[dict], dict],
                  gridmap, maps: dict[int, bytes]) -> dict:
    """Build the summary and write summary.json, robots.csv and the arrays; returns the summary."""
    summary = summarise(run, robots, resources, vibit_auth)
    rundir.write_swarm_summary(run.out, summary)
    rundir.write_robots_csv(run.out, summary["per_robot"])
    write_arrays(run, {r.rid: r.child for r in robots}, gridmap, maps)
    return summary


def final_heatmaps(out: Path, children: dict[int, Child], maps: dict[int, bytes], shape) -> tuple:
    """Each robot's map: its final one (robots/), else the last it published, else NaN; and which."""
    ids = sorted(children)
    heat = np.full((len(ids), *shape), np.nan, np.float32)
    source = []
    for k, rid in enumerate(ids):
        got = rundir.read_robot_heatmap(out, rid) if children[rid].ending in (None, Ending.RESTART) else None
        if got is not None:
            source.append("final")
        elif rid in maps:
            try:
                got = PheromoneMap.decode(maps[rid]).psi
                source.append("last-published")
            except ValueError:
                got = None
        if got is None:
            source.append("none")
        else:
            heat[k] = got
    return ids, heat, source


def write_arrays(run: RunEnd, children: dict[int, Child], gridmap, maps: dict[int, bytes]) -> None:
    ids, heat, source = final_heatmaps(run.out, children, maps, gridmap.shape)
    rundir.write_swarm_arrays(run.out, gridmap.free, gridmap.rooms, heat, ids, source, run.spec.emulation.cell_size,
                              run.truth.get("tp_times") or [],
                              run.truth.get("sim_seconds", run.world_status.sim_time if run.world_status else 0.0))
