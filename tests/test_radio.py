"""The radio models (agent/radio.py): the grid traversal against an exact reference, the corner
rule, los equal to disc where no wall stands between robots, multiwall's calibration and its
monotony, and bad specs named."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from pherocom.agent.errors import ModelError
from pherocom.agent.radio import RadioModel, reference_bytes, walls_crossed
from pherocom.transport.wire import decode, encode
from pherocom.world.maps import load_env


def _walls_exact(free: np.ndarray, a, b) -> int:
    """The cells a segment crosses the interior of, from every grid line it crosses: between two
    consecutive crossings it lies inside one cell, the one holding the midpoint."""
    (ax, ay), (bx, by) = a, b
    ts = {0.0, 1.0}
    for p, q in ((ax, bx), (ay, by)):
        if q != p:
            lo, hi = sorted((p, q))
            ts.update((k - p) / (q - p) for k in range(math.floor(lo) + 1, math.ceil(hi)))
    ts = sorted(t for t in ts if 0.0 <= t <= 1.0)
    walls, inside = 0, False
    for t0, t1 in zip(ts, ts[1:]):
        if t1 - t0 < 1e-12:
            continue
        t = (t0 + t1) / 2
        x, y = math.floor(ax + t * (bx - ax)), math.floor(ay + t * (by - ay))
        wall = not (0 <= x < free.shape[1] and 0 <= y < free.shape[0]) or not free[y, x]
        walls += wall and not inside
        inside = wall
    return walls


@pytest.mark.parametrize("env", ["E1", "E2", "E4"])
def test_the_traversal_counts_the_walls_an_exact_reference_counts(env):
    """4,000 segments between random points of free cells (true poses: anywhere in the cell) and
    between cell centres, on the paper's maps."""
    free = load_env(env).free
    ys, xs = np.nonzero(free)
    rng = np.random.default_rng(7)
    for k in range(4000):
        i, j = rng.integers(len(xs), size=2)
        jitter = rng.uniform(0.05, 0.95, size=4) if k % 2 else np.full(4, 0.5)
        a = (xs[i] + jitter[0], ys[i] + jitter[1])
        b = (xs[j] + jitter[2], ys[j] + jitter[3])
        got = walls_crossed(free, a[0], a[1], b[0], b[1])
        assert got == _walls_exact(free, a, b), (env, a, b, got)


def test_a_line_through_a_corner_touches_neither_cell_beside_it():
    """Wall cells (1, 0) and (0, 1) meet at the lattice point (1, 1): the diagonal from cell (0, 0)'s
    centre to cell (1, 1)'s passes through that point only, so it is clear; a line a little off it
    crosses one of them."""
    free = np.ones((3, 3), bool)
    free[0, 1] = free[1, 0] = False
    assert walls_crossed(free, 0.5, 0.5, 1.5, 1.5) == 0
    assert walls_crossed(free, 0.5, 0.4, 1.5, 1.5) == 1
    assert RadioModel.parse("los").receives(free, (0.5, 0.5), (2.5, 2.5), 100, 0.99, 0.0)


def test_a_thick_wall_is_one_wall_and_two_walls_are_two():
    free = np.ones((1, 12), bool)
    free[0, 3:5] = False  # two cells thick
    assert walls_crossed(free, 0.5, 0.5, 6.5, 0.5) == 1
    free[0, 8] = False
    assert walls_crossed(free, 0.5, 0.5, 11.5, 0.5) == 2


def test_los_is_disc_on_a_map_without_inner_walls():
    """A room with walls only around it: every pair of free cells sees each other (cell centres
    and true poses alike), so los decides as disc on every draw."""
    free = np.zeros((20, 30), bool)
    free[1:-1, 1:-1] = True
    ys, xs = np.nonzero(free)
    rng = np.random.default_rng(3)
    los, disc = RadioModel.parse("los"), RadioModel.parse("disc")
    for _ in range(3000):
        i, j = rng.integers(len(xs), size=2)
        a = (xs[i] + rng.uniform(0, 1), ys[i] + rng.uniform(0, 1))
        b = (xs[j] + 0.5, ys[j] + 0.5)
        u = rng.uniform()
        assert los.receives(free, a, b, 300, u, 0.0) == disc.receives(free, a, b, 300, u, 0.0) is True


def test_multiwall_keeps_r_t_and_loses_more_with_length_distance_and_walls():
    open_map = np.ones((40, 40), bool)
    for r in (3, 6, 13, 20):
        m = RadioModel.parse("multiwall", radius=r)
        assert m.probability(open_map, (0.5, 0.5), (r + 0.5, 0.5), reference_bytes(r), 0.0) == pytest.approx(0.5)
        p = [m.probability(open_map, (0.5, 0.5), (d + 0.5, 0.5), reference_bytes(r), 0.0) for d in range(1, 30)]
        assert all(x >= y for x, y in zip(p, p[1:])) and p[0] > 0.99, (r, p)
    m = RadioModel.parse("multiwall", radius=13)
    short, long_ = (m.probability(open_map, (0.5, 0.5), (13.5, 0.5), nb, 0.0) for nb in (150, 1400))
    assert short > 0.5 > long_
    walled = open_map.copy()
    walled[:, 5] = False
    assert m.probability(walled, (0.5, 0.5), (8.5, 0.5), 150, 0.0) < m.probability(open_map, (0.5, 0.5), (8.5, 0.5), 150, 0.0)
    # shadowing: a good draw helps, a bad one hurts, none changes nothing
    s = RadioModel.parse("multiwall:shadow=6", radius=13)
    mid = s.probability(open_map, (0.5, 0.5), (13.5, 0.5), 761, 0.0)
    assert s.probability(open_map, (0.5, 0.5), (13.5, 0.5), 761, 1.0) > mid > s.probability(open_map, (0.5, 0.5), (13.5, 0.5), 761, -1.0)


