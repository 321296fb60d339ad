"""The typed specs: Radius, Scenario, SwarmSpec (world/specs.py) and the mass spec (MassConfig).
JSON round trips, the command line's defaults are the spec's, validate's one-line errors, and the
run's processes build from the spec alone. No process started."""

from __future__ import annotations

import json
from dataclasses import fields, replace

import pytest

from pherocom.agent.errors import ModelError, Parser, UsageError
from pherocom.agent.radius import Radius
from pherocom.agent.vibit_rule import VibitRule
from pherocom.transport.control import Command, Fault
from pherocom.world.maps import MapError
from pherocom.world.mass import MassConfig
from pherocom.world.specs import Emulation, Network, Scenario, SwarmSpec


def swarm_args(*argv: str):
    from pherocom.deploy.swarm_cmd import add_swarm_arguments

    p = Parser(prog="test")
    add_swarm_arguments(p)
    return p.parse_args(list(argv))


# -- Radius -------------------------------------------------------------------------
@pytest.mark.parametrize("text, want, label", [
    ("0", Radius(0), 0), (" 20 ", Radius(20), 20), (6, Radius(6), 6), ("inf", Radius.UNLIMITED, "inf"),
    ("Infinity", Radius.UNLIMITED, "inf"), (None, Radius.UNLIMITED, "inf"), ("iaca", Radius.IACA, "iaca"),
])
def test_radius_forms(text, want, label):
    r = Radius.parse(text)
    assert r == want and r.label == label and Radius.parse(str(r)) == r and Radius.parse(r.label) == r


@pytest.mark.parametrize("text, message", [
    ("21", "radius 21 out of range: use 0..20 or 'inf'"), ("-1", "radius -1 out of range"),
    ("six", "radius 'six' must be an integer 0..20 or 'inf'"), ("6.5", "radius '6.5' must be an integer"),
])
def test_radius_errors(text, message):
    with pytest.raises(ModelError) as e:
        Radius.parse(text)
    assert str(e.value).startswith(message)


def test_radius_kernel_and_kinds():
    assert Radius(6).kernel((40, 60)) == 6 and Radius.UNLIMITED.kernel((40, 60)) == 60 and Radius.IACA.kernel((4, 6)) == 0
    assert Radius.UNLIMITED.unlimited and not Radius.IACA.unlimited and Radius(0).cells == 0
    assert Radius(None, iaca=True) == Radius.IACA  # IACA-DI keeps no radius
    with pytest.raises(ModelError, match="must be an integer 0..20 or 'inf'"):
        Radius.parse("iaca", iaca=False)  # the swarm has no centralised map
    assert [str(r) for r in Radius.every()] == [str(k) for k in range(21)] + ["inf", "iaca"]
    from pherocom.agent.vibit import effective_radius, parse_radius

    assert parse_radius("inf") is None and parse_radius(" 7") == 7 and effective_radius(None, (3, 9)) == 9


# -- the swarm spec ------------------------------------------------------------------
def test_the_command_lines_defaults_are_the_specs():
    """Defaults live in the spec: the parser takes them from there, so no flag means the default spec."""
    assert SwarmSpec.from_args(swarm_args()) == SwarmSpec()
    s = SwarmSpec()
    assert (s.emulation.physics_hz, s.emulation.speedup, s.emulation.robot_radius) == (20.0, 20.0, 0.037)
    assert s.scenario.radius == Radius(6) and s.network.child_mode == "client" and s.duration == 60.0


def test_a_step_budget_runs_until_done_unless_a_duration_is_given():
    """--steps without --duration: the run lasts until every robot made its steps (duration 0)."""
    s = SwarmSpec.from_args(swarm_args("--steps", "300"))
    assert s.steps == 300 and s.duration == 0.0
    assert SwarmSpec.from_json(json.loads(json.dumps(s.to_json()))) == s and s.to_json()["steps"] == 300
    assert SwarmSpec.from_args(swarm_args("--steps", "300", "--duration", "20")).duration == 20.0
    assert SwarmSpec.from_json({}).steps is None


