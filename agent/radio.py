"""Radio models: whether a ViBIT frame from one robot reaches another, given where both are, the
map's walls, the frame's length and the random draws of that link and step. One pure function
for both engines (numba-compiled; the swarm's receiver calls the same code through
:meth:`RadioModel.receives`).

* ``disc``: the paper's. Every robot within r_t hears (the range itself is each engine's check,
  Chebyshev in cells as in the model); nothing else is lost.
* ``los``: the disc, and the straight segment between the two robots' positions enters no wall
  cell. Exact grid traversal (Amanatides and Woo, 1987) from cell centre to cell centre (or from
  true pose to true pose). A cell blocks when the segment crosses its interior; a segment through
  a lattice corner steps diagonally there and touches neither of the two cells beside it, so two
  wall cells that meet only at a corner let a diagonal line through. A position on a cell boundary
  belongs to the cell above it (floor).
* ``multiwall``: the disc, and the frame survives the link's noise: Motley-Keenan multi-wall path
  loss, log-distance with exponent ``n`` plus ``wall_db`` per wall crossed (a wall = a run of wall
  cells along the segment, however thick), optional log-normal shadowing of ``shadow_db`` per link
  and step; a bit error rate of non-coherent BFSK, ``BER = exp(-snr / 2) / 2``; a frame of B bytes
  survives with ``(1 - BER) ** (8 B)``. Calibrated so that r_t keeps its meaning: a full window
  frame (:func:`reference_bytes`) in free space at Euclidean distance r_t survives with probability
  one half. Shorter frames survive more often, and walls cost what they cost.

Defaults and their sources: ``n = 2.0`` and ``wall_db = 6.9``: the COST 231 multi-wall model
(COST Action 231 final report, 1999, sec. 4.7: a free-space distance term plus a constant loss
per wall; 3.4 dB for light and 6.9 dB for heavy internal walls: the paper's maps have room walls).
``shadow_db = 0``: no shadowing unless asked (indoor measurements report 3 to 14 dB; Rappaport,
Wireless Communications, 2nd ed., sec. 4.9-4.11). Distances below one cell count as one cell.

>>> import numpy as np
>>> free = np.ones((5, 9), bool); free[:, 4] = False  # a wall down the middle
>>> RadioModel.parse("los").receives(free, (1.5, 2.5), (7.5, 2.5), 100, 0.5, 0.0)
False
>>> RadioModel.parse("disc").receives(free, (1.5, 2.5), (7.5, 2.5), 100, 0.5, 0.0)
True
>>> m = RadioModel.parse("multiwall", radius=6)
>>> round(m.probability(np.ones((5, 9), bool), (0.5, 0.5), (6.5, 0.5), reference_bytes(6), 0.0), 3)
0.5
>>> m.probability(free, (1.5, 2.5), (7.5, 2.5), 100, 0.0) < m.probability(np.ones((5, 9), bool), (1.5, 2.5), (7.5, 2.5), 100, 0.0)
True
>>> RadioModel.parse("multiwall:n=3,wall=3.4,shadow=4", radius=6)
RadioModel(kind='multiwall', radius=6, n=3.0, wall_db=3.4, shadow_db=4.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pherocom.agent.jit import njit

from .errors import ModelError
from .rng import hash_uniform, make_state

RADIO_STREAM = 0x4AD10  # the link draws' hash stream, apart from the loss's (world/faults.py)
KINDS = ("disc", "los", "multiwall")
DISC, LOS, MULTIWALL = range(3)
HEADER_BYTES = 32  # a frame's fixed part, for the reference length (transport/wire.py: 24-40 bytes)
DEFAULT_N, DEFAULT_WALL_DB, DEFAULT_SHADOW_DB = 2.0, 6.9, 0.0


def split_specs(text: str | None) -> list[str]:
    """A comma-separated list of models (a sweep axis): a ``k=v`` item after a multiwall belongs to it.

    >>> split_specs("disc,los,multiwall:n=3,wall=3.4,multiwall")
    ['disc', 'los', 'multiwall:n=3,wall=3.4', 'multiwall']
    """
    out: list[str] = []
    for item in (t.strip() for t in (text or "disc").split(",")):
        if out and "=" in item and ":" not in item and out[-1].startswith("multiwall"):
            out[-1] += "," + item
        elif item:
            out.append(item)
    if not out:
        raise ModelError(f"--radio takes models like disc,los,multiwall, got {text!r}")
    return out


def reference_bytes(radius: int) -> int:
    """The full window frame r_t is calibrated on: (2 r_t + 1)^2 cells at one byte each, plus a header.

    >>> reference_bytes(6), reference_bytes(13)
    (201, 761)
    """
    return HEADER_BYTES + (2 * int(radius) + 1) ** 2


@njit(cache=True, nogil=True)
def on_air_bytes(n_cells: int) -> int:
    """A frame's length on the radio: its header and one byte per cell it carries (an uncompressed
    radio frame of that window; both engines know it without encoding the frame, and a delta or
    sync frame that carries fewer cells is shorter). :func:`reference_bytes` is the full window's.

    >>> on_air_bytes(169), on_air_bytes(0)
    (201, 32)
    """
    return HEADER_BYTES + n_cells


def radio_key(seed: int) -> np.uint64:
    """The hash key of a run's link draws: one per seed, in both engines."""
    return np.uint64(make_state(int(seed), RADIO_STREAM)[0])


