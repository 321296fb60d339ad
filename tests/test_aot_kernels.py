"""The paper's path compiled ahead of time (world/aot_build.py, loaded by world/aot_kernels.py):
the same runs as numba's JIT, used only when it was built for these sources, this CPU and these
arguments, else the JIT."""

import json
import shutil
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

import pherocom
from pherocom.agent.vibit_rule import VibitRule
from pherocom.world import aot_build, aot_kernels, lockstep
from pherocom.world.mass import MassConfig, run_many, run_one
from pherocom.world.mass_run import lockstep_setup

CONFIGS = {
    "E4/12": dict(env="E4", robots=12, strategies="552", radius=13, steps=3000),
    "E1/3 222": dict(env="E1", robots=3, strategies="222", radius=6, steps=3000),
    "E4/100 buckets": dict(env="E4", robots=100, strategies="552", radius=13, steps=200),
    "faults": dict(env="E1", robots=6, strategies="552", radius=6, steps=3000, loss="0.3", fail=((1, 1000),),
                   join=((2, 500),)),
    "latency": dict(env="E1", robots=6, strategies="552", radius=6, steps=2000, latency=2),
    "unlimited exclusive": dict(env="E1", robots=5, strategies="552", radius=None, steps=2000, exclusive=True),
    "iaca": dict(env="E1", robots=5, strategies="552", iaca=True, steps=2000),
}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The build of these sources: make's, else one made here."""
    where = aot_kernels.folder()
    if where is None or not aot_build.current(where):
        where = tmp_path_factory.mktemp("aot")
        assert aot_build.build(where), (where / aot_kernels.FAILED).read_text()
    yield where
    aot_kernels.reload()


def _use(where, monkeypatch, mode="auto"):
    monkeypatch.setenv("PHEROCOM_AOT", mode)
    return aot_kernels.reload(where)


def _outputs(r):
    return (r.task_points, r.tp_steps, r.cellsteps, r.heatmaps, r.aggregations, r.cells_received, r.disseminations,
            r.lost, r.trails)


@pytest.mark.parametrize("name", CONFIGS)
def test_the_compiled_kernel_runs_as_the_jit(name, built, monkeypatch):
    cfg = MassConfig.of(**CONFIGS[name], record_trails=True)
    _use(built, monkeypatch)
    _, _, _, args = lockstep_setup(cfg, 7, np.zeros((cfg.n_steps, cfg.n_robots, 2), np.int16))
    assert aot_kernels.advance_for(args(1)) is not lockstep.advance  # this run calls the compiled kernel
    aot = run_one(cfg, 7)
    _use(built, monkeypatch, "off")
    assert not aot_kernels.using_aot()
    jit = run_one(cfg, 7)
    for a, b in zip(_outputs(aot), _outputs(jit), strict=True):
        assert np.array_equal(a, b) if a is not None else b is None


def test_the_paper_path_calls_the_compiled_kernel_and_others_the_jit(built, monkeypatch):
    _use(built, monkeypatch)
    for kw, compiled in ((dict(), True), (dict(vibit=VibitRule.from_json({"vibit": "sync"})), False), (dict(radio="los"), False)):
        cfg = MassConfig.of(env="E1", robots=3, strategies="552", radius=6, steps=10, **kw)
        _, _, _, args = lockstep_setup(cfg, 1, np.zeros((0, 3, 2), np.int16))
        assert (aot_kernels.advance_for(args(10)) is not lockstep.advance) == compiled, kw
    paper = MassConfig.of(env="E1", robots=3, strategies="552", radius=6, steps=10)
    _, _, _, args = lockstep_setup(paper, 1, np.zeros((0, 3, 2), np.int16), prof=np.zeros(16, np.int64))
    assert aot_kernels.advance_for(args(10)) is lockstep.advance  # bench --profile's counters: the JIT


