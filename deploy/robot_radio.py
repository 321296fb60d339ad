"""A robot's ViBIT radio over zenoh: it hears only the regions its radius covers, keeps the samples
in ring channels the robot drains once per cycle into its Receiver (transport/link.py), and
publishes its frames on the key of the region of its cell (transport/keys.py)."""

from __future__ import annotations

import random
from collections import deque
from collections.abc import Callable

from pherocom.transport.keys import Keys, covered_tiles
from pherocom.transport.protocol import CmdForget, CmdLoss, CmdPartition

# ViBIT samples a subscription's ring channel holds between two drains: the router caps each member
# at 4x the fastest honest step rate (transport/zconf.cap_vibit: 1,600 frames/s at the default
# speed-up), so a flooder fills it only when drains are over half a second apart
VIBIT_RING = 1024


class Radio:
    """ViBIT subscriptions, drains and publishers of one robot process.

    ViBIT samples wait in a zenoh ring channel (never blocks zenoh's receive thread) that the
    main thread drains at the start of each cycle: no Python callback and GIL hand-off per
    message. With latency emulation a callback stamps each message when it arrives and leaves it
    in an inbox of the same size for the same drain.
    """

    def __init__(self, session, keys: Keys, robot_id: int, rx, clock, true_cells: Callable[[], tuple],
                 my_cell: Callable[[], object], *,
                 radius: int | None, k_radius: int, tile: int, shape: tuple[int, int], range_truth: bool,
                 max_step_hz: float) -> None:
        from pherocom.transport.link import FloodGate

        self.session, self.keys, self.id, self.rx, self.clock = session, keys, robot_id, rx, clock
        self.true_cells = true_cells  # every robot's (ids, cells) as the world last said
        self.my_cell = my_cell
        self.radius, self.k_radius, self.tile, self.shape, self.range_truth = radius, k_radius, tile, shape, range_truth
        self.use_channels = rx.latency.mean_s == 0
        self.ring = VIBIT_RING
        self.subs: dict[str, object] = {}
        self.pubs: dict[str, object] = {}
        self.heard = 0
        self.bytes_heard = 0
        self.ring_full = 0  # drains that found a ring full (older samples may have been overwritten)
        self._zenoh = None
        self._tiles: tuple | None = None  # the tiles the subscriptions cover now
        self.gate = FloodGate(max_step_hz, clock.now())  # per simulated second: the robot clock's
        self._inbox: deque = deque(maxlen=VIBIT_RING)  # latency emulation: (key sender, frame, arrival)

    def attach(self, zenoh_module) -> None:
        self._zenoh = zenoh_module

    @staticmethod
    def _key_sender(sample) -> int | None:
        """The robot whose key the sample came on (the key, unlike the frame, is the zenoh ACL's to
        vouch for: robot k may put only on ``vibit/*/k``). A sample matched our ``.../vibit/<region>/*``
        subscriptions, so its key is ``.../<robot id>``."""
        rid = str(sample.key_expr).rpartition("/")[2]
        return int(rid) if rid.isdigit() else None

    def on_vibit(self, sample) -> None:
        """With latency emulation (zenoh's thread): a sample stamped as it arrives, for the next drain."""
        if len(self._inbox) == self._inbox.maxlen:
            self.ring_full += 1  # the oldest one goes, as in a ring channel
        self._inbox.append((self._key_sender(sample), sample.payload.to_bytes(), self.clock.now()))

    def subscribe(self, cell: tuple[int, int]) -> None:
        """Hear only the regions that can hold a sender in range (one margin cell when the range
        check uses true poses, which can be a cell ahead of the stated one)."""
        margin = 1 if self.range_truth else 0
        tiles = None if self.k_radius <= 0 or self.radius is None else \
            tuple(covered_tiles(cell, self.k_radius + margin, self.tile, self.shape))
        if tiles == self._tiles and self.subs:
            return  # the same regions: most steps stay within the tiles of the last one
        self._tiles = tiles
        if self.k_radius <= 0:
            want = []
        elif self.radius is None:
            want = [self.keys.vibit_all]
        else:
            want = self.keys.subscriptions(cell, self.k_radius + margin, self.tile, self.shape)
        want_set = set(want)
        for k in list(self.subs):
            if k not in want_set:
                sub = self.subs.pop(k)
                if self.use_channels:
                    self.drain_one(sub)
                sub.undeclare()
        for k in want:
            if k not in self.subs:
                handler = self._zenoh.handlers.RingChannel(self.ring) if self.use_channels else self.on_vibit
                self.subs[k] = self.session.declare_subscriber(k, handler, allowed_origin=self._zenoh.Locality.REMOTE)

    def drain_one(self, sub) -> None:
        """Every sample of one ring into the Receiver (a subscription about to be undeclared)."""
        self._drain([sub])

    def drain(self) -> None:
        """Take every ViBIT sample the subscriptions hold (ring channels, or the latency inbox)."""
        self._drain(self.subs.values() if self.use_channels else ())

    def _drain(self, subs) -> None:
        """The samples into the Receiver, one sender's flood kept out first (transport.link.FloodGate).
        A ring's samples are stamped with the drain's time (a channel is used only without latency
        emulation, so every one is due at once); the inbox's carry their arrival's."""
        now, key_sender, got = self.clock.now(), self._key_sender, []
        for sub in subs:
            n = len(got)
            while (sample := sub.try_recv()) is not None:
                got.append((key_sender(sample), sample.payload.to_bytes(), now))
            if len(got) - n >= self.ring:  # zenoh's ring overwrites its oldest samples silently: say it may have
                self.ring_full += 1
        inbox = self._inbox
        while inbox:
            got.append(inbox.popleft())
        if not got:
            return
        self.heard += len(got)
        self.bytes_heard += sum(len(g[1]) for g in got)
        got, flood = self.gate.admit(got, now)
        self.rx.flooded(flood)
        self.rx.offer_many(got, self.my_cell(), self.true_cells()[:2] if self.range_truth else None)

    def publisher(self, cell: tuple[int, int]):
        k = self.keys.vibit(cell, self.id, self.tile)
        p = self.pubs.get(k)
        if p is None:
            p = self.pubs[k] = self.session.declare_publisher(k, allowed_destination=self._zenoh.Locality.REMOTE)
        return p

    def retune(self, cmd: CmdLoss | CmdPartition | CmdForget, log: Callable[[str], None]) -> None:
        """The launcher changed the radio: a new loss model or partition, or a sender to forget (the
        receiver's side; the robot process has the model forget it too, RobotModel.forget)."""
        from pherocom.transport.link import parse_partition
        from pherocom.transport.loss import parse_loss

        match cmd:
            case CmdLoss(spec=spec):
                try:
                    self.rx.loss = parse_loss(spec, seed=random.randrange(1 << 30))
                    log(f"robot {self.id}: loss now {spec!r}")
                except ValueError as e:
                    log(f"robot {self.id}: ignored loss spec: {e}")
            case CmdPartition(spec=spec):
                try:
                    self.rx.partition = parse_partition(spec)
                    log(f"robot {self.id}: partition now {str(self.rx.partition or 'none')!r}")
                except ValueError as e:
                    log(f"robot {self.id}: ignored partition spec: {e}")
            case CmdForget(sender=sid):
                self.rx.forget(sid)
