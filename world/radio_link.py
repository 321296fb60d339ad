"""The radio model in the lockstep engine (opt-in: ``advance(..., radio=RadioLink)``).

Without it (``--radio disc``, the paper's) the kernel compiles the paper's path alone, bit for bit
(tests/test_mass_scale.py). With it, a message the aggregation rule accepted (in range, fresh, not
lost to ``--loss``) still has to pass agent.radio.link_ok, the function the swarm's receiver asks
(transport/link.py), between the sender's stated cell and the receiver's cell, for the frame's
length in cells: the whole window, or the cells a delta or sync frame carries (world/vibit_delta.py, vibit_sync.py).
The link draws are a hash of (seed, sender, counter, receiver): a message the channel offers to the
same receiver twice meets the same draws, and any visiting order of senders gives the same run. A
message the radio loses is counted in ``lost`` per receiver (the swarm's ``dropped.radio``) and
is not merged; the freshness rule then treats it as the swarm does a lost frame (it heard it once).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pherocom.agent.jit import njit

from pherocom.agent.radio import RadioModel, link_ok, radio_key


class RadioLink(NamedTuple):
    """A run's radio model as the kernel reads it."""

    opt: np.ndarray  # int64 [kind code] (agent.radio.DISC/LOS/MULTIWALL)
    fopt: np.ndarray  # float64 [radius, n, wall_db, shadow_db, snr_ref_db] (RadioModel.args()[1:])
    key: np.ndarray  # uint64[1]: the link draws' hash key (agent.radio.radio_key of the run's seed)
    lost: np.ndarray  # (N,) int64: frames each receiver lost to the radio
    log: np.ndarray  # (K, 9) int64: the first K verdicts (receiver, sender, counter, sender's
    #                  cell y, x, receiver's cell y, x, cells, passed), for tests/test_radio_mass.py; K = 0 off
    nlog: np.ndarray  # (1,) verdicts logged so far (counts on past K)


def new_link(model: RadioModel, n: int, seed: int, log: int = 0) -> RadioLink | None:
    """The kernel's radio state for ``n`` robots, or None for the disc (the default path); ``log``:
    keep the first that many verdicts (``RadioLink.log``)."""
    if model.kind == "disc":
        return None
    a = model.args()
    return RadioLink(np.array([a[0]], np.int64), np.array(a[1:], np.float64), np.array([radio_key(seed)], np.uint64),
                     np.zeros(n, np.int64), np.zeros((log, 9), np.int64), np.zeros(1, np.int64))


@njit(cache=True, nogil=True, inline="always")
def passes(rl, free, i, j, c, my, mx, y, x, n_cells):
    """Does receiver ``i`` on cell (y, x) get message ``c`` of sender ``j`` (stated cell (my, mx)),
    a frame of ``n_cells`` cells? Counts a loss."""
    f = rl.fopt
    ok = link_ok(rl.opt[0], f[0], f[1], f[2], f[3], f[4], free, rl.key[0], j, c, i, mx, my, x, y, n_cells)
    if not ok:
        rl.lost[i] += 1
    k = rl.nlog[0]
    if k < rl.log.shape[0]:
        row = rl.log[k]
        row[0], row[1], row[2], row[3], row[4], row[5], row[6], row[7], row[8] = i, j, c, my, mx, y, x, n_cells, ok
    rl.nlog[0] = k + 1
    return ok


@njit(cache=True, nogil=True)
def verdict_loop(rl, free, links, reps):
    """``reps`` passes of :func:`passes` over ``links`` (rows: receiver, sender, sender's cell y, x,
    receiver's cell y, x, cells), the counter moving on each pass; returns the verdicts that passed
    (``pherocom bench --radio``: the check's own cost, apart from what it saves in merges)."""
    ok = 0
    for r in range(reps):
        for k in range(links.shape[0]):
            q = links[k]
            ok += passes(rl, free, q[0], q[1], r + 1, q[2], q[3], q[4], q[5], q[6])
    return ok


def in_range_links(free: np.ndarray, radius: int, count: int, seed: int = 1) -> np.ndarray:
    """``count`` random (receiver, sender) links between free cells within Chebyshev ``radius``, each
    carrying the full window: the rows :func:`verdict_loop` takes."""
    ys, xs = np.nonzero(free)
    rng = np.random.default_rng(seed)
    a, b = rng.integers(len(xs), size=(2, 40 * count))
    near = np.maximum(np.abs(xs[a] - xs[b]), np.abs(ys[a] - ys[b])) <= radius
    a, b = a[near][:count], b[near][:count]
    h, w = free.shape
    cells = (np.minimum(h, ys[b] + radius + 1) - np.maximum(0, ys[b] - radius)) * \
        (np.minimum(w, xs[b] + radius + 1) - np.maximum(0, xs[b] - radius))
    return np.stack([np.zeros_like(a), np.ones_like(a), ys[b], xs[b], ys[a], xs[a], cells], axis=1).astype(np.int64)
