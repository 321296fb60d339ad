"""The Zenoh -> rerun bridge: watch a running swarm live, or record it.

It subscribes to a run's key space (transport/protocol.py has the table of keys and
payloads) and logs to a rerun recording (tools.rerun_log's entity layout):

=================================  =====================================================
key under ``pherocom/<run>/``      logged as
=================================  =====================================================
``world/poses`` (20 Hz)            ``world/robots`` (+ headings), ``world/trails``,
                                   ``stats/task_points``; sets the ``sim_time`` timeline
``world/status`` (2 Hz)            ``stats/world/*`` (effective speed-up, lag)
``robot/<id>/status`` (2 Hz)       ``clocks/steps/rNN`` (step counter vs sim time),
                                   ``clocks/rate/rNN``, ``stats/rates/*`` (aggregations/s,
                                   bytes/s sent and aggregated, per simulated second),
                                   ``stats/drops/<cause>`` (cumulative, all robots)
``robot/<id>/map`` (1 Hz)          ``pheromone/rNN`` (at most ``map_hz`` per robot), on the
                                   ``robot_step`` timeline too (the robot's own counter)
``robot/<id>/agg``                 ``world/vibit``: a line from each sender to the receiver
                                   that accepted it, fading out after ``vibit_ttl`` seconds
``robot/<id>/arrival``             ``cellsteps``: one robot-step on the cell where a step
                                   ended (arrived or blocked), as the world's ground truth
=================================  =====================================================

Never slowing the robots: the bridge is one more Zenoh subscriber (it publishes
nothing). Its callbacks only store the payload bytes -- the latest per key for
poses, statuses and maps, a bounded queue for aggregation events -- and one
logging thread decodes and logs at most ``pose_hz`` times a second. When it
falls behind, older poses and maps are simply overwritten (counted in
``Bridge.dropped``) and events beyond the queue are dropped.

Timelines: ``sim_time`` (the world's simulated clock) on everything, and
``robot_step`` (that robot's own step counter) on each robot's map and clock
series. The robots' clocks differ (offset, rate jitter, drift): the
``clocks/steps`` chart shows each robot's step counter against world time,
one line per robot, with different slopes.

Run it with ``pherocom view --connect tcp/HOST:PORT --run RUN --viewer web``
or let ``pherocom swarm --viewer ...`` start it (:func:`start_viewer_process`).
"""

from __future__ import annotations

import collections
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from pherocom.agent.radio import wall_cells_on
from pherocom.transport.keys import parse_robot_key
from pherocom.transport.protocol import (
    DROP_CAUSES, INVALID, AggEvent, Arrival, PheromoneMap, Poses, RobotStatus, WorldStatus, decode_or_none,
)

from . import rerun_log as rl

STATS_RATES = "stats/rates"
STATS_DROPS = "stats/drops"


class ViewerError(RuntimeError):
    """The bridge cannot run (no swarm at the endpoint, no launcher for the run...)."""


class _Latest:
    """Latest payload per key, with a count of the ones overwritten before being taken."""

    def __init__(self) -> None:
        self._d: dict = {}
        self._lock = threading.Lock()
        self.overwritten = 0

    def put(self, key, value) -> None:
        with self._lock:
            if key in self._d:
                self.overwritten += 1
            self._d[key] = value

    def take(self) -> dict:
        with self._lock:
            d, self._d = self._d, {}
        return d


class RadioLosses:
    """The frames the radio model lost lately (``--radio``), as the viewer draws them: each a line
    and the wall cells it crossed, shown for ``ttl`` wall seconds."""

    def __init__(self, free: np.ndarray, ttl: float) -> None:
        self.free, self.ttl = free, ttl
        self.lines: collections.deque = collections.deque()  # (wall time, p0, p1, wall cells crossed)
        self._shown = 0

    def add(self, now: float, p0: np.ndarray, p1: np.ndarray) -> None:
        self.lines.append((now, p0.copy(), p1.copy(), wall_cells_on(self.free, p0, p1)))

    def due(self, now: float, fresh: int) -> bool:
        """Expire old lines; whether there is something to draw (or to clear)."""
        while self.lines and now - self.lines[0][0] > self.ttl:
            self.lines.popleft()
        return bool(fresh or self.lines or self._shown)

    def log(self, rec) -> None:
        walls = [w for *_, w in self.lines] or [np.zeros((0, 2), np.int64)]
        rl.log_radio_losses(rec, [[p0, p1] for _, p0, p1, _ in self.lines], np.unique(np.concatenate(walls), axis=0))
        self._shown = len(self.lines)


