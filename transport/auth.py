"""Who sent a ViBIT frame: an Ed25519 key per robot id (PyNaCl, i.e. libsodium).

The radio is a broadcast medium and every robot holds the run's network credentials, so a
frame must prove its sender by itself: the sender signs the frame's bytes (transport.wire
puts the signature last, over everything before it, run id and epoch included), and every
receiver checks the signature against the run's table of public keys before it decodes the
payload or advances its freshness state (transport.link.Receiver). A robot with a valid key
for id 1 can therefore not speak as id 2, nor silence id 2 with a forged huge counter.

Key material of a run (the launcher's side)::

    signers = generate_keys(range(n))                 # a fresh key pair per robot id
    write_private_keys(run_dir / "keys", signers)     # keys/robot_<id>.key, mode 0600, dir 0700
    cfg["vibit_keys"] = public_table(signers)          # {"<id>": "<64 hex>"}, for the run's config

A robot loads only its own private key (``load_signer``, from a file, never from its command
line); a receiver gets ``PublicKeys.from_table(cfg["vibit_keys"])``. No signer and no table is
the insecure mode (``encode(..., signer=None)``, ``Receiver(auth=None)``): the paper's byte
figures are those of unsigned frames, 65 bytes shorter (transport.wire.SIGNED_EXTRA_BYTES).

>>> s = generate_keys([1, 2])
>>> pk = PublicKeys.from_table(public_table(s))
>>> sig = s[1].sign(b"frame")
>>> pk.check(1, b"frame", sig)
>>> pk.check(2, b"frame", sig)
Traceback (most recent call last):
...
pherocom.transport.auth.AuthError: bad signature for robot 2
>>> pk.check(3, b"frame", sig)
Traceback (most recent call last):
...
pherocom.transport.auth.AuthError: no public key for robot 3
"""

from __future__ import annotations

import json
import os
import stat
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from nacl.exceptions import BadSignatureError
from nacl.signing import SigningKey, VerifyKey

PUBLIC_KEY_BYTES = 32  # the signature's size is the wire layout's (transport.wire.SIGNATURE_BYTES)
# Domain separation: a ViBIT signature can never be taken for one over another kind of message.
SIG_CONTEXT = b"pherocom/vibit/2\x00"
_KEY_KIND = "pherocom-vibit-key"


class AuthError(ValueError):
    """A frame whose sender cannot be authenticated, or unusable key material."""


@dataclass(frozen=True)
class Signer:
    """One robot's private key; ``sign`` gives the 64-byte signature of SIG_CONTEXT + data."""

    robot_id: int
    seed: bytes = field(repr=False)  # 32 bytes; never printed
    _key: SigningKey = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if type(self.robot_id) is not int or not 0 <= self.robot_id < 1 << 31:
            raise AuthError(f"bad robot id {self.robot_id!r}")
        if not isinstance(self.seed, bytes) or len(self.seed) != 32:
            raise AuthError("a private key is 32 bytes")
        object.__setattr__(self, "_key", SigningKey(self.seed))

    @property
    def public_key(self) -> bytes:
        return bytes(self._key.verify_key)

    def sign(self, data: bytes) -> bytes:
        return self._key.sign(SIG_CONTEXT + data).signature


@dataclass(frozen=True)
class PublicKeys:
    """The run's public keys, robot id -> 32 bytes."""

    keys: Mapping[int, bytes]
    _verify: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        vk = {}
        for rid, k in self.keys.items():
            if type(rid) is not int or not isinstance(k, bytes) or len(k) != PUBLIC_KEY_BYTES:
                raise AuthError(f"bad public key entry for robot {rid!r}")
            try:
                vk[rid] = VerifyKey(k)
            except Exception:  # noqa: BLE001 - nacl's own error types
                raise AuthError(f"bad public key for robot {rid}") from None
        object.__setattr__(self, "_verify", vk)

    @classmethod
    def from_table(cls, table: Mapping) -> PublicKeys:
        """From the config's ``{"<id>": "<hex>"}``; AuthError names the first bad entry."""
        if not isinstance(table, Mapping):
            raise AuthError("the public key table must be a mapping of robot id -> hex key")
        keys = {}
        for rid, h in table.items():
            try:
                i = int(rid)
                k = bytes.fromhex(h)
            except (TypeError, ValueError):
                raise AuthError(f"bad public key entry {rid!r}: {h!r}") from None
            keys[i] = k
        return cls(keys)

    def __contains__(self, rid: int) -> bool:
        return rid in self._verify

    def check(self, sender: int, data: bytes, signature: bytes | None) -> None:
        """Raise AuthError unless ``signature`` is ``sender``'s over SIG_CONTEXT + data."""
        vk = self._verify.get(sender)
        if vk is None:
            raise AuthError(f"no public key for robot {sender}")
        if signature is None:
            raise AuthError(f"unsigned frame claiming robot {sender}")
        try:
            vk.verify(SIG_CONTEXT + data, signature)
        except (BadSignatureError, ValueError, TypeError):
            raise AuthError(f"bad signature for robot {sender}") from None

    def verify(self, buf: bytes, header) -> None:
        """Check a frame whose header :func:`transport.wire.decode_header` read from ``buf``."""
        self.check(header.sender, memoryview(buf)[: header.signed_len], header.signature)