@njit(cache=True, nogil=True)
def link_draws(key, sender, counter, receiver):
    """The draws of one (sender, message, receiver) link: ``u`` uniform in [0, 1) for the frame's
    fate, ``z`` standard normal for its shadowing (Box-Muller), each a hash of the four, so any
    engine visiting links in any order draws the same (agent/rng.hash_uniform; salts 4-6, the
    loss uses 0-2).

    >>> u, z = link_draws(radio_key(3), 1, 7, 2)
    >>> 0.0 <= u < 1.0, (u, z) == link_draws(radio_key(3), 1, 7, 2), (u, z) == link_draws(radio_key(3), 2, 7, 1)
    (True, True, False)
    """
    return hash_uniform(key, sender, counter, receiver, 4), _shadow_draw(key, sender, counter, receiver)


@njit(cache=True, nogil=True)
def _shadow_draw(key, sender, counter, receiver):
    """The link's standard normal draw (Box-Muller on salts 5 and 6)."""
    u1 = hash_uniform(key, sender, counter, receiver, 5)
    u2 = hash_uniform(key, sender, counter, receiver, 6)
    return math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(2.0 * math.pi * u2)


def reference_snr_db(nbytes: int) -> float:
    """The SNR (dB) at which a frame of ``nbytes`` survives with probability one half."""
    ber = -math.expm1(math.log(0.5) / (8 * nbytes))  # 1 - 2 ** (-1 / (8 B)), without cancellation
    return 10.0 * math.log10(-2.0 * math.log(2.0 * ber))


@njit(cache=True, nogil=True)
def _traverse(free, ax, ay, bx, by, out):
    """Walls (runs of wall cells) the segment from (ax, ay) to (bx, by) crosses the interior of,
    writing the first ``len(out)`` wall cells it enters into ``out`` as (x, y); positions in cell
    units (cell (x, y) spans [x, x+1) x [y, y+1)); outside the map counts as wall. ``out=None``
    counts only: numba compiles that call without the writes and without allocating (the
    engines' hot path)."""
    h, w = free.shape
    x, y = int(math.floor(ax)), int(math.floor(ay))
    ex, ey = int(math.floor(bx)), int(math.floor(by))
    dx, dy = bx - ax, by - ay
    sx = 1 if dx > 0 else -1
    sy = 1 if dy > 0 else -1
    inf = 1e300
    tdx = abs(1.0 / dx) if dx != 0 else inf
    tdy = abs(1.0 / dy) if dy != 0 else inf
    tx = ((x + 1 - ax) if dx > 0 else (ax - x)) * tdx if dx != 0 else inf
    ty = ((y + 1 - ay) if dy > 0 else (ay - y)) * tdy if dy != 0 else inf
    walls = cells = 0
    inside = False
    n = abs(ex - x) + abs(ey - y) + 2
    for _ in range(n):
        wall = not (0 <= x < w and 0 <= y < h) or not free[y, x]
        if wall and not inside:
            walls += 1
        if out is not None:
            if wall and cells < out.shape[0]:
                out[cells, 0], out[cells, 1] = x, y
                cells += 1
        inside = wall
        if x == ex and y == ey:
            break
        if tx < ty - 1e-12:
            x += sx
            tx += tdx
        elif ty < tx - 1e-12:
            y += sy
            ty += tdy
        else:  # through a lattice corner: diagonally, touching neither side cell
            x += sx
            y += sy
            tx += tdx
            ty += tdy
    return walls, cells


