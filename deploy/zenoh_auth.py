"""The launcher's side of Zenoh's own authentication and access control (transport/acl.py,
transport/credentials.py): a secure run's users and passwords, the router's usrpwd dictionary
and ``access_control`` block, the join files of remote robots. deploy/swarm.py calls these from
a few hook lines; ``--insecure`` turns all of it off, loudly.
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
                    "forge arrivals, poses and statuses (ViBIT frames stay signed unless --unsigned-vibit)")


def check_secure(spec, launch) -> None:
    """A secure run's children are clients of the launcher's router (peers bypass its ACL)."""
    if launch.insecure:
        return
    if spec.network.child_mode != "client":
        raise UsageError("--child-mode peer needs --insecure: peers link directly and bypass the router's access "
                         "control")
    if launch.mode != "router":
        raise UsageError(f"--mode {launch.mode} needs --insecure: a secure run's launcher is the router that "
                         "authenticates every process")


def provision(launcher, out: Path, robot_ids: Iterable[int], host_blocks=()) -> dict:
    """Users and passwords for every role, robot id and host block (RUN_DIR/auth, 0600 files);
    the config's entries back. Keeps the passwords on the launcher for the router's dictionary."""
    launcher._zenoh_users = None
    launcher._zenoh_robot_ids = ids = sorted(int(i) for i in robot_ids)
    launcher._host_blocks = tuple(tuple(b) for b in host_blocks)
    if launcher.launch.insecure:
        launcher.say(INSECURE_WARNING)
        return {"zenoh_auth_dir": None}
    from pherocom.world.rundir import AUTH_DIR

    d = out / AUTH_DIR
    launcher._zenoh_users = credentials.provision(d, acl.users_for(ids, len(launcher._host_blocks)))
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
    except Exception:
        os.close(fd)
        raise
    return fd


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
    paths = {rid: credentials.write_join(d, rid, users[acl.robot_user(rid)], launcher.run_id, _join_connect(launcher),
                                         _vibit_key(launcher, rid))
             for rid in launcher.remote_ids}
    for k, block in enumerate(launcher._host_blocks):
        robots = {rid: {"user": acl.robot_user(rid), "password": users[acl.robot_user(rid)],
                        "key": _vibit_key(launcher, rid)} for rid in block}
        credentials.write_host_join(d, k, users[acl.host_user(k)], launcher.run_id, _join_connect(launcher), robots)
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