def test_children_read_no_other_defaults():
    """A config that names nothing is the default spec: a child has no defaults of its own to fall back on."""
    assert SwarmSpec.from_json({}) == SwarmSpec()
    assert SwarmSpec.from_json({"physics_hz": 30.0, "unknown_key": 1}).emulation.physics_hz == 30.0


def test_from_args_maps_every_flag():
    a = swarm_args("--env", "E2", "--robots", "4", "--strategies", "23", "--radius", "inf", "--seed", "3",
                   "--beta", "0.01", "--duration", "9", "--speedup", "40", "--physics-hz", "25", "--think", "0.1",
                   "--block", "3", "--pose-hz", "10", "--map-hz", "0", "--clock-jitter", "0.1", "--start-delay", "2",
                   "--robot-nice", "0", "--spawn", "exec", "--ready-timeout", "50", "--cell-size", "0.2",
                   "--robot-speed", "0.2", "--loss", "0.1", "--latency", "20ms", "--tile", "5", "--metric", "metres",
                   "--range-from", "stated", "--qbits", "10", "--child-mode", "peer", "--remote", "2",
                   "--remote-timeout", "7", "--remote-hosts", "2", "--steps", "500", "--kill", "0@2", "--add", "2@3",
                   "--partition", "0/1@1:2", "--out", "x")
    s = SwarmSpec.from_args(a)
    assert s.scenario == Scenario(env="E2", robots=4, strategies="23", radius=Radius.UNLIMITED, seed=3, beta=0.01)
    assert s.emulation == Emulation(speedup=40.0, physics_hz=25.0, think=0.1, block=3.0, pose_hz=10.0, map_hz=0.0,
                                    clock_jitter=0.1, start_delay=2.0, robot_nice=0, spawn="exec", ready_timeout=50.0,
                                    cell_size=0.2, robot_speed=0.2)
    assert s.network == Network(loss="0.1", latency="20ms", tile=5, metric="metres", range_from="stated", qbits=10,
                                child_mode="peer", remote=2, remote_timeout=7.0, remote_hosts=2)
    assert s.steps == 500 and s.vibit == VibitRule()
    assert s.faults == (Fault(2.0, Command("kill", robot=0)), Fault(3.0, Command("add", n=2)),
                        Fault(1.0, Command("partition", spec="0/1", seconds=2.0)))
    assert s.duration == 9.0 and s.out == "x" and s.robots_total == 6 and s.remote_ids == (2, 3)
    assert s.host_blocks == ((2,), (3,))
    assert s.emulation.step_timeout == 4 * 3.0 + 5.0


def test_json_round_trip_is_the_run_config(tmp_path):
    f = tmp_path / "two_rooms.txt"
    f.write_text("#######\n#..#..#\n#.....#\n#######\n")
    s = SwarmSpec(Scenario(env=None, map_path=str(f), robots=2, radius=Radius(3)), Emulation(speedup=30.0),
                  Network(loss="ge:0.1,0.2"), (Command.from_flag("--pause", "1@2:3"),),
                  duration=10.0, vibit=VibitRule("delta", period=7)).validate()
    run = replace(s, scenario=s.scenario.resolved(), run="r-1", out=str(tmp_path), connect=("tcp/127.0.0.1:7447",))
    d = json.loads(json.dumps(run.to_json()))  # what config.json holds
    assert SwarmSpec.from_json(d) == run
    # the keys others read (ctl, the viewer, the tests), and a user's map travelling with it
    assert d["run"] == "r-1" and d["connect"] == ["tcp/127.0.0.1:7447"] and d["partition"] == ""
    assert (d["vibit"], d["delta_period"], d["delta_gap"]) == ("delta", 7, 50)
    assert d["starts"] == [list(c) for c in s.scenario.gridmap.start_cells(2)] and d["map_text"].startswith("#######")
    f.unlink()  # a robot on another host has no copy of the file
    gm = SwarmSpec.from_json(d).scenario.gridmap
    assert gm.name == s.scenario.gridmap.name and (gm.free == s.scenario.gridmap.free).all()
    # one flat namespace: no part of the spec shadows another's key
    names = [f.name for part in (Scenario, Emulation, Network) for f in fields(part)]
    names += ["steps", *VibitRule().to_json(ablations=False)]
    names += ["faults", "duration", "run", "out", "connect", "vibit_keys", "vibit_key_dir", "zenoh_auth_dir"]
    assert len(names) == len(set(names)) == len(d)


