"""Parameter sweeps over the mass engine, stored run by run, resumable.

A sweep is environments x robot counts x strategy codes x radii x seeds. Each
(setup, seed) is one job; jobs already in the results store are skipped, the
others run on worker threads (``world.mass.run_one`` releases the GIL, so
threads use every core with no pickling) and each finished run is committed to
the store at once by the main thread. Ctrl-C stops submitting and lets the
running runs finish (a second Ctrl-C, or SIGTERM, abandons them); whatever had
finished is already stored, so running the same sweep again resumes it.

Setup keys name a setup everywhere (store, CSV headers):
``E1_3_552_r6`` = env E1, 3 robots, strategy code 552, r_t = 6, with the
environment's default steps and beta; ``rinf`` is unlimited range, ``iaca`` the
centralised IACA-DI baseline; ``_T500`` / ``_b0.01`` are appended only when
steps or beta differ from the environment's defaults; ``_authors`` marks ``--replay authors`` runs (world.replay);
faults (world/faults.py) append their tag, e.g. ``_loss0.5`` or ``_fail4@20000``.

>>> parse_radii("0-2,inf", iaca=True)
['0', '1', '2', 'inf', 'iaca']
>>> parse_seeds("3"), parse_seeds("2-4,9")
((1, 2, 3), (2, 3, 4, 9))
>>> s = make_setup("E1", None, "552", "6")
>>> s.key, s.robots, s.steps, s.beta
('E1_3_552_r6', 3, 10000, 0.005)
>>> make_setup("E1", 3, "222", "iaca", steps=500).key
'E1_3_222_iaca_T500'
>>> make_setup("E1", 3, "552", "6", loss="0.50", fail=((1, 5000),)).key
'E1_3_552_r6_loss0.5_fail1@5000'
>>> make_setup("E1", 3, "552", "6", radio="los").key, make_setup("E1", 3, "552", "6", radio="disc").key
('E1_3_552_r6_los', 'E1_3_552_r6')
>>> parse_losses(["0,0.1", "ge:0.01,0.1"])
['', '0.1', 'ge:0.01,0.1,0,1']
"""

from __future__ import annotations

import csv
import math
import queue
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from pherocom.agent.params import RADIUS_MAX, ModelError, is_count, parse_strategy_code
from pherocom.agent.radio import RadioModel
from pherocom.agent.radius import Radius
from pherocom.agent.vibit_rule import VibitRule
from pherocom.world import faults
from pherocom.world.maps import ENVIRONMENTS, MapError, load_env
from pherocom.world.mass import MAX_SEED_COUNT, MassConfig, RunResult, default_workers, run_one, warm_up
from pherocom.world.stats import spread

from .progress import Progress, format_duration
from .store import ResultStore
from .study_homogeneity import homogeneity

RADIUS_ORDER = [str(r) for r in Radius.every()]


# ---------------------------------------------------------------------------
# parsing command-line lists
# ---------------------------------------------------------------------------
def _tokens(spec: str, what: str) -> list[str]:
    toks = [t.strip() for t in str(spec).split(",")]
    if not spec or any(not t for t in toks):
        raise ModelError(f"{what} list {spec!r} has an empty item")
    return toks


def parse_radii(spec: str | None, iaca: bool = False) -> list[str]:
    """'0-20,inf' -> ['0', ..., '20', 'inf'] (+ 'iaca'); items 0..20, 'inf', 'iaca', ranges a-b."""
    out: list[str] = []
    if spec:
        for t in _tokens(spec, "radius"):
            if "-" in t.lstrip("-") and not t.startswith("-"):
                a, b = t.split("-", 1)
                lo, hi = Radius.parse(a, iaca=False).cells, Radius.parse(b, iaca=False).cells
                if lo is None or hi is None:
                    raise ModelError(f"radius range {t!r}: both ends must be integers 0..{RADIUS_MAX}")
                if lo > hi:
                    raise ModelError(f"radius range {t!r} is empty (start > end)")
                out.extend(str(r) for r in range(lo, hi + 1))
            else:
                out.append(str(Radius.parse(t)))
    if iaca:
        out.append("iaca")
    if not out:
        raise ModelError("no radius given: use --radii (e.g. 0-20,inf) and/or --iaca")
    return sorted(set(out), key=RADIUS_ORDER.index)


