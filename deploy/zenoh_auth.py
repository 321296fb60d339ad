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
from pathlib import Path

from pherocom.agent.errors import UsageError
from pherocom.transport import acl, credentials

INSECURE_WARNING = ("pherocom swarm: WARNING: --insecure: the zenoh router asks no credentials and checks no "
                    "access: any process that reaches its endpoint can command the run, stop every robot and "
                    "forge arrivals, poses and statuses (ViBIT frames are checked only with --sign-frames)")


def check_secure(spec, launch) -> None:
    """A secure run's children are clients of the launcher's router (peers bypass its ACL); --tls
    needs a secure run and TCP endpoints."""
    tls = getattr(launch, "tls", False)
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


def provision(launcher, out: Path, robot_ids: Iterable[int], host_blocks=()) -> dict:
    """Users and passwords for every role, robot id and host block (RUN_DIR/auth, 0600 files),
    with a --tls run's certificates in them; the config's entries back. Keeps the passwords (and
    the router's TLS key) on the launcher for the router's config."""
    launcher._zenoh_users = launcher._tls_router = None
    launcher._tls_members = {}
    launcher._zenoh_robot_ids = ids = sorted(int(i) for i in robot_ids)
    launcher._host_blocks = tuple(tuple(b) for b in host_blocks)
    if launcher.launch.insecure:
        launcher.say(INSECURE_WARNING)
        return {"zenoh_auth_dir": None}
    from pherocom.world.rundir import AUTH_DIR

    d = out / AUTH_DIR
    users = acl.users_for(ids, len(launcher._host_blocks))
    if getattr(launcher.launch, "tls", False):
        from pherocom.transport import tls

        ca = tls.RunCA.create(launcher.run_id)  # its private key dies with this process
        listen = tls_endpoints(launcher.launch.listen) or ["tls/127.0.0.1:0"]
        launcher._tls_router = ca.router(tls.listen_names(listen))
        launcher._tls_members = {u: ca.member(u) for u in users}
    launcher._zenoh_users = credentials.provision(d, users, launcher._tls_members)
    return {"zenoh_auth_dir": str(d)}


def secure_router(launcher, conf) -> int | None:
    """Add usrpwd and the run's access control to the router's config; returns the fd of the
    in-memory dictionary to close once the session is open (None when insecure)."""
    users = getattr(launcher, "_zenoh_users", None)
    if not users:
        return None
    fd, path = credentials.dictionary_memfd(users)
    try:
        conf.insert_json5("transport/auth/usrpwd", json.dumps({"dictionary_file": path}))
        conf.insert_json5("access_control", json.dumps(acl.policy(launcher.run_id, launcher._zenoh_robot_ids,
                                                                  launcher._host_blocks)))
        conf.insert_json5("adminspace/enabled", "false")
        if getattr(launcher, "_tls_router", None) is not None:  # base64 config values: the key is no file
            from pherocom.transport import tls

            tls.apply(conf, tls.router_settings(launcher._tls_router))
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
    users = getattr(launcher, "_zenoh_users", None)
    if not users:
        return {}
    d = Path(launcher.config.zenoh_auth_dir)
    certs = getattr(launcher, "_tls_members", None) or {}
    paths = {rid: credentials.write_join(d, rid, users[acl.robot_user(rid)], launcher.run_id, _join_connect(launcher),
                                         _vibit_key(launcher, rid), certs.get(acl.robot_user(rid)))
             for rid in launcher.remote_ids}
    for k, block in enumerate(launcher._host_blocks):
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

    blocks = getattr(launcher, "_host_blocks", ())
    head = [f"pherocom swarm: host {k} of {len(blocks)}: robots {id_ranges(b)}: on that host run " for k, b in
            enumerate(blocks)]
    if getattr(launcher, "_zenoh_users", None):
        d = Path(launcher.config.zenoh_auth_dir)
        return [f"{h}`pherocom host --join FILE` with FILE a copy of {credentials.host_join_path(d, k)} (mode 0600: "
                "it holds the block's zenoh passwords and ViBIT keys)" for k, h in enumerate(head)]
    keys = "" if launcher.config.vibit_key_dir is None else f" --keys DIR` with DIR a copy of {launcher.config.vibit_key_dir}"
    return [f"{h}`pherocom host --connect {launcher.join_endpoint} --run {launcher.run_id} --robots {id_ranges(b)}"
            + (keys or "`") for h, b in zip(head, blocks)]


def join_hint(launcher) -> str | None:
    """The waiting line for remote robots of a secure run (None: the insecure one applies)."""
    if not getattr(launcher, "_zenoh_users", None):
        return None
    d = Path(launcher.config.zenoh_auth_dir)
    return (f"pherocom swarm: waiting for robots {','.join(map(str, launcher.remote_ids))} from other hosts "
            f"(endpoint {launcher.join_endpoint}, run {launcher.run_id}): on each, run `pherocom robot --join FILE` "
            f"with FILE a copy of {d}/join_robot_ID.json (keep it mode 0600: it holds that robot's zenoh password and "
            f"ViBIT key; add --connect ENDPOINT if that host reaches this one by another address)")
