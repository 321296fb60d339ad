"""Log quantisation of pheromone values for the ViBIT wire format (docs/wire.md, "Payload").

Every value v in [PSI_MIN, PSI_MAX] becomes the code q = floor(ln(v / PSI_MIN) / step), rounded
DOWN (a receiver never sees more pheromone than the sender had); one kernel (:func:`code`) gives
the encoder and the mass engine's byte count (world/vibit_bytes.py) the same codes to the last bit.
"""

from __future__ import annotations

import math

import numpy as np
from pherocom.agent.jit import njit

from pherocom.agent.params import PSI_MAX, PSI_MIN

QBITS_MIN, QBITS_MAX = 8, 24
DEFAULT_QBITS = 14  # max relative error 7.0e-4 (see qbits_for)
_NEAR = 1e-4  # of a code: where :func:`code` checks its rounding with an exp


def log_step(qbits: int) -> float:
    """ln-space width of one code; the max relative error is ``1 - exp(-log_step)``.

    >>> [round(max_rel_error(b), 7) for b in (12, 14, 16)]
    [0.0028075, 0.0007025, 0.0001757]
    """
    return math.log(PSI_MAX / PSI_MIN) / ((1 << qbits) - 1)


def max_rel_error(qbits: int) -> float:
    """Largest relative error of CODEC_LOG (values only ever round down)."""
    return -math.expm1(-log_step(qbits))


def qbits_for(beta: float, steps: float = 1.0) -> int:
    """Fewest bits whose error is below ``steps`` evaporation steps at rate ``beta``.

    One step of evaporation lowers psi by the factor (1 - beta), so an error of
    ``steps`` steps is a relative error of 1 - (1 - beta)**steps.

    >>> qbits_for(0.001), qbits_for(0.005), qbits_for(0.001, steps=0.2)
    (14, 12, 16)
    """
    if not (0 < beta < 1) or not steps > 0:
        raise ValueError(f"need 0 < beta < 1 and steps > 0, got beta={beta}, steps={steps}")
    target = -math.expm1(steps * math.log1p(-beta))
    for b in range(QBITS_MIN, QBITS_MAX + 1):
        if max_rel_error(b) <= target:
            return b
    return QBITS_MAX



def quantise(v: np.ndarray, qbits: int) -> np.ndarray:
    """Codes of concentrations in [PSI_MIN, PSI_MAX], rounded down (see module doc).

    >>> q = quantise(np.array([1e-5, 0.5, 1.0]), 16)
    >>> [int(c) for c in q], bool(np.all(dequantise(q, 16) <= [1e-5, 0.5, 1.0]))
    ([0, 61589, 65535], True)
    """
    v = np.asarray(v, dtype=np.float64)
    q = np.empty(v.shape, np.int64)
    quantise_into(v.reshape(-1), log_step(qbits), (1 << qbits) - 1, q.reshape(-1))
    return q


@njit(cache=True, nogil=True)
def quantise_into(v, step, qmax, q):
    """The codes of ``v`` into ``q`` (1-D); one kernel for the encoder and the mass engine's
    byte count, so both give the same codes to the last bit."""
    for i in range(v.size):
        q[i] = code(v[i], step, qmax)


@njit(cache=True, nogil=True, inline="always")
def code(v, step, qmax):
    v = min(max(v, PSI_MIN), PSI_MAX)
    if v == PSI_MIN:
        return 0  # what the lines below give, without a log and an exp: the floor is most of a window
    f = math.log(v / PSI_MIN) / step
    q = int(min(max(math.floor(f), 0.0), float(qmax)))
    # undo float rounding that would round up; it can only have happened when f lies within
    # rounding (about 1e-14 of ln) of the integer q (NEAR is >= 1e-11 of ln for any qbits), or q
    # was clipped: elsewhere exp(q * step) < v / PSI_MIN with room to spare, and exp is skipped
    if (f - q < _NEAR or q == qmax) and min(PSI_MIN * math.exp(q * step), PSI_MAX) > v:
        q -= 1
    return q


def dequantise(q: np.ndarray, qbits: int) -> np.ndarray:
    return np.minimum(PSI_MIN * np.exp(np.asarray(q, dtype=np.float64) * log_step(qbits)), PSI_MAX)

