"""Build the paper's path of the mass engine ahead of time (world/aot_kernels.py loads it).

``python -m pherocom.world.aot_build`` (``make`` runs it) compiles world.lockstep.advance, for the
argument types world/mass_run.py passes on the paper's path, and agent.rng.next_u64 into an
extension module with numba.pycc, in the folder of the current sources' hash. Two things make
the module's code the JIT's: it is compiled for this CPU's model and features (pycc's default is
a generic x86-64, without the AVX that agent/simd.py's max-merge asks for), and with the
dispatcher's own flags (nogil, no NRT, its error model) rather than pycc's defaults. A build
that fails leaves its error in the folder, and runs use the JIT.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import sys
import tempfile
import time
import traceback
from pathlib import Path

from . import aot_kernels
from .rundir.atomic import write_json


def sample_args() -> tuple:
    """advance()'s arguments as world/mass_run.py passes them on the paper's path (a tiny run)."""
    import numpy as np

    from .mass import MassConfig
    from .mass_run import lockstep_setup

    cfg = MassConfig.of(env="E1", robots=3, strategies="552", radius=6, steps=2)
    _, _, _, args = lockstep_setup(cfg, 1, np.zeros((0, cfg.n_robots, 2), np.int16))
    return args(1)


@contextlib.contextmanager
def _as_the_jit(dispatcher):
    """pycc compiling for the host CPU with ``dispatcher``'s flags, as the JIT does."""
    from numba.core import codegen, compiler
    from numba.pycc import compiler as pycc_compiler

    class HostAOTCodegen(codegen.AOTCPUCodegen):
        def _customize_tm_features(self):
            return self._get_host_cpu_features()

    def jit_flags():
        flags = compiler.Flags()
        dispatcher.targetdescr.options.parse_as_flags(flags, dispatcher.targetoptions)
        return flags

    saved = codegen.AOTCPUCodegen, pycc_compiler.Flags
    codegen.AOTCPUCodegen, pycc_compiler.Flags = HostAOTCodegen, jit_flags
    try:
        yield
    finally:
        codegen.AOTCPUCodegen, pycc_compiler.Flags = saved


def compile_module(out_dir: Path, verbose: bool = False) -> dict:
    """Compile the module into ``out_dir``; returns its INFO (what it was built from and for)."""
    import numba
    from numba.core import typing
    from numba.pycc import CC

    from . import lockstep

    from pherocom.agent import jit, rng

    jit.materialise()  # pycc types advance's callees and overloads: numba's real objects, registered

    args = sample_args()
    cc = CC(aot_kernels.MODULE, source_module=lockstep)
    cc.output_dir = str(out_dir)
    cc.target_cpu = "host"
    cc.use_nrt = False
    cc.verbose = verbose
    cc.export("advance", typing.signature(numba.types.none, *map(numba.typeof, args)))(lockstep.advance.py_func)
    # advance's generator steps, exported beside it: without it pycc links the JIT's own build of the
    # callee, compiled with numba's runtime, which the module does not carry
    cc.export("next_u64", "uint64(uint64[::1])")(rng.next_u64.py_func)
    with _as_the_jit(lockstep.advance):
        cc.compile()
    return {"key": aot_kernels.build_key(), "cpu_flags": aot_kernels.cpu_flags(), "advance": aot_kernels.arg_spec(args)}


def current(where: Path) -> bool:
    """Whether ``where`` holds a build a run would use (a failed, stale or unloadable one is rebuilt)."""
    return aot_kernels.find("auto", where)[0] is not None


def build(where: Path, verbose: bool = False) -> bool:
    """Build into ``where`` (atomically: a run sees the old build or the new one); on failure
    write the error to FAILED. Returns whether it built."""
    tmp = Path(tempfile.mkdtemp(prefix="build-", dir=where))
    try:
        info = compile_module(tmp, verbose)
        built = aot_kernels.module_path(where)
        os.replace(tmp / built.name, built)
        write_json(where / aot_kernels.INFO, info)
        (where / aot_kernels.FAILED).unlink(missing_ok=True)
        mod, _, why = aot_kernels.find("auto", where)
        if mod is None:  # e.g. a symbol of numba's runtime the module does not carry
            raise RuntimeError(f"the module built does not load: {why}")
        return True
    except Exception:  # any failure leaves the JIT in charge, and says why
        (where / aot_kernels.FAILED).write_text(traceback.format_exc())
        return False
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pherocom.world.aot_build", description=__doc__.split("\n\n")[0])
    ap.add_argument("--force", action="store_true", help="build even if a current build exists")
    ap.add_argument("--verbose", action="store_true", help="show the compiler's commands")
    a = ap.parse_args(argv)
    asked = aot_kernels.codegen_settings()
    if asked:  # the build would compile what they ask for, and runs would not use it
        print(f"pherocom: {asked[0]} is set: kernels not compiled ahead of time; runs use the JIT", file=sys.stderr)
        return 1
    where = aot_kernels.folder(create=True)
    if where is None:
        print("pherocom: no writable cache folder for the compiled kernels; runs use the JIT", file=sys.stderr)
        return 1
    if current(where) and not a.force:
        return 0
    t0 = time.process_time()
    ok = build(where, a.verbose)
    verdict = f"built in {time.process_time() - t0:.0f} s of CPU" if ok else f"failed (see {where / aot_kernels.FAILED})"
    print(f"pherocom: kernels compiled ahead of time into {where}: {verdict}", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
