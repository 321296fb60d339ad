"""The radio models in the mass engine (world/radio_link.py) against the swarm's receiver
(transport/link.py): the same verdict on every (sender, receiver, frame) of a real run, ``los``
equal to ``disc`` on a map without inner walls, radio losses counted in the summary, bad specs named.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from pherocom.agent.radio import RadioModel
from pherocom.agent.vibit import Message
from pherocom.agent.vibit_rule import VibitRule
from pherocom.deploy.cli import main
from pherocom.transport.link import Receiver
from pherocom.transport.wire import encode
from pherocom.world import lockstep
from pherocom.world.mass_run import lockstep_setup
from pherocom.world.mass import MassConfig, run_one, summarize

BASE = MassConfig.of(env="E1", robots=3, strategies="552", radius=6, steps=400)


def _logged_run(cfg: MassConfig, seed: int, log: int = 20_000):
    """One run of the kernel with every radio verdict logged (world/radio_link.py: RadioLink.log)."""
    st, _, rl, args = lockstep_setup(cfg, seed, np.zeros((0, cfg.n_robots, 2), np.int16), radio_log=log)
    lockstep.advance(*args(cfg.n_steps))
    k = int(rl.nlog[0])
    assert 0 < k <= log
    return rl.log[:k], rl, st


def _frame(sender: int, counter: int, cell, free, radius: int, n_cells: int) -> bytes:
    """The frame of ``n_cells`` cells (the whole window, or a delta carrying that many free cells)."""
    x, y = cell
    x0, y0 = max(0, x - radius), max(0, y - radius)
    h, w = min(free.shape[0], y + radius + 1) - y0, min(free.shape[1], x + radius + 1) - x0
    present = None
    if n_cells < h * w:
        present = np.zeros((h, w), bool)
        ys, xs = np.nonzero(free[y0:y0 + h, x0:x0 + w])
        present[ys[:n_cells], xs[:n_cells]] = True
    m = Message(sender, counter, cell, x0, y0, np.full((h, w), 0.3), present)
    assert m.n_cells == n_cells
    return encode(m, free)


@pytest.mark.parametrize("spec", [pytest.param("los", marks=pytest.mark.slow), "multiwall:shadow=4"])  # los: 15-20 s
def test_the_swarms_receiver_decides_every_link_of_a_mass_run_as_the_kernel_did(spec):
    """Every verdict the kernel gave in a run on E1 (walls, doors, the robots' real positions, the
    run's draws), offered to the swarm's Receiver as the frame the sender sent from the cell it
    stated, with the same seed: the receiver drops exactly the frames the kernel dropped, as radio."""
    _agree(replace(BASE, radio=spec), 11)


@pytest.mark.slow
def test_the_receiver_agrees_on_sync_frames_whose_length_is_the_cells_they_carry():
    """The same under ViBIT sync (a frame's length on air: the cells it carries; 70 s of compiling
    from a fresh clone): multiwall loses short frames less often than the full window does."""
    log = _agree(replace(BASE, radio="multiwall:shadow=4", vibit=VibitRule("sync"), steps=600), 12)
    window = (2 * BASE.scenario.radius.cells + 1) ** 2
    assert (log[:, 7] < window).sum() > len(log) // 2


def _agree(cfg: MassConfig, seed: int) -> np.ndarray:
    log, rl, st = _logged_run(cfg, seed)
    free = cfg.gridmap.free
    model = cfg.radio_model
    rxs = [Receiver(i, free, radius=cfg.scenario.radius.cells, radio=model, radio_seed=seed) for i in range(cfg.n_robots)]
    for i, j, c, my, mx, y, x, n_cells, ok in log.tolist():
        rx = rxs[i]
        before = (rx.counters.dropped_radio, rx.counters.dropped_range, rx.counters.dropped_stale)
        buf = _frame(j, c, (mx, my), free, cfg.scenario.radius.cells, n_cells)
        rx.offer(buf, now=0.0, my_cell=(x, y), sender_cell_truth=(mx, my), key_sender=j)
        after = (rx.counters.dropped_radio, rx.counters.dropped_range, rx.counters.dropped_stale)
        assert after == (before[0] + (not ok), before[1], before[2]), (i, j, c, ok)
    lost = int((log[:, 8] == 0).sum())
    assert 0 < lost < len(log) and lost == int(rl.lost.sum()) == sum(r.counters.dropped_radio for r in rxs)
    return log


def test_los_is_disc_exactly_on_a_map_without_inner_walls(tmp_path):
    """One room walled only around it: every link is clear, so los runs the disc's run bit for bit."""
    rows = ["#" * 24] + ["#" + "." * 22 + "#" for _ in range(14)] + ["#" * 24]
    path = tmp_path / "hall.txt"
    path.write_text("\n".join(rows) + "\n")
    cfg = MassConfig.of(env=None, map_path=str(path), robots=4, strategies="552", radius=5, steps=1500)
    a, b = run_one(cfg, 4), run_one(replace(cfg, radio="los"), 4)
    for k in ("tp_steps", "cellsteps", "heatmaps", "aggregations", "cells_received", "disseminations"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert a.aggregations.sum() > 0 and a.radio_lost is None and b.radio_lost.sum() == 0


def test_walls_cut_links_and_the_summary_counts_them_as_the_swarm_does():
    """On E1 los loses frames (walls between rooms) and aggregates fewer; the summary reports them under
    dropped.radio, the swarm's name; disc has no such entry and its run is the default's."""
    los = replace(BASE, radio="los")
    r = [run_one(los, s) for s in (1, 2)]
    d = [run_one(BASE, s) for s in (1, 2)]
    s = summarize(los, r, 1.0)
    assert s["radio"] == "los" and s["dropped"]["radio"]["per_seed"] == [int(x.radio_lost.sum()) for x in r]
    assert min(s["dropped"]["radio"]["per_seed"]) > 0
    assert sum(x.aggregations.sum() for x in r) < sum(x.aggregations.sum() for x in d)
    assert "dropped" not in summarize(BASE, d, 1.0) and run_one(replace(BASE, radio="disc"), 1).task_points == d[0].task_points


@pytest.mark.parametrize("args, message", [
    (["--radio", "wifi"], "radio model must be one of disc, los, multiwall, got 'wifi'"),
    (["--radio", "multiwall", "--radius", "inf"], "--radio multiwall needs a radius of 1..20 cells"),
    (["--radio", "multiwall:n=x"], "'x' is not a number"),
    (["--radio", "los", "--replay", "authors", "--seeds", "1"], "their radio is the disc"),
])
def test_bad_radio_is_one_line_and_status_2(args, message, capsys):
    assert main(["mass", "--steps", "10", "--seeds", "1", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_mass_json_names_the_radio_and_its_losses(capsys):
    assert main(["mass", "--env", "E1", "--steps", "300", "--seeds", "2", "--radio", "multiwall", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["radio"] == str(RadioModel.parse("multiwall", 6)) and len(s["dropped"]["radio"]["per_seed"]) == 2
    assert main(["mass", "--env", "E1", "--steps", "300", "--seeds", "1", "--radio", "los"]) == 0
    assert "radio         los: " in capsys.readouterr().out


def test_bench_times_each_radio_model_in_turn_against_the_first(capsys):
    assert main(["bench", "--env", "E1", "--robots", "3", "--radius", "6", "--steps", "200",
                 "--radio", "disc,los,multiwall:shadow=4", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    rows = {r["radio"]: r for r in rep["rows"]}
    assert list(rows) == ["disc", "los", "multiwall:n=2,wall=6.9,shadow=4"] and rows["disc"]["ratio_to_first"] == 1.0
    assert all(r["ns_per_robot_step"] > 0 for r in rows.values()) and rows["disc"]["radio_lost_per_robot_step"] == 0
    assert rows["los"]["radio_lost_per_robot_step"] > 0 and "rounds=5" in rep["config"]
    assert rows["disc"]["ns_per_verdict"] is None and rows["los"]["ns_per_verdict"] > 0
