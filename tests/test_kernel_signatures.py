"""One compiled kernel per kind of run: an empty numba cache (a new machine, CI's clean clone) pays
each distinct signature of advance() once, about 10-20 s of CPU each, so callers must not add any."""

from numba.core import types

from pherocom.world import aot_kernels, lockstep
from pherocom.world.mass import MassConfig, run_one

import test_mass_scale


def test_a_whole_run_and_a_mass_run_share_advances_signature(monkeypatch):
    monkeypatch.setenv("PHEROCOM_AOT", "off")  # the mass run through numba's dispatcher, not the compiled module
    aot_kernels.reload()
    try:
        cfg = MassConfig.of(env="E1", robots=3, strategies="552", radius=6, iaca=False, steps=50)
        run_one(cfg, 1)
        test_mass_scale._whole_run(cfg, 1)
    finally:
        monkeypatch.delenv("PHEROCOM_AOT")
        aot_kernels.reload()
    omitted = [s for s in lockstep.advance.signatures if any(isinstance(t, types.Omitted) for t in s)]
    assert not omitted
