"""Zenoh session configuration shared by every process (as in zenoh-python's examples).

Multicast scouting is OFF by default: a swarm on one host finds itself through
explicit endpoints (one process listens, the others connect, gossip does the
rest), so runs on the same LAN never join each other by accident. Zenoh's
shared-memory transport is OFF too: every payload here is small, and a SIGKILLed
process would leave its 16 MB segment behind in /dev/shm.

>>> import argparse
>>> p = argparse.ArgumentParser()
>>> add_zenoh_args(p)
>>> a = p.parse_args(["--connect", "tcp/127.0.0.1:7447", "--connect", "tcp/10.0.0.2:7447"])
>>> a.mode, a.connect, a.listen, a.multicast_scouting
(None, ['tcp/127.0.0.1:7447', 'tcp/10.0.0.2:7447'], [], False)
>>> conf = zenoh_config_from_args(a)
>>> json.loads(conf.get_json("mode")), json.loads(conf.get_json("scouting/multicast/enabled"))
('peer', False)
>>> json.loads(conf.get_json("connect/endpoints"))
['tcp/127.0.0.1:7447', 'tcp/10.0.0.2:7447']
>>> json.loads(conf.get_json("transport/shared_memory/enabled"))
False
>>> loopback_endpoint(7447)
'tcp/127.0.0.1:7447'
"""

from __future__ import annotations

import argparse
import json
import math
import re
import socket
from collections.abc import Sequence
from pathlib import Path

import zenoh

