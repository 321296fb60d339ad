"""A results store written before the sweep's setups were built from MassConfig still opens whole.

tests/fixtures/sweep_store_7fb9ff0.sqlite was written by commit 7fb9ff0's ``pherocom sweep`` with
the commands below (2 seeds, 150 steps: 39 setups, 76 runs): every part of a setup key (robots,
strategies, each kind of radius, steps, beta, the authors' replay, Bernoulli and Gilbert-Elliott
loss, latency, fail, join, the three ViBIT rules with their parameters, qbits, frame loss, the
radio models, the environment's defaults). The same commands today must find every run stored
and run nothing, and leave the store's setups as they were.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

from pherocom.deploy.cli import build_parser, main
from pherocom.tools.sweep_cmd import _sweep_setups

FIXTURE = Path(__file__).parent / "fixtures" / "sweep_store_7fb9ff0.sqlite"
SHORT = ["--env", "E1", "--seeds", "2", "--steps", "150"]
COMMANDS = [
    ["--env", "E1", "--radii", "0,6,inf", "--iaca", "--robots", "2,3", "--strategies", "552,222", "--seeds", "2",
     "--steps", "150", "--beta", "0.01"],
    [*SHORT, "--radii", "6", "--loss", "0,0.1", "--loss", "ge:0.1,0.3", "--latency", "0,2", "--fail", "1@50"],
    [*SHORT, "--radii", "6", "--join", "1@50"],
    [*SHORT, "--radii", "6", "--vibit", "full,delta,sync", "--qbits", "10", "--frame-loss", "0,0.1",
     "--delta-period", "20"],
    [*SHORT, "--radii", "6", "--vibit", "sync,delta", "--delta-repeat", "3", "--delta-gap", "40"],
    [*SHORT, "--radii", "6", "--radio", "disc,los,multiwall"],
    [*SHORT, "--radii", "inf", "--radio", "los"],
    [*SHORT, "--robots", "3", "--strategies", "222", "--radii", "6,inf", "--replay", "authors"],
    ["--env", "E1,E4", "--radii", "6", "--seeds", "1"],
]


def _rows(path: Path, table: str) -> list[tuple]:
    with sqlite3.connect(path) as c:
        return sorted(c.execute(f"SELECT * FROM {table}").fetchall())


def test_an_old_store_opens_with_every_run_already_stored(tmp_path, capsys):
    store = tmp_path / "old.sqlite"
    shutil.copy(FIXTURE, store)
    setups_before = _rows(store, "setups")
    keys: set[str] = set()
    for cmd in COMMANDS:
        assert main(["sweep", *cmd, "--store", str(store), "--no-progress", "--json"]) == 0, cmd
        out = json.loads(capsys.readouterr().out)
        o = out["outcome"]
        assert (o["executed"], o["skipped"], o["complete"]) == (0, o["planned"], True), (cmd, o)
        keys |= set(out["setups"])
    assert len(keys) == len(setups_before) == 39  # each stored setup is one of today's, none is new
    assert _rows(store, "setups") == setups_before
    with sqlite3.connect(store) as c:
        assert c.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 76


def test_todays_setups_describe_the_stored_ones_column_for_column():
    """The setups table (env, robots, strategies, radius, steps, beta) is what --csv headers and the
    report read back: a setup built today must give the stored row of its key."""
    with sqlite3.connect(FIXTURE) as c:
        stored = {r[0]: r[1:] for r in c.execute("SELECT key, env, robots, strategies, radius, steps, beta FROM setups")}
    seen = {}
    for cmd in COMMANDS:
        for s in _sweep_setups(build_parser().parse_args(["sweep", *cmd]))[0]:
            d = s.as_dict()
            seen[s.key] = (d["env"], d["robots"], d["strategies"], d["radius"], d["steps"], d["beta"])
    assert seen == stored
