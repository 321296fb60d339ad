"""Mass experiments: configure, run many seeds on all cores, summarise.

>>> cfg = MassConfig(env="E1", robots=3, strategies="552", radius=6, seeds=(1,), steps=200)
>>> r = run_one(cfg, 1)
>>> bool(r.task_points >= 0 and r.cellsteps.sum() == 200 * 3)
True
>>> run_one(cfg, 1).task_points == r.task_points   # same seed, same result
True
>>> MassConfig.from_json(cfg.to_json()) == cfg
True
>>> f = MassConfig(env="E1", loss="0.5", latency=2, fail=((1, 100),), join=((2, 50),), steps=200)
>>> f.n_start, f.n_robots, f.fault_tag, MassConfig.from_json(f.to_json()) == f
(3, 5, 'loss0.5_lat2_fail1@100_join2@50', True)
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, fields, replace
from functools import cached_property

import numpy as np

from pherocom.agent.cell import Cell
from pherocom.agent.errors import UsageError
from pherocom.agent.params import MAX_ROBOTS, ModelError, ModelParams, parse_strategy_code
from pherocom.agent.pheromone import concentrations
from pherocom.agent.radio import RadioModel
from pherocom.agent.rng import make_state
from pherocom.agent.radius import Radius

from . import faults, radio_link, replay
from pherocom.agent.delta import DEFAULT_GAP, DEFAULT_PERIOD, DEFAULT_REPEAT, VIBIT_VARIANTS
from pherocom.transport.wire import QBITS_MAX, QBITS_MIN, SIGNED_EXTRA_BYTES, qbits_for

from . import delta as vibit
from .lockstep import advance, new_state, outputs, state_bytes
from .maps import GridMap, load_env, load_map_file


MAX_STEPS = 100_000_000  # about 15 min per robot-run at 10^5 steps/s: beyond that a typo, not a plan
MAX_SEED = 2**31 - 1  # seed values (the results store and CSV exports keep them as plain integers)
MAX_SEED_COUNT = 1_000_000  # seeds of one command: beyond that a typo, not a plan
TRAILS_MAX_BYTES = 4 << 30  # int16 (x, y) per robot-step


@dataclass(frozen=True)
class MassConfig:
    """One mass-experiment setup (the mass spec); ``None`` fields take the environment's defaults.

    Cheap checks run on construction; :meth:`validate` also loads the map and checks what needs
    it (strategy code, start cells). ``to_json``/``from_json`` round-trip every field.
    """

    env: str | None = "E1"
    map_path: str | None = None
    robots: int | None = None
    strategies: str = "552"
    radius: int | None = 6  # None = unlimited range ('inf')
    iaca: bool = False
    steps: int | None = None
    beta: float | None = None
    seeds: tuple[int, ...] = (1,)
    record_trails: bool = False
    starts: tuple[Cell, ...] | None = None  # per robot
    replay: str | None = None  # 'authors': world.replay's seed-exact path instead of the lockstep engine
    rooms_path: str | None = None  # room labels of map_path (default: its .rooms.csv, else segmented)
    # faults (world/faults.py); the defaults are a perfect network and a fixed team
    loss: str = ""  # P (Bernoulli) or ge:P_GB,P_BG[,LOSS_G,LOSS_B], as the swarm's --loss
    latency: int = 0  # steps
    fail: tuple[tuple[int, int], ...] = ()  # (N, STEP): the N highest ids present fail at STEP
    join: tuple[tuple[int, int], ...] = ()  # (N, STEP): N more robots join at STEP (robots counts the start)
    # ViBIT variant and its accounting (world/delta.py; the defaults run the paper's path alone)
    vibit: str = "full"  # 'full' (the paper's whole window) | 'delta' (agent/delta.py)
    qbits: int | None = None  # wire precision of the byte count (None: transport.wire.qbits_for(beta))
    delta_period: int = DEFAULT_PERIOD  # 'delta': a full window every this many disseminations (0: never)
    delta_gap: int = DEFAULT_GAP  # 'delta': steps unheard before a robot counts as a new neighbour
    delta_repeat: int = DEFAULT_REPEAT  # 'delta': messages in a row that carry a cell that rose
    diagnose: bool = False  # 'delta': count what a full window would have added (world/delta.py dg)
    delta_catchup: bool = True  # 'delta' ablations (agent/delta.py): False = no catch-up,
    delta_enter: bool = True  # False = cells entering the window are not carried,
    delta_quiet: bool = True  # False = a robot alone sends its rises all the same
    bytes_every: int = 0  # count the bytes of 1 in k disseminations (hash-sampled; 0 = no count)
    frame_loss: float = 0.0  # loss per 100-byte frame (a message of k frames survives with (1-p)**k)
    unsigned_vibit: bool = False  # frames counted for the loss without the 65-byte signature
    exclusive: bool = False  # robots also avoid the cells others stand on, as the swarm's discs (not the paper's rule)
    radio: str = "disc"  # radio model (agent/radio.py; world/radio_link.py): disc (the paper's) | los | multiwall[:...]

    def __post_init__(self) -> None:
        Radius(self.radius)  # 0..20 or None
        if self.robots is not None and not 1 <= self.robots <= MAX_ROBOTS:
            raise ModelError(f"robots must be in 1..{MAX_ROBOTS}, got {self.robots}")
        if self.steps is not None and not 1 <= self.steps <= MAX_STEPS:
            raise ModelError(f"steps must be in 1..{MAX_STEPS:,}, got {self.steps}")
        if not self.seeds or any(not 1 <= int(s) <= MAX_SEED for s in self.seeds):
            raise ModelError(f"seeds must be in 1..{MAX_SEED:,}, got {list(self.seeds)[:5]}")
        if self.beta is not None and (math.isnan(self.beta) or not 0 <= self.beta <= 1):
            raise ModelError(f"evaporation rate beta must be in [0, 1], got {self.beta}")
        object.__setattr__(self, "loss", faults.loss_tag(self.loss))  # canonical: '0.50' and '0.5' are one setup
        for name in ("fail", "join"):
            object.__setattr__(self, name, tuple((int(n), int(k)) for n, k in getattr(self, name)))
        if not isinstance(self.latency, int) or not 0 <= self.latency <= faults.MAX_LATENCY:
            raise ModelError(f"latency must be 0..{faults.MAX_LATENCY} steps, got {self.latency}")
        if self.vibit not in VIBIT_VARIANTS:
            raise ModelError(f"vibit must be one of {', '.join(VIBIT_VARIANTS)}, got {self.vibit!r}")
        if self.qbits is not None and not QBITS_MIN <= self.qbits <= QBITS_MAX:
            raise ModelError(f"qbits must be in {QBITS_MIN}..{QBITS_MAX}, got {self.qbits}")
        if min(self.delta_period, self.delta_gap, self.bytes_every) < 0 or self.delta_repeat < 1:
            raise ModelError("delta_period, delta_gap and bytes_every must be >= 0, delta_repeat >= 1")
        if math.isnan(self.frame_loss) or not 0 <= self.frame_loss < 1:
            raise ModelError(f"frame_loss must be in [0, 1), got {self.frame_loss}")
        if self.latency and self.uses_vibit_state:
            raise ModelError("a ViBIT variant, byte count or frame loss cannot be combined with latency (not modelled together)")
        object.__setattr__(self, "radio", str(self.radio_model))  # canonical: 'multiwall:n=2' names its defaults too
        if self.replay is not None and self.exclusive:
            raise ModelError("--exclusive-cells cannot replay the authors' runs (their engine lets robots share cells)")
        if self.replay is not None:
            replay.check(self)
            if self.fault_tag:
                raise ModelError("--replay authors replays the authors' runs: it takes no faults")
            if self.radio != "disc":
                raise ModelError("--replay authors replays the authors' runs: their radio is the disc (no --radio)")

    @classmethod
    def from_args(cls, args) -> MassConfig:
        """The setup of ``pherocom mass``/``bench`` (deploy/mass_cmd.add_model_args), validated."""
        radius = Radius.parse(args.radius, iaca=False).cells
        if not args.map and not str(args.env or "").strip():
            raise UsageError("--env is empty: give an environment (E1 E2 E3 E1x2 E2x2 E3x2 E4) or --map FILE")
        if getattr(args, "rooms", None) and not args.map:
            raise UsageError("--rooms labels the cells of a --map FILE; the paper's environments bring their own")
        if args.workers is not None and args.workers < 1:
            raise UsageError(f"--workers must be >= 1, got {args.workers}")
        if args.beta is not None and not (0.0 <= args.beta <= 1.0):  # also catches NaN
            raise UsageError(f"--beta (evaporation rate) must be in [0, 1], got {args.beta}")
        events = {f: tuple(faults.parse_event(e, f"--{f}") for e in getattr(args, f, None) or ()) for f in ("fail", "join")}
        return cls(env=None if args.map else args.env, map_path=args.map, rooms_path=getattr(args, "rooms", None),
                   robots=args.robots, strategies=args.strategies, radius=radius,
                   iaca=args.iaca, steps=args.steps, beta=args.beta, seeds=seed_range(args.seeds, args.seed_start),
                   record_trails=getattr(args, "trails", False), replay=args.replay,
                   loss=getattr(args, "loss", None) or "", latency=getattr(args, "latency", None) or 0,
                   exclusive=getattr(args, "exclusive_cells", False), radio=getattr(args, "radio", None) or "disc",
                   **events, **{k: getattr(args, k) for k in ("vibit", "delta_period", "delta_gap", "delta_repeat", "bytes_every",
                                                               "frame_loss", "qbits") if hasattr(args, k)}).validate()

    def validate(self) -> MassConfig:
        """Load (and check) the map now, before any work; then the strategy code and start cells."""
        _ = self.gridmap
        parse_strategy_code(self.strategies, self.n_robots)
        faults.check(self.loss, self.latency, self.fail, self.join, self.n_steps, self.n_start)
        ring = faults.ring_bytes(self.n_robots, self.latency, self.rt.kernel(self.gridmap.shape), self.gridmap.shape)
        if ring > faults.RING_MAX_BYTES:
            raise ModelError(f"--latency {self.latency} keeps {ring / 2**30:.1f} GiB of messages in flight per run "
                             f"(at most {faults.RING_MAX_BYTES / 2**30:g}); use fewer steps of latency")
        if self.n_robots > MAX_ROBOTS:
            raise ModelError(f"--robots and --join make {self.n_robots} robots; a run has at most {MAX_ROBOTS}")
        _ = self.start_cells
        return self

    def to_json(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["seeds"] = list(self.seeds)
        d["starts"] = None if self.starts is None else [list(c) for c in self.starts]
        d["fail"], d["join"] = [list(e) for e in self.fail], [list(e) for e in self.join]
        return d

    @classmethod
    def from_json(cls, d: dict) -> MassConfig:
        d = dict(d)
        d["seeds"] = tuple(d.get("seeds") or (1,))
        if d.get("starts") is not None:
            d["starts"] = tuple(map(Cell.of, d["starts"]))
        return cls(**d)

    @cached_property
    def gridmap(self) -> GridMap:
        return load_map_file(self.map_path, self.rooms_path) if self.map_path else load_env(self.env or "E1")

    def check_trails_memory(self) -> None:
        """ModelError if recorded trails (int16 (x, y) per robot-step) would not fit TRAILS_MAX_BYTES."""
        need = self.n_steps * self.n_robots * 4 if self.record_trails else 0
        if need > TRAILS_MAX_BYTES:
            raise ModelError(f"trails of {self.n_robots} robots over {self.n_steps:,} steps need {need / 2**30:.1f} GiB "
                             f"per run (at most {TRAILS_MAX_BYTES / 2**30:g}); record fewer steps")

    @property
    def uses_vibit_state(self) -> bool:
        """A variant, a byte count or a frame loss: the engine runs world/delta.py's path."""
        return self.vibit != "full" or self.bytes_every > 0 or self.frame_loss > 0

    @property
    def radio_model(self) -> RadioModel:
        """The run's radio model; multiwall's distance scale is r_t (no communication: any scale)."""
        radius = 1 if self.iaca or self.radius == 0 else self.radius
        if radius is None and str(self.radio).strip().lower().startswith("multiwall"):
            raise ModelError("--radio multiwall needs a radius of 1..20 cells (its distance scale), got inf")
        return RadioModel.parse(self.radio, radius)

    @property
    def wire_qbits(self) -> int:
        return self.qbits or qbits_for(self.params.beta)

    @property
    def n_start(self) -> int:
        """Robots at the start."""
        return self.robots or self.gridmap.defaults.robots

    @property
    def n_robots(self) -> int:
        """Robots of the run: those at the start and those that join later (``join``)."""
        return self.n_start + sum(n for n, _ in self.join)

    @property
    def fault_tag(self) -> str:
        """The faults as a setup-key part ('' without faults)."""
        return faults.tag(self.loss, self.latency, self.fail, self.join)

    def fault_schedule(self) -> tuple[np.ndarray, np.ndarray]:
        """Per robot: the step it fails at (n_steps = never) and the step it joins at (0 = start)."""
        return faults.schedule(self.n_start, self.fail, self.join, self.n_steps)

    @property
    def n_steps(self) -> int:
        return self.steps or self.gridmap.defaults.steps

    @property
    def params(self) -> ModelParams:
        return ModelParams(beta=self.gridmap.defaults.beta if self.beta is None else self.beta)

    @property
    def rt(self) -> Radius:
        """The radius as one value (IACA-DI included)."""
        return Radius.IACA if self.iaca else Radius(self.radius)

    @property
    def radius_label(self) -> int | str:
        return Radius(self.radius).label

    @property
    def start_cells(self) -> tuple[tuple[int, int], ...]:
        m = self.gridmap
        cells = self.starts or m.start_cells(self.n_start)
        if not self.starts and self.n_robots > len(cells):  # joiners: the run's spread, cells not started on
            from .maps import spread_starts

            spare = [c for c in spread_starts(m.free, m.rooms, self.n_robots) if c not in cells]
            spare += list(spread_starts(m.free, m.rooms, self.n_robots))  # more robots than spread cells
            cells = tuple(cells) + tuple(spare[:self.n_robots - len(cells)])
        if len(cells) != self.n_robots:
            raise ModelError(f"{len(cells)} start cells given for {self.n_robots} robots")
        for k, (x, y) in enumerate(cells):
            if not (0 <= y < m.shape[0] and 0 <= x < m.shape[1]) or not m.free[y, x]:
                raise ModelError(f"start cell of robot {k} (x={x}, y={y}) is not a free cell of {m.name}")
        return tuple(cells)