class _Inbox:
    """The bridge's Zenoh side: each callback only stores bytes (the newest pose, world status,
    status and map of each robot; aggregation events and arrivals in bounded queues), for the
    logging thread to take."""

    def __init__(self, max_events: int) -> None:
        self.poses = _Latest()
        self.world = _Latest()
        self.statuses = _Latest()
        self.maps = _Latest()
        self.events: collections.deque = collections.deque(maxlen=int(max_events))
        self.events_dropped = 0
        self.events_received = 0
        self.arrivals: collections.deque = collections.deque(maxlen=int(max_events))
        self.arrivals_dropped = 0

    def on_poses(self, sample) -> None:
        self.poses.put(0, sample.payload.to_bytes())

    def on_world(self, sample) -> None:
        self.world.put(0, sample.payload.to_bytes())

    @staticmethod
    def _rid(sample) -> int | None:
        try:
            return parse_robot_key(str(sample.key_expr)).robot_id
        except ValueError:
            return None

    def on_status(self, sample) -> None:
        rid = self._rid(sample)
        if rid is not None:
            self.statuses.put(rid, sample.payload.to_bytes())

    def on_map(self, sample) -> None:
        rid = self._rid(sample)
        if rid is not None:
            self.maps.put(rid, sample.payload.to_bytes())

    def on_agg(self, sample) -> None:
        rid = self._rid(sample)
        if rid is None:
            return
        self.events_received += 1
        if len(self.events) == self.events.maxlen:
            self.events_dropped += 1
        self.events.append((rid, sample.payload.to_bytes()))

    def on_arrival(self, sample) -> None:
        if len(self.arrivals) == self.arrivals.maxlen:
            self.arrivals_dropped += 1
        self.arrivals.append(sample.payload.to_bytes())

    @property
    def dropped(self) -> dict[str, int]:
        """What the bridge skipped to keep up (never what the robots did)."""
        return {"poses": self.poses.overwritten, "maps": self.maps.overwritten,
                "statuses": self.statuses.overwritten, "events": self.events_dropped,
                "arrivals": self.arrivals_dropped}


