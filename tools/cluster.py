"""Sweeps on a Dask distributed cluster: ``pherocom sweep/reproduce --scheduler tcp://HOST:8786``.

Each (setup, seed) job becomes one Dask task (``run_task``: the worker builds
the setup's MassConfig itself, so a task ships a few hundred bytes, and
returns the RunResult with only the arrays the store keeps). The client, in
``tools.sweep.run_sweep``, keeps the SQLite store: a thread waits on the
futures in completion order and puts each result on the same queue the local
threads use, and the main thread stores it at once. So resuming, the progress
bar and the ETA are the local sweep's.

Exactly once: a task whose worker dies is re-run by the scheduler on another
worker (its future still resolves once); the executor delivers a job at most
once (``_delivered``) and the store's ``INSERT OR IGNORE`` on the (key, seed)
primary key refuses a second row even across two clients on one store.

Warm numba cache: ``WarmUp``, a worker plugin registered before any task is
submitted, runs ``world.mass.warm_up`` on every worker (and on every worker
that joins later) off the worker's event loop; ``run_task`` calls it too (a
no-op once warm).

The workers need the same pherocom (``pip install 'pherocom[cluster]'``) and
the client must reach every worker's address (results come straight from the
worker that computed them).

>>> normalise_address("tcp://10.0.0.5:8786"), normalise_address("node7"), normalise_address("tcp://[::1]:9000")
('tcp://10.0.0.5:8786', 'tcp://node7:8786', 'tcp://[::1]:9000')
>>> normalise_address("http://node7:8786")
Traceback (most recent call last):
...
pherocom.agent.errors.UsageError: --scheduler 'http://node7:8786': give tcp://HOST:PORT (or tls://HOST:PORT), e.g. tcp://10.0.0.5:8786
"""

from __future__ import annotations

import asyncio
import queue
import re
import threading
import uuid
from collections.abc import Sequence
from dataclasses import replace
from functools import lru_cache

import numpy as np

from pherocom.agent.errors import UsageError
from pherocom.world.mass import MassConfig, RunResult, run_one, warm_up

DEFAULT_PORT = 8786
CONNECT_TIMEOUT = 10.0  # seconds to reach the scheduler before giving up (exit 1)

_ADDRESS = re.compile(r"^(?:(tcp|tls)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)(?::(\d{1,5}))?$")


class ClusterError(RuntimeError):
    """The cluster cannot be reached or lost the sweep's tasks (exit status 1)."""


def normalise_address(spec: str) -> str:
    """'HOST', 'HOST:PORT', 'tcp://HOST:PORT' or 'tls://HOST:PORT' -> 'tcp://HOST:PORT'."""
    m = _ADDRESS.match(str(spec or "").strip())
    port = int(m.group(3)) if m and m.group(3) else DEFAULT_PORT
    if not m or not 1 <= port <= 65535:
        raise UsageError(f"--scheduler {spec!r}: give tcp://HOST:PORT (or tls://HOST:PORT), e.g. tcp://10.0.0.5:8786")
    return f"{m.group(1) or 'tcp'}://{m.group(2)}:{port}"


# ---------------------------------------------------------------------------
# worker side
# ---------------------------------------------------------------------------
@lru_cache(maxsize=256)
def _config(setup) -> MassConfig:
    cfg = setup.config()
    cfg.start_cells  # noqa: B018 - resolve the map and start cells once per worker process
    return cfg


def _empty_like_kind(a: np.ndarray) -> np.ndarray:
    return np.zeros((0,) * a.ndim, a.dtype)


def run_task(setup, seed: int, kinds: tuple[str, ...]) -> RunResult:
    """One run on a worker; arrays the store does not keep are sent back empty."""
    cfg = _config(setup)
    warm_up(cfg)
    res = run_one(cfg, int(seed))
    slim = {k: _empty_like_kind(getattr(res, k)) for k in ("cellsteps", "heatmaps", "tp_steps") if k not in kinds}
    return replace(res, trails=None, **slim)


def _warm() -> str:
    warm_up(MassConfig.of(env="E1", robots=3))
    from pherocom import __version__
    return __version__


try:
    from distributed import WorkerPlugin as _PluginBase
except ImportError:  # the cluster extra is not installed; connect() says so
    _PluginBase = object


class WarmUp(_PluginBase):
    """Loads the numba kernels on a worker before it runs its first task."""

    name = "pherocom-warm-up"

    async def setup(self, worker) -> None:
        await asyncio.get_running_loop().run_in_executor(None, _warm)


