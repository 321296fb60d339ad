"""The ViBIT-bytes report section (tools/study_bytes.py): its points, CSV, figure and table know
'sync' next to 'full' and 'delta', and a CSV written before 'sync' still loads."""

import csv
from dataclasses import replace

import pytest

from pherocom.tools import study_bytes as sb


@pytest.mark.parametrize("quick", [True, False])
def test_points_carry_sync_wherever_delta_is(quick, monkeypatch):
    for env, (robots, r) in sb.SETUPS.items():
        pts = sb.points(env, quick)
        keys = [p.key() for p in pts]
        assert len(keys) == len(set(keys)), "a point twice would be run twice"
        sync = [p for p in pts if p.vibit == "sync"]
        lossy_delta = sorted(p.frame_loss for p in pts if p.vibit == "delta" and p.frame_loss)
        assert sorted(p.frame_loss for p in sync if p.frame_loss) == lossy_delta
        radii = {p.radius for p in sync if not p.frame_loss}
        assert r in radii and set(sb.SYNC_RADII[quick]) <= radii
        assert all(p.key()[6:8] == (0, 0) and p.key()[10] == 0 for p in sync)  # no period, gap, repeat
    # the plan line counts them
    with_sync = sb.estimate_seconds(quick, 2)
    points = sb.points
    monkeypatch.setattr(sb, "points", lambda env, q: [p for p in points(env, q) if p.vibit != "sync"])
    assert 0 < sb.estimate_seconds(quick, 2) < with_sync


@pytest.mark.slow  # 52 s: the bytes section's measured sync points (make test-slow)
def test_sync_is_measured_written_and_drawn(tmp_path, monkeypatch):
    """A shortened E1 section: sync rows in the CSV (period/gap/repeat 0), fewer bytes than the full
    window at the same radius, labelled 'sync' in the table, drawn in the PNG; an older CSV's rows load."""
    monkeypatch.setattr(sb, "SETUPS", {"E1": (3, 6)})
    points = sb.points
    monkeypatch.setattr(sb, "points", lambda env, quick: [replace(p, steps=400) for p in points(env, quick)])
    # a row of a run before 'sync' (same layout): it loads, and is not run again
    old = tmp_path / "bytes_study.csv"
    pre = dict.fromkeys(sb.FIELDS, "")
    pre.update(env="E1", robots=3, strategies="552", radius=0, steps=400, vibit="full", delta_period=0,
               delta_gap=0, qbits=12, frame_loss=0.0, seed=1, task_points=7, cells_received=0, aggregations=0,
               delta_repeat=0)
    with old.open("w", newline="") as f:
        w = csv.DictWriter(f, sb.FIELDS)
        w.writeheader()
        w.writerow(pre)
    seen: list[str] = []
    md = sb.write_section(tmp_path, quick=True, seeds=1, workers=2, log=seen.append)
    assert not any("r_t=0 full" in line for line in seen), "the older row is the cache of its point"
    rows = sb.load_rows(old)
    sync = [r for r in rows if r["vibit"] == "sync"]
    assert {int(r["radius"]) for r in sync if float(r["frame_loss"]) == 0} >= {2, 6, 13, 20}
    assert any(float(r["frame_loss"]) > 0 for r in sync)
    assert all((r["delta_period"], r["delta_gap"], r["delta_repeat"]) == ("0", "0", "0") for r in sync)
    full = {int(r["radius"]): float(r["bytes_per_dissemination"]) for r in rows
            if r["vibit"] == "full" and float(r["frame_loss"]) == 0 and r["qbits"] == "12" and r["bytes_per_dissemination"]}
    for r in sync:
        if float(r["frame_loss"]) == 0 and int(r["radius"]) in (6, 13, 20):
            assert float(r["bytes_per_dissemination"]) < full[int(r["radius"])], r
    per_point = list(csv.DictReader((tmp_path / "bytes_pareto_E1.csv").open()))
    assert {r["vibit"] for r in per_point} == {"full", "delta", "sync"}
    assert (tmp_path / "bytes_pareto_E1.png").stat().st_size > 10_000
    assert any(line.startswith("| 6 | sync | 12 | 0% |") for line in md)
    assert any("'sync'" in line for line in md)
