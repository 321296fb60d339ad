"""The ViBIT rule a robot sends by: its variant and parameters, with their defaults written once.

Three variants: 'full' (the paper's whole window at every dissemination), 'delta' (the cells new
since the last send, open loop; agent/vibit_delta.py) and 'sync' (a delta kept exact by
acknowledgements riding on the broadcasts; agent/vibit_sync.py). ``period``, ``gap`` and ``repeat``
are delta's parameters (``repeat`` also sync's); ``catch_up``, ``enter`` and ``quiet`` False are
delta's ablations (the mass engine's, no flag). Both engines' specs hold one (world/mass.py's
MassConfig, world/specs.py's SwarmSpec) and agent.robot.RobotModel takes it. Their JSON keeps
the flat keys they always had (``vibit``, ``delta_period``, ...). The bounds of the numbers are
:meth:`VibitRule.check`'s: the swarm caps them (its flags' messages), the mass engine only keeps
them non-negative (its spec's message). Light: no numpy, no numba.

>>> r = VibitRule("delta", period=20)
>>> r.is_delta, r.is_sync, r.tag, VibitRule().tag, VibitRule("sync", repeat=3).tag
(True, False, 'delta_K20', '', 'sync_R3')
>>> r.to_json(ablations=False)
{'vibit': 'delta', 'delta_period': 20, 'delta_gap': 50, 'delta_repeat': 2}
>>> VibitRule.from_json({"vibit": "sync", "steps": 5}) == VibitRule("sync"), VibitRule.from_json(r.to_json()) == r
(True, True)
>>> VibitRule("delta", repeat=5000).check(ValueError, capped=False)   # the mass engine's bounds
>>> VibitRule("delta", repeat=5000).check(ValueError, capped=True)
Traceback (most recent call last):
...
ValueError: --delta-repeat must be in 1..1000, got 5000
>>> VibitRule("sparse")
Traceback (most recent call last):
...
pherocom.agent.errors.ModelError: vibit must be one of full, delta, sync, got 'sparse'
"""

from __future__ import annotations

import operator
from dataclasses import dataclass, fields

from .errors import ModelError

VIBIT_VARIANTS = ("full", "delta", "sync")
DEFAULT_PERIOD = 0  # disseminations between two periodic full windows (0: none)
DEFAULT_GAP = 50  # steps without hearing a robot before it counts as a new neighbour
DEFAULT_REPEAT = 2  # messages in a row that carry a cell that rose

# each field's JSON key (the specs' flat keys, the command-line flags' names)
_KEYS = {"variant": "vibit", "period": "delta_period", "gap": "delta_gap", "repeat": "delta_repeat",
         "catch_up": "delta_catchup", "enter": "delta_enter", "quiet": "delta_quiet"}
JSON_KEYS = tuple(_KEYS.values())
_ABLATIONS = ("catch_up", "enter", "quiet")
# the swarm's caps (its robots' step counters and a message's repeat list stay small)
PERIOD_MAX = GAP_MAX = 1_000_000
REPEAT_MAX = 1000


@dataclass(frozen=True)
class VibitRule:
    """How a robot disseminates: ``variant`` and the delta rule's parameters (agent/vibit_delta.py)."""

    variant: str = "full"  # full | delta | sync
    period: int = DEFAULT_PERIOD  # delta: a full window every this many disseminations (0: never)
    gap: int = DEFAULT_GAP  # delta: steps unheard before a robot counts as a new neighbour
    repeat: int = DEFAULT_REPEAT  # delta, sync: messages in a row that carry a cell that rose
    catch_up: bool = True  # delta ablations: False = no catch-up,
    enter: bool = True  # False = cells entering the window are not carried,
    quiet: bool = True  # False = a robot alone sends its rises all the same

    def __post_init__(self) -> None:
        if self.variant not in VIBIT_VARIANTS:
            raise ModelError(f"vibit must be one of {', '.join(VIBIT_VARIANTS)}, got {self.variant!r}")
        for name in ("period", "gap", "repeat"):
            v = getattr(self, name)
            try:
                object.__setattr__(self, name, operator.index(v))  # numpy ints too, never 2.5
            except TypeError:
                raise ModelError(f"{_KEYS[name]} must be an integer, got {v!r}") from None
        for name in _ABLATIONS:
            object.__setattr__(self, name, bool(getattr(self, name)))

    def check(self, error: type[Exception], *, capped: bool, bytes_every: int = 0) -> None:
        """Raise ``error`` for a number out of bounds: with ``capped`` the swarm's (period and gap
        0..PERIOD_MAX, repeat 1..REPEAT_MAX, in its flags' words), else the mass engine's (>= 0,
        repeat >= 1, with its byte sampling ``bytes_every``, which its message names too)."""
        if capped:
            if not 0 <= self.period <= PERIOD_MAX or not 0 <= self.gap <= GAP_MAX:
                raise error(f"--delta-period and --delta-gap must be in 0..{PERIOD_MAX}")
            if not 1 <= self.repeat <= REPEAT_MAX:
                raise error(f"--delta-repeat must be in 1..{REPEAT_MAX}, got {self.repeat}")
        elif min(self.period, self.gap, bytes_every) < 0 or self.repeat < 1:
            raise error("delta_period, delta_gap and bytes_every must be >= 0, delta_repeat >= 1")

    @property
    def is_delta(self) -> bool:
        return self.variant == "delta"

    @property
    def is_sync(self) -> bool:
        return self.variant == "sync"

    @property
    def tag(self) -> str:
        """The rule as a setup-key part: '' for 'full', else the variant and each parameter off its
        default (_K period, _G gap, _R repeat)."""
        if self.variant == "full":
            return ""
        off = (("K", self.period, DEFAULT_PERIOD), ("G", self.gap, DEFAULT_GAP), ("R", self.repeat, DEFAULT_REPEAT))
        return self.variant + "".join(f"_{t}{v}" for t, v, d in off if v != d)

    def to_json(self, ablations: bool = True) -> dict:
        """The flat keys (without the ablations: the swarm's config, which has none)."""
        return {_KEYS[f.name]: getattr(self, f.name) for f in fields(self) if ablations or f.name not in _ABLATIONS}

    @classmethod
    def from_json(cls, d: dict) -> VibitRule:
        """From a dict with (some of) to_json's keys; other keys are ignored."""
        return cls(**{name: d[key] for name, key in _KEYS.items() if key in d})
