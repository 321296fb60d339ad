"""PheroCom: decentralised swarm coordination with virtual pheromone.

Sub-packages: ``agent`` (the one model implementation), ``world`` (maps, the
lockstep mass engine, the pymunk world server), ``transport`` (ViBIT over
Zenoh), ``deploy`` (CLI and launcher), ``tools`` (viewer, sweeps, reports).
"""

import functools as _functools
import os as _os

__version__ = "0.1.0"


@_functools.cache  # 7 ms of reading and hashing, wanted twice by a run (numba's cache, the compiled kernels)
def source_hash() -> str | None:
    """16 hex digits of the kernels' sources (every .py of agent, world and transport), or None
    when they cannot be read. Compiled kernels (numba's cache, world/aot_build.py's module) are
    kept per hash: numba invalidates a cached function when its own file changes, not when a
    kernel it calls (in another module) does."""
    import hashlib
    from pathlib import Path

    h = hashlib.sha1()
    try:
        import importlib.util

        for mod in ("pherocom.agent", "pherocom.world", "pherocom.transport"):
            spec = importlib.util.find_spec(mod)
            for loc in (spec.submodule_search_locations or []) if spec else []:
                for f in sorted(Path(loc).glob("*.py")):
                    h.update(f.name.encode())
                    h.update(f.read_bytes())
    except (OSError, ImportError, ValueError):
        return None
    return h.hexdigest()[:16]


def _cache_bases():
    import tempfile
    from pathlib import Path

    return (Path(_os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "pherocom",
            Path(tempfile.gettempdir()) / "pherocom")


# Superseded compiled kernels are pruned when a new folder of their kind is made: the most recent
# KEEP_FOLDERS stay, and nothing used in the last PRUNE_AFTER_S (a run from another checkout or an
# older source may be loading from it now). Each source edit makes a new folder, ~5 MB each.
KEEP_FOLDERS = 4
PRUNE_AFTER_S = 3 * 86400


def cache_folder(name: str, create: bool = True):
    """A writable folder ``name`` under the user's cache (else the temporary folder), created;
    None if neither can hold it; it is marked as used now (``prune_folders`` keeps the recently used
    ones). ``create=False``: the first such folder that exists, or None, its mark unchanged."""
    if not create:
        return next((base / name for base in _cache_bases() if (base / name).is_dir()), None)
    for base in _cache_bases():
        try:
            new = not (base / name).is_dir()
            (base / name).mkdir(parents=True, exist_ok=True)
            if _os.access(base / name, _os.W_OK):
                _os.utime(base / name)
                if new:
                    prune_folders(base, name.split("-", 1)[0] + "-")  # this one, just marked, stays
                return base / name
        except OSError:
            continue
    return None


def prune_folders(base, prefix: str, now: float | None = None) -> list[str]:
    """Remove the folders ``prefix*`` of ``base`` past the KEEP_FOLDERS most recently used
    (modified) that were not used in the last PRUNE_AFTER_S seconds; their names.

    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> for i in range(7):
    ...     (d / f"numba-{i}").mkdir(); _os.utime(d / f"numba-{i}", (i * 86400, i * 86400))
    >>> (d / "aot-0").mkdir()
    >>> prune_folders(d, "numba-", now=10 * 86400)  # days 6..3 are the 4 kept; 2 and 1 are 8-9 days old
    ['numba-2', 'numba-1', 'numba-0']
    >>> sorted(p.name for p in d.iterdir())
    ['aot-0', 'numba-3', 'numba-4', 'numba-5', 'numba-6']
    """
    import shutil
    import time

    now = time.time() if now is None else now
    try:
        found = [(p.stat().st_mtime, p) for p in base.iterdir() if p.name.startswith(prefix) and p.is_dir()]
    except OSError:
        return []
    gone = []
    for mtime, p in sorted(found, key=lambda f: f[0], reverse=True)[KEEP_FOLDERS:]:
        if now - mtime > PRUNE_AFTER_S:
            shutil.rmtree(p, ignore_errors=True)
            gone.append(p.name)
    return gone


def _numba_cache_dir() -> None:
    """Key numba's on-disk cache by the kernels' source (one folder per source_hash(), so an
    edited agent/ kernel never runs stale inside the lockstep engine); set NUMBA_CACHE_DIR
    yourself to override."""
    if "NUMBA_CACHE_DIR" in _os.environ:
        return
    h = source_hash()
    folder = cache_folder(f"numba-{h}") if h else None  # numba refuses to cache into a folder it cannot write
    if folder is not None:
        _os.environ["NUMBA_CACHE_DIR"] = str(folder)


_numba_cache_dir()
