"""Logging PheroCom runs to rerun (rerun-sdk 0.41): pure functions from arrays to a recording.

One entity layout serves the mass engine (``pherocom mass --viewer rrd:PATH``)
and the live swarm bridge (``tools.viewer``). Positions are in cell units, in
image-pixel coordinates: the cell (x, y) covers [x, x+1] x [y, y+1], so a robot
on it is drawn at (x + 0.5, y + 0.5) and lines up with the map image.

=============================  =====================================================
entity                         what
=============================  =====================================================
``world/map``                  room labels (SegmentationImage; 0 wall, n+1 doorway), static
``world/map/labels``           room names at room centres, static
``world/walls``                walls only (transparent elsewhere), static; overlays the
                               pheromone views
``world/robots``               all robots: one batched Points2D, colour and label per robot
``world/robots/heading``       one arrow per robot (its heading)
``world/trails``               one LineStrip2D per robot (its recent path)
``world/vibit``                accepted ViBIT transmissions: a line sender -> receiver
``pheromone/rNN``              robot NN's pheromone map psi (DepthImage, colormap, psi 0..1)
``cellsteps``                  robot-steps per cell (DepthImage, colormap)
``stats/task_points``          cumulative task-points (Scalars)
``stats/rates/*``              aggregations/s, disseminations/s, bytes/s sent and aggregated
``stats/drops/<cause>``        messages dropped so far: loss, range, stale, superseded, ...
``stats/world/*``              the world's effective speed-up and lag
``clocks/steps/rNN``           robot NN's own step counter against world time
``clocks/rate/rNN``            robot NN's clock rate (its clock runs that much fast or slow)
``summary``                    a markdown summary of the run (mass runs), static
=============================  =====================================================

Timelines: ``step`` (mass engine's global step), ``sim_time`` (the swarm
world's simulated time, a duration) and ``robot_step`` (on robot entities:
that robot's own step counter).

>>> parse_viewer_spec("rrd:/tmp/x.rrd"), parse_viewer_spec("web"), parse_viewer_spec("grpc:rerun+http://h:9876/proxy")
(('rrd', '/tmp/x.rrd'), ('web', None), ('grpc', 'rerun+http://h:9876/proxy'))
>>> robot_entity(3), pheromone_entity(12)
('r03', 'pheromone/r12')
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from urllib.parse import quote, urlsplit

import numpy as np

from pherocom.agent.errors import UsageError

from .plots import colors_of

APP_ID = "pherocom"

MAP = "world/map"
MAP_LABELS = "world/map/labels"
WALLS = "world/walls"
ROBOTS = "world/robots"
HEADINGS = "world/robots/heading"
TRAILS = "world/trails"
VIBIT = "world/vibit"
RADIO_LOST = "world/radio_lost"  # frames the radio model lost: lines, and the walls they crossed below
RADIO_LOST_WALLS = "world/radio_lost/walls"  # its own entity: the viewer's toggle for the crossed walls
CELLSTEPS = "cellsteps"
TASK_POINTS = "stats/task_points"
SUMMARY = "summary"

WALL_COLOR = (64, 64, 72)
DOOR_COLOR = (236, 236, 236)
ROBOT_RADIUS = 0.38  # cells

# draw orders (higher is on top)
_Z_MAP, _Z_PHERO, _Z_WALLS, _Z_TRAILS, _Z_VIBIT, _Z_ROBOTS, _Z_HEADING = -30.0, -20.0, -10.0, 10.0, 20.0, 30.0, 31.0


def robot_entity(k: int) -> str:
    return f"r{int(k):02d}"


def pheromone_entity(k: int) -> str:
    return f"pheromone/{robot_entity(k)}"


class ViewerSpecError(UsageError):
    """A --viewer value that cannot be used: a usage error (one line, exit status 2)."""


def parse_viewer_spec(spec: str) -> tuple[str, str | None]:
    """``spawn`` | ``web`` | ``rrd:PATH`` | ``grpc:URL`` -> (kind, argument)."""
    s = str(spec).strip()
    if s in ("spawn", "web"):
        return s, None
    for kind in ("rrd", "grpc"):
        if s.startswith(kind + ":"):
            arg = s[len(kind) + 1:]
            if not arg:
                raise ViewerSpecError(f"--viewer {kind}: needs a {'path' if kind == 'rrd' else 'URL'} after '{kind}:'")
            if kind == "grpc" and not arg.startswith(("rerun://", "rerun+http://", "rerun+https://")):
                # accept host:port as a shorthand
                arg = f"rerun+http://{arg}/proxy"
            return kind, arg
    raise ViewerSpecError(f"--viewer {spec!r}: use spawn, web, rrd:PATH or grpc:URL")


def check_usable(spec: str) -> None:
    """Fail early, before any run, on a spec this machine cannot serve: ``spawn`` without a display,
    an ``rrd:`` path that cannot be written, a ``grpc:`` URL without a valid port."""
    import os
    import sys

    kind, arg = parse_viewer_spec(spec)
    if kind == "spawn" and sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ViewerSpecError("--viewer spawn opens the native rerun viewer, which needs a display (DISPLAY is "
                              "not set): use --viewer web and open the printed address, or rrd:PATH")
    if kind == "rrd":
        from .paths import check_writable_file

        check_writable_file(arg, f"--viewer rrd:{arg}")
    if kind == "grpc":
        try:
            port = urlsplit(arg).port  # None: the URL's default
        except ValueError:
            port = -1
        if port is not None and not 0 < port < 65536:
            raise ViewerSpecError(f"--viewer grpc:{arg}: the port must be in 1..65535")


def _rr():
    import rerun as rr

    return rr


# -- recordings and sinks --------------------------------------------------------

def blueprint(n_robots: int, *, timeline: str = "sim_time", live: bool = True):
    """The default layout: the world on the left, series below it, one view per robot's map on the right."""
    rrb = _rr().blueprint
    world = rrb.Spatial2DView(origin="/", contents=["/world/**"], name="world")
    series = [rrb.TimeSeriesView(origin="/stats/task_points", name="task-points")]
    if live:
        series += [
            rrb.TimeSeriesView(origin="/stats/rates", name="aggregations/s, bytes/s"),
            rrb.TimeSeriesView(origin="/stats/drops", name="drops by cause"),
            rrb.TimeSeriesView(origin="/clocks", name="robot step counters (own clocks)"),
        ]
    maps = [
        rrb.Spatial2DView(origin="/", contents=[f"/{pheromone_entity(k)}", f"/{WALLS}", f"/{ROBOTS}/**"],
                          name=f"robot {k} pheromone")
        for k in range(n_robots)
    ]
    maps.append(rrb.Spatial2DView(origin="/", contents=[f"/{CELLSTEPS}", f"/{WALLS}"], name="cellsteps"))
    cols = max(1, math.ceil(math.sqrt(len(maps))))
    left = rrb.Vertical(world, rrb.Tabs(*series) if len(series) > 1 else series[0], row_shares=[3, 2])
    right = rrb.Grid(*maps, grid_columns=cols)
    # the side panels start collapsed so the views get the room; the time panel stays
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[3, 2]),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(timeline=timeline, state="expanded"))