def test_receives_is_the_draw_against_the_probability():
    m = RadioModel.parse("multiwall", radius=6)
    free = np.ones((10, 10), bool)
    p = m.probability(free, (0.5, 0.5), (6.5, 0.5), 201, 0.0)
    assert m.receives(free, (0.5, 0.5), (6.5, 0.5), 201, p - 1e-9, 0.0)
    assert not m.receives(free, (0.5, 0.5), (6.5, 0.5), 201, p + 1e-9, 0.0)


@pytest.mark.parametrize("spec, radius, message", [
    ("wifi", 6, "radio model must be one of disc, los, multiwall, got 'wifi'"),
    ("los:n=3", 6, "radio 'los' takes no parameters"),
    ("multiwall:k=3", 6, "'k=3' is not one of n=, wall=, shadow="),
    ("multiwall:n=x", 6, "'x' is not a number"),
    ("multiwall:n=9", 6, "radio n must be in 1..6, got 9.0"),
    ("multiwall:wall=-1", 6, "radio wall_db must be in 0..60"),
    ("multiwall", None, "--radio multiwall needs a radius of 1..20 cells"),
    ("multiwall", 0, "--radio multiwall needs a radius of 1..20 cells"),
])
def test_bad_radio_specs_are_named(spec, radius, message):
    with pytest.raises(ModelError, match=re.escape(message)):
        RadioModel.parse(spec, radius)


def _frame(sender: int, counter: int, cell, free, radius: int) -> bytes:
    from pherocom.agent.vibit import Message

    x, y = cell
    x0, y0 = max(0, x - radius), max(0, y - radius)
    h, w = min(free.shape[0], y + radius + 1) - y0, min(free.shape[1], x + radius + 1) - x0
    return encode(Message(sender, counter, cell, x0, y0, np.full((h, w), 0.3)), free)


def test_the_swarms_receiver_decides_as_the_function_on_the_same_draws():
    """The receiver's radio check is agent.radio's function between the two cells' centres, for
    the frame's length on air (its cells), on the link's hash draws (sender, message, receiver: what
    the mass engine draws for the same link); a frame the radio loses counts as radio, apart from
    range and loss."""
    from pherocom.agent.radio import link_draws, on_air_bytes, radio_key
    from pherocom.transport.link import Receiver

    free = np.ones((12, 24), bool)
    free[:, 11] = False  # a wall, with a door
    free[6, 11] = True
    model = RadioModel.parse("multiwall:shadow=4", radius=10)
    rx = Receiver(0, free, radius=10, radio=model, radio_seed=5)
    rng = np.random.default_rng(1)
    me = (6, 6)
    expected = 0
    for k in range(300):
        sender = 1 + k % 7
        cell = (int(rng.integers(2, 17)), int(rng.integers(1, 11)))
        buf = _frame(sender, 1 + k, cell, free, 10)
        n_cells = decode(buf, free).n_cells
        u, z = link_draws(radio_key(5), sender, 1 + k, 0)
        expected += not model.receives(free, (cell[0] + 0.5, cell[1] + 0.5), (me[0] + 0.5, me[1] + 0.5),
                                       on_air_bytes(n_cells), u, z)
        rx.offer(buf, now=0.0, my_cell=me, sender_cell_truth=cell, key_sender=sender)
    c = rx.counters
    assert c.dropped_radio == expected and 0 < expected < 300 and c.dropped_range == 0, (c.dropped_radio, expected)
    assert len(rx.take_radio_lost()) == min(expected, 64) and rx.take_radio_lost() == []


def test_los_drops_a_frame_from_behind_a_wall_and_not_one_through_a_door():
    from pherocom.transport.link import Receiver

    free = np.ones((12, 24), bool)
    free[:, 11] = False
    free[6, 11] = True  # a door on row 6
    rx = Receiver(0, free, radius=10, radio=RadioModel.parse("los"))
    rx.offer(_frame(1, 1, (15, 2), free, 10), now=0.0, my_cell=(6, 2), sender_cell_truth=(15, 2), key_sender=1)
    rx.offer(_frame(2, 1, (15, 6), free, 10), now=0.0, my_cell=(6, 6), sender_cell_truth=(15, 6), key_sender=2)
    assert (rx.counters.dropped_radio, len(rx.ready(0.0))) == (1, 1)
