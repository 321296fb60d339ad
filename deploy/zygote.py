"""Warm start of the swarm's child processes.

The launcher starts its children through a multiprocessing *fork server* whose preload is this
module: importing it imports numpy, numba, the model core and the transport, and calls every
numba kernel once (loading it from the on-disk cache, or compiling it the first time). Each
robot is then a separate OS process forked from that warm state: it does not pay numba's
per-process type-system set-up and kernel loading (seconds of CPU each, times 36 on a 2-core
machine), and the pages holding the loaded code stay shared copy-on-write between robots.
Zenoh is *not* imported here: every child opens its own session after the fork.

:func:`child_entry` is what the fork server runs in a child: a new session (process group),
stdout/stderr to the child's log file, then the child's ``main(argv)`` (which ends the process
with ``os._exit``).
"""

from __future__ import annotations

import importlib
import os
import sys

import numpy as np


def warm() -> None:
    """Call every numba kernel the robot processes use (on a tiny map: types, not sizes, matter)."""
    for writable in (False, True):  # maps from world.maps are read-only: numba types them apart
        _warm_on(writable)


def _warm_on(writable: bool) -> None:
    from pherocom.agent.params import ModelParams, Strategy
    from pherocom.agent.pheromone import renormalise
    from pherocom.agent.robot import RobotModel
    from pherocom.agent.pheromone import accepts
    from pherocom.deploy.robot_world import WorldView
    from pherocom.transport.link import Receiver
    from pherocom.transport.protocol import Arrival
    from pherocom.transport.wire import encode

    free = np.ones((7, 9), np.bool_)
    free[0, :] = free[-1, :] = free[:, 0] = free[:, -1] = False
    free[3, 4] = False
    rooms = free.astype(np.int32)
    free.setflags(write=writable)
    rooms.setflags(write=writable)
    p = ModelParams()
    a = RobotModel(0, free, rooms, p, Strategy.INERTIAL, radius=3, cell=(2, 2), seed=1)
    b = RobotModel(1, free, rooms, p, Strategy.DETERMINISTIC, radius=3, cell=(5, 4), seed=1)
    whole = RobotModel(2, free, rooms, p, Strategy.ELITIST, radius=None, cell=(6, 4), seed=1)  # r_t = inf
    msgs = [a.cycle([])[1], whole.cycle([])[1]]  # a partial window and the whole map: numba types the
    for msg in msgs:                             # (contiguous or not) mask slices apart
        for masked in (free, None):
            rx = Receiver(1, free, radius=9, run="warm")
            rx.offer(encode(msg, masked, "warm"), 0.0, b.cell)
            got = rx.ready(1.0)
            for s in rx.take_new_epochs():
                b.forget(s)
            b.cycle(got)
            rx.account(b.verdicts)
    for s in Strategy:
        RobotModel(0, free, rooms, p, s, radius=1, cell=(2, 2), seed=2).cycle([])
    view = WorldView()
    view.take(Arrival.decode(Arrival(1, 0, (2, 2), 0.0, [0, 1], np.array([[2, 2], [5, 4]]),
                                     np.array([[-1, -1], [5, 5]])).encode()))
    view.occupied(free.shape, 0)
    renormalise(a.S, a.scale, p.psi_min)
    accepts(1, 1, 1, 1, 1, 2, 1)


def child_entry(module: str, argv: list[str], log_path: str) -> None:
    """Run in a freshly forked child: own session, output to ``log_path``, then ``module.main``."""
    try:
        os.setsid()
    except OSError:
        pass
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    sys.stdout = open(1, "w", buffering=1, closefd=False)
    sys.stderr = open(2, "w", buffering=1, closefd=False)
    code = 1
    try:
        code = importlib.import_module(module).main(argv)
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(int(code or 0))


if os.environ.get("PHEROCOM_NO_WARM") != "1":
    warm()
