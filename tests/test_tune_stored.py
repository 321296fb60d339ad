"""``pherocom tune``'s stored studies keep opening: the study's signature (its fixed setup as
MassConfig JSON, stored with the study and compared on every resume) is the one 7fb9ff0 wrote,
key for key, and a trial's setup built from such a base is the setup it was."""

from __future__ import annotations

import json

from pherocom.agent.radius import Radius
from pherocom.agent.vibit_rule import VibitRule
from pherocom.tools.tune import make_spec
from pherocom.tools.tune_eval import trial_config
from pherocom.tools.tune_space import parse_params

# make_spec(...).signature()["base"] at 7fb9ff0, as json.dumps wrote it into the study
OLD_BASE_E1 = ('{"env": "E1", "map_path": null, "robots": null, "strategies": "552", "radius": 6, "iaca": false, '
               '"steps": 300, "beta": null, "record_trails": false, "starts": null, "replay": null, '
               '"rooms_path": null, "loss": "", "latency": 0, "fail": [], "join": [], "qbits": null, '
               '"diagnose": false, "bytes_every": 0, "frame_loss": 0.0, "unsigned_vibit": false, '
               '"exclusive": false, "radio": "disc", "vibit": "full", "delta_period": 0, "delta_gap": 50, '
               '"delta_repeat": 2, "delta_catchup": true, "delta_enter": true, "delta_quiet": true}')
OLD_BASE_E4_BYTES = ('{"env": "E4", "map_path": null, "robots": null, "strategies": "552", "radius": 6, "iaca": false, '
                     '"steps": null, "beta": null, "record_trails": false, "starts": null, "replay": null, '
                     '"rooms_path": null, "loss": "", "latency": 0, "fail": [], "join": [], "qbits": null, '
                     '"diagnose": false, "bytes_every": 64, "frame_loss": 0.0, "unsigned_vibit": false, '
                     '"exclusive": false, "radio": "disc", "vibit": "full", "delta_period": 0, "delta_gap": 50, '
                     '"delta_repeat": 2, "delta_catchup": true, "delta_enter": true, "delta_quiet": true}')


def test_a_new_study_stores_the_base_an_old_one_holds():
    """A resumed study is refused unless its stored signature equals the new command's."""
    e1 = make_spec("E1", None, parse_params(["robots=2:6", "radius=3,6,inf"]), "task-points", 300, (1, 2), 1)
    e4 = make_spec("E4", None, parse_params(["vibit=full,sync", "beta=1e-4:1e-2:log"]), "pareto", None, (1,), 1)
    assert json.dumps(e1.signature()["base"]) == OLD_BASE_E1
    assert json.dumps(e4.signature()["base"]) == OLD_BASE_E4_BYTES


def test_an_old_base_builds_the_trials_setup():
    cfg = trial_config(json.loads(OLD_BASE_E1), {"robots": 4, "radius": None})
    sc = cfg.scenario
    assert (sc.env, sc.robots, sc.strategies, sc.radius, cfg.n_steps) == ("E1", 4, "552", Radius.UNLIMITED, 300)
    cfg = trial_config(json.loads(OLD_BASE_E4_BYTES), {"vibit": "sync", "beta": 0.002})
    assert (cfg.vibit, cfg.scenario.beta, cfg.bytes_every, cfg.n_robots) == (VibitRule("sync"), 0.002, 64, 12)
