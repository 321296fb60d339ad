"""The swarm's control vocabulary: one typed command for ``pherocom ctl``, the scheduled faults
(``pherocom swarm --kill 1@10 ...``) and the launcher's dispatch, parsed and validated here once.

Three spellings of the same command, each parsed into a :class:`Command` (errors are UsageErrors
whose one-line message names the flag or the command):

* a ctl argument list: ``kill 2``, ``pause 1 5``, ``add``, ``loss ge:0.05,0.2``, ``heal``;
* a scheduling flag of ``pherocom swarm``: ``--kill 2@10``, ``--pause 1@5:3``, ``--add 2@8``,
  ``--loss-at 0.3@4``, ``--partition 0,1/2@10:30`` (times in wall seconds after the start);
* the JSON payload of a ctl query on ``pherocom/<run>/ctl/<op>`` (what ctl sends, what the
  launcher reads).

>>> Command.from_ctl(["pause", "1", "5"])
Command(op='pause', robot=1, seconds=5.0)
>>> Command.from_ctl(["heal"]), Command.from_ctl(["add"]).payload()
(Command(op='partition', spec=''), {'n': 1})
>>> Command.from_flag("--partition", "1, 0/2@10:30")
Fault(at=10.0, command=Command(op='partition', spec='0,1/2', seconds=30.0))
>>> c = Command.from_ctl(["loss", "ge:0.05,0.2"])
>>> Command.from_payload(c.op, c.payload()) == c
True
>>> Command.from_flag("--kill", "x@3")
Traceback (most recent call last):
...
pherocom.agent.errors.UsageError: --kill 'x@3': robot 'x' is not a robot id (0, 1, ...)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

from pherocom.agent.errors import UsageError
from pherocom.agent.params import MAX_ROBOTS, is_count


@dataclass(frozen=True)
class Op:
    """One word of the vocabulary: its ctl arguments (``?`` = optional) and scheduling flag."""

    name: str
    help: str
    args: tuple[str, ...] = ()
    flag: str | None = None  # pherocom swarm's flag that schedules it
    flag_syntax: str = ""


#: Every command, in ctl's order. ``heal`` is ctl's word for a partition with no groups.
OPS: dict[str, Op] = {o.name: o for o in (
    Op("status", "every robot's state, steps and aggregations"),
    Op("kill", "SIGKILL a robot", ("robot",), "--kill", "ROBOT@SECONDS"),
    Op("resume", "SIGCONT a paused robot", ("robot",)),
    Op("restart", "stop a robot's process and start a new one", ("robot",), "--restart", "ROBOT@SECONDS"),
    Op("pause", "SIGSTOP a robot (for SECONDS, or until resume)", ("robot", "seconds?"), "--pause",
       "ROBOT@SECONDS:DURATION"),
    Op("add", "add N robots", ("n?",), "--add", "N@SECONDS"),
    Op("loss", "set every robot's loss model (P, ge:P_GB,P_BG[,LG,LB] or none)", ("spec",), "--loss-at",
       "SPEC@SECONDS"),
    Op("partition", "split the radio network: robots in different groups (0,1/2; the unlisted robots form one more "
       "group) stop hearing each other", ("spec",), "--partition", "GROUPS@SECONDS[:DURATION]"),
    Op("heal", "end the partition"),
    Op("stop", "end the run (results are written)"),
)}
FLAGS: dict[str, str] = {o.flag: o.name for o in OPS.values() if o.flag}  # '--kill' -> 'kill'
ROBOT_OPS = ("kill", "pause", "resume", "restart")  # the ones that signal one robot's process


@dataclass(frozen=True)
class Command:
    """One control command: ``op`` and its arguments (None where the op takes none).

    ``seconds``: pause for that long (0 = until resume); a partition heals after that long
    (scheduled partitions only). Build with the ``from_*`` parsers, which validate."""

    op: str
    robot: int | None = None
    n: int | None = None
    spec: str | None = None
    seconds: float | None = None

    def __post_init__(self) -> None:
        if self.op not in OPS or self.op == "heal":
            raise UsageError(f"unknown control command {self.op!r}")

    # -- parsing ---------------------------------------------------------------------
    @classmethod
    def from_ctl(cls, words: Sequence[str]) -> Command:
        """``pherocom ctl`` words after the options: ``['pause', '1', '5']``."""
        if not words or words[0] not in OPS:
            raise UsageError(f"unknown control command {(words or [''])[0]!r}; choose one of {', '.join(OPS)}")
        op, values = words[0], list(words[1:])
        names = [a.rstrip("?") for a in OPS[op].args]
        need = sum(not a.endswith("?") for a in OPS[op].args)
        if not need <= len(values) <= len(names):
            usage = " ".join(f"[{a[:-1].upper()}]" if a.endswith("?") else a.upper() for a in OPS[op].args)
            raise UsageError(f"{op} takes {usage or 'no arguments'}")
        return cls.from_payload("partition" if op == "heal" else op, dict(zip(names, values)) if op != "heal"
                                else {"spec": ""})

    @classmethod
    def from_payload(cls, op: str, payload: dict | None) -> Command:
        """The JSON payload of a ctl query (``{'robot': 2}``, ``{'spec': '0.3'}``...) for ``op``."""
        if op not in OPS or op == "heal":
            raise UsageError(f"unknown control command {op!r}")
        p = payload if isinstance(payload, dict) else {}
        if op in ROBOT_OPS:
            robot = _robot_id(p.get("robot"), op)
            if op == "pause":
                return cls(op, robot=robot, seconds=_seconds(p.get("seconds") or 0, op, until="resume"))
            return cls(op, robot=robot)
        if op == "add":
            n = p.get("n", 1)
            if not is_count(n) or int(n) < 1:
                raise UsageError("add: N must be >= 1")
            return cls(op, n=int(n))
        if op == "loss":
            return cls(op, spec=check_loss(p.get("spec", ""), "loss"))
        if op == "partition":
            return cls(op, spec=check_partition(p.get("spec", ""), "partition"))
        return cls(op)

    @classmethod
    def from_flag(cls, flag: str, text: str) -> Fault:
        """One value of a scheduling flag of ``pherocom swarm`` (``'--kill', '1@10'``)."""
        op = FLAGS.get(flag)
        if op is None:
            raise UsageError(f"unknown fault flag {flag}")
        what = f"{flag} {text!r}"
        if op in ("pause", "partition"):  # VALUE@SECONDS:DURATION (the duration optional for a partition)
            if "@" not in text or (op == "pause" and ":" not in text.rpartition("@")[2]):
                eg = ", e.g. 0,1/2@10:30" if op == "partition" else ""
                raise UsageError(f"{what}: expected {OPS[op].flag_syntax}{eg}")
            head, _, rest = text.rpartition("@")
            t, _, d = rest.partition(":")
            if op == "pause":
                robot = _robot_id(head, what)
                return Fault(_seconds(t, what), cls(op, robot=robot, seconds=_seconds(d, what)))
            groups = check_partition(head, what)
            if not groups:
                raise UsageError(f"{what}: name the groups, e.g. 0,1/2")
            return Fault(_seconds(t, what), cls(op, spec=groups, seconds=_seconds(d, what) if d else None))
        head, t = _split_at(text, what)
        at = _seconds(t, what)
        if op == "add":
            if not is_count(head) or not 1 <= int(head) <= MAX_ROBOTS:
                raise UsageError(f"{what}: N must be a whole number in 1..{MAX_ROBOTS}")
            return Fault(at, cls(op, n=int(head)))
        if op == "loss":
            return Fault(at, cls(op, spec=check_loss(head, what)))
        return Fault(at, cls(op, robot=_robot_id(head, what)))

    # -- validation against a run ----------------------------------------------------
    def check_robots(self, robots: int, what: str | None = None) -> Command:
        """UsageError unless every robot id it names is below ``robots``."""
        what = what or self.op
        if self.robot is not None and not 0 <= self.robot < robots:
            raise UsageError(f"{what}: robot {self.robot} out of range: this run has robots 0..{robots - 1}")
        if self.op == "partition" and self.spec:
            check_partition(self.spec, what, robots)
        return self

    # -- forms -----------------------------------------------------------------------
    def payload(self) -> dict:
        """The JSON payload ctl sends on ``ctl/<op>``."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if f.name != "op" and getattr(self, f.name) is not None}

    @property
    def arg(self):
        """The argument as the run's summary lists scheduled events (its ``events[].arg``)."""
        if self.op == "pause":
            return [self.robot, self.seconds]
        return {"add": self.n, "loss": self.spec, "partition": self.spec, "stop": None,
                "status": None}.get(self.op, self.robot)

    def __repr__(self) -> str:
        args = "".join(f", {f.name}={getattr(self, f.name)!r}" for f in fields(self)[1:]
                       if getattr(self, f.name) is not None)
        return f"Command(op={self.op!r}{args})"