def parse_seeds(spec: str | int) -> tuple[int, ...]:
    """A bare integer N means seeds 1..N; otherwise a list of seeds and ranges ('1-10,15')."""
    s = str(spec).strip()
    bad = ModelError(f"seeds {spec!r}: give a count N >= 1 (seeds 1..N) or a list of seeds >= 1 like 1-10,15")
    if is_count(s):
        if not 1 <= int(s) <= MAX_SEED_COUNT:
            raise ModelError(f"seeds {spec!r}: a count must be in 1..{MAX_SEED_COUNT:,}")
        return tuple(range(1, int(s) + 1))
    seeds: list[int] = []
    for t in _tokens(s, "seed"):
        a, sep, b = t.partition("-")
        if not is_count(a) or (sep and not is_count(b)):
            raise bad
        lo, hi = int(a), int(b) if sep else int(a)
        if lo < 1 or lo > hi:
            raise bad
        seeds.extend(range(lo, hi + 1))
    return tuple(sorted(set(seeds)))


def parse_envs(spec: str) -> list[str]:
    envs = _tokens(spec, "environment")
    for e in envs:
        if e not in ENVIRONMENTS:
            raise MapError(f"unknown environment {e!r}; choose from {', '.join(ENVIRONMENTS)}")
    return list(dict.fromkeys(envs))


def parse_ints(spec: str, what: str, lo: int = 1) -> list[int]:
    out = []
    for t in _tokens(spec, what):
        try:
            v = int(t)
        except ValueError:
            raise ModelError(f"{what} {t!r} is not an integer") from None
        if v < lo:
            raise ModelError(f"{what} must be >= {lo}, got {v}")
        out.append(v)
    return list(dict.fromkeys(out))


def parse_losses(values: Sequence[str] | None) -> list[str]:
    """``--loss`` values (repeatable): a list of probabilities '0,0.1,0.5', or one Gilbert-Elliott
    spec 'ge:P_GB,P_BG[,LOSS_G,LOSS_B]' per flag (its commas are its own). Canonical specs, '' = none."""
    out: list[str] = []
    for v in values or [""]:
        items = [v] if str(v).strip().lower().startswith("ge:") else (_tokens(v, "loss") if str(v).strip() else [""])
        out += [faults.loss_tag(t) for t in items]
    return list(dict.fromkeys(out))


def parse_codes(spec: str) -> list[str]:
    codes = _tokens(spec, "strategy code")
    for c in codes:
        parse_strategy_code(c, 1)
    return list(dict.fromkeys(codes))


# ---------------------------------------------------------------------------
# setups and jobs
# ---------------------------------------------------------------------------
def setup_key(cfg: MassConfig) -> str:
    """A sweep point's key, from its scenario (map, robots, strategies, radius, beta), its ViBIT
    rule and the mass engine's settings; the parts at the environment's or the rule's defaults add
    nothing (the module's docstring lists them)."""
    sc, d = cfg.scenario, load_env_cached(cfg.scenario.env).defaults
    k = f"{sc.env}_{sc.robots}_{sc.strategies}_{radius_tag(sc.radius)}"
    if cfg.steps != d.steps:
        k += f"_T{cfg.steps}"
    if sc.beta != d.beta:
        k += f"_b{sc.beta:g}"
    if cfg.replay:
        k += f"_{cfg.replay}"
    if cfg.fault_tag:
        k += f"_{cfg.fault_tag}"
    if cfg.vibit.tag:
        k += f"_{cfg.vibit.tag}"
    if cfg.qbits is not None:
        k += f"_q{cfg.qbits}"
    if cfg.frame_loss:
        k += f"_fl{cfg.frame_loss:g}"
    if cfg.radio != "disc":
        k += f"_{RadioModel.parse(cfg.radio, 1).tag}"
    return k


def radius_tag(r: Radius) -> str:
    """'iaca', else 'r' and the radius ('r6', 'rinf')."""
    return "iaca" if r.iaca else f"r{r}"