# -- key material of a run ------------------------------------------------------------------

def generate_keys(ids: Iterable[int]) -> dict[int, Signer]:
    """A fresh key pair per robot id (from the OS's random source)."""
    return {int(i): Signer(int(i), os.urandom(32)) for i in ids}


def public_table(signers: Mapping[int, Signer]) -> dict[str, str]:
    """The JSON-ready public half: ``{"<id>": "<64 hex>"}``."""
    return {str(rid): s.public_key.hex() for rid, s in sorted(signers.items())}


def private_key_path(directory: str | Path, robot_id: int) -> Path:
    return Path(directory) / f"robot_{int(robot_id)}.key"


def write_private_keys(directory: str | Path, signers: Mapping[int, Signer]) -> dict[int, Path]:
    """Each private key in its own file of mode 0600 in ``directory`` (made 0700); returns the paths.

    The directory then holds these keys only (an earlier run's are removed). Each is written
    through a file opened 0600 from the start (never a moment readable by others), then renamed.
    """
    d = private_dir(directory, "robot_*.key*")
    paths = {}
    for rid, s in signers.items():
        paths[rid] = path = private_key_path(d, rid)
        write_private_json(path, {"kind": _KEY_KIND, "id": rid, "seed": s.seed.hex()})
    return paths


def private_dir(directory: str | Path, stale: str) -> Path:
    """``directory`` made (or reset to) mode 0700, emptied of an earlier run's files matching ``stale``."""
    d = Path(directory)
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    for old in d.glob(stale):
        old.unlink(missing_ok=True)
    return d


def write_private_json(path: str | Path, obj: Mapping) -> None:
    """JSON through a file opened 0600 from the start (never a moment readable by others), then
    renamed into place: the one writer of secret files (keys, credentials, join files)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.unlink(missing_ok=True)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        json.dump(obj, f)
    os.replace(tmp, path)


def read_private_text(path: str | Path, what: str, error: type[Exception]) -> str:
    """The text of a secret file (a key, credentials); ``error`` if it cannot be read or others
    may read it (as ssh refuses such a key: somebody else may hold it too)."""
    p = Path(path)
    try:
        st = p.stat()
        text = p.read_text()
    except OSError as e:
        raise error(f"cannot read {what} {p}: {e.strerror or e}") from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise error(f"{what} {p} is readable by others (mode {stat.S_IMODE(st.st_mode):o}): chmod 600 it")
    return text


def load_signer(path: str | Path, robot_id: int) -> Signer:
    """A robot's own private key; AuthError if the file is unreadable, for another id, or
    readable by others (as ssh refuses such a key: somebody else may hold it too)."""
    p = Path(path)
    text = read_private_text(p, "the ViBIT key", AuthError)
    try:
        d = json.loads(text)
        ok = isinstance(d, dict) and d.get("kind") == _KEY_KIND
        rid, seed = (int(d["id"]), bytes.fromhex(d["seed"])) if ok else (None, b"")
    except (ValueError, KeyError, TypeError):
        ok = False
    if not ok:
        raise AuthError(f"{p} is not a ViBIT key file")
    if rid != int(robot_id):
        raise AuthError(f"the ViBIT key {p} is robot {rid}'s, not robot {robot_id}'s")
    return Signer(rid, seed)


# -- a run's configuration (the launcher writes it, every robot reads it) ------------------

def provision(key_dir: str | Path, ids: Iterable[int]) -> dict:
    """Key pairs for ``ids``: the private keys into ``key_dir``, the config's entries back
    (``vibit_keys``: the public table; ``vibit_key_dir``: where a local robot finds its key)."""
    signers = generate_keys(ids)
    write_private_keys(key_dir, signers)
    return {"vibit_keys": public_table(signers), "vibit_key_dir": str(key_dir)}


INSECURE = {"vibit_keys": None, "vibit_key_dir": None}  # the config of a run that signs nothing


def robot_auth(cfg: Mapping, robot_id: int, key_file: str | Path | None = None
               ) -> tuple[Signer | None, PublicKeys | None]:
    """A robot's signer and the run's public keys; (None, None) when the run is insecure.

    The key is ``key_file`` if given, else ``robot_<id>.key`` in the run's ``vibit_key_dir``
    (the launcher's run directory: on its host, or on a shared file system).
    """
    table = cfg.get("vibit_keys")
    if table is None:
        return None, None
    keys = PublicKeys.from_table(table)
    if key_file is None and not cfg.get("vibit_key_dir"):
        raise AuthError("this run signs its ViBIT frames: give the robot its key file (--key FILE)")
    path = Path(key_file) if key_file is not None else private_key_path(cfg["vibit_key_dir"], robot_id)
    signer = load_signer(path, robot_id)
    if keys.keys.get(int(robot_id)) != signer.public_key:
        raise AuthError(f"the key in {path} is not robot {robot_id}'s key of this run")
    return signer, keys
