"""The plan line's bytes and radio sections priced from the ViBIT rules' cost measured now
(tools/report/rule_timing.py) instead of constants measured once."""

from __future__ import annotations

import pytest
from pherocom.tools import study_bytes as sb
from pherocom.tools import study_radio as sr
from pherocom.tools.report import rule_timing as rc


@pytest.mark.parametrize("mode", ["quick", "full"])
def test_measured_costs_price_the_sections_as_the_constants_do(mode):
    """A cost table holding a section's constants gives the constants' estimate (less the compile
    the measurement already paid); doubling every cost doubles it: the sections read every pair."""
    quick, seeds = mode == "quick", 2 if mode == "quick" else 30
    radio = {(v, r): sr.ROBOT_STEP_S[v] for v, r in rc.PAIRS if v in sr.RULES}
    assert sr.estimate_seconds(mode, cost=radio) == pytest.approx(sr.estimate_seconds(mode))
    double = {k: 2 * v for k, v in radio.items()}
    assert sr.estimate_seconds(mode, cost=double) == pytest.approx(2 * sr.estimate_seconds(mode))
    table = {(v, r): s for v, s in sb._ROBOT_STEP_S.items() for r in ("disc", sb.LOSSY)}
    plain = sb.estimate_seconds(quick, seeds) - (0.0 if sb._kernels_cached() else sb._COMPILE_S)
    assert sb.estimate_seconds(quick, seeds, cost=table) == pytest.approx(plain)
    double = {k: 2 * v for k, v in table.items()}
    assert sb.estimate_seconds(quick, seeds, cost=double) == pytest.approx(2 * plain)


def test_rule_costs_are_the_slope_between_two_lengths(monkeypatch):
    """Each pair is a long and a short timed run of its own config: the difference per robot-step
    (a run's set-up cancels), with the sweep's calibration bias, on the sweep's threads."""
    seen = []
    short, long = rc.CAL_STEPS
    monkeypatch.setattr(rc, "run_one", lambda cfg, seed: None)
    monkeypatch.setattr(rc, "timed_run", lambda cfg, workers: seen.append((cfg, workers)) or 0.1 + cfg.n_steps * 1e-5)
    out = rc.rule_costs(2)
    assert set(out) == set(rc.PAIRS) == {(c.vibit.variant, sb.LOSSY if c.frame_loss else c.radio.split(":")[0])
                                         for c, _ in seen}
    assert all(w == 2 for _, w in seen) and sorted({c.n_steps for c, _ in seen}) == [short, long]
    assert all(v == pytest.approx(rc.CALIBRATION_BIAS * 1e-5 / 12) for v in out.values())
