"""``pherocom view``: attach a rerun viewer to a running swarm, or record it.

::

    pherocom view --connect tcp/127.0.0.1:7447 --run RUN --viewer web
    pherocom view --config runs/swarm-E1-.../config.json --viewer rrd:run.rrd

``pherocom swarm`` prints the run id and the endpoint to connect to in its
``ready`` line. The bridge (tools/viewer.py) only subscribes: it never slows
the robots. It ends when the run ends (``web`` keeps serving the page until
Ctrl-C; ``--no-linger`` ends it too), after ``--duration`` seconds, or on Ctrl-C.
"""

from __future__ import annotations

import argparse
import math


def add_viewer_commands(subparsers) -> None:
    from .viewer import add_view_args

    p = subparsers.add_parser(
        "view", help="watch a running swarm in rerun (spawn | web | rrd:PATH | grpc:URL)",
        description="Subscribe to a running swarm's zenoh key space and log it to rerun: the map, robots, "
                    "trails, every robot's pheromone map, ViBIT transmissions and counters.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_view_args(p)
    p.set_defaults(func=cmd_view)


def cmd_view(args: argparse.Namespace) -> int:
    from pherocom.agent.errors import UsageError

    from .rerun_log import check_usable
    from .viewer import ViewerError, cmd_from_args

    check_usable(args.viewer)
    for flag, port in (("--web-port", args.web_port), ("--grpc-port", args.grpc_port)):
        if port is not None and not 0 < port < 65536:
            raise UsageError(f"{flag} must be in 1..65535, got {port}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration >= 0):
        raise UsageError(f"--duration must be >= 0 seconds, got {args.duration}")
    if not args.run and not args.config:
        raise UsageError("need --run RUN (with --connect ENDPOINT) or --config RUN_DIR/config.json")
    if not args.connect and not args.config:
        raise UsageError("need --connect ENDPOINT: the swarm's zenoh endpoint (pherocom swarm prints it)")
    try:
        return cmd_from_args(args)
    except ViewerError as e:  # nobody at the endpoint, no launcher for the run
        import sys

        print(f"pherocom view: error: {e}", file=sys.stderr)
        return 1
    except ValueError as e:  # a bad viewer spec or config file
        raise UsageError(str(e)) from None