def open_recording(target, *, n_robots: int = 0, timeline: str = "sim_time", live: bool = True,
                   application_id: str = APP_ID, recording_id: str | None = None,
                   web_port: int | None = None, grpc_port: int | None = None, open_browser: bool = False,
                   spawn_port: int = 9876):
    """A recording stream connected to ``target``; returns ``(rec, address)``.

    ``target`` is a RecordingStream (used as is), a path (saved as .rrd) or a
    viewer spec (see :func:`parse_viewer_spec`). ``address`` is what a user
    opens: the web viewer's URL for ``web``, the gRPC URL for ``grpc``, the
    file for ``rrd``.
    """
    rr = _rr()
    if isinstance(target, rr.RecordingStream):
        return target, None
    if isinstance(target, Path):
        kind, arg = "rrd", str(target)
    else:
        try:
            kind, arg = parse_viewer_spec(str(target))
        except ViewerSpecError:
            if "/" in str(target) or str(target).endswith(".rrd"):
                kind, arg = "rrd", str(target)
            else:
                raise
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    bp = blueprint(n_robots, timeline=timeline, live=live) if n_robots else None
    address = None
    if kind == "rrd":
        Path(arg).parent.mkdir(parents=True, exist_ok=True)
        rec.save(arg, default_blueprint=bp)
        address = arg
    elif kind == "grpc":
        rec.connect_grpc(arg, default_blueprint=bp)
        address = arg
    elif kind == "spawn":
        check_usable("spawn")
        rr.spawn(port=spawn_port, connect=True, default_blueprint=bp, recording=rec, executable_path=_rerun_exe())
        address = f"rerun+http://127.0.0.1:{spawn_port}/proxy"
    elif kind == "web":
        gp = _port_or_free(grpc_port or 9876, fixed=grpc_port is not None)
        wp = _port_or_free(web_port or 9090, fixed=web_port is not None)
        grpc_url = rec.serve_grpc(grpc_port=gp, default_blueprint=bp)
        rr.serve_web_viewer(web_port=wp, open_browser=open_browser, connect_to=grpc_url)
        address = web_viewer_address(wp, grpc_url)
    return rec, address


