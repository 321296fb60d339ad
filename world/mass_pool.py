"""Many seeds of one mass setup on a thread pool (world/mass_run.run_one releases the GIL).

``cfg`` is a world.mass.MassConfig, not imported: world/mass.py re-exports this module's names.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor

from .mass_run import RunResult, run_one, warm_up


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def run_many(cfg: MassConfig, workers: int | None = None,
             on_result: Callable[[RunResult], None] | None = None,
             on_steps: Callable[[int], None] | None = None,
             stop: threading.Event | None = None) -> Iterator[RunResult]:
    """Run every seed of ``cfg`` on ``workers`` threads; yields results in seed order.

    ``on_result`` is called as each run finishes (for progress bars and stores), ``on_steps(k)``
    as runs advance by k steps. When the caller stops early (an interrupt in the loop), running
    runs stop within a chunk instead of running to their end. ``stop`` may be set from outside
    too: the loop then raises Stopped.
    """
    workers = workers or default_workers()
    seeds = list(cfg.seeds)
    stop = stop or threading.Event()
    warm_up(cfg)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(run_one, cfg, s, on_steps, stop) for s in seeds]
        if on_result:
            for f in futures:
                f.add_done_callback(lambda fut: not fut.cancelled() and fut.exception() is None and on_result(fut.result()))
        try:
            for k, f in enumerate(futures):
                yield f.result()
                futures[k] = None  # the caller has it: drop our reference (memory of many big runs)
        finally:
            stop.set()
            for f in futures:
                if f is not None:
                    f.cancel()
