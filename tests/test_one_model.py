"""The lockstep kernel and the single-robot RobotModel decide the same things.

A Python lockstep loop built from RobotModel objects (what a robot process
runs), sharing one random stream the way the kernel does, must reproduce the
kernel's trajectories, task-points and accounting exactly.
"""

import numpy as np
import pytest

from pherocom.agent.params import parse_strategy_code
from pherocom.agent.rng import make_state, randint
from pherocom.agent.robot import RobotModel
from pherocom.world.mass import MassConfig, run_one


def python_lockstep(cfg: MassConfig, seed: int):
    m = cfg.gridmap
    n, steps = cfg.n_robots, cfg.n_steps
    rng = make_state(seed)
    strategies = parse_strategy_code(cfg.scenario.strategies, n)
    robots = [RobotModel(i, m.free, m.rooms, cfg.params, strategies[i], cfg.scenario.radius.cells, c, seed)
              for i, c in enumerate(cfg.start_cells)]
    for r in robots:
        r.rng = rng  # the kernel draws everything from one stream
    latest = [None] * n
    order = list(range(n))
    claimed = np.zeros(m.shape, bool)
    trails = np.zeros((steps, n, 2), int)
    for t in range(steps):
        for i in range(n - 1, 0, -1):
            k = randint(rng, i + 1)
            order[i], order[k] = order[k], order[i]
        for i in order:
            rob = robots[i]
            target, msg = rob.cycle([mm for mm in latest if mm is not None], claimed)
            latest[i] = msg
            claimed[target[1], target[0]] = True
            rob.move(target)
        claimed[:] = False
        for i, rob in enumerate(robots):
            trails[t, i] = rob.cell
    return trails, sum(r.aggregations for r in robots), sum(r.cells_received for r in robots)


@pytest.mark.parametrize("code,radius", [("552", 6), ("13", 3), ("4", None), ("555", 0)])
def test_robot_model_reproduces_the_kernel(code, radius):
    cfg = MassConfig.of(env="E1", robots=3, strategies=code, radius=radius, steps=1500, record_trails=True)
    k = run_one(cfg, 11)
    trails, aggs, cells = python_lockstep(cfg, 11)
    np.testing.assert_array_equal(k.trails, trails)
    assert k.aggregations.sum() == aggs and k.cells_received.sum() == cells
