"""The mass engine's kernels compiled ahead of time, when a current build exists; else numba's JIT.

``make`` builds the paper's path (world.lockstep.advance with no ViBIT rule, radio model or
cycle counters, faults and ``exclusive`` included) into an extension module (world/aot_build.py).
A run that calls only that module never calls a numba dispatcher, so it skips numba's first-call
set-up (type resolution, the CPU target, LLVM, loading the cached kernels). The module is used
only when it was built from these sources (``pherocom.source_hash()``), by this Python, numpy and
numba, on a CPU whose features this one has, and only for arguments of the types it was compiled
for (it does not check them itself); anything else runs the JIT, whose results are the same.

``PHEROCOM_AOT``: unset or ``auto`` as above, ``off`` always the JIT, ``verbose`` also says on
stderr which kernel runs and why. A failed build leaves a note (one line on stderr per process).
Nothing here imports numba unless the JIT runs.
"""

from __future__ import annotations

import functools
import os
import sys
import threading
from importlib import machinery, util
from pathlib import Path

import numpy as np

import pherocom

from .rundir.atomic import read_json

MODULE = "lockstep_aot"  # the extension's name (its init function is PyInit_lockstep_aot)
INFO = MODULE + ".json"  # what it was built from and for: build_key() and the arguments' spec
FAILED = MODULE + ".failed"  # a failed build's error, so runs say why they use the JIT
_NOT_BUILT = "not built for these sources (make builds it: python -m pherocom.world.aot_build)"
# numba settings that change the JIT's code: with any set, the JIT compiles what they ask for
_NUMBA_CODEGEN_VARS = ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "NUMBA_ENABLE_AVX", "NUMBA_OPT", "NUMBA_DISABLE_JIT",
                       "NUMBA_BOUNDSCHECK", "NUMBA_FASTMATH")


def folder(create: bool = False) -> Path | None:
    """Where the build of the current sources lives (None: not there; ``create``: made for a build)."""
    h = pherocom.source_hash()
    return pherocom.cache_folder(f"aot-{h}", create) if h else None


@functools.cache  # fixed for the process; asked at every load and build
def cpu_flags() -> list[str]:
    """The CPU's feature flags (Linux's /proc/cpuinfo), sorted; [] where unknown."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return sorted(set(line.split(":", 1)[1].split()))
    except OSError:
        pass
    return []


@functools.cache
def _dist_version(name: str) -> str:
    """An installed distribution's version from its dist-info metadata, the same whether or not it is
    imported (a build made by a process with numba loaded is then found by one without it);
    importlib.metadata, the fallback, costs ~60 ms of a run's start-up."""
    spec = util.find_spec(name)
    if spec is not None and spec.origin:
        for d in Path(spec.origin).parent.parent.glob(f"{name}-*.dist-info"):
            try:
                with open(d / "METADATA", encoding="utf-8") as f:
                    for line in iter(f.readline, "\n"):  # the headers end at the first blank line
                        if line.startswith("Version:"):
                            return line.split(":", 1)[1].strip()
                        if not line:
                            break
            except OSError:
                pass
    from importlib.metadata import version

    return version(name)


def module_path(where: Path) -> Path:
    """The compiled module's file in the build folder ``where``."""
    return where / (MODULE + machinery.EXTENSION_SUFFIXES[0])


def build_key() -> dict:
    """What a build depends on besides its sources' hash (its folder)."""
    return {"python": sys.version.split()[0], "numpy": np.__version__, "numba": _dist_version("numba"),
            "suffix": machinery.EXTENSION_SUFFIXES[0]}


def arg_spec(a) -> list | str:
    """The types numba would give an argument, as JSON: arrays by dtype, dimensions, layout and
    writability, named tuples field by field, scalars by their Python type."""
    if isinstance(a, np.ndarray):
        layout = "C" if a.flags.c_contiguous else "F" if a.flags.f_contiguous else "A"
        return f"{a.dtype.str}:{a.ndim}:{layout}:{'w' if a.flags.writeable else 'r'}"
    if isinstance(a, tuple):
        return [type(a).__name__] + [arg_spec(x) for x in a]
    return type(a).__name__


def codegen_settings() -> list[str]:
    """numba settings in force that change the JIT's code (then neither a build nor its use)."""
    asked = [v for v in _NUMBA_CODEGEN_VARS if v in os.environ]
    return asked + [".numba_config.yaml"] if Path(".numba_config.yaml").exists() else asked


def find(mode: str, where: Path | None) -> tuple[object, list | None, str]:
    """The build in ``where`` if a run may use it: (module, its arguments' spec, where), else
    (None, None, why not). ``mode``: PHEROCOM_AOT's value."""
    if mode == "off":
        return None, None, "PHEROCOM_AOT=off"
    asked = codegen_settings()
    if asked:
        return None, None, f"{asked[0]} is set"
    if where is None:
        return None, None, _NOT_BUILT
    if (where / FAILED).exists():
        return None, None, f"the build failed: {where / FAILED}"
    info = read_json(where / INFO)
    if not isinstance(info, dict):
        return None, None, _NOT_BUILT
    key = build_key()
    if info.get("key") != key:
        return None, None, f"built for {info.get('key')}, not {key}"
    missing = set(info.get("cpu_flags", ["?"])) - set(cpu_flags())
    if missing:
        return None, None, f"built for a CPU with {' '.join(sorted(missing)[:4])}, which this one lacks"
    try:
        spec = util.spec_from_file_location(MODULE, module_path(where))
        mod = util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    except (ImportError, OSError) as e:
        return None, None, f"the build cannot be loaded: {e}"
    return mod, info["advance"], str(where)


class _Kernels:
    """The loaded module (or None) and why; loaded once per process, on first use."""

    def __init__(self) -> None:
        self.module = None
        self.spec: list | None = None
        self.why = ""
        self.loaded = False
        self.verbose = self.told = False

    def load(self, where: Path | None = None) -> None:
        mode = os.environ.get("PHEROCOM_AOT", "auto").strip().lower()
        self.module, self.spec, self.why = find(mode, where or folder())
        self.loaded = True
        self.verbose = mode == "verbose"
        if self.verbose or (self.module is None and self.why.startswith("the build failed")):
            kind = "kernels compiled ahead of time from" if self.module else "numba's JIT kernels:"
            print(f"pherocom: {kind} {self.why}", file=sys.stderr)

_K = _Kernels()
_LOCK = threading.Lock()  # run_many's threads may start their runs together


def _kernels() -> _Kernels:
    if not _K.loaded:
        with _LOCK:
            if not _K.loaded:
                _K.load()
    return _K


def reload(where: Path | None = None) -> str:
    """Look for the build again (in ``where``, else the current sources' folder), reading
    PHEROCOM_AOT anew; returns what was found or why the JIT runs."""
    global _K
    k = _Kernels()
    k.load(where)
    _K = k
    return k.why


def advance_for(args: tuple):
    """world.lockstep.advance compiled ahead of time if it was built for these arguments' types,
    else the JIT's (same results)."""
    k = _kernels()
    if k.module is not None:
        if arg_spec(args) == k.spec:
            return k.module.advance
        if k.verbose and not k.told:  # a ViBIT rule, a radio model or counters: the JIT's own signatures
            k.told = True
            print("pherocom: numba's JIT kernels for runs off the paper's path", file=sys.stderr)
    from .lockstep import advance

    return advance


def using_aot() -> bool:
    """Whether the compiled module is loaded (for tests and ``PHEROCOM_AOT=verbose``)."""
    return _kernels().module is not None
