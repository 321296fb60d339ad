"""The Microsoft C runtime's ``rand`` and the authors' shuffle, for seed-exact replay.

The authors built their simulator on Windows, so their published runs drew
from this linear congruential generator; ``world.replay`` needs it bit for bit.
The state is an ``int64[1]`` array holding the 32-bit state (kernels update it
in place; 214013 * 2**32 fits an int64, so no overflow).

>>> s = crt_state(1)
>>> [crt_rand(s) for _ in range(5)]   # what srand(1); rand() ... prints with the MS CRT
[41, 18467, 6334, 26500, 19169]
>>> import numpy as np
>>> a = np.arange(3); crt_shuffle(a, crt_state(1)); a.tolist()
[0, 2, 1]
"""

from __future__ import annotations

import numpy as np
from pherocom.agent.jit import njit

RAND_MAX = 32767


def crt_state(seed: int) -> np.ndarray:
    """``srand(seed)``: the generator state starts at the seed (an unsigned 32-bit value)."""
    return np.array([int(seed) & 0xFFFFFFFF], dtype=np.int64)


@njit(cache=True, nogil=True, inline="always")
def crt_rand(state):
    """``rand()``: 15 bits of the next state, 0..RAND_MAX."""
    state[0] = (214013 * state[0] + 2531011) & 0xFFFFFFFF
    return (state[0] >> 16) & 0x7FFF


@njit(cache=True, nogil=True)
def crt_shuffle(a, state):
    """The authors' in-place shuffle: a[i] swaps with a[i + rand() / (RAND_MAX / (n - i) + 1)].

    Both divisions are integer ones, so the draw is slightly non-uniform; that
    is theirs and a replay must keep it. Arrays of one element draw nothing.
    """
    n = a.shape[0]
    if n < 2:
        return
    for i in range(n - 1):
        j = i + crt_rand(state) // (RAND_MAX // (n - i) + 1)
        tmp = a[i]
        a[i] = a[j]
        a[j] = tmp
