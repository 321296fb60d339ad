"""Cross-engine fidelity (issue 11 item 2): on a perfect network, swarm runs of E1/3/552/r_t 6 and
E1/3/222/r_t 0 to 10,000 FSM steps per robot, over 10 seeds each, land within 3.5 standard errors
of the mass engine's mean over 100 seeds run under the swarm's physical rule (``--exclusive-cells``:
discs cannot share or swap cells); each SE from the spread of its own seeds, combined.
The robots think for no time (``Budget.think`` 0): a target goes out as the robot decides, as a
claim does in the model; the swarm's default think time is measured apart (README).
About 20 swarm runs of ~1-3 min each (speed-up 300; longer on a loaded machine)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from pherocom.tools import study_fidelity as fid


@pytest.mark.slow
@pytest.mark.study  # 20-40 min: `make test-study`, not in CI's `make test-slow`
@pytest.mark.parametrize("case", fid.CASES, ids=lambda c: c.slug)
def test_swarm_lands_within_3_5_se_of_the_mass_engine(tmp_path, case):
    from pherocom.deploy.swarm_cmd import run_swarm_quietly

    b = fid.MODES["full"]
    assert b.steps == 10_000 and len(b.swarm_seeds) >= 10 and len(b.mass_seeds) >= 100
    row = fid.compare(case, b, tmp_path, run_swarm_quietly, log=lambda m: None)
    print(fid.HEADER, row.line() if row else "no run", sep="\n")  # pytest -rP shows the row of a pass too
    assert row is not None and row.swarm["n"] == len(b.swarm_seeds), "a swarm run did not reach its step budget"
    assert row.mass["n"] == len(b.mass_seeds) and row.swarm["se"] > 0 and row.mass["se"] > 0
    # like for like: the lockstep engine under the swarm's physical rule (no two robots on one cell);
    # against the paper's rule the table reports z as well (222/r_t 0 sits near -3.6 there, README)
    assert row.mass_x is not None and row.mass_x["n"] == len(b.mass_seeds)
    assert row.ok() and abs(row.z_x) <= fid.Z_MAX, row.line()


@pytest.mark.parametrize("flags", [(), ("--exclusive-cells",)], ids=["paper's rule", "exclusive cells"])
def test_the_mass_column_is_what_pherocom_mass_reports(flags):
    """The table's mass side, seed by seed, is the ``metrics`` block ``pherocom mass --json`` prints
    for the same setup (the block a swarm's summary.json carries too)."""
    b = fid.Budget(300, (), (1, 2))
    p = subprocess.run([sys.executable, "-m", "pherocom", "mass", "--env", "E1", "--robots", "3", "--strategies",
                        "552", "--radius", "6", "--steps", "300", "--seeds", "2", "--json", *flags],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    want = json.loads(p.stdout)["metrics"]["task_points"]["per_seed"]
    assert fid.mass_values(fid.CASES[0], b, exclusive=bool(flags)) == want and len(want) == 2
