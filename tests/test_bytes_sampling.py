"""The byte count's sampling error as ``pherocom mass`` states it (world/mass_summary.sampling_se):
over many seeds, a sampled run's mean bytes per dissemination misses the same run counted in full
by about the stated standard error (z-scores of mean square near 1), and the text says it."""

from __future__ import annotations

import numpy as np
from pherocom.world.mass import MassConfig, run_one
from pherocom.world.mass_summary import sampling_se

SEEDS = 40
EVERY = 8


def test_stated_sampling_error_matches_the_miss():
    z = []
    for seed in range(1, SEEDS + 1):
        runs = {k: run_one(MassConfig.of(env="E1", robots=3, strategies="552", radius=6, steps=1000,
                                         bytes_every=k), seed) for k in (1, EVERY)}
        full, part = runs[1], runs[EVERY]
        assert np.array_equal(full.cells_received, part.cells_received)  # counting changes nothing else
        truth = full.vibit["bytes_per_dissemination_unsigned"]
        se = sampling_se([(part.vibit, int(part.disseminations.sum()))])
        assert se > 0 and sampling_se([(full.vibit, int(full.disseminations.sum()))]) == 0.0
        z.append((part.vibit["bytes_per_dissemination_unsigned"] - truth) / se)
    # the mean of 40 squared z-scores: chi-square(40) / 40, 99 % of it within [0.52, 1.59]
    ms = float(np.mean(np.square(z)))
    assert 0.52 < ms < 1.59, (ms, z)
    assert abs(float(np.mean(z))) < 3 / SEEDS ** 0.5  # and no bias: the mean z within 3 of its se


def test_mass_prints_the_bytes_and_their_errors(capsys):
    from pherocom.deploy.cli import main

    assert main(["mass", "--env", "E1", "--robots", "3", "--steps", "1500", "--seeds", "2", "--bytes-every", "8",
                 "--no-plots"]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("bytes"))
    assert "per dissemination signed" in line and "se " in line and "1 in 8 counted: sampling se" in line