@dataclass(frozen=True)
class Setup:
    """One sweep point: the mass run it is (``mass``, seeds aside; robots, steps and beta resolved
    to the environment's), built by :func:`make_setup`. Its key is derived from it (setup_key);
    env, robots, strategies, radius ('0'..'20', 'inf' or 'iaca'), steps and beta are its columns
    in the store and the CSV exports."""

    mass: MassConfig

    @property
    def env(self) -> str:
        return self.mass.scenario.env

    @property
    def robots(self) -> int:
        return self.mass.scenario.robots

    @property
    def strategies(self) -> str:
        return self.mass.scenario.strategies

    @property
    def radius(self) -> str:
        return str(self.mass.scenario.radius)

    @property
    def steps(self) -> int:
        return self.mass.steps

    @property
    def beta(self) -> float:
        return self.mass.scenario.beta

    @property
    def fault_tag(self) -> str:
        return self.mass.fault_tag

    @property
    def key(self) -> str:
        return setup_key(self.mass)

    @property
    def group(self) -> tuple[str, int, str, int, float]:
        """The setup without its radius (one curve of figure 6)."""
        return (self.env, self.robots, self.strategies, self.steps, self.beta)

    def as_dict(self) -> dict:
        """The store's setup row: the columns, and the ViBIT accounting off its defaults."""
        m = self.mass
        return {"env": self.env, "robots": self.robots, "strategies": self.strategies,
                "radius": self.radius, "steps": self.steps, "beta": self.beta,
                **{k: v for k, v in (("vibit", m.vibit.variant), ("qbits", m.qbits),
                                     ("frame_loss", m.frame_loss), ("radio", m.radio))
                   if v != {"vibit": "full", "qbits": None, "frame_loss": 0.0, "radio": "disc"}[k]}}

    def config(self, record_trails: bool = False) -> MassConfig:
        return replace(self.mass, record_trails=True) if record_trails else self.mass


@lru_cache(maxsize=None)
def load_env_cached(env: str):
    return load_env(env)


def make_setup(env: str, robots: int | None, strategies: str, radius: str,
               steps: int | None = None, beta: float | None = None, replay: str | None = None,
               loss: str = "", latency: int = 0, fail: tuple = (), join: tuple = (),
               vibit: Vibit | None = None, radio: str = "disc") -> Setup:
    d = load_env_cached(env).defaults
    parse_strategy_code(strategies, robots or d.robots)
    if radius not in RADIUS_ORDER:
        raise ModelError(f"radius {radius!r} must be 0..{RADIUS_MAX}, 'inf' or 'iaca'")
    r = Radius.parse(radius)
    v = vibit or Vibit()
    given = v.rule  # only delta's parameters are the sweep's (the others' would not change the key)
    rule = VibitRule(given.variant, *((given.period, given.gap, given.repeat) if given.is_delta else ()))
    MassConfig.of(radio=radio, radius=r)  # a bad model (or multiwall without a radius) is named first
    counts = v.count_bytes or (rule.variant, v.qbits, v.frame_loss) != ("full", None, 0.0)  # a ViBIT point: its bytes
    cfg = MassConfig.of(env=env, robots=int(robots or d.robots), strategies=str(strategies), radius=r,
                        steps=int(steps or d.steps), beta=float(d.beta if beta is None else beta), replay=replay,
                        loss=loss, latency=int(latency), fail=fail, join=join, vibit=rule, qbits=v.qbits,
                        frame_loss=float(v.frame_loss), radio=radio, bytes_every=64 if counts else 0)
    if cfg.fault_tag:
        faults.check(cfg.loss, cfg.latency, cfg.fail, cfg.join, cfg.steps, cfg.n_start)
    n_free = int(load_env_cached(env).free.sum())
    if cfg.n_start > n_free:  # found at planning (and --dry-run), not when runs start
        raise MapError(f"{env} has {n_free} free cells, fewer than {cfg.n_start} robots")
    return Setup(cfg)


@dataclass(frozen=True)
class Vibit:
    """One ViBIT point of a sweep (world/vibit.py): the rule, the wire precision and the frame loss."""

    rule: VibitRule = VibitRule()
    qbits: int | None = None
    frame_loss: float = 0.0
    count_bytes: bool = False  # count its bytes even on the paper's path (hash-sampled; the run and key stay)


