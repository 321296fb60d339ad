"""transport.wire_bits.log_size / delta_size: the bytes the packers write, without writing them
(the mass engine's byte count relies on it: world/vibit_bytes.py)."""

from __future__ import annotations

import numpy as np
import pytest
from pherocom.transport.wire_bits import delta_size, log_size, pack_delta_into, pack_log_into


def grids(seed: int, count: int = 400):
    """Windows of codes as the wire sees them: walls (-1), floors (0), smooth and noisy codes,
    large codes, empty and all-wall windows, every small shape."""
    rng = np.random.default_rng(seed)
    for k in range(count):
        h, w = int(rng.integers(1, 28)), int(rng.integers(1, 28))
        kind = k % 5
        if kind == 0:
            g = rng.integers(0, 1 << 12, (h, w))
        elif kind == 1:  # smooth field
            g = (np.add.outer(np.arange(h), np.arange(w)) * int(rng.integers(1, 200))) % 4096
        elif kind == 2:
            g = np.where(rng.random((h, w)) < 0.7, 0, rng.integers(1, 1 << 16, (h, w)))
        elif kind == 3:
            g = np.full((h, w), -1)
        else:
            g = np.zeros((h, w), np.int64)
        g = np.where(rng.random((h, w)) < 0.2, -1, g).astype(np.int64)
        yield rng, g


def scratch(n: int):
    return np.zeros(n + 1, np.int64), np.zeros(n + 1, np.int64)


@pytest.mark.parametrize("seed", [1, 2])
def test_sizes_are_the_packed_lengths(seed):
    for rng, g in grids(seed):
        out = np.zeros(16 * g.size + 64, np.uint8)
        want = pack_log_into(g, out, *scratch(g.size))
        assert log_size(g, *scratch(g.size)) == want, g
        sent = int((g >= 0).sum())
        flags = rng.random(sent) < rng.random()
        carried = g.copy()
        carried[g >= 0] = np.where(flags, g[g >= 0], -1)
        out[:] = 0
        want = pack_delta_into(flags, carried, out, *scratch(max(sent, g.size)))
        assert delta_size(flags, carried, *scratch(max(sent, g.size))) == want, (flags, carried)
