"""The ``pherocom`` command: one argparse tree, one sub-command per job.

Each sub-command module exposes ``add_*_commands(subparsers)`` that registers
its parsers with ``set_defaults(func=...)``; ``func(args) -> int`` is the exit
status. Usage and input errors (``UsageError``, ``ModelError``, ``MapError``:
the ValueError subclasses raised while validating input) end with one line on
stderr and exit status 2; Ctrl-C ends with status 130 after the command saved its work.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
from collections.abc import Sequence

# numpy's OpenBLAS starts a thread per core at import, and it spins while numpy loads: ~0.1 s of CPU in
# every process here (a mass run's start-up 0.30 -> 0.19 s), inherited by the robots, workers and trials
# it starts. pherocom makes no BLAS call that threads would speed up; a user's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


from pherocom.agent.errors import Parser, UsageError


def _input_errors() -> tuple[type[BaseException], ...]:
    from pherocom.agent.params import ModelError
    from pherocom.world.maps import MapError

    return (UsageError, ModelError, MapError)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The whole tree, or with ``command`` only the sub-commands of the module that registers it:
    a subparser's help, defaults and errors do not depend on its siblings, and the other modules'
    imports (zenoh, the launcher, the sweeps, matplotlib's users) are seconds of a short run's CPU."""
    from pherocom import __version__

    p = Parser(prog="pherocom", description="PheroCom: swarm coordination with virtual pheromone")
    p.add_argument("--version", action="version", version=f"pherocom {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    from . import commands

    for register in commands.registrations(command):
        register(sub)
    # the composition root: tools/ does not import deploy/, so reproduce's swarm runs get the launcher here
    p.set_defaults(run_swarm=_run_swarm_quietly)
    return p


def _run_swarm_quietly(spec) -> dict:
    from .swarm_cmd import run_swarm_quietly

    return run_swarm_quietly(spec)


def _command_in(argv: Sequence[str]) -> str | None:
    """The sub-command named first, if it is one (options before it, such as --help, need the whole tree)."""
    from . import commands

    return argv[0] if argv and commands.is_known(argv[0]) else None


def main(argv: Sequence[str] | None = None) -> int:
    """The command; ``argv`` None: the process's own (sys.argv), and the process ends after it."""
    as_program = argv is None
    argv = sys.argv[1:] if as_program else list(argv)
    parser = build_parser(_command_in(argv))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except _input_errors() as e:
        print(f"pherocom {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pherocom {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    finally:
        if as_program:
            # the interpreter's teardown would collect numba's and LLVM's objects one by one (about
            # 0.25 s of CPU after a mass run): frozen, the OS frees them; atexit handlers still run
            gc.freeze()
