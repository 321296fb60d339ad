"""``pherocom tune``: Optuna over the mass engine (the paper's future work (ii)).

A study is an Optuna study in an SQLite file (``--storage``; ``optuna-dashboard
sqlite:///FILE`` opens it). Each trial is the mass runs of one setup over the tuning seeds,
its value the mean of the objective over them (tools/tune_space.py), its SE kept beside it as
a user attribute. TPE proposes the next setup for one objective, NSGA-II for ``pareto``; both
run with as many trials in flight as the pool has threads (local threads or the Dask workers;
tools/tune_pool.py), the main thread asks and tells Optuna and nothing else touches the file.

Pruning (``task-points`` only; Optuna prunes no multi-objective study, and a quarter of a run
says little about bytes or homogeneity): every trial reports its first seed's task-points at a
quarter of the steps; once five trials have, a new trial gets the 25th percentile of those
values as its threshold and stops there when it is below it (Optuna's PercentilePruner(25,
n_startup_trials=5), applied where the run is, so it works on a cluster too).

Resuming: ``--trials N`` is the number of finished (complete or pruned) trials the study should
hold. A trial that an interrupt stopped is told FAIL and its parameters are queued again, so the
same command resumes with it; a trial left RUNNING by a killed process is treated the same way.
The study's settings (setup, search space, objective, seeds) are stored with it, and another
command on the same study name is refused.

Held out: the best trial (every point of the Pareto front, at most MAX_FRONT of them) and the
paper's setup are measured again on seeds that follow the tuning seeds, never the same ones.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from concurrent.futures import CancelledError
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from pherocom.agent.errors import UsageError
from pherocom.world.mass import MassConfig, Stopped
from pherocom.world.stats import spread

from .progress import Progress
from .study_homogeneity import harmonic
from .tune_eval import trial_config
from .tune_space import DIRECTIONS, Space, needs_bytes

N_STARTUP = 5  # trials before pruning starts
PRUNE_PERCENTILE = 25.0
MAX_FRONT = 8  # Pareto points measured again on held-out seeds
BYTES_EVERY = 64  # disseminations counted for the byte objectives (hash-sampled, world/vibit_bytes.py)
POLL_SECONDS = 0.05
STOP_SECONDS = 30.0  # an interrupt waits this long for the running trials to stop


class TuneError(RuntimeError):
    """A trial raised (a bug or a worker that failed), not bad input: exit status 1."""


@dataclass(frozen=True)
class TuneSpec:
    """What a study measures: the fixed setup, the search space, the objective, the seeds."""

    base: dict  # MassConfig JSON of the fixed part (seeds left out)
    space: Space
    objective: str
    seeds: tuple[int, ...]
    holdout: tuple[int, ...]

    def signature(self) -> dict:
        """Stored with the study; a resumed command must give the same."""
        return {"base": self.base, "space": self.space.describe(), "objective": self.objective,
                "seeds": list(self.seeds), "holdout": list(self.holdout)}

    @property
    def steps(self) -> int:
        return MassConfig.from_json(self.base).n_steps

    def config(self, params: dict) -> MassConfig:
        return trial_config(self.base, params)

    def paper_params(self) -> dict:
        """The paper's setup: the fixed parameters, MassConfig's defaults for the searched ones."""
        return dict(self.space.fixed)


def make_spec(env: str | None, map_path: str | None, space: Space, objective: str, steps: int | None,
              seeds: Sequence[int], holdout_n: int, rooms_path: str | None = None) -> TuneSpec:
    """The study's spec, every extreme of the space validated now (ModelError/MapError: exit 2)."""
    base = MassConfig.of(env=None if map_path else env, map_path=map_path, rooms_path=rooms_path, steps=steps,
                         bytes_every=BYTES_EVERY if needs_bytes(objective) else 0).to_json()
    base.pop("seeds")
    for p in space.searched:
        for v in p.extremes():
            trial_config(base, {**space.fixed, p.name: v}).validate()
    trial_config(base, space.fixed).validate()
    last = max(seeds)
    return TuneSpec(base, space, objective, tuple(seeds), tuple(range(last + 1, last + 1 + holdout_n)))


# ---------------------------------------------------------------------------
# objectives
# ---------------------------------------------------------------------------
def _mean_se(values: Sequence[float]) -> tuple[float, float]:
    s = spread(values)
    return s.mean, s.se


