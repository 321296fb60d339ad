"""The JSON summary of a mass command's runs (the contract of ``pherocom mass --json``).

``cfg`` is a world.mass.MassConfig, not imported: world/mass.py re-exports this module's names.
"""

from __future__ import annotations

from . import faults, metrics, replay
from .mass_run import RunResult
from .stats import spread


def _stats(values: list[float]) -> dict:
    return spread(values).mean_sd_se()


def summarize(cfg: MassConfig, results: list[RunResult], wall_seconds: float,
              stated_radius: int | str | None = None) -> dict:
    """The JSON summary (contract of ``pherocom mass --json``). ``stated_radius``: the command's
    --radius, shown as ``radius`` beside ``"iaca": true`` (IACA-DI has none of its own)."""
    n = cfg.n_robots
    sc = cfg.scenario
    per_run = faults.active_robot_steps(*cfg.fault_schedule(), cfg.n_steps)
    m = metrics.block([run_metrics(r, per_run) for r in results])

    def legacy(name: str, per_seed: bool = True) -> dict:  # the fields before `metrics`: no n
        d = {k: v for k, v in m[name].items() if k != "n"}
        return d if per_seed else {k: v for k, v in d.items() if k != "per_seed"}

    robot_steps = len(results) * per_run
    summary = {
        "env": cfg.gridmap.name,
        "map": sc.map_path,
        "robots": n,
        "strategies": sc.strategies,
        "radius": sc.radius.label if stated_radius is None else stated_radius,
        "iaca": sc.radius.iaca,
        "steps": cfg.n_steps,
        "beta": cfg.params.beta,
        "seeds": [r.seed for r in results],
        "start_cells": [list(c) for c in cfg.start_cells],
        "task_points": legacy("task_points"),
        "aggregations": legacy("aggregations"),
        "cells_received": legacy("cells_received"),
        "disseminations": legacy("disseminations", per_seed=False),
        "robot_steps": robot_steps,
        "robot_steps_per_second": robot_steps / wall_seconds if wall_seconds > 0 else None,
        "wall_seconds": wall_seconds,
        "complete": len(results) == len(cfg.seeds),
        "metrics": m,
    }
    if cfg.replay:
        summary.update(replay.summary_fields(cfg, results))
    if cfg.fault_tag:
        summary["faults"] = {"loss": cfg.loss, "latency": cfg.latency, "fail": [list(e) for e in cfg.fail],
                             "join": [list(e) for e in cfg.join], "robots_at_start": cfg.n_start}
        if cfg.loss:
            summary["lost"] = _stats([int(r.lost.sum()) for r in results])
    if cfg.radio != "disc":  # the swarm's summary counts the same frames as dropped.radio
        summary["radio"] = cfg.radio
        summary["dropped"] = {"radio": legacy("dropped_radio")}
    if cfg.uses_vibit_state:
        summary["vibit"] = vibit_summary(cfg, results)
    return summary


def run_metrics(r: RunResult, robot_steps: int) -> dict:
    """One seed's metrics (world/metrics.py); ``robot_steps`` the steps its robots made."""
    return metrics.record(task_points=r.task_points, robot_steps=robot_steps,
                          disseminations=int(r.disseminations.sum()), aggregations=int(r.aggregations.sum()),
                          cells_received=int(r.cells_received.sum()),
                          dropped_radio=0 if r.radio_lost is None else int(r.radio_lost.sum()))


def vibit_summary(cfg: MassConfig, results: list[RunResult]) -> dict:
    """The variant and its mean figures over the runs that counted them."""
    rule = cfg.vibit
    out: dict = {"variant": rule.variant, "qbits": cfg.wire_qbits, "frame_loss": cfg.frame_loss,
                 "bytes_every": cfg.bytes_every}
    if rule.is_delta:
        out.update(period=rule.period, gap=rule.gap, repeat=rule.repeat)
    runs = [r.vibit for r in results if r.vibit]
    for key in ("bytes_per_dissemination", "bytes_per_dissemination_unsigned", "frames_per_dissemination",
                "full_fraction", "lost_receptions"):
        vals = [v[key] for v in runs if v[key] is not None]
        out[key] = _stats(vals) if vals else None
    counted = [(r.vibit, int(r.disseminations.sum())) for r in results if r.vibit and r.vibit["counted"]]
    out["bytes_sampling_se"] = sampling_se(counted) if counted else None
    return out


def sampling_se(runs: list[tuple[dict, int]]) -> float:
    """Standard error that counting 1 dissemination in K puts on the runs' mean bytes per
    dissemination (each run's sample variance over its counted messages, with the finite-population
    correction: 0 when every dissemination was counted). The seeds' own spread is the ``se`` beside it.

    >>> sampling_se([({"counted": 4, "bytes": 400, "bytes_sq": 40_200}, 4)])  # every one counted
    0.0
    >>> round(sampling_se([({"counted": 4, "bytes": 400, "bytes_sq": 40_200}, 8)]), 3)  # var 200/3, half counted
    2.887
    """
    total = 0.0
    for v, diss in runs:
        k = v["counted"]
        mean = v["bytes"] / k
        var = max(0.0, (v["bytes_sq"] - k * mean * mean) / (k - 1)) if k > 1 else 0.0
        total += var / k * max(0.0, 1.0 - k / diss) if diss else 0.0
    return (total ** 0.5) / len(runs)