def grid(envs: Sequence[str], robots: Sequence[int | None], codes: Sequence[str], radii: Sequence[str],
         steps: int | None = None, beta: float | None = None, replay: str | None = None,
         losses: Sequence[str] = ("",), latencies: Sequence[int] = (0,), fail: tuple = (),
         join: tuple = (), vibits: Sequence[Vibit] = (Vibit(),), radios: Sequence[str] = ("disc",)) -> list[Setup]:
    """The cross product, in a stable order (env, robots, code, radius, loss, latency, variant, radio);
    ``fail`` and ``join`` (one schedule) apply to every setup."""
    out = []
    for e in envs:
        for n in robots or [None]:
            for c in codes:
                for r in radii:
                    for lo in losses:
                        for la in latencies:
                            for v in vibits:
                                out += [make_setup(e, n, c, r, steps, beta, replay, lo, la, fail, join, v, ro)
                                        for ro in radios]
    return list(dict.fromkeys(out))


@dataclass(frozen=True)
class Job:
    setup: Setup
    seed: int


def sort_key(s: Setup) -> tuple:
    return _order(s.as_dict())


def _order(row: dict) -> tuple:
    """A setup's place in tables: by env (E1, E1x2, E4 first), robots, code, steps, beta, radius."""
    env = row["env"]
    env_i = ENVIRONMENTS.index(env) if env in ENVIRONMENTS else 99
    return ({"E1": 0, "E1x2": 1, "E4": 2}.get(env, 3), env_i, row["robots"], row["strategies"], row["steps"],
            row["beta"], RADIUS_ORDER.index(row["radius"]))


# ---------------------------------------------------------------------------
# cost model (for the up-front estimate and a work-weighted ETA)
# ---------------------------------------------------------------------------
# Seconds per robot-step on one of 2 busy cores: C0 for the robot's own turn, C1 per cell
# merged in aggregation (fitted on the 3300 runs of `reproduce --quick` on the
# project's 2-core machine, both threads busy; single-thread runs are ~1.4x faster).
C0 = 1.05e-6
C1 = 3.4e-9
ACCEPT = 0.75  # share of (N-1) messages a robot accepts per step at unlimited range (lockstep, random order)


@lru_cache(maxsize=None)
def _cells_per_message(env: str, radius: str) -> float:
    """E[in range * clipped window area] over random pairs of free cells."""
    if radius in ("0", "iaca"):
        return 0.0
    m = load_env_cached(env)
    h, w = m.shape
    if radius == "inf":
        return float(h * w)
    r = int(radius)
    ys, xs = np.nonzero(m.free)
    rng = np.random.default_rng(0)
    a = rng.integers(0, ys.size, 20000)
    b = rng.integers(0, ys.size, 20000)
    ya, xa, yb, xb = ys[a], xs[a], ys[b], xs[b]
    inr = np.maximum(np.abs(ya - yb), np.abs(xa - xb)) <= r
    area = (np.minimum(h, yb + r + 1) - np.maximum(0, yb - r)) * (np.minimum(w, xb + r + 1) - np.maximum(0, xb - r))
    return float((inr * area).mean())


@dataclass(frozen=True)
class CostModel:
    """Seconds of one run: ``per_run + robot-steps * (c0 + c1 * cells merged per robot-step)``."""

    c0: float = C0
    c1: float = C1
    per_run: float = 0.0
    source: str = "constants fitted on the 2-core machine"

    def seconds(self, s: Setup) -> float:
        if not s.fault_tag:
            cells = ACCEPT * (s.robots - 1) * _cells_per_message(s.env, s.radius)
            return self.per_run + s.steps * s.robots * (self.c0 + self.c1 * cells)
        # faults: the robot-steps actually taken, and the merges the loss leaves
        m = s.mass
        robot_steps = faults.active_robot_steps(*faults.schedule(s.robots, m.fail, m.join, s.steps), s.steps)
        kept = 1.0 - faults.mean_loss(m.loss)
        cells = kept * ACCEPT * (robot_steps / s.steps - 1) * _cells_per_message(s.env, s.radius)
        return self.per_run + robot_steps * (self.c0 + self.c1 * max(0.0, cells))


