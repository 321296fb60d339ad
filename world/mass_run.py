"""One seeded mass run: the lockstep kernel (or the authors' replay) advanced in chunks, with
progress, stop and pruning hooks, and what it computed (:class:`RunResult`).

``cfg`` is a world.mass.MassConfig, not imported: world/mass.py re-exports this module's names.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from pherocom.agent.params import parse_strategy_code
from pherocom.agent.pheromone import concentrations
from pherocom.agent.rng import make_state

from . import aot_kernels, faults, radio_link, replay, vibit
from .lockstep import new_state, outputs
from .vibit import vibit_totals


@dataclass(frozen=True, eq=False)
class RunResult:
    """Everything one run computed."""

    seed: int
    task_points: int
    tp_steps: np.ndarray  # step at which each task-point was scored
    cellsteps: np.ndarray  # (H, W) robot-steps spent on each cell
    heatmaps: np.ndarray  # (N, H, W) final pheromone map per robot (1 map with --iaca)
    aggregations: np.ndarray  # (N,) accepted aggregations per robot
    cells_received: np.ndarray  # (N,)
    disseminations: np.ndarray  # (N,)
    wall_seconds: float
    trails: np.ndarray | None = field(default=None)  # (T, N, 2) cells (x, y) per step
    steps: int | None = None  # steps run (the config's unless a timing run was cut short)
    lost: np.ndarray | None = None  # (N,) messages each robot lost to link loss (faults), None without loss
    vibit: dict | None = None  # world/vibit.py's totals (vibit_totals), when the config asks for them
    radio_lost: np.ndarray | None = None  # (N,) frames each robot lost to the radio model, None with the disc

    def as_dict(self) -> dict:
        return {
            "seed": self.seed,
            "task_points": self.task_points,
            "aggregations": int(self.aggregations.sum()),
            "cells_received": int(self.cells_received.sum()),
            "disseminations": int(self.disseminations.sum()),
            "wall_seconds": round(self.wall_seconds, 4),
        } | ({} if self.lost is None else {"lost": int(self.lost.sum())}) | ({"vibit": self.vibit} if self.vibit else {}) \
          | ({} if self.radio_lost is None else {"dropped_radio": int(self.radio_lost.sum())})


class Stopped(Exception):
    """A run ended early because its ``stop`` event was set (it keeps no result)."""


CHUNK_SECONDS = 0.5  # a run advances in chunks of about this long, to report progress and stop
FIRST_CHUNK_ROBOT_STEPS = 20_000  # before the pace is known


def _kernel_args(cfg: MassConfig):
    m = cfg.gridmap
    p = cfg.params
    n = cfg.n_robots
    strat = np.array([int(s) for s in parse_strategy_code(cfg.scenario.strategies, n)], np.int64)
    starts = np.array([(y, x) for x, y in cfg.start_cells], np.int64)
    radius = cfg.scenario.radius.kernel(m.shape)
    return m, p, n, strat, starts, radius


def delta_state(cfg: MassConfig, seed: int) -> vibit.FullState | vibit.DeltaState | vibit.SyncState | None:
    """The run's ViBIT rule state (world/vibit.py), or None on the paper's path."""
    m, p, n, _, _, radius = _kernel_args(cfg)
    if not (cfg.uses_vibit_state and radius > 0 and not cfg.scenario.radius.iaca):
        return None
    rule = cfg.vibit
    return vibit.new_rule_state(n, m.shape, radius, rule.variant, rule.period, rule.gap,
                                cfg.wire_qbits, cfg.bytes_every or (1 << 62), cfg.frame_loss, seed,
                                signed=not cfg.unsigned_vibit, psi_min=p.psi_min, repeat=rule.repeat,
                                diagnose=cfg.diagnose, catch=rule.catch_up, enter=rule.enter, quiet=rule.quiet)


def lockstep_setup(cfg: MassConfig, seed: int, trails: np.ndarray, prof: np.ndarray | None = None, *,
                   bucket: int | None = None, radio_log: int = 0):
    """A lockstep run's state before its first step, its ViBIT rule and radio states (None on the
    paper's path) and ``args(t1)``: world.lockstep.advance's arguments to run up to step ``t1``.
    Tests: ``bucket`` forces the bucket side (world.lockstep.new_state), ``radio_log`` keeps the
    first that many radio verdicts (world.radio_link.new_link)."""
    m, p, n, strat, starts, radius = _kernel_args(cfg)
    iaca = cfg.scenario.radius.iaca
    fx = None
    if cfg.fault_tag:
        fail_at, join_at = cfg.fault_schedule()
        fx = faults.new_faults(cfg.loss, cfg.latency, fail_at, join_at, cfg.n_steps, seed, radius, m.shape)
    st = new_state(m.free, m.n_rooms, starts, cfg.n_steps, iaca, radius, p.psi_min, bucket, fx)
    dx = delta_state(cfg, seed)
    rl = radio_link.new_link(cfg.radio_model, n, seed, radio_log) if radius > 0 and not iaca else None
    rng = make_state(seed)
    gains = p.gains()

    def args(t1: int) -> tuple:
        return (st, m.free, m.rooms, m.n_rooms, strat, radius, iaca, t1, p.beta, p.psi_min, p.psi_max, gains, p.r_v,
                p.mu, p.nu, p.inertial_force, rng, trails, dx, cfg.exclusive, prof, rl)

    return st, dx, rl, args


def run_one(cfg: MassConfig, seed: int, on_steps: Callable[[int], None] | None = None,
            stop: threading.Event | None = None, max_seconds: float | None = None,
            on_chunk: Callable[[int, int], None] | None = None, check_at: int | None = None,
            prof: np.ndarray | None = None) -> RunResult:
    """One seeded run (releases the GIL: call it from threads for parallelism).

    The lockstep engine advances in chunks of about CHUNK_SECONDS (results identical to one
    call): after each, ``on_steps(k)`` hears the k steps just done, ``on_chunk(done, tp)`` the
    steps done so far and the task-points scored in them (it may raise to end the run), and a
    set ``stop`` event raises Stopped. ``check_at``: a chunk ends exactly at that step too (the
    tuner's pruning looks at a quarter of the steps). ``max_seconds`` ends the run after the
    first chunk that reaches it (timing runs): its result then covers the steps done
    (``RunResult.steps``), not ``cfg.n_steps``. A replay (``cfg.replay``) runs in one piece.
    ``prof`` (world/cycles.py) adds the cycles of each phase of the kernel (``pherocom bench --profile``)."""
    steps = cfg.n_steps
    n = cfg.n_robots
    trails = np.zeros((steps if cfg.record_trails else 0, n, 2), np.int16)
    t0 = time.perf_counter()
    rl = dx = None
    if cfg.replay:
        _, _, _, strat, starts, radius = _kernel_args(cfg)
        tp, tp_steps, cellsteps, S, scales, aggs, cells, diss = replay.run(cfg, seed, strat, starts, radius, trails)
        done = steps
        if on_steps is not None:
            on_steps(steps)
    else:
        st, dx, rl, args = lockstep_setup(cfg, seed, trails, prof)
        advance = aot_kernels.advance_for(args(steps))
        done = 0
        chunk = max(1, min(steps, FIRST_CHUNK_ROBOT_STEPS // n))  # then sized from the measured pace
        while done < steps:
            if stop is not None and stop.is_set():
                raise Stopped(seed)
            c0 = time.perf_counter()
            t1 = min(steps, done + chunk)
            if check_at is not None and done < check_at < t1:
                t1 = check_at
            advance(*args(t1))
            dt = time.perf_counter() - c0
            if on_steps is not None:
                on_steps(t1 - done)
            if on_chunk is not None:
                on_chunk(t1, int(st.scalars[0]))
            chunk = max(1, min(4 * chunk, int((t1 - done) * CHUNK_SECONDS / dt) if dt > 0 else 4 * chunk))
            done = t1
            if max_seconds is not None and time.perf_counter() - t0 >= max_seconds:
                break
        tp, tp_steps, cellsteps, S, scales, aggs, cells, diss = outputs(st)
    wall = time.perf_counter() - t0
    psi_min = cfg.params.psi_min
    heat = np.empty(S.shape, np.float32)  # one grid at a time: no float64 copy of all of them
    for g in range(S.shape[0]):
        heat[g] = concentrations(S[g], scales[g], psi_min)
    lost = None if cfg.replay or not cfg.loss else st.fx.lost.copy()
    totals = vibit_totals(dx, int(diss.sum())) if not cfg.replay and dx is not None else None
    radio_lost = rl.lost.copy() if rl is not None else None if cfg.radio == "disc" else np.zeros(n, np.int64)
    return RunResult(int(seed), int(tp), tp_steps, cellsteps, heat, aggs, cells, diss, wall,
                     trails[:done] if cfg.record_trails else None, steps=done, lost=lost, vibit=totals,
                     radio_lost=radio_lost)


_warm = False


def warm_up(cfg: MassConfig) -> None:
    """Compile or load the kernels once per process, before threads race to do it."""
    global _warm
    if not _warm:
        run_one(replace(cfg, steps=1, seeds=(1,), record_trails=False, fail=(), join=()), 1)
        _warm = True
