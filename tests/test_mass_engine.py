"""The lockstep engine: invariants, determinism, accounting."""

import numpy as np
import pytest

from pherocom.world.mass import MassConfig, run_one


def cfg(**kw):
    base = dict(env="E1", robots=3, strategies="552", radius=6, seeds=(1,), steps=1500)
    base.update(kw)
    return MassConfig.of(**base)


def test_same_seed_same_result_different_seed_different_run():
    a, b, c = run_one(cfg(), 7), run_one(cfg(), 7), run_one(cfg(), 8)
    assert a.task_points == b.task_points
    np.testing.assert_array_equal(a.cellsteps, b.cellsteps)
    np.testing.assert_array_equal(a.heatmaps, b.heatmaps)
    assert not np.array_equal(a.cellsteps, c.cellsteps)


@pytest.mark.parametrize("env", ["E1", "E2", "E3", "E1x2", "E2x2", "E3x2", "E4"])
def test_every_environment_runs_with_its_defaults(env):
    c = MassConfig.of(env=env, strategies="552", radius=3, steps=300)
    r = run_one(c, 1)
    m = c.gridmap
    assert r.cellsteps.sum() == 300 * c.n_robots
    assert not r.cellsteps[~m.free].any(), "robots never stand on walls"
    assert r.heatmaps.shape == (c.n_robots, *m.shape)
    assert (r.heatmaps[:, ~m.free] == c.params.psi_min).all(), "walls never receive pheromone"
    assert r.heatmaps.max() <= 1.0


def test_radius_zero_and_iaca_never_aggregate_unlimited_radius_sends_whole_map():
    assert run_one(cfg(radius=0), 1).aggregations.sum() == 0
    assert run_one(cfg(iaca=True), 1).aggregations.sum() == 0
    r = run_one(cfg(radius=None), 1)
    assert r.cells_received.sum() == r.aggregations.sum() * 20 * 30


def test_message_persistence_gives_three_quarters_acceptance_at_unlimited_range():
    # Each sender publishes once per step in a random order; a receiver sees a
    # fresh message from a given sender between two of its turns with p = 3/4.
    steps, n, seeds = 2000, 3, range(1, 13)
    trials = steps * n * (n - 1)
    rates = np.array([run_one(cfg(radius=None, steps=steps), s).aggregations.sum() / trials for s in seeds])
    se = rates.std(ddof=1) / np.sqrt(len(rates))
    assert abs(rates.mean() - 0.75) < 4 * se + 1 / trials, (rates.mean(), se)
    # and the spread is that of a rate, not of something degenerate
    assert 0 < rates.std(ddof=1) < 0.02


def test_task_points_follow_room_visits():
    r = run_one(cfg(steps=3000), 3)
    assert r.task_points == len(r.tp_steps)
    assert np.all(np.diff(r.tp_steps) > 0)
    # 7 rooms and 3 robots: a task-point needs at least 3 steps of marking
    assert r.task_points > 0 and np.all(np.diff(r.tp_steps) >= 3)


def test_trails_are_king_moves_on_free_cells():
    c = cfg(record_trails=True, steps=500)
    r = run_one(c, 1)
    t = r.trails.astype(int)
    assert t.shape == (500, 3, 2)
    step = np.abs(np.diff(t, axis=0)).max(axis=2)
    assert step.max() <= 1
    assert c.gridmap.free[t[..., 1], t[..., 0]].all()
    # no two robots end a step on the same cell
    flat = t[..., 0] * 100 + t[..., 1]
    assert all(len(set(row)) == 3 for row in flat)


@pytest.mark.parametrize("code,det,sto", [("25", 0, 1), ("52", 1, 0)])
def test_strategy_code_assigns_one_strategy_per_robot(code, det, sto):
    # E1's first two start cells are 25 cells apart, so in 10 steps the robots
    # never meet: a deterministic robot without messages draws no random
    # number and walks the same path whatever the seed; an inertial one does not.
    c = cfg(robots=2, strategies=code, radius=0, steps=10, record_trails=True)
    trails = [run_one(c, s).trails for s in range(1, 6)]
    assert all(np.array_equal(t[:, det], trails[0][:, det]) for t in trails)
    assert any(not np.array_equal(t[:, sto], trails[0][:, sto]) for t in trails)