def _rerun_exe() -> str | None:
    """The ``rerun`` viewer next to this Python (a venv need not be on PATH), else PATH's."""
    import shutil
    import sys

    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.exists() else shutil.which("rerun")


def _port_or_free(port: int, *, fixed: bool = False) -> int:
    """``port`` if nothing listens on it, else (unless ``fixed``) a free one."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("0.0.0.0", int(port)))
            return int(port)
        except OSError:
            if fixed:
                raise ViewerSpecError(f"port {port} is in use") from None
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("0.0.0.0", 0))
        return int(s.getsockname()[1])


def web_viewer_address(web_port: int, grpc_url: str, host: str = "127.0.0.1") -> str:
    """The URL a browser opens: the hosted web viewer told which gRPC stream to show."""
    return f"http://{host}:{int(web_port)}/?url={quote(grpc_url, safe='')}"


# -- static map ---------------------------------------------------------------------

def _room_colors(n: int) -> list[tuple[int, int, int]]:
    import colorsys

    out = []
    for k in range(n):
        h = (k * 0.618033988749895 + 0.1) % 1.0
        out.append(tuple(int(255 * c) for c in colorsys.hsv_to_rgb(h, 0.18, 0.97)))
    return out


def map_labels(free: np.ndarray, rooms: np.ndarray | None) -> np.ndarray:
    """uint16 label image: 0 wall, 1..n rooms, n+1 doorway (free but in no room)."""
    free = np.asarray(free, bool)
    rooms = np.zeros(free.shape, np.int32) if rooms is None else np.asarray(rooms, np.int32)
    n = int(rooms.max())
    lab = rooms.astype(np.uint16)
    lab[free & (rooms == 0)] = n + 1
    lab[~free] = 0
    return lab


def log_map(rec, free, rooms=None, *, name: str | None = None) -> None:
    """The map's walls and rooms (static): labels image, room names, walls overlay."""
    rr = _rr()
    free = np.asarray(free, bool)
    lab = map_labels(free, rooms)
    n = int(np.asarray(rooms).max()) if rooms is not None else 0
    classes = [rr.ClassDescription(info=rr.AnnotationInfo(id=0, label="wall", color=WALL_COLOR))]
    for k, c in enumerate(_room_colors(n), start=1):
        classes.append(rr.ClassDescription(info=rr.AnnotationInfo(id=k, label=f"room {k}", color=c)))
    classes.append(rr.ClassDescription(info=rr.AnnotationInfo(id=n + 1, label="doorway", color=DOOR_COLOR)))
    rec.log(MAP, rr.AnnotationContext(classes), static=True)
    rec.log(MAP, rr.SegmentationImage(lab, opacity=1.0, draw_order=_Z_MAP), static=True)
    if n:
        r = np.asarray(rooms)
        centres, labels = [], []
        for k in range(1, n + 1):
            ys, xs = np.nonzero(r == k)
            centres.append((xs.mean() + 0.5, ys.mean() + 0.5))
            labels.append(f"room {k}")
        rec.log(MAP_LABELS, rr.Points2D(centres, radii=0.05, labels=labels, colors=(120, 120, 130),
                                        show_labels=True, draw_order=_Z_MAP + 1), static=True)
    walls = (~free).astype(np.uint8)
    rec.log(WALLS, rr.AnnotationContext([
        rr.ClassDescription(info=rr.AnnotationInfo(id=0, label="free", color=(0, 0, 0, 0))),
        rr.ClassDescription(info=rr.AnnotationInfo(id=1, label="wall", color=WALL_COLOR + (255,))),
    ]), static=True)
    rec.log(WALLS, rr.SegmentationImage(walls, opacity=1.0, draw_order=_Z_WALLS), static=True)
    if name:
        h, w = free.shape
        rec.log(SUMMARY, rr.TextDocument(f"# {name}\n\n{h} x {w} cells, {n} rooms", media_type="text/markdown"), static=True)


