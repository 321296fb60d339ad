"""The robot's view of the world (deploy/robot_world.py) reads the same cells as the payload's
per-id tables: the robot's decisions (occupied cells) and range checks (senders' true cells)
do not depend on which one it uses."""

import numpy as np

from pherocom.deploy.robot_world import WorldView
from pherocom.transport.protocol import Arrival, Poses


def _reference_occupied(w, shape, me):
    occ = np.zeros(shape, np.bool_)
    for table in (w.cells_by_id(), w.targets_by_id()):
        for rid, (x, y) in table.items():
            if rid != me:
                occ[y, x] = True
    return occ


def test_occupied_and_cells_match_the_per_id_tables():
    rng = np.random.default_rng(3)
    shape = (20, 30)
    view = WorldView()  # one view for every payload: its occupied map is updated in place
    for trial in range(50):
        n = int(rng.integers(0, 40))
        ids = sorted(rng.choice(500, n, replace=False).tolist())
        cells = np.stack([rng.integers(0, shape[1], n), rng.integers(0, shape[0], n)], axis=1)
        targets = np.stack([rng.integers(0, shape[1], n), rng.integers(0, shape[0], n)], axis=1)
        targets[rng.random(n) < 0.3] = -1  # robots with no motion target
        w = Arrival.decode(Arrival(trial, 0, (0, 0), 1.0, ids, cells, targets).encode())
        view.take(w)
        me = ids[0] if ids and trial % 2 else 999
        assert np.array_equal(view.occupied(shape, me), _reference_occupied(w, shape, me))
        table = w.cells_by_id()
        for rid in ids[:5] + [999]:
            assert view.cell(rid) == table.get(rid) and view.known(rid) == (rid in table)


def test_a_new_payload_replaces_the_old_one():
    view = WorldView()
    assert view.cell(0) is None and not view.occupied((4, 4), me=1).any()
    view.take(Poses(0.0, 1, False, [0, 1], np.zeros((2, 2)), [0.0, 0.0], np.array([[1, 1], [2, 2]]),
                    np.array([[-1, -1], [3, 3]])))
    assert view.cell(1) == (2, 2)
    view.take(Arrival(1, 0, (0, 0), 1.0, [1], np.array([[0, 3]]), np.array([[-1, -1]])))
    assert view.cell(1) == (0, 3) and view.cell(0) is None
    assert np.argwhere(view.occupied((4, 4), me=0)).tolist() == [[3, 0]]