DEFAULT_COST = CostModel()
# the calibration runs: own turns dominate; merging dominates; almost nothing (the per-run overhead)
CALIBRATION = (("E1", 3, "552", "0", 20_000), ("E4", 12, "552", "13", 1_500), ("E1", 3, "552", "0", 10))
STORE_SECONDS = 0.004  # committing one run (and its homogeneity) to the store, the main thread
# the sweep's long runs cost less per robot-step than the sub-second calibration runs predict: the
# measured whole-sweep ratio was 0.885 (reproduce --quick --seeds 2, 2 threads, load 9-22) and
# 0.81 (reproduce --quick, 1 thread, load 2-3; 3,899 runs, 22m58s against 28m18s)
CALIBRATION_BIAS = 0.85


def timed_run(cfg: MassConfig, workers: int, seed: int = 1) -> float:
    """Mean wall seconds of one run of ``cfg``, run on ``workers`` threads at once (as a sweep runs them)."""
    out: list[float] = []
    threads = [threading.Thread(target=lambda: out.append(run_one(cfg, seed).wall_seconds))
               for _ in range(max(1, workers))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return float(np.mean(out))


def calibrate(workers: int, cost: CostModel = DEFAULT_COST) -> CostModel:
    """``cost`` scaled to this machine under its present load: the calibration runs (about a
    second of work in all), each on ``workers`` threads at once as the sweep runs them, against
    what ``cost`` predicts for them. One factor for both terms: on a shared machine two fitted
    constants from sub-second runs are noise."""
    a, b, c = (make_setup(e, n, code, r, steps) for e, n, code, r, steps in CALIBRATION)
    for s in (a, b):  # compiled (or loaded from numba's cache) before any timing
        run_one(make_setup(s.env, s.robots, s.strategies, s.radius, 2).config(), 1)
    per_run = timed_run(c.config(), workers) + STORE_SECONDS
    base = replace(cost, per_run=0.0)
    k = CALIBRATION_BIAS * max(timed_run(a.config(), workers) + timed_run(b.config(), workers) - 2 * per_run,
                               1e-3) / (base.seconds(a) + base.seconds(b))
    return CostModel(cost.c0 * k, cost.c1 * k, per_run, f"calibrated just now on {workers} thread(s): x{k:.2f}")


def estimate_seconds(s: Setup, cost: CostModel | None = None) -> float:
    """Estimated seconds of one run of ``s`` on one worker thread."""
    return (cost or DEFAULT_COST).seconds(s)


def estimate_wall(jobs: Iterable[Job], workers: int, cost: CostModel | None = None) -> float:
    """Wall seconds for ``jobs`` on ``workers`` threads (longest job bounds it below)."""
    costs = [estimate_seconds(j.setup, cost) for j in jobs]
    if not costs:
        return 0.0
    return max(sum(costs) / max(1, workers), max(costs))


# ---------------------------------------------------------------------------
# running
# ---------------------------------------------------------------------------
ArraysFor = Callable[[Setup, int], Sequence[str]]


def _arrays(res: RunResult, kinds: Sequence[str]) -> dict[str, np.ndarray]:
    out = {}
    for k in kinds:
        if k == "cellsteps":
            out[k] = res.cellsteps.astype(np.int32)
        elif k == "heatmaps":
            out[k] = res.heatmaps.astype(np.float32)
        elif k == "tp_steps":
            out[k] = res.tp_steps.astype(np.int32)
        else:
            raise ValueError(f"unknown array kind {k!r}")
    return out


@dataclass
class SweepOutcome:
    planned: int  # jobs in the sweep
    skipped: int  # already stored when it started
    executed: int  # runs computed and stored by this invocation
    stored: int  # runs of this sweep in the store now
    interrupted: bool
    wall_seconds: float
    estimate_seconds: float
    session: int
    errors: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return self.stored >= self.planned

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("planned", "skipped", "executed", "stored", "interrupted",
                                              "wall_seconds", "estimate_seconds", "session")} | {
            "complete": self.complete}


class _Stop:
    """Signal state: 'graceful' after a first Ctrl-C, 'abandon' after a second or SIGTERM."""

    def __init__(self) -> None:
        self.level = 0
        self.signal_name = ""

    def on_sigint(self, signum, frame) -> None:
        self.level = min(2, self.level + 1)
        self.signal_name = "SIGINT"

    def on_sigterm(self, signum, frame) -> None:
        self.level = 2
        self.signal_name = "SIGTERM"


