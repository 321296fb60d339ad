"""A short real swarm recorded through the Zenoh -> rerun bridge (`pherocom swarm --viewer rrd:`),
and `pherocom view` attached to the same running swarm."""

import json
import os
import re
import signal
import subprocess
import sys
import threading
from collections import defaultdict

import numpy as np
import pytest

pytest.importorskip("rerun")
pytest.importorskip("zenoh")
pytest.importorskip("pymunk")

from pherocom.tools.plots import png_size  # noqa: E402

PHEROCOM = [sys.executable, "-m", "pherocom"]
READY = re.compile(r"ready: run (\S+),.*connect (\S+);")


def rrd_entities(path):
    from rerun.chunk import RrdReader

    ents = defaultdict(lambda: {"rows": 0, "static": 0, "timelines": set(), "chunks": []})
    for c in RrdReader(str(path)).stream():
        e = ents[c.entity_path.lstrip("/")]
        e["static" if c.is_static else "rows"] += c.num_rows
        e["timelines"].update(c.timeline_names)
        e["chunks"].append(c)
    return ents


def values(ents, entity, component):
    out = []
    for c in ents[entity]["chunks"]:
        rb = c.to_record_batch()
        if component in rb.schema.names:
            out.extend(v for v in rb.column(component).to_pylist() if v is not None)
    return out


@pytest.fixture(scope="module")
def swarm(tmp_path_factory):
    """One 8-second E1 swarm (unlimited range) with --viewer rrd:, plus `pherocom view` attached from its ready line."""
    d = tmp_path_factory.mktemp("swarm")
    rrd, rrd_view, out = d / "swarm.rrd", d / "view.rrd", d / "run"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen(PHEROCOM + ["swarm", "--env", "E1", "--robots", "3", "--radius", "inf", "--duration", "8", "--speedup", "20",
                                     "--out", str(out), "--viewer", f"rrd:{rrd}", "--quiet", "--json"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    err_lines, view = [], {}

    def read_err():
        for line in p.stderr:
            err_lines.append(line)
            m = READY.search(line)
            if m and "proc" not in view:
                run, ep = m.group(1), m.group(2)
                view["proc"] = subprocess.Popen(
                    PHEROCOM + ["view", "--connect", ep, "--run", run, "--viewer", f"rrd:{rrd_view}", "--duration", "4",
                                "--auth", str(out / "auth" / "viewer.json")],  # the run's read-only user
                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)

    t = threading.Thread(target=read_err, daemon=True)
    t.start()
    timer = threading.Timer(120, lambda: p.send_signal(signal.SIGINT))  # a hung run still ends
    timer.start()
    stdout = p.stdout.read()
    p.wait(30)
    timer.cancel()
    t.join(5)
    vp = view.get("proc")
    view_out = vp.communicate(timeout=60)[0] if vp else None
    return {"rc": p.returncode, "summary": json.loads(stdout) if stdout.strip() else None, "stderr": "".join(err_lines),
            "rrd": rrd, "out": out, "view_rc": vp.returncode if vp else None, "view_out": view_out, "rrd_view": rrd_view}


@pytest.mark.slow  # the shared 15 s swarm with a viewer (make test-slow)
def test_swarm_recording_has_robots_maps_and_series(swarm):
    assert swarm["rc"] == 0, swarm["stderr"][-2000:]
    s = swarm["summary"]
    assert "rerun rrd:" in swarm["stderr"]  # the bridge said where it records
    ents = rrd_entities(swarm["rrd"])
    # the map, static
    assert ents["world/map"]["static"] >= 2 and ents["world/walls"]["static"] >= 2
    # all robots as one batched entity on the world's sim_time timeline
    robots = ents["world/robots"]
    assert robots["rows"] >= 40 and "sim_time" in robots["timelines"]  # ~20 Hz for ~8 s
    pos = values(ents, "world/robots", "Points2D:positions")
    assert all(len(p) == 3 for p in pos[-10:])
    xy = np.array(pos[-1])
    assert ((xy >= 0) & (xy <= [30, 20])).all()  # cell units, inside E1
    labels = values(ents, "world/robots", "Points2D:labels")
    assert labels[-1] == ["r0", "r1", "r2"]
    assert ents["world/robots/heading"]["rows"] >= 40
    assert ents["world/trails"]["rows"] >= 5
    # one pheromone image per robot, on each robot's own step counter too
    phero = sorted(e for e in ents if e.startswith("pheromone/"))
    assert phero == ["pheromone/r00", "pheromone/r01", "pheromone/r02"]
    for e in phero:
        assert ents[e]["rows"] >= 2 and {"sim_time", "robot_step"} <= ents[e]["timelines"]
    # series: task-points, clocks (one per robot), rates and drops
    assert ents["stats/task_points"]["rows"] >= 3
    assert values(ents, "stats/task_points", "Scalars:scalars")[-1] == [float(s["task_points"])]
    for k in range(3):
        steps = [v[0] for v in values(ents, f"clocks/steps/r0{k}", "Scalars:scalars")]
        assert len(steps) >= 5 and steps[-1] > steps[0]
    assert ents["stats/rates/aggregations_per_s"]["rows"] >= 3
    assert ents["stats/rates/bytes_sent_per_s"]["rows"] >= 3
    assert {f"stats/drops/{c}" for c in ("loss", "range", "stale")} <= set(ents)
    # transmissions: lines sender -> receiver (unlimited range: every robot aggregates)
    assert s["aggregations"] > 0
    strips = values(ents, "world/vibit", "LineStrips2D:strips")
    assert any(len(b) > 0 for b in strips)
    # live cellsteps from the world's arrivals
    cs = values(ents, "cellsteps", "DepthImage:buffer")
    assert cs


@pytest.mark.slow  # the shared 15 s swarm with a viewer (make test-slow)
def test_swarm_run_dir_pictures(swarm):
    out = swarm["out"]
    for name in ("task_points.png", "cellsteps.png", "heatmaps.png", "trails.png"):
        assert (out / name).exists(), name
    for name in ("cellsteps.png", "trails.png"):
        w, h = png_size(out / name)
        assert abs(w / h - 30 / 20) < 0.02


@pytest.mark.slow  # the shared 15 s swarm with a viewer (make test-slow)
def test_view_attaches_to_a_running_swarm(swarm):
    assert swarm["view_rc"] == 0, swarm["view_out"]
    ents = rrd_entities(swarm["rrd_view"])
    assert ents["world/robots"]["rows"] >= 10
    assert len([e for e in ents if e.startswith("pheromone/")]) == 3


def test_view_usage_errors(capsys):
    from pherocom.deploy.cli import main

    assert main(["view", "--run", "x", "--viewer", "bogus", "--connect", "tcp/127.0.0.1:1"]) == 2
    assert "spawn, web, rrd:PATH or grpc:URL" in capsys.readouterr().err
    assert main(["view", "--run", "x"]) == 2
    assert "--connect" in capsys.readouterr().err
