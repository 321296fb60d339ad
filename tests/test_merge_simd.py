"""The window max-merge's vector rows (agent/simd.py) give the cell-by-cell loop's grids bit for bit."""

import numpy as np

from pherocom.agent.pheromone import _merge_cells, merge_window


def _case(rng, h_max=40):
    H, W = (int(v) for v in rng.integers(1, h_max, 2))
    S = rng.random((H, W))
    S[rng.random((H, W)) < 0.3] = 0.0
    src = rng.random((H + 3, W + 5))
    src[rng.random(src.shape) < 0.4] = 1e-6  # under the floor: raises nothing
    h, w = int(rng.integers(1, H + 1)), int(rng.integers(1, W + 1))
    return (S, np.array([0.7, 1 / 0.7]), src, float(rng.random()), int(rng.integers(0, H - h + 1)),
            int(rng.integers(0, W - w + 1)), int(rng.integers(0, src.shape[0] - h + 1)),
            int(rng.integers(0, src.shape[1] - w + 1)), h, w)


def test_vector_rows_match_the_cell_loop_bit_for_bit():
    rng = np.random.default_rng(3)
    widths = set()
    for _ in range(1500):
        S, sc, src, ss, y0, x0, sy0, sx0, h, w = _case(rng)
        a, b = S.copy(), S.copy()
        merge_window(a, sc, src, ss, y0, x0, sy0, sx0, h, w, 1e-5)
        _merge_cells(b, sc[1], src, ss, y0, x0, sy0, sx0, h, w, 1e-5)
        assert np.array_equal(a.view(np.int64), b.view(np.int64)), (h, w)
        assert np.array_equal(a[:, :x0], S[:, :x0]) and np.array_equal(a[:, x0 + w:], S[:, x0 + w:])
        widths.add(w % 4 if w >= 4 else -w)
    assert widths >= {0, 1, 2, 3, -1, -2, -3}  # every tail length and the narrow rows were tried


def test_strided_source_takes_the_cell_loop():
    rng = np.random.default_rng(4)
    src = rng.random((30, 60))[:, ::2]  # not C-contiguous: the vector rows do not apply
    a = np.full((20, 20), 1e-5)
    b = a.copy()
    merge_window(a, np.ones(2), src, 1.0, 2, 3, 1, 4, 15, 13, 1e-5)
    _merge_cells(b, 1.0, src, 1.0, 2, 3, 1, 4, 15, 13, 1e-5)
    assert np.array_equal(a, b) and (a[2:17, 3:16] == src[1:16, 4:17]).all()
