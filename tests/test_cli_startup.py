"""`pherocom COMMAND` builds and imports only COMMAND's module: short runs do not pay the others' start-up."""

import subprocess
import sys

import pytest

from pherocom.deploy import cli, commands

# the libraries of the swarm, the viewer, the sweeps' cluster, tuning and the pictures
HEAVY = ("matplotlib", "zenoh", "rerun", "pymunk", "dask", "distributed", "optuna", "nacl")


def _subparsers(parser):
    (action,) = [a for a in parser._actions if a.dest == "command"]
    return action.choices


def test_registry_names_every_command_of_its_module_in_order():
    whole = list(_subparsers(cli.build_parser()))
    assert whole == [name for _mod, _fn, names in commands.REGISTRY for name in names]


@pytest.mark.parametrize("command", [n for _m, _f, names in commands.REGISTRY for n in names if not n.startswith("_")])
def test_one_command_parser_is_the_whole_trees(command):
    whole, one = _subparsers(cli.build_parser())[command], _subparsers(cli.build_parser(command))[command]
    assert one.format_help() == whole.format_help() and one._defaults == whole._defaults


def test_a_mass_run_without_pictures_imports_no_heavy_library(tmp_path):
    code = ("import sys\nfrom pherocom.deploy.cli import main\n"
            "a = ['mass', '--steps', '20', '--seeds', '1', '--workers', '1']\n"
            f"assert main([*a, '--json']) == 0 and main([*a, '--out', {str(tmp_path / 'run')!r}, '--no-plots']) == 0\n"
            f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1] == "[]"
    assert (tmp_path / "run" / "summary.json").exists() and not list((tmp_path / "run").glob("*.png"))


@pytest.mark.parametrize("given", [None, "3"])
def test_pherocom_runs_openblas_on_one_thread_unless_the_user_says_otherwise(given):
    """numpy's OpenBLAS threads spin while numpy loads (~0.1 s of CPU a process): the command starts
    numpy with one, and the processes it starts inherit it; a user's OPENBLAS_NUM_THREADS stays."""
    import os

    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"} | (
        {"OPENBLAS_NUM_THREADS": given} if given else {})
    code = ("import os, subprocess, sys\nimport pherocom.deploy.cli\nimport numpy\n"
            "print(os.environ['OPENBLAS_NUM_THREADS'], subprocess.run([sys.executable, '-c', "
            "'import os; print(os.environ[\"OPENBLAS_NUM_THREADS\"])'], capture_output=True, text=True).stdout.strip())")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == [given or "1"] * 2
