"""``pherocom bench-swarm --floor`` (issue 19): after a real run, processes that do only a robot's
traffic run under the same launcher, router, credentials and ACL, shaped by the real run's figures,
and the command prints both CPU figures per robot-step and their ratio. A benchmark: this checks
that it measures what it says (the floor's robots step, hear what the real ones heard, send frames
of the real size), not how fast anything is."""

from __future__ import annotations

import json
import subprocess

import pytest

from swarm_support import PHEROCOM


@pytest.mark.slow  # 55 s: two runs and the auth costs (make test-slow)
def test_the_floor_is_shaped_by_the_real_run_and_measured_beside_it(tmp_path):
    p = subprocess.run([*PHEROCOM, "bench-swarm", "--floor", "--skip-bytes", "--env", "E1", "--robots", "3",
                        "--radius", "inf", "--duration", "4", "--speedup", "30", "--quiet", "--json",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr[-2000:]
    r = json.loads(p.stdout)
    real, floor, merit = r["scale"], r["floor"], r["merit"]
    shape = floor["floor"]
    assert shape["frame_bytes"] == round(real["bytes_per_dissemination"])
    assert shape["heard"] == round(real["messages_heard"] / real["robot_steps"], 2) > 0
    assert floor["alive"] == floor["robots"] == 3 and floor["robot_steps"] > 30
    # each floor robot puts one frame a step and hears two senders (unlimited range, 3 robots)
    assert abs(floor["messages_heard"] / floor["robot_steps"] - min(2, round(shape["heard"]))) < 0.5
    assert floor["steps_per_s_per_robot"] <= 1.2 * shape["steps_per_s"]  # paced, not flat out
    assert merit["real_ms"] > 0 and merit["floor_ms"] > 0
    assert abs(merit["ratio"] - merit["real_ms"] / merit["floor_ms"]) < 1e-9
    summary = json.loads((tmp_path / "floor" / "summary.json").read_text())
    assert summary["complete"] and not (tmp_path / "floor" / "auth").exists()  # a secure run like any other
