"""``--exclusive-cells``: the lockstep engine with the swarm's physical rule (issue 11's gap).

The paper's rule excludes only the cells claimed earlier in the step, so a robot may step onto a
cell another robot still stands on (that robot leaves it later in the step, or swaps with it). The
swarm's discs cannot; with ``exclusive`` the lockstep engine keeps them apart the same way.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from pherocom.agent.errors import ModelError
from pherocom.agent.radius import Radius
from pherocom.world.mass import MassConfig, run_one

# a crowded room makes robots meet often: 12 robots on E1's 20 x 30 map
CROWD = MassConfig.of(env="E1", robots=12, strategies="222", radius=0, steps=400, record_trails=True)


def _meetings(trails: np.ndarray) -> tuple[int, int]:
    """(shared cells at the end of a step, swaps of two robots' cells within a step) over a run."""
    xy = trails.astype(np.int64)
    key = xy[..., 0] * 10_000 + xy[..., 1]  # (steps, N) one number per cell
    shared = sum(len(k) - len(np.unique(k)) for k in key)
    swaps = 0
    for t in range(1, key.shape[0]):
        before, after = key[t - 1], key[t]
        moved = before != after
        # robot i went to j's old cell while j went to i's old cell
        swaps += int(np.sum((after[:, None] == before[None, :]) & (after[None, :] == before[:, None])
                            & moved[:, None] & moved[None, :]) // 2)
    return shared, swaps


def test_the_papers_rule_lets_robots_swap_cells_and_exclusive_never_does():
    free = _meetings(run_one(CROWD, 3).trails)
    excl = _meetings(run_one(replace(CROWD, exclusive=True), 3).trails)
    assert free[1] > 0, "the crowd never swapped cells under the paper's rule: the check below would prove nothing"
    assert excl == (0, 0)


def test_exclusive_changes_nothing_for_a_robot_alone():
    one = replace(CROWD, scenario=replace(CROWD.scenario, robots=1, strategies="5", radius=Radius(6)), record_trails=True)
    a, b = run_one(one, 7), run_one(replace(one, exclusive=True), 7)
    assert a.task_points == b.task_points and np.array_equal(a.trails, b.trails)


def test_exclusive_is_part_of_the_config_and_its_json():
    c = MassConfig.of(exclusive=True)
    assert MassConfig.from_json(c.to_json()) == c and c != MassConfig.of()
    with pytest.raises(ModelError, match="exclusive"):
        MassConfig.of(exclusive=True, replay="authors", robots=3, strategies="552", radius=6)


def test_the_mass_command_takes_the_flag_and_refuses_it_with_the_authors_replay():
    ok = subprocess.run([sys.executable, "-m", "pherocom", "mass", "--env", "E1", "--strategies", "222", "--radius",
                         "0", "--steps", "300", "--seeds", "2", "--exclusive-cells", "--json"],
                        capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    bad = subprocess.run([sys.executable, "-m", "pherocom", "mass", "--replay", "authors", "--exclusive-cells"],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "exclusive" in bad.stderr
