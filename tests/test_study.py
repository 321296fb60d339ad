"""The study sections' data: coverage homogeneity stored per run (and a store from before it), the
ranking by the combined metric, the cross-engine z, and the plan's estimate per section."""

from __future__ import annotations

import json
import math
import sqlite3

import numpy as np
import pytest

from pherocom.tools import study_fidelity as fid
from pherocom.tools.report import make_plan, section_estimates
from pherocom.tools.store import ResultStore
from pherocom.tools.study_homogeneity import homogeneity, rank
from pherocom.tools.sweep import make_setup, run_sweep
from pherocom.world.maps import load_env
from pherocom.world.mass import run_one

OLD_SCHEMA = """
CREATE TABLE meta (name TEXT PRIMARY KEY, value TEXT);
INSERT INTO meta VALUES ('schema', '1');
CREATE TABLE setups (key TEXT PRIMARY KEY, env TEXT, robots INTEGER, strategies TEXT, radius TEXT,
    steps INTEGER, beta REAL);
CREATE TABLE runs (key TEXT NOT NULL REFERENCES setups(key), seed INTEGER NOT NULL,
    task_points INTEGER NOT NULL, aggregations INTEGER, cells_received INTEGER,
    disseminations INTEGER, wall_seconds REAL, per_robot TEXT, finished_at REAL,
    session INTEGER, PRIMARY KEY (key, seed));
INSERT INTO setups VALUES ('E1_3_552_r6', 'E1', 3, '552', '6', 10000, 0.005);
INSERT INTO runs VALUES ('E1_3_552_r6', 1, 77, 1, 2, 3, 0.1, '{}', 0, NULL);
"""


def test_a_store_from_before_homogeneity_keeps_its_runs_and_gains_the_column(tmp_path):
    path = tmp_path / "old.sqlite"
    db = sqlite3.connect(path)
    db.executescript(OLD_SCHEMA)
    db.commit()
    db.close()
    with ResultStore(path) as s:
        (old,) = list(s.runs("E1_3_552_r6"))
        assert old["task_points"] == 77 and old["homogeneity"] is None
        setup = {"env": "E1", "robots": 3, "strategies": "552", "radius": "6", "steps": 10000, "beta": 0.005}
        assert s.add_run("E1_3_552_r6", setup, 2, 80, [1], [1], [1], 0.1, homogeneity=0.61)
        assert [r["homogeneity"] for r in s.runs("E1_3_552_r6")] == [None, 0.61]
    with ResultStore(path) as s:  # opening again changes nothing
        assert s.count() == 2


def test_the_sweep_stores_each_runs_homogeneity_and_the_ranking_reads_it(tmp_path):
    setups = [make_setup("E1", 3, code, r, steps=400) for code in ("222", "552") for r in ("0", "6")]
    with ResultStore(tmp_path / "r.sqlite") as store:
        run_sweep(setups, (1, 2), store, workers=2, progress=False)
        free = load_env("E1").free
        for s in setups:
            for r in store.runs(s.key):
                want = homogeneity(run_one(s.config(), r["seed"]).cellsteps, free)
                assert r["homogeneity"] == pytest.approx(want) and 0 < want < 1
        ranked = rank(store, [s.key for s in setups])
    (lst,) = ranked.values()
    assert len(lst) == 4 and max(r.tp_norm for r in lst) == 1.0
    assert [r.combined for r in lst] == sorted((r.combined for r in lst), reverse=True)
    for r in lst:
        assert r.combined == pytest.approx(2 * r.homogeneity * r.tp_norm / (r.homogeneity + r.tp_norm))


