"""Cycle counters for ``pherocom bench --profile``: where a robot-step's time goes, per phase.

The lockstep kernel takes an optional ``prof`` array (``advance(..., prof=...)``); with None
(every normal run) numba prunes every timing branch, so the default path compiles as before.
With an int64 array of ``N_SLOTS`` it adds, around each phase of a robot's turn, the cycles
the CPU's time-stamp counter moved (``llvm.readcyclecounter``: rdtsc on x86) and how many
intervals it timed, so the cost of the counter reads themselves can be taken out.

Phases (``PHASES``): the decision (detection and decision), the deposit, the scan of the
senders (range and freshness tests, the bucket lists), the merges (max-merges of the accepted
messages, with a variant's receive bookkeeping), the variant's send rule (which cells a
'delta'/'sync' message carries, its acks), the byte count (the wire's encoder kernels), and
the rest of the step's bookkeeping (turn order, evaporation, counters, movement, rooms,
task-points).
"""

from __future__ import annotations

import time

import numpy as np
from pherocom.agent.jit import cgutils, intrinsic, ir, njit, overload, types

PHASES = ("decision", "deposit", "scan", "merge", "send_rule", "bytes", "bookkeeping")
DECIDE, DEPOSIT, SCAN, MERGE, RULE, BYTES, BOOK = range(7)
N_SLOTS = 2 * len(PHASES)  # cycles of each phase, then intervals timed of each phase


@intrinsic
def _readcyclecounter(typingctx):
    def codegen(context, builder, sig, args):
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(64), []),
                                            "llvm.readcyclecounter")
        return builder.call(fn, [])

    return types.int64(), codegen


@njit(cache=True, nogil=True, inline="always")
def tsc():
    """The time-stamp counter now (cycles)."""
    return _readcyclecounter()


def lap(prof, phase, t0):
    """Add the cycles since ``t0`` to ``phase``; returns the counter now (the next phase's start).
    With ``prof`` None (every normal run) it returns ``t0`` and compiles to nothing."""


def start(prof):
    """The counter now, or 0 when ``prof`` is None (compiles to nothing)."""


_K = len(PHASES)


@overload(lap, inline="always")
def _lap(prof, phase, t0):
    if isinstance(prof, types.NoneType):
        return lambda prof, phase, t0: t0

    def impl(prof, phase, t0):
        t1 = _readcyclecounter()
        prof[phase] += t1 - t0
        prof[_K + phase] += 1
        return t1

    return impl


@overload(start, inline="always")
def _start(prof):
    if isinstance(prof, types.NoneType):
        return lambda prof: 0
    return lambda prof: _readcyclecounter()


@njit(cache=True, nogil=True)
def _overhead(k):
    s = 0
    for _ in range(k):
        a = _readcyclecounter()
        b = _readcyclecounter()
        s += b - a
    return s / k


def calibrate(seconds: float = 0.2) -> tuple[float, float]:
    """(ns per cycle of the counter, cycles one timed interval adds by itself)."""
    over = min(_overhead(100_000) for _ in range(3))
    t0, c0 = time.perf_counter(), tsc()
    time.sleep(seconds)
    t1, c1 = time.perf_counter(), tsc()
    return (t1 - t0) * 1e9 / max(1, c1 - c0), over


def new_profile() -> np.ndarray:
    return np.zeros(N_SLOTS, np.int64)


def per_robot_step(prof: np.ndarray, robot_steps: int, ns_per_cycle: float, overhead: float) -> dict[str, float]:
    """ns per robot-step of each phase, the counter's own cost taken out."""
    k = len(PHASES)
    out = {}
    for p, name in enumerate(PHASES):
        cyc = max(0.0, float(prof[p]) - overhead * float(prof[k + p]))
        out[name] = cyc * ns_per_cycle / max(1, robot_steps)
    return out
