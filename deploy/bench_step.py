"""A robot process's own step work, without zenoh (``pherocom bench-swarm`` prints it as ``[step]``):
what one robot-step costs in the receive path, the model and the encoder, in this process's CPU
time, so a change to any of them is measured apart from the network and the machine's load.

Five robots of the model walk E4 for 3,000 steps (maps with a history), then stand in one room
within r_t 13 of each other; four of them send
their real window every step, and the fifth takes those four frames per step through the robot
process's path: one drain into ``Receiver.offer_many`` (the senders' true cells from a world
view), ``ready``, ``RobotModel.cycle`` with the occupied cells, ``account`` (counting the model's
verdicts: receive path) and ``encode``.

>>> r = step_costs(steps=20)
>>> r["frames_per_step"], r["aggregations"] == 4 * 20, r["receive_us"] > 0
(4, True, True)
"""

from __future__ import annotations

import time

import numpy as np

from pherocom.agent.cell import Cell
from pherocom.agent.params import ModelParams, Strategy
from pherocom.agent.robot import RobotModel
from pherocom.transport.link import Receiver
from pherocom.transport.protocol import Arrival
from pherocom.transport.wire import encode
from pherocom.world.maps import load_env

from .robot_world import WorldView

RUN = "bench"
WARM_STEPS = 3000


def _scene(steps: int):
    """(free, the five robots' cells, the receiving model, each step's four frames)."""
    env = load_env("E4")
    free = env.free
    cells = np.argwhere(free)
    mid = cells[len(cells) // 2]
    home = [Cell(int(x), int(y)) for y, x in cells[np.abs(cells - mid).max(axis=1) <= 5][:5]]
    p = ModelParams()
    robots = [RobotModel(i, free, env.rooms, p, Strategy.INERTIAL, radius=13, cell=home[i], seed=i) for i in range(5)]
    for _ in range(WARM_STEPS):  # maps with a history: frames of the size a run sends
        for r in robots:
            r.move(r.cycle([])[0])
    frames = []
    for _ in range(steps):
        step = []
        for r in robots[1:]:
            r.cell = home[r.id]  # they stay put: every frame is in range
            _, msg = r.cycle([])
            step.append((r.id, encode(msg, free, RUN), 0.0))
        frames.append(step)
    return free, home, robots[0], frames


def step_costs(steps: int = 400) -> dict:
    """Microseconds of this process's CPU per robot-step, by stage, and what was aggregated."""
    free, home, me, frames = _scene(steps)
    me.cell = home[0]
    rx = Receiver(0, free, 13, run=RUN)
    world = WorldView()
    world.take(Arrival.decode(Arrival(1, 0, home[0], 0.0, list(range(5)), np.array([list(c) for c in home]),
                                      np.full((5, 2), -1)).encode()))
    clock = time.process_time
    spent = {"receive_us": 0.0, "model_us": 0.0, "encode_us": 0.0}
    for t, step in enumerate(frames):
        t0 = clock()
        rx.offer_many(step, me.cell, world.arrays()[:2])
        msgs = rx.ready(1.0 + t)
        for s in rx.take_new_epochs():
            me.forget(s)
        t1 = clock()
        target, msg = me.cycle(msgs, world.occupied(free.shape, 0))
        t2 = clock()
        rx.account(me.verdicts, [])
        t3 = clock()
        encode(msg, free, RUN)
        t4 = clock()
        me.move(target)
        me.cell = home[0]
        spent["receive_us"] += (t1 - t0) + (t3 - t2)
        spent["model_us"] += t2 - t1
        spent["encode_us"] += t4 - t3
    out = {k: v / steps * 1e6 for k, v in spent.items()}
    out["total_us"] = sum(out.values())
    out.update(frames_per_step=4, frame_bytes=round(float(np.mean([len(b) for _, b, _ in frames[-1]]))),
               aggregations=rx.counters.aggregations, steps=steps)
    return out