def per_seed_values(objective: str, m: dict, reference: float | None) -> tuple[float, ...]:
    """The objective's value(s) of one run's measures (tools/tune_eval.measure).

    >>> m = {"task_points": 80, "homogeneity": 0.5, "kb": 40.0, "bytes_per_dissemination": 120.0}
    >>> [per_seed_values(o, m, 100.0) for o in ("task-points", "combined", "task-points-per-kb", "pareto")]
    [(80.0,), (0.6153846153846154,), (2.0,), (80.0, 120.0)]
    """
    if objective == "task-points":
        return (float(m["task_points"]),)
    if objective == "combined":
        return (harmonic(m["homogeneity"], m["task_points"] / max(reference or 0.0, 1.0)),)
    if objective == "task-points-per-kb":
        return (m["task_points"] / m["kb"] if m["kb"] > 0 else math.nan,)
    return (float(m["task_points"]), m["bytes_per_dissemination"])


def objective_values(objective: str, measures: Sequence[dict], reference: float | None) -> tuple[list, list]:
    """(means, SEs) over the seeds, one of each per objective direction."""
    cols = list(zip(*(per_seed_values(objective, m, reference) for m in measures)))
    pairs = [_mean_se(c) for c in cols]
    return [p[0] for p in pairs], [p[1] for p in pairs]


# ---------------------------------------------------------------------------
# the study
# ---------------------------------------------------------------------------
def _optuna():
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def storage_url(path: str) -> str:
    return f"sqlite:///{path}"