def log_robot_style(rec, n: int, ids: Sequence[int] | None = None) -> None:
    """Colours, radii and labels of the batched robots entity (static)."""
    rr = _rr()
    ids = list(range(n)) if ids is None else [int(i) for i in ids]
    cols = colors_of(ids)
    rec.log(ROBOTS, rr.Points2D.from_fields(colors=cols, radii=ROBOT_RADIUS, labels=[f"r{i}" for i in ids],
                                            show_labels=True, draw_order=_Z_ROBOTS), static=True)
    rec.log(HEADINGS, rr.Arrows2D.from_fields(colors=cols, radii=0.06, draw_order=_Z_HEADING), static=True)
    rec.log(TRAILS, rr.LineStrips2D.from_fields(colors=cols, radii=0.06, draw_order=_Z_TRAILS), static=True)


# -- per-frame logging ----------------------------------------------------------------

def log_robots(rec, xy, *, ids: Sequence[int] | None = None, headings=None, heading_len: float = 0.7) -> None:
    """All robots as one batched Points2D at ``xy`` (N, 2) in cell units (x, y), with arrows.

    ``headings``: (N,) angles in radians (image coordinates: y down) or (N, 2)
    direction vectors (dx, dy). Colours and labels follow ``ids`` (default 0..N-1).
    """
    rr = _rr()
    xy = np.asarray(xy, np.float32).reshape(-1, 2)
    ids = list(range(len(xy))) if ids is None else [int(i) for i in ids]
    cols = colors_of(ids)
    rec.log(ROBOTS, rr.Points2D(xy, colors=cols, radii=ROBOT_RADIUS, labels=[f"r{i}" for i in ids],
                                show_labels=True, draw_order=_Z_ROBOTS))
    if headings is not None:
        v = heading_vectors(headings, heading_len)
        rec.log(HEADINGS, rr.Arrows2D(origins=xy, vectors=v, colors=cols, radii=0.06, draw_order=_Z_HEADING))


def heading_vectors(headings, length: float = 0.7) -> np.ndarray:
    h = np.asarray(headings, np.float32)
    if h.ndim == 1:
        v = np.stack([np.cos(h), np.sin(h)], axis=1)
    else:
        v = h.reshape(-1, 2).astype(np.float32)
        norm = np.linalg.norm(v, axis=1, keepdims=True)
        v = np.where(norm > 0, v / np.maximum(norm, 1e-9), 0.0)
    return (v * length).astype(np.float32)


def log_trails(rec, strips: Sequence[np.ndarray], *, ids: Sequence[int] | None = None) -> None:
    """One line strip per robot (each (L, 2) in cell units)."""
    rr = _rr()
    ids = list(range(len(strips))) if ids is None else list(ids)
    rec.log(TRAILS, rr.LineStrips2D([np.asarray(s, np.float32).reshape(-1, 2) for s in strips],
                                    colors=colors_of(ids), radii=0.06, draw_order=_Z_TRAILS))


def log_pheromone(rec, k: int, psi, *, static: bool = False, colormap: str = "viridis") -> None:
    """Robot k's pheromone map (H, W) as a colormapped image of psi in [0, 1].

    Sent as uint16 (psi * 65535, ``meter`` = 65535 so hovering shows psi):
    half the bytes of float32, and finer than the wire's quantisation.
    """
    rr = _rr()
    q = np.rint(np.clip(np.asarray(psi, np.float64), 0.0, 1.0) * 65535.0).astype(np.uint16)
    rec.log(pheromone_entity(k), rr.DepthImage(q, meter=65535.0, colormap=colormap, depth_range=(0.0, 65535.0),
                                               draw_order=_Z_PHERO), static=static)