def test_the_compiled_kernel_releases_the_gil(built, monkeypatch):
    """run_many's threads run seeds in parallel only if advance() lets go of the GIL, as the JIT's
    does: while the compiled kernel runs in one thread, this one keeps running Python (its longest
    pause is a fraction of the kernel's time; a held GIL would pause it for all of it)."""
    _use(built, monkeypatch)
    cfg = MassConfig.of(env="E4", robots=12, strategies="552", radius=13, steps=100_000)
    _, _, _, args = lockstep_setup(cfg, 1, np.zeros((0, 12, 2), np.int16))
    a = args(cfg.n_steps)
    kernel = aot_kernels.advance_for(a)
    assert kernel is not lockstep.advance
    span: list[float] = []

    def run():
        span.append(time.perf_counter())
        kernel(*a)
        span.append(time.perf_counter())

    t = threading.Thread(target=run)
    pauses, prev = [], time.perf_counter()
    t.start()
    while t.is_alive():
        now = time.perf_counter()
        if now - prev > 1e-3:
            pauses.append((prev, now))
        prev = now
    t.join()
    t_in, t_out = span
    longest = max([min(b, t_out) - max(p, t_in) for p, b in pauses] + [0.0])
    assert t_out - t_in > 0.1 and longest < 0.5 * (t_out - t_in), (longest, t_out - t_in)
    cfg = MassConfig.of(env="E4", robots=12, strategies="552", radius=13, steps=20_000)
    two = [r.cellsteps for r in run_many(replace(cfg, seeds=(1, 2)), workers=2)]
    assert all(np.array_equal(a, run_one(cfg, s).cellsteps) for a, s in zip(two, (1, 2), strict=True))


def _copy(built, dst):
    for f in built.iterdir():
        if f.is_file():
            shutil.copy(f, dst / f.name)
    return json.loads((dst / aot_kernels.INFO).read_text())


def _runs_the_jit(where, monkeypatch):
    why = _use(where, monkeypatch)
    assert not aot_kernels.using_aot()
    cfg = MassConfig.of(**CONFIGS["E1/3 222"])
    _, _, _, args = lockstep_setup(cfg, 1, np.zeros((0, 3, 2), np.int16))
    assert aot_kernels.advance_for(args(10)) is lockstep.advance
    return why


def test_a_missing_or_stale_build_runs_the_jit(built, tmp_path, monkeypatch, capsys):
    assert _runs_the_jit(tmp_path, monkeypatch).startswith("not built")
    info = _copy(built, tmp_path)
    assert _use(tmp_path, monkeypatch) == str(tmp_path) and aot_kernels.using_aot()  # the copy itself is good
    for stale, reason in (({"key": {**info["key"], "numpy": "1.0"}}, "built for"),
                          ({"cpu_flags": info["cpu_flags"] + ["no_such_feature"]}, "built for a CPU with no_such_feature"),
                          ({"advance": info["advance"][:-1]}, None)):
        (tmp_path / aot_kernels.INFO).write_text(json.dumps({**info, **stale}))
        why = _runs_the_jit(tmp_path, monkeypatch) if reason else None
        if reason:
            assert why.startswith(reason), why
        else:  # a build for other arguments' types is loaded but never called with these
            _use(tmp_path, monkeypatch)
            assert aot_kernels.using_aot()
            cfg = MassConfig.of(**CONFIGS["E1/3 222"])
            _, _, _, args = lockstep_setup(cfg, 1, np.zeros((0, 3, 2), np.int16))
            assert aot_kernels.advance_for(args(10)) is lockstep.advance
    assert capsys.readouterr().err == ""  # quiet unless asked or a build failed


def test_a_failed_build_says_so_once_and_runs_the_jit(built, tmp_path, monkeypatch, capsys):
    _copy(built, tmp_path)
    (tmp_path / aot_kernels.FAILED).write_text("Traceback ...")
    assert _runs_the_jit(tmp_path, monkeypatch).startswith("the build failed")
    run_one(MassConfig.of(**CONFIGS["E1/3 222"]), 1)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the build failed" in err and aot_kernels.FAILED in err


def test_other_sources_or_a_numba_codegen_setting_run_the_jit(built, monkeypatch, capsys):
    monkeypatch.setattr(pherocom, "source_hash", lambda: "0123456789abcdef")  # an edited file: another folder
    assert aot_kernels.folder() is None
    monkeypatch.setenv("PHEROCOM_AOT", "verbose")
    assert aot_kernels.reload().startswith("not built")
    assert "numba's JIT kernels: not built" in capsys.readouterr().err
    monkeypatch.setenv("NUMBA_CPU_NAME", "generic")
    assert _runs_the_jit(built, monkeypatch) == "NUMBA_CPU_NAME is set"


def test_the_build_key_reads_numbas_version_from_its_metadata_imported_or_not():
    """A build made with numba loaded (aot_build) is the build a run without numba looks for."""
    from importlib.metadata import version

    import numba

    assert aot_kernels.build_key()["numba"] == version("numba") == numba.__version__
    assert aot_kernels._dist_version("numpy") == version("numpy") == np.__version__