class Bridge:
    """Subscribe to one run and log it to ``rec`` (a rerun RecordingStream) until :meth:`stop`."""

    def __init__(self, session, run: str, rec, free: np.ndarray, rooms: np.ndarray | None = None, *,
                 cell_size: float = 0.1, pose_hz: float = 20.0, map_hz: float = 1.0, trail_hz: float = 5.0,
                 trail_s: float = 20.0, vibit_ttl: float = 0.6, stats_hz: float = 1.0,
                 max_events: int = 4096, name: str | None = None, log=None) -> None:
        from pherocom.transport.keys import Keys, check_run

        self.session = session
        self.run = check_run(run)
        self.keys = Keys(run)
        self.rec = rec
        self.free = np.asarray(free, bool)
        self.rooms = rooms
        self.c = float(cell_size)
        self.pose_period = 1.0 / max(0.1, float(pose_hz))
        self.map_period = 1.0 / float(map_hz) if map_hz else math.inf
        self.trail_period = 1.0 / float(trail_hz) if trail_hz else math.inf
        self.trail_s = float(trail_s)
        self.vibit_ttl = float(vibit_ttl)
        self.stats_period = 1.0 / float(stats_hz) if stats_hz else math.inf
        self.name = name or f"swarm {run}"
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self.inbox = _Inbox(max_events)  # written by Zenoh callbacks
        self.cellsteps = np.zeros(self.free.shape, np.int64)
        # logging-thread state
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._subs: list = []
        self.sim_time = 0.0
        self.world_state: str | None = None
        self.pos: dict[int, np.ndarray] = {}  # robot id -> (x, y) in cells
        self.trails: dict[int, collections.deque] = {}
        self.lines: collections.deque = collections.deque()  # (wall time, sender, receiver, p0, p1)
        self.radio_losses = RadioLosses(self.free, self.vibit_ttl)
        self.status: dict[int, RobotStatus] = {}
        self.map_logged: dict[int, float] = {}
        self.maps_logged = collections.Counter()
        self.poses_logged = 0
        self.task_points = -1
        self._rate_base: tuple[float, dict] | None = None
        self._next_trail = self._next_stats = 0.0
        self._known_ids: set[int] = set()
        self._styled: set[int] = set()
        self._pending_maps: dict[int, PheromoneMap] = {}  # decoded, waiting for their robot's map slot
        self._lines_shown = 0
        self.errors = 0
        self.dropped = collections.Counter()  # "malformed" / "forged" payloads (decode_or_none): dropped

    @property
    def events_received(self) -> int:
        return self.inbox.events_received

    # -- lifecycle -----------------------------------------------------------------------
    def start(self) -> "Bridge":
        rl.log_map(self.rec, self.free, self.rooms)
        self.rec.send_recording_name(self.name)
        rl.set_series_style(self.rec, rl.TASK_POINTS, "task-points", (31, 119, 180))
        s = self.session
        self._subs = [
            s.declare_subscriber(self.keys.poses, self.inbox.on_poses),
            s.declare_subscriber(self.keys.world_status, self.inbox.on_world),
            s.declare_subscriber(self.keys.status_all, self.inbox.on_status),
            s.declare_subscriber(self.keys.robots_all("map"), self.inbox.on_map),
            s.declare_subscriber(self.keys.robots_all("agg"), self.inbox.on_agg),
            s.declare_subscriber(self.keys.robots_all("arrival"), self.inbox.on_arrival),
        ]
        self._thread = threading.Thread(target=self._loop, name="rerun-bridge", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop logging: undeclare, log what is pending, flush."""
        self._stop.set()
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closed already
                pass
        self._subs = []
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        try:
            self.tick(final=True)
        except Exception as e:  # noqa: BLE001
            self.log(f"viewer: last tick failed: {e}")
        _flush(self.rec, timeout, self.log)

    def _loop(self) -> None:
        nxt = time.monotonic()
        while not self._stop.is_set():
            try:
                self.tick()
            except Exception as e:  # noqa: BLE001 - a bad payload must not end the bridge
                self.errors += 1
                if self.errors <= 5:
                    self.log(f"viewer: skipped an update: {type(e).__name__}: {e}")
            nxt = max(nxt + self.pose_period, time.monotonic())
            self._stop.wait(max(0.0, nxt - time.monotonic()))

    # -- logging thread ------------------------------------------------------------------
    def _at(self, robot_step: int | None = None) -> None:
        rec = self.rec
        rec.reset_time()
        rec.set_time("sim_time", duration=self.sim_time)
        if robot_step is not None:
            rec.set_time("robot_step", sequence=int(robot_step))

    def tick(self, final: bool = False) -> None:
        """One round: take what arrived, log it (decimated)."""
        now = time.monotonic()
        world = self.inbox.world.take().get(0)
        w = None if world is None else self._decode(WorldStatus, world)
        if w is not None:
            self.world_state = w.state
            self.sim_time = max(self.sim_time, w.sim_time)
            self._at()
            if w.effective_speedup is not None:
                rl.log_scalar(self.rec, "stats/world/effective_speedup", w.effective_speedup)
            rl.log_scalar(self.rec, "stats/world/lag_dropped_s", w.lag_dropped_s)
        poses = self.inbox.poses.take().get(0)
        p = None if poses is None else self._decode(Poses, poses)
        if p is not None:
            self._log_poses(p, now)
        self._log_events(now)
        if now >= self._next_trail or final:
            self._next_trail = now + self.trail_period
            self._log_trails()
        for rid, buf in sorted(self.inbox.statuses.take().items()):
            st = self._decode(RobotStatus, buf, rid)
            if st is not None:
                self.status[rid] = st
                self._log_clock(rid, st)
        self._count_arrivals()
        if now >= self._next_stats or final:
            self._next_stats = now + self.stats_period
            self._log_rates()
            self._at()
            rl.log_cellsteps(self.rec, self.cellsteps)
            if self.task_points >= 0:  # keep the series going between task-points
                rl.log_scalar(self.rec, rl.TASK_POINTS, self.task_points)
        for rid, buf in self.inbox.maps.take().items():  # newer replaces older: decimation
            m = self._decode(PheromoneMap, buf, rid)  # decoded once, as it arrives
            if m is not None:
                self._pending_maps[rid] = m
        for rid in sorted(self._pending_maps):
            m = self._pending_maps[rid]
            due = final or now - self.map_logged.get(rid, -math.inf) >= self.map_period * 0.95
            if not due and not m.final:
                continue
            del self._pending_maps[rid]
            self.map_logged[rid] = now
            self.maps_logged[rid] += 1
            self._at(m.step)
            rl.log_pheromone(self.rec, rid, m.psi)

    @property
    def bad_payloads(self) -> int:
        """Undecodable messages on the run's key space: dropped."""
        return self.dropped["malformed"]

    @property
    def forged_payloads(self) -> int:
        """Statuses, maps or aggregations on robot k's key naming another robot: dropped."""
        return self.dropped["forged"]

    def _decode(self, codec, buf: bytes, key_id: int | None = None):
        """``codec.decode(buf)``, or None (counted in ``bad_payloads``) for a payload it cannot read
        and (``forged_payloads``) for one on robot ``key_id``'s key that names another robot."""
        return decode_or_none(codec, buf, self.dropped, key_id)

    def _log_poses(self, p: Poses, now: float) -> None:
        self.sim_time = max(self.sim_time, p.sim_time)
        ids = p.ids
        xy = np.asarray(p.xy, np.float64) / self.c  # metres -> cells (image coordinates)
        if not set(ids) <= self._known_ids:  # robots added at run time: give them views
            grown = bool(self._known_ids)
            self._known_ids |= set(ids)
            if grown:
                self.rec.send_blueprint(rl.blueprint(max(self._known_ids) + 1, timeline="sim_time", live=True))
        self.pos = {rid: xy[k] for k, rid in enumerate(ids)}
        for k, rid in enumerate(ids):
            tr = self.trails.setdefault(rid, collections.deque())
            if not tr or np.abs(tr[-1][1] - xy[k]).max() > 1e-3:
                tr.append((p.sim_time, xy[k].copy()))
        self._at()
        rl.log_robots(self.rec, xy, ids=ids, headings=np.asarray(p.headings, np.float64))
        self.poses_logged += 1
        if p.task_points != self.task_points:
            self.task_points = p.task_points
            rl.log_scalar(self.rec, rl.TASK_POINTS, p.task_points)

    def _count_arrivals(self) -> None:
        h, w = self.free.shape
        while self.inbox.arrivals:
            a = self._decode(Arrival, self.inbox.arrivals.popleft())
            if a is None or a.status == INVALID:
                continue
            x, y = a.cell
            if 0 <= x < w and 0 <= y < h:
                self.cellsteps[y, x] += 1

    def _log_trails(self) -> None:
        if not self.trails:
            return
        ids = sorted(self.trails)
        strips = []
        for rid in ids:
            tr = self.trails[rid]
            while tr and tr[0][0] < self.sim_time - self.trail_s:
                tr.popleft()
            strips.append(np.array([q for _, q in tr], np.float32).reshape(-1, 2))
        self._at()
        rl.log_trails(self.rec, strips, ids=ids)

    def _log_events(self, now: float) -> None:
        fresh = lost = 0
        while self.inbox.events:
            e = self._decode(AggEvent, *self.inbox.events.popleft()[::-1])
            if e is None:
                continue
            r = e.receiver
            p1 = self.pos.get(r)
            for s in e.senders:
                p0 = self.pos.get(s)
                if p0 is not None and p1 is not None:
                    self.lines.append((now, s, r, p0.copy(), p1.copy()))
                    fresh += 1
            for s in e.lost:  # the radio model's losses (--radio): a red line, and the walls it crossed
                p0 = self.pos.get(s)
                if p0 is not None and p1 is not None:
                    self.radio_losses.add(now, p0, p1)
                    lost += 1
        if self.radio_losses.due(now, lost):
            self._at()
            self.radio_losses.log(self.rec)
        while self.lines and now - self.lines[0][0] > self.vibit_ttl:
            self.lines.popleft()
        if not fresh and not self.lines and self._lines_shown == 0:
            return
        self._at()
        seg = np.array([[p0, p1] for _, _, _, p0, p1 in self.lines], np.float32).reshape(-1, 2, 2)
        alphas = [1.0 - (now - t) / self.vibit_ttl for t, *_ in self.lines]
        rl.log_transmissions(self.rec, seg, sender_ids=[s for _, s, *_ in self.lines], alphas=alphas)
        self._lines_shown = len(self.lines)

    def _log_clock(self, rid: int, st: RobotStatus) -> None:
        self._at(st.steps)
        name = rl.robot_entity(rid)
        rl.log_scalar(self.rec, f"clocks/steps/{name}", st.steps)
        rl.log_scalar(self.rec, f"clocks/rate/{name}", st.clock_rate)
        if rid not in self._styled:
            self._styled.add(rid)
            col = tuple(int(v) for v in rl.colors_of([rid])[0])
            for sub in ("steps", "rate"):
                rl.set_series_style(self.rec, f"clocks/{sub}/{name}", f"r{rid}", col)

    def report(self) -> str:
        """One line: what was logged, what was skipped to keep up, the bridge's CPU time."""
        import resource

        cpu = resource.getrusage(resource.RUSAGE_SELF)
        skipped = ", ".join(f"{k} {v}" for k, v in self.inbox.dropped.items() if v) or "nothing"
        return (f"viewer: logged {self.poses_logged} pose updates, {sum(self.maps_logged.values())} maps, "
                f"{self.events_received} aggregation events up to sim time {self.sim_time:.1f} s; "
                f"skipped {skipped}; " + (f"dropped {self.bad_payloads} undecodable payloads; " if self.bad_payloads else "")
                + (f"dropped {self.forged_payloads} payloads naming another robot than their key's; "
                   if self.forged_payloads else "")
                + f"cpu {cpu.ru_utime + cpu.ru_stime:.1f} s")

    def totals(self) -> dict[str, float]:
        """Counters summed over the latest status of every robot."""
        out: dict[str, float] = collections.defaultdict(float)
        for st in self.status.values():
            for k, v in st.counters.items():
                out[k] += v
        return dict(out)

    def _log_rates(self) -> None:
        if not self.status:
            return
        tot = self.totals()
        self._at()
        for cause in DROP_CAUSES:
            rl.log_scalar(self.rec, f"{STATS_DROPS}/{cause}", tot.get(f"dropped_{cause}", 0))
        if self._rate_base is not None:
            t0, base = self._rate_base
            dt = self.sim_time - t0
            if dt > 0:
                for key, name in (("aggregations", "aggregations_per_s"), ("bytes_sent", "bytes_sent_per_s"),
                                  ("bytes_aggregated", "bytes_aggregated_per_s"),
                                  ("disseminations", "disseminations_per_s")):
                    rl.log_scalar(self.rec, f"{STATS_RATES}/{name}", max(0.0, tot.get(key, 0) - base.get(key, 0)) / dt)
        if self._rate_base is None or self.sim_time > self._rate_base[0]:
            self._rate_base = (self.sim_time, tot)


def _flush(rec, timeout: float, log) -> None:
    try:
        rec.flush(timeout_sec=timeout)
    except Exception as e:  # noqa: BLE001 - e.g. a spawned/remote viewer that went away
        log(f"viewer: could not flush the recording: {e}")


# -- running it ------------------------------------------------------------------------------

def zenoh_session(connect=(), mode: str = "client", listen=(), cfg_file=None, auth=None):
    """``auth``: the viewer's zenoh credential file (a secure run's RUN_DIR/auth/viewer.json)."""
    from pherocom.transport.node import open_session

    return open_session(mode, connect, listen, cfg_file, str(auth) if auth else None)


def fetch_run_config(session, run: str, timeout: float = 10.0) -> dict:
    """The run's configuration from the launcher's ``pherocom/<run>/config`` queryable."""
    from pherocom.transport.node import fetch_config

    return fetch_config(session, run, timeout)


def bridge_from_config(session, cfg: dict, rec, **kw) -> Bridge:
    from pherocom.world.specs import SwarmSpec

    spec = SwarmSpec.from_json(cfg)
    m = spec.scenario.gridmap
    kw.setdefault("map_hz", spec.emulation.map_hz or 1.0)  # robots that never publish maps: look once a second
    return Bridge(session, spec.run, rec, m.free, m.rooms, cell_size=spec.emulation.cell_size,
                  name=f"swarm {spec.run} ({m.name}, {len(spec.scenario.starts or ())} robots)", **kw)


def run_viewer(spec: str, run: str, *, connect=(), mode: str = "client", cfg_file=None, config: dict | None = None,
               duration: float | None = None, linger: bool | None = None, web_port: int | None = None,
               grpc_port: int | None = None, open_browser: bool = False, config_timeout: float = 15.0,
               pose_hz: float = 20.0, map_hz: float | None = None, out=print,
               stop_event: threading.Event | None = None, ready_file: str | Path | None = None, auth=None) -> int:
    """Attach to run ``run`` and log it to ``spec`` until the world stops (or ``duration``, Ctrl-C, SIGTERM).

    ``linger`` (default: True for ``web``) keeps serving the web viewer after
    the run ended, until Ctrl-C. Returns an exit status.
    """
    kind, _ = rl.parse_viewer_spec(spec)
    linger = (kind == "web") if linger is None else linger
    from pherocom.transport.zconf import zenoh_message

    try:
        session = zenoh_session(connect, mode, (), cfg_file, auth)
    except ValueError:  # a bad endpoint or config file: the caller's usage error
        raise
    except Exception as e:  # noqa: BLE001 - zenoh.ZError: nobody listens there
        raise ViewerError(f"cannot reach the swarm at {', '.join(connect) or '(no --connect)'}: "
                          f"{zenoh_message(e)}") from None
    stop = stop_event or threading.Event()
    bridge = None
    try:
        try:
            cfg = config or fetch_run_config(session, run, config_timeout)
        except ValueError as e:
            raise ViewerError(str(e)) from None
        n = len(cfg.get("starts") or [])
        rec, address = rl.open_recording(spec, n_robots=max(n, 1), timeline="sim_time", live=True,
                                         web_port=web_port, grpc_port=grpc_port, open_browser=open_browser)
        kw = {"pose_hz": pose_hz}
        if map_hz is not None:
            kw["map_hz"] = map_hz
        bridge = bridge_from_config(session, cfg, rec, **kw).start()
        if kind == "web":
            out(f"rerun web viewer: {address}")
        elif address:
            out(f"rerun {kind}: {address}")
        if ready_file:
            Path(ready_file).write_text(str(address or ""))

        def _term(*_a):
            stop.set()

        old = None
        if threading.current_thread() is threading.main_thread():
            old = signal.signal(signal.SIGTERM, _term)
        _follow(bridge, stop, run, connect, duration, max(10.0, float(config_timeout)))
        bridge.stop()
        out(bridge.report())
        bridge = None
        if linger and not stop.is_set() and kind == "web":
            out(f"run {run} ended; the web viewer is still served at {address} (Ctrl-C to quit)")
            _wait_for(stop)
        if old is not None:
            signal.signal(signal.SIGTERM, old)
        _flush(rec, 10.0, out)
        rec.disconnect()
        return 0
    finally:
        if bridge is not None:
            bridge.stop()
        try:
            session.close()
        except Exception:  # noqa: BLE001
            pass


def _follow(bridge: Bridge, stop: threading.Event, run: str, connect, duration: float | None,
            silent_after: float) -> None:
    """Until the world stops, ``duration`` passes or ``stop`` is set; a world that never spoke in
    ``silent_after`` seconds is a run that is not there."""
    t0 = time.monotonic()
    try:
        while not stop.is_set():
            if duration is not None and time.monotonic() - t0 >= duration:
                break
            if bridge.world_state is None and bridge.poses_logged == 0 and time.monotonic() - t0 > silent_after:
                raise ViewerError(f"run {run} is not running at {', '.join(connect)}: no word from its world "
                                  f"in {silent_after:g} s")
            if bridge.world_state == "stopped":
                time.sleep(0.3)  # last maps and statuses
                break
            stop.wait(0.2)
    except KeyboardInterrupt:
        stop.set()


def _wait_for(stop: threading.Event) -> None:
    try:
        while not stop.is_set():
            stop.wait(0.5)
    except KeyboardInterrupt:
        pass


def viewer_command(spec: str, run: str, connect, *, config: str | Path | None = None, python: str | None = None,
                   extra=()) -> list[str]:
    """The command line of a bridge process (``python -m pherocom.tools.viewer ...``)."""
    cmd = [python or sys.executable, "-m", "pherocom.tools.viewer", "--run", run, "--viewer", spec,
           "--parent-pid", str(os.getpid())]
    if config:
        cmd += ["--config", str(config)]
    for ep in connect:
        cmd += ["--connect", ep]
    return cmd + list(extra)


def start_viewer_process(spec: str, run: str, connect, *, config: str | Path | None = None,
                         log_path: str | Path | None = None, extra=(), env=None,
                         ready_timeout: float = 30.0) -> subprocess.Popen:
    """Start a bridge as a child process (for ``pherocom swarm --viewer``); stop it with :func:`stop_viewer_process`.

    Returns once the bridge is subscribed (so a recording has the run from its
    start), it exited, or ``ready_timeout`` passed. Its output (where ``web``
    prints the address) goes to our stderr, or to ``log_path`` if given.
    """
    import tempfile

    rl.parse_viewer_spec(spec)  # fail early on a bad spec
    ready = Path(tempfile.mkdtemp(prefix="pherocom-viewer-")) / "ready"
    err = open(log_path, "ab") if log_path else None
    try:
        p = subprocess.Popen(viewer_command(spec, run, connect, config=config,
                                            extra=["--ready-file", str(ready), *extra]),
                             stdin=subprocess.DEVNULL, stdout=err if err is not None else sys.stderr,
                             stderr=err if err is not None else sys.stderr, env=env, start_new_session=True)
    finally:
        if err is not None:
            err.close()
    deadline = time.monotonic() + ready_timeout
    while not ready.exists() and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    try:
        ready.unlink(missing_ok=True)
        ready.parent.rmdir()
    except OSError:
        pass
    return p


def stop_viewer_process(p: subprocess.Popen | None, timeout: float = 10.0) -> int | None:
    """SIGTERM the bridge (it flushes its recording), then wait; kill it if it hangs."""
    if p is None:
        return None
    if p.poll() is None:
        try:
            p.send_signal(signal.SIGTERM)
            return p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            return p.wait(2)
    return p.returncode


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m pherocom.tools.viewer", description="Zenoh -> rerun bridge of a swarm run")
    add_view_args(p)
    p.add_argument("--parent-pid", type=int, default=None, help="stop when this process is gone")
    p.add_argument("--ready-file", default=None, help="write this file once subscribed")
    args = p.parse_args(argv)
    stop = threading.Event()
    out = None
    if args.parent_pid:
        out = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731 - the swarm's stdout may be JSON
        from pherocom.transport import node

        node.set_parent_death_signal()
        node.watch_parent(args.parent_pid, stop.set)
        if args.linger is None:
            args.linger = False  # started by the swarm: end with it
    try:
        code = cmd_from_args(args, stop, out)
    except ViewerError as e:
        print(f"pherocom view: error: {e}", file=sys.stderr)
        code = 1
    except ValueError as e:  # rl.ViewerSpecError among them
        print(f"pherocom view: error: {e}", file=sys.stderr)
        code = 2
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)  # zenoh's threads must not hold up interpreter shutdown


