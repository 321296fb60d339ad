"""``pherocom sweep``: setups, the store, CSV export in the paper's layout, bad input."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys

import pytest

from pherocom.deploy.cli import main
from pherocom.tools import sweep as sw
from pherocom.tools.progress import Progress
from pherocom.tools.report import make_plan, reach_radius
from pherocom.tools.store import ResultStore
from pherocom.world import reference


def test_radius_lists_and_keys():
    assert sw.parse_radii("0-20,inf") == [str(r) for r in range(21)] + ["inf"]
    assert sw.parse_radii("6,2,6", iaca=True) == ["2", "6", "iaca"]
    assert sw.make_setup("E1", None, "552", "6").key == "E1_3_552_r6"
    assert sw.make_setup("E4", None, "552", "inf").key == "E4_12_552_rinf"
    assert sw.make_setup("E1x2", 3, "222", "iaca", beta=0.01).key == "E1x2_3_222_iaca_b0.01"
    assert len(sw.grid(["E1", "E1x2"], [3], ["552", "222"], ["0", "6", "iaca"])) == 12


def test_sweep_stores_every_run_and_exports_paper_layout(tmp_path, capsys):
    store = tmp_path / "s.sqlite"
    wide, long_ = tmp_path / "wide.csv", tmp_path / "long.csv"
    args = ["sweep", "--env", "E1", "--strategies", "552,222", "--radii", "0,6", "--iaca", "--seeds", "3",
            "--store", str(store), "--csv", str(wide), "--long-csv", str(long_), "--no-progress", "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["outcome"]["executed"] == 18 and out["outcome"]["complete"]
    keys = ["E1_3_552_r0", "E1_3_552_r6", "E1_3_552_iaca", "E1_3_222_r0", "E1_3_222_r6", "E1_3_222_iaca"]
    rows = list(csv.reader(wide.open()))
    assert rows[0] == ["seed", *keys]  # one column per setup
    assert [r[0] for r in rows[1:]] == ["1", "2", "3"]  # one row per seed
    assert all(len(r) == 7 and all(v.isdigit() for v in r) for r in rows[1:])
    lng = list(csv.DictReader(long_.open()))
    assert len(lng) == 18
    by = {(r["key"], r["seed"]): int(r["task_points"]) for r in lng}
    for r in rows[1:]:
        for k, v in zip(keys, r[1:]):
            assert by[(k, r[0])] == int(v)
    assert out["setups"]["E1_3_552_r6"]["n"] == 3
    assert {r["radius"] for r in lng} == {"0", "6", "iaca"}
    # IACA-DI runs have no aggregations; r_t = 6 runs have some
    assert all(int(r["aggregations"]) == 0 for r in lng if r["radius"] in ("0", "iaca"))
    assert all(int(r["aggregations"]) > 0 for r in lng if r["radius"] == "6")

    # same command again: nothing to run; export-only reproduces the file
    assert main(args[:-1]) == 0
    err = capsys.readouterr().err
    assert "ran 0 runs" in err and "(18 were already stored)" in err
    wide2 = tmp_path / "wide2.csv"
    assert main(["sweep", "--store", str(store), "--export-only", "--csv", str(wide2)]) == 0
    assert sorted(list(csv.reader(wide2.open()))[0]) == sorted(rows[0])
    with ResultStore(store) as s:
        assert s.count() == 18 and len(s.sessions()) == 2


@pytest.mark.slow  # 57 s from a fresh clone, most of it compiling the delta/frame-loss/byte-count kernels
def test_sweep_over_vibit_variants_counts_bytes(tmp_path, capsys):
    """--vibit full,delta x --frame-loss: one setup each, bytes per dissemination in the long CSV."""
    store, long_ = tmp_path / "s.sqlite", tmp_path / "long.csv"
    assert main(["sweep", "--env", "E1", "--radii", "6", "--seeds", "2", "--steps", "1500", "--vibit", "full,delta",
                 "--frame-loss", "0,0.3", "--delta-period", "20", "--store", str(store), "--long-csv", str(long_),
                 "--no-progress"]) == 0
    rows = list(csv.DictReader(long_.open()))
    keys = {r["key"] for r in rows}
    assert keys == {"E1_3_552_r6_T1500", "E1_3_552_r6_T1500_fl0.3", "E1_3_552_r6_T1500_delta_K20",
                    "E1_3_552_r6_T1500_delta_K20_fl0.3"}
    signed = {k: [float(r["bytes_per_dissemination"]) for r in rows if r["key"] == k] for k in keys}
    unsigned = {k: [float(r["bytes_per_dissemination_unsigned"]) for r in rows if r["key"] == k] for k in keys}
    assert all(len(v) == 2 for v in signed.values())
    assert all(abs(s - u - 65) < 0.01 for k in keys for s, u in zip(signed[k], unsigned[k]))  # 6 digits in the CSV
    assert max(signed["E1_3_552_r6_T1500_delta_K20"]) < min(signed["E1_3_552_r6_T1500"])  # delta sends less
    assert all(int(r["lost_receptions"]) > 0 for r in rows if r["key"].endswith("fl0.3"))


def test_steps_override_is_part_of_the_key(tmp_path, capsys):
    store = tmp_path / "s.sqlite"
    assert main(["sweep", "--env", "E4", "--radii", "3", "--seeds", "1-2", "--steps", "200", "--store", str(store),
                 "--csv", str(tmp_path / "w.csv"), "--no-progress"]) == 0
    assert list(csv.reader((tmp_path / "w.csv").open()))[0] == ["seed", "E4_12_552_r3_T200"]


def test_sweep_over_radio_models_keeps_the_discs_keys(tmp_path, capsys):
    """--radio is an axis: one setup per model; the disc's key is the one stores always had (an old
    store resumes), the others add their tag; each run stores the frames its radio lost."""
    store = tmp_path / "s.sqlite"
    assert main(["sweep", "--env", "E1", "--radii", "6", "--seeds", "2", "--steps", "300", "--store", str(store),
                 "--radio", "disc,los,multiwall:shadow=4", "--no-progress"]) == 0
    assert "6 to run" in capsys.readouterr().err
    keys = ["E1_3_552_r6_T300", "E1_3_552_r6_T300_los", "E1_3_552_r6_T300_multiwall-shadow4"]
    with ResultStore(store) as st:
        assert sorted(s["key"] for s in st.setups()) == sorted(keys)
        lost = {k: [r["per_robot"].get("dropped_radio") for r in st.runs(k)] for k in keys}
    assert lost[keys[0]] == [None, None] and all(v > 0 for k in keys[1:] for v in lost[k])
    assert main(["sweep", "--env", "E1", "--radii", "6", "--seeds", "2", "--steps", "300", "--store", str(store),
                 "--no-progress"]) == 0
    assert "(2 were already stored)" in capsys.readouterr().err


BAD = [
    (["--env", "E9"], "unknown environment"),
    (["--env", "E1", "--robots", "1000", "--dry-run"], "E1 has 443 free cells, fewer than 1000 robots"),
    (["--env", "E1", "--seeds", "99999999999999999999"], "a count must be in 1..1,000,000"),
    (["--env", "E1", "--csv", "/proc/zz/w.csv"], "--csv /proc/zz/w.csv: cannot make its folder"),
    (["--env", "E1", "--radii", "0-25"], "radius 25 out of range"),
    (["--env", "E1", "--radii", "x"], "radius 'x'"),
    (["--env", "E1", "--radii", "4-2"], "empty"),
    (["--env", "E1", "--strategies", "562"], "unknown digit"),
    (["--env", "E1", "--seeds", "0"], "seeds"),
    (["--env", "E1", "--robots", "0"], "robots must be >= 1"),
    (["--env", "E1", "--workers", "0"], "--workers"),
    (["--radii", "6"], "--env is required"),
    (["--env", "E1", "--vibit", "full,sparse"], "--vibit: 'sparse' is not a variant"),
    (["--env", "E1", "--vibit", "delta", "--qbits", "30"], "qbits must be in 8..24"),
    (["--env", "E1", "--frame-loss", "0.1,1.5"], "--frame-loss: each loss must be in [0, 1)"),
    (["--env", "E1", "--frame-loss", "x"], "--frame-loss: 'x' is not a list"),
    (["--env", "E1", "--vibit", "delta", "--delta-repeat", "0"], "delta_repeat >= 1"),
    (["--env", "E1", "--radio", "disc,wifi"], "radio model must be one of disc, los, multiwall, got 'wifi'"),
    (["--env", "E1", "--radii", "inf", "--radio", "multiwall"], "--radio multiwall needs a radius of 1..20 cells"),
]


@pytest.mark.parametrize("extra,msg", BAD, ids=[" ".join(b[0]) for b in BAD])
def test_bad_input_is_one_line_and_status_2(tmp_path, capsys, extra, msg):
    store = tmp_path / "bad.sqlite"
    assert main(["sweep", *extra, "--store", str(store)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pherocom sweep: error:") and msg in err[0], err
    assert not store.exists()  # nothing created for bad input


def test_bad_input_in_a_real_process_has_no_traceback(tmp_path):
    cmds = [["sweep", "--env", "E1", "--radii", "0-25", "--store", str(tmp_path / "x.sqlite")],
            ["reproduce", "--quick", "--seeds", "0", "--out", str(tmp_path / "r")]]
    for cmd in cmds:
        p = subprocess.run([sys.executable, "-m", "pherocom", *cmd], capture_output=True, text=True,
                           timeout=60)
        assert p.returncode == 2, p.stderr
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in p.stderr and "error:" in lines[0], p.stderr


def test_store_that_is_not_sqlite_is_a_usage_error(tmp_path, capsys):
    bad = tmp_path / "junk.sqlite"
    bad.write_text("this is not a database" * 100)
    assert main(["sweep", "--env", "E1", "--radii", "0", "--seeds", "1", "--store", str(bad)]) == 2
    assert "results store" in capsys.readouterr().err


def test_reach_radius_on_the_papers_data():
    def reach(env, robots, code):
        rows = {r.radius: r for r in reference.rows() if (r.env, r.robots, r.strategy_code) == (env, robots, code)}
        ia = rows.pop("iaca")
        return reach_radius({int(k): v.task_points_mean for k, v in rows.items()}, ia.task_points_mean,
                            ia.task_points_se)
    assert reach("E1", 3, "552") == 9
    assert reach("E4", 12, "552") == 14
    assert reach("E4", 12, "555") == 13
    assert reach("E4", 12, "222") is None  # never within one SE of IACA-DI's 163.4


def test_plans_and_estimates():
    q = make_plan("quick")
    assert {(g.env, g.robots) for g in q.groups} == {("E1", 3), ("E1x2", 3), ("E4", 12), ("E4", 36)}
    assert 5 * 60 < q.estimate(2) < 25 * 60  # fits the 30-minute budget on 2 cores, with margin
    f = make_plan("full")
    assert all(len(g.seeds) == 100 for g in f.groups) and f.estimate(2) > 3600
    ph, ia = q.map_setups()
    assert (ph.key, ia.key) == ("E4_12_552_r13", "E4_12_552_iaca")
    assert q.arrays_for(ph, 1) == ("cellsteps", "heatmaps") and q.arrays_for(ph, 2) == ("cellsteps",)
    assert not q.arrays_for(sw.make_setup("E1", 3, "222", "6"), 1)
    # the degradation section compares swarm and mass at equal work: its E1/3/552/r6 runs keep their tp_steps
    assert q.arrays_for(sw.make_setup("E1", 3, "552", "6"), 1) == ("tp_steps",)
    assert q.arrays_for(sw.make_setup("E1", 3, "552", "6", loss="0.5"), 3) == ("tp_steps",)
    assert sw.make_setup("E1", 3, "552", "6", loss="0.3") in q.setups


def test_progress_is_quiet_off_a_tty_and_draws_on_one(monkeypatch):
    quiet = io.StringIO()
    with Progress(4, "x", stream=quiet) as p:
        p.advance(4)
    assert quiet.getvalue() == ""
    loud = io.StringIO()
    with Progress(4, "sweep", stream=loud, enabled=True, min_interval=0) as p:
        p.advance()
        assert p.eta_seconds() is not None and p.eta_seconds() >= 0
        p.advance(3)
    text = loud.getvalue()
    assert "\r" in text and "sweep" in text and "4/4 runs" in text and text.endswith("\n")
    import pherocom.tools.progress as progress_mod

    clock = [1000.0]
    monkeypatch.setattr(progress_mod.time, "monotonic", lambda: clock[0])
    w = Progress(2, "w", stream=io.StringIO(), work_total=10.0)
    clock[0] += 90.0
    w.advance(1, work=9.0)  # 1 of 2 runs, but 90 % of the work, in 90 s: 10 s left, not 90
    assert w.eta_seconds() == pytest.approx(10.0)
    u = Progress(4, "u", stream=io.StringIO())
    clock[0] += 30.0
    u.advance(1)  # no work weights: by runs, 1 of 4 in 30 s
    assert u.eta_seconds() == pytest.approx(90.0)