# ---------------------------------------------------------------------------
# client side
# ---------------------------------------------------------------------------
class DaskExecutor:
    """Runs a sweep's jobs as tasks on a Dask cluster; see ``tools.sweep.run_sweep``."""

    def __init__(self, client, address: str) -> None:
        self.client = client
        self.address = address
        self._lock = threading.Lock()
        self._futures: dict = {}  # future key -> (future, job), until delivered or cancelled
        self._delivered: set[tuple[str, int]] = set()
        self._thread: threading.Thread | None = None
        self._stopped = False
        self.duplicates = 0  # deliveries refused because the job was already delivered

    # -- sizing -----------------------------------------------------------
    @property
    def workers(self) -> int:
        """Worker threads in the cluster now (at least 1, for the estimate)."""
        try:
            return max(1, sum(self.client.nthreads().values()))
        except Exception:
            return 1

    def describe(self) -> str:
        try:
            n = len(self.client.nthreads())
        except Exception:
            n = 0
        return f"{self.workers} thread(s) of {n} Dask worker(s) at {self.address}"

    # -- the executor protocol of run_sweep --------------------------------
    def start(self, jobs: Sequence, kinds_for, results: queue.Queue) -> None:
        from distributed import as_completed

        token = uuid.uuid4().hex[:8]
        futures = []
        n = len(jobs)
        with self._lock:
            for i, job in enumerate(jobs):
                kinds = tuple(kinds_for(job)) if kinds_for else ()
                f = self.client.submit(run_task, job.setup, job.seed, kinds, pure=False, priority=n - i,
                                       key=f"pherocom-{token}-{job.setup.key}-s{job.seed}")
                self._futures[f.key] = (f, job)
                futures.append(f)
        self._thread = threading.Thread(target=self._collect, args=(as_completed(futures, loop=self.client.loop), results),
                                        name="sweep-dask", daemon=True)
        self._thread.start()

    def _collect(self, done, results: queue.Queue) -> None:
        for f in done:
            with self._lock:
                entry = self._futures.get(f.key)
                if entry is None or self._stopped:
                    continue
            job = entry[1]
            try:  # may take a while: the worker holding the result may die and the task be re-run
                res, err = f.result(), None
            except BaseException as e:  # a task error, or the scheduler lost the task
                res, err = None, e
                if f.status == "cancelled" and not self._stopped:
                    err = ClusterError(f"the cluster at {self.address} lost the task (scheduler gone?)")
            self._deliver(job, res, err, results, f.key)

    def _deliver(self, job, res, err, results: queue.Queue, key=None) -> bool:
        """Put the job's result on the queue once, then forget its future (in that order: see done())."""
        pair = (job.setup.key, int(job.seed))
        with self._lock:
            if self._stopped:  # cancelled: the stored runs stay, this one is dropped
                return False
            fresh = pair not in self._delivered
            if fresh:
                self._delivered.add(pair)
                results.put((job, res, err))
            else:
                self.duplicates += 1
            self._futures.pop(key, None)
        return fresh

    def running(self) -> int:
        with self._lock:
            return len(self._futures)

    def done(self) -> bool:
        """Nothing more will reach the results queue (a result is queued before its future is forgotten)."""
        with self._lock:
            return not self._futures

    def stop(self, level: int) -> str:
        """Cancel every task not yet delivered (a running task finishes on its worker, unread)."""
        with self._lock:
            self._stopped = True
            futures = [f for f, _ in self._futures.values()]
            self._futures.clear()
        if futures:
            try:
                self.client.cancel(futures)
            except Exception:
                pass
        return f"stopping: cancelled {len(futures)} run(s) on the cluster; the stored runs stay"

    def close(self) -> None:
        try:
            self.client.close(timeout=5)
        except Exception:
            pass

    def __enter__(self) -> "DaskExecutor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def connect(spec: str, timeout: float | None = None) -> DaskExecutor:
    """A client of the scheduler at ``spec`` with the warm-up plugin on every worker.

    UsageError for a bad address; ClusterError when the scheduler cannot be reached.
    """
    address = normalise_address(spec)
    try:
        from distributed import Client
    except ImportError:
        raise ClusterError("--scheduler needs Dask distributed: pip install 'pherocom[cluster]'") from None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT if timeout is None else timeout, set_as_default=False)
    except Exception as e:  # OSError, TimeoutError, CommClosedError ...
        raise ClusterError(f"cannot reach the Dask scheduler at {address}: {_one_line(e)}") from None
    try:
        client.register_plugin(WarmUp(), name=WarmUp.name)
    except Exception as e:
        client.close()
        raise ClusterError(f"the Dask workers at {address} cannot load pherocom "
                           f"(install the same pherocom on every worker host): {_one_line(e)}") from None
    return DaskExecutor(client, address)


def _one_line(e: BaseException) -> str:
    s = " ".join(str(e).split()) or type(e).__name__
    return s if len(s) < 200 else s[:197] + "..."
