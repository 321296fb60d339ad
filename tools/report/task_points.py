"""Figure 6: task-points against the transmission radius, and each group's per-radius table."""

from __future__ import annotations

from .data import GroupData, ReportDraft, z_score
from .figures import fig_task_points


def radius_table(gd: GroupData) -> list[str]:
    lines = ["| r_t | runs | ours mean ± SE | paper mean ± SE | Δ | Δ/SE | transmissions ours / paper | data (cells) ours / paper |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in gd.group.radii:
        v = gd.ours.get(r)
        if v is None:
            continue
        p = gd.ref.get("iaca" if r in ("inf", "iaca") else r)
        label = {"inf": "∞", "iaca": "IACA-DI"}.get(r, r)
        if p is not None:
            pe = f"{p.task_points_mean:.2f} ± {p.task_points_se:.2f}"
            d = f"{v['mean'] - p.task_points_mean:+.2f}"
            z = f"{z_score(v['mean'], v['se'], p.task_points_mean, p.task_points_se):+.1f}"
            tx = f"{v['aggregations_mean']:,.0f} / {p.aggregations_mean:,.0f}"
            dc = f"{v['cells_received_mean']:,.0f} / {p.cells_received_mean:,.0f}"
        else:
            pe = d = z = "–"
            tx = f"{v['aggregations_mean']:,.0f} / –"
            dc = f"{v['cells_received_mean']:,.0f} / –"
        if r == "iaca":
            tx = "(shared map) / " + (f"{p.aggregations_mean:,.0f}" if p else "–")
            dc = "(shared map) / " + (f"{p.cells_received_mean:,.0f}" if p else "–")
        lines.append(f"| {label} | {v['n']} | {v['mean']:.2f} ± {v['se']:.2f} | {pe} | {d} | {z} | {tx} | {dc} |")
    return lines


def write_section(d: ReportDraft) -> None:
    d.md += ["## Task-points against the transmission radius (paper's figure 6)", ""]
    for (env, robots), lst in d.configs.items():
        p = d.figure(fig_task_points, lst, d.figs / f"fig06_task_points_{env}_{robots}.png",
                     f"{env}, {robots} robots: task-points vs r_t (ours blue, paper red)")
        d.image(f"figure 6, {env} {robots} robots", p)
        for gd in lst:
            d.md += [f"<details><summary>{gd.group.name}: per-radius numbers</summary>", ""]
            d.md += radius_table(gd)
            d.md += ["", "</details>", ""]
