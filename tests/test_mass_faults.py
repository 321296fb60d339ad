"""Faults in the lockstep engine (world/faults.py): loss, Gilbert-Elliott, latency, fail, join.

What a user relies on: no faults (or faults that cannot bite) is the default run bit for bit; a
message is lost at the configured rate, once per receiver; total loss is a team that never hears
anybody; failed and joining robots take exactly the turns they should; a seed reproduces a run.
"""

import hashlib
import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from pherocom.agent.radius import Radius
from pherocom.world import faults, lockstep
from pherocom.world.mass_run import lockstep_setup
from pherocom.world.mass import MassConfig, run_one

BASE = MassConfig.of(env="E1", robots=3, strategies="552", radius=6, steps=3000)


def _with(cfg: MassConfig, **scenario) -> MassConfig:
    return replace(cfg, scenario=replace(cfg.scenario, **scenario))


def _digest(r) -> str:
    h = hashlib.sha256()
    for a in (r.tp_steps, r.cellsteps, r.heatmaps, r.aggregations, r.cells_received, r.disseminations):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("loss", ["0", "", "ge:0.3,0.3,0,0"])
def test_loss_that_cannot_bite_is_the_default_run_bit_for_bit(loss):
    """'0' and '' switch faults off; a Gilbert-Elliott spec with no loss in either state runs the lossy
    path (every draw made, the chains stepped) and must still lose nothing and change nothing."""
    cfg = replace(BASE, loss=loss)
    r, d = run_one(cfg, 3), run_one(BASE, 3)
    assert _digest(r) == _digest(d)
    assert (r.lost is None) == (loss in ("0", "")) and (r.lost is None or r.lost.sum() == 0)


def test_total_loss_is_a_team_that_hears_nobody():
    """Loss 1: no aggregation at all; the run is then the r_t = 0 run step for step (the model's
    generator is untouched by the loss draws)."""
    r = run_one(replace(BASE, loss="1"), 5)
    deaf = run_one(_with(BASE, radius=Radius(0)), 5)
    assert r.aggregations.sum() == 0 and r.lost.sum() > 1000
    assert r.task_points == deaf.task_points and np.array_equal(r.cellsteps, deaf.cellsteps)
    assert np.array_equal(r.heatmaps, deaf.heatmaps)


def test_bernoulli_loss_drops_its_share_of_the_draws():
    """Each in-range fresh message meets one draw per receiver: lost / (lost + accepted) ~ p."""
    r = run_one(replace(_with(BASE, radius=Radius.UNLIMITED), loss="0.3", steps=4000), 2)
    lost, got = int(r.lost.sum()), int(r.aggregations.sum())
    n = lost + got
    assert n > 10_000
    assert abs(lost / n - 0.3) <= 4 * math.sqrt(0.3 * 0.7 / n), (lost, n)


def test_gilbert_elliott_loss_has_its_mean_and_its_bursts():
    """ge:0.1,0.3 loses 25 % of the draws (the stationary share of the bad state). Successive draws of
    a link are correlated (lag-one correlation rho = 1 - p_gb - p_bg = 0.6): the tolerance carries the
    chain's variance inflation (1 + rho) / (1 - rho) = 4. Runs of losses on one link last 1 / p_bg."""
    r = run_one(replace(_with(BASE, radius=Radius.UNLIMITED), loss="ge:0.1,0.3", steps=4000), 2)
    lost, got = int(r.lost.sum()), int(r.aggregations.sum())
    n = lost + got
    assert abs(lost / n - 0.25) <= 4 * math.sqrt(0.25 * 0.75 * 4 / n), (lost, n)
    # one link's chain, draw by draw
    fx = faults.new_faults("ge:0.1,0.3", 0, np.full(2, 10), np.zeros(2, np.int64), 10, 7, 6, (20, 30))
    seq = np.array([faults.lost(fx, 0, 1, c) for c in range(1, 20001)])
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, seq.astype(int), 0])))[::2]  # lengths of loss runs
    assert abs(seq.mean() - 0.25) <= 4 * math.sqrt(0.25 * 0.75 * 4 / seq.size)
    # run lengths are geometric with mean 1/0.3 and sd sqrt(0.7)/0.3
    assert abs(runs.mean() - 1 / 0.3) <= 4 * (math.sqrt(0.7) / 0.3) / math.sqrt(runs.size), runs.mean()
    assert fx.lost[0] == seq.sum()


