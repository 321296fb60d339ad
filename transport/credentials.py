"""A run's zenoh credentials: a random password per user (transport/acl.py's roles), each in its
own file of mode 0600 in RUN_DIR/auth (made 0700), the router's usrpwd dictionary in an anonymous
memory file (never on disk, never on a command line), and a join file per remote robot id.

A process gets only the *path* of its own file (beside the run's config for the launcher's
children, ``--join FILE`` / ``--auth FILE`` by hand); the password never shows in a process list,
a log or config.json. A file readable by others is refused, as ssh refuses such a key. In a
``--tls`` run each file also holds a ``tls`` field, {ca, cert, key} PEM texts (transport/tls.py):
the run's CA certificate and that user's own client certificate and key.

>>> import tempfile
>>> d = Path(tempfile.mkdtemp())
>>> users = provision(d, ["world", "robot-1"])
>>> c = load(user_path(d, "robot-1"))
>>> c.user, c.password == users["robot-1"], oct(user_path(d, "robot-1").stat().st_mode & 0o777)
('robot-1', True, '0o600')
>>> "robot-1:" in dictionary_text(users)
True
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from .auth import private_dir, read_private_text, write_private_json
from .tls import MemberTls, TlsError, member_settings
from .tls import apply as apply_tls

_KIND = "pherocom-zenoh-user"


class CredentialError(ValueError):
    """A credential file that is missing, malformed or readable by others."""


@dataclass(frozen=True)
class Credential:
    user: str
    password: str = field(repr=False)  # never printed
    tls: MemberTls | None = field(default=None, repr=False)  # a --tls run's certificates (transport/tls.py)


def user_path(directory: str | Path, user: str) -> Path:
    return Path(directory) / f"{user}.json"


def join_path(directory: str | Path, robot_id: int) -> Path:
    return Path(directory) / f"join_robot_{int(robot_id)}.json"


def _tls_field(tls: MemberTls | Mapping | None) -> dict:
    if tls is None:
        return {}
    return {"tls": tls.as_json() if isinstance(tls, MemberTls) else dict(tls)}


def provision(directory: str | Path, users: Iterable[str],
              tls: Mapping[str, MemberTls] | None = None) -> dict[str, str]:
    """A fresh random password for each user, each in ``directory``/<user>.json (0600; the
    directory 0700 and emptied of an earlier run's files) with its ``tls`` certificates if
    given; returns {user: password}."""
    d = private_dir(directory, "*.json*")
    out = {}
    for u in users:
        if ":" in u or u != u.strip() or not u:
            raise CredentialError(f"bad zenoh user name {u!r}")
        out[u] = pw = secrets.token_urlsafe(24)  # no ':' and no white space (zenoh's dictionary format)
        write_private_json(user_path(d, u), {"kind": _KIND, "user": u, "password": pw,
                                             **_tls_field((tls or {}).get(u))})
    return out


def write_join(directory: str | Path, robot_id: int, password: str, run: str, connect: list[str],
               vibit_key: Mapping | None = None, tls: MemberTls | Mapping | None = None) -> Path:
    """The one file a robot on another host needs: run, endpoints, its zenoh user and password,
    its TLS certificates in a --tls run, and (``vibit_key``: the fields of its transport/auth key
    file) its ViBIT key, so the file is also that key file (``--key``)."""
    from pherocom.transport.acl import robot_user

    path = join_path(directory, robot_id)
    write_private_json(path, {**(vibit_key or {}), "id": int(robot_id), "join": _KIND, "user": robot_user(robot_id),
                              "password": password, "run": run, "connect": list(connect), **_tls_field(tls)})
    return path


HOST_KIND = "pherocom-host"


def host_join_path(directory: str | Path, block: int) -> Path:
    return Path(directory) / f"join_host_{int(block)}.json"


def write_host_join(directory: str | Path, block: int, password: str, run: str, connect: list[str],
                    robots: Mapping[int, Mapping], tls: MemberTls | None = None) -> Path:
    """The one file a host of robots needs (``pherocom host --join FILE``): run, endpoints, the
    host's own zenoh user and password (it hears its robots' statuses) and TLS certificates (a
    --tls run), and for each robot id of its block that robot's user, password, ViBIT key (the
    fields of its key file) and ``tls``."""
    from pherocom.transport.acl import host_user

    path = host_join_path(directory, block)
    write_private_json(path, {"join": HOST_KIND, "block": int(block), "user": host_user(block), "password": password,
                              "run": run, "connect": list(connect), "ids": sorted(int(r) for r in robots),
                              "robots": {str(int(r)): dict(v) for r, v in robots.items()}, **_tls_field(tls)})
    return path


def read_private(path: str | Path) -> dict:

    p = Path(path)
    text = read_private_text(p, "the credential file", CredentialError)
    try:
        d = json.loads(text)
        if not (isinstance(d, dict) and isinstance(d.get("user"), str) and isinstance(d.get("password"), str)):
            raise ValueError
    except ValueError:
        raise CredentialError(f"{p} is not a pherocom credential file") from None
    return d


def load(path: str | Path) -> Credential:
    d = read_private(path)
    return Credential(d["user"], d["password"], tls_of(d, path))


def tls_of(d: Mapping, where: str | Path = "the credential file") -> MemberTls | None:
    """The ``tls`` field of a credential or join entry (None: a run without --tls)."""
    if d.get("tls") is None:
        return None
    try:
        return MemberTls.from_json(d["tls"], d.get("user", ""))
    except TlsError as e:
        raise CredentialError(f"{where}: {e}") from None


def dictionary_text(users: Mapping[str, str]) -> str:
    """zenoh's usrpwd dictionary: one ``user:password`` a line."""
    return "".join(f"{u}:{p}\n" for u, p in users.items())


def dictionary_memfd(users: Mapping[str, str]) -> tuple[int, str]:
    """The dictionary in an anonymous memory file: (fd, the path zenoh opens). Close the fd once
    the router's session is open (zenoh reads the file then, once)."""
    fd = os.memfd_create("pherocom-zenoh-users", os.MFD_CLOEXEC)
    os.write(fd, dictionary_text(users).encode())
    return fd, f"/proc/{os.getpid()}/fd/{fd}"


def apply_to_config(conf, cred: Credential) -> None:
    """Set usrpwd on a zenoh.Config (a secure run's children are clients only: peers bypass the
    router's access control), and with ``cred.tls`` the run's CA and this user's client
    certificate (transport/tls.py: mutual TLS, the router's name checked)."""
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": cred.user, "password": cred.password}))
    if cred.tls is not None:
        apply_tls(conf, member_settings(cred.tls))
