"""A mass run the compiled-ahead kernel serves never imports numba (agent/jit.py defers it); a run it
does not serve imports numba and runs the JIT, with the same results."""

import json
import os
import subprocess
import sys

import pytest

from pherocom.world import aot_build, aot_kernels

PAPER = ["mass", "--env", "E4", "--robots", "12", "--strategies", "552", "--radius", "13", "--steps", "400",
         "--seeds", "2", "--json"]
# the command, then whether numba is loaded; clocks dropped from the summary
_RUN = """import json, sys
from pherocom.deploy.cli import main
import contextlib, io
out = io.StringIO()
with contextlib.redirect_stdout(out):
    status = main(sys.argv[1:])
d = json.loads(out.getvalue())
for k in ("wall_seconds", "robot_steps_per_second"):
    d.pop(k)
print(json.dumps({"status": status, "numba": "numba" in sys.modules, "llvmlite": "llvmlite" in sys.modules,
                  "summary": d}))
"""


@pytest.fixture(scope="module")
def built():
    """The build of these sources in their own folder (where a run looks), as ``make kernels`` does."""
    if aot_build.main([]) != 0:
        pytest.skip("the compiled-ahead build failed here")  # the JIT serves every run; tested elsewhere
    assert aot_build.current(aot_kernels.folder())


def _run(args, tmp_path, **env) -> dict:
    e = {k: v for k, v in os.environ.items() if k != "PHEROCOM_AOT"} | env
    p = subprocess.run([sys.executable, "-c", _RUN, *args], capture_output=True, text=True, env=e, cwd=tmp_path,
                       timeout=600)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def test_a_paper_path_run_never_imports_numba_and_matches_the_jit(built, tmp_path):
    aot = _run(PAPER, tmp_path)
    jit = _run(PAPER, tmp_path, PHEROCOM_AOT="off")
    assert aot["status"] == jit["status"] == 0
    assert not aot["numba"] and not aot["llvmlite"]
    assert jit["numba"]  # the run off the compiled path imported numba for its kernels
    assert aot["summary"] == jit["summary"]
    assert min(aot["summary"]["aggregations"]["per_seed"]) > 0  # runs that did something


def test_a_run_off_the_compiled_path_runs_the_jit(built, tmp_path):
    args = ["mass", "--env", "E1", "--robots", "3", "--strategies", "552", "--radius", "6", "--steps", "300",
            "--seeds", "1", "--vibit", "sync", "--json"]
    sync = _run(args, tmp_path)
    assert sync["status"] == 0 and sync["numba"]
    assert sync["summary"] == _run(args, tmp_path, PHEROCOM_AOT="off")["summary"]


_STAND_INS = """import sys
from pherocom.agent import jit, pheromone
from pherocom.world import lockstep
before = "numba" in sys.modules, jit.loaded(), type(lockstep.advance).__name__
v = pheromone.window(5, 5, 2, 8, 8)
from numba.core.registry import CPUDispatcher
print(before, v == pheromone.window.py_func(5, 5, 2, 8, 8), isinstance(lockstep.advance, CPUDispatcher),
      isinstance(pheromone.window, CPUDispatcher), sum(pheromone.window.stats.cache_misses.values()) == 0)
"""


def test_kernels_are_numbas_own_dispatchers_once_one_is_called(tmp_path):
    """Importing the kernels' modules imports no numba; a kernel's first call puts numba's dispatchers in
    every module, and the on-disk cache serves a second process (it compiles nothing)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    outs = [subprocess.run([sys.executable, "-c", _STAND_INS], capture_output=True, text=True, env=env,
                           timeout=600) for _ in range(2)]
    assert [p.returncode for p in outs] == [0, 0], outs[0].stderr + outs[1].stderr
    first, second = (p.stdout.split() for p in outs)
    assert "".join(first[:3]) == "(False,False,'Kernel')"
    assert first[3:6] == ["True", "True", "True"]
    assert first[6] == "False" and second[6] == "True"  # compiled by the first process, loaded by the second


_FIRST_USE = """import pickle, sys, threading
from pherocom.agent import jit, pheromone
from pherocom.world import lockstep
real_make = jit.Kernel._make
fails = [1]
def make_once_failing(self):
    if fails and self.py_func is pheromone.window.py_func:
        fails.pop()
        raise RuntimeError("no locator")
    return real_make(self)
jit.Kernel._make = make_once_failing
try:
    pheromone.window(5, 5, 2, 8, 8)
    print("no error")
except RuntimeError as e:
    print("first use failed:", e)
print(jit.loaded(), type(lockstep.advance).__name__)
k = pickle.loads(pickle.dumps(pheromone.window))  # a stand-in pickles by name
print(k is pheromone.window)
want = pheromone.window.py_func(5, 5, 2, 8, 8)
go = threading.Barrier(4)
got = []
def first_call():
    go.wait()
    got.append(pheromone.window(5, 5, 2, 8, 8) == want and lockstep.advance.__class__.__name__ == "CPUDispatcher")
ts = [threading.Thread(target=first_call) for _ in range(4)]
for t in ts: t.start()
for t in ts: t.join()
print(jit.loaded(), got)
"""


def test_a_failed_first_use_leaves_nothing_half_made_and_threads_wait_for_the_real_kernels(tmp_path):
    """A first use that fails (numba cannot make one dispatcher) raises and leaves every stand-in as it
    was; the next first use, from four threads at once, gives each the real dispatchers' result."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    p = subprocess.run([sys.executable, "-c", _FIRST_USE], capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines() == ["first use failed: no locator", "False Kernel", "True",
                                     "True [True, True, True, True]"]