def add_view_args(p) -> None:
    p.add_argument("--run", default=None, help="run id of the swarm (pherocom swarm prints it)")
    p.add_argument("--viewer", default="web", metavar="SPEC",
                   help="spawn | web | rrd:PATH | grpc:URL (default: web)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="the swarm's zenoh endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--mode", choices=("client", "peer"), default="client", help="zenoh mode (default: client)")
    p.add_argument("--cfg", default=None, metavar="FILE", help="zenoh JSON5 config file")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S wall seconds")
    p.add_argument("--linger", action=argparse_bool(), default=None,
                   help="keep serving the web viewer after the run ends (default: on for web)")
    p.add_argument("--web-port", type=int, default=None, help="web viewer HTTP port (default 9090)")
    p.add_argument("--grpc-port", type=int, default=None, help="rerun gRPC port for web (default 9876)")
    p.add_argument("--open-browser", action="store_true", help="open the web viewer in a browser")
    p.add_argument("--pose-hz", type=float, default=20.0, help="most robot updates per second (default 20)")
    p.add_argument("--map-hz", type=float, default=None, help="most pheromone maps per robot per second (default 1)")
    p.add_argument("--config-timeout", type=float, default=15.0, help="seconds to wait for the run's launcher")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="the run's config.json (default: ask the launcher over zenoh)")
    p.add_argument("--auth", default=None, metavar="FILE",
                   help="the viewer's zenoh credential (default: RUN_DIR/auth/viewer.json beside --config)")


