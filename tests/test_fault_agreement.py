"""A fault means the same in both engines: E1/3/552/r_t 6 at link loss 0.5, the swarm emulation
(robot processes over Zenoh, pymunk world, the receiver's loss draw) against the mass engine
(world/faults.py), at equal work.

Equal work: task-points the swarm's world had scored when its robots had taken 3 x S steps in all
(task_points.csv counts them), against the mass runs' task-points at step S. Agreement: the
difference within 3.5 standard errors of the difference, both standard errors from the runs' own
spread (swarm seeds, mass seeds). Slow: five swarm runs of a few minutes on a loaded machine.
"""

from __future__ import annotations

import csv
import json
import math
import re

import numpy as np
import pytest
from swarm_support import PHEROCOM, Proc, assert_no_process_left, ctl, run_pids, wait_for

from pherocom.world.mass import MassConfig, run_many

STEPS = 3000  # per robot
LOSS = "0.5"
SWARM_SEEDS = (1, 2, 3, 4, 5)
MASS_SEEDS = tuple(range(1, 201))
READY = re.compile(r"pherocom swarm: ready:")


def _swarm_tp(out, seed: int) -> int:
    sw = Proc([*PHEROCOM, "swarm", "--out", str(out), "--no-plots", "--quiet", "--insecure", "--env", "E1",
               "--robots", "3", "--strategies", "552", "--radius", "6", "--loss", LOSS, "--seed", str(seed),
               "--speedup", "300", "--duration", "0"])
    try:
        sw.wait_line(READY, 300)
        wait_for(out, lambda s: sum(r["steps"] for r in s["robots"]) >= 3 * STEPS + 30,
                      f"{STEPS} steps per robot", timeout=1800)
        assert ctl(out, "stop").returncode == 0
        assert sw.finish(120) == 0, "".join(sw.stderr)[-2000:]
    finally:
        sw.kill()
    assert_no_process_left(run_pids(out))
    with (out / "task_points.csv").open() as f:
        rows = list(csv.DictReader(f))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["dropped"]["loss"] > 0 and summary["robot_steps"] >= 3 * STEPS, summary
    tp = sum(1 for r in rows if int(r["task_points"]) > 0 and int(r["robot_steps"]) <= 3 * STEPS)
    return tp


@pytest.mark.slow
def test_loss_half_agrees_between_swarm_and_mass(tmp_path):
    swarm = []
    for seed in SWARM_SEEDS:
        swarm.append(_swarm_tp(tmp_path / f"s{seed}", seed))
    mass = [int(np.sum(r.tp_steps <= STEPS)) for r in
            run_many(MassConfig.of(env="E1", robots=3, strategies="552", radius=6, loss=LOSS, seeds=MASS_SEEDS,
                                   steps=STEPS))]
    ms, ss = np.mean(mass), np.mean(swarm)
    se = math.hypot(np.std(mass, ddof=1) / math.sqrt(len(mass)), np.std(swarm, ddof=1) / math.sqrt(len(swarm)))
    z = (ss - ms) / se
    print(f"loss {LOSS} at {STEPS} steps per robot: swarm {ss:.2f} (n={len(swarm)}, {swarm}), "
          f"mass {ms:.2f} (n={len(mass)}), se of the difference {se:.2f}, z {z:+.2f}")
    assert abs(z) <= 3.5, (swarm, ms, se, z)