@njit(cache=True, nogil=True)
def walls_crossed(free, ax, ay, bx, by):
    """Walls (runs of wall cells) the segment from (ax, ay) to (bx, by) crosses (see :func:`_traverse`)."""
    return _traverse(free, ax, ay, bx, by, None)[0]


def wall_cells_on(free: np.ndarray, a, b) -> np.ndarray:
    """The wall cells (x, y) the segment from ``a`` to ``b`` enters, in order (what the viewer marks
    for a frame the radio lost).

    >>> free = np.ones((3, 5), bool); free[:, 2] = False
    >>> wall_cells_on(free, (0.5, 1.5), (4.5, 1.5)).tolist()
    [[2, 1]]
    """
    out = np.zeros((sum(free.shape) + 2, 2), np.int64)
    _, n = _traverse(np.ascontiguousarray(free, dtype=np.bool_), float(a[0]), float(a[1]), float(b[0]), float(b[1]), out)
    return out[:n]


@njit(cache=True, nogil=True)
def probability(kind, free, ax, ay, bx, by, nbytes, radius, n, wall_db, shadow_db, snr_ref_db, z):
    """The chance that a frame of ``nbytes`` from (ax, ay) reaches (bx, by), ``z`` the link's
    standard normal draw for shadowing (unused without it)."""
    if kind == DISC:
        return 1.0
    k = walls_crossed(free, ax, ay, bx, by)
    if kind == LOS:
        return 1.0 if k == 0 else 0.0
    d = max(1.0, math.hypot(bx - ax, by - ay))
    snr_db = snr_ref_db - 10.0 * n * math.log10(d / radius) - k * wall_db + shadow_db * z
    ber = 0.5 * math.exp(-0.5 * 10.0 ** (snr_db / 10.0))
    return math.exp(8.0 * nbytes * math.log1p(-ber))


@njit(cache=True, nogil=True)
def receives(kind, free, ax, ay, bx, by, nbytes, radius, n, wall_db, shadow_db, snr_ref_db, u, z):
    """Whether the frame arrives: ``u`` the link's uniform draw in [0, 1), ``z`` its normal one."""
    if kind == DISC:
        return True
    return u < probability(kind, free, ax, ay, bx, by, nbytes, radius, n, wall_db, shadow_db, snr_ref_db, z)


@njit(cache=True, nogil=True)
def link_ok(kind, radius, n, wall_db, shadow_db, snr_ref_db, free, key, sender, counter, receiver,
            sx, sy, rx, ry, n_cells):
    """One link's verdict as both engines ask it: the frame ``counter`` of ``sender`` on cell
    (sx, sy), carrying ``n_cells`` cells, heard by ``receiver`` on cell (rx, ry); between the cells'
    centres, on :func:`link_draws` (the first six arguments: :meth:`RadioModel.args`). Allocation-free;
    ``los`` needs no draw (its probability is 0 or 1) and ``multiwall`` without shadowing no normal
    one, so neither is computed there (the verdict is the same)."""
    if kind == DISC:
        return True
    if kind == LOS:
        return walls_crossed(free, sx + 0.5, sy + 0.5, rx + 0.5, ry + 0.5) == 0
    u = hash_uniform(key, sender, counter, receiver, 4)
    z = _shadow_draw(key, sender, counter, receiver) if shadow_db > 0.0 else 0.0
    return receives(kind, free, sx + 0.5, sy + 0.5, rx + 0.5, ry + 0.5, on_air_bytes(n_cells), radius, n, wall_db,
                    shadow_db, snr_ref_db, u, z)


