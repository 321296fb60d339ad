"""Crash recovery of the world server: its checkpoint of the ground truth and the replay of its
journal (the files are world/rundir.py's; the world server's module doc says what they hold).
Functions of a WorldServer, kept apart so the server itself stays about serving the run."""

from __future__ import annotations

import math
import time

import numpy as np

from pherocom.agent.cell import Cell
from pherocom.transport.protocol import BLOCKED

from . import rundir
from .physics import World


def checkpoint(server) -> None:
    """Write the checkpoint (atomically), then empty the journal: it holds nothing the checkpoint lacks."""
    if server.journal is None:
        return
    t = time.perf_counter()
    w = server.world
    tmeta, arrays = server.truth.state()
    meta = {"version": 1, "written": time.time(), "sim_time": server.sim_time, "physics_steps": server.physics_steps,
            "running": server.running, "wall_start": server._wall_start, "lag_dropped": server.lag_dropped,
            "physics_seconds": server.physics_seconds, "pose_seq": server.pose_seq,
            "targets_received": server.targets_received, "arrivals_sent": server.arrivals_sent,
            "refused": server.refused, "bad_cmds": server.bad_cmds, "rids": list(w.rids),
            "recovery": server.recovery, "truth": tmeta}
    arrays.update(pos=w.pos.copy(), heading=w.heading.copy(), tgt_cell=w.tgt_cell.copy(), m_step=server.m_step,
                  m_active=server.m_active, m_best=server.m_best, m_since=server.m_since, m_status=server.m_status,
                  m_inc=server.m_inc)
    rundir.write_world_checkpoint(server.out, meta, arrays)
    server.journal.reset()
    server.checkpoints += 1
    server.checkpoint_seconds += time.perf_counter() - t


def resume(server) -> dict:
    """Take back the last checkpoint and replay the journal after it; what was done (also in ``recovery``)."""
    got = rundir.read_world_checkpoint(server.out) if server.out is not None else None
    records = rundir.read_world_journal(server.out) if server.out is not None else np.zeros(0, rundir.JOURNAL_DTYPE)
    w_old = server.world
    if got is not None:
        meta, a = got
        server.world = w = World(server.map.free, w_old.c, w_old.r, w_old.speed)
        server.ids = []
        server.m_step = np.zeros(0, np.int64)
        server.m_active = np.zeros(0, bool)
        server.m_best = np.zeros(0)
        server.m_since = np.zeros(0)
        server.m_status = np.zeros(0, np.int64)
        server.m_inc = np.zeros(0, np.int64)
        for row, rid in enumerate(meta["rids"]):
            server._add(int(rid), Cell(0, 0))
            w.place(int(rid), a["pos"][row], float(a["heading"][row]))
            tg = a["tgt_cell"][row]
            w.set_target(int(rid), None if tg[0] < 0 else Cell.of(tg.tolist()))
        server.m_step, server.m_active = a["m_step"].astype(np.int64), a["m_active"].astype(bool)
        server.m_best, server.m_since = a["m_best"].astype(float), a["m_since"].astype(float)
        server.m_status = a["m_status"].astype(np.int64)
        server.m_inc = a["m_inc"].astype(np.int64)
        server.truth.restore(meta["truth"], a)
        server.physics_steps = int(meta["physics_steps"])
        server.lag_dropped = float(meta["lag_dropped"])
        server.physics_seconds = float(meta["physics_seconds"])
        server.pose_seq = int(meta["pose_seq"])
        for k in ("targets_received", "arrivals_sent"):
            setattr(server, k, int(meta[k]))
        server.cmd_drops["malformed"] = int(meta["bad_cmds"])
        server.targets.refused.update({str(k): int(v) for k, v in meta["refused"].items()})
        server._wall_start = meta["wall_start"]
        server.recovery = list(meta.get("recovery") or [])
        running, written = bool(meta["running"]), float(meta["written"])
    else:
        running, written = False, None
    server.sim_time = server.physics_steps * server.dt
    ck_steps, ck_tp, ck_time = server.truth.steps, server.truth.task_points, server.sim_time
    replay = np.sort(records[records["seq"] > ck_steps], order="seq")
    unknown, last_t = 0, server.sim_time
    for r in replay:
        rid = int(r["rid"])
        row = server.world.row.get(rid)
        if row is None:  # a disc the checkpoint does not have (cannot happen: add checkpoints at once)
            unknown += 1
            continue
        cell = Cell(int(r["cx"]), int(r["cy"]))
        server.truth.step_end(rid, cell, float(r["t"]))
        server.world.place(rid, (float(r["px"]), float(r["py"])))
        server.world.set_target(rid, None if r["status"] == BLOCKED else cell)
        server.m_step[row], server.m_status[row], server.m_active[row] = int(r["step"]), int(r["status"]), False
        server.m_inc[row] = int(r["inc"])
        last_t = max(last_t, float(r["t"]))
    # sim time resumes at the last counted event (discs the checkpoint saw moving wait for it)
    server.physics_steps = max(server.physics_steps, math.ceil(last_t / server.dt - 1e-9))
    server.sim_time = server.physics_steps * server.dt
    server.m_since[server.m_active] += server.sim_time - ck_time  # their wait does not count as no progress
    server._snapshot = server._arrival_arrays = None
    if running:
        server.running = True
        server._t0 = time.monotonic() - server.sim_time / server.speedup
    info = {"at": time.time(), "checkpoint": got is not None, "checkpoint_sim_time": ck_time,
            "checkpoint_age_s": (time.time() - written) if written else None,
            "checkpoint_steps": ck_steps, "checkpoint_task_points": ck_tp,
            "replayed_steps": len(replay) - unknown, "replayed_task_points": server.truth.task_points - ck_tp,
            "unknown_robot_records": unknown, "resumed_sim_time": server.sim_time,
            "trail_gap_sim_s": server.sim_time - ck_time, "running": server.running}
    server.recovery.append(info)
    return info
