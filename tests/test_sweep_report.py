"""``pherocom reproduce`` end to end in its tiny test mode: REPORT.md and non-blank figures."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from pherocom.deploy.cli import main
from pherocom.tools.store import ResultStore


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    assert main(["reproduce", "--tiny", "--out", str(out), "--trails", "mass", "--no-progress"]) == 0
    return out


def test_report_and_every_figure(report_dir):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg

    text = (report_dir / "REPORT.md").read_text()
    for heading in ("## Summary", "figure 6", "reaches IACA-DI", "figure 7", "figure 8", "figure 9", "figure 10",
                    "figures 11-14", "## Where our numbers differ from the paper"):
        assert heading in text, heading
    linked = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", text)
    pngs = sorted(p.relative_to(report_dir).as_posix() for p in (report_dir / "figures").glob("*.png"))
    assert sorted(set(linked)) == pngs  # every figure is in the report, every link exists
    names = " ".join(pngs)
    for fig in ("fig06_task_points_E1_3", "fig06_task_points_E4_12", "fig06_task_points_E4_36", "fig07_communication",
                "fig08_bytes_per_message", "fig09_heatmaps_E4_12", "fig10_cellsteps_E4_12", "fig11_trails_E3x2",
                "fig12_", "fig13_", "fig14_"):
        assert fig in names, fig
    for rel in pngs:
        img = mpimg.imread(report_dir / rel)
        rgb = (img[..., :3].reshape(-1, 3) * 255).astype(np.uint32)
        assert img.std() > 0.01, rel
        colours = np.unique((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2])
        assert colours.size > 8, f"{rel} is (nearly) one colour"
    assert "Problems while drawing" not in text
    # the summary table has one row per configuration, with the paper's reading
    table = [ln for ln in text.split("## Summary")[1].split("##")[0].splitlines() if ln.startswith("| E")]
    assert [ln.split("|")[1].strip() for ln in table] == ["E1/3/222", "E1/3/552", "E1x2/3/552", "E4/12/552", "E4/36/552"]
    from pherocom.tools.paper import PAPER_READING

    for ln in table:  # the last column is the radius the paper reads off its chart for that configuration
        env, robots, _ = ln.split("|")[1].strip().split("/")
        assert ln.rstrip(" |").split("|")[-1].strip() == str(PAPER_READING[(env, int(robots))]), ln
    summary = json.loads((report_dir / "summary.json").read_text())
    assert len(summary["groups"]) == 5


def test_reproduce_again_runs_nothing_and_redraws(report_dir, capsys):
    with ResultStore(report_dir / "results.sqlite") as s:
        before = s.count()
    assert main(["reproduce", "--tiny", "--out", str(report_dir), "--trails", "mass", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "0 to run" in err and "ran 0 runs" in err
    with ResultStore(report_dir / "results.sqlite") as s:
        assert s.count() == before
        assert s.sessions()[-1]["executed"] == 0
    assert (report_dir / "REPORT.md").stat().st_size > 1000


def test_plan_prints_the_estimates_and_runs_or_creates_nothing(tmp_path, report_dir, capsys):
    out = tmp_path / "new"
    assert main(["reproduce", "--tiny", "--plan", "--out", str(out), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "0 already stored" in err and "degradation" in err and "in all about" in err, err
    teams = re.search(r"time by team: (.*); nothing was run", err).group(1)
    assert {"E1/3", "E1x2/3", "E4/12", "E4/36"} <= {t.split()[0] for t in teams.split(", ")}, teams
    assert not out.exists()  # a plan makes no folder and no store
    with ResultStore(report_dir / "results.sqlite") as s:
        before, sessions = s.count(), len(s.sessions())
    assert main(["reproduce", "--tiny", "--plan", "--out", str(report_dir), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "0 to run" in err and "time by team: nothing to run" in err, err
    with ResultStore(report_dir / "results.sqlite") as s:
        assert (s.count(), len(s.sessions())) == (before, sessions)


def test_plan_and_report_only_together_are_a_usage_error(tmp_path, capsys):
    assert main(["reproduce", "--tiny", "--plan", "--report-only", "--out", str(tmp_path)]) == 2
    assert "--plan and --report-only" in capsys.readouterr().err


def test_paper_numbers_appear_next_to_ours_with_paper_steps(tmp_path):
    """With the paper's steps (E1 only, 2 seeds), the tables carry the paper's numbers and differences."""
    from pherocom.tools.report import Group, Plan, write_report
    from pherocom.tools.sweep import run_sweep

    plan = Plan("tiny", [Group("E1", 3, "552", ("0", "6", "iaca"), (1, 2))], trail_codes=("222",), trail_steps=200)
    with ResultStore(tmp_path / "results.sqlite") as store:
        out = run_sweep(plan.setups, (), store, seeds_for=plan.seeds_for, progress=False)
        assert out.complete and out.executed == 6
        path = write_report(plan, store, tmp_path, trails="mass", log=lambda m: None)
    text = path.read_text()
    from pherocom.world.reference import lookup

    row = next(ln for ln in text.splitlines() if ln.startswith("| E1/3/552 |"))
    iaca, r6 = lookup("E1", 3, "552", None, iaca=True), lookup("E1", 3, "552", 6)
    assert f"{iaca.task_points_mean:.2f}" in row  # the paper's IACA-DI for E1/3/552
    # per-radius table: the paper's r_t = 6 mean with its standard error, beside our 2 seeds
    assert "| 6 | 2 |" in text and f"{r6.task_points_mean:.2f} ± {r6.task_points_se:.2f}" in text
    assert "reach: ours" in text
