"""A tiny counter-free PRNG (splitmix64) usable from numba kernels and Python.

One generator state is a ``uint64[1]`` array, so every run and every robot
process owns its own stream and results do not depend on threads.

>>> s = make_state(7); a = uniform(s); b = uniform(s)
>>> 0.0 <= a < 1.0 and a != b
True
>>> bool(make_state(7)[0] == make_state(7)[0])
True
"""

from __future__ import annotations

import numpy as np
from pherocom.agent.jit import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)


@njit(cache=True, nogil=True)
def next_u64(state):
    state[0] = state[0] + _GOLDEN
    z = state[0]
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True, nogil=True)
def uniform(state):
    """Uniform float in [0, 1) with 53 random bits."""
    return float(next_u64(state) >> _S11) * (1.0 / 9007199254740992.0)


@njit(cache=True, nogil=True)
def randint(state, n):
    """Uniform integer in [0, n)."""
    k = int(uniform(state) * n)
    return k if k < n else n - 1


def make_state(seed: int, stream: int = 0) -> np.ndarray:
    """Seed a generator; ``stream`` separates e.g. robots that share a seed. The state is where four
    next_u64 steps from ``seed * 0x2545F4914F6CDD1D + stream * golden`` leave it (splitmix's state
    only counts: 4 more golden steps), computed without calling a kernel.

    >>> st = np.array([np.uint64(7 * 0x2545F4914F6CDD1D % (1 << 64))]); _ = [next_u64(st) for _ in range(4)]
    >>> bool(st[0] == make_state(7)[0])
    True
    """
    v = (int(seed) * 0x2545F4914F6CDD1D + (int(stream) + 4) * int(_GOLDEN)) % (1 << 64)
    return np.array([v], dtype=np.uint64)


_K1 = np.uint64(0x9E3779B97F4A7C15)
_K2 = np.uint64(0xD6E8FEB86659FD93)
_K3 = np.uint64(0xA0761D6478BD642F)


@njit(cache=True, nogil=True, inline="always")
def _mix(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True, nogil=True)
def hash_uniform(key, sender, counter, receiver, salt):
    """A uniform float in [0, 1) determined by its arguments (splitmix64 finalizer, chained): the
    draw of one (sender, message, receiver) link whatever order a run visits links in, so two
    engines draw alike (the mass engine's loss, world/faults.py; the radio, agent/radio.py).

    >>> a = hash_uniform(np.uint64(7), 1, 5, 2, 0)
    >>> 0.0 <= a < 1.0, a == hash_uniform(np.uint64(7), 1, 5, 2, 0), a == hash_uniform(np.uint64(7), 1, 5, 2, 1)
    (True, True, False)
    """
    z = _mix(key + np.uint64(sender) * _K1)
    z = _mix(z ^ (np.uint64(counter) * _K2))
    z = _mix(z ^ (np.uint64(receiver) * _K3 + np.uint64(salt)))
    return float(z >> _S11) * (1.0 / 9007199254740992.0)