def log_cellsteps(rec, cellsteps, *, static: bool = False) -> None:
    rr = _rr()
    c = np.asarray(cellsteps, np.float32)
    rec.log(CELLSTEPS, rr.DepthImage(c, colormap="viridis", depth_range=(0.0, max(1.0, float(c.max()))),
                                     draw_order=_Z_PHERO), static=static)


def log_transmissions(rec, segments, *, sender_ids: Sequence[int] = (), alphas=None) -> None:
    """Accepted ViBIT transmissions as lines sender -> receiver ((M, 2, 2) in cell units).

    Coloured by sender, faded by ``alphas`` (0..1, e.g. by age). An empty batch
    clears the lines (they are short-lived).
    """
    rr = _rr()
    seg = np.asarray(segments, np.float32).reshape(-1, 2, 2)
    cols = colors_of(sender_ids).astype(np.float32)
    if len(seg):
        a = np.ones(len(seg), np.float32) if alphas is None else np.clip(np.asarray(alphas, np.float32), 0.05, 1.0)
        rgba = np.concatenate([cols, (255 * a)[:, None]], axis=1).astype(np.uint8)
    else:
        rgba = np.zeros((0, 4), np.uint8)
    rec.log(VIBIT, rr.LineStrips2D(list(seg), colors=rgba, radii=0.08, draw_order=_Z_VIBIT))


def log_radio_losses(rec, segments, walls) -> None:
    """Frames the radio model lost ((M, 2, 2) sender -> receiver lines in cell units, red) and the
    wall cells those lines crossed ((K, 2) cells (x, y), outlined). Empty batches clear both."""
    rr = _rr()
    seg = np.asarray(segments, np.float32).reshape(-1, 2, 2)
    rec.log(RADIO_LOST, rr.LineStrips2D(list(seg), colors=(230, 60, 60, 200), radii=0.05, draw_order=_Z_VIBIT))
    cells = np.asarray(walls, np.float32).reshape(-1, 2)
    rec.log(RADIO_LOST_WALLS, rr.Boxes2D(mins=cells, sizes=np.ones_like(cells), colors=(230, 60, 60),
                                          radii=0.04, draw_order=_Z_VIBIT))


def log_scalar(rec, path: str, value: float) -> None:
    rec.log(path, _rr().Scalars(float(value)))


def set_series_style(rec, path: str, name: str, color=None) -> None:
    rr = _rr()
    rec.log(path, rr.SeriesLines(names=name, colors=color, widths=1.5) if color is not None
            else rr.SeriesLines(names=name, widths=1.5), static=True)


# -- a whole mass run ---------------------------------------------------------------------

def log_mass_run(result, gridmap, target, *, trail_len: int = 40, max_trail_points: int = 3_000_000,
                 cellsteps_frames: int = 100) -> str | None:
    """Log one lockstep run (``world.mass.RunResult``) to ``target`` (rrd path, spec or recording).

    Static: the map, every robot's final pheromone map, a summary. On the
    ``step`` timeline: robots (when the run recorded trails) with headings and
    their last ``trail_len`` cells, cumulative cellsteps, and task-points.
    Returns the address (the rrd path) or None for a given recording.
    """
    rr = _rr()
    n = int(result.heatmaps.shape[0]) if result.trails is None else int(result.trails.shape[1])
    if isinstance(target, str) and not target.startswith(("rrd:", "grpc:", "spawn", "web")):
        target = Path(target)
    given = isinstance(target, rr.RecordingStream)
    rec, address = open_recording(target, n_robots=n, timeline="step", live=False)
    if given:
        rec.send_blueprint(blueprint(n, timeline="step", live=False), make_active=False, make_default=True)
    log_mass_into(rec, result, gridmap, trail_len=trail_len, max_trail_points=max_trail_points,
                  cellsteps_frames=cellsteps_frames)
    if not given:
        rec.flush()
        rec.disconnect()
    return address


