"""Figure 8: bytes per dissemination and per aggregation of each robot, sampled from the stored
maps through transport.wire (the mass engine does not encode its messages)."""

from __future__ import annotations

import math

import numpy as np

from ..paper import PAPER_HEADLINE
from ..store import ResultStore
from .data import ReportDraft
from .draft import fmt
from .e4_maps import E4Maps
from .figures import fig_boxes


def sampled_wire_bytes(heat: np.ndarray, cellsteps: np.ndarray, free: np.ndarray, radius: int,
                       samples: int = 60, seed: int = 0) -> dict[str, list[float]]:
    """Mean encoded bytes per dissemination and per aggregation of each robot, sampled.

    Sender and receiver cells are drawn from the run's cellsteps distribution;
    a dissemination is the sender's final heatmap window around its cell; an
    aggregation is a message of another robot whose cell is within r_t of the
    receiver's.
    """
    from pherocom.agent.cell import Cell
    from pherocom.agent.vibit import Message
    from pherocom.transport.wire import encode

    h, w = free.shape
    p = cellsteps.astype(float).ravel()
    if p.sum() <= 0:
        p = free.astype(float).ravel()
    p /= p.sum()
    rng = np.random.default_rng(seed)
    n = heat.shape[0]

    def cell(i) -> Cell:  # of a flat index into the (H, W) grid
        return Cell(int(i % w), int(i // w))

    def msg_bytes(k: int, c: Cell, counter: int) -> int:
        y0, x0 = max(0, c.y - radius), max(0, c.x - radius)
        y1, x1 = min(h, c.y + radius + 1), min(w, c.x + radius + 1)
        m = Message(sender=k, counter=counter, cell=c, x0=x0, y0=y0,
                    values=np.ascontiguousarray(heat[k, y0:y1, x0:x1], dtype=np.float64))
        return len(encode(m, free=free))

    diss, aggs = [], []
    for k in range(n):
        cells = rng.choice(h * w, size=samples, p=p)
        diss.append(float(np.mean([msg_bytes(k, cell(c), 1000 + i) for i, c in enumerate(cells)])))
        got = []
        for i in range(samples * 4):
            j = int(rng.integers(0, n - 1))
            j += j >= k
            a, b = rng.choice(h * w, size=2, p=p)
            if cell(a).chebyshev(cell(b)) <= radius:
                got.append(msg_bytes(j, cell(b), 1000 + i))
            if len(got) >= samples:
                break
        aggs.append(float(np.mean(got)) if got else math.nan)
    return {"dissemination": diss, "aggregation": aggs}


def _byte_boxes(store: ResultStore, m: E4Maps) -> tuple[dict[str, list[float]], dict[str, float]] | None:
    """Figure 8's series (bytes per message of each robot, sampled from the stored maps through
    transport.wire) and the paper's stars; None without stored maps."""
    if m.heat is None or m.cs1 is None:
        return None
    ph_setup, seeds = m.ph_setup, m.seeds
    r = int(ph_setup.radius)
    wb = sampled_wire_bytes(m.heat, m.cs1, m.free, r)
    data = {f"per dissemination\n(E4/12/552, r_t={r})": wb["dissemination"],
            f"per aggregation\n(E4/12/552, r_t={r})": [x for x in wb["aggregation"] if x == x]}
    # per robot cycle: the message size times the robot's accepted messages per step (its counted
    # aggregations in that seed); the paper's 306 fits this reading (deploy/swarm.py explains)
    run0 = next((x for x in store.runs(ph_setup.key) if x["seed"] == seeds[0]), None)
    aggs0 = (run0 or {}).get("per_robot", {}).get("aggregations") or []
    if len(aggs0) == len(wb["aggregation"]) and ph_setup.steps:
        data[f"per robot cycle\n(E4/12/552, r_t={r})"] = [
            b * a / ph_setup.steps for b, a in zip(wb["aggregation"], aggs0) if b == b]
    keys = list(data)
    refs = {keys[0]: PAPER_HEADLINE["bytes_per_dissemination"], keys[1]: PAPER_HEADLINE["bytes_per_aggregation"]}
    if len(keys) > 2:
        refs[keys[2]] = PAPER_HEADLINE["bytes_per_aggregation"]
    return data, refs


def write_section(d: ReportDraft, m: E4Maps) -> None:
    d.md += ["## Bytes per dissemination and per aggregation, per robot (paper's figure 8)", ""]
    boxes = _byte_boxes(d.store, m)
    if boxes is None:
        d.md += ["No E4/12/552 runs with stored maps: figure 8 not drawn.", ""]
        return
    data, refs = boxes
    from pherocom.transport.wire import SIGNED_EXTRA_BYTES

    p = d.figure(fig_boxes, data, d.figs / "fig08_bytes_per_message.png", "per-robot message size (ours; stars: paper)",
                 "bytes", refs)
    d.image("figure 8", p)
    for k, v in data.items():
        a = np.asarray(v, float)
        d.info.setdefault("boxes", {})[k.split(chr(10))[0]] = float(a.mean()) if a.size else math.nan
    d.md += ["**Sampled estimate**: the mass engine does not encode messages, so each robot's bytes are the "
             "mean size `transport.wire.encode` gives to windows of its final heatmap (seed "
             f"{m.seeds[0]}; unsigned frames, as the paper's: the swarm signs each, {SIGNED_EXTRA_BYTES} bytes more) "
             "at cells drawn from the run's cellsteps; aggregations are windows of other robots "
             "within r_t; per robot cycle multiplies that by the robot's accepted "
             "messages per step. The stars are the paper's 644 and 306 bytes: an accepted message is a "
             "full-sized dissemination, so 306 per *accepted message* cannot hold beside 644 per "
             "dissemination; per robot cycle it fits (0.446 accepted messages per robot-step in the "
             "paper's own table at r_t = 13). That reading is ours; the paper does not define it.", ""]
    d.md += ["| series | robots×seeds | mean | median | paper |", "|---|---:|---:|---:|---:|"]
    for k, v in data.items():
        a = np.asarray(v, float)
        d.md.append(f"| {k.replace(chr(10), ' ')} | {a.size} | {a.mean():.1f} | {np.median(a):.1f} "
                    f"| {fmt(refs.get(k), 0) if k in refs else '–'} |")
    d.md += [""]
