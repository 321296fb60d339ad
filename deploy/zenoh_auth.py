"""The launcher's side of Zenoh's own authentication and access control (transport/acl.py,
transport/credentials.py): a secure run's users and passwords, the router's usrpwd dictionary
and ``access_control`` block, the join files of remote robots. deploy/swarm.py calls these from
a few hook lines; ``--insecure`` turns all of it off, loudly. ``--tls`` (a secure run only) adds a
CA made for the run (transport/tls.py): the router listens on ``tls/`` with its certificate and
asks every member for its own (mutual TLS); the CA's and the router's private keys stay in the
launcher's memory, each member's certificate and key go into its credential and join files.

>>> tls_endpoints(["tcp/10.0.0.1:7447", "tls/127.0.0.1:0"])
['tls/10.0.0.1:7447', 'tls/127.0.0.1:0']
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from pherocom.agent.errors import UsageError
from pherocom.transport import acl, credentials

INSECURE_WARNING = ("pherocom swarm: WARNING: --insecure: the zenoh router asks no credentials and checks no "
                    "access: any process that reaches its endpoint can command the run, stop every robot and "
                    "forge arrivals, poses and statuses (ViBIT frames are checked only with --sign-frames)")


def check_secure(spec, launch) -> None:
    """A secure run's children are clients of the launcher's router (peers bypass its ACL); --tls
    needs a secure run and TCP endpoints."""
    tls = launch.tls
    if tls and launch.insecure:
        raise UsageError("--tls needs the secure mode (drop --insecure): members are known by the run's "
                         "credential files, which carry their certificates")
    if tls:
        tls_endpoints(launch.listen)  # a UsageError for udp/, quic/...
    elif not launch.zenoh_cfg and any(str(ep).startswith("tls/") for ep in launch.listen):
        raise UsageError("--listen tls/...: give --tls (the launcher makes the run's certificates) and a tcp/ or "
                         "tls/ endpoint")
    if launch.insecure:
        return
    if spec.network.child_mode != "client":
        raise UsageError("--child-mode peer needs --insecure: peers link directly and bypass the router's access "
                         "control")
    if launch.mode != "router":
        raise UsageError(f"--mode {launch.mode} needs --insecure: a secure run's launcher is the router that "
                         "authenticates every process")


def tls_endpoints(listen: Iterable[str]) -> list[str]:
    """The router's endpoints of a --tls run: ``tcp/`` becomes ``tls/``; another protocol is refused."""
    out = []
    for ep in listen:
        ep = str(ep)
        if ep.startswith("tcp/"):
            ep = "tls/" + ep[4:]
        elif not ep.startswith("tls/"):
            raise UsageError(f"--tls: the router listens on TLS over TCP: give --listen tcp/HOST:PORT or "
                             f"tls/HOST:PORT, not {ep}")
        out.append(ep)
    return out


@dataclass(frozen=True)
class RunSecurity:
    """What :func:`provision` made for a run: its robot ids and host blocks, and for a secure run
    every zenoh user's password (the router's usrpwd dictionary), where their files are, and with
    --tls the router's certificate and key and each member's."""

    robot_ids: tuple[int, ...] = ()
    host_blocks: tuple[tuple[int, ...], ...] = ()
    users: dict[str, str] | None = None  # zenoh user -> password; None: an --insecure run
    auth_dir: Path | None = None
    tls_router: object | None = None  # transport.tls.Issued of the router
    tls_members: dict = field(default_factory=dict)  # zenoh user -> its transport.tls.Issued

    @property
    def secure(self) -> bool:
        return bool(self.users)


def provision(launch, run_id: str, out: Path, robot_ids: Iterable[int], host_blocks=(), say=print) -> RunSecurity:
    """Users and passwords for every role, robot id and host block (RUN_DIR/auth, 0600 files),
    with a --tls run's certificates in them; an --insecure run gets none (and a loud warning)."""
    ids = tuple(sorted(int(i) for i in robot_ids))
    blocks = tuple(tuple(b) for b in host_blocks)
    if launch.insecure:
        say(INSECURE_WARNING)
        return RunSecurity(ids, blocks)
    from pherocom.world.rundir import AUTH_DIR

    d = out / AUTH_DIR
    users = acl.users_for(list(ids), len(blocks))
    tls_router, members = None, {}
    if launch.tls:
        from pherocom.transport import tls

        ca = tls.RunCA.create(run_id)  # its private key dies with this process
        listen = tls_endpoints(launch.listen) or ["tls/127.0.0.1:0"]
        tls_router = ca.router(tls.listen_names(listen))
        members = {u: ca.member(u) for u in users}
    return RunSecurity(ids, blocks, credentials.provision(d, users, members), d, tls_router, members)


