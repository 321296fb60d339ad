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


def test_unprofiled_figure_is_the_steps_alone_without_the_runs_set_up():
    """A short run's set-up (state, summaries: ~6 ms at E4/12) would add ~2,500 ns to each of its
    2,400 robot-steps; the kernel's steps cost ~500 here."""
    from pherocom.tools.bench_mass import _kernel_cpu

    cfg = MassConfig.of(env="E4", robots=12, strategies="552", radius=13, steps=200, seeds=(1,)).validate()
    res, cpu = _kernel_cpu(cfg, 1)
    assert res.steps == 200
    assert 0 < cpu * 1e9 / (200 * 12 - 12) < 1500
