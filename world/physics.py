"""2D dynamics of the swarm world (pymunk): walls from the grid map, one e-puck disc per robot.

Geometry: a cell is ``cell_size`` metres square (default 0.1 m: an e-puck, 7.4 cm across,
fits a cell with 1.3 cm to spare on each side). x runs right along the columns, y down along
the rows, so cell (x, y) covers [x c, (x+1) c] x [y c, (y+1) c] and its centre is
((x + 0.5) c, (y + 0.5) c). Walls are static segments on every edge between a free cell
and a wall cell (or the map border), merged into maximal straight runs.

Robots are dynamic discs (mass 0.2 kg, infinite moment: they do not spin), frictionless and
inelastic, each driven by its motors: a kinematic control body joined to the disc by a pivot
joint with no position correction (``max_bias`` 0) and a force limit ``MOTOR_FORCE``, the usual
pymunk top-down drive. Each physics step the world sets the control body's velocity towards
the disc's target cell centre (at most ``speed`` m/s, slowing so it lands on the centre). The
solver then makes the disc follow within the motors' force, against contacts: discs slide
along walls and round corners, and two robots pushing each other with equal motors stall (the
world then reports them blocked). Setting the discs' velocities directly would discard the
contact impulses every step and let discs pass through each other.

>>> import numpy as np
>>> free = np.array([[0, 0, 0, 0], [0, 1, 1, 0], [0, 0, 0, 0]], bool)
>>> sorted(wall_runs(free))
[((1, 1), (1, 2)), ((1, 1), (3, 1)), ((1, 2), (3, 2)), ((3, 1), (3, 2))]
>>> w = World(free, cell_size=0.1)
>>> w.add_robot(0, (1, 1)); w.set_target(0, (2, 1))
>>> for _ in range(100): w.step(1 / 30)
>>> w.cell_of(0), w.at_target(0)
(Cell(x=2, y=1), True)
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pymunk.batch

from pherocom.agent.cell import Cell

from .specs import CELL_SIZE, EPUCK_RADIUS, EPUCK_SPEED  # the e-puck's defaults live in the spec

ARRIVE_TOL = 0.004  # m: centre within 4 mm of the target cell's centre counts as arrived
MOTOR_FORCE = 1.0  # N: 0.2 kg to 0.12 m/s in 24 ms; a robot holds its place against another's push


def _true_runs(edge: np.ndarray) -> list[tuple[int, int]]:
    """(start, end) of every maximal run of True in a 1-D bool array (end exclusive)."""
    out = []
    i, n = 0, len(edge)
    while i < n:
        if edge[i]:
            j = i
            while j < n and edge[j]:
                j += 1
            out.append((i, j))
            i = j
        else:
            i += 1
    return out


def wall_runs(free: np.ndarray) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Maximal straight segments (in cell-corner coordinates (x, y)) between free and wall cells."""
    f = np.pad(np.asarray(free, bool), 1, constant_values=False)
    h, w = f.shape[0] - 2, f.shape[1] - 2
    runs = []
    # horizontal edges: between rows y-1 and y (corner line y), for y in 0..h
    for y in range(h + 1):
        runs += [((a, y), (b, y)) for a, b in _true_runs(f[y, 1:-1] != f[y + 1, 1:-1])]
    # vertical edges: between columns x-1 and x (corner line x)
    for x in range(w + 1):
        runs += [((x, a), (x, b)) for a, b in _true_runs(f[1:-1, x] != f[1:-1, x + 1])]
    return runs