def seed_range(n: int, start: int) -> tuple[int, ...]:
    """Seeds start..start+n-1 (``--seeds N --seed-start S``)."""
    if not 1 <= n <= MAX_SEED_COUNT:
        raise UsageError(f"--seeds must be in 1..{MAX_SEED_COUNT:,}, got {n}")
    if not 1 <= start <= MAX_SEED - n + 1:
        raise UsageError(f"--seed-start must be in 1..{MAX_SEED - n + 1:,}, got {start}")
    return tuple(range(start, start + n))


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
    vibit: dict | None = None  # world/delta.py's totals (vibit_totals), when the config asks for them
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
    strat = np.array([int(s) for s in parse_strategy_code(cfg.strategies, n)], np.int64)
    starts = np.array([(y, x) for x, y in cfg.start_cells], np.int64)
    radius = cfg.rt.kernel(m.shape)
    return m, p, n, strat, starts, radius


def delta_state(cfg: MassConfig, seed: int) -> vibit.DeltaState | None:
    """The run's ViBIT variant state (world/delta.py), or None on the paper's path."""
    m, p, n, _, _, radius = _kernel_args(cfg)
    if not (cfg.uses_vibit_state and radius > 0 and not cfg.iaca):
        return None
    return vibit.new_delta_state(n, m.shape, radius, cfg.vibit, cfg.delta_period, cfg.delta_gap,
                                 cfg.wire_qbits, cfg.bytes_every or (1 << 62), cfg.frame_loss, seed,
                                 signed=not cfg.unsigned_vibit, psi_min=p.psi_min, repeat=cfg.delta_repeat,
                                 diagnose=cfg.diagnose, catch=cfg.delta_catchup,
                                 enter=cfg.delta_enter, quiet=cfg.delta_quiet)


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
    m, p, n, strat, starts, radius = _kernel_args(cfg)
    steps = cfg.n_steps
    trails = np.zeros((steps if cfg.record_trails else 0, n, 2), np.int16)
    t0 = time.perf_counter()
    rl = None
    if cfg.replay:
        tp, tp_steps, cellsteps, S, scales, aggs, cells, diss = replay.run(cfg, seed, strat, starts, radius, trails)
        done = steps
        if on_steps is not None:
            on_steps(steps)
    else:
        fx = None
        if cfg.fault_tag:
            fail_at, join_at = cfg.fault_schedule()
            fx = faults.new_faults(cfg.loss, cfg.latency, fail_at, join_at, steps, seed, radius, m.shape)
        st = new_state(m.free, m.n_rooms, starts, steps, cfg.iaca, radius, p.psi_min, fx=fx)
        dx = delta_state(cfg, seed)
        rl = radio_link.new_link(cfg.radio_model, n, seed) if radius > 0 and not cfg.iaca else None
        rng = make_state(seed)
        gains = p.gains()
        done = 0
        chunk = max(1, min(steps, FIRST_CHUNK_ROBOT_STEPS // n))  # then sized from the measured pace
        while done < steps:
            if stop is not None and stop.is_set():
                raise Stopped(seed)
            c0 = time.perf_counter()
            t1 = min(steps, done + chunk)
            if check_at is not None and done < check_at < t1:
                t1 = check_at
            advance(st, m.free, m.rooms, m.n_rooms, strat, radius, cfg.iaca, t1, p.beta,
                    p.psi_min, p.psi_max, gains, p.r_v, p.mu, p.nu, p.inertial_force, rng, trails, dx,
                    cfg.exclusive, prof, rl)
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
    heat = np.empty(S.shape, np.float32)  # one grid at a time: no float64 copy of all of them
    for g in range(S.shape[0]):
        heat[g] = concentrations(S[g], scales[g], p.psi_min)
    lost = None if cfg.replay or not cfg.loss else st.fx.lost.copy()
    totals = vibit_totals(dx, int(diss.sum())) if not cfg.replay and dx is not None else None
    radio_lost = rl.lost.copy() if rl is not None else None if cfg.radio == "disc" else np.zeros(n, np.int64)
    return RunResult(int(seed), int(tp), tp_steps, cellsteps, heat, aggs, cells, diss, wall,
                     trails[:done] if cfg.record_trails else None, steps=done, lost=lost, vibit=totals,
                     radio_lost=radio_lost)


def vibit_totals(dx, disseminations: int) -> dict:
    """One run's ViBIT figures: bytes per dissemination (unsigned, and signed: +65 a frame) over
    the counted disseminations, frames per message, full windows and receptions lost."""
    t = dx.tot.sum(axis=0)
    k = int(t[vibit.T_COUNTED])
    bpd = float(t[vibit.T_BYTES]) / k if k else None
    return {"counted": k, "bytes": int(t[vibit.T_BYTES]), "bytes_sq": int(t[vibit.T_SQ]), "bytes_per_dissemination_unsigned": bpd,
            "bytes_per_dissemination": bpd + SIGNED_EXTRA_BYTES if k else None,
            "frames_per_dissemination": float(t[vibit.T_FRAMES]) / k if k else None,
            "full_fraction": float(t[vibit.T_FULL]) / disseminations if disseminations else None,
            "lost_receptions": int(t[vibit.T_LOST]),
            **({"diagnosis": dx.dg.sum(axis=0).tolist()} if dx.opt[vibit.O_DIAG] else {})}


def engine_bytes(cfg: MassConfig) -> dict[str, int]:
    """Bytes one run allocates, by kind: the engine's state ('grids' = robots x H x W x 8 with
    gossip, one grid with IACA; 'per_robot'; 'per_cell'), 'heatmaps' (its float32 result),
    'trails' (int16 (x, y) per robot-step when recorded) and 'total'. Linear in robots: no
    n x n table."""
    m = cfg.gridmap
    radius = cfg.rt.kernel(m.shape)
    n = cfg.n_robots
    out = state_bytes(n, m.shape, m.n_rooms, cfg.n_steps, cfg.iaca, radius)
    out.pop("total")
    if cfg.fault_tag:  # the Gilbert-Elliott links and the latency ring
        out["faults"] = (n * n if cfg.loss.startswith("ge:") else 0) + faults.ring_bytes(n, cfg.latency, radius, m.shape)
    out["heatmaps"] = (1 if cfg.iaca else n) * m.shape[0] * m.shape[1] * 4
    out["trails"] = cfg.n_steps * n * 4 if cfg.record_trails else 0
    out["total"] = sum(out.values())
    return out


_warm = False


def warm_up(cfg: MassConfig) -> None:
    """Compile or load the kernels once per process, before threads race to do it."""
    global _warm
    if not _warm:
        run_one(replace(cfg, steps=1, seeds=(1,), record_trails=False, fail=(), join=()), 1)
        _warm = True


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def run_many(cfg: MassConfig, workers: int | None = None,
             on_result: Callable[[RunResult], None] | None = None,
             on_steps: Callable[[int], None] | None = None,
             stop: threading.Event | None = None) -> Iterator[RunResult]:
    """Run every seed of ``cfg`` on ``workers`` threads; yields results in seed order.

    ``on_result`` is called as each run finishes (for progress bars and stores), ``on_steps(k)``
    as runs advance by k steps. When the caller stops early (an interrupt in the loop), running
    runs stop within a chunk instead of running to their end. ``stop`` may be set from outside
    too: the loop then raises Stopped.
    """
    workers = workers or default_workers()
    seeds = list(cfg.seeds)
    stop = stop or threading.Event()
    warm_up(cfg)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(run_one, cfg, s, on_steps, stop) for s in seeds]
        if on_result:
            for f in futures:
                f.add_done_callback(lambda fut: not fut.cancelled() and fut.exception() is None and on_result(fut.result()))
        try:
            for k, f in enumerate(futures):
                yield f.result()
                futures[k] = None  # the caller has it: drop our reference (memory of many big runs)
        finally:
            stop.set()
            for f in futures:
                if f is not None:
                    f.cancel()


def _stats(values: list[float]) -> dict:
    a = np.asarray(values, dtype=np.float64)
    sd = float(a.std(ddof=1)) if a.size > 1 else 0.0
    return {"mean": float(a.mean()), "sd": sd, "se": sd / math.sqrt(a.size) if a.size else 0.0}


def summarize(cfg: MassConfig, results: list[RunResult], wall_seconds: float) -> dict:
    """The JSON summary (contract of ``pherocom mass --json``)."""
    n = cfg.n_robots
    robot_steps = len(results) * faults.active_robot_steps(*cfg.fault_schedule(), cfg.n_steps)
    tp = _stats([r.task_points for r in results])
    summary = {
        "env": cfg.gridmap.name,
        "map": cfg.map_path,
        "robots": n,
        "strategies": cfg.strategies,
        "radius": cfg.radius_label,
        "iaca": cfg.iaca,
        "steps": cfg.n_steps,
        "beta": cfg.params.beta,
        "seeds": [r.seed for r in results],
        "start_cells": [list(c) for c in cfg.start_cells],
        "task_points": {**tp, "per_seed": [r.task_points for r in results]},
        "aggregations": {**_stats([int(r.aggregations.sum()) for r in results]),
                          "per_seed": [int(r.aggregations.sum()) for r in results]},
        "cells_received": {**_stats([int(r.cells_received.sum()) for r in results]),
                            "per_seed": [int(r.cells_received.sum()) for r in results]},
        "disseminations": {**_stats([int(r.disseminations.sum()) for r in results])},
        "robot_steps": robot_steps,
        "robot_steps_per_second": robot_steps / wall_seconds if wall_seconds > 0 else None,
        "wall_seconds": wall_seconds,
        "complete": len(results) == len(cfg.seeds),
    }
    if cfg.replay:
        summary.update(replay.summary_fields(cfg, results))
    if cfg.fault_tag:
        summary["faults"] = {"loss": cfg.loss, "latency": cfg.latency, "fail": [list(e) for e in cfg.fail],
                             "join": [list(e) for e in cfg.join], "robots_at_start": cfg.n_start}
        if cfg.loss:
            summary["lost"] = _stats([int(r.lost.sum()) for r in results])
    if cfg.uses_vibit_state:
        summary["vibit"] = vibit_summary(cfg, results)
    if cfg.radio != "disc":  # the swarm's summary counts the same frames as dropped.radio
        summary["radio"] = cfg.radio
        per_seed = [int(r.radio_lost.sum()) for r in results]
        summary["dropped"] = {"radio": {**_stats(per_seed), "per_seed": per_seed}}
    return summary


def vibit_summary(cfg: MassConfig, results: list[RunResult]) -> dict:
    """The variant and its mean figures over the runs that counted them."""
    out: dict = {"variant": cfg.vibit, "qbits": cfg.wire_qbits, "frame_loss": cfg.frame_loss,
                 "bytes_every": cfg.bytes_every}
    if cfg.vibit == "delta":
        out.update(period=cfg.delta_period, gap=cfg.delta_gap, repeat=cfg.delta_repeat)
    runs = [r.vibit for r in results if r.vibit]
    for key in ("bytes_per_dissemination", "bytes_per_dissemination_unsigned", "frames_per_dissemination",
                "full_fraction", "lost_receptions"):
        vals = [v[key] for v in runs if v[key] is not None]
        out[key] = _stats(vals) if vals else None
    return out