def pending_jobs(setups: Sequence[Setup], seeds: Sequence[int], store: ResultStore,
                 done: set[tuple[str, int]] | None = None) -> tuple[list[Job], int]:
    """Jobs not yet in the store (seed-major, costly first within a seed) and how many were skipped.

    ``done``: the store's (key, seed) pairs, when the caller has read them already.
    """
    done = store.done_pairs() if done is None else done
    jobs, skipped = [], 0
    for seed in seeds:
        batch = []
        for s in setups:
            if (s.key, int(seed)) in done:
                skipped += 1
            else:
                batch.append(Job(s, int(seed)))
        batch.sort(key=lambda j: -estimate_seconds(j.setup))
        jobs.extend(batch)
    return jobs, skipped


def plan_jobs(setups: Sequence[Setup], seeds: Sequence[int], store: ResultStore,
              seeds_for: Callable[[Setup], Sequence[int]] | None = None) -> tuple[list[Job], int]:
    """The jobs still to run and how many are already stored.

    ``seeds_for(setup)`` overrides ``seeds`` per setup (reproduce uses fewer
    seeds for costly setups).
    """
    if seeds_for is None:
        return pending_jobs(setups, seeds, store)
    jobs, skipped = [], 0
    done = store.done_pairs()  # once, not once per seed
    for seed in sorted({x for s in setups for x in seeds_for(s)}):
        j, k = pending_jobs([s for s in setups if seed in seeds_for(s)], [seed], store, done)
        jobs += j
        skipped += k
    return jobs, skipped


def run_sweep(setups: Sequence[Setup], seeds: Sequence[int], store: ResultStore, *,
              workers: int | None = None, arrays_for: ArraysFor | None = None,
              label: str = "sweep", command: str = "", progress: bool | None = None,
              seeds_for: Callable[[Setup], Sequence[int]] | None = None,
              on_plan: Callable[[list[Job], int, float], None] | None = None,
              executor=None, cost: CostModel | None = None) -> SweepOutcome:
    """Run every (setup, seed) not yet stored; store each as it finishes.

    ``on_plan(jobs, skipped, estimated_wall_seconds)`` is called before any
    run starts. Handles SIGINT/SIGTERM itself when called from the main
    thread and returns with ``interrupted=True``.

    ``executor`` runs the jobs: local threads (``ThreadExecutor``, the
    default) or a cluster (``tools.cluster.DaskExecutor``); either puts
    ``(job, result, error)`` on a queue that this thread drains into the store.
    """
    workers = (executor.workers if executor is not None else None) or workers or default_workers()
    jobs, skipped = plan_jobs(setups, seeds, store, seeds_for)
    est = estimate_wall(jobs, workers, cost)
    if on_plan:  # may raise to run nothing (e.g. the user declined a long run)
        on_plan(jobs, skipped, est)
    planned = len(jobs) + skipped
    keys = [s.key for s in setups]
    session = store.begin_session(command, planned, skipped)
    t0 = time.monotonic()
    if not jobs:
        store.end_session(session, "complete")
        return SweepOutcome(planned, skipped, 0, store.count(keys), False, 0.0, 0.0, session)

    ex = executor if executor is not None else ThreadExecutor(workers)
    # every run brings its cellsteps back (for its coverage homogeneity); the store keeps arrays_for's
    kinds_for = (lambda j: tuple(dict.fromkeys(("cellsteps", *(arrays_for(j.setup, j.seed) if arrays_for else ())))))
    results: queue.Queue = queue.Queue()
    stop = _Stop()
    executed, errors = 0, []
    work_total = sum(estimate_seconds(j.setup, cost) for j in jobs)
    bar = Progress(len(jobs), label, work_total=work_total, enabled=progress)
    noted = 0
    with _signals_to(stop), bar:
        ex.start(jobs, kinds_for, results)
        while True:
            if stop.level >= 2:
                ex.stop(2)
                break
            if stop.level == 1 and noted < 1:
                noted = 1
                note = ex.stop(1)
                if bar.enabled:
                    bar.set_note(note)
                else:
                    print(f"pherocom {label.split()[0]}: {note}", file=sys.stderr, flush=True)
            try:
                job, res, err = results.get(timeout=0.1)
            except queue.Empty:
                if ex.done() and results.empty():
                    break
                continue
            executed += _handle(store, job, res, err, session, arrays_for, errors)
            bar.advance(1, work=estimate_seconds(job.setup, cost))
            if err is not None:
                stop.level = max(stop.level, 1)
        # store whatever finished in the meantime, even when abandoning
        while True:
            try:
                job, res, err = results.get_nowait()
            except queue.Empty:
                break
            executed += _handle(store, job, res, err, session, arrays_for, errors)
    wall = time.monotonic() - t0
    stored = store.count(keys)
    interrupted = bool(stop.level) and not errors
    status = "complete" if stored >= planned else ("error" if errors else "interrupted")
    store.end_session(session, status)
    if errors:
        raise SweepError(f"{len(errors)} run(s) failed; first: {errors[0]}")
    return SweepOutcome(planned, skipped, executed, stored, interrupted and stored < planned, wall, est, session)