def secure_router(sec: RunSecurity, run_id: str, conf) -> int | None:
    """Add usrpwd and the run's access control to the router's config; returns the fd of the
    in-memory dictionary to close once the session is open (None when insecure)."""
    if not sec.secure:
        return None
    fd, path = credentials.dictionary_memfd(sec.users)
    try:
        conf.insert_json5("transport/auth/usrpwd", json.dumps({"dictionary_file": path}))
        conf.insert_json5("access_control", json.dumps(acl.policy(run_id, list(sec.robot_ids), sec.host_blocks)))
        conf.insert_json5("adminspace/enabled", "false")
        if sec.tls_router is not None:  # base64 config values: the key is no file
            from pherocom.transport import tls

            tls.apply(conf, tls.router_settings(sec.tls_router))
    except Exception:
        os.close(fd)
        raise
    return fd


def end_secrets(out: Path | None, keep: bool, say) -> None:
    """Every process of the run is reaped: its credentials and keys go with it (``--keep-secrets``
    keeps them, with a warning)."""
    from pherocom.world import rundir

    if out is None:
        return
    if not keep:
        rundir.remove_secrets(out)
        return
    kept = [d for d in rundir.SECRET_DIRS if (out / d).is_dir()]
    if kept:
        say(f"pherocom swarm: WARNING: --keep-secrets: {', '.join(kept)} stay in {out} (the run's zenoh passwords "
            "and ViBIT private keys: delete them when done)")


def close_dictionary(fd: int | None) -> None:
    if fd is not None:
        os.close(fd)


def _vibit_key(launcher, rid: int) -> dict | None:
    """The fields of robot ``rid``'s private ViBIT key file (None: an unsigned run)."""
    if not launcher.config.vibit_key_dir:
        return None
    from pherocom.transport.auth import private_key_path

    return json.loads(private_key_path(launcher.config.vibit_key_dir, rid).read_text())


def _join_connect(launcher) -> list[str]:
    return [] if "<" in launcher.join_endpoint else [launcher.join_endpoint]


def write_joins(launcher) -> dict[int, Path]:
    """A join file per remote robot id (zenoh user, password, run, endpoint, ViBIT key), and one
    per host block (deploy/host.py: the block's ids and each robot's file in one)."""
    sec: RunSecurity = launcher.security
    if not sec.secure:
        return {}
    d, users, certs = sec.auth_dir, sec.users, sec.tls_members
    paths = {rid: credentials.write_join(d, rid, users[acl.robot_user(rid)], launcher.run_id, _join_connect(launcher),
                                         _vibit_key(launcher, rid), certs.get(acl.robot_user(rid)))
             for rid in launcher.remote_ids}
    for k, block in enumerate(sec.host_blocks):
        robots = {}
        for rid in block:
            u = acl.robot_user(rid)
            robots[rid] = {"user": u, "password": users[u], "key": _vibit_key(launcher, rid)}
            if u in certs:
                robots[rid]["tls"] = certs[u].as_json()
        credentials.write_host_join(d, k, users[acl.host_user(k)], launcher.run_id, _join_connect(launcher), robots,
                                    certs.get(acl.host_user(k)))
    return paths


def host_hint(launcher) -> list[str]:
    """One line per host block: the ``pherocom host`` command that runs it."""
    from .host import id_ranges

    sec: RunSecurity = launcher.security
    blocks = sec.host_blocks
    head = [f"pherocom swarm: host {k} of {len(blocks)}: robots {id_ranges(b)}: on that host run " for k, b in
            enumerate(blocks)]
    if sec.secure:
        d = sec.auth_dir
        return [f"{h}`pherocom host --join FILE` with FILE a copy of {credentials.host_join_path(d, k)} (mode 0600: "
                "it holds the block's zenoh passwords and ViBIT keys)" for k, h in enumerate(head)]
    keys = "" if launcher.config.vibit_key_dir is None else f" --keys DIR` with DIR a copy of {launcher.config.vibit_key_dir}"
    return [f"{h}`pherocom host --connect {launcher.join_endpoint} --run {launcher.run_id} --robots {id_ranges(b)}"
            + (keys or "`") for h, b in zip(head, blocks)]


def join_hint(launcher) -> str | None:
    """The waiting line for remote robots of a secure run (None: the insecure one applies)."""
    if not launcher.security.secure:
        return None
    d = launcher.security.auth_dir
    return (f"pherocom swarm: waiting for robots {','.join(map(str, launcher.remote_ids))} from other hosts "
            f"(endpoint {launcher.join_endpoint}, run {launcher.run_id}): on each, run `pherocom robot --join FILE` "
            f"with FILE a copy of {d}/join_robot_ID.json (keep it mode 0600: it holds that robot's zenoh password and "
            f"ViBIT key; add --connect ENDPOINT if that host reaches this one by another address)")
