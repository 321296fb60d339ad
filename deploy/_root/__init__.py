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


def cache_folder(name: str, create: bool = True):
    """A writable folder ``name`` under the user's cache (else the temporary folder), created;
    None if neither can hold it. ``create=False``: the first such folder that exists, or None."""
    for base in _cache_bases():
        if not create:
            if (base / name).is_dir():
                return base / name
            continue
        try:
            (base / name).mkdir(parents=True, exist_ok=True)
            if _os.access(base / name, _os.W_OK):
                return base / name
        except OSError:
            continue
    return None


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