@contextmanager
def _signals_to(stop: _Stop):
    """SIGINT and SIGTERM go to ``stop`` while in the block (from the main thread only)."""
    old = {}
    if threading.current_thread() is threading.main_thread():
        old[signal.SIGINT] = signal.signal(signal.SIGINT, stop.on_sigint)
        old[signal.SIGTERM] = signal.signal(signal.SIGTERM, stop.on_sigterm)
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


class ThreadExecutor:
    """The local executor: ``workers`` threads of this process (run_one releases the GIL)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._lock = threading.Lock()
        self._todo: deque[Job] = deque()
        self._in_flight = 0  # taken by a thread and not yet on the results queue
        self._stopped = False

    def start(self, jobs: Sequence[Job], kinds_for, results: queue.Queue) -> None:
        # Load kernels (numba cache) and maps once, before threads.
        warm_up(MassConfig.of(env="E1", robots=3))
        configs: dict[Setup, MassConfig] = {}
        for j in jobs:
            if j.setup not in configs:
                cfg = j.setup.config()
                cfg.start_cells  # noqa: B018 - resolve the map and start cells in this thread
                configs[j.setup] = cfg
        self._todo.extend(jobs)

        def worker() -> None:
            while True:
                with self._lock:
                    if self._stopped or not self._todo:
                        return
                    job = self._todo.popleft()
                    self._in_flight += 1
                try:
                    res, err = run_one(configs[job.setup], job.seed), None
                except BaseException as e:  # reported by the main thread
                    res, err = None, e
                results.put((job, res, err))
                with self._lock:
                    self._in_flight -= 1

        for i in range(min(self.workers, len(jobs))):
            threading.Thread(target=worker, name=f"sweep-{i}", daemon=True).start()

    def done(self) -> bool:
        with self._lock:
            return self._in_flight == 0 and (self._stopped or not self._todo)

    def stop(self, level: int) -> str:
        """Start no more runs; returns the note shown to the user."""
        with self._lock:
            self._stopped = True
            n = self._in_flight
        return f"stopping: finishing {n} running run(s); Ctrl-C again to abandon them"


class SweepError(RuntimeError):
    """A run raised inside the sweep (a bug, not bad input)."""


def _handle(store, job, res, err, session, arrays_for, errors) -> int:
    if err is not None:
        errors.append(f"{job.setup.key} seed {job.seed}: {type(err).__name__}: {err}")
        return 0
    kinds = tuple(arrays_for(job.setup, job.seed)) if arrays_for else ()
    hom = homogeneity(res.cellsteps, load_env_cached(job.setup.env).free) if res.cellsteps.size else None
    ok = store.add_run(job.setup.key, job.setup.as_dict(), job.seed, res.task_points, res.aggregations,
                       res.cells_received, res.disseminations, res.wall_seconds, session=session,
                       arrays=_arrays(res, kinds), homogeneity=hom,
                       extra=_extra(res))
    return int(ok)


def _extra(res: RunResult) -> dict | None:
    """A run's stored extras: its ViBIT figures, the frames the radio model lost."""
    out = {"vibit": {k: res.vibit[k] for k in VIBIT_COLUMNS}} if res.vibit else {}
    if res.radio_lost is not None:
        out["dropped_radio"] = int(res.radio_lost.sum())
    return out or None