class World:
    """The pymunk space and per-robot motion control (no networking, no ground truth).

    Robot state is kept in arrays indexed by *row* (the order robots were added); positions
    and velocities cross into pymunk with its batch API, one call each per step.
    """

    def __init__(self, free: np.ndarray, cell_size: float = CELL_SIZE, robot_radius: float = EPUCK_RADIUS,
                 speed: float = EPUCK_SPEED, tol: float = ARRIVE_TOL) -> None:
        self.free = np.asarray(free, bool)
        self.h, self.w = self.free.shape
        self.c = float(cell_size)
        self.r = float(robot_radius)
        if not 0 < 2 * self.r < self.c:
            raise ValueError(f"a robot of radius {self.r} m does not fit a cell of {self.c} m")
        self.speed = float(speed)
        self.tol = float(tol)
        self.space = pymunk.Space()
        self.space.iterations = 10
        self.space.collision_slop = 0.0005
        for (x0, y0), (x1, y1) in wall_runs(self.free):
            seg = pymunk.Segment(self.space.static_body, (x0 * self.c, y0 * self.c), (x1 * self.c, y1 * self.c), 0.0)
            seg.friction = 0.0
            seg.elasticity = 0.0
            self.space.add(seg)
        self.n_walls = len(self.space.shapes)
        self.bodies: dict[int, pymunk.Body] = {}
        self.row: dict[int, int] = {}  # robot id -> row
        self.rids: list[int] = []
        self.pos = np.zeros((0, 2))
        self.tgt = np.zeros((0, 2))  # target cell centre (metres), NaN = none
        self.tgt_cell = np.zeros((0, 2), np.int64)  # target cell, -1 = none
        self.heading = np.zeros(0)
        self.hold = np.zeros(0, bool)
        self._disc_idx = np.zeros(0, np.int64)  # index in pymunk's body order of each row's disc
        self._ctl_idx = np.zeros(0, np.int64)  # ... and of its control body
        self.controls: dict[int, pymunk.Body] = {}
        self._buf = pymunk.batch.Buffer()
        self._vbuf = pymunk.batch.Buffer()
        self._vel = np.zeros(0)
        self._cell_max = np.array([self.w - 1, self.h - 1])
        self.cell = np.zeros((0, 2), np.int64)

    # -- robots --------------------------------------------------------------------
    def centre(self, cell: Cell) -> tuple[float, float]:
        return ((cell[0] + 0.5) * self.c, (cell[1] + 0.5) * self.c)

    def add_robot(self, rid: int, cell: Cell) -> None:
        if rid in self.bodies:
            raise ValueError(f"robot {rid} is already in the world")
        body = pymunk.Body(0.2, math.inf)
        body.position = self.centre(cell)
        shape = pymunk.Circle(body, self.r)
        shape.friction = 0.0
        shape.elasticity = 0.0
        control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        control.position = body.position
        drive = pymunk.PivotJoint(control, body, (0, 0), (0, 0))
        drive.max_bias = 0.0  # a velocity motor: no pull back to the control body's position
        drive.max_force = MOTOR_FORCE
        self.space.add(body, shape, control, drive)
        self.bodies[rid] = body
        self.controls[rid] = control
        self.row[rid] = len(self.rids)
        self.rids.append(rid)
        self.pos = np.vstack([self.pos, [self.centre(cell)]])
        self.tgt = np.vstack([self.tgt, [self.centre(cell)]])
        self.tgt_cell = np.vstack([self.tgt_cell, [cell]]).astype(np.int64)
        self.heading = np.append(self.heading, -0.75 * math.pi)  # up-left, the model's initial heading
        self.hold = np.append(self.hold, False)
        self._update_cells()
        self._buf.clear()
        pymunk.batch.get_space_bodies(self.space, pymunk.batch.BodyFields.BODY_ID, self._buf)
        index = {int(b): k for k, b in enumerate(np.frombuffer(self._buf.int_buf(), np.uintp))}
        self._disc_idx = np.array([index[self.bodies[r].id] for r in self.rids], np.int64)
        self._ctl_idx = np.array([index[self.controls[r].id] for r in self.rids], np.int64)
        self._n_bodies = len(index)
        self._vel = np.zeros((self._n_bodies, 2))
        self._vbuf = pymunk.batch.Buffer()
        self._vbuf.set_float_buf(self._vel.reshape(-1))
        self._read()

    def place(self, rid: int, xy: tuple[float, float], heading: float | None = None) -> None:
        """Put a disc (at rest) at ``xy`` metres: where a checkpoint of the world had it."""
        body, control = self.bodies[rid], self.controls[rid]
        body.position = control.position = (float(xy[0]), float(xy[1]))
        body.velocity = control.velocity = (0.0, 0.0)
        if heading is not None:
            self.heading[self.row[rid]] = heading
        self._read()

    def set_target(self, rid: int, cell: Cell | None) -> None:
        k = self.row[rid]
        if cell is None:
            self.tgt[k] = math.nan
            self.tgt_cell[k] = -1
        else:
            self.tgt[k] = self.centre(cell)
            self.tgt_cell[k] = cell

    @property
    def targets(self) -> dict[int, Cell | None]:
        return {r: (None if self.tgt_cell[k, 0] < 0 else Cell.of(self.tgt_cell[k])) for r, k in self.row.items()}

    def position(self, rid: int) -> tuple[float, float]:
        x, y = self.pos[self.row[rid]]
        return (float(x), float(y))

    def _update_cells(self) -> None:
        c = np.floor(self.pos * (1.0 / self.c)).astype(np.int64)
        np.clip(c, 0, self._cell_max, out=c)
        self.cell = c

    def cells(self) -> np.ndarray:
        """(N, 2) int: the cell (x, y) holding each disc's centre, by row (do not modify)."""
        return self.cell

    def cell_of(self, rid: int) -> Cell:
        """The cell containing the disc's centre (clamped to the map)."""
        return Cell.of(self.cell[self.row[rid]].tolist())

    def distances(self) -> np.ndarray:
        """(N,) metres from each disc's centre to its target's centre (NaN: no target)."""
        d = self.tgt - self.pos
        return np.hypot(d[:, 0], d[:, 1])

    def distance_to_target(self, rid: int) -> float:
        d = self.distances()[self.row[rid]]
        return 0.0 if math.isnan(d) else float(d)

    def at_target(self, rid: int) -> bool:
        return self.distance_to_target(rid) <= self.tol

    # -- stepping ------------------------------------------------------------------
    def step(self, dt: float) -> None:
        """Drive every disc towards its target (robots in ``hold`` stand still), then integrate."""
        if not self.rids:
            self.space.step(dt)
            return
        # Chipmunk moves the discs first, with the velocities of the last solve, and solves the
        # joints after: aim from where this step will put each disc.
        d = self.tgt - (self.pos + self._vel[self._disc_idx] * dt)
        dist = np.hypot(d[:, 0], d[:, 1])
        go = (dist > 1e-6) & ~self.hold  # NaN (no target) compares False
        v = np.zeros_like(d)
        if go.any():
            sp = np.minimum(self.speed, dist[go] / dt) / dist[go]
            v[go] = d[go] * sp[:, None]
            turn = go & (dist > self.tol)
            self.heading[turn] = np.arctan2(d[turn, 1], d[turn, 0])
        self._vel[self._ctl_idx] = v  # the discs keep the velocities the solver gave them
        pymunk.batch.set_space_bodies(self.space, pymunk.batch.BodyFields.VELOCITY, self._vbuf)
        self.space.step(dt)
        self._read()

    def _read(self) -> None:
        """Positions and velocities of every body, after a step (one batch call)."""
        self._buf.clear()
        pymunk.batch.get_space_bodies(self.space, pymunk.batch.BodyFields.POSITION | pymunk.batch.BodyFields.VELOCITY,
                                      self._buf)
        pv = np.frombuffer(self._buf.float_buf(), np.float64).reshape(-1, 4)
        self._vel[:] = pv[:, 2:4]
        self.pos = pv[self._disc_idx, 0:2]  # fancy indexing: already a copy of pymunk's buffer
        self._update_cells()

    def snapshot(self, ids: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(xy metres (N, 2), headings (N,), cells (N, 2), targets (N, 2) with -1 = none), in ``ids`` order."""
        if ids == self.rids:
            return self.pos.copy(), self.heading.copy(), self.cell.copy(), self.tgt_cell.copy()
        rows = [self.row[r] for r in ids]
        return self.pos[rows], self.heading[rows], self.cell[rows], self.tgt_cell[rows]