def open_study(spec: TuneSpec, name: str, storage_path: str, trials: int, sampler_seed: int | None = None):
    """Create the study or load it (refusing one made with other settings)."""
    optuna = _optuna()
    storage = optuna.storages.RDBStorage(storage_url(storage_path), engine_kwargs={"connect_args": {"timeout": 30}})
    if spec.objective == "pareto":
        sampler = optuna.samplers.NSGAIISampler(population_size=max(4, min(50, trials // 4)), seed=sampler_seed)
    else:
        sampler = optuna.samplers.TPESampler(seed=sampler_seed, constant_liar=True,
                                             n_startup_trials=max(4, min(10, trials // 4)))
    sig = spec.signature()
    try:
        study = optuna.load_study(study_name=name, storage=storage, sampler=sampler)
    except KeyError:
        study = optuna.create_study(study_name=name, storage=storage, sampler=sampler,
                                    directions=list(DIRECTIONS[spec.objective]))
        study.set_user_attr("pherocom", sig)
        return study
    have = study.user_attrs.get("pherocom")
    if have != sig:
        diff = [k for k in sig if not have or have.get(k) != sig[k]]
        raise UsageError(f"--study {name}: {storage_path} holds that study with other settings "
                         f"({', '.join(diff) or 'not made by pherocom tune'}); give another --study or the same flags")
    return study


def finished(study) -> int:
    from optuna.trial import TrialState

    return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED)))


def recover_stale(study) -> int:
    """Trials left RUNNING (a killed process): told FAIL, their parameters queued again."""
    from optuna.trial import TrialState

    stale = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
    for t in stale:
        study.tell(t.number, state=TrialState.FAIL)
        study.enqueue_trial(t.params, user_attrs={"requeued_from": t.number}, skip_if_exists=False)
    return len(stale)


def prune_threshold(study, objective: str) -> float | None:
    """The 25th percentile of the trials' quarter task-points, once N_STARTUP have one."""
    if objective != "task-points":
        return None
    q = [t.user_attrs["quarter"] for t in study.get_trials(deepcopy=False)
         if t.user_attrs.get("quarter") is not None]
    return float(np.percentile(q, PRUNE_PERCENTILE)) if len(q) >= N_STARTUP else None


def reference(study, spec: TuneSpec, pool) -> float | None:
    """``combined``'s yardstick: the paper's setup's mean task-points on the tuning seeds (stored)."""
    if spec.objective != "combined":
        return None
    if "reference" not in study.user_attrs:
        f = pool.submit(spec.config(spec.paper_params()).to_json(), spec.seeds)
        study.set_user_attr("reference", _mean_se([m["task_points"] for m in _wait(f)["seeds"]])[0])
    return float(study.user_attrs["reference"])


def _wait(future):
    while not future.done():
        time.sleep(POLL_SECONDS)
    return future.result()


@dataclass
class Outcome:
    ran: int = 0  # trials finished by this command
    pruned: int = 0
    failed: list[str] = field(default_factory=list)
    interrupted: bool = False
    wall_seconds: float = 0.0


class _Loop:
    """The ask-submit-poll-tell loop of one command (main thread only)."""

    def __init__(self, study, spec: TuneSpec, pool, ref: float | None, bar: Progress) -> None:
        self.study, self.spec, self.pool, self.ref, self.bar = study, spec, pool, ref, bar
        self.flight: dict = {}  # future -> (trial, steps heard so far as a one-item list)
        self.out = Outcome()
        self.work = len(spec.seeds) * spec.steps

    def launch(self) -> None:
        trial = self.study.ask()
        params = self.spec.space.suggest(trial)
        cfg = self.spec.config(params)
        heard = [0]

        def on_steps(k: int) -> None:
            heard[0] += k
            self.bar.advance(0, work=k)

        f = self.pool.submit(cfg.to_json(), self.spec.seeds, prune_threshold(self.study, self.spec.objective), on_steps)
        self.flight[f] = (trial, heard)

    def collect(self) -> None:
        for f in [f for f in self.flight if f.done()]:
            trial, heard = self.flight.pop(f)
            self.bar.advance(1, work=max(0, self.work - heard[0]))
            try:
                res = f.result()
            except (Stopped, CancelledError):  # an interrupt stopped it: run it again on resume
                self._requeue(trial)
                continue
            except Exception as e:  # noqa: BLE001 - reported, the study goes on without it
                self.out.failed.append(f"trial {trial.number}: {type(e).__name__}: {e}")
                self.study.tell(trial, state=_state("FAIL"))
                continue
            self.tell(trial, res)

    def tell(self, trial, res: dict) -> None:
        trial.set_user_attr("quarter", res["quarter"])
        trial.set_user_attr("quarter_step", res["quarter_step"])
        if res["state"] == "pruned":
            trial.report(float(res["quarter"]), res["quarter_step"])
            self.study.tell(trial, state=_state("PRUNED"))
            self.out.pruned += 1
        else:
            values, ses = objective_values(self.spec.objective, res["seeds"], self.ref)
            trial.set_user_attr("se", ses)
            trial.set_user_attr("seeds", res["seeds"])
            if any(math.isnan(v) for v in values):
                self.study.tell(trial, state=_state("FAIL"))
                self.out.failed.append(f"trial {trial.number}: the objective is undefined (no bytes counted)")
                return
            self.study.tell(trial, values if len(values) > 1 else values[0])
        self.out.ran += 1

    def _requeue(self, trial) -> None:
        self.study.tell(trial, state=_state("FAIL"))
        self.study.enqueue_trial(trial.params, user_attrs={"requeued_from": trial.number}, skip_if_exists=False)

    def stop(self) -> None:
        """Interrupt: stop what runs, requeue each trial in flight (what finished is told first)."""
        self.out.interrupted = True
        self.pool.cancel(list(self.flight))
        deadline = time.monotonic() + STOP_SECONDS
        while any(not f.done() for f in self.flight) and time.monotonic() < deadline:
            time.sleep(POLL_SECONDS)
        self.collect()  # local runs end within a chunk (Stopped), cancelled tasks at once; a finished one is kept
        for trial, _ in self.flight.values():  # still not done: given up
            self._requeue(trial)
        self.flight.clear()


def _state(name: str):
    from optuna.trial import TrialState

    return getattr(TrialState, name)


def optimise(study, spec: TuneSpec, pool, n_trials: int, *, progress: bool | None = None,
             ref: float | None = None, label: str = "tune") -> Outcome:
    """Run trials until the study holds ``n_trials`` finished ones; Ctrl-C/SIGTERM stop and requeue.

    The signals only set a flag that the loop reads between storage calls, so no trial is left
    half-told (asked but neither in flight nor told)."""
    todo = max(0, n_trials - finished(study))
    t0 = time.monotonic()
    bar = Progress(todo, label, unit="trials", work_total=todo * len(spec.seeds) * spec.steps, enabled=progress)
    loop = _Loop(study, spec, pool, ref, bar)
    stop: list[int] = []
    old = _catch_signals(stop)
    launched = 0
    try:
        with bar:
            while (launched < todo or loop.flight) and not stop:
                while launched < todo and len(loop.flight) < pool.slots and not loop.out.failed and not stop:
                    loop.launch()
                    launched += 1
                time.sleep(POLL_SECONDS)
                loop.collect()
                if loop.out.failed and not loop.flight:
                    break
            if stop:
                bar.set_note("stopping: the running trials are queued again")
                loop.stop()
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
    loop.out.wall_seconds = time.monotonic() - t0
    if loop.out.failed and not loop.out.interrupted:
        raise TuneError(f"{len(loop.out.failed)} trial(s) failed; first: {loop.out.failed[0]}")
    return loop.out


def _catch_signals(stop: list[int]) -> dict:
    """SIGINT and SIGTERM append to ``stop`` (main thread only); the old handlers, to restore."""
    if threading.current_thread() is not threading.main_thread():
        return {}

    def handler(signum, frame):
        stop.append(signum)

    return {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
