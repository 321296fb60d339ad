"""Where ``pherocom tune``'s trials run: local threads, or tasks on the sweeps' Dask cluster.

Both pools take the same job (a MassConfig's JSON, its seeds, a pruning threshold) and hand back
futures that the study's main thread polls (``done()``/``result()`` on either kind). The local
pool runs ``tools.tune_eval.evaluate`` on ``workers`` threads (``run_one`` releases the GIL) and
hears its chunks (progress) and stops it within a chunk; the Dask pool submits
``tools.tune_eval.evaluate_task`` through ``tools.cluster.connect`` (the sweep's client, its
warm-up plugin and its one-line errors).
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

from pherocom.world.mass import MassConfig, default_workers, warm_up

from .tune_eval import evaluate, evaluate_task


class LocalPool:
    """``workers`` threads of this process."""

    def __init__(self, workers: int | None = None) -> None:
        self.slots = workers or default_workers()
        self.stop = threading.Event()
        self._ex = ThreadPoolExecutor(max_workers=self.slots, thread_name_prefix="tune")
        warm_up(MassConfig.of(env="E1", robots=3))  # kernels once, before the threads

    def describe(self) -> str:
        return f"{self.slots} local thread(s)"

    def submit(self, cfg_json: dict, seeds, prune_below=None, on_steps=None):
        return self._ex.submit(evaluate, cfg_json, tuple(seeds), prune_below, on_steps=on_steps, stop=self.stop)

    def cancel(self, futures) -> None:
        """Stop every running trial within a chunk (it raises world.mass.Stopped); drop the queued."""
        self.stop.set()
        for f in futures:
            f.cancel()

    def close(self) -> None:
        self.stop.set()  # a run still going (an interrupt outside the trial loop) ends within a chunk
        self._ex.shutdown(wait=True, cancel_futures=True)


class DaskPool:
    """Trials as tasks on the Dask cluster of ``pherocom sweep --scheduler`` (tools/cluster.py)."""

    def __init__(self, spec: str) -> None:
        from . import cluster

        self._ex = cluster.connect(spec)  # UsageError (address), ClusterError (unreachable)
        self.client = self._ex.client
        self.slots = self._ex.workers

    def describe(self) -> str:
        return self._ex.describe()

    def submit(self, cfg_json: dict, seeds, prune_below=None, on_steps=None):
        return self.client.submit(evaluate_task, cfg_json, tuple(seeds), prune_below, pure=False)

    def cancel(self, futures) -> None:
        futures = [f for f in futures if not f.done()]
        if futures:
            try:
                self.client.cancel(futures)
            except Exception:  # noqa: BLE001 - a scheduler that is gone has nothing left to cancel
                pass

    def close(self) -> None:
        self._ex.close()


def open_pool(scheduler: str | None, workers: int | None):
    """The pool of the command line: --scheduler's cluster, else local threads."""
    from pherocom.agent.errors import UsageError

    if scheduler is None:
        return LocalPool(workers)
    if workers is not None:
        raise UsageError("--workers sets local threads; with --scheduler each `dask worker --nthreads` decides")
    return DaskPool(scheduler)