def test_no_dead_keys_in_the_run_config():
    d = SwarmSpec().to_json()
    for dead in ("qbits_auto", "vibit_channels", "vibit_ring", "step_timeout_s", "world_timeout_wall_s", "trail_dt",
                 "max_catchup", "viewer_map_hz", "give_up_wall_s"):
        assert dead not in d


@pytest.mark.parametrize("change, error, message", [
    (dict(scenario=Scenario(env="E9")), UsageError, "unknown environment 'E9'"),
    (dict(scenario=Scenario(robots=0)), UsageError, "--robots must be in 1..1024, got 0"),
    (dict(scenario=Scenario(seed=0)), UsageError, "--seed must be >= 1 (as for pherocom mass), got 0"),
    (dict(scenario=Scenario(strategies="592")), ModelError, "strategy code '592' has unknown digit(s) 9"),
    (dict(scenario=Scenario(radius=Radius.IACA)), UsageError, "--radius iaca: IACA-DI is the mass engine's"),
    (dict(scenario=Scenario(beta=2.0)), ModelError, "beta (evaporation rate) must be a number in [0.0, 1.0]"),
    (dict(scenario=Scenario(map_path="/nonexistent/map.txt", env=None)), MapError, "cannot read map file"),
    (dict(scenario=Scenario(starts=((0, 0), (2, 2), (27, 2)))), UsageError, "start cell of robot 0 (x=0, y=0)"),
    (dict(emulation=Emulation(speedup=0.0)), UsageError, "--speedup must be > 0, got 0.0"),
    (dict(vibit=VibitRule("delta", repeat=0)), UsageError, "--delta-repeat must be in 1..1000, got 0"),
    (dict(vibit=VibitRule("delta", period=-1)), UsageError, "--delta-period and --delta-gap must be in 0..1000000"),
    (dict(steps=0), UsageError, "--steps must be in 1..10,000,000 FSM steps per robot, got 0"),
    (dict(emulation=Emulation(cell_size=0.05)), UsageError, "--cell-size 0.05 m is too small for an e-puck (7.4 cm)"),
    (dict(emulation=Emulation(physics_hz=float("inf"))), UsageError, "--physics-hz must be in 1..10000"),
    (dict(emulation=Emulation(clock_jitter=5.0)), UsageError, "--clock-jitter must be in 0..0.5"),
    (dict(emulation=Emulation(status_hz=0.0)), UsageError, "status_hz must be in 0.1..100"),
    (dict(emulation=Emulation(robot_nice=100)), UsageError, "--robot-nice must be in -20..19, got 100"),
    (dict(emulation=Emulation(ready_timeout=float("nan"))), UsageError, "--ready-timeout must be > 0 seconds"),
    (dict(emulation=Emulation(spawn="thread")), UsageError, "--spawn must be fork or exec"),
    (dict(duration=-1.0), UsageError, "--duration must be >= 0 seconds, got -1.0"),
    (dict(network=Network(tile=0)), UsageError, "--tile must be in 1..10000 cells, got 0"),
    (dict(network=Network(metric="miles")), UsageError, "--metric must be one of cells, metres, got 'miles'"),
    (dict(network=Network(qbits=99)), UsageError, "--qbits must be in"),
    (dict(network=Network(loss="1.5")), UsageError, "--loss: loss probability must be in [0, 1]"),
    (dict(network=Network(latency="fast")), UsageError, "--latency:"),
    (dict(network=Network(remote=4)), UsageError, "--remote must be in 0..--robots (3), got 4"),
    (dict(network=Network(remote_timeout=0.0)), UsageError, "--remote-timeout must be in 0.1..3600 wall seconds"),
    (dict(network=Network(remote=2, remote_hosts=3)), UsageError, "--remote-hosts must be in 1..--remote (2), got 3"),
    (dict(network=Network(remote_hosts=0)), UsageError, "--remote-hosts must be in 1..--remote (1), got 0"),
    (dict(faults=(Fault(1.0, Command("kill", robot=5)),)), UsageError,
     "--kill: robot 5 out of range: this run has robots 0..2"),
    (dict(faults=(Fault(1.0, Command("partition", spec="0,5/2")),)), UsageError,
     "--partition '0,5/2': robot 5 out of range: this run has robots 0..2"),
    (dict(faults=(Fault(100.0, Command("kill", robot=0)),), duration=1.0), UsageError,
     "--kill 0@100 is at or after the end of the run (--duration 1): it would never happen"),
    (dict(faults=(Fault(1.0, Command("add", n=1022)),)), UsageError,
     "--robots and --add make 1025 robots; a run has at most 1024"),
    (dict(network=Network(remote=1), faults=(Fault(1.0, Command("pause", robot=2, seconds=1.0)),)), UsageError,
     "--pause: robot 2 runs on another host (--remote): only its own host can signal it"),
])
def test_validate_errors(change, error, message):
    with pytest.raises(error) as e:
        replace(SwarmSpec(), **change).validate()
    assert str(e.value).startswith(message), str(e.value)


