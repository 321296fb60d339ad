"""What the 'delta' and 'sync' rules share: the stored values as last sent.

With lazy evaporation (agent.pheromone) the stored value ``S`` of a cell changes only by deposit
and merge, never by evaporation, so a sender that keeps ``P``, the stored values as it last sent
them, knows exactly which cells rose since then: ``S != P``; ``rose`` keeps the counter of the
message that carried each cell's latest rise. A renormalised grid (its scale grew) changed every
stored value: then ``P`` becomes ``S`` everywhere and the window goes out whole.

>>> import numpy as np
>>> S = np.full((2, 2), 1e-5); P = S.copy(); rose = np.zeros((2, 2), np.int64); ps = np.ones(1)
>>> S[0, 1] = 0.5
>>> float(note_rise(S, P, rose, 0, 1, 7)), int(rose[0, 1]), bool(P[0, 1] == S[0, 1])
(0.5, 7, True)
>>> renormalised(S, P, 1.0, ps), renormalised(S, P, 2.0, ps), float(ps[0])
(False, True, 2.0)
"""

from __future__ import annotations

from pherocom.agent.jit import njit

NEVER = -(1 << 62)  # "last heard" of a robot never heard


@njit(cache=True, nogil=True, inline="always")
def note_rise(S, P, rose, yy, xx, c):
    """The stored value of a cell of message c's window; one that changed since it was last sent rose now."""
    s = S[yy, xx]
    if s != P[yy, xx]:
        rose[yy, xx] = c
        P[yy, xx] = s
    return s


@njit(cache=True, nogil=True, inline="always")
def renormalised(S, P, scale0, pscale):
    """Was the grid renormalised since the last send (its scale grew: every stored value changed)?
    Then P becomes S everywhere and the window goes out whole."""
    grew = scale0 > pscale[0]
    if grew:
        for y in range(S.shape[0]):  # a loop: an array assignment may copy (the mass kernel allocates nothing)
            for x in range(S.shape[1]):
                P[y, x] = S[y, x]
    pscale[0] = scale0
    return grew
