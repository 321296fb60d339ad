"""rerun recordings of runs, read back with the rerun SDK (rerun.chunk.RrdReader)."""

from collections import defaultdict

import numpy as np
import pytest

rr = pytest.importorskip("rerun")

from pherocom.tools import rerun_log as rl  # noqa: E402
from pherocom.world.mass import MassConfig, run_one  # noqa: E402


def rrd_contents(path):
    """{entity: {"rows": n, "static_rows": n, "components": set, "timelines": set}} of an .rrd."""
    from rerun.chunk import RrdReader

    out = defaultdict(lambda: {"rows": 0, "static_rows": 0, "components": set(), "timelines": set()})
    reader = RrdReader(str(path))
    assert reader.recordings(), "no recording in the file"
    for c in reader.stream():
        e = out[c.entity_path.lstrip("/")]
        e["static_rows" if c.is_static else "rows"] += c.num_rows
        e["components"].update(n for n in c.to_record_batch().schema.names if ":" in n)
        e["timelines"].update(c.timeline_names)
    return dict(out), reader


def column(path, entity, component):
    """All values of one component of one entity (concatenated over chunks)."""
    from rerun.chunk import RrdReader

    vals = []
    for c in RrdReader(str(path)).stream():
        if c.entity_path.lstrip("/") == entity:
            rb = c.to_record_batch()
            if component in rb.schema.names:
                vals.extend(rb.column(component).to_pylist())
    return vals


@pytest.fixture(scope="module")
def mass_rrd(tmp_path_factory):
    cfg = MassConfig.of(env="E1", robots=3, steps=600, record_trails=True)
    r = run_one(cfg, 1)
    path = tmp_path_factory.mktemp("rrd") / "mass.rrd"
    assert rl.log_mass_run(r, cfg.gridmap, str(path)) == str(path)
    return path, cfg, r


def test_mass_recording_entities(mass_rrd):
    path, cfg, r = mass_rrd
    ents, reader = rrd_contents(path)
    # the map: rooms image with its annotation context, walls, room names (static)
    assert {"SegmentationImage:buffer", "AnnotationContext:context"} <= ents["world/map"]["components"]
    assert ents["world/map"]["rows"] == 0
    assert ents["world/map/labels"]["static_rows"] == 1
    # robots: one batched entity, one row per step, 3 positions each
    assert ents["world/robots"]["rows"] == 600 and "step" in ents["world/robots"]["timelines"]
    positions = column(path, "world/robots", "Points2D:positions")
    per_row = [p for p in positions if p is not None and len(p) == 3]
    assert len(per_row) == 600
    first = np.array(per_row[0])
    assert np.allclose(first, r.trails[0] + 0.5)  # cell centres, (x, y)
    assert ents["world/robots/heading"]["rows"] == 600
    assert ents["world/trails"]["rows"] >= 1
    # one pheromone image per robot
    phero = sorted(e for e in ents if e.startswith("pheromone/"))
    assert phero == ["pheromone/r00", "pheromone/r01", "pheromone/r02"]
    for e in phero:
        assert "DepthImage:buffer" in ents[e]["components"]
    # cellsteps (cumulative over the run) and the task-points series
    assert ents["cellsteps"]["rows"] >= 10
    tp = ents["stats/task_points"]
    assert "Scalars:scalars" in tp["components"] and tp["rows"] == r.task_points + 2
    values = [v for v in column(path, "stats/task_points", "Scalars:scalars") if v is not None]
    assert values[-1] == [float(r.task_points)]
    # a default layout travels with the recording
    assert reader.blueprints()


def test_mass_recording_without_trails(tmp_path):
    cfg = MassConfig.of(env="E2", robots=4, steps=200)
    r = run_one(cfg, 2)
    path = tmp_path / "sub" / "m.rrd"
    rl.log_mass_run(r, cfg.gridmap, f"rrd:{path}")
    ents, _ = rrd_contents(path)
    assert "world/robots" in ents  # styled even without positions
    assert len([e for e in ents if e.startswith("pheromone/")]) == 4
    assert ents["cellsteps"]["static_rows"] == 1


def test_mass_cli_viewer_rrd(tmp_path):
    """`pherocom mass --viewer rrd:PATH` writes the first seed's run."""
    from pherocom.deploy.cli import main

    path = tmp_path / "cli.rrd"
    rc = main(["mass", "--env", "E1", "--seeds", "2", "--steps", "300", "--viewer", f"rrd:{path}", "--json"])
    assert rc == 0
    ents, _ = rrd_contents(path)
    assert ents["world/robots"]["rows"] == 300
    assert len([e for e in ents if e.startswith("pheromone/")]) == 3


def test_viewer_specs():
    assert rl.parse_viewer_spec("spawn") == ("spawn", None)
    assert rl.parse_viewer_spec("grpc:127.0.0.1:9876") == ("grpc", "rerun+http://127.0.0.1:9876/proxy")
    for bad in ("", "rrd:", "foo", "grpc:"):
        with pytest.raises(ValueError):
            rl.parse_viewer_spec(bad)
    assert rl.web_viewer_address(9090, "rerun+http://127.0.0.1:9876/proxy") == \
        "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy"


