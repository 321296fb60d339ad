"""The launcher's zenoh session: the router every child of the run dials, what the launcher
hears on it and the commands it sends.

:meth:`RunBus.open` opens the router (deploy/swarm.LaunchOptions' mode, listen, connect and
config; hardened and each member's ViBIT puts capped, transport/zconf.py; for a secure run its
users and access control, deploy/zenoh_auth.py) and declares, for the launcher's inbox and
presence (deploy/swarm_inbox.py, deploy/presence.py): the robots' and the world's statuses, the
remote robots' maps, every robot process's liveliness token (with history: those declared before
too), the config and ctl queryables, and the two command publishers. Zenoh undeclares what is
not kept, so the bus keeps them until :meth:`close`.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Sequence
from typing import Protocol

from pherocom.agent.errors import UsageError
from pherocom.world.specs import SwarmSpec

from . import zenoh_auth
from .supervisor import close_session
from .swarm_errors import SwarmError


class RouterOptions(Protocol):
    """What the bus reads of the launcher's options (deploy/swarm.LaunchOptions)."""

    mode: str
    connect: tuple[str, ...]
    listen: tuple[str, ...]
    zenoh_cfg: str | None
    multicast_scouting: bool
    tls: bool


class RunBus:
    def __init__(self, launch: RouterOptions) -> None:
        self.launch = launch
        self.session = None  # None until open()
        self.keys = None  # the run's key builders (transport/keys.Keys)
        self._cmd_world = self._cmd_robots = None
        self._held: list = []  # subscribers and queryables: kept, or zenoh undeclares them

    def open(self, config: SwarmSpec, security: zenoh_auth.RunSecurity, remote_ids: Sequence[int], inbox, presence,
             config_reply: Callable[[], dict]) -> tuple[str, str]:
        """Open the router and declare everything; what children here dial and what robots of other
        hosts dial. ``config_reply()``: the answer to a config query (the run's config now)."""
        import zenoh

        from pherocom.transport.keys import Keys

        listen = router_listen(self.launch)
        s = self.session = open_router(self.launch, config, security, listen)
        k = self.keys = Keys(config.run)

        def on_config_query(q) -> None:
            with q:
                q.reply(k.config, json.dumps(config_reply()))

        self._held = [
            s.declare_subscriber(k.status_all, inbox.on_status),
            s.declare_subscriber(k.world_status, inbox.on_world_status),
            # maps of remote robots only (a local one leaves its final map in robots/; deploy/robot.py)
            *(s.declare_subscriber(k.map(rid), inbox.on_map) for rid in remote_ids),
            # who is there: every robot process's token, those declared before us too (deploy/presence.py)
            s.liveliness().declare_subscriber(k.alive_all, presence.on_sample, history=True),
            s.declare_queryable(k.config, on_config_query),
            s.declare_queryable(k.ctl, inbox.on_ctl),
        ]
        block = zenoh.CongestionControl.BLOCK
        self._cmd_world = s.declare_publisher(k.cmd_world, congestion_control=block)
        self._cmd_robots = s.declare_publisher(k.cmd_robots, congestion_control=block)
        return endpoints(listen[0])

    @property
    def opened(self) -> bool:
        return self.session is not None

    def tell_world(self, payload: bytes) -> None:
        self._cmd_world.put(payload)

    def tell_robots(self, payload: bytes) -> None:
        self._cmd_robots.put(payload)

    def tell_robot(self, rid: int, payload: bytes) -> None:
        self.session.put(self.keys.cmd_robot(rid), payload)

    def close(self) -> None:
        close_session(self.session)


def endpoints(ep: str) -> tuple[str, str]:
    """What children here dial, and what other hosts dial: the address as listened on (a wildcard
    means 127.0.0.1 here, "this host's address" there)."""
    wild = r"^(tcp|udp|tls)/(0\.0\.0\.0|\[::\])"
    return re.sub(wild, r"\1/127.0.0.1", ep), re.sub(wild, r"\1/<this host's address>", ep)


def open_router(z: RouterOptions, config: SwarmSpec, sec: zenoh_auth.RunSecurity, listen: list[str]):
    """The launcher's zenoh session: the router every child dials, hardened (transport/zconf.py),
    each member's ViBIT puts capped, and for a secure run its users and access control."""
    import zenoh

    from pherocom.transport.keys import Keys
    from pherocom.transport.link import max_step_hz
    from pherocom.transport.zconf import VIBIT_CAP_FACTOR, cap_vibit, zenoh_message

    conf = router_config(z, listen)
    if z.mode == "router":
        em = config.emulation
        cap_vibit(conf, Keys(config.run).vibit_all, VIBIT_CAP_FACTOR * em.speedup * max_step_hz(em.think, em.physics_hz))
    users_fd = zenoh_auth.secure_router(sec, config.run, conf)  # usrpwd + ACL (transport/acl.py)
    try:
        return zenoh.open(conf)
    except Exception as e:  # noqa: BLE001 - zenoh.ZError: e.g. the port is taken
        raise SwarmError(f"cannot open the zenoh session on {', '.join(listen)}: {zenoh_message(e)}") from None
    finally:
        zenoh_auth.close_dictionary(users_fd)  # zenoh read it at open


def router_listen(z: RouterOptions) -> list[str]:
    """Where the launcher's router listens: --listen, else a free loopback port; tls/ for --tls."""
    from pherocom.transport.zconf import free_tcp_port, loopback_endpoint

    listen = list(z.listen) or [loopback_endpoint(free_tcp_port())]
    return zenoh_auth.tls_endpoints(listen) if z.tls else listen  # the certificates: zenoh_auth.provision


def router_config(z: RouterOptions, listen: list[str]):
    """The launcher's zenoh config (router mode unless told otherwise, then one whose pending links a
    stranger's idle sockets cannot fill); a bad one is a UsageError."""
    from pherocom.transport.zconf import harden_router, zenoh_config

    try:
        conf = zenoh_config(z.mode, list(z.connect), listen, z.zenoh_cfg, z.multicast_scouting)
    except ValueError as e:
        raise UsageError(str(e)) from None
    return harden_router(conf) if z.mode == "router" else conf
