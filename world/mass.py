"""Mass experiments: configure, run many seeds on all cores, summarise.

A :class:`MassConfig` is the scenario both engines run (world/scenario.py), the ViBIT rule
(agent/vibit_rule.py) and the mass engine's own settings; :meth:`MassConfig.of` builds one from
flat keywords, the keys of its JSON.

>>> cfg = MassConfig.of(env="E1", robots=3, strategies="552", radius=6, seeds=(1,), steps=200)
>>> r = run_one(cfg, 1)
>>> bool(r.task_points >= 0 and r.cellsteps.sum() == 200 * 3)
True
>>> run_one(cfg, 1).task_points == r.task_points   # same seed, same result
True
>>> MassConfig.from_json(cfg.to_json()) == cfg, cfg.scenario.radius, MassConfig.of(iaca=True).scenario.radius
(True, Radius('6'), Radius('iaca'))
>>> f = MassConfig.of(env="E1", loss="0.5", latency=2, fail=((1, 100),), join=((2, 50),), steps=200)
>>> f.n_start, f.n_robots, f.fault_tag, MassConfig.from_json(f.to_json()) == f
(3, 5, 'loss0.5_lat2_fail1@100_join2@50', True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import cached_property

import numpy as np

from pherocom.agent.cell import Cell
from pherocom.agent.errors import UsageError
from pherocom.agent.params import MAX_ROBOTS, ModelError, ModelParams, parse_strategy_code
from pherocom.agent.radio import RadioModel
from pherocom.agent.radius import Radius
from pherocom.agent.vibit_rule import JSON_KEYS as VIBIT_KEYS, VibitRule
from pherocom.transport.wire import QBITS_MAX, QBITS_MIN, qbits_for

from . import faults, replay

from .maps import GridMap
from .scenario import Scenario


MAX_STEPS = 100_000_000  # about 15 min per robot-run at 10^5 steps/s: beyond that a typo, not a plan
MAX_SEED = 2**31 - 1  # seed values (the results store and CSV exports keep them as plain integers)
MAX_SEED_COUNT = 1_000_000  # seeds of one command: beyond that a typo, not a plan
TRAILS_MAX_BYTES = 4 << 30  # int16 (x, y) per robot-step


# the JSON's keys in the order of the flat spec before it (tune's stored studies compare them)
_JSON_ORDER = ("env", "map_path", "robots", "strategies", "radius", "iaca", "steps", "beta", "seeds", "record_trails",
               "starts", "replay", "rooms_path", "loss", "latency", "fail", "join", "qbits", "diagnose", "bytes_every",
               "frame_loss", "unsigned_vibit", "exclusive", "radio")


@dataclass(frozen=True)
class MassConfig:
    """One mass-experiment setup (the mass spec): the scenario, the ViBIT rule and the engine's own
    settings; the scenario's ``None`` fields take the environment's defaults.

    Cheap checks run on construction; :meth:`validate` also loads the map and checks what needs
    it (strategy code, start cells). ``to_json``/``from_json`` round-trip every field.
    """

    scenario: Scenario = Scenario(robots=None)  # map, robots at the start, strategies, radius (IACA-DI too), beta
    vibit: VibitRule = VibitRule()  # full (the paper's whole window) | delta | sync (agent/vibit_rule.py)
    steps: int | None = None
    seeds: tuple[int, ...] = (1,)
    record_trails: bool = False
    replay: str | None = None  # 'authors': world.replay's seed-exact path instead of the lockstep engine
    # faults (world/faults.py); the defaults are a perfect network and a fixed team
    loss: str = ""  # P (Bernoulli) or ge:P_GB,P_BG[,LOSS_G,LOSS_B], as the swarm's --loss
    latency: int = 0  # steps
    fail: tuple[tuple[int, int], ...] = ()  # (N, STEP): the N highest ids present fail at STEP
    join: tuple[tuple[int, int], ...] = ()  # (N, STEP): N more robots join at STEP (robots counts the start)
    # the ViBIT rule's accounting (world/vibit.py; the defaults run the paper's path alone)
    qbits: int | None = None  # wire precision of the byte count (None: transport.wire.qbits_for(beta))
    diagnose: bool = False  # 'delta': count what a full window would have added (world/vibit_diagnosis.py)
    bytes_every: int = 0  # count the bytes of 1 in k disseminations (hash-sampled; 0 = no count)
    frame_loss: float = 0.0  # loss per 100-byte frame (a message of k frames survives with (1-p)**k)
    unsigned_vibit: bool = False  # frames counted for the loss without the 65-byte signature
    exclusive: bool = False  # robots also avoid the cells others stand on, as the swarm's discs (not the paper's rule)
    radio: str = "disc"  # radio model (agent/radio.py; world/radio_link.py): disc (the paper's) | los | multiwall[:...]

    def __post_init__(self) -> None:
        sc = self.scenario
        if sc.seed != Scenario.seed:  # the swarm's; silently ignored it would look like a seed that was run
            raise ModelError(f"the mass engine runs its seeds (seeds=...), not a scenario's seed (got {sc.seed})")
        if sc.robots is not None and not 1 <= sc.robots <= MAX_ROBOTS:
            raise ModelError(f"robots must be in 1..{MAX_ROBOTS}, got {sc.robots}")
        if self.steps is not None and not 1 <= self.steps <= MAX_STEPS:
            raise ModelError(f"steps must be in 1..{MAX_STEPS:,}, got {self.steps}")
        if not self.seeds or any(not 1 <= int(s) <= MAX_SEED for s in self.seeds):
            raise ModelError(f"seeds must be in 1..{MAX_SEED:,}, got {list(self.seeds)[:5]}")
        if sc.beta is not None and (math.isnan(sc.beta) or not 0 <= sc.beta <= 1):
            raise ModelError(f"evaporation rate beta must be in [0, 1], got {sc.beta}")
        object.__setattr__(self, "loss", faults.loss_tag(self.loss))  # canonical: '0.50' and '0.5' are one setup
        for name in ("fail", "join"):
            object.__setattr__(self, name, tuple((int(n), int(k)) for n, k in getattr(self, name)))
        if not isinstance(self.latency, int) or not 0 <= self.latency <= faults.MAX_LATENCY:
            raise ModelError(f"latency must be 0..{faults.MAX_LATENCY} steps, got {self.latency}")
        if self.qbits is not None and not QBITS_MIN <= self.qbits <= QBITS_MAX:
            raise ModelError(f"qbits must be in {QBITS_MIN}..{QBITS_MAX}, got {self.qbits}")
        self.vibit.check(ModelError, capped=False, bytes_every=self.bytes_every)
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
    def of(cls, *, env: str | None = "E1", map_path: str | None = None, rooms_path: str | None = None,
           robots: int | None = None, strategies: str = "552", radius: int | Radius | None = 6, iaca: bool = False,
           beta: float | None = None, starts: tuple[Cell, ...] | None = None, **own) -> MassConfig:
        """From flat keywords (the JSON's): the scenario's, ``radius`` 0..20 or None (unlimited) or a
        Radius, ``iaca`` for IACA-DI; ``own`` are MassConfig's other fields."""
        r = radius if isinstance(radius, Radius) else Radius(radius)  # a bad radius is named first
        scenario = Scenario(env=env, map_path=map_path, rooms_path=rooms_path, robots=robots, strategies=strategies,
                            radius=Radius.IACA if iaca else r, beta=beta, starts=starts)
        return cls(scenario, **own)

    @classmethod
    def from_args(cls, args) -> MassConfig:
        """The setup of ``pherocom mass``/``bench`` (deploy/mass_cmd.add_model_args), validated."""
        radius = Radius.parse(args.radius, iaca=False)
        if not args.map and not str(args.env or "").strip():
            raise UsageError("--env is empty: give an environment (E1 E2 E3 E1x2 E2x2 E3x2 E4) or --map FILE")
        if getattr(args, "rooms", None) and not args.map:
            raise UsageError("--rooms labels the cells of a --map FILE; the paper's environments bring their own")
        if args.workers is not None and args.workers < 1:
            raise UsageError(f"--workers must be >= 1, got {args.workers}")
        if args.beta is not None and not (0.0 <= args.beta <= 1.0):  # also catches NaN
            raise UsageError(f"--beta (evaporation rate) must be in [0, 1], got {args.beta}")
        events = {f: tuple(faults.parse_event(e, f"--{f}") for e in getattr(args, f, None) or ()) for f in ("fail", "join")}
        return cls.of(env=None if args.map else args.env, map_path=args.map, rooms_path=getattr(args, "rooms", None),
                      robots=args.robots, strategies=args.strategies, radius=radius, iaca=args.iaca, steps=args.steps,
                      beta=args.beta, seeds=seed_range(args.seeds, args.seed_start),
                      record_trails=getattr(args, "trails", False), replay=args.replay,
                      loss=getattr(args, "loss", None) or "", latency=getattr(args, "latency", None) or 0,
                      exclusive=getattr(args, "exclusive_cells", False), radio=getattr(args, "radio", None) or "disc",
                      vibit=VibitRule.from_json({k: getattr(args, k) for k in VIBIT_KEYS if hasattr(args, k)}),
                      **events, **{k: getattr(args, k) for k in ("bytes_every", "frame_loss", "qbits") if hasattr(args, k)}
                      ).validate()

    def validate(self) -> MassConfig:
        """Load (and check) the map now, before any work; then the strategy code and start cells."""
        _ = self.gridmap
        parse_strategy_code(self.scenario.strategies, self.n_robots)
        faults.check(self.loss, self.latency, self.fail, self.join, self.n_steps, self.n_start)
        ring = faults.ring_bytes(self.n_robots, self.latency, self.scenario.radius.kernel(self.gridmap.shape),
                                 self.gridmap.shape)
        if ring > faults.RING_MAX_BYTES:
            raise ModelError(f"--latency {self.latency} keeps {ring / 2**30:.1f} GiB of messages in flight per run "
                             f"(at most {faults.RING_MAX_BYTES / 2**30:g}); use fewer steps of latency")
        if self.n_robots > MAX_ROBOTS:
            raise ModelError(f"--robots and --join make {self.n_robots} robots; a run has at most {MAX_ROBOTS}")
        _ = self.start_cells
        return self

    def to_json(self) -> dict:
        """Flat keys: the scenario's (``radius`` and ``iaca``), the engine's, the rule's as the flags
        (vibit, delta_period, ...)."""
        sc = self.scenario
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("scenario", "vibit")}
        d |= {"env": sc.env, "map_path": sc.map_path, "rooms_path": sc.rooms_path, "robots": sc.robots,
              "strategies": sc.strategies, "radius": sc.radius.cells, "iaca": sc.radius.iaca, "beta": sc.beta,
              "seeds": list(self.seeds), "starts": None if sc.starts is None else [list(c) for c in sc.starts],
              "fail": [list(e) for e in self.fail], "join": [list(e) for e in self.join]}
        return {k: d[k] for k in _JSON_ORDER} | self.vibit.to_json()

    @classmethod
    def from_json(cls, d: dict) -> MassConfig:
        """From to_json's keys (tune's stored studies have them all, or some: the others take the defaults)."""
        d = {k: v for k, v in d.items() if k not in VIBIT_KEYS} | {"vibit": VibitRule.from_json(d)}
        d["seeds"] = tuple(d.get("seeds") or (1,))
        if d.get("starts") is not None:
            d["starts"] = tuple(map(Cell.of, d["starts"]))
        return cls.of(**d)

    @property
    def gridmap(self) -> GridMap:
        return self.scenario.gridmap

    def check_trails_memory(self) -> None:
        """ModelError if recorded trails (int16 (x, y) per robot-step) would not fit TRAILS_MAX_BYTES."""
        need = self.n_steps * self.n_robots * 4 if self.record_trails else 0
        if need > TRAILS_MAX_BYTES:
            raise ModelError(f"trails of {self.n_robots} robots over {self.n_steps:,} steps need {need / 2**30:.1f} GiB "
                             f"per run (at most {TRAILS_MAX_BYTES / 2**30:g}); record fewer steps")

    @property
    def uses_vibit_state(self) -> bool:
        """A variant, a byte count or a frame loss: the engine runs world/vibit.py's path."""
        return self.vibit.variant != "full" or self.bytes_every > 0 or self.frame_loss > 0

    @property
    def radio_model(self) -> RadioModel:
        """The run's radio model; multiwall's distance scale is r_t (no communication: any scale)."""
        r = self.scenario.radius
        radius = 1 if r.iaca or r.cells == 0 else r.cells
        if radius is None and str(self.radio).strip().lower().startswith("multiwall"):
            raise ModelError("--radio multiwall needs a radius of 1..20 cells (its distance scale), got inf")
        return RadioModel.parse(self.radio, radius)

    @property
    def wire_qbits(self) -> int:
        return self.qbits or qbits_for(self.params.beta)

    @property
    def n_start(self) -> int:
        """Robots at the start."""
        return self.scenario.n_robots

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
        return self.scenario.params

    def __getstate__(self) -> dict:
        """Pickled without the cached start cells (a Dask task ships the config; the worker spreads its own)."""
        return {k: v for k, v in self.__dict__.items() if k != "start_cells"}

    @cached_property  # a map's spread of starts (E4's: ~4 ms) is asked for several times per run
    def start_cells(self) -> tuple[tuple[int, int], ...]:
        m = self.gridmap
        starts = self.scenario.starts
        cells = starts or m.start_cells(self.n_start)
        if not starts and self.n_robots > len(cells):  # joiners: the run's spread, cells not started on
            from .maps import spread_starts

            spare = [c for c in spread_starts(m.free, m.rooms, self.n_robots) if c not in cells]
            spare += list(spread_starts(m.free, m.rooms, self.n_robots))  # more robots than spread cells
            cells = tuple(cells) + tuple(spare[:self.n_robots - len(cells)])
        if len(cells) != self.n_robots:
            raise ModelError(f"{len(cells)} start cells given for {self.n_robots} robots")
        m.check_starts(cells, ModelError)
        return tuple(cells)


