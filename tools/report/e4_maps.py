"""The stored arrays figures 8-10 draw: E4/12/552 near r_t = 13 and its IACA-DI."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pherocom.world.maps import load_env

from ..store import ResultStore
from ..sweep import Setup
from .plan import Plan


@dataclass(frozen=True)
class E4Maps:
    """The stored arrays figures 8-10 draw: E4/12/552 near r_t = 13 (first seed) and its IACA-DI."""

    ph_setup: Setup | None
    ia_setup: Setup | None
    free: np.ndarray
    seeds: tuple[int, ...] = ()  # seeds of ph_setup with stored heatmaps
    heat: np.ndarray | None = None
    cs1: np.ndarray | None = None


def load_e4_maps(plan: Plan, store: ResultStore) -> E4Maps:
    ph_setup, ia_setup = plan.map_setups()
    m = E4Maps(ph_setup, ia_setup, load_env("E4").free)
    if ph_setup is None:
        return m
    seeds = tuple(store.array_seeds(ph_setup.key, "heatmaps"))
    if not seeds:
        return replace(m, seeds=seeds)
    return replace(m, seeds=seeds, heat=store.get_array(ph_setup.key, seeds[0], "heatmaps"),
                   cs1=store.get_array(ph_setup.key, seeds[0], "cellsteps"))