def test_bridge_drops_and_counts_garbage_on_every_key(tmp_path):
    """Garbage on each key the live bridge subscribes to (world, poses, status, map, agg, arrival) is
    dropped and counted; the bridge goes on and logs the valid map and poses that follow."""
    import time

    import msgpack
    import zenoh

    from pherocom.transport import protocol as proto
    from pherocom.tools.viewer import Bridge
    from pherocom.transport.keys import Keys
    from pherocom.transport.zconf import free_tcp_port, loopback_endpoint, zenoh_config

    ep = loopback_endpoint(free_tcp_port())
    keys = Keys("vgarbage")
    free = np.ones((4, 6), bool)
    psi = np.full((4, 6), 0.25)
    poses = proto.Poses(1.0, 1, True, [0], np.array([[0.15, 0.15]]), [0.0], np.array([[1, 1]]),
                        np.array([[-1, -1]]), 0).encode()
    garbage = [(keys.world_status, b"\xc1"), (keys.poses, b"\x93\x01"), (keys.status(0), b"\xff\x00"),
               (keys.map(0), msgpack.packb({"id": 0, "h": 4})), (keys.agg(0), msgpack.packb(7)), (keys.arrival(0), b"")]
    rec, _ = rl.open_recording(tmp_path / "g.rrd", n_robots=1)
    counted = []
    with zenoh.open(zenoh_config(listen=[ep])) as pub_s, zenoh.open(zenoh_config(connect=[ep])) as sub_s:
        bridge = Bridge(sub_s, keys.run, rec, free, pose_hz=50, map_hz=50, log=lambda m: None).start()

        def until(cond, timeout=10.0):
            deadline = time.monotonic() + timeout
            while not cond() and time.monotonic() < deadline:
                time.sleep(0.05)
            return cond()

        linked = False
        for _ in range(100):  # until the link is up: valid poses get through
            pub_s.put(keys.poses, poses)
            if until(lambda: bridge.poses_logged > 0, 0.2):
                linked = True
                break
        for k, buf in garbage:  # one at a time: each kind must be counted by itself
            before = bridge.bad_payloads
            pub_s.put(k, buf)
            counted.append(until(lambda: bridge.bad_payloads == before + 1, 5.0))
        pub_s.put(keys.map(0), proto.PheromoneMap(0, 5, psi).encode())
        map_logged = until(lambda: bridge.maps_logged[0] == 1)
        bridge.stop()
    assert linked
    assert counted == [True] * len(garbage), list(zip([k for k, _ in garbage], counted))
    assert map_logged and bridge.errors == 0  # nothing escaped a tick as an exception


def test_a_frame_the_radio_lost_is_drawn_with_the_walls_it_crossed(tmp_path):
    """An aggregation event of robot 1 naming robot 0 as lost to the radio (``--radio``): the bridge
    draws a line between them under world/radio_lost and outlines the wall cells that line crossed
    under world/radio_lost/walls (its own entity: the viewer's toggle); accepted frames stay under
    world/vibit."""
    import time

    import zenoh

    from pherocom.agent.radio import wall_cells_on
    from pherocom.transport import protocol as proto
    from pherocom.tools.viewer import Bridge
    from pherocom.transport.keys import Keys
    from pherocom.transport.zconf import free_tcp_port, loopback_endpoint, zenoh_config

    ep = loopback_endpoint(free_tcp_port())
    keys = Keys("vradio")
    free = np.ones((5, 9), bool)
    free[:, 4] = False  # a wall between the two robots
    cell = 0.1  # metres per cell of the poses below
    xy = np.array([[1.5, 2.5], [7.5, 2.5]]) * cell
    poses = proto.Poses(1.0, 1, True, [0, 1], xy, [0.0, 0.0], np.array([[1, 2], [7, 2]]),
                        np.array([[-1, -1], [-1, -1]]), 0).encode()
    path = tmp_path / "radio.rrd"
    rec, _ = rl.open_recording(path, n_robots=2)
    with zenoh.open(zenoh_config(listen=[ep])) as pub_s, zenoh.open(zenoh_config(connect=[ep])) as sub_s:
        bridge = Bridge(sub_s, keys.run, rec, free, pose_hz=50, map_hz=50, log=lambda m: None, cell_size=cell).start()
        deadline = time.monotonic() + 20
        while bridge.poses_logged == 0 and time.monotonic() < deadline:
            pub_s.put(keys.poses, poses)
            time.sleep(0.1)
        pub_s.put(keys.agg(1), proto.AggEvent(1, 5, [], [0]).encode())
        while bridge.events_received == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)  # one more tick of the bridge logs what it took
        bridge.stop()
    rec.flush()
    assert bridge.events_received == 1 and bridge.errors == 0
    got, _ = rrd_contents(path)
    assert got.get("world/radio_lost", {}).get("rows", 0) >= 1, sorted(got)
    assert got.get("world/radio_lost/walls", {}).get("rows", 0) >= 1, sorted(got)
    centres = [c for c in column(path, "world/radio_lost/walls", "Boxes2D:centers") if c]
    assert [4.5, 2.5] in [[round(v, 3) for v in xy] for batch in centres for xy in batch], centres  # cell (4, 2)
    assert wall_cells_on(free, (1.5, 2.5), (7.5, 2.5)).tolist() == [[4, 2]]
