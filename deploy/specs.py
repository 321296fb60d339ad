"""Command-line specs of the swarm's failure injection: ``ROBOT@SECONDS``, ``ROBOT@SECONDS:DURATION``,
``N@SECONDS``, loss models and partitions. Each returns plain values or raises UsageError naming
the flag and the problem."""

from __future__ import annotations

import math

from pherocom.agent.errors import UsageError


def _seconds(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise UsageError(f"{what}: {text!r} is not a number of seconds") from None
    if not math.isfinite(v) or v < 0:
        raise UsageError(f"{what}: seconds must be >= 0, got {text}")
    return v


def _robot_id(text: str, what: str) -> int:
    from pherocom.agent.params import is_count

    if not is_count(text):
        raise UsageError(f"{what}: robot {text!r} is not a robot id (0, 1, ...)")
    return int(text)


def parse_at(spec: str, what: str) -> tuple[str, float]:
    """'X@SECONDS' -> ('X', seconds)."""
    if "@" not in spec:
        raise UsageError(f"{what} {spec!r}: expected VALUE@SECONDS")
    head, _, t = spec.rpartition("@")
    if not head:
        raise UsageError(f"{what} {spec!r}: expected VALUE@SECONDS")
    return head, _seconds(t, f"{what} {spec!r}")


def parse_robot_at(spec: str, what: str) -> tuple[int, float]:
    head, t = parse_at(spec, what)
    return _robot_id(head, f"{what} {spec!r}"), t


def parse_pause(spec: str) -> tuple[int, float, float]:
    """'ROBOT@SECONDS:DURATION'."""
    if "@" not in spec or ":" not in spec.rpartition("@")[2]:
        raise UsageError(f"--pause {spec!r}: expected ROBOT@SECONDS:DURATION")
    rid, _, rest = spec.rpartition("@")
    t, _, d = rest.partition(":")
    return (_robot_id(rid, f"--pause {spec!r}"), _seconds(t, f"--pause {spec!r}"), _seconds(d, f"--pause {spec!r}"))


def parse_add(spec: str) -> tuple[int, float]:
    from pherocom.agent.params import is_count
    from pherocom.agent.params import MAX_ROBOTS

    head, t = parse_at(spec, "--add")
    if not is_count(head) or not 1 <= int(head) <= MAX_ROBOTS:
        raise UsageError(f"--add {spec!r}: N must be a whole number in 1..{MAX_ROBOTS}")
    return int(head), t


def check_partition(spec: str, what: str = "--partition", robots: int | None = None) -> str:
    """The partition in canonical form ('' for none); with ``robots``, every id must be below it."""
    from pherocom.transport.link import parse_partition

    try:
        p = parse_partition(spec)
    except ValueError as e:
        raise UsageError(f"{what}: {e}") from None
    if p is None:
        return ""
    top = max(max(g) for g in p.groups)
    if robots is not None and top >= robots:
        raise UsageError(f"{what}: robot {top} out of range: this run has robots 0..{robots - 1}")
    return str(p)


def parse_partition_at(spec: str) -> tuple[str, float, float | None]:
    """'GROUPS@SECONDS[:DURATION]' -> (groups, seconds, duration or None)."""
    if "@" not in spec:
        raise UsageError(f"--partition {spec!r}: expected GROUPS@SECONDS[:DURATION], e.g. 0,1/2@10:30")
    head, _, rest = spec.rpartition("@")
    t, _, d = rest.partition(":")
    groups = check_partition(head, f"--partition {spec!r}")
    if not groups:
        raise UsageError(f"--partition {spec!r}: name the groups, e.g. 0,1/2")
    return groups, _seconds(t, f"--partition {spec!r}"), (_seconds(d, f"--partition {spec!r}") if d else None)


def check_loss(spec: str | None, what: str = "--loss") -> str:
    from pherocom.transport.loss import parse_loss

    try:
        parse_loss(spec)
    except ValueError as e:
        raise UsageError(f"{what}: {e}") from None
    return "" if spec is None else str(spec)
