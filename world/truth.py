"""Ground truth of a swarm run, kept by the world server from each robot's true cell.

Same definitions as the lockstep mass engine (world/lockstep.py), in continuous time: a
robot's step ends when the world reports its motion over (arrived or blocked). At that moment
the cell holding the disc's centre gets one cellstep, and the room of that cell (if it is in a
room; doorways are in none) is marked visited. When every room is marked, one task-point is
scored at that simulated time and the marks are cleared (the next step starts marking again).

>>> import numpy as np
>>> rooms = np.array([[1, 0, 2]], np.int32)
>>> t = Truth(rooms, n_rooms=2)
>>> t.step_end(0, (0, 0), 1.0), t.step_end(1, (1, 0), 2.0), t.step_end(1, (2, 0), 3.0)
(False, False, True)
>>> t.task_points, t.tp_times, t.cellsteps.tolist(), t.steps
(1, [3.0], [[1, 1, 1]], 3)

With a step budget (``pherocom swarm --steps N``) it also notes, for every robot, the moment its
N-th step ended and the task-points scored up to then (that step included):

>>> t = Truth(rooms, n_rooms=2, budget=2)
>>> for rid, x, time in ((0, 0, 1.0), (1, 2, 2.0), (0, 2, 3.0), (1, 0, 4.0), (1, 2, 5.0)):
...     _ = t.step_end(rid, (x, 0), time)
>>> b = budget_summary(t.reached, 2)
>>> t.reached, b["task_points_at_first"], b["task_points_at_last"]
({0: (3.0, 1, 3), 1: (4.0, 2, 4)}, 1, 2)
"""

from __future__ import annotations

import math

import numpy as np


