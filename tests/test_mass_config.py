"""MassConfig is the scenario both engines run, the ViBIT rule and the mass engine's own settings."""

from __future__ import annotations

import pickle

import pytest

from pherocom.agent.errors import ModelError, UsageError
from pherocom.agent.radius import Radius
from pherocom.agent.vibit_rule import VibitRule
from pherocom.world.mass import MassConfig, run_one
from pherocom.world.scenario import Scenario
from pherocom.world.specs import SwarmSpec


def test_the_flat_constructor_builds_the_composition():
    flat = MassConfig.of(env="E2", robots=4, strategies="52", radius=None, beta=0.01, steps=300, seeds=(2, 3),
                         vibit=VibitRule("sync"), loss="0.50")
    held = MassConfig(Scenario(env="E2", robots=4, strategies="52", radius=Radius.UNLIMITED, beta=0.01),
                      VibitRule("sync"), steps=300, seeds=(2, 3), loss="0.5")
    assert flat == held and flat.loss == "0.5"
    # the scenario is the swarm's type: the same map, parameters and start cells
    swarm = SwarmSpec(Scenario(env="E2", robots=4, strategies="52", beta=0.01)).scenario
    assert (held.gridmap.name, held.params, held.start_cells) == (swarm.gridmap.name, swarm.params, swarm.start_cells)


def test_iaca_is_one_radius_however_it_is_spelled():
    """--iaca, radius=Radius.IACA and an old JSON's pair of keys are one setup, and run alike."""
    a = MassConfig.of(iaca=True, radius=13, steps=200)
    b = MassConfig.of(radius=Radius.IACA, steps=200)
    c = MassConfig.from_json({"env": "E1", "radius": 6, "iaca": True, "steps": 200})
    assert a == b == c and a.scenario.radius == Radius.IACA
    assert run_one(a, 4).task_points == run_one(c, 4).task_points
    assert MassConfig.from_json(a.to_json()) == a and (a.to_json()["radius"], a.to_json()["iaca"]) == (None, True)


def test_the_swarm_alone_takes_a_scenario_seed():
    with pytest.raises(ModelError, match="runs its seeds"):
        MassConfig(Scenario(robots=None, seed=7))


@pytest.mark.parametrize(("rule", "mass_ok", "swarm_message"), [
    (VibitRule("delta", period=2_000_000), True, "--delta-period and --delta-gap must be in 0..1000000"),
    (VibitRule("delta", repeat=0), False, "--delta-repeat must be in 1..1000, got 0"),
    (VibitRule("sync", gap=-1), False, "--delta-period and --delta-gap must be in 0..1000000"),
])
def test_each_engine_bounds_the_rule_with_its_own_message(rule, mass_ok, swarm_message):
    """One check, two regimes: the swarm caps the numbers, the mass engine keeps them >= 0 (>= 1)."""
    if mass_ok:
        assert MassConfig(vibit=rule).vibit == rule
    else:
        with pytest.raises(ModelError, match="delta_period, delta_gap and bytes_every must be >= 0, delta_repeat >= 1"):
            MassConfig(vibit=rule)
    with pytest.raises(UsageError) as e:
        SwarmSpec(vibit=rule).validate()
    assert str(e.value) == swarm_message


def test_a_config_ships_without_its_map():
    """A Dask task pickles its setup's MassConfig: the map stays behind, the worker loads its own."""
    cfg = MassConfig.of(env="E4", robots=12, radius=13)
    before = len(pickle.dumps(cfg))
    assert cfg.start_cells and len(pickle.dumps(cfg)) == before < 1000
    back = pickle.loads(pickle.dumps(cfg))
    assert back == cfg and back.start_cells == cfg.start_cells
