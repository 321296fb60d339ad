"""Key layout: region subscriptions cover every sender in range, and stay few."""

import math
import random

import pytest
import zenoh

from pherocom.transport.keys import (DEFAULT_TILE, ROBOT_TOPICS, Keys, RobotKey, check_run, ctl_key, parse_ctl_key,
                                     parse_robot_key, parse_vibit_key, region_of, subscription_regions)

SHAPE = (80, 120)  # E4


def _heard(subs, key):
    k = zenoh.KeyExpr(key)
    return any(zenoh.KeyExpr(s).includes(k) for s in subs)


@pytest.mark.parametrize("radius", [1, 5, 9, 13, 20])
@pytest.mark.parametrize("tile", [3, DEFAULT_TILE, 16])
def test_every_sender_in_range_is_covered(radius, tile):
    keys = Keys("cov")
    rnd = random.Random(radius * 100 + tile)
    h, w = SHAPE
    cells = [(0, 0), (w - 1, h - 1), (w - 1, 0)] + [(rnd.randrange(w), rnd.randrange(h)) for _ in range(25)]
    for x, y in cells:
        subs = keys.subscriptions((x, y), radius, tile, SHAPE)
        # one representative key per sender tile: the key depends only on the tile
        tiles = {}
        for sy in range(max(0, y - radius), min(h, y + radius + 1)):
            for sx in range(max(0, x - radius), min(w, x + radius + 1)):
                tiles.setdefault(region_of((sx, sy), tile), (sx, sy))
        for cell in tiles.values():
            assert _heard(subs, keys.vibit(cell, 7, tile)), (x, y, cell, subs)
        bound = (math.ceil((2 * radius + 1) / tile) + 1) ** 2
        assert len(subs) <= bound
        # nothing far away is subscribed: a sender two tiles beyond the square is not heard
        far = (x + radius + 2 * tile, y)
        if far[0] < w and len(subs) > 1:
            assert not _heard(subs, keys.vibit(far, 7, tile))


def test_region_count_small_at_paper_radius():
    counts = [len(subscription_regions((x, y), 13, DEFAULT_TILE, SHAPE)) for x in range(0, 120, 7) for y in range(0, 80, 7)]
    assert max(counts) <= 16 and sum(counts) / len(counts) < 12


def test_unlimited_zero_and_whole_map():
    k = Keys("r1")
    assert k.subscriptions((5, 5), None, DEFAULT_TILE, SHAPE) == ["pherocom/r1/vibit/**"]
    assert k.subscriptions((5, 5), 0, DEFAULT_TILE, SHAPE) == []
    assert k.subscriptions((5, 5), 120, DEFAULT_TILE, SHAPE) == ["pherocom/r1/vibit/**"]
    assert subscription_regions((5, 5), None, 10, SHAPE) == ["pherocom/*/vibit/**"]
    assert _heard(subscription_regions((5, 5), 3, 10, SHAPE), k.vibit((6, 6), 2))  # '*' run hears any run


def test_names_and_validation():
    k = Keys("run-7.a")
    assert k.root == "pherocom/run-7.a"
    assert (k.poses, k.status(3), k.target(3)) == ("pherocom/run-7.a/world/poses", "pherocom/run-7.a/robot/3/status",
                                                  "pherocom/run-7.a/robot/3/target")
    assert _heard([k.targets_all], k.target(11)) and _heard([k.status_all], k.status(0))
    assert _heard([k.ctl], k.ctl_key("stop")) and _heard([k.vibit_all], k.vibit((1, 1), 1))
    assert parse_vibit_key(k.vibit((33, 21), 12)) == ("run-7.a", "3_2", 12)
    for bad in ("", "a/b", "a*", "x y", "$z", "**"):
        with pytest.raises(ValueError, match="key chunk"):
            Keys(bad)
    with pytest.raises(ValueError):
        check_run(None)
    with pytest.raises(ValueError, match="not a ViBIT key"):
        parse_vibit_key("pherocom/r/world/poses")
    with pytest.raises(ValueError, match="tile"):
        region_of((1, 1), 0)


def test_control_plane_keys_build_and_parse():
    k = Keys("run-7.a")
    for topic in ROBOT_TOPICS:
        key = k._robot(12, topic)
        assert parse_robot_key(key) == RobotKey("run-7.a", 12, topic) and _heard([k.robots_all(topic)], key)
    assert (k.arrival(1), k.map(1), k.agg(1)) == tuple(f"pherocom/run-7.a/robot/1/{t}" for t in ("arrival", "map", "agg"))
    assert (k.cmd_world, k.cmd_robots, k.cmd_robot(4)) == (
        "pherocom/run-7.a/cmd/world", "pherocom/run-7.a/cmd/robots", "pherocom/run-7.a/cmd/robot/4")
    assert not _heard([k.cmd_robots], k.cmd_robot(4))  # one robot's commands are not everybody's
    assert parse_ctl_key(k.ctl_key("pause")) == ("run-7.a", "pause")
    assert parse_ctl_key(ctl_key("status")) == ("*", "status") and _heard([ctl_key("status")], k.ctl_key("status"))
    assert parse_ctl_key("pherocom/r/ctl/a/b") == ("r", "a/b")  # the launcher refuses it as a command
    assert k.ctl_reply("a/b") == "pherocom/run-7.a/ctl/a/b"
    for bad in ("pherocom/r/robot/x/map", "pherocom/r/robot/1/maps", "pherocom/r/robot/1", "other/r/robot/1/map",
                "pherocom/r/robot/1/map/x", k.poses, k.vibit((1, 1), 1)):
        with pytest.raises(ValueError, match="not a robot key"):
            parse_robot_key(bad)
    for bad in ("pherocom/r/ctl", "pherocom/r/ctl/", "pherocom/r/cmd/stop", k.poses):
        with pytest.raises(ValueError, match="not a control key"):
            parse_ctl_key(bad)
    with pytest.raises(ValueError, match="robot topic"):
        k.robots_all("maps")
    with pytest.raises(ValueError, match="control command"):
        k.ctl_key("a/b")