def argparse_bool():
    import argparse

    return argparse.BooleanOptionalAction


def cmd_from_args(args, stop: threading.Event | None = None, out=None) -> int:
    """Run the bridge for parsed ``add_view_args`` arguments."""
    config = None
    if getattr(args, "config", None):
        from pherocom.transport import node

        config = node.load_config(args.config)
    run = args.run or (config or {}).get("run")
    if not run:
        raise ValueError("need --run RUN (pherocom swarm prints it) or --config RUN_DIR/config.json")
    from pherocom.transport import node

    node.name_process(f"pherocom view (run {run})")
    return run_viewer(args.viewer, run, connect=args.connect or (config or {}).get("connect") or [],
                      mode=args.mode, cfg_file=args.cfg, config=config,
                      duration=args.duration, linger=args.linger, web_port=args.web_port, grpc_port=args.grpc_port,
                      open_browser=args.open_browser, config_timeout=args.config_timeout, pose_hz=args.pose_hz,
                      map_hz=args.map_hz, out=out or (lambda s: print(s, flush=True)), stop_event=stop,
                      ready_file=getattr(args, "ready_file", None), auth=_viewer_auth(args, config))


def _viewer_auth(args, config: dict | None) -> str | None:
    """The viewer's credential: --auth, else the run's (a secure run's config names its auth folder)."""
    if getattr(args, "auth", None):
        return args.auth
    d = (config or {}).get("zenoh_auth_dir")
    if not d:
        return None
    from pherocom.transport.credentials import user_path

    return str(user_path(d, "viewer"))


if __name__ == "__main__":
    main()