@dataclass(frozen=True)
class RadioModel:
    """One radio model and its parameters (``--radio disc | los | multiwall[:n=N,wall=DB,shadow=DB]``)."""

    kind: str = "disc"
    radius: int | None = None  # r_t in cells: multiwall's distance scale
    n: float = DEFAULT_N
    wall_db: float = DEFAULT_WALL_DB
    shadow_db: float = DEFAULT_SHADOW_DB

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ModelError(f"radio model must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if self.kind == "multiwall" and (self.radius is None or self.radius < 1):
            raise ModelError(f"--radio multiwall needs a radius of 1..20 cells (its distance scale), got {self.radius}")
        for name, lo, hi in (("n", 1.0, 6.0), ("wall_db", 0.0, 60.0), ("shadow_db", 0.0, 20.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ModelError(f"radio {name} must be in {lo:g}..{hi:g}, got {v!r}")

    @classmethod
    def parse(cls, spec: str | None, radius: int | None = None) -> RadioModel:
        """``disc``, ``los`` or ``multiwall[:n=2,wall=6.9,shadow=0]``; a ModelError names the problem."""
        text = (spec or "disc").strip().lower()
        kind, _, rest = text.partition(":")
        keys = {"n": "n", "wall": "wall_db", "shadow": "shadow_db"}
        params: dict[str, float] = {}
        if rest:
            if kind != "multiwall":
                raise ModelError(f"radio {kind!r} takes no parameters (only multiwall does), got {spec!r}")
            for item in rest.split(","):
                k, eq, v = item.partition("=")
                if not eq or k.strip() not in keys:
                    raise ModelError(f"radio {spec!r}: {item!r} is not one of n=, wall=, shadow=")
                try:
                    params[keys[k.strip()]] = float(v)
                except ValueError:
                    raise ModelError(f"radio {spec!r}: {v!r} is not a number") from None
        return cls(kind, radius, **params)

    @property
    def code(self) -> int:
        return KINDS.index(self.kind)

    @property
    def snr_ref_db(self) -> float:
        return reference_snr_db(reference_bytes(self.radius)) if self.kind == "multiwall" else 0.0

    def args(self) -> tuple:
        """The compiled functions' model arguments, in order (kind, ..., snr_ref_db)."""
        return self.code, float(self.radius or 1), float(self.n), float(self.wall_db), float(self.shadow_db), \
            float(self.snr_ref_db)

    def probability(self, free: np.ndarray, a, b, nbytes: int, z: float) -> float:
        return probability(*self._link(free, a, b, nbytes), float(z))

    def receives(self, free: np.ndarray, a, b, nbytes: int, u: float, z: float) -> bool:
        return bool(receives(*self._link(free, a, b, nbytes), float(u), float(z)))

    def _link(self, free: np.ndarray, a, b, nbytes: int) -> tuple:
        """The compiled functions' arguments before the draws, for positions ``a`` -> ``b``."""
        kind, radius, n, wall, shadow, ref = self.args()
        return (kind, free, float(a[0]), float(a[1]), float(b[0]), float(b[1]), int(nbytes), radius, n, wall, shadow,
                ref)

    @property
    def tag(self) -> str:
        """The model as a setup-key part: '' for the disc, 'los', 'multiwall' with its defaults, else
        'multiwall-n3-wall3.4-shadow4' (the parameters that differ)."""
        if self.kind != "multiwall":
            return "" if self.kind == "disc" else self.kind
        parts = [f"{k}{v:g}" for k, v, d in (("n", self.n, DEFAULT_N), ("wall", self.wall_db, DEFAULT_WALL_DB),
                                             ("shadow", self.shadow_db, DEFAULT_SHADOW_DB)) if v != d]
        return "-".join(["multiwall", *parts])

    def __str__(self) -> str:
        if self.kind != "multiwall":
            return self.kind
        return f"multiwall:n={self.n:g},wall={self.wall_db:g},shadow={self.shadow_db:g}"