@dataclass(frozen=True)
class Fault:
    """A command scheduled ``at`` wall seconds after the start of a run."""

    at: float
    command: Command

    @property
    def flag_text(self) -> str:
        """How the command line spells it, for messages: ``--kill 2@10``."""
        c = self.command
        value = {"add": c.n, "loss": c.spec, "partition": c.spec}.get(c.op, c.robot)
        return f"{OPS[c.op].flag} {value}@{self.at:g}"

    def to_json(self) -> dict:
        return {"at": self.at, "op": self.command.op, **self.command.payload()}

    @classmethod
    def from_json(cls, d: dict) -> Fault:
        d = dict(d)
        return cls(float(d.pop("at")), Command(**d))


# -- the values -----------------------------------------------------------------------
def _seconds(text, what: str, until: str | None = None) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise UsageError(f"{what}: {text!r} is not a number of seconds") from None
    if not math.isfinite(v) or v < 0:
        raise UsageError(f"{what}: seconds must be >= 0" + (f" (0 = until {until})" if until else "") + f", got {text}")
    return v


def _robot_id(text, what: str) -> int:
    if text is None or isinstance(text, bool) or not is_count(text):
        raise UsageError(f"{what}: robot {text!r} is not a robot id (0, 1, ...)")
    return int(text)


def _split_at(spec: str, what: str) -> tuple[str, str]:
    """'X@SECONDS' -> ('X', 'SECONDS')."""
    head, at, t = spec.rpartition("@")
    if not at or not head:
        raise UsageError(f"{what}: expected VALUE@SECONDS")
    return head, t


def check_partition(spec: str, what: str = "--partition", robots: int | None = None) -> str:
    """The partition in canonical form ('' for none); with ``robots``, every id must be below it."""
    from .link import parse_partition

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


def check_loss(spec: str | None, what: str = "--loss") -> str:
    """The loss spec as given ('' for none), or UsageError naming ``what``."""
    from .loss import parse_loss

    try:
        parse_loss(spec)
    except ValueError as e:
        raise UsageError(f"{what}: {e}") from None
    return "" if spec is None else str(spec)
