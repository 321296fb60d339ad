"""Robot presence from Zenoh liveliness tokens: which robot processes hold their token, as the
launcher's router sees them.

Every robot process declares one token, ``pherocom/<run>/alive/robot/<id>/<nonce>``
(transport/keys.Keys.alive; the nonce is the process's own random id, the one in its statuses),
when it attaches to the run; zenoh withdraws it (a DELETE to every liveliness subscriber) when the
process's session ends: a stop, a crash, a SIGKILL (the router sees the link close), or a link
whose lease expired (a host cut off or a process stalled for longer than zenoh's 10 s lease). The
launcher declares one liveliness subscriber with history on ``alive/robot/*/*`` and feeds what it
hears here, on zenoh's threads:

* a remote robot (children.RemoteProc) learns the tokens of its id: its process is *gone* when its
  own token is, and *lost* after ``--remote-timeout`` more seconds without it; its token back
  (the same process, reconnected) makes it *rejoin*;
* a local robot's end is its process's exit status (the launcher reaps it), or, when its process
  lives but its own token has been gone for ``--remote-timeout`` (its session died), it is lost:
  killed and started again (deploy/swarm_liveness.Liveness.absent); its token is reported as
  ``present`` (ctl status, the summary's per_robot, host.json) beside it;
* a token for an id whose process is known under another nonce (a second process with the id's
  credentials), or for an id the run has no robot for, is ignored and counted
  (``control_dropped.alive_foreign``); a key that is not a token's, ``alive_malformed``. With
  the router's access control (transport/acl.py) robot k's credentials may declare only
  ``alive/robot/k/*``: a token for another robot's id is refused by the router and never heard.

>>> from types import SimpleNamespace as NS
>>> from collections import Counter
>>> kids, dropped = {0: NS(remote=False, nonce="a")}, Counter()
>>> p = Presence(kids, dropped)
>>> p.take(0, "a", True), p.take(0, "b", True), p.take(7, "c", True), p.holds(0, "a")
(None, None, None, True)
>>> p.take(0, "a", False), p.holds(0, "a"), p.nonces(0), dict(dropped)
(None, False, frozenset({'b'}), {'alive_foreign': 2})
"""

from __future__ import annotations

import collections
import threading

from pherocom.transport.keys import parse_alive_key

from .children import Child


class Presence:
    def __init__(self, children: dict[int, Child], dropped: collections.Counter) -> None:
        self.children = children  # the launcher's: robot id -> its current process
        self.dropped = dropped  # the inbox's counter of dropped control payloads
        self._tokens: dict[int, frozenset[str]] = {}  # robot id -> the nonces holding a token now
        self._lock = threading.Lock()

    def on_sample(self, sample) -> None:
        """A liveliness sample (zenoh's thread): PUT a token appeared, DELETE it went."""
        import zenoh

        try:
            key = parse_alive_key(str(sample.key_expr))
        except ValueError:
            self.dropped["alive_malformed"] += 1
            return
        self.take(key.robot_id, key.nonce, sample.kind == zenoh.SampleKind.PUT)

    def take(self, rid: int, nonce: str, present: bool) -> None:
        """Token ``nonce`` of robot ``rid`` appeared (``present``) or went."""
        with self._lock:
            now = self._tokens.get(rid, frozenset())
            now = now | {nonce} if present else now - {nonce}
            self._tokens[rid] = now
        c = self.children.get(rid)
        holder = _holder(c)
        if present and (c is None or (holder is not None and holder != nonce)):
            self.dropped["alive_foreign"] += 1
        if c is not None and c.remote:
            c.proc.tokens(now)

    def nonces(self, rid: int) -> frozenset[str]:
        with self._lock:
            return self._tokens.get(rid, frozenset())

    def holds(self, rid: int, nonce: str | None) -> bool:
        """Whether process ``nonce`` of robot ``rid`` holds its token now."""
        return nonce is not None and nonce in self.nonces(rid)

    def present(self, rid: int) -> bool:
        """Whether the process that holds robot id ``rid`` holds its token now."""
        return self.holds(rid, _holder(self.children.get(rid)))


def _holder(c: Child | None) -> str | None:
    """The nonce of the process that holds a robot id (None: not known yet)."""
    if c is None:
        return None
    return c.proc.nonce if c.remote else c.nonce
