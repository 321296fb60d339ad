"""transport.wire_quant.code skips its exp where the rounding it undoes cannot have happened: the
codes stay those of the plain formula, also on values a few ulps around every code's threshold."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from pherocom.agent.params import PSI_MAX, PSI_MIN
from pherocom.transport.wire_quant import QBITS_MAX, QBITS_MIN, code, log_step


@njit
def plain(v, step, qmax):
    """The code as docs/wire.md states it: floor of the log, then undo a float round-up."""
    v = min(max(v, PSI_MIN), PSI_MAX)
    q = int(min(max(math.floor(math.log(v / PSI_MIN) / step), 0.0), float(qmax)))
    if min(PSI_MIN * math.exp(q * step), PSI_MAX) > v:
        q -= 1
    return q


@njit
def mismatches(vals, step, qmax):
    bad = 0
    for v in vals:
        bad += code(v, step, qmax) != plain(v, step, qmax)
    return bad


def near_thresholds(qbits: int, rng) -> np.ndarray:
    """Values within 4 ulps of the thresholds of 20,000 codes, the ends, and outside the range."""
    qmax = (1 << qbits) - 1
    qs = np.unique(np.concatenate([rng.integers(0, qmax + 1, 20_000), [0, 1, qmax - 1, qmax]]))
    t = np.minimum(PSI_MIN * np.exp(qs * log_step(qbits)), PSI_MAX)
    vals, down, up = [t], t, t
    for _ in range(4):
        down, up = np.nextafter(down, 0), np.nextafter(up, 1)
        vals += [down, up]
    return np.concatenate(vals + [np.array([0.0, PSI_MIN, PSI_MAX, 2.0, -1.0, np.nextafter(PSI_MIN, 1)])])


@pytest.mark.parametrize("qbits", [QBITS_MIN, 10, 12, 14, 16, 20, QBITS_MAX])
def test_codes_are_the_plain_formulas(qbits):
    rng = np.random.default_rng(qbits)
    step, qmax = log_step(qbits), (1 << qbits) - 1
    spread = PSI_MIN * np.exp(rng.random(200_000) * math.log(PSI_MAX / PSI_MIN))
    for vals in (spread, near_thresholds(qbits, rng)):
        assert mismatches(vals, step, qmax) == 0, qbits
