"""transport.control: one Command from ctl's words, the scheduling flags and ctl's JSON payload;
invalid input refused with one line naming the flag or the command. No process started."""

from __future__ import annotations

import json

import pytest

from pherocom.agent.errors import UsageError
from pherocom.transport.control import FLAGS, OPS, Command, Fault


@pytest.mark.parametrize("words, want", [
    (["kill", "2"], Command("kill", robot=2)),
    (["resume", " 3 "], Command("resume", robot=3)),
    (["restart", "0"], Command("restart", robot=0)),
    (["pause", "1"], Command("pause", robot=1, seconds=0.0)),
    (["pause", "1", "2.5"], Command("pause", robot=1, seconds=2.5)),
    (["add"], Command("add", n=1)),
    (["add", "4"], Command("add", n=4)),
    (["loss", "ge:0.05,0.2"], Command("loss", spec="ge:0.05,0.2")),
    (["loss", "none"], Command("loss", spec="none")),
    (["partition", "1, 0/2"], Command("partition", spec="0,1/2")),  # canonical form
    (["heal"], Command("partition", spec="")),
    (["stop"], Command("stop")),
    (["status"], Command("status")),
])
def test_ctl_words_and_their_payload_round_trip(words, want):
    got = Command.from_ctl(words)
    assert got == want
    payload = json.loads(json.dumps(got.payload()))  # what travels on ctl/<op>
    assert Command.from_payload(got.op, payload) == got


@pytest.mark.parametrize("flag, text, want", [
    ("--kill", "1@10", Fault(10.0, Command("kill", robot=1))),
    ("--restart", "0@2.5", Fault(2.5, Command("restart", robot=0))),
    ("--add", "3@8", Fault(8.0, Command("add", n=3))),
    ("--pause", "1@5:3", Fault(5.0, Command("pause", robot=1, seconds=3.0))),
    ("--loss-at", "ge:0.3,0.3,0,0.9@2", Fault(2.0, Command("loss", spec="ge:0.3,0.3,0,0.9"))),
    ("--partition", "0,1/2@10", Fault(10.0, Command("partition", spec="0,1/2"))),
    ("--partition", "0/1,2,3@0.5:2", Fault(0.5, Command("partition", spec="0/1,2,3", seconds=2.0))),
])
def test_flags_parse_into_the_same_commands(flag, text, want):
    got = Command.from_flag(flag, text)
    assert got == want
    assert Fault.from_json(json.loads(json.dumps(got.to_json()))) == got
    assert got.flag_text.startswith(flag + " ")


def test_a_flag_and_ctl_words_give_one_command():
    assert Command.from_flag("--pause", "1@5:3").command == Command.from_ctl(["pause", "1", "3"])
    assert Command.from_flag("--loss-at", "0.3@1").command == Command.from_ctl(["loss", "0.3"])
    assert Command.from_flag("--add", "2@1").command == Command.from_payload("add", {"n": 2})


@pytest.mark.parametrize("words, message", [
    (["kill", "x"], "kill: robot 'x' is not a robot id (0, 1, ...)"),
    (["kill", "\u00b2"], "kill: robot '²' is not a robot id (0, 1, ...)"),
    (["pause", "1", "-1"], "pause: seconds must be >= 0 (0 = until resume), got -1"),
    (["pause", "1", "soon"], "pause: 'soon' is not a number of seconds"),
    (["add", "0"], "add: N must be >= 1"),
    (["loss", "7"], "loss: loss probability must be in [0, 1], got 7 (in loss spec '7')"),
    (["partition", "0,,1"], "partition: partition '0,,1': '' is not a robot id (expected groups like 0,1/2)"),
    (["kill"], "kill takes ROBOT"),
    (["pause"], "pause takes ROBOT [SECONDS]"),
    (["stop", "now"], "stop takes no arguments"),
    (["teleport", "1"], "unknown control command 'teleport'"),
])
def test_invalid_ctl_words(words, message):
    with pytest.raises(UsageError) as e:
        Command.from_ctl(words)
    assert str(e.value).startswith(message), str(e.value)


@pytest.mark.parametrize("flag, text, message", [
    ("--kill", "x@3", "--kill 'x@3': robot 'x' is not a robot id"),
    ("--kill", "3", "--kill '3': expected VALUE@SECONDS"),
    ("--kill", "@3", "--kill '@3': expected VALUE@SECONDS"),
    ("--restart", "1@-2", "--restart '1@-2': seconds must be >= 0, got -2"),
    ("--restart", "1@soon", "--restart '1@soon': 'soon' is not a number of seconds"),
    ("--pause", "1@2", "--pause '1@2': expected ROBOT@SECONDS:DURATION"),
    ("--add", "0@2", "--add '0@2': N must be a whole number in 1..1024"),
    ("--loss-at", "2@5", "--loss-at '2@5': loss probability must be in [0, 1]"),
    ("--partition", "0,1/2", "--partition '0,1/2': expected GROUPS@SECONDS[:DURATION], e.g. 0,1/2@10:30"),
    ("--partition", "0,1/1@2", "--partition '0,1/1@2': partition '0,1/1': robot 1 is in two groups"),
    ("--partition", "@2", "--partition '@2': name the groups"),
    ("--partition", "0/2@2:-1", "--partition '0/2@2:-1': seconds must be >= 0"),
])
def test_invalid_flags(flag, text, message):
    with pytest.raises(UsageError) as e:
        Command.from_flag(flag, text)
    assert str(e.value).startswith(message), str(e.value)


@pytest.mark.parametrize("op, payload, message", [
    ("kill", {}, "kill: robot None is not a robot id"),
    ("kill", {"robot": True}, "kill: robot True is not a robot id"),
    ("kill", {"robot": -1}, "kill: robot -1 is not a robot id"),
    ("add", {"n": "many"}, "add: N must be >= 1"),
    ("loss", {"spec": "2"}, "loss: loss probability must be in [0, 1]"),
    ("heal", {}, "unknown control command 'heal'"),
    ("teleport", {}, "unknown control command 'teleport'"),
])
def test_invalid_payloads(op, payload, message):
    """What reaches the launcher over the network is checked by the same code as ctl's words."""
    with pytest.raises(UsageError) as e:
        Command.from_payload(op, payload)
    assert str(e.value).startswith(message), str(e.value)


def test_robot_bounds_of_a_run():
    assert Command("kill", robot=2).check_robots(3) == Command("kill", robot=2)
    with pytest.raises(UsageError, match=r"^--kill: robot 5 out of range: this run has robots 0..2$"):
        Command("kill", robot=5).check_robots(3, "--kill")
    with pytest.raises(UsageError, match=r"^partition: robot 5 out of range"):
        Command.from_ctl(["partition", "0,5/2"]).check_robots(3)


def test_the_vocabulary_is_spelled_once():
    assert list(OPS) == ["status", "kill", "resume", "restart", "pause", "add", "loss", "partition", "heal", "stop"]
    assert FLAGS == {"--kill": "kill", "--restart": "restart", "--pause": "pause", "--add": "add",
                     "--loss-at": "loss", "--partition": "partition"}
    with pytest.raises(UsageError):
        Command("heal")  # ctl's word only: the command is a partition with no groups
    assert Command.from_flag("--pause", "1@2:3").command.arg == [1, 3.0]  # as summary.json lists events
    assert Command("add", n=2).arg == 2 and Command("partition", spec="").arg == "" and Command("stop").arg is None