def test_the_cross_engine_z_combines_both_standard_errors():
    row = fid.Row(fid.CASES[0], 100, {"n": 100, "mean": 10.0, "sd": 3.0, "se": 0.3},
                  {"n": 10, "mean": 11.0, "sd": 1.2649, "se": 0.4}, 0.0, 300.0)
    assert row.z == pytest.approx(1.0 / math.hypot(0.3, 0.4)) and row.ok()
    far = fid.Row(fid.CASES[0], 100, row.mass, {**row.swarm, "mean": 13.0}, 0.0, 300.0)
    assert far.z == pytest.approx(6.0) and not far.ok()
    # with the exclusive-cells mass mean the check is against it; z against the paper's rule stays reported
    near_x = fid.Row(fid.CASES[0], 100, row.mass, far.swarm, 0.0, 300.0, 0.0, {**row.mass, "mean": 12.8})
    assert near_x.ok() and near_x.z == pytest.approx(6.0) and near_x.z_x == pytest.approx(0.2 / 0.5)
    assert not fid.Row(fid.CASES[0], 100, far.mass, row.swarm, 0.0, 300.0, 0.0, {**row.mass, "mean": 13.0}).ok()


def test_budget_task_points_only_when_every_robot_made_its_steps():
    per = [{"steps": 50}] * 3
    s = {"robots_total": 3, "task_points": 9, "per_robot": per,
         "steps_budget": {"steps": 50, "robots_reached": 3, "task_points_at_last": 9}}
    assert fid.budget_task_points(s, 50) == 9
    assert fid.budget_task_points(s, 60) is None  # another budget
    short = {**s, "per_robot": [{"steps": 50}, {"steps": 50}, {"steps": 49}],
             "steps_budget": {**s["steps_budget"], "robots_reached": 2}}
    assert fid.budget_task_points(short, 50) is None


def test_the_plan_line_names_every_section_and_sums_them(tmp_path):
    plan = make_plan("quick")
    parts = dict(section_estimates(plan, "auto", tmp_path, swarm=True))
    assert set(parts) >= {"figures", "E3x2 trails", "swarm vs mass", "team sizes", "homogeneity"}
    b = plan.fidelity
    assert parts["swarm vs mass"] == pytest.approx(2.0 + 2 * len(b.swarm_seeds) * fid.swarm_seconds(b))
    no_swarm = dict(section_estimates(plan, "mass", tmp_path, swarm=False))
    assert no_swarm["swarm vs mass"] < parts["swarm vs mass"] and no_swarm["E3x2 trails"] < parts["E3x2 trails"]
    # the sections' mass runs are in the plan, so the sweep's estimate covers them
    keys = {s.key for s in plan.setups}
    assert {c.mass_setup(b.steps).key for c in fid.CASES} <= keys and "E4_200_552_r9_T12000" in keys
    assert np.all([len(plan.seeds_for(s)) > 0 for s in plan.setups])


def test_a_finished_swarm_run_is_reused_only_at_the_same_think_time(tmp_path):
    case, b = fid.CASES[1], fid.Budget(50, (1,), (1, 2))
    summary = {"env": case.env, "strategies": case.code, "seed": 1, "radius": case.radius, "robots_total": 3,
               "task_points": 4, "per_robot": [{"steps": 50}] * 3,
               "steps_budget": {"steps": 50, "robots_reached": 3, "task_points_at_last": 4}}
    for think in (0.0, 0.05):
        d = fid.run_dir(tmp_path, case, 1, fid.Budget(50, (1,), (1, 2), think=think))
        d.mkdir()
        (d / "summary.json").write_text(json.dumps(summary))
        (d / "config.json").write_text(json.dumps({"think": 0.05}))  # both say 0.05: only one folder matches
    assert fid.run_dir(tmp_path, case, 1, b).name == "swarm_E1_3_222_r0_T50_s1"
    assert fid._cached(fid.run_dir(tmp_path, case, 1, b), case, 1, b) is None  # a 0.05 run is no think-0 run
    slow = fid.Budget(50, (1,), (1, 2), think=0.05)
    assert fid._cached(fid.run_dir(tmp_path, case, 1, slow), case, 1, slow)["task_points"] == 4
    assert fid.estimate_seconds(b, tmp_path, (case,)) > fid.estimate_seconds(slow, tmp_path, (case,))