def log_mass_into(rec, result, gridmap, *, trail_len: int = 40, max_trail_points: int = 3_000_000,
                  cellsteps_frames: int = 100) -> None:
    """The body of :func:`log_mass_run` on an open recording (not flushed nor closed)."""
    rr = _rr()
    n = int(result.heatmaps.shape[0]) if result.trails is None else int(result.trails.shape[1])
    rec.send_recording_name(f"mass {gridmap.name} seed {result.seed}")
    log_map(rec, gridmap.free, gridmap.rooms)
    log_robot_style(rec, n)
    iaca = result.heatmaps.shape[0] == 1 and n > 1
    for k, hm in enumerate(result.heatmaps):
        log_pheromone(rec, k, hm, static=True)
    steps = int(result.cellsteps.sum() // max(1, n))
    tp = np.asarray(result.tp_steps, np.int64)
    times = np.concatenate([[0], tp, [steps]])
    vals = np.concatenate([[0], np.arange(1, tp.size + 1), [tp.size]]).astype(np.float64)
    set_series_style(rec, TASK_POINTS, "task-points", (31, 119, 180))
    rec.send_columns(TASK_POINTS, indexes=[rr.TimeColumn("step", sequence=times)],
                     columns=rr.Scalars.columns(scalars=vals))
    lines = [f"# mass run: {gridmap.name}, seed {result.seed}", "",
             f"- robots: {n}{' (IACA-DI: one shared map)' if iaca else ''}", f"- steps: {steps}",
             f"- task-points: {result.task_points}", f"- accepted aggregations: {int(result.aggregations.sum())}",
             f"- cells received: {int(result.cells_received.sum())}",
             "- pheromone maps are the final ones (static); robots move on the `step` timeline"
             + ("" if result.trails is not None else " (this run recorded no trails)")]
    rec.log(SUMMARY, rr.TextDocument("\n".join(lines), media_type="text/markdown"), static=True)

    if result.trails is None:
        log_cellsteps(rec, result.cellsteps, static=True)
    else:
        tr = np.asarray(result.trails)
        t_len = tr.shape[0]
        xy = tr.astype(np.float32) + 0.5  # (T, N, 2) cell centres (x, y)
        step_idx = np.arange(1, t_len + 1)
        rec.send_columns(ROBOTS, indexes=[rr.TimeColumn("step", sequence=step_idx)],
                         columns=rr.Points2D.columns(positions=xy.reshape(-1, 2)).partition([n] * t_len))
        # headings: direction of the last move (initially up-left), as the model keeps it
        d = np.diff(xy, axis=0, prepend=xy[:1])
        moved = np.any(d != 0, axis=2)
        head = np.empty_like(d)
        last = np.tile(np.array([-1.0, -1.0], np.float32), (n, 1))
        for t in range(t_len):  # forward-fill the last nonzero move
            last = np.where(moved[t][:, None], d[t], last)
            head[t] = last
        vec = heading_vectors(head.reshape(-1, 2))
        rec.send_columns(HEADINGS, indexes=[rr.TimeColumn("step", sequence=step_idx)],
                         columns=rr.Arrows2D.columns(origins=xy.reshape(-1, 2), vectors=vec).partition([n] * t_len))
        # recent trails, on every `stride`-th step so the recording stays bounded
        L = max(2, int(trail_len))
        stride = max(1, math.ceil(t_len * n * L / max_trail_points))
        frames = np.arange(0, t_len, stride)
        strips = [xy[max(0, t - L + 1): t + 1, k] for t in frames for k in range(n)]
        rec.send_columns(TRAILS, indexes=[rr.TimeColumn("step", sequence=frames + 1)],
                         columns=rr.LineStrips2D.columns(strips=strips).partition([n] * len(frames)))
        # cumulative cellsteps
        h, w = result.cellsteps.shape
        flat = (tr[..., 1].astype(np.int64) * w + tr[..., 0]).reshape(t_len, n)
        marks = np.unique(np.linspace(0, t_len, min(cellsteps_frames, t_len) + 1).astype(np.int64)[1:])
        acc = np.zeros(h * w, np.int64)
        prev = 0
        for m in marks:
            np.add.at(acc, flat[prev:m].ravel(), 1)
            prev = m
            rec.set_time("step", sequence=int(m))
            log_cellsteps(rec, acc.reshape(h, w))
        rec.reset_time()