def interrupted_message(cmd: str, out: SweepOutcome, where: str) -> str:
    return (f"pherocom {cmd}: interrupted: {out.stored} of {out.planned} runs are stored in {where} "
            f"({out.executed} new); run the same command again to resume")


# ---------------------------------------------------------------------------
# statistics and export
# ---------------------------------------------------------------------------
def stats(values: Sequence[float]) -> dict:
    """{n, mean, sd, se} of task-points (world/stats.py)."""
    return spread(values).as_dict()


def setup_stats(store: ResultStore, keys: Iterable[str] | None = None) -> dict[str, dict]:
    """Per setup key: task-points n/mean/sd/se and the means of the counters."""
    want = set(keys) if keys is not None else None
    by_key: dict[str, list[dict]] = {}
    for r in store.runs():
        if want is None or r["key"] in want:
            by_key.setdefault(r["key"], []).append(r)
    out = {}
    for k, rs in by_key.items():
        d = stats([r["task_points"] for r in rs])
        for c in ("aggregations", "cells_received", "disseminations", "wall_seconds"):
            d[f"{c}_mean"] = float(np.mean([r[c] for r in rs]))
        d["seeds"] = [r["seed"] for r in rs]
        out[k] = d
    return out


def _ordered_setups(store: ResultStore, keys: Iterable[str] | None) -> list[dict]:
    rows = store.setups()
    if keys is not None:
        want = list(dict.fromkeys(keys))
        pos = {k: i for i, k in enumerate(want)}
        return sorted((r for r in rows if r["key"] in pos), key=lambda r: pos[r["key"]])
    return sorted(rows, key=_order)


def export_wide(store: ResultStore, path: str | Path, keys: Iterable[str] | None = None,
                metric: str = "task_points") -> int:
    """The paper's layout: a header row naming setups, then one row per seed. Returns rows written."""
    if metric not in ("task_points", "aggregations", "cells_received", "disseminations", "wall_seconds"):
        raise ModelError(f"unknown metric {metric!r}")
    setups = _ordered_setups(store, keys)
    cols = [s["key"] for s in setups]
    table: dict[int, dict[str, object]] = {}
    for k in cols:
        for r in store.runs(k):
            table.setdefault(r["seed"], {})[k] = r[metric]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["seed", *cols])
        for seed in sorted(table):
            w.writerow([seed, *(table[seed].get(k, "") for k in cols)])
    return len(table)


# a run's ViBIT figures (world/mass.vibit_totals), stored with its per-robot counters when counted
VIBIT_COLUMNS = ("bytes_per_dissemination", "bytes_per_dissemination_unsigned", "frames_per_dissemination",
                 "full_fraction", "lost_receptions")
LONG_COLUMNS = ("key", "env", "robots", "strategies", "radius", "steps", "beta", "seed", "task_points",
                "aggregations", "cells_received", "disseminations", "wall_seconds", *VIBIT_COLUMNS)


def _cell(v) -> str:
    """A ViBIT figure in the long CSV ('' when the run did not count it)."""
    return "" if v is None else f"{v:.6g}" if isinstance(v, float) else str(v)


def export_long(store: ResultStore, path: str | Path, keys: Iterable[str] | None = None) -> int:
    """One row per run with every setup field. Returns rows written."""
    setups = _ordered_setups(store, keys)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = 0
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(LONG_COLUMNS)
        for s in setups:
            for r in store.runs(s["key"]):
                w.writerow([s["key"], s["env"], s["robots"], s["strategies"], s["radius"], s["steps"], s["beta"],
                            r["seed"], r["task_points"], r["aggregations"], r["cells_received"],
                            r["disseminations"], round(r["wall_seconds"], 4),
                            *(_cell(r["per_robot"].get("vibit", {}).get(k)) for k in VIBIT_COLUMNS)])
                n += 1
    return n


def plan_line(n_jobs: int, skipped: int, est: float, workers: int, cost: CostModel | None = None) -> str:
    how = f"cost model {cost.source}" if cost is not None else "longer if the CPU is shared"
    return (f"{n_jobs + skipped} runs planned, {skipped} already stored, {n_jobs} to run on {workers} "
            f"worker(s); estimated {format_duration(est)} ({how})")
