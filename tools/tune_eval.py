"""One trial of ``pherocom tune``: mass runs over the trial's seeds, on a local thread or a Dask worker.

The trial's setup travels as the JSON of a ``MassConfig`` (a few hundred bytes); ``evaluate``
runs its seeds one after the other and returns, per seed, what every objective needs
(task-points, coverage homogeneity, bytes per dissemination, kB disseminated). The objective
itself is computed by the client (tools/tune.py), which alone talks to the Optuna storage.

Pruning: the first seed's run stops at a quarter of its steps (``world.mass.run_one``'s
``check_at``) when its task-points there are below ``prune_below``, the threshold the client
computed from the trials before (the 25th percentile of their quarter values). The trial then
comes back ``pruned`` with that quarter value only.

>>> cfg = trial_config({"env": "E1", "steps": 400}, {"robots": 2, "beta": 0.01, "radius": None})
>>> cfg.scenario.robots, cfg.scenario.beta, cfg.scenario.radius, cfg.steps
(2, 0.01, Radius('inf'), 400)
>>> r = evaluate(cfg.to_json(), (1, 2))
>>> r["state"], [m["seed"] for m in r["seeds"]], r["quarter_step"]
('complete', [1, 2], 100)
>>> evaluate(cfg.to_json(), (1, 2), prune_below=10**6)["state"]
'pruned'
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence

from pherocom.world.mass import MassConfig, RunResult, run_one, warm_up

from .study_homogeneity import homogeneity


class _Pruned(Exception):
    def __init__(self, task_points: int) -> None:
        super().__init__(task_points)
        self.task_points = task_points


def trial_config(base: dict, params: dict) -> MassConfig:
    """The base setup (MassConfig JSON, seeds aside) with the trial's parameters."""
    d = {**base, **params}
    d.pop("seeds", None)
    return MassConfig.from_json(d)


def measure(res: RunResult, cfg: MassConfig) -> dict:
    """What the objectives read from one run."""
    diss = int(res.disseminations.sum())
    bpd = (res.vibit or {}).get("bytes_per_dissemination_unsigned") or 0.0
    return {"seed": res.seed, "task_points": int(res.task_points), "homogeneity": homogeneity(res.cellsteps, cfg.gridmap.free),
            "bytes_per_dissemination": float(bpd), "kb": float(bpd) * diss / 1000.0,
            "wall_seconds": round(res.wall_seconds, 4)}


def evaluate(cfg_json: dict, seeds: Sequence[int], prune_below: float | None = None, *,
             on_steps: Callable[[int], None] | None = None, stop: threading.Event | None = None) -> dict:
    """Run ``seeds`` of the setup; ``{'state': 'complete'|'pruned', 'seeds': [...], 'quarter': tp, ...}``.

    ``quarter`` is the first seed's task-points at a quarter of the steps (every trial reports it,
    so the client can set later thresholds). World.mass.Stopped propagates when ``stop`` is set."""
    cfg = MassConfig.from_json(cfg_json)
    warm_up(cfg)
    q_step = max(1, cfg.n_steps // 4)
    quarter: list[int] = []

    def at_chunk(done: int, tp: int) -> None:
        if done == q_step and not quarter:
            quarter.append(tp)
            if prune_below is not None and tp < prune_below:
                raise _Pruned(tp)

    out = []
    for i, seed in enumerate(seeds):
        try:
            res = run_one(cfg, int(seed), on_steps, stop, on_chunk=at_chunk if i == 0 else None,
                          check_at=q_step if i == 0 else None)
        except _Pruned as p:
            return {"state": "pruned", "seeds": [], "quarter": p.task_points, "quarter_step": q_step}
        out.append(measure(res, cfg))
    return {"state": "complete", "seeds": out, "quarter": quarter[0] if quarter else None, "quarter_step": q_step}


def evaluate_task(cfg_json: dict, seeds: Sequence[int], prune_below: float | None = None) -> dict:
    """``evaluate`` as a Dask task (the worker's kernels are warm through tools.cluster.WarmUp)."""
    return evaluate(cfg_json, seeds, prune_below)
