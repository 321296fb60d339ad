"""bench --profile's phases are CPU figures: the counter's wall cycles scaled by the run's CPU share."""

import pytest

from pherocom.tools.bench_mass import profile_one
from pherocom.world.mass import MassConfig


@pytest.mark.slow  # 31 s with a cold numba cache: the counted kernel is compiled for it alone (make test-slow)
def test_phases_are_cpu_figures_that_add_up_to_the_profiled_total():
    cfg = MassConfig.of(env="E1", robots=3, strategies="552", radius=6, steps=3000, seeds=(1,)).validate()
    row = profile_one(cfg, 1)
    assert 0 < row["profiled_cpu_share"] <= 1
    assert abs(sum(row["phases_ns"].values()) - row["profiled_ns"]) < 1
    assert row["phases_ns"]["decision"] > 0 and row["phases_ns"]["send_rule"] == 0
    # a preempted run's wall cycles would exceed its CPU time many times over on a loaded machine
    assert row["profiled_ns"] < 4 * row["unprofiled_ns"]


def test_unprofiled_figure_is_the_steps_alone_without_the_runs_set_up(monkeypatch):
    """A short run's set-up (state, summaries: ~6 ms at E4/12) would add ~2,500 ns to each of its
    2,400 robot-steps: the figure subtracts a 1-step run's CPU, the smaller of the two around it.
    The clock is a fake one the runs advance by a set-up and a per-step cost, so the arithmetic is
    checked exactly and no machine's speed enters the test."""
    from pherocom.tools import bench_mass

    clock = [0.0]
    setups = iter([0.0062, 0.0060, 0.0058])   # one-step run, the run, one-step run

    def fake_run(cfg, seed):
        clock[0] += next(setups) + cfg.steps * 1e-6
        return ("result", cfg.steps, seed)

    monkeypatch.setattr(bench_mass, "run_one", fake_run)
    monkeypatch.setattr(bench_mass.time, "thread_time", lambda: clock[0])
    cfg = MassConfig.of(env="E4", robots=12, strategies="552", radius=13, steps=200, seeds=(1,)).validate()
    res, cpu = bench_mass._kernel_cpu(cfg, 1)
    assert res == ("result", 200, 1)
    # the run's set-up and 200 steps, less the cheaper one-step run's set-up and step
    assert cpu == pytest.approx(0.0060 + 200e-6 - (0.0058 + 1e-6))


def test_unprofiled_figure_of_a_real_run_is_its_own_result():
    from pherocom.tools.bench_mass import _kernel_cpu

    cfg = MassConfig.of(env="E4", robots=12, strategies="552", radius=13, steps=200, seeds=(1,)).validate()
    res, cpu = _kernel_cpu(cfg, 1)
    assert res.steps == 200 and cpu >= 0
