"""``pherocom ctl``: control a running swarm over Zenoh.

::

    pherocom ctl --out runs/NAME status          # endpoint and run id from the run directory
    pherocom ctl --connect tcp/127.0.0.1:7447 kill 2
    pherocom ctl ... pause 1 5 | resume 1 | restart 0 | add 2 | loss 0.3 | loss ge:0.05,0.2 |
    partition 0,1/2 | heal | stop

Each command is a Zenoh query on ``pherocom/<run>/ctl/<command>`` (JSON payload) answered by the
launcher, which acts and replies ``{"ok": true, "message": ...}`` or ``{"ok": false, "error":
...}``. Without ``--run`` (or ``--out``), the run is found by asking ``pherocom/*/ctl/status``;
it must then be the only run on that Zenoh network. Exit status: 0 done, 2 refused (bad
command, unknown robot...), 1 no swarm answered.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from pherocom.agent.errors import UsageError
from pherocom.transport.control import OPS, Command

CTL_CONNECT_TIMEOUT_MS = 4000  # ctl waits this long for a router that is shedding idle sockets


def _query(session, key: str, payload: dict, timeout: float) -> list[dict]:
    out = []
    for reply in session.get(key, payload=json.dumps(payload), timeout=timeout):
        if reply.ok is not None:
            try:
                out.append(json.loads(reply.ok.payload.to_bytes()))
            except ValueError:
                continue
    return out


def _target(args: argparse.Namespace) -> tuple[list[str], str | None, str | None]:
    """(endpoints, run, operator credential file) from --connect/--run/--auth, else the run
    directory's config (--out), else PHEROCOM_CONNECT."""
    from pherocom.transport.keys import check_run

    connect, run, auth = list(args.connect), args.run, getattr(args, "auth", None)
    if args.out:
        from pherocom.world import rundir

        cfg = rundir.read_config(args.out)
        if cfg is None:
            raise UsageError(f"{rundir.config_path(args.out)} is not a swarm run's config "
                             "(is --out a swarm run directory?)")
        connect = connect or cfg.get("connect") or []
        run = run or cfg.get("run")
        if auth is None and cfg.get("zenoh_auth_dir"):  # the operator's credential (transport/credentials.py)
            from pherocom.transport.credentials import user_path

            auth = str(user_path(cfg["zenoh_auth_dir"], "operator"))
            if not Path(auth).exists() and (Path(args.out) / rundir.SUMMARY).exists():
                raise UsageError(f"run {run} in {args.out} has ended: its credentials were removed with it "
                                 "(--keep-secrets keeps them)")
    if not connect and os.environ.get("PHEROCOM_CONNECT"):
        connect = [os.environ["PHEROCOM_CONNECT"]]
    if not connect:
        raise UsageError("need --connect ENDPOINT or --out RUN_DIR (the launcher prints both)")
    if run is not None:
        try:
            check_run(run, "--run")
        except ValueError as e:
            raise UsageError(str(e)) from None
    return connect, run, auth


def _print_replies(replies: list[dict], cmd: str, as_json: bool) -> int:
    """Each run's answer on stdout (its error on stderr); 2 when any refused."""
    code = 0
    for r in replies:
        if as_json:
            print(json.dumps(r, indent=1))
        elif not r.get("ok"):
            print(f"pherocom ctl: error: {r.get('error')}", file=sys.stderr)
        elif cmd == "status":
            print(f"run {r['run']} ({r['env']}): {r['elapsed_s']:.1f} s, sim {r.get('sim_seconds') or 0:.1f} s, "
                  f"task-points {r.get('task_points')}, world pid {r.get('world_pid')}")
            for x in r["robots"]:
                state = "dead" if not x["alive"] else ("paused" if x["paused"] else x.get("state") or "?")
                print(f"  robot {x['id']:>3}  pid {str(x['pid']):>7}  {state:<13} steps {x['steps']:>6}  "
                      f"aggregations {x['aggregations']:>6}  cell {x.get('cell')}")
        else:
            print(r.get("message"))
        if not r.get("ok"):
            code = 2
    return code


def ctl_main(args: argparse.Namespace) -> int:
    from pherocom.transport.keys import ctl_key
    from pherocom.transport.node import open_session

    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise UsageError(f"--timeout must be a number of seconds > 0, got {args.timeout}")
    connect, run, auth = _target(args)
    op = OPS[args.ctl_command]
    command = Command.from_ctl([op.name] + [v for a in op.args if (v := getattr(args, a.rstrip("?"))) is not None])
    cmd, payload = command.op, command.payload()  # heal is a partition with no groups
    try:
        mode = args.mode or "client"
        session = open_session(mode, connect, args.listen, args.cfg, auth or None,
                               CTL_CONNECT_TIMEOUT_MS if mode == "client" else None)
    except ValueError as e:  # a bad endpoint or config, or an unreadable credential file
        raise UsageError(str(e)) from None
    except Exception as e:  # noqa: BLE001 - zenoh.ZError: nothing listening there, or refused
        from pherocom.transport.zconf import zenoh_message

        why = ("" if auth else " (a secure run refuses a session without the operator's credential: "
               "give --out RUN_DIR or --auth FILE)")
        print(f"pherocom ctl: error: cannot reach {', '.join(connect)}: {zenoh_message(e)}{why}", file=sys.stderr)
        return 1
    try:
        if run is None:
            found = _query(session, ctl_key("status"), {}, args.timeout)
            runs = sorted({r.get("run") for r in found if r.get("run")})
            if not runs:
                print(f"pherocom ctl: error: no swarm answered on {', '.join(connect)}", file=sys.stderr)
                return 1
            if len(runs) > 1 and cmd != "status":
                raise UsageError(f"several runs answered ({', '.join(runs)}): pick one with --run")
            if cmd == "status" and len(runs) > 1:
                replies = found
            else:
                run = runs[0]
        if run is not None:
            replies = _query(session, ctl_key(cmd, run), payload, args.timeout)
        if not replies:
            print(f"pherocom ctl: error: run {run!r} did not answer on {', '.join(connect)}", file=sys.stderr)
            return 1
    finally:
        session.close()
    return _print_replies(replies, cmd, args.json)


def add_ctl_command(subparsers) -> None:
    from pherocom.transport.zconf import add_zenoh_args

    p = subparsers.add_parser("ctl", help="control a running swarm (kill, pause, restart, add, loss, partition, heal, status, stop)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--out", metavar="RUN_DIR", help="the swarm's run directory (gives endpoint and run id)")
    p.add_argument("--run", help="run id (printed by the launcher)")
    p.add_argument("--auth", metavar="FILE", default=None,
                   help="the operator's zenoh credential (default: RUN_DIR/auth/operator.json with --out)")
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the launcher's answer")
    p.add_argument("--json", action="store_true", help="print the launcher's JSON reply")
    add_zenoh_args(p)
    sub = p.add_subparsers(dest="ctl_command", metavar="COMMAND")
    sub.required = True
    for op in OPS.values():  # the vocabulary of transport.control; its Command parses the values
        s = sub.add_parser(op.name, help=op.help)
        for a in op.args:
            s.add_argument(a.rstrip("?"), nargs="?" if a.endswith("?") else None)
    p.set_defaults(func=ctl_main)
