"""The kernels' faster paths give the values of their plain forms, bit for bit: the deposit's
unrolled r_v = 1 square (map edges, walls) and the merge with or without row prefetching."""

import numpy as np
import pytest

from pherocom.agent.pheromone import _merge_cells, deposit, deposit_cell, merge_window


def _deposit_reference(S, scale, free, rooms, y, x, r_v, gains, psi_min, psi_max):
    """The deposit cell by cell: every free cell of the square (of the robot's room when r_v > 1)."""
    h, w = S.shape
    for yy in range(max(0, y - r_v), min(h, y + r_v + 1)):
        for xx in range(max(0, x - r_v), min(w, x + r_v + 1)):
            if free[yy, xx] and (r_v <= 1 or rooms[yy, xx] == rooms[y, x]):
                rho = max(abs(yy - y), abs(xx - x))
                deposit_cell(S, scale, yy, xx, gains[rho], psi_min, psi_max)


@pytest.mark.parametrize("r_v", [1, 2])
def test_deposit_equals_the_cell_by_cell_deposit_at_edges_walls_and_rooms(r_v):
    rng = np.random.default_rng(7)
    h, w = 9, 11
    free = rng.random((h, w)) > 0.25
    rooms = (np.arange(w)[None, :] >= 5).astype(np.int32).repeat(h, 0)
    gains = np.array([0.5, 0.2, 0.1])
    for y, x in [(0, 0), (0, 10), (8, 0), (8, 10), (4, 5), (4, 4), (1, 7)]:
        S = rng.random((h, w)) * 2.0 + 1e-6
        S[0, 0] = 1e-9  # below the floor once scaled
        scale = np.array([0.6, 1 / 0.6])
        a, b = S.copy(), S.copy()
        deposit(a, scale, free, rooms, y, x, r_v, gains, 1e-5, 1.0)
        _deposit_reference(b, scale, free, rooms, y, x, r_v, gains, 1e-5, 1.0)
        assert np.array_equal(a.view(np.int64), b.view(np.int64)), (y, x)
        assert not np.array_equal(a, S)  # something was deposited


def test_merge_prefetching_or_not_changes_no_bit():
    rng = np.random.default_rng(3)
    src = rng.random((40, 50)) * 0.01
    base = rng.random((40, 50)) * 0.01
    sc = np.array([0.8, 1.25])
    for h, w, y0, x0 in [(27, 27, 0, 0), (27, 27, 13, 23), (14, 27, 26, 0), (27, 3, 5, 47), (1, 9, 39, 2)]:
        out = []
        for ahead in (0, 1, 6, 40):
            a = base.copy()
            merge_window(a, sc, src, 0.9, y0, x0, y0, x0, h, w, 1e-5, ahead)
            out.append(a)
        ref = base.copy()
        _merge_cells(ref, sc[1], src, 0.9, y0, x0, y0, x0, h, w, 1e-5)
        for a in out:
            assert np.array_equal(a.view(np.int64), ref.view(np.int64)), (h, w, y0, x0)
        assert not np.array_equal(ref, base)
