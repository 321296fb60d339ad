"""Maps: the paper's seven environments (package data) and users' own maps.

Text format: one line per row, ``#`` wall, ``.`` free. Room labels live next to
the map as ``NAME.rooms.csv`` (one comma-separated row of ints per map row;
0 = wall or doorway, rooms 1..n). A map without labels is segmented
automatically (world.rooms).

>>> m = load_env("E1")
>>> m.shape, m.n_rooms, m.defaults.steps, m.defaults.beta
((20, 30), 7, 10000, 0.005)
>>> m.start_cells(3)
(Cell(x=2, y=2), Cell(x=27, y=2), Cell(x=27, y=17))
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pherocom.agent.cell import Cell

ENVIRONMENTS = ("E1", "E2", "E3", "E1x2", "E2x2", "E3x2", "E4")

# The paper gives E1's start cells (x, y); elsewhere robots are spread over rooms.
_PAPER_STARTS = {"E1": (Cell(2, 2), Cell(27, 2), Cell(27, 17))}


class MapError(ValueError):
    """A map or room-label file that cannot be used."""


@dataclass(frozen=True)
class EnvDefaults:
    """Per-size defaults from the paper's table."""

    steps: int
    beta: float
    robots: int


def defaults_for(shape: tuple[int, int]) -> EnvDefaults:
    """20x30 -> (10000, 0.005); 40x60 -> (40000, 0.001); 80x120 and larger -> (120000, 0.001)."""
    cells = shape[0] * shape[1]
    if cells <= 20 * 30:
        return EnvDefaults(10_000, 0.005, 3)
    if cells <= 40 * 60:
        return EnvDefaults(40_000, 0.001, 3)
    return EnvDefaults(120_000, 0.001, 12)


@dataclass(frozen=True, eq=False)
class GridMap:
    """A map: ``free[y, x]`` (bool) and ``rooms[y, x]`` (int32 labels)."""

    name: str
    free: np.ndarray
    rooms: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape  # type: ignore[return-value]

    @property
    def n_rooms(self) -> int:
        return int(self.rooms.max())

    @property
    def defaults(self) -> EnvDefaults:
        return defaults_for(self.shape)

    def start_cells(self, robots: int) -> tuple[Cell, ...]:
        """Deterministic start cells (x, y), one per robot, over distinct rooms."""
        paper = _PAPER_STARTS.get(self.name)
        if paper and robots <= len(paper):
            return paper[:robots]
        return spread_starts(self.free, self.rooms, robots)

    def check_starts(self, cells, error: type[Exception]) -> None:
        """``error`` naming the first of ``cells`` (x, y), robot by robot, that is not a free cell of
        the map (both engines' check; each raises its command line's kind of error)."""
        for k, (x, y) in enumerate(cells):
            if not (0 <= y < self.shape[0] and 0 <= x < self.shape[1]) or not self.free[y, x]:
                raise error(f"start cell of robot {k} (x={x}, y={y}) is not a free cell of {self.name}")

    def to_text(self) -> str:
        return "\n".join("".join("." if f else "#" for f in row) for row in self.free) + "\n"


def spread_starts(free: np.ndarray, rooms: np.ndarray, robots: int) -> tuple[Cell, ...]:
    """Farthest-point spread over room centres; rooms are reused only when robots > rooms."""
    n = int(rooms.max())
    centres = []
    for r in range(1, n + 1):
        ys, xs = np.nonzero(rooms == r)
        cy, cx = ys.mean(), xs.mean()
        k = int(np.argmin((ys - cy) ** 2 + (xs - cx) ** 2))  # first in row-major order on ties
        centres.append((int(xs[k]), int(ys[k])))
    if n == 0:  # no rooms at all: any free cells
        ys, xs = np.nonzero(free)
        centres = [(int(x), int(y)) for y, x in zip(ys, xs)]
    chosen: list[Cell] = []

    def pick(cands: np.ndarray, k: int) -> None:
        """Farthest-point choice of ``k`` of ``cands`` (in order; ties go to the first): each next one
        maximises its Chebyshev distance to the nearest already chosen. A running minimum keeps it
        O(k * len(cands)) in numpy rather than a Python triple loop."""
        avail = np.ones(len(cands), bool)
        d = None
        if chosen:
            c = np.asarray(chosen)
            d = np.abs(cands[:, None, :] - c[None, :, :]).max(axis=2).min(axis=1)
        for _ in range(k):
            i = 0 if d is None else int(np.argmax(np.where(avail, d, -1)))
            chosen.append(Cell.of(cands[i]))
            avail[i] = False
            nd = np.abs(cands - cands[i]).max(axis=1)
            d = nd if d is None else np.minimum(d, nd)

    k1 = min(robots, len(centres))
    pick(np.asarray(centres, np.int64).reshape(-1, 2), k1)
    if robots > k1:  # more robots than rooms: the other free cells, row-major
        ys, xs = np.nonzero(free)
        rest = np.stack([xs, ys], axis=1).astype(np.int64)
        taken = np.zeros(free.shape, bool)
        for x, y in chosen:
            taken[y, x] = True
        rest = rest[~taken[rest[:, 1], rest[:, 0]]]
        if len(rest) < robots - k1:
            raise MapError(f"map has {int(free.sum())} free cells, fewer than {robots} robots")
        pick(rest, robots - k1)
    return tuple(chosen)