def test_a_partition_at_the_start_is_in_force_when_robots_start():
    s = SwarmSpec(faults=(Command.from_flag("--partition", "0,1/2@0:5"), Command.from_flag("--kill", "1@3")))
    assert s.start_partition == "0,1/2" and SwarmSpec().start_partition == ""
    assert replace(s, faults=s.faults[1:]).start_partition == ""


def test_the_run_processes_build_from_the_spec_alone():
    """The world server and a robot take every setting from the spec (no session needed to build them)."""
    from pherocom.deploy.robot import RobotProcess
    from pherocom.world.server import WorldServer

    spec = replace(SwarmSpec(Scenario(robots=2, radius=Radius.UNLIMITED),
                             Emulation(physics_hz=25.0, speedup=10.0, think=0.2, block=1.5, status_hz=4.0, map_hz=0.0),
                             Network(tile=7, qbits=9)), run="r")
    spec = replace(spec, scenario=spec.scenario.resolved())
    w = WorldServer(spec, session=None, log=lambda m: None)
    assert (w.dt, w.speedup, w.block_s, w.world.r, w.world.c, w.ids) == (1 / 25.0, 10.0, 1.5, 0.037, 0.1, [0, 1])
    r = RobotProcess(spec, 1, session=None, log=lambda m: None)
    assert (r.think_s, r.step_timeout_s, r.status_period, r.map_period, r.tile, r.qbits) == (0.2, 11.0, 0.25, None, 7, 9)
    assert r.radius is None and r.k_radius == max(r.shape) and int(r.strategy) == 5 and r.radio.use_channels


# -- the mass spec -------------------------------------------------------------------
def test_mass_spec_round_trip_and_command_line():
    from pherocom.deploy.mass_cmd import add_model_args

    p = Parser(prog="test")
    add_model_args(p)
    a = p.parse_args(["--env", "E2", "--robots", "4", "--radius", "inf", "--seeds", "3", "--seed-start", "5"])
    cfg = MassConfig.from_args(a)
    assert cfg == MassConfig.of(env="E2", robots=4, radius=None, seeds=(5, 6, 7))
    assert MassConfig.from_json(json.loads(json.dumps(cfg.to_json()))) == cfg
    assert cfg.scenario.radius == Radius.UNLIMITED and cfg.scenario.radius.label == "inf"
    assert MassConfig.from_args(p.parse_args(["--radius", "13", "--iaca"])).scenario.radius == Radius.IACA
    for argv, message in ((["--radius", "99"], "radius 99 out of range"), (["--seeds", "0"], "--seeds must be in 1.."),
                          (["--beta", "2"], "--beta (evaporation rate) must be in [0, 1]"),
                          (["--strategies", "7"], "strategy code '7' has unknown digit(s) 7")):
        with pytest.raises((UsageError, ModelError)) as e:
            MassConfig.from_args(p.parse_args(argv))
        assert str(e.value).startswith(message), str(e.value)