def seed_range(n: int, start: int) -> tuple[int, ...]:
    """Seeds start..start+n-1 (``--seeds N --seed-start S``)."""
    if not 1 <= n <= MAX_SEED_COUNT:
        raise UsageError(f"--seeds must be in 1..{MAX_SEED_COUNT:,}, got {n}")
    if not 1 <= start <= MAX_SEED - n + 1:
        raise UsageError(f"--seed-start must be in 1..{MAX_SEED - n + 1:,}, got {start}")
    return tuple(range(start, start + n))


# The driver, the thread pool, the summary and the memory model have their own modules; their
# names stay importable from here.
from .mass_memory import engine_bytes  # noqa: E402
from .mass_pool import default_workers, run_many  # noqa: E402
from .mass_run import (  # noqa: E402
    CHUNK_SECONDS, FIRST_CHUNK_ROBOT_STEPS, RunResult, Stopped, _kernel_args, delta_state, run_one, vibit_totals,
    warm_up)
from .mass_summary import summarize, vibit_summary  # noqa: E402

__all__ = ["CHUNK_SECONDS", "FIRST_CHUNK_ROBOT_STEPS", "MAX_SEED", "MAX_SEED_COUNT", "MAX_STEPS", "TRAILS_MAX_BYTES",
           "MassConfig", "RunResult", "Stopped", "default_workers", "delta_state", "engine_bytes", "run_many", "run_one",
           "seed_range", "summarize", "vibit_summary", "vibit_totals", "warm_up"]