def parse_map_text(text: str, source: str) -> np.ndarray:
    rows = [ln.rstrip("\r") for ln in text.split("\n")]
    while rows and not rows[-1].strip():
        rows.pop()
    while rows and not rows[0].strip():  # leading blank lines are not a row of the map
        rows.pop(0)
    if not rows:
        raise MapError(f"{source}: map is empty")
    width = len(rows[0])
    for i, row in enumerate(rows):
        if len(row) != width:
            raise MapError(f"{source}: ragged rows: row {i + 1} has {len(row)} cells, row 1 has {width}")
        bad = set(row) - {"#", "."}
        if bad:
            col = min(row.index(c) for c in bad)
            raise MapError(f"{source}: unknown character {row[col]!r} at row {i + 1}, column {col + 1} (use '#' wall, '.' free)")
    free = np.array([[c == "." for c in row] for row in rows], dtype=bool)
    if not free.any():
        raise MapError(f"{source}: map has no free cell")
    return free


_LABEL = r"-?[0-9]+"  # one room label
# a row of them; blanks and tabs around them are what str.strip() and int() both drop
_ROOMS_ROW = re.compile(rf"[ \t]*{_LABEL}[ \t]*(?:,[ \t]*{_LABEL}[ \t]*)*")


def parse_rooms_csv(text: str, free: np.ndarray, source: str) -> np.ndarray:
    rows = []
    for i, ln in enumerate((ln for ln in text.splitlines() if ln.strip()), 1):
        if not _ROOMS_ROW.fullmatch(ln):  # cell by cell: other blanks, or the first bad label named
            bad = next((v for v in (v.strip() for v in ln.split(",")) if not re.fullmatch(_LABEL, v)), None)
            if bad is not None:
                raise MapError(f"{source}: row {i}: room label {bad!r} is not an integer")
        rows.append([int(v) for v in ln.split(",")])
    h, w = free.shape
    if len(rows) != h:
        raise MapError(f"{source}: {len(rows)} rows of room labels but the map has {h} rows")
    for i, r in enumerate(rows, 1):
        if len(r) != w:
            raise MapError(f"{source}: row {i} has {len(r)} room labels but the map is {w} cells wide")
    limit = int(free.sum())  # every room holds at least one free cell
    big = max(max(r) for r in rows)
    if big > limit:
        raise MapError(f"{source}: room label {big} is more than the map's {limit} free cells (rooms must be 1..n)")
    rooms = np.array(rows, dtype=np.int32)
    if (rooms < 0).any():
        raise MapError(f"{source}: negative room label")
    walls = ~free & (rooms != 0)
    if walls.any():
        y, x = map(int, np.argwhere(walls)[0])
        raise MapError(f"{source}: room label {rooms[y, x]} on wall cell (x={x}, y={y})")
    if rooms.max() == 0:
        raise MapError(f"{source}: room labels name no room")
    missing = sorted(set(range(1, int(rooms.max()) + 1)) - set(rooms.ravel().tolist()))  # np.unique imports numpy.ma
    if missing:
        raise MapError(f"{source}: room labels skip room(s) {missing[:5]} (rooms must be 1..n)")
    return rooms


def make_map(name: str, free: np.ndarray, rooms: np.ndarray | None = None) -> GridMap:
    if rooms is None:
        from .rooms import segment_rooms

        rooms = segment_rooms(free)
        if rooms.max() == 0:
            raise MapError(f"{name}: automatic segmentation found no room")
    free.setflags(write=False)
    rooms.setflags(write=False)
    return GridMap(name, free, rooms)


# the package's data beside this module (pyproject's package-data); importlib.resources' readers cost ~15 ms
_ENV_MAPS = Path(__file__).with_name("maps")


def load_env(name: str) -> GridMap:
    """One of the paper's environments by name (E1, E2, E3, E1x2, E2x2, E3x2, E4)."""
    if name not in ENVIRONMENTS:
        raise MapError(f"unknown environment {name!r}; choose one of {', '.join(ENVIRONMENTS)}")
    free = parse_map_text((_ENV_MAPS / f"{name}.txt").read_text(), name)
    rooms = parse_rooms_csv((_ENV_MAPS / f"{name}.rooms.csv").read_text(), free, f"{name}.rooms.csv")
    return make_map(name, free, rooms)


MAX_MAP_BYTES = 16 << 20  # 16 MiB of text is a 4000x4000 map: far beyond any swarm experiment


def _read_text(p: Path, what: str) -> str:
    """The file's text; MapError (one line) for a missing, unreadable, huge or non-UTF-8 file."""
    try:
        with open(p, "rb") as f:
            data = f.read(MAX_MAP_BYTES + 1)
    except OSError as e:
        raise MapError(f"cannot read {what} {p}: {e.strerror}") from None
    if len(data) > MAX_MAP_BYTES:
        raise MapError(f"{what} {p} is larger than {MAX_MAP_BYTES >> 20} MiB: not a map")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise MapError(f"{what} {p} is not UTF-8 text (byte {e.start}): not a map") from None


def load_map_file(path: str | Path, rooms_path: str | Path | None = None) -> GridMap:
    """A user's map; labels from ``rooms_path`` or ``<stem>.rooms.csv`` beside it, else segmented."""
    p = Path(path)
    text = _read_text(p, "map file")
    free = parse_map_text(text, str(p))
    rp = Path(rooms_path) if rooms_path else p.with_name(p.stem + ".rooms.csv")
    rooms = None
    if rooms_path or rp.exists():
        rtext = _read_text(rp, "room-label file")
        rooms = parse_rooms_csv(rtext, free, str(rp))
    return make_map(p.stem, free, rooms)