class Truth:
    def __init__(self, rooms: np.ndarray, n_rooms: int | None = None, trail_dt: float = 0.25,
                 max_trail_samples: int = 20_000, budget: int | None = None) -> None:
        self.rooms = np.asarray(rooms, np.int32)
        self.n_rooms = int(self.rooms.max()) if n_rooms is None else int(n_rooms)
        self.visited = np.zeros(self.n_rooms + 1, bool)
        self.n_visited = 0
        self.task_points = 0
        self.timeline: list[tuple[float, int, int]] = []  # (sim time, total robot-steps, task points)
        self.cellsteps = np.zeros(self.rooms.shape, np.int64)
        self.steps = 0
        self.steps_by_robot: dict[int, int] = {}
        self.budget = budget  # --steps N: note when each robot's N-th step ends
        self.reached: dict[int, tuple[float, int, int]] = {}  # robot -> (sim time, task-points, robot-steps)
        self.trail_dt = float(trail_dt)
        self.max_trail_samples = int(max_trail_samples)
        self._trail_t: list[float] = []
        self._trail: list[tuple[list[int], np.ndarray]] = []
        self._next_sample = 0.0
        self._packed: tuple[int, np.ndarray, np.ndarray, np.ndarray] | None = None  # state()'s trails so far

    @property
    def tp_times(self) -> list[float]:
        """Simulated time of each task-point."""
        return [t for t, _, _ in self.timeline]

    def step_end(self, rid: int, cell: tuple[int, int], sim_time: float) -> bool:
        """Robot ``rid`` ended a step on ``cell`` (x, y); True if a task-point was scored."""
        x, y = cell
        self.cellsteps[y, x] += 1
        self.steps += 1
        self.steps_by_robot[rid] = self.steps_by_robot.get(rid, 0) + 1
        r = int(self.rooms[y, x])
        scored = False
        if r > 0 and not self.visited[r]:
            self.visited[r] = True
            self.n_visited += 1
            if self.n_visited == self.n_rooms:
                self.task_points += 1
                self.timeline.append((float(sim_time), self.steps, self.task_points))
                self.visited[:] = False
                self.n_visited = 0
                scored = True
        if self.budget is not None and self.steps_by_robot[rid] == self.budget:
            self.reached[rid] = (float(sim_time), self.task_points, self.steps)
        return scored

    # -- trails ------------------------------------------------------------------------
    def want_sample(self, sim_time: float) -> bool:
        return sim_time >= self._next_sample

    def sample(self, sim_time: float, ids: list[int], positions: np.ndarray) -> None:
        """Record the robots' positions (metres, (N, 2) in ``ids`` order) at ``sim_time``; thins itself when long."""
        self._trail_t.append(float(sim_time))
        self._trail.append((list(ids), np.asarray(positions, np.float32).copy()))
        self._next_sample = sim_time + self.trail_dt
        if len(self._trail_t) > self.max_trail_samples:  # keep every other sample, double the period
            self._trail_t = self._trail_t[::2]
            self._trail = self._trail[::2]
            self.trail_dt *= 2
            self._packed = None

    def trails(self, ids: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """(times (T,), positions (T, N, 2) float32 metres in (x, y) order, NaN where absent)."""
        t = np.asarray(self._trail_t, np.float64)
        out = np.full((len(self._trail), len(ids), 2), math.nan, np.float32)
        col = {rid: k for k, rid in enumerate(ids)}
        for i, (rids, xy) in enumerate(self._trail):
            for j, rid in enumerate(rids):
                k = col.get(rid)
                if k is not None:
                    out[i, k] = xy[j]
        return t, out

    # -- checkpoint (world/rundir.py writes it; a restarted world server reads it back) --------
    def state(self) -> tuple[dict, dict[str, np.ndarray]]:
        """Everything counted so far, as (JSON-able scalars, arrays): :meth:`restore` reads it back.

        >>> rooms = np.array([[1, 0, 2]], np.int32)
        >>> t = Truth(rooms, n_rooms=2); _ = t.step_end(0, (0, 0), 1.0); _ = t.step_end(1, (2, 0), 2.0)
        >>> _ = t.step_end(1, (0, 0), 3.0); t.sample(3.0, [0, 1], np.ones((2, 2)))
        >>> u = Truth(rooms, n_rooms=2); u.restore(*t.state())
        >>> u.task_points, u.tp_times, u.cellsteps.tolist(), u.steps_by_robot, u.visited.tolist()
        (1, [2.0], [[2, 0, 1]], {0: 1, 1: 2}, [False, True, False])
        >>> [a.tolist() for a in u.trails([0, 1])[1][0]]
        [[1.0, 1.0], [1.0, 1.0]]
        """
        counts, ids, xy = self._pack_trails()
        meta = {"n_visited": self.n_visited, "task_points": self.task_points, "steps": self.steps,
                "trail_dt": self.trail_dt, "next_sample": self._next_sample,
                "reached": {str(k): list(v) for k, v in self.reached.items()}}
        arrays = {
            "truth_visited": self.visited.copy(), "truth_cellsteps": self.cellsteps.copy(),
            "truth_timeline": np.array(self.timeline, np.float64).reshape(-1, 3),
            "truth_robot_ids": np.array(list(self.steps_by_robot), np.int64),
            "truth_robot_steps": np.array(list(self.steps_by_robot.values()), np.int64),
            "trail_t": np.array(self._trail_t, np.float64), "trail_n": counts, "trail_ids": ids, "trail_xy": xy,
        }
        return meta, arrays

    def _pack_trails(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ids per sample, ids, positions) flat; only samples new since the last call are packed
        (a checkpoint every half second must not redo a long run's trail)."""
        done, counts, ids, xy = self._packed or (0, np.zeros(0, np.int64), np.zeros(0, np.int64),
                                                 np.zeros((0, 2), np.float32))
        new = self._trail[done:]
        if new:
            counts = np.concatenate([counts, np.array([len(i) for i, _ in new], np.int64)])
            ids = np.concatenate([ids, np.fromiter((r for i, _ in new for r in i), np.int64)])
            xy = np.concatenate([xy, *(p for _, p in new)]).astype(np.float32, copy=False)
            self._packed = (len(self._trail), counts, ids, xy)
        return counts, ids, xy

    def restore(self, meta: dict, a: dict[str, np.ndarray]) -> None:
        """Take back the counts of :meth:`state` (this Truth's map must be the checkpoint's)."""
        if a["truth_cellsteps"].shape != self.cellsteps.shape or a["truth_visited"].shape != self.visited.shape:
            raise ValueError("the checkpoint is of another map")
        self.visited = a["truth_visited"].astype(bool)
        self.n_visited = int(meta["n_visited"])
        self.task_points = int(meta["task_points"])
        self.steps = int(meta["steps"])
        self.cellsteps = a["truth_cellsteps"].astype(np.int64)
        self.timeline = [(float(t), int(k), int(p)) for t, k, p in a["truth_timeline"].tolist()]
        self.steps_by_robot = dict(zip(a["truth_robot_ids"].tolist(), a["truth_robot_steps"].tolist()))
        self.reached = {int(k): (float(t), int(p), int(n)) for k, (t, p, n) in meta.get("reached", {}).items()}
        self.trail_dt = float(meta["trail_dt"])
        self._next_sample = float(meta["next_sample"])
        self._trail_t = a["trail_t"].tolist()
        ends = np.cumsum(a["trail_n"])
        starts = ends - a["trail_n"]
        self._trail = [(a["trail_ids"][s:e].tolist(), a["trail_xy"][s:e].copy()) for s, e in zip(starts, ends)]


def budget_summary(reached: dict[int, tuple[float, int, int]], budget: int) -> dict:
    """What a step-budget run reports: per robot the moment it reached the budget, and the
    task-points scored up to the first and up to the last robot's moment. At the last one every
    robot has made exactly ``budget`` steps (each stops there), the mass engine's equal work."""
    per = {str(k): {"sim_time": t, "task_points": p, "robot_steps": n} for k, (t, p, n) in sorted(reached.items())}
    first = min(reached.values(), default=None)
    last = max(reached.values(), default=None)
    return {"steps": budget, "reached": per, "robots_reached": len(reached),
            "task_points_at_first": first[1] if first else None, "sim_time_first": first[0] if first else None,
            "task_points_at_last": last[1] if last else None, "sim_time_last": last[0] if last else None,
            "robot_steps_at_last": last[2] if last else None}
