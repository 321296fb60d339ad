"""A robot's pheromone grid with lazy evaporation.

The grid stores ``S`` with ``psi = max(S * scale, psi_min)``. Evaporation
multiplies ``scale`` by ``1 - beta`` (O(1) per step) and the floor is applied
on read; once a cell hits the floor it would stay there under eager
evaporation too, so reads are exact. When ``scale`` gets tiny the grid is
renormalised once (amortised O(1)).  ``scale`` is a float64[2] array holding
``(scale, 1/scale)`` so kernels can update it in place.

>>> import numpy as np
>>> S, sc = new_grid(2, 3, 1e-5)
>>> deposit_cell(S, sc, 0, 1, 0.5, 1e-5, 1.0); evaporate(sc, 0.5, S, 1e-5)
>>> round(read(S, sc, 0, 1, 1e-5), 6)   # (1e-5 + 0.5 * (1 - 1e-5)) * 0.5
0.250003
"""

from __future__ import annotations

import numpy as np
from pherocom.agent.jit import njit, types, overload

from . import simd
from .vibit import accepts as _accepts_rule

# the aggregation rule (agent.vibit.accepts) compiled for the lockstep kernel
accepts = njit(cache=True, nogil=True, inline="always")(_accepts_rule)

_RENORM_BELOW = 1e-150
AHEAD = 6  # rows a merge prefetches ahead (agent.simd.prefetch_row); its first rows before it starts
# bytes of a team's grids above which merges prefetch rows: below, the hints cost more than they save
# (measured: 12 robots' 0.9 MB and 36 robots' 2.7 MB on E4, where prefetching cost 5-30 %; 100 robots' 7.7 MB gain)
PREFETCH_ABOVE = 4 << 20


def new_grid(h: int, w: int, psi_min: float) -> tuple[np.ndarray, np.ndarray]:
    """A fresh grid at psi_min everywhere and its scale pair."""
    return np.full((h, w), psi_min, dtype=np.float64), np.ones(2, dtype=np.float64)


@njit(cache=True, nogil=True, inline="always")
def read_scaled(S, up, y, x, psi_min):
    """psi of cell (y, x) of a grid whose scale is ``up`` (read once by a caller reading many cells)."""
    v = S[y, x] * up
    return v if v > psi_min else psi_min


@njit(cache=True, nogil=True, inline="always")
def read(S, scale, y, x, psi_min):
    return read_scaled(S, scale[0], y, x, psi_min)


@njit(cache=True, nogil=True, inline="always")
def _deposited(s, up, down, gain, psi_min, psi_max):
    """The stored value of a cell holding ``s`` after a deposit of ``gain`` (up, down: scale, 1/scale)."""
    p = s * up
    if p < psi_min:
        p = psi_min
    p = p + (psi_max - p) * gain
    if p > psi_max:
        p = psi_max
    return p * down


@njit(cache=True, nogil=True, inline="always")
def deposit_cell(S, scale, y, x, gain, psi_min, psi_max):
    """psi += (psi_max - psi) * gain, capped at psi_max."""
    S[y, x] = _deposited(S[y, x], scale[0], scale[1], gain, psi_min, psi_max)


@njit(cache=True, nogil=True)
def deposit(S, scale, free, rooms, y, x, r_v, gains, psi_min, psi_max):
    """Deposition (state 3) on the cells read in detection around (y, x)."""
    h, w = S.shape
    up, down = scale[0], scale[1]  # read once: as far as the compiler knows, a store to S could change them
    if r_v == 1:  # the paper's vision: one room check less and 3 x 3 loops the compiler unrolls (0.6x the time)
        g0, g1 = gains[0], gains[1]
        for yy in range(max(0, y - 1), min(h, y + 2)):
            for xx in range(max(0, x - 1), min(w, x + 2)):
                if free[yy, xx]:
                    S[yy, xx] = _deposited(S[yy, xx], up, down, g0 if yy == y and xx == x else g1, psi_min, psi_max)
        return
    own = rooms[y, x]
    for yy in range(max(0, y - r_v), min(h, y + r_v + 1)):
        for xx in range(max(0, x - r_v), min(w, x + r_v + 1)):
            if free[yy, xx] and (r_v <= 1 or rooms[yy, xx] == own):
                rho = max(abs(yy - y), abs(xx - x))
                S[yy, xx] = _deposited(S[yy, xx], up, down, gains[rho], psi_min, psi_max)


@njit(cache=True, nogil=True)
def evaporate(scale, beta, S, psi_min):
    """Evaporation (state 4): psi = max(psi * (1 - beta), psi_min) on every cell."""
    g = 1.0 - beta
    if g <= 0.0:  # beta = 1: everything back to the floor
        S[:, :] = psi_min
        scale[0] = 1.0
        scale[1] = 1.0
        return
    scale[0] *= g
    scale[1] /= g
    if scale[0] < _RENORM_BELOW:
        renormalise(S, scale, psi_min)