def test_loss_draws_do_not_depend_on_the_order_senders_are_visited_in():
    """The bucket grid visits senders in another order than the scan: with loss the run is the same."""
    cfg = MassConfig.of(env="E4", robots=70, strategies="552", radius=3, steps=300, loss="ge:0.2,0.3,0.1,0.9")
    out = []
    for bucket in (0, 2):
        st, _, _, args = lockstep_setup(cfg, 9, np.zeros((0, cfg.n_robots, 2), np.int16), bucket=bucket)
        lockstep.advance(*args(cfg.n_steps))
        out.append((st.S.copy(), st.aggs.copy(), st.fx.lost.copy(), st.cellsteps.copy()))
    assert out[0][1].sum() > 0 and out[0][2].sum() > 0
    for a, b in zip(*out):
        assert np.array_equal(a, b)


def test_the_same_seed_gives_the_same_faulty_run():
    cfg = replace(BASE, loss="ge:0.05,0.2", latency=2, fail=((1, 1000),), join=((1, 500),))
    a, b = run_one(cfg, 11), run_one(cfg, 11)
    assert _digest(a) == _digest(b) and np.array_equal(a.lost, b.lost)
    assert _digest(run_one(cfg, 12)) != _digest(a)


def test_failed_and_joining_robots_take_exactly_their_turns():
    """3 robots, 1 fails at 1200, 2 join at 2000 (of 3000 steps): every turn leaves a cellstep and a
    dissemination; the failed robot is the highest id present, the joiners are ids 3 and 4."""
    cfg = replace(BASE, fail=((1, 1200),), join=((2, 2000),))
    r = run_one(cfg, 4)
    assert cfg.n_robots == 5 and cfg.n_start == 3
    assert r.disseminations.tolist() == [3000, 3000, 1200, 1000, 1000]
    assert r.cellsteps.sum() == 3000 * 2 + 1200 + 2 * 1000
    # a joiner's map holds nothing before it joins: none of its cells is above the floor at the start
    starts = cfg.start_cells
    assert len(set(starts)) == 5  # joiners start on cells nobody started on
    # the failed robot's message leaves the channel: nobody aggregates from it after it stopped
    cfg2 = replace(_with(BASE, radius=Radius.UNLIMITED, robots=2), fail=((1, 10),), steps=400)
    r2 = run_one(cfg2, 1)
    assert r2.aggregations[1] <= 10 and r2.aggregations[0] <= 10


def test_robots_failing_at_the_start_of_a_joiners_step():
    """A robot can fail after it joined (the highest ids present are the joiners)."""
    cfg = replace(BASE, join=((1, 100),), fail=((1, 200),))
    fail_at, join_at = cfg.fault_schedule()
    assert fail_at.tolist() == [3000, 3000, 3000, 200] and join_at.tolist() == [0, 0, 0, 100]
    assert run_one(cfg, 1).disseminations.tolist() == [3000, 3000, 3000, 100]


def test_latency_holds_every_message_back_by_its_steps():
    """Deterministic robots (222) draw nothing but the turn order, so the orders, and with unlimited
    range which message each turn accepts, do not depend on what the maps hold. With latency L the
    accept pattern is the same from step L on (messages exist only from then): the run accepts
    what the run without latency accepts after its first L steps, give or take one step."""
    cfg = replace(_with(BASE, robots=4, strategies="222", radius=Radius.UNLIMITED), steps=600)
    a0 = run_one(cfg, 1).aggregations
    for lat in (1, 5):
        a = run_one(replace(cfg, latency=lat), 1).aggregations
        first = run_one(replace(cfg, steps=lat), 1).aggregations
        first1 = run_one(replace(cfg, steps=lat + 1), 1).aggregations
        assert np.all(a0 - first1 <= a) and np.all(a <= a0 - first), (lat, a, a0, first, first1)


def test_latency_changes_what_is_merged():
    r0 = run_one(_with(BASE, radius=Radius.UNLIMITED), 1)
    r3 = run_one(replace(_with(BASE, radius=Radius.UNLIMITED), latency=3), 1)
    assert _digest(r0) != _digest(r3) and r3.aggregations.sum() > 0.9 * r0.aggregations.sum()


