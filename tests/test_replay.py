"""``--replay authors``: the authors' published E1 runs, seed for seed, and what replay refuses.

The full check (all 100 runs at r_t = unlimited, 0, 6 and 20, and the paper's
table for 552) is marked slow: `make test-slow`. The default suite checks a few
runs at every other r_t, the command line and the refusals.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

from pherocom.deploy.cli import main
from pherocom.world.mass import MassConfig, run_many
from pherocom.world.published_seeds import RUNS, published
from pherocom.world.reference import lookup

FULL_RADII = (None, 0, 6, 20)  # None = unlimited range
OTHER_RADII = tuple(r for r in range(21) if r not in FULL_RADII)


def replayed(code: str, radius: int | None, seeds: tuple[int, ...]) -> list:
    cfg = MassConfig.of(env="E1", robots=3, strategies=code, radius=radius, seeds=seeds, replay="authors")
    return list(run_many(cfg, workers=2))


def differing(code: str, radius: int | None, seeds: tuple[int, ...]) -> list[tuple[int, int, int]]:
    """(seed, ours, theirs) for every replayed run that is not the authors' number."""
    pub = published(code, radius)
    return [(r.seed, r.task_points, pub[r.seed - 1]) for r in replayed(code, radius, seeds)
            if r.task_points != pub[r.seed - 1]]


@pytest.mark.slow
@pytest.mark.parametrize("code", ["222", "555"])
@pytest.mark.parametrize("radius", FULL_RADII, ids=lambda r: f"r{'inf' if r is None else r}")
def test_every_published_run(code, radius):
    assert differing(code, radius, tuple(range(1, RUNS + 1))) == []


@pytest.mark.parametrize("code", ["222", "555"])
@pytest.mark.parametrize("radius", OTHER_RADII, ids=lambda r: f"r{r}")
def test_a_few_runs_at_every_other_radius(code, radius):
    seeds = tuple(1 + (radius + 33 * k) % RUNS for k in range(3))  # different runs at each radius
    assert differing(code, radius, seeds) == []


@pytest.mark.slow
@pytest.mark.parametrize("radius", [None, 0, 6], ids=["rinf", "r0", "r6"])
def test_mixed_swarm_552_equals_the_papers_table(radius):
    """552 was published as means only; 100 exact runs give them to the last printed digit,
    and the communication counters too (the paper's convention is the lockstep engine's)."""
    res = replayed("552", radius, tuple(range(1, RUNS + 1)))
    ref = lookup("E1", 3, "552", radius)
    tps = [r.task_points for r in res]
    mean = sum(tps) / RUNS
    sd = (sum((t - mean) ** 2 for t in tps) / (RUNS - 1)) ** 0.5
    assert (round(mean, 2), round(sd, 2)) == (ref.task_points_mean, ref.task_points_sd)
    assert round(sum(int(r.aggregations.sum()) for r in res) / RUNS, 1) == ref.aggregations_mean
    assert round(sum(int(r.cells_received.sum()) for r in res) / RUNS, 1) == ref.cells_received_mean


def test_cli_json_reports_the_published_runs():
    p = subprocess.run([sys.executable, "-m", "pherocom", "mass", "--replay", "authors", "--strategies", "555",
                        "--radius", "inf", "--seeds", "3", "--seed-start", "99", "--json"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["replay"] == "authors" and s["seeds"] == [99, 100, 101]
    assert s["task_points"]["per_seed"][:2] == list(published("555", None)[98:])
    assert s["published"] == {"compared": 2, "matches": 2, "per_seed": list(published("555", None)[98:]),
                              "differ": []}  # run 101 was never published


def test_shorter_runs_are_a_prefix_and_compare_with_nothing(capsys):
    full = replayed("222", 6, (1,))[0]
    short = MassConfig.of(env="E1", robots=3, strategies="222", radius=6, steps=2000, replay="authors")
    r = list(run_many(short, workers=1))[0]
    assert r.task_points == sum(int(s) < 2000 for s in full.tp_steps)  # step 2000's marks are the last, unchecked
    assert main(["mass", "--replay", "authors", "--strategies", "222", "--steps", "2000", "--seeds", "1",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["published"] is None


def test_sweep_replay_stores_the_published_runs(tmp_path, capsys):
    wide = tmp_path / "w.csv"
    assert main(["sweep", "--env", "E1", "--strategies", "222", "--radii", "3", "--replay", "authors", "--seeds",
                 "4", "--store", str(tmp_path / "s.sqlite"), "--csv", str(wide), "--no-progress"]) == 0
    rows = list(csv.reader(wide.open()))
    assert rows[0] == ["seed", "E1_3_222_r3_authors"]
    assert [int(v) for _, v in rows[1:]] == list(published("222", 3)[:4])


REFUSED = [
    (["mass", "--env", "E2"], "E1 only"),
    (["mass", "--env", "E4"], "E1 only"),
    (["mass", "--map", "MAP"], "E1 only"),
    (["mass", "--robots", "4"], "3 robots only"),
    (["mass", "--iaca"], "no IACA-DI"),
    (["bench"], "E1 only"),  # bench's default is E4
    (["sweep", "--env", "E1", "--radii", "6", "--iaca"], "no IACA-DI"),
    (["sweep", "--env", "E1,E3"], "E1 only"),
    (["sweep", "--env", "E1", "--robots", "3,12"], "3 robots only"),
]


@pytest.mark.parametrize("argv,why", REFUSED, ids=lambda a: " ".join(a) if isinstance(a, list) else "")
def test_refused_with_one_line_and_status_2(argv, why, tmp_path, capsys):
    (tmp_path / "m.txt").write_text("#####\n#...#\n#####\n")
    argv = [str(tmp_path / "m.txt") if a == "MAP" else a for a in argv]
    if argv[0] == "sweep":
        argv += ["--store", str(tmp_path / "s.sqlite")]
    assert main([*argv, "--replay", "authors", "--seeds", "2"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and why in err and "--replay authors" in err, err
    assert not (tmp_path / "s.sqlite").exists()  # refused before anything ran or was stored


def test_refusal_from_the_shell_has_no_traceback():
    p = subprocess.run([sys.executable, "-m", "pherocom", "mass", "--replay", "authors", "--robots", "12"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr == "pherocom mass: error: --replay authors runs 3 robots only (the authors' E1 runs), not 12\n"
