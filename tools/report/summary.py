"""REPORT.md's summary table (one row per configuration), its list of differences from the paper,
and summary.json."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..paper import PAPER_HEADLINE, PAPER_READING
from .data import GroupData, ReportDraft, z_score
from .draft import fmt, fmt_pm, fmt_reach
from .plan import Plan


def summary_row(gd: GroupData) -> dict:
    """Numbers of the summary table for one group."""
    ia, ref_ia = gd.our_iaca, gd.ref.get("iaca")
    row = {"group": gd.group.name, "seeds": gd.n_seeds, "iaca": ia, "inf": gd.our_inf, "ref_iaca": ref_ia}
    if ia and ref_ia:
        row["iaca_d"] = ia["mean"] - ref_ia.task_points_mean
        row["iaca_z"] = z_score(ia["mean"], ia["se"], ref_ia.task_points_mean, ref_ia.task_points_se)
    zs = []
    for r, v in gd.ours.items():
        if r.isdigit() and r in gd.ref:
            p = gd.ref[r]
            zs.append((r, v["mean"] - p.task_points_mean, z_score(v["mean"], v["se"], p.task_points_mean, p.task_points_se)))
    if zs:
        row["mean_d"] = float(np.mean([d for _, d, _ in zs]))
        row["mean_absz"] = float(np.mean([abs(z) for *_, z in zs]))
        worst = max(zs, key=lambda t: abs(t[2]))
        row["max_z"] = (worst[0], worst[2])
        row["n_z2"] = sum(abs(z) > 2 for *_, z in zs)
        row["n_cmp"] = len(zs)
    row["reach"] = gd.our_reach()
    row["ref_reach"] = gd.ref_reach()
    row["ref_reach_n"] = gd.ref_reach(gd.n_seeds) if gd.n_seeds else None
    row["paper_reading"] = PAPER_READING.get(gd.group.config)
    return row


def summary_table(gds: Sequence[GroupData]) -> list[str]:
    lines = [
        "| setup (env/robots/code) | seeds | IACA-DI ours | IACA-DI paper | Δ IACA (Δ/SE) | r_t=∞ ours "
        "| mean Δ over r_t | mean \\|Δ/SE\\| | worst Δ/SE (r_t) | reach ours | reach paper data (100 / our n) "
        "| paper's reading |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for gd in gds:
        s = summary_row(gd)
        ref_ia = s["ref_iaca"]
        paper_ia = fmt(ref_ia.task_points_mean) if ref_ia else (
            f"≈{PAPER_HEADLINE['E4_36_tp_r9']:.0f} (text)" if gd.group.config == ("E4", 36) else "–")
        d_ia = f"{s['iaca_d']:+.2f} ({s['iaca_z']:+.1f})" if "iaca_d" in s else "–"
        worst = f"{s['max_z'][1]:+.1f} ({s['max_z'][0]})" if "max_z" in s else "–"
        ref_reach = (f"{fmt_reach(s['ref_reach'])} / {fmt_reach(s['ref_reach_n'])}" if gd.ref else "–")
        lines.append(
            f"| {s['group']} | {s['seeds']} | {fmt_pm(s['iaca'])} | {paper_ia} | {d_ia} | {fmt_pm(s['inf'])} "
            f"| {fmt(s.get('mean_d'), 2) if 'mean_d' in s else '–'} | {fmt(s.get('mean_absz'), 2) if 'mean_absz' in s else '–'} "
            f"| {worst} | {fmt_reach(s['reach'])} | {ref_reach} | {fmt_reach(s['paper_reading'])} |")
    return lines


def write_section(d: ReportDraft) -> None:
    d.md += ["## Summary", "",
             "One row per configuration. *mean Δ over r_t* and *mean |Δ/SE|* compare our task-points with the "
             "paper's at every finite r_t both have; *reach* is the smallest r_t whose mean task-points is ≥ the "
             "IACA-DI mean minus one SE of that mean (ours: against our IACA-DI; paper data: the same rule on the "
             "paper's CSV, with its 100-run SE and with the SE it would have at our number of seeds).", ""]
    d.md += summary_table(d.gds)
    d.md += [""]


def differences(gds: Sequence[GroupData], info: dict) -> list[str]:
    out = []
    for gd in gds:
        if not gd.ref or not gd.ours:
            continue
        s = summary_row(gd)
        bits = []
        if "iaca_d" in s:
            bits.append(f"IACA-DI {s['iaca_d']:+.2f} task-points ({s['iaca_z']:+.1f} SE)")
        if "mean_d" in s:
            bits.append(f"PheroCom on average {s['mean_d']:+.2f} task-points over {s['n_cmp']} radii "
                        f"({s['n_z2']} of them beyond 2 SE; worst {s['max_z'][1]:+.1f} SE at r_t = {s['max_z'][0]})")
        if gd.our_inf and "iaca" in gd.ref:
            v, p = gd.our_inf, gd.ref["iaca"]
            bits.append(f"r_t = ∞ vs the paper's IACA-DI column {v['mean'] - p.task_points_mean:+.2f} "
                        f"({z_score(v['mean'], v['se'], p.task_points_mean, p.task_points_se):+.1f} SE)")
        bits.append(f"reach: ours {fmt_reach(s['reach'])}, paper data {fmt_reach(s['ref_reach'])} "
                    f"({fmt_reach(s['ref_reach_n'])} at our n), paper's reading {fmt_reach(s['paper_reading'])}")
        out.append(f"- **{gd.group.name}**: " + "; ".join(bits) + ".")
    e36 = [gd for gd in gds if gd.group.config == ("E4", 36)]
    for gd in e36:
        if "9" in gd.ours:
            v = gd.ours["9"]
            out.append(f"- **{gd.group.name}** (no reference data; the paper's text gives ≈585 at r_t = 9): ours "
                       f"{v['mean']:.1f} ± {v['se']:.1f} at r_t = 9 ({v['mean'] - 585:+.1f}); IACA-DI ours {fmt_pm(gd.our_iaca)}; "
                       f"reach ours {fmt_reach(gd.our_reach())} vs the paper's 9.")
    if "e4_tx_pct" in info:
        out.append(f"- **Communication, E4/12/552 at r_t = 13**: ours {info['e4_tx_pct']:.2f}% of IACA-DI's transmissions "
                   f"and {info['e4_data_pct']:.3f}% of its data, the paper's text {PAPER_HEADLINE['E4_12_tx_pct_r13']}% and "
                   f"{PAPER_HEADLINE['E4_12_data_pct_r13']}% (see figure 7 for the CSV's own ratios).")
    if "swarm_bytes" in info:
        sb = info["swarm_bytes"]
        out.append(f"- **Real bytes (pymunk swarm, E3x2, r_t = 6)**: {sb['dissemination']:.0f} per dissemination, "
                   f"{sb['aggregation']:.0f} per aggregation per robot (smaller windows than E4's r_t = 13).")
    if "boxes" in info:
        out.append("- **Message size**: " + "; ".join(f"{k} mean {v:.0f}" for k, v in info["boxes"].items())
                   + " (paper: 644 bytes per dissemination, 306 per aggregation).")
    out += ["- Not run: unlimited range (r_t = ∞) on E4 (≈2 min per run with 12 robots, ≈18 min with 36); "
            "IACA-DI stands for it there. E4 with 36 robots has no reference data in the CSV."]
    return out


def summary_json(plan: Plan, gds: Sequence[GroupData], info: dict) -> dict:
    groups = []
    for gd in gds:
        s = summary_row(gd)
        groups.append({
            "group": gd.group.name, "seeds": gd.n_seeds,
            "ours": {r: {k: v[k] for k in ("n", "mean", "sd", "se", "aggregations_mean", "cells_received_mean")}
                     for r, v in gd.ours.items()},
            "paper": {r: {"mean": p.task_points_mean, "sd": p.task_points_sd, "runs": p.runs} for r, p in gd.ref.items()},
            "reach_ours": s["reach"], "reach_paper_data": s["ref_reach"], "reach_paper_data_our_n": s["ref_reach_n"],
            "paper_reading": s["paper_reading"], "iaca_delta": s.get("iaca_d"), "iaca_z": s.get("iaca_z"),
            "mean_delta": s.get("mean_d"), "mean_abs_z": s.get("mean_absz"),
        })
    return {"mode": plan.mode, "steps_override": plan.steps, "groups": groups, "extra": info}
