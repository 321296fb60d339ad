"""Model parameters and strategy codes (DESIGN.md section 2, the paper's table).

>>> parse_strategy_code("552", 4)
(<Strategy.INERTIAL: 5>, <Strategy.INERTIAL: 5>, <Strategy.DETERMINISTIC: 2>, <Strategy.INERTIAL: 5>)
>>> ModelParams().deposit_gain(1)  # rho = 1 adds about 0.218 * (1 - psi)
0.218...
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from enum import IntEnum

from .errors import ModelError

RADIUS_MAX = 20  # the paper's largest finite transmission radius
PSI_MIN, PSI_MAX = 1e-5, 1.0  # the pheromone range (ModelParams' psi_min, psi_max)


class Strategy(IntEnum):
    """Movement strategies; the value is the digit used in strategy codes."""

    RANDOM = 1
    DETERMINISTIC = 2
    STOCHASTIC = 3
    ELITIST = 4
    INERTIAL = 5


MAX_ROBOTS = 1024  # robot ids of one run, mass or swarm


def is_count(text: str) -> bool:
    """ASCII decimal digits only (``str.isdigit`` also takes '²' and other digits ``int`` refuses).

    >>> is_count("12"), is_count(" 3 "), is_count("²"), is_count(""), is_count("-1")
    (True, True, False, False, False)
    """
    return re.fullmatch(r"[0-9]+", str(text).strip()) is not None


def parse_strategy_code(code: str, robots: int) -> tuple[Strategy, ...]:
    """One strategy per robot, cycling through the digits of ``code``."""
    code = str(code).strip()
    if not code or not code.isdigit():
        raise ModelError(f"strategy code {code!r} must be digits 1-5 (1 random, 2 deterministic, 3 stochastic, 4 elitist, 5 inertial)")
    bad = sorted({c for c in code if c not in "12345"})
    if bad:
        raise ModelError(f"strategy code {code!r} has unknown digit(s) {''.join(bad)}; use 1 random, 2 deterministic, 3 stochastic, 4 elitist, 5 inertial")
    if robots < 1:
        raise ModelError(f"robots must be >= 1, got {robots}")
    return tuple(Strategy(int(code[i % len(code)])) for i in range(robots))


def _finite_rate(name: str, value: float, lo: float, hi: float) -> float:
    v = float(value)
    if math.isnan(v) or not (lo <= v <= hi):
        raise ModelError(f"{name} must be a number in [{lo}, {hi}], got {value}")
    return v


@dataclass(frozen=True)
class ModelParams:
    """The paper's parameters; ``beta`` defaults per environment (see world.maps)."""

    beta: float = 0.005  # evaporation rate per step
    psi_min: float = PSI_MIN
    psi_max: float = PSI_MAX
    alpha: float = 0.5  # deposit amount
    delta: float = 0.1  # deposit rate
    eta: float = 2.0  # evaporation compensation
    mu: float = 0.3  # elitist fraction
    nu: float = 0.3  # stochastic fraction
    inertial_force: float = 2.0
    r_v: int = 1  # vision = deposition radius
    _checked: bool = field(default=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _finite_rate("beta (evaporation rate)", self.beta, 0.0, 1.0)
        for name in ("alpha", "delta", "mu", "nu"):
            _finite_rate(name, getattr(self, name), 0.0, 1.0)
        _finite_rate("eta", self.eta, 0.0, 1e6)
        _finite_rate("inertial_force", self.inertial_force, 0.0, 1e6)
        if not (0 < self.psi_min < self.psi_max):
            raise ModelError(f"need 0 < psi_min < psi_max, got {self.psi_min}, {self.psi_max}")
        if int(self.r_v) != self.r_v or self.r_v < 1:
            raise ModelError(f"r_v must be an integer >= 1, got {self.r_v}")

    def deposit_gain(self, rho: int) -> float:
        """Fraction of (psi_max - psi) added at Chebyshev distance ``rho``."""
        return self.alpha * (self.delta * math.e) ** (self.eta * rho / math.pi)

    def gains(self):
        """Deposit gains for rho = 0..r_v as a float64 array (kernel input)."""
        import numpy as np

        return np.array([self.deposit_gain(r) for r in range(self.r_v + 1)], dtype=np.float64)
