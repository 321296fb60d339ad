"""What a robot-step of each ViBIT rule and radio model costs now, for the plan line's estimates
of the bytes and radio sections: a short and a longer E4/12/552/r_t 13 run of each pair those
sections run (bytes counted as they count them), timed on the sweep's threads under the machine's
present load, as tools/sweep.calibrate times the full window for the sweep. Without it those sections fall
back on constants measured once (tools/study_bytes.py, tools/study_radio.py)."""

from __future__ import annotations

from pherocom.agent.vibit_rule import VibitRule
from pherocom.world.mass import MassConfig, run_one

from .. import study_bytes, study_radio
from ..sweep import CALIBRATION_BIAS, timed_run

CAL_STEPS = (1_500, 6_000)  # two lengths: their difference is a robot-step's cost without the run's set-up
LOSSY = study_bytes.LOSSY  # the disc with frame loss: every message received is sized (5x the cost)
LOSS = 0.3
PAIRS = tuple([(v, r) for v in ("full", "delta", "sync") for r in ("disc", LOSSY)]
              + [(v, r) for v in study_radio.RULES for r in study_radio.RADIOS if r != "disc"])

RuleCosts = dict[tuple[str, str], float]  # (rule, radio model or LOSSY) -> seconds per robot-step on a busy thread


def config(rule: str, radio: str, steps: int) -> MassConfig:
    """The timed run of (rule, radio): the sections' headline E4 point."""
    assert study_bytes.BYTES_EVERY == study_radio.BYTES_EVERY, "both sections count bytes alike"
    lossy = radio == LOSSY
    return MassConfig.of(env="E4", robots=12, strategies="552", radius=13, steps=steps, seeds=(1,),
                         vibit=VibitRule(rule), radio="disc" if lossy else radio, frame_loss=LOSS if lossy else 0.0,
                         bytes_every=study_bytes.BYTES_EVERY)


def rule_costs(workers: int) -> RuleCosts:
    """Seconds per robot-step of every pair of ``PAIRS`` on ``workers`` busy threads: the
    difference of a short and a long run (a run's set-up, larger on E4 with a rule's state than
    the sweep's per-run figure, cancels), with the sweep's calibration bias. Compiles each pair's
    kernel first when numba's cache lacks it (the sections would compile it anyway)."""
    out: RuleCosts = {}
    short, long = CAL_STEPS
    for rule, radio in PAIRS:
        run_one(config(rule, radio, 2), 1)
        a, b = config(rule, radio, short), config(rule, radio, long)
        took = timed_run(b, workers) - timed_run(a, workers)
        out[(rule, radio)] = CALIBRATION_BIAS * max(took, 1e-4) / ((b.n_steps - a.n_steps) * b.n_robots)
    return out