@njit(cache=True, nogil=True)
def renormalise(S, scale, psi_min):
    h, w = S.shape
    f = scale[0]
    for y in range(h):
        for x in range(w):
            v = S[y, x] * f
            S[y, x] = v if v > psi_min else psi_min
    scale[0] = 1.0
    scale[1] = 1.0


@njit(cache=True, nogil=True, inline="always")
def merge_ahead(n, S):
    """merge_window's ``ahead`` for the merges among a team's ``n`` grids like ``S``."""
    return AHEAD if n * S.size * S.itemsize > PREFETCH_ABOVE else 0


@njit(cache=True, nogil=True)
def merge_window(S, scale, src, src_scale, y0, x0, sy0, sx0, h, w, psi_min, ahead=AHEAD):
    """Aggregation max-merge: psi[y0+i, x0+j] = max(psi, src[sy0+i, sx0+j] * src_scale); ``ahead``: rows
    the vector path prefetches ahead, 0 for none (grids a cache holds: the hints cost more than they save).

    ``src`` holds concentrations times ``src_scale`` (1.0 for decoded messages,
    the sender's scale when the lockstep engine reads the sender's grid). The
    source value is floored first, exactly as a message snapshot is, so both
    engines compute bit-identical grids; floor cells can raise nothing.
    """
    _merge_rows(S, scale[1], src, src_scale, y0, x0, sy0, sx0, h, w, psi_min, ahead)


def _merge_rows(S, inv, src, src_scale, y0, x0, sy0, sx0, h, w, psi_min, ahead):
    """merge_window's rows: 4-cell vectors (agent.simd) on C-contiguous float64 grids, else cell by cell."""


@njit(cache=True, nogil=True, inline="always")
def _merge_cells(S, inv, src, src_scale, y0, x0, sy0, sx0, h, w, psi_min):
    for i in range(h):
        drow = S[y0 + i, x0:x0 + w]
        srow = src[sy0 + i, sx0:sx0 + w]
        for j in range(w):
            v = srow[j] * src_scale
            nv = v * inv if v > psi_min else 0.0
            drow[j] = max(drow[j], nv)


@njit(cache=True, nogil=True, inline="always")
def _merge_vectors(S, inv, src, src_scale, y0, x0, sy0, sx0, h, w, psi_min, ahead):
    if w < simd.LANES:
        _merge_cells(S, inv, src, src_scale, y0, x0, sy0, sx0, h, w, psi_min)
        return
    dw = S.shape[1]
    sw = src.shape[1]
    for i in range(min(h, ahead)):
        simd.prefetch_row(S, (y0 + i) * dw + x0, w)
        simd.prefetch_row(src, (sy0 + i) * sw + sx0, w)
    for i in range(h):
        if ahead > 0 and i + ahead < h:
            simd.prefetch_row(S, (y0 + i + ahead) * dw + x0, w)
            simd.prefetch_row(src, (sy0 + i + ahead) * sw + sx0, w)
        simd.merge_row(S, (y0 + i) * dw + x0, src, (sy0 + i) * sw + sx0, w, src_scale, inv, psi_min)


@overload(_merge_rows, inline="always")
def _merge_rows_impl(S, inv, src, src_scale, y0, x0, sy0, sx0, h, w, psi_min, ahead):
    flat = all(isinstance(a, types.Array) and a.ndim == 2 and a.layout == "C" and a.dtype == types.float64
               for a in (S, src))
    return (_merge_vectors if flat else _merge_strided).py_func


@njit(cache=True, nogil=True, inline="always")
def _merge_strided(S, inv, src, src_scale, y0, x0, sy0, sx0, h, w, psi_min, ahead):
    _merge_cells(S, inv, src, src_scale, y0, x0, sy0, sx0, h, w, psi_min)


@njit(cache=True, nogil=True)
def snapshot(S, scale, y0, x0, h, w, psi_min, out):
    """Concentrations (floored) of the window into ``out[:h, :w]`` (dissemination)."""
    f = scale[0]
    for i in range(h):
        for j in range(w):
            v = S[y0 + i, x0 + j] * f
            out[i, j] = v if v > psi_min else psi_min


def concentrations(S: np.ndarray, scale: np.ndarray, psi_min: float) -> np.ndarray:
    """The whole grid as true concentrations (a copy)."""
    return np.maximum(S * scale[0], psi_min)


@njit(cache=True, nogil=True, inline="always")
def window(y, x, r, h, w):
    """The square of radius r around (y, x) clipped to an h x w map: (y0, x0, hh, ww)."""
    y0 = max(0, y - r)
    x0 = max(0, x - r)
    return y0, x0, min(h, y + r + 1) - y0, min(w, x + r + 1) - x0
