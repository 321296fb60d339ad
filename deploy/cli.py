"""The ``pherocom`` command: one argparse tree, one sub-command per job.

Each sub-command module exposes ``add_*_commands(subparsers)`` that registers
its parsers with ``set_defaults(func=...)``; ``func(args) -> int`` is the exit
status. Usage and input errors (``UsageError``, ``ModelError``, ``MapError``:
the ValueError subclasses raised while validating input) end with one line on
stderr and exit status 2; Ctrl-C ends with status 130 after the command saved its work.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


from pherocom.agent.errors import Parser, UsageError


def _input_errors() -> tuple[type[BaseException], ...]:
    from pherocom.agent.params import ModelError
    from pherocom.world.maps import MapError

    return (UsageError, ModelError, MapError)


def build_parser() -> argparse.ArgumentParser:
    from pherocom import __version__

    p = Parser(prog="pherocom", description="PheroCom: swarm coordination with virtual pheromone")
    p.add_argument("--version", action="version", version=f"pherocom {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    from . import commands

    for register in commands.registrations():
        register(sub)
    # the composition root: tools/ does not import deploy/, so reproduce's swarm runs get the launcher here
    from .swarm_cmd import run_swarm_quietly

    p.set_defaults(run_swarm=run_swarm_quietly)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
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
