"""Packet loss and latency models, each with its own seeded RNG.

A receiver asks its loss model ``drop()`` once per message that is in range and
fresh, so a seed reproduces the same drops for the same offered sequence.

>>> b = Bernoulli(0.25, seed=1)
>>> sum(b.drop() for _ in range(10000)) / 10000
0.2564
>>> ge = parse_loss("ge:0.01,0.1", seed=1)
>>> (round(ge.mean_loss, 4), parse_loss("0").mean_loss)
(0.0909, 0.0)
>>> parse_loss("1.5")
Traceback (most recent call last):
...
ValueError: loss probability must be in [0, 1], got 1.5 (in loss spec '1.5')
>>> lat = Latency(0.02, 0.005, seed=1)
>>> bool(0.015 <= lat.sample() <= 0.025)
True
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field


def _prob(value: object, what: str, spec: str) -> float:
    try:
        p = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number, got {value!r} (in loss spec {spec!r})") from None
    if math.isnan(p) or not 0.0 <= p <= 1.0:
        raise ValueError(f"{what} must be in [0, 1], got {value} (in loss spec {spec!r})")
    return p


@dataclass
class NoLoss:
    """Every message gets through."""

    mean_loss: float = field(default=0.0, init=False)

    def drop(self, nbytes: int = 0) -> bool:
        return False


@dataclass
class Bernoulli:
    """Independent losses with probability ``p``."""

    p: float
    seed: int | None = None
    rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.p = _prob(self.p, "loss probability", str(self.p))
        self.rng = random.Random(self.seed)

    @property
    def mean_loss(self) -> float:
        return self.p

    def drop(self, nbytes: int = 0) -> bool:
        return self.rng.random() < self.p


@dataclass
class GilbertElliott:
    """Bursty loss: a two-state Markov chain (good/bad), each state with its own loss.

    Per message: lose it with the current state's probability, then move
    good -> bad with ``p_gb`` or bad -> good with ``p_bg``. The first state is
    drawn from the stationary distribution, so the loss rate is stationary from
    the first message: mean_loss = (p_bg * loss_good + p_gb * loss_bad) / (p_gb + p_bg).
    Bursts in the bad state last 1 / p_bg messages on average.
    """

    p_gb: float
    p_bg: float
    loss_good: float = 0.0
    loss_bad: float = 1.0
    seed: int | None = None
    bad: bool = field(init=False, default=False)
    rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        spec = f"ge:{self.p_gb},{self.p_bg},{self.loss_good},{self.loss_bad}"
        self.p_gb = _prob(self.p_gb, "p_gb (good->bad)", spec)
        self.p_bg = _prob(self.p_bg, "p_bg (bad->good)", spec)
        self.loss_good = _prob(self.loss_good, "loss_good", spec)
        self.loss_bad = _prob(self.loss_bad, "loss_bad", spec)
        if self.p_gb + self.p_bg == 0:
            raise ValueError(f"p_gb and p_bg cannot both be 0 (in loss spec {spec!r})")
        self.rng = random.Random(self.seed)
        self.bad = self.rng.random() < self.p_bad

    @property
    def p_bad(self) -> float:
        """Stationary probability of the bad state."""
        return self.p_gb / (self.p_gb + self.p_bg)

    @property
    def mean_loss(self) -> float:
        return (1 - self.p_bad) * self.loss_good + self.p_bad * self.loss_bad

    def drop(self, nbytes: int = 0) -> bool:
        lost = self.rng.random() < (self.loss_bad if self.bad else self.loss_good)
        if self.rng.random() < (self.p_bg if self.bad else self.p_gb):
            self.bad = not self.bad
        return lost


@dataclass
class PerFrame:
    """Loss ``p`` per radio frame of FRAME_BYTES (IEEE 802.15.4 carries about 100 bytes): a message
    of k frames is lost if any of them is, with probability 1 - (1 - p)**k ('frame:P').

    >>> m = PerFrame(0.1, seed=3)
    >>> round(sum(m.drop(550) for _ in range(20000)) / 20000, 2), round(1 - 0.9 ** 6, 2)
    (0.47, 0.47)
    """

    p: float
    seed: int | None = None
    rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.p = _prob(self.p, "loss probability per frame", str(self.p))
        self.rng = random.Random(self.seed)

    @property
    def mean_loss(self) -> float:
        return self.p

    def drop(self, nbytes: int = 0) -> bool:
        frames = max(1, -(-int(nbytes) // FRAME_BYTES))
        return self.rng.random() >= (1.0 - self.p) ** frames


FRAME_BYTES = 100
LossModel = NoLoss | Bernoulli | GilbertElliott | PerFrame


def parse_loss(spec: str | float | None, seed: int | None = None) -> LossModel:
    """'0.1' (Bernoulli), 'frame:0.1' (per 100-byte frame), 'ge:p_gb,p_bg[,loss_good,loss_bad]',
    or '', 'none', '0' (no loss)."""
    text = "" if spec is None else str(spec).strip().lower()
    if text in ("", "none", "off"):
        return NoLoss()
    if text.startswith("frame:"):
        return PerFrame(_prob(text[6:].strip(), "loss probability per frame", str(spec)), seed=seed)
    if text.startswith("ge:"):
        parts = [t.strip() for t in text[3:].split(",")]
        if len(parts) not in (2, 4) or not all(parts):
            raise ValueError(f"Gilbert-Elliott loss spec is 'ge:p_gb,p_bg[,loss_good,loss_bad]', got {spec!r}")
        names = ("p_gb (good->bad)", "p_bg (bad->good)", "loss_good", "loss_bad")
        vals = [_prob(v, n, str(spec)) for v, n in zip(parts, names)]
        return GilbertElliott(*vals, seed=seed)
    p = _prob(text, "loss probability", str(spec))
    return NoLoss() if p == 0 else Bernoulli(p, seed=seed)


@dataclass
class Latency:
    """Delivery delay: uniform in [mean_s - jitter_s, mean_s + jitter_s] (jitter <= mean keeps the mean)."""

    mean_s: float = 0.0
    jitter_s: float = 0.0
    seed: int | None = None
    rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        m, j = float(self.mean_s), float(self.jitter_s)
        if not (math.isfinite(m) and math.isfinite(j)) or m < 0 or j < 0 or j > m:
            raise ValueError(f"latency needs 0 <= jitter <= mean (seconds), got mean={self.mean_s}, jitter={self.jitter_s}")
        self.mean_s, self.jitter_s = m, j
        self.rng = random.Random(self.seed)

    def sample(self) -> float:
        if self.jitter_s == 0:
            return self.mean_s
        return self.mean_s + self.rng.uniform(-self.jitter_s, self.jitter_s)


def parse_latency(spec: str | None, seed: int | None = None) -> Latency:
    """'MEAN[,JITTER]' in seconds, or with an 'ms' suffix on each number.

    >>> parse_latency("20ms,5ms").mean_s, parse_latency("0.1").jitter_s, parse_latency("").mean_s
    (0.02, 0.0, 0.0)
    """
    text = "" if spec is None else str(spec).strip().lower()
    if not text or text in ("none", "0"):
        return Latency(seed=seed)
    parts = [t.strip() for t in text.split(",")]
    if len(parts) > 2:
        raise ValueError(f"latency spec is 'MEAN[,JITTER]' in seconds (or with ms), got {spec!r}")
    vals = []
    for t in parts:
        scale = 1e-3 if t.endswith("ms") else 1.0
        try:
            vals.append(float(t[:-2] if t.endswith("ms") else t.rstrip("s")) * scale)
        except ValueError:
            raise ValueError(f"latency spec is 'MEAN[,JITTER]' in seconds (or with ms), got {spec!r}") from None
    return Latency(*vals, seed=seed)