MODES = ("peer", "client", "router")


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    """--mode, --connect, --listen, --cfg FILE, --[no-]multicast-scouting."""
    g = parser.add_argument_group("zenoh")
    g.add_argument("--mode", choices=MODES, default=None,
                   help="zenoh session mode (default: the --cfg file's, else peer)")
    g.add_argument("--connect", metavar="ENDPOINT", action="append", default=[],
                   help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--listen", metavar="ENDPOINT", action="append", default=[],
                   help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")
    g.add_argument("--cfg", metavar="FILE", default=None,
                   help="zenoh JSON5 config file; the options above override it")
    g.add_argument("--multicast-scouting", action=argparse.BooleanOptionalAction, default=False,
                   help="find peers by UDP multicast (default: off, even if --cfg enables it)")


def zenoh_config(mode: str | None = "peer", connect: Sequence[str] = (), listen: Sequence[str] = (),
                 cfg_file: str | Path | None = None, multicast_scouting: bool | None = False,
                 shared_memory: bool | None = False) -> zenoh.Config:
    """A zenoh.Config: the JSON5 file if given, then these settings on top.

    Empty ``connect``/``listen`` keep the file's (or zenoh's default) endpoints;
    ``mode`` / ``multicast_scouting`` / ``shared_memory`` None keep the file's value.
    """
    if mode is not None and mode not in MODES:
        raise ValueError(f"zenoh mode must be one of {', '.join(MODES)}, got {mode!r}")
    if cfg_file is not None:
        try:
            text = Path(cfg_file).read_text()
        except OSError as e:
            raise ValueError(f"cannot read zenoh config {cfg_file}: {e.strerror}") from None
        except UnicodeDecodeError:
            raise ValueError(f"zenoh config {cfg_file} is not UTF-8 text") from None
        try:
            conf = zenoh.Config.from_json5(text)
        except Exception as e:  # zenoh raises ZError for syntax and schema errors
            raise ValueError(f"bad zenoh config {cfg_file}: {zenoh_message(e)}") from None
    else:
        conf = zenoh.Config()
    for ep in [*connect, *listen]:
        m = re.fullmatch(r"(tcp|udp|tls|quic|ws)/(.+):(\d+)(?:[?#].*)?", str(ep))
        if m and not 0 <= int(m.group(3)) <= 65535:
            raise ValueError(f"zenoh endpoint {ep}: port {m.group(3)} is not in 0..65535")
    settings = [("mode", mode), ("connect/endpoints", list(connect) or None), ("listen/endpoints", list(listen) or None),
                ("scouting/multicast/enabled", None if multicast_scouting is None else bool(multicast_scouting)),
                ("transport/shared_memory/enabled", None if shared_memory is None else bool(shared_memory))]
    for key, value in settings:
        if value is None:
            continue
        try:
            conf.insert_json5(key, json.dumps(value))
        except Exception as e:  # e.g. a malformed endpoint
            raise ValueError(f"bad zenoh setting {key} = {json.dumps(value)}: {zenoh_message(e)}") from None
    return conf


# A router that idle sockets cannot starve (issue 20): zenoh closes any new link at once while
# ``accept_pending`` links are mid-handshake, and a link gets ``accept_timeout`` to finish it. The
# defaults (100 pending, 10 s) let 100 idle TCP connections from a stranger lock every member out
# for 10 s at a time; a member's handshake takes milliseconds, so 2 s sheds idle sockets fast and
# 1024 pending ones fit in the launcher's file descriptors.
ROUTER_ACCEPT_TIMEOUT_MS = 2000
ROUTER_ACCEPT_PENDING = 1024
# and members that wait for the router instead of failing at the first refusal (zenoh's client
# default is one try): a restarted world, ctl or a late robot get in once a hold is shed
CLIENT_CONNECT_TIMEOUT_MS = 15000


def harden_router(conf: zenoh.Config) -> zenoh.Config:
    """Bounded pending links with a short accept time-out on a router's config.

    >>> c = harden_router(zenoh.Config())
    >>> json.loads(c.get_json("transport/unicast/accept_timeout")), json.loads(c.get_json("transport/unicast/accept_pending"))
    (2000, 1024)
    """
    conf.insert_json5("transport/unicast/accept_timeout", str(ROUTER_ACCEPT_TIMEOUT_MS))
    conf.insert_json5("transport/unicast/accept_pending", str(ROUTER_ACCEPT_PENDING))
    return conf


VIBIT_CAP_FACTOR = 4.0  # a member's ViBIT puts the router lets in: this many times its fastest steps (a
# receiver counts what passes beyond 1.5 times as flood: transport/link.FloodGate)


def cap_vibit(conf: zenoh.Config, key_expr: str, hz: float) -> zenoh.Config:
    """A router that lets each member (each session: zenoh keeps one downsampler per transport) put
    at most ``hz`` ViBIT frames per second on ``key_expr``, the rest dropped on arrival: one member's
    flood can neither fill the other members' rings nor the router's queues towards them.

    >>> c = cap_vibit(zenoh.Config(), "pherocom/r/vibit/**", 800)
    >>> [(d["flows"], d["rules"]) for d in json.loads(c.get_json("downsampling"))]
    [(['ingress'], [{'key_expr': 'pherocom/r/vibit/**', 'freq': 800.0}])]
    """
    if not (math.isfinite(hz) and hz > 0):
        raise ValueError(f"a ViBIT cap needs a rate > 0 per second, got {hz}")
    conf.insert_json5("downsampling", json.dumps([{"id": "vibit-cap", "flows": ["ingress"], "messages": ["put"],
                                                   "rules": [{"key_expr": key_expr, "freq": float(hz)}]}]))
    return conf


def patient_client(conf: zenoh.Config, timeout_ms: int = CLIENT_CONNECT_TIMEOUT_MS) -> zenoh.Config:
    """A client that retries its connection for ``timeout_ms`` (every 0.25 s, then up to every second).

    >>> json.loads(patient_client(zenoh.Config()).get_json("connect/timeout_ms"))
    15000
    """
    conf.insert_json5("connect/timeout_ms", str(int(timeout_ms)))
    conf.insert_json5("connect/retry", json.dumps({"period_init_ms": 250, "period_max_ms": 1000,
                                                    "period_increase_factor": 2}))
    return conf


def zenoh_message(e: BaseException) -> str:
    """Zenoh's error text on one line, without its Rust debug wrapping and source paths.

    >>> zenoh_message(ValueError('Json5Err(Message { msg: "Endpoints must be of the form <protocol>/<address>: '
    ...                          'garbage at /root/.cargo/x/endpoint.rs:615.", location: None }) at /root/y.rs:86.'))
    'Endpoints must be of the form <protocol>/<address>: garbage'
    """
    text = str(e)
    m = re.search(r'msg: "(.*?)"(?:, location|\s*\})', text, re.S)
    if m:
        text = m.group(1)
    text = re.sub(r"\s+at /\S+\.rs:\d+\.?", "", text)  # "... at /root/.cargo/.../config.rs:86."
    m = re.search(r"-->\s*(\d+):(\d+).*?\n\s*=\s*(.+)", text, re.S)  # a JSON5 syntax error, drawn over lines
    if m:
        return f"line {m.group(1)}, column {m.group(2)}: {m.group(3).strip()}"
    lines = [ln.strip(" |^-") for ln in text.splitlines()]
    return " ".join(ln for ln in lines if ln).strip() or type(e).__name__


def zenoh_config_from_args(args: argparse.Namespace) -> zenoh.Config:
    """The config for arguments added by :func:`add_zenoh_args`."""
    mode = args.mode or (None if args.cfg else "peer")
    return zenoh_config(mode, args.connect, args.listen, args.cfg, args.multicast_scouting)


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port free right now (another process may still take it before zenoh binds it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def loopback_endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{int(port)}"
