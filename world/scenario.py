"""The scenario both engines run: the map and its rooms, the robots, their start cells, strategies and model.

A frozen value held by both engines' specs (world/specs.py's SwarmSpec, world/mass.py's
MassConfig), so that the map, the model's parameters and the start cells come from one place.
``robots`` None and an IACA-DI ``radius`` are the mass engine's only; ``seed`` and the fields
``resolved()`` fills are the swarm's (the mass engine runs its own seeds). ``validate()`` is the swarm's check,
with its command line's messages. ``resolved()`` fills what every process of a swarm run must
agree on (the start cells, and a user's map itself, so that a robot on another host, where the
launcher's file does not exist, has the same cells and rooms).

>>> s = Scenario(env="E1", robots=4, strategies="52", radius=Radius.parse("inf")).validate()
>>> s.gridmap.name, s.params.beta, [int(s.strategy(k)) for k in range(5)]
('E1', 0.005, [5, 2, 5, 2, 5])
>>> Scenario(env="E4", robots=None).n_robots, Scenario(radius=Radius.IACA).radius   # the mass engine's
(12, Radius('iaca'))
>>> r = s.resolved()
>>> r.starts == s.gridmap.start_cells(4), Scenario.from_json(r.to_json()) == r
(True, True)
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from functools import cached_property

from pherocom.agent.cell import Cell
from pherocom.agent.errors import UsageError
from pherocom.agent.params import MAX_ROBOTS, ModelParams, Strategy, parse_strategy_code
from pherocom.agent.radius import Radius

Cells = tuple[Cell, ...]


@dataclass(frozen=True)
class Scenario:
    """What a swarm runs. ``None``: the environment's value (beta) or the deterministic default."""

    env: str | None = "E1"  # one of the paper's environments; None with map_path
    map_path: str | None = None  # a user's map file ('#' wall, '.' free) instead of env
    rooms_path: str | None = None  # room labels of map_path (default: its .rooms.csv, else segmented)
    robots: int | None = 3  # None: the environment's default (the mass engine's)
    strategies: str = "552"  # one digit per robot, cycling
    radius: Radius = field(default_factory=Radius)  # r_t, 0..20 or unlimited (IACA-DI: the mass engine only)
    seed: int = 1
    beta: float | None = None  # evaporation rate
    # filled by resolved(): what the run's processes share
    starts: Cells | None = None  # (x, y) per robot; None: the map's spread start cells
    map_name: str | None = None
    map_text: str | None = None  # a user's map travels with the spec...
    map_rooms: tuple[tuple[int, ...], ...] | None = None  # ...with its room labels

    def validate(self) -> Scenario:
        """UsageError, ModelError or MapError with the command line's one-line message; self if fine."""
        from pherocom.world.maps import ENVIRONMENTS

        if self.map_path is None and self.map_text is None and self.env not in ENVIRONMENTS:
            raise UsageError(f"unknown environment {self.env!r}; choose one of {', '.join(ENVIRONMENTS)}")
        if self.robots is not None and not 1 <= self.robots <= MAX_ROBOTS:
            raise UsageError(f"--robots must be in 1..{MAX_ROBOTS}, got {self.robots}")
        if self.seed < 1:
            raise UsageError(f"--seed must be >= 1 (as for pherocom mass), got {self.seed}")
        if self.radius.iaca:
            raise UsageError("--radius iaca: IACA-DI is the mass engine's centralised baseline (pherocom mass --iaca)")
        parse_strategy_code(self.strategies, self.n_robots)
        self.gridmap.check_starts(self.start_cells, UsageError)  # MapError for a bad file
        _ = self.params  # ModelError for a bad beta
        return self

    def __getstate__(self) -> dict:
        """Pickled without the cached map: a Dask task ships the scenario, the worker loads its map."""
        return {k: v for k, v in self.__dict__.items() if k != "gridmap"}

    @cached_property
    def gridmap(self):
        import numpy as np

        from .maps import load_env, load_map_file, make_map, parse_map_text

        if self.map_text:
            free = parse_map_text(self.map_text, self.map_path or "the run's map")
            rooms = np.asarray(self.map_rooms, dtype=np.int32) if self.map_rooms is not None else None
            return make_map(self.map_name or "map", free, rooms)
        return load_map_file(self.map_path, self.rooms_path) if self.map_path else load_env(self.env or "E1")

    @property
    def params(self) -> ModelParams:
        return ModelParams(beta=self.gridmap.defaults.beta if self.beta is None else float(self.beta))

    @property
    def n_robots(self) -> int:
        """Robots at the start."""
        return self.robots or self.gridmap.defaults.robots

    @property
    def start_cells(self) -> Cells:
        return self.starts if self.starts is not None else self.gridmap.start_cells(self.n_robots)

    def strategy(self, rid: int) -> Strategy:
        """Robot ``rid``'s strategy: the code's digits, cycling (robots added later continue the cycle)."""
        return parse_strategy_code(self.strategies, rid + 1)[rid]

    def resolved(self) -> Scenario:
        """With the start cells and, for a user's map, the map itself."""
        gm = self.gridmap
        mine = self.map_path is not None or self.map_text is not None
        return replace(self, env=None if mine else gm.name, starts=tuple(map(Cell.of, self.start_cells)),
                       map_name=gm.name, map_text=gm.to_text() if mine else None,
                       map_rooms=tuple(map(tuple, gm.rooms.tolist())) if mine else None)

    # -- JSON (flat keys, merged into the swarm spec's) --------------------------------
    def to_json(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["radius"] = self.radius.label
        for k in ("starts", "map_rooms"):
            d[k] = None if d[k] is None else [list(c) for c in d[k]]
        return d

    @classmethod
    def from_json(cls, d: dict) -> Scenario:
        """From a dict with (some of) to_json's keys; other keys are ignored."""
        kw = {f.name: d[f.name] for f in fields(cls) if f.name in d}
        if "radius" in kw:
            kw["radius"] = Radius.parse(kw["radius"], iaca=False)
        if kw.get("starts") is not None:
            kw["starts"] = tuple(map(Cell.of, kw["starts"]))
        if kw.get("map_rooms") is not None:
            kw["map_rooms"] = tuple(tuple(int(v) for v in row) for row in kw["map_rooms"])
        return cls(**kw)


def gridmap_from_config(cfg: dict):
    """The run's map from a run configuration (config.json, or the launcher's config reply)."""
    return Scenario.from_json(cfg).gridmap