def test_config_json_round_trip_and_summary():
    cfg = replace(BASE, loss="ge:0.01,0.1", latency=1, fail=((1, 50),), join=((1, 20),), seeds=(1, 2))
    assert MassConfig.from_json(json.loads(json.dumps(cfg.to_json()))) == cfg
    assert MassConfig.from_json(BASE.to_json()) == BASE


def _mass(*args):
    return subprocess.run([sys.executable, "-m", "pherocom", "mass", "--env", "E1", "--steps", "200", "--seeds", "1",
                           "--json", *args], capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize("args,needle", [
    (["--loss", "1.5"], "loss probability must be in [0, 1]"),
    (["--loss", "ge:0.1"], "Gilbert-Elliott"),
    (["--fail", "x@3"], "--fail 'x@3'"),
    (["--fail", "4@100"], "only 3 robots are present"),
    (["--join", "1@200"], "would never happen"),
    (["--latency", "-1"], "latency must be"),
])
def test_bad_fault_input_is_one_line_and_exit_2(args, needle):
    r = _mass(*args)
    assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_mass_command_runs_and_reports_faults():
    r = _mass("--loss", "0.5", "--fail", "1@100", "--join", "1@50")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["faults"]["fail"] == [[1, 100]] and s["faults"]["loss"] == "0.5" and s["lost"]["mean"] > 0
    assert s["robots"] == 4 and s["robot_steps"] == 200 * 2 + 100 + 150


def test_sweep_makes_one_setup_per_loss_level(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pherocom", "sweep", "--env", "E1", "--radii", "6", "--seeds", "2",
                        "--steps", "300", "--loss", "0,0.5", "--loss", "ge:0.1,0.3", "--fail", "1@150",
                        "--store", str(tmp_path / "s.sqlite"), "--json", "--no-progress"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    st = json.loads(r.stdout)["setups"]
    assert sorted(st) == ["E1_3_552_r6_T300_fail1@150", "E1_3_552_r6_T300_loss0.5_fail1@150",
                          "E1_3_552_r6_T300_lossge:0.1,0.3,0,1_fail1@150"]
    assert all(v["n"] == 2 for v in st.values())


def test_degradation_compares_swarm_and_mass_at_equal_work(tmp_path):
    """The swarm points: task-points a swarm had when its robots had taken S steps each on average
    (task_points.csv), against the mass runs' task-points at step S (their stored tp_steps); S is the
    least work of any swarm run, in hundreds."""
    from pherocom.tools import study_degradation as sd
    from pherocom.tools.store import ResultStore
    from pherocom.world import rundir

    dirs = {}
    for loss, work, tps in (("0", 3 * 1250, [900, 2400, 3600, 3900]), ("0.5", 3 * 2000, [1500, 3000, 6000])):
        d = sd._swarm_dir(tmp_path, loss, 1)
        d.mkdir(parents=True)
        (d / rundir.SUMMARY).write_text(json.dumps({"robot_steps": work}))
        rows = ["sim_time,robot_steps,task_points", "0.0,0,0"] + [f"{k}.0,{k},{i + 1}" for i, k in enumerate(tps)]
        (d / rundir.TASK_POINTS_CSV).write_text("\n".join(rows) + "\n")
        dirs[loss] = [d]
    with ResultStore(tmp_path / "r.sqlite") as store:
        for loss, key in (("0", "E1_3_552_r6"), ("0.5", "E1_3_552_r6_loss0.5")):
            for seed, steps in ((1, [100, 1150, 1300]), (2, [500, 900, 1000])):
                store.add_run(key, {"env": "E1", "robots": 3, "strategies": "552", "radius": "6", "steps": 10000,
                                    "beta": 0.005}, seed, len(steps), [0] * 3, [0] * 3, [0] * 3, 0.1,
                              arrays={"tp_steps": np.array(steps)})
        points = sd.swarm_points(store, dirs)
    assert [p.steps for p in points] == [1200, 1200]  # 3750 robot-steps // 3 = 1250 -> 1200 per robot
    assert [p.swarm_mean for p in points] == [3.0, 2.0]  # task-points scored by 3600 robot-steps
    assert [p.mass_mean for p in points] == [2.5, 2.5] and points[0].mass_runs == 2
