"""The swarm's spec: every setting of a distributed run, its default and its bound, in one place.

A :class:`SwarmSpec` is frozen and typed (the style of Gymnasium's ``EnvSpec``): the scenario
(world/scenario.py), the ViBIT rule (agent/vibit_rule.py), the emulation (time, physics, rates,
clocks, processes), the network (loss, latency, radio range, key filtering, robots on other
hosts), the run's length (``duration``, the step budget ``steps``) and the scheduled faults
(transport.control). ``from_args`` builds it from ``pherocom swarm``'s arguments, ``validate``
raises the command line's one-line errors, and its JSON is the run's ``config.json``: the launcher
fills the run-time fields (``run``, ``out``, ``connect``) and every child builds itself from
``SwarmSpec.from_json`` alone. Light: no numpy at import.

>>> spec = SwarmSpec(Scenario(env="E1", robots=3), duration=30.0).validate()
>>> spec.emulation.speedup, spec.emulation.physics_hz, spec.emulation.robot_radius
(20.0, 20.0, 0.037)
>>> d = spec.to_json()
>>> d["radius"], d["think"], d["partition"], SwarmSpec.from_json(d) == spec
(6, 0.05, '', True)
>>> replace(spec, emulation=Emulation(think=-1.0)).validate()
Traceback (most recent call last):
...
pherocom.agent.errors.UsageError: --think must be in 0..3600 simulated seconds, got -1.0
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace  # noqa: F401 (the docstring examples use replace)

from pherocom.agent.errors import UsageError
from pherocom.agent.params import MAX_ROBOTS
from pherocom.agent.radius import Radius
from pherocom.agent.vibit_rule import VibitRule
from pherocom.transport.control import OPS, Command, Fault, check_loss, check_partition

from .scenario import Scenario

# the e-puck (physics defaults too)
EPUCK_RADIUS = 0.037  # m: a 74 mm disc
EPUCK_SPEED = 0.12  # m/s (top speed about 0.13)
CELL_SIZE = 0.1  # m
MAX_STEPS = 10_000_000  # --steps bound: below 2**24, where a restarted robot's counter epoch starts


def _check_bounds(spec, bounds: dict[str, tuple[float, float, str]]) -> None:
    for name, (lo, hi, unit) in bounds.items():
        v = getattr(spec, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
            raise UsageError(f"{_flag(name)} must be in {lo:g}..{hi:g} {unit}, got {v}")


def _flag(name: str) -> str:
    """The command-line flag of a field (the fields are named after them)."""
    return name if name in ("status_hz", "robot_radius") else "--" + name.replace("_", "-")


@dataclass(frozen=True)
class Emulation:
    """How the world and the robots run. Simulated seconds pass ``speedup`` times faster than wall ones."""

    speedup: float = 20.0  # simulated seconds per wall second
    physics_hz: float = 20.0  # physics steps per simulated second
    cell_size: float = CELL_SIZE  # metres per cell
    robot_radius: float = EPUCK_RADIUS  # metres (no flag)
    robot_speed: float = EPUCK_SPEED  # m/s
    think: float = 0.05  # robot think time per FSM cycle, simulated seconds
    block: float = 2.0  # simulated seconds without progress before a robot is blocked
    pose_hz: float = 20.0  # pose broadcasts per wall second
    status_hz: float = 2.0  # robot status messages per wall second (no flag)
    map_hz: float = 1.0  # whole-map publications per robot per wall second (0 = never)
    clock_jitter: float = 0.05  # robot clock rate spread, +/-
    clock_drift: float = 0.0  # max clock-rate drift per simulated second
    start_delay: float = 1.0  # max random delay of a robot's first cycle, simulated seconds
    robot_nice: int = 5  # nice value of robot processes (0 = the launcher's priority)
    spawn: str = "fork"  # fork: from the warm fork server; exec: fresh interpreters
    ready_timeout: float | None = None  # seconds to wait for every process (None: 30 + 1.5 N, +300 with remote)

    BOUNDS = {  # every number checked here: a bad one must not surface later as a child's traceback
        "robot_radius": (0.005, 1.0, "metres"), "robot_speed": (1e-3, 100.0, "m/s"),
        "physics_hz": (1.0, 10_000.0, "per simulated second"), "pose_hz": (0.1, 1000.0, "per wall second"),
        "status_hz": (0.1, 100.0, "per wall second"), "think": (0.0, 3600.0, "simulated seconds"),
        "block": (0.01, 3600.0, "simulated seconds"), "clock_jitter": (0.0, 0.5, "(rate spread, +/-)"),
        "clock_drift": (0.0, 0.01, "per simulated second"), "start_delay": (0.0, 3600.0, "simulated seconds"),
        "map_hz": (0.0, 100.0, "per wall second (0 = never)")}

    def validate(self) -> Emulation:
        if not (isinstance(self.speedup, (int, float)) and self.speedup > 0 and math.isfinite(self.speedup)):
            raise UsageError(f"--speedup must be > 0, got {self.speedup}")
        c, d = self.cell_size, 2 * self.robot_radius
        if math.isfinite(c) and 0 < c <= d:
            raise UsageError(f"--cell-size {c} m is too small for an e-puck ({100 * d:g} cm): use > {d:g}")
        _check_bounds(self, {"cell_size": (d, 100.0, "metres"), **self.BOUNDS})
        if not -20 <= self.robot_nice <= 19:
            raise UsageError(f"--robot-nice must be in -20..19, got {self.robot_nice}")
        if self.spawn not in ("fork", "exec"):
            raise UsageError(f"--spawn must be fork or exec, got {self.spawn!r}")
        t = self.ready_timeout
        if t is not None and not (math.isfinite(t) and t > 0):
            raise UsageError(f"--ready-timeout must be > 0 seconds, got {t}")
        return self

    @property
    def step_timeout(self) -> float:
        """Robot seconds without word on a step from a live world before the robot decides again."""
        return 4.0 * self.block + 5.0


@dataclass(frozen=True)
class Network:
    """What the radio does, and which robots join from other hosts."""

    loss: str = ""  # P (Bernoulli) or ge:P_GB,P_BG[,LOSS_G,LOSS_B]; '' = none
    latency: str = ""  # MEAN[,JITTER] in simulated seconds (or with ms); '' = none
    partition: str = ""  # groups cut apart (0,1/2); in a run's config: the one in force now
    tile: int = 10  # ViBIT region size in cells (key filtering)
    metric: str = "cells"  # radio range metric: cells | metres
    range_from: str = "truth"  # range judged on the sender's true pose | the cell it states
    qbits: int | None = None  # wire precision bits (None: from beta, <= 1 evaporation step)
    child_mode: str = "client"  # zenoh mode of the children: client | peer
    remote: int = 0  # the last K robot ids join from other hosts (pherocom robot)
    remote_timeout: float = 5.0  # wall seconds without a status before a remote robot counts as lost
    remote_hosts: int = 1  # the remote ids split into this many blocks, one ``pherocom host`` each
    # per-frame Ed25519 (transport/auth.py), for a router that is not itself trusted: by default the
    # router's ACL vouches each frame's origin (robot k may put only on vibit/*/k; the receiver drops
    # a frame whose header names another sender)
    sign_frames: bool = False
    radio: str = "disc"  # radio model: disc (the paper's) | los | multiwall[:n=,wall=,shadow=] (agent/radio.py)

    def validate(self, robots: int, total: int | None = None) -> Network:
        """``robots`` at the start, ``total`` once every scheduled add happened."""
        _check_bounds(self, {"remote_timeout": (0.1, 3600.0, "wall seconds")})
        if not 1 <= self.tile <= 10_000:
            raise UsageError(f"--tile must be in 1..10000 cells, got {self.tile}")
        for name, choices in (("metric", ("cells", "metres")), ("range_from", ("truth", "stated")),
                              ("child_mode", ("client", "peer"))):
            if getattr(self, name) not in choices:
                raise UsageError(f"{_flag(name)} must be one of {', '.join(choices)}, got {getattr(self, name)!r}")
        if self.qbits is not None:
            from pherocom.transport.wire import QBITS_MAX, QBITS_MIN

            if not QBITS_MIN <= self.qbits <= QBITS_MAX:
                raise UsageError(f"--qbits must be in {QBITS_MIN}..{QBITS_MAX}")
        check_loss(self.loss)
        from pherocom.transport.loss import parse_latency

        try:
            parse_latency(self.latency)
        except ValueError as e:
            raise UsageError(f"--latency: {e}") from None
        check_partition(self.partition, "partition", total or robots)
        if not 0 <= self.remote <= robots:
            raise UsageError(f"--remote must be in 0..--robots ({robots}), got {self.remote}")
        if not 1 <= self.remote_hosts <= max(1, self.remote):
            raise UsageError(f"--remote-hosts must be in 1..--remote ({max(1, self.remote)}), got {self.remote_hosts}")
        return self


@dataclass(frozen=True)
class Floor:
    """A floor run (``pherocom bench-swarm --floor``, deploy/floor.py): processes that do only a
    robot's traffic, shaped by a real run's figures: its mean frame size, the frames a robot heard
    per step, its steps per second per robot."""

    frame_bytes: int
    heard: float  # frames heard per robot-step, on average over the robots
    steps_per_s: float

    def heard_by(self, rid: int) -> int:
        """How many senders robot ``rid`` hears (each puts one frame per step): whole numbers whose
        mean over ids 0..n-1 is ``heard``.

        >>> [Floor(200, 2.5, 10.0).heard_by(i) for i in range(4)]
        [3, 2, 3, 2]
        """
        return math.floor((rid + 1) * self.heard + 0.5) - math.floor(rid * self.heard + 0.5)

    def validate(self) -> Floor:
        if not (self.frame_bytes >= 1 and self.heard >= 0 and 0 < self.steps_per_s <= 1000):
            raise UsageError(f"a floor run needs frame_bytes >= 1, heard >= 0 and 0 < steps_per_s <= 1000, got {self}")
        return self


@dataclass(frozen=True)
class SwarmSpec:
    """One distributed run. Its JSON (flat keys) is the run's ``config.json``."""

    scenario: Scenario = field(default_factory=Scenario)
    emulation: Emulation = field(default_factory=Emulation)
    network: Network = field(default_factory=Network)
    faults: tuple[Fault, ...] = ()  # scheduled commands, in the order given (equal times run in it)
    duration: float = 60.0  # wall seconds; 0 = until stopped
    steps: int | None = None  # step budget: each robot stops after this many FSM steps of its own count (None: none)
    vibit: VibitRule = VibitRule()  # the ViBIT rule every robot sends by (agent/vibit_rule.py)
    # run-time fields, filled by the launcher
    run: str | None = None  # the run id (zenoh keys are pherocom/<run>/...)
    out: str | None = None  # the run directory (None before the start: runs/swarm-ENV-TIME)
    connect: tuple[str, ...] = ()  # the launcher's endpoints, for the children
    vibit_keys: dict | None = None  # robot id -> its ViBIT public key (None: an unsigned run)
    vibit_key_dir: str | None = None  # where a robot on the launcher's host finds its private key
    zenoh_auth_dir: str | None = None  # where a child finds its zenoh credential (None: an --insecure run)
    floor: Floor | None = None  # a floor run: deploy/floor.py's processes instead of the world and robots

    # -- building --------------------------------------------------------------------
    @classmethod
    def from_args(cls, a) -> SwarmSpec:
        """From ``pherocom swarm``'s arguments (deploy/swarm_cmd.add_swarm_arguments), validated."""
        scenario = Scenario(env=None if a.map_path else a.env, map_path=a.map_path, robots=a.robots,
                            strategies=a.strategies, radius=Radius.parse(a.radius, iaca=False), seed=a.seed,
                            beta=a.beta)
        emulation = Emulation(**{f.name: getattr(a, f.name) for f in fields(Emulation) if f.name not in
                                 ("robot_radius", "status_hz")})
        network = Network(**{f.name: getattr(a, f.name) for f in fields(Network) if f.name != "partition"})
        vibit = VibitRule(a.vibit, a.delta_period, a.delta_gap, a.delta_repeat)
        faults = tuple(Command.from_flag(flag, s) for flag, given in (  # the order they were always scheduled in
            ("--kill", a.kill), ("--restart", a.restart), ("--add", a.add), ("--pause", a.pause),
            ("--loss-at", a.loss_at), ("--partition", a.partition)) for s in given)
        if a.out is not None and not a.out.strip():
            raise UsageError("--out is empty: give a folder (or leave it out for runs/swarm-ENV-TIME)")
        duration = a.duration if a.duration is not None else (0.0 if a.steps else cls.duration)
        return cls(scenario, emulation, network, faults, duration, a.steps, vibit, out=a.out).validate()

    @property
    def radio_model(self):
        """The run's agent.radio.RadioModel (its distance scale: the run's r_t); a bad spec is a UsageError."""
        from pherocom.agent.errors import ModelError
        from pherocom.agent.radio import RadioModel

        try:
            return RadioModel.parse(self.network.radio, self.scenario.radius.cells)
        except ModelError as e:
            raise UsageError(f"--radio: {e}") from None

    def validate(self) -> SwarmSpec:
        """UsageError (or the model's and the map's errors) with the command line's message; self if fine."""
        n = self.scenario.robots
        self.scenario.validate()
        self.emulation.validate()
        d = self.duration
        if not (isinstance(d, (int, float)) and d >= 0 and math.isfinite(d)):
            raise UsageError(f"--duration must be >= 0 seconds, got {d}")
        total = self.robots_total
        self.network.validate(n, total)
        self._validate_run()
        _ = self.radio_model  # parsing it names a bad --radio (a UsageError)
        if total > MAX_ROBOTS:
            raise UsageError(f"--robots and --add make {total} robots; a run has at most {MAX_ROBOTS}")
        first_remote = n - self.network.remote
        for f in self.faults:
            c = f.command
            if c.op == "partition":
                c.check_robots(total, f"--partition {c.spec!r}")
            if c.robot is not None:
                flag = OPS[c.op].flag
                c.check_robots(total, flag)
                if first_remote <= c.robot < n:
                    raise UsageError(f"{flag}: robot {c.robot} runs on another host (--remote): only its own host "
                                     "can signal it")
        if self.floor is not None:
            self.floor.validate()
        late = [f.flag_text for f in self.faults if d > 0 and f.at >= d]
        if late:  # it would silently never happen
            raise UsageError(f"{late[0]} is at or after the end of the run (--duration {d:g}): it would never happen")
        return self

    def _validate_run(self) -> None:
        """The step budget and the ViBIT rule's bounds (the swarm's caps: agent/vibit_rule.py)."""
        if self.steps is not None and not (isinstance(self.steps, int) and 1 <= self.steps <= MAX_STEPS):
            raise UsageError(f"--steps must be in 1..{MAX_STEPS:,} FSM steps per robot, got {self.steps}")
        self.vibit.check(UsageError, capped=True)

    # -- derived ---------------------------------------------------------------------
    @property
    def robots_total(self) -> int:
        """The robots of the run once every scheduled add happened."""
        return self.scenario.robots + sum(f.command.n for f in self.faults if f.command.op == "add")

    @property
    def remote_ids(self) -> tuple[int, ...]:
        n = self.scenario.robots
        return tuple(range(n - self.network.remote, n))

    @property
    def host_blocks(self) -> tuple[tuple[int, ...], ...]:
        """The remote ids in ``remote_hosts`` contiguous blocks, as equal as can be (the first ones
        one longer): one ``pherocom host`` takes each (none without --remote).

        >>> SwarmSpec(Scenario(robots=10), network=Network(remote=7, remote_hosts=3)).host_blocks
        ((3, 4, 5), (6, 7), (8, 9))
        """
        ids = self.remote_ids
        if not ids:
            return ()
        h = self.network.remote_hosts
        size, extra = divmod(len(ids), h)
        out, i = [], 0
        for k in range(h):
            n = size + (k < extra)
            out.append(ids[i:i + n])
            i += n
        return tuple(out)

    @property
    def start_partition(self) -> str:
        """The partition in force when the robots start (a scheduled one at 0 s: not one message crosses)."""
        at_start = [f.command.spec for f in self.faults if f.command.op == "partition" and f.at <= 0]
        return at_start[-1] if at_start else self.network.partition

    # -- JSON --------------------------------------------------------------------------
    def to_json(self) -> dict:
        return {**self.scenario.to_json(), **asdict(self.emulation), **asdict(self.network),
                "steps": self.steps, **self.vibit.to_json(ablations=False),
                "faults": [f.to_json() for f in self.faults], "duration": self.duration, "run": self.run,
                "out": self.out, "connect": list(self.connect), "vibit_keys": self.vibit_keys,
                "vibit_key_dir": self.vibit_key_dir, "zenoh_auth_dir": self.zenoh_auth_dir,
                **({"floor": asdict(self.floor)} if self.floor is not None else {})}

    @classmethod
    def from_json(cls, d: dict) -> SwarmSpec:
        """From a run's config (config.json, or the launcher's config reply). Missing keys take the
        defaults above; unknown ones (a newer or older launcher's) are ignored."""
        def part(kind):
            return kind(**{f.name: d[f.name] for f in fields(kind) if f.name in d})

        own = {k: d[k] for k in ("duration", "steps", "run", "out", "vibit_keys", "vibit_key_dir", "zenoh_auth_dir")
               if k in d}
        return cls(Scenario.from_json(d), part(Emulation), part(Network),
                   tuple(Fault.from_json(f) for f in d.get("faults") or ()), vibit=VibitRule.from_json(d),
                   connect=tuple(d.get("connect") or ()), floor=Floor(**d["floor"]) if d.get("floor") else None,
                   **own)
