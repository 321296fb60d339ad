"""What a robot-step of each ViBIT rule and radio model costs now, for the plan line's estimates
of the bytes and radio sections: a short E4/12/552/r_t 13 run of each pair those sections run
(bytes counted as they count them), timed on the sweep's threads under the machine's present
load, as tools/sweep.calibrate times the full window for the sweep. Without it those sections fall
back on constants measured once (tools/study_bytes.py, tools/study_radio.py)."""

from __future__ import annotations

from pherocom.agent.vibit_rule import VibitRule
from pherocom.world.mass import MassConfig, run_one

from .. import study_bytes, study_radio
from ..sweep import CALIBRATION_BIAS, timed_run

CAL_STEPS = 1_500  # 18,000 robot-steps: 0.02-0.2 s a run at these rules' speeds
PAIRS = tuple([(v, "disc") for v in ("full", "delta", "sync")]
              + [(v, r) for v in study_radio.RULES for r in study_radio.RADIOS if r != "disc"])

RuleCosts = dict[tuple[str, str], float]  # (rule, radio model) -> seconds per robot-step on a busy thread


def config(rule: str, radio: str, steps: int = CAL_STEPS) -> MassConfig:
    """The timed run of (rule, radio): the sections' headline E4 point."""
    assert study_bytes.BYTES_EVERY == study_radio.BYTES_EVERY, "both sections count bytes alike"
    return MassConfig.of(env="E4", robots=12, strategies="552", radius=13, steps=steps, seeds=(1,),
                         vibit=VibitRule(rule), radio=radio, bytes_every=study_bytes.BYTES_EVERY)


def rule_costs(workers: int, per_run: float) -> RuleCosts:
    """Seconds per robot-step of every pair of ``PAIRS`` on ``workers`` busy threads; ``per_run``:
    a run's fixed cost (tools/sweep.CostModel.per_run), taken off. Compiles each pair's kernel
    first when numba's cache lacks it (the sections would compile it anyway)."""
    out: RuleCosts = {}
    for rule, radio in PAIRS:
        run_one(config(rule, radio, steps=2), 1)
        cfg = config(rule, radio)
        took = timed_run(cfg, workers) - per_run
        out[(rule, radio)] = CALIBRATION_BIAS * max(took, 1e-4) / (cfg.n_steps * cfg.n_robots)
    return out
