"""The radio study's section (tools/study_radio.py): the cache, the radius search, the rankings and
what the section writes, on rows made up here (no engine run; the real thing: ``study radio --tiny``,
slow)."""

from __future__ import annotations

import csv
import math

import pytest

from pherocom.deploy.cli import main
from pherocom.tools import study_radio as sr

SEARCH = sr.MODES["tiny"].search  # the headline radius + 2


def _rows(tp) -> list[dict]:
    """Rows for every point of the tiny budget (main points and the search's), task-points from ``tp``."""
    b = sr.MODES["tiny"]
    pts = sr.main_points() + [sr.Point(e, c, r, "full", rad) for e in sr.ENVS for c in sr.CODES
                              for r in sr.RADIOS[1:] for rad in SEARCH[e]]
    out = []
    for p in pts:
        for s in range(1, b.seeds[p.env] + 1):
            out.append({"env": p.env, "robots": 12 if p.env == "E4" else 3, "strategies": p.code, "radius": p.radius,
                        "steps": 300, "radio": p.radio, "vibit": p.rule, "seed": s,
                        "task_points": tp(p) + (s % 2), "aggregations": 100, "cells_received": 1000,
                        "bytes_per_dissemination": 150.5, "dropped_radio": 0 if p.radio == "disc" else 50})
    return out


def _write(path, rows) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, sr.FIELDS)
        w.writeheader()
        w.writerows(rows)


def _tp(p: sr.Point) -> float:
    """The disc: 552 > 555 > 222; los reverses the order at the headline radius (552 loses 10 there, the
    others gain) and is the disc's two cells further; multiwall loses 10 everywhere."""
    base = {"222": 20, "555": 30, "552": 40}[p.code]
    if p.radio == "los":
        return 70 - base if p.radius == sr.HEADLINE[p.env] else base
    return base - (10 if p.radio == "multiwall" else 0)


def test_the_section_ranks_searches_and_writes_from_cached_rows(tmp_path, monkeypatch):
    out = tmp_path / "radio"
    out.mkdir()
    _write(out / "radio_study.csv", _rows(_tp))
    monkeypatch.setattr(sr, "run_many", lambda *a, **k: pytest.fail("a cached point ran again"))
    md = "\n".join(sr.write_section(out, "tiny", progress=False))
    assert "| E1 | full | disc | 552 > 555 > 222 | +1.00 |" in md and "| E1 | full | los | 222 > 555 > 552 | -1.00 |" in md
    assert "| E2 | sync | multiwall | 552 > 555 > 222 | +1.00 | – |" in md
    assert "| E1 (6) | 222 | 6 | none up to 8 |" in md and "| E1 (6) | 552 | 8 | none up to 8 |" in md
    assert "| E4 (13) | 552 | 15 | none up to 15 |" in md
    assert "- **multiwall**: mean Kendall tau against the disc's order +1.00 over 8" in md
    assert "- **los**: mean Kendall tau against the disc's order -1.00 over 8" in md and "stays best in 0 of 8" in md
    assert "| E1 | 552 | los | full | 30.50 ± 0.50 | -10.00 | 100 | 150 | 33.3% |" in md
    pts = list(csv.DictReader((out / "radio_points.csv").open()))
    rec = {(r["env"], r["strategies"], r["radio"]): r["recovery_radius"] for r in pts
           if r["vibit"] == "full" and int(r["radius"]) == sr.HEADLINE[r["env"]]}
    assert (rec[("E3", "555", "los")], rec[("E3", "552", "los")], rec[("E3", "555", "multiwall")]) == ("6", "8", "none")
    assert rec[("E1", "555", "disc")] == ""
    assert (out / "radio_study.png").stat().st_size > 10_000
    assert "](radio/radio_study.png)" in md and "](radio/radio_points.csv)" in md  # links from the folder above


def test_recovery_is_within_two_standard_errors_and_tau_handles_ties():
    ref = {"tp": 100.0, "se": 3.0}  # two SE of the difference: 2 * hypot(3, 4) = 10
    assert sr.recovered({"tp": 90.0, "se": 4.0}, ref) and not sr.recovered({"tp": 89.9, "se": 4.0}, ref)
    assert sr.kendall_tau([1, 2, 3], [1, 3, 2]) == pytest.approx(1 / 3)
    assert math.isnan(sr.kendall_tau([1, 1, 1], [1, 2, 3]))


def test_a_csv_of_another_layout_is_kept_aside(tmp_path):
    path = tmp_path / "radio_study.csv"
    path.write_text("env,seed\nE1,1\n")
    runs = sr.Runs(path, sr.MODES["tiny"])
    assert runs.rows == [] and path.with_suffix(".before.csv").exists()
    assert runs.missing(sr.Point("E1", "552", "los", "full", 6)) == (1, 2)


def test_study_radio_is_a_command_with_one_line_errors(tmp_path, capsys):
    assert main(["study", "radio", "--tiny", "--workers", "0", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["pherocom study: error: --workers must be >= 1, got 0"], err


@pytest.mark.slow
def test_study_radio_tiny_runs_end_to_end(tmp_path):
    """The engine's runs (70 s of compiling the ViBIT kernels with a radio from a fresh clone)."""
    assert main(["study", "radio", "--tiny", "--out", str(tmp_path), "--no-progress"]) == 0
    text = (tmp_path / "STUDY.md").read_text()
    assert "## Walls and path loss" in text and "| E4 | 552 | multiwall | sync |" in text
    rows = list(csv.DictReader((tmp_path / "radio" / "radio_study.csv").open()))
    assert {r["radio"] for r in rows} == set(sr.RADIOS) and all(int(r["dropped_radio"]) > 0 for r in rows
                                                                  if r["radio"] != "disc")
    assert main(["study", "radio", "--tiny", "--out", str(tmp_path), "--no-progress"]) == 0  # cached: draws only
    assert len(list(csv.DictReader((tmp_path / "radio" / "radio_study.csv").open()))) == len(rows)
